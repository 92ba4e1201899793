//! Hertz normal law.

use crate::lanes::{LaneNormal, NormalIn, NormalOut, LANES};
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

/// The Hertz state at a positive `overlap` (Eq. 4.1 with gamma = 0, Eq. 4.8).
#[inline(always)]
fn state(e_star: f64, r_star: f64, overlap: f64) -> NormalState {
    let a = (r_star * overlap).sqrt();
    NormalState { force: 4.0 / 3.0 * e_star * a * overlap, contact_radius: a, stiffness: 2.0 * e_star * a, pull_off: 0.0 }
}

impl NormalModel for Hertz {
    #[inline(always)]
    fn compute(&self, kin: &ContactKinematics, pair: &PairProperties, _history: &mut [f64]) -> Option<NormalState> {
        if kin.overlap <= 0.0 {
            return None;
        }
        Some(state(pair.e_star, kin.r_star, kin.overlap))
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

impl LaneNormal for Hertz {
    fn history_slots(&self) -> usize {
        0
    }
    /// As [`Hertz`]'s `compute`, lane by lane.
    #[inline(always)]
    fn normal_lanes(&self, p: &PairProperties, input: &NormalIn, out: &mut NormalOut) {
        for l in 0..LANES {
            let overlap = input.overlap[l];
            let s = state(p.e_star, input.r_star[l], overlap);
            out.contact[l] = overlap > 0.0;
            out.force[l] = s.force;
            out.contact_radius[l] = s.contact_radius;
            out.stiffness[l] = s.stiffness;
            out.pull_off[l] = 0.0;
            out.history[l] = 0.0;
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
