//! DMT cohesion compiled in (`dmt`). The math is the file the loadable library
//! `demcal-dmt-dynamic` compiles too (`plugins-dynamic/dmt/src/law.rs`), so the built-in and the
//! loaded law (`dmt_dynamic`) give bit-identical results.
//!
//! Convention as for JKR (Eq. 4.1): `gamma` is the surface energy, `W = 2 gamma`, and the DMT
//! pull-off is `2 pi W R* = 4 pi gamma R*`. `F_n = (4/3) E' a delta - F_po` in contact (Hertz's
//! `a = sqrt(R* delta)`, `S_n = 2 E' a`), `-F_po` from touching out to the declared cut-off gap
//! `cutoff_gap_m`, zero beyond. With `gamma = 0` it is Hertz bit for bit.

use demcal_core::contact::{ContactKinematics, NormalModel, NormalState};
use demcal_core::material::PairProperties;
use demcal_core::params::{ParamSpec, Params};
use demcal_core::registry::{Registration, StaticBuilder};
use demcal_core::Result;
use std::sync::Arc;

#[path = "../../plugins-dynamic/dmt/src/law.rs"]
pub mod law;

/// DMT: Hertz minus a constant pull-off `4 pi gamma R*`, acting out to `cutoff`.
#[derive(Debug, Clone, Copy)]
pub struct Dmt {
    pub gamma: f64,
    pub cutoff: f64,
}

impl NormalModel for Dmt {
    fn max_gap(&self, _pair: &PairProperties, _r_star: f64) -> f64 {
        self.cutoff
    }
    #[inline(always)]
    fn compute(&self, kin: &ContactKinematics, pair: &PairProperties, _history: &mut [f64]) -> Option<NormalState> {
        let s = law::compute(kin.overlap, kin.r_star, pair.e_star, self.gamma, self.cutoff);
        s.in_contact.then_some(NormalState { force: s.force, contact_radius: s.contact_radius, stiffness: s.stiffness, pull_off: s.pull_off })
    }
    fn elastic_energy(&self, kin: &ContactKinematics, pair: &PairProperties, _history: &[f64]) -> f64 {
        let s = law::compute(kin.overlap, kin.r_star, pair.e_star, self.gamma, self.cutoff);
        if s.in_contact {
            s.energy
        } else {
            0.0
        }
    }
    fn is_cohesive(&self) -> bool {
        self.gamma > 0.0
    }
}

/// The same parameters, in the same order, as the loadable `dmt_dynamic`.
const PARAMS: &[ParamSpec] = &[
    ParamSpec::number("surface_energy_j_m2", "J/m^2", "surface energy gamma of Eq. 4.1 (work of adhesion W = 2 gamma; pull-off 4 pi gamma R*)").at_least(0.0),
    ParamSpec::number("cutoff_gap_m", "m", "gap out to which the constant DMT attraction acts").at_least(0.0).default(1e-9),
];

pub(crate) fn make(p: &Params) -> Result<Dmt> {
    Ok(Dmt { gamma: p.number("surface_energy_j_m2"), cutoff: p.number("cutoff_gap_m") })
}
fn build(p: &Params) -> Result<Arc<dyn NormalModel>> {
    Ok(Arc::new(make(p)?))
}

inventory::submit! {
    Registration {
        name: "dmt",
        description: "DMT cohesion: Hertz minus the constant pull-off 4 pi gamma R* (W = 2 gamma) out to a cut-off gap",
        params: PARAMS,
        builder: StaticBuilder::Normal(build),
    }
}
