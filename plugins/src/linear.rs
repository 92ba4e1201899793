//! Linear spring normal law.

use demcal_core::contact::{ContactKinematics, NormalModel, NormalState};
use demcal_core::material::PairProperties;
use demcal_core::params::{ParamSpec, Params};
use demcal_core::registry::{Registration, StaticBuilder};
use demcal_core::Result;
use std::sync::Arc;

/// `F_n = k_n delta`; the contact radius reported is `sqrt(R* delta)`.
#[derive(Debug)]
pub struct LinearSpring {
    pub stiffness: f64,
}

impl NormalModel for LinearSpring {
    #[inline(always)]
    fn compute(&self, kin: &ContactKinematics, _pair: &PairProperties, _history: &mut [f64]) -> Option<NormalState> {
        if kin.overlap <= 0.0 {
            return None;
        }
        Some(NormalState { force: self.stiffness * kin.overlap, contact_radius: (kin.r_star * kin.overlap).sqrt(), stiffness: self.stiffness, pull_off: 0.0 })
    }
    fn elastic_energy(&self, kin: &ContactKinematics, _pair: &PairProperties, _history: &[f64]) -> f64 {
        if kin.overlap <= 0.0 {
            0.0
        } else {
            0.5 * self.stiffness * kin.overlap * kin.overlap
        }
    }
}

const PARAMS: &[ParamSpec] = &[ParamSpec::positive("stiffness_n_m", "N/m", "normal spring stiffness k_n")];

pub(crate) fn make(p: &Params) -> Result<LinearSpring> {
    Ok(LinearSpring { stiffness: p.number("stiffness_n_m") })
}
fn build(p: &Params) -> Result<Arc<dyn NormalModel>> {
    Ok(Arc::new(make(p)?))
}

inventory::submit! {
    Registration {
        name: "linear_spring",
        description: "linear normal spring F = k_n delta (for comparison with peers)",
        params: PARAMS,
        builder: StaticBuilder::Normal(build),
    }
}
