//! DMT cohesion (`dmt`). The loadable library `demcal-dmt-dynamic` (`dmt_dynamic`) calls the
//! same functions ([`compute`]), so the built-in and the loaded law give bit-identical results.
//! Only `+ - * /` and `sqrt` (correctly rounded by IEEE 754) are used: no `powf`, whose result
//! could depend on the math library.
//!
//! Convention as for JKR (Eq. 4.1): `gamma` is the surface energy, `W = 2 gamma`, and the DMT
//! pull-off is `2 pi W R* = 4 pi gamma R*`. `F_n = (4/3) E' a delta - F_po` in contact (Hertz's
//! `a = sqrt(R* delta)`, `S_n = 2 E' a`), `-F_po` from touching out to the declared cut-off gap
//! `cutoff_gap_m`, zero beyond. With `gamma = 0` it is Hertz bit for bit:
//!
//! - `delta > 0`: `F = (4/3) E' a delta - F_po` with Hertz's `a = sqrt(R* delta)`, `S_n = 2 E' a`;
//! - `-cutoff <= delta <= 0`: `F = -F_po`, `a = 0`, `S_n = 0`;
//! - beyond the cut-off, or `gamma = 0` and `delta <= 0`: no contact.

use demcal_core::contact::{ContactKinematics, NormalModel, NormalState};
use demcal_core::material::PairProperties;
use demcal_core::params::{ParamSpec, Params};
use demcal_core::registry::{Registration, StaticBuilder};
use demcal_core::Result;
use std::sync::Arc;

/// What the law computed for one contact.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DmtState {
    pub in_contact: bool,
    pub force: f64,
    pub contact_radius: f64,
    pub stiffness: f64,
    pub pull_off: f64,
    pub energy: f64,
}

/// DMT pull-off `2 pi W R* = 4 pi gamma R*` (N).
#[inline]
pub fn pull_off(gamma: f64, r_star: f64) -> f64 {
    4.0 * std::f64::consts::PI * gamma * r_star
}

/// The normal state at `overlap` (see the module docs).
#[inline]
pub fn compute(overlap: f64, r_star: f64, e_star: f64, gamma: f64, cutoff: f64) -> DmtState {
    let po = pull_off(gamma, r_star);
    if overlap < -cutoff || (po == 0.0 && overlap <= 0.0) {
        return DmtState::default();
    }
    if overlap > 0.0 {
        let a = (r_star * overlap).sqrt();
        let hertz = 4.0 / 3.0 * e_star * a * overlap;
        DmtState {
            in_contact: true,
            force: hertz - po,
            contact_radius: a,
            stiffness: 2.0 * e_star * a,
            pull_off: po,
            // (8/15) E' sqrt(R*) delta^(5/2) plus the work of the attraction from the cut-off.
            energy: 8.0 / 15.0 * e_star * a * overlap * overlap - po * (overlap + cutoff),
        }
    } else {
        DmtState { in_contact: true, force: -po, contact_radius: 0.0, stiffness: 0.0, pull_off: po, energy: -po * (overlap + cutoff) }
    }
}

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
        let s = compute(kin.overlap, kin.r_star, pair.e_star, self.gamma, self.cutoff);
        s.in_contact.then_some(NormalState { force: s.force, contact_radius: s.contact_radius, stiffness: s.stiffness, pull_off: s.pull_off })
    }
    fn elastic_energy(&self, kin: &ContactKinematics, pair: &PairProperties, _history: &[f64]) -> f64 {
        let s = compute(kin.overlap, kin.r_star, pair.e_star, self.gamma, self.cutoff);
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
