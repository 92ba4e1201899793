//! Rigid clumps of overlapping spheres (glued spheres). Filled in by the clump support.

use crate::simulation::State;
use serde::{Deserialize, Serialize};

/// All clump bodies of a scene.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Clumps {
    pub bodies: Vec<()>,
}

impl Clumps {
    pub fn is_empty(&self) -> bool {
        self.bodies.is_empty()
    }
    pub fn kinetic_energy(&self) -> f64 {
        0.0
    }
}

pub(crate) fn half_kick(_s: &mut State, _dt: f64) {}
pub(crate) fn drift(_s: &mut State, _dt: f64) {}
pub(crate) fn gather_forces(_s: &mut State) {}
