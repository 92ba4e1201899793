//! Hertz normal law.

use demcal_core::contact::{ContactKinematics, NormalModel, NormalState};
use demcal_core::material::PairProperties;
use demcal_core::params::Params;
use demcal_core::registry::{Registration, StaticBuilder};
use demcal_core::Result;
use std::sync::Arc;

/// Hertz: `F_n = (4/3) E' sqrt(R*) delta^(3/2)` (Eq. 4.1 with gamma = 0), contact radius
/// `a = sqrt(R* delta)`, stiffness `S_n = 2 E' a` (Eq. 4.8).
#[derive(Debug, Default)]
pub struct Hertz;

impl NormalModel for Hertz {
    #[inline(always)]
    fn compute(&self, kin: &ContactKinematics, pair: &PairProperties, _history: &mut [f64]) -> Option<NormalState> {
        if kin.overlap <= 0.0 {
            return None;
        }
        let a = (kin.r_star * kin.overlap).sqrt();
        Some(NormalState { force: 4.0 / 3.0 * pair.e_star * a * kin.overlap, contact_radius: a, stiffness: 2.0 * pair.e_star * a, pull_off: 0.0 })
    }
    /// `(8/15) E' sqrt(R*) delta^(5/2)`.
    fn elastic_energy(&self, kin: &ContactKinematics, pair: &PairProperties, _history: &[f64]) -> f64 {
        if kin.overlap <= 0.0 {
            0.0
        } else {
            8.0 / 15.0 * pair.e_star * kin.r_star.sqrt() * kin.overlap.powf(2.5)
        }
    }
}

pub(crate) fn make(_: &Params) -> Result<Hertz> {
    Ok(Hertz)
}
fn build(p: &Params) -> Result<Arc<dyn NormalModel>> {
    Ok(Arc::new(make(p)?))
}

inventory::submit! {
    Registration {
        name: "hertz",
        description: "Hertz elastic normal force from E' and R* (Eq. 4.1 with gamma = 0, Eq. 4.8)",
        params: &[],
        builder: StaticBuilder::Normal(build),
    }
}
