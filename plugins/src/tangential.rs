//! Tangential springs with a Coulomb limit.

use crate::lanes::{select, LaneDamping, LaneTangential, TangentialLane};
use demcal_core::contact::{HistoryKind, TangentialInput, TangentialModel};
use demcal_core::material::PairProperties;
use demcal_core::math::Vec3;
use demcal_core::params::{ParamSpec, Params};
use demcal_core::registry::{Registration, StaticBuilder};
use demcal_core::Result;
use std::sync::Arc;

const SPRING: &[HistoryKind] = &[HistoryKind::TangentVector];

/// A tangential spring-dashpot with stored displacement `delta_t` (kept in the tangent plane by
/// the engine): `F_t = -S_t delta_t - eta_t v_t`, capped at the Coulomb limit. When capped, the
/// stored spring is rescaled so that spring plus dashpot equal the limit (contact-models.md;
/// Eq. 4.11 as printed caps the dashpot only).
#[inline(always)]
pub(crate) fn spring_dashpot(input: &TangentialInput<'_>, stiffness: f64, history: &mut [f64]) -> Vec3 {
    let kin = input.kin;
    let mut delta = Vec3::new(history[0], history[1], history[2]) + kin.v_t * kin.dt;
    if stiffness <= 0.0 {
        history[..3].iter_mut().for_each(|h| *h = 0.0);
        return Vec3::zeros();
    }
    let eta = input.damping.tangential_coefficient(kin, input.pair, input.normal, stiffness);
    let mut force = -stiffness * delta - eta * kin.v_t;
    let limit = input.coulomb_limit;
    let magnitude = force.norm();
    if magnitude > limit {
        force *= if magnitude > 0.0 { limit / magnitude } else { 0.0 };
        delta = -(force + eta * kin.v_t) / stiffness;
    }
    history[0] = delta.x;
    history[1] = delta.y;
    history[2] = delta.z;
    force
}

/// [`spring_dashpot`] in one lane of the lanes kernel, branch-free (each `if` a select), the
/// same operations in the same order: the force and the spring to store.
#[inline(always)]
pub(crate) fn spring_dashpot_lane(input: &TangentialLane, stiffness: f64, eta: f64) -> ([f64; 3], [f64; 3]) {
    let (spring, vt, dt) = (input.spring, input.v_t, input.dt);
    let delta = [spring[0] + vt[0] * dt, spring[1] + vt[1] * dt, spring[2] + vt[2] * dt];
    let trial = [-stiffness * delta[0] - eta * vt[0], -stiffness * delta[1] - eta * vt[1], -stiffness * delta[2] - eta * vt[2]];
    let magnitude = (trial[0] * trial[0] + trial[1] * trial[1] + trial[2] * trial[2]).sqrt();
    let slipping = magnitude > input.coulomb_limit;
    let ratio = select(magnitude > 0.0, input.coulomb_limit / magnitude, 0.0);
    let springy = stiffness > 0.0;
    let (mut force, mut stored) = ([0.0; 3], [0.0; 3]);
    for a in 0..3 {
        let capped = trial[a] * ratio;
        let slipped_delta = -(capped + eta * vt[a]) / stiffness;
        force[a] = select(springy, select(slipping, capped, trial[a]), 0.0);
        stored[a] = select(springy, select(slipping, slipped_delta, delta[a]), 0.0);
    }
    (force, stored)
}

/// Mindlin no-slip: `S_t = 8 G* a` (Eq. 4.10 with a = sqrt(R* delta) for Hertz; the contact
/// radius of cohesive laws otherwise).
#[derive(Debug, Default)]
pub struct Mindlin;

impl Mindlin {
    /// Eq. 4.10: `S_t = 8 G* a`.
    #[inline(always)]
    pub fn stiffness(pair: &PairProperties, contact_radius: f64) -> f64 {
        8.0 * pair.g_star * contact_radius
    }
}

impl TangentialModel for Mindlin {
    fn history_layout(&self) -> &[HistoryKind] {
        SPRING
    }
    #[inline(always)]
    fn compute(&self, input: &TangentialInput<'_>, history: &mut [f64]) -> Vec3 {
        spring_dashpot(input, Self::stiffness(input.pair, input.normal.contact_radius), history)
    }
    fn elastic_energy(&self, input: &TangentialInput<'_>, history: &[f64]) -> f64 {
        let s = Self::stiffness(input.pair, input.normal.contact_radius);
        0.5 * s * (history[0] * history[0] + history[1] * history[1] + history[2] * history[2])
    }
}

impl LaneTangential for Mindlin {
    #[inline(always)]
    fn tangential_lane<D: LaneDamping>(&self, p: &PairProperties, damping: &D, input: &TangentialLane) -> ([f64; 3], [f64; 3]) {
        let stiffness = Self::stiffness(p, input.contact_radius);
        spring_dashpot_lane(input, stiffness, damping.tangential_coefficient_lane(p, stiffness, input.m_star))
    }
}

/// Linear tangential spring `k_t = ratio k_n`.
#[derive(Debug)]
pub struct LinearHistory {
    pub ratio: f64,
}

impl TangentialModel for LinearHistory {
    fn history_layout(&self) -> &[HistoryKind] {
        SPRING
    }
    #[inline(always)]
    fn compute(&self, input: &TangentialInput<'_>, history: &mut [f64]) -> Vec3 {
        spring_dashpot(input, self.ratio * input.normal.stiffness, history)
    }
    fn elastic_energy(&self, input: &TangentialInput<'_>, history: &[f64]) -> f64 {
        0.5 * self.ratio * input.normal.stiffness * (history[0] * history[0] + history[1] * history[1] + history[2] * history[2])
    }
}

/// Frictionless.
#[derive(Debug, Default)]
pub struct NoTangential;

impl TangentialModel for NoTangential {
    fn compute(&self, _: &TangentialInput<'_>, _: &mut [f64]) -> Vec3 {
        Vec3::zeros()
    }
}

const LINEAR_PARAMS: &[ParamSpec] =
    &[ParamSpec::number("stiffness_ratio", "-", "tangential over normal stiffness k_t / k_n").above(0.0).at_most(10.0).default(2.0 / 7.0)];

fn build_mindlin(_: &Params) -> Result<Arc<dyn TangentialModel>> {
    Ok(Arc::new(Mindlin))
}
pub(crate) fn make_linear(p: &Params) -> Result<LinearHistory> {
    Ok(LinearHistory { ratio: p.number("stiffness_ratio") })
}
fn build_linear(p: &Params) -> Result<Arc<dyn TangentialModel>> {
    Ok(Arc::new(make_linear(p)?))
}
fn build_none(_: &Params) -> Result<Arc<dyn TangentialModel>> {
    Ok(Arc::new(NoTangential))
}

inventory::submit! {
    Registration { name: "mindlin", description: "Mindlin no-slip tangential spring S_t = 8 G* a with Coulomb limit (Eq. 4.9-4.11)", params: &[], builder: StaticBuilder::Tangential(build_mindlin) }
}
inventory::submit! {
    Registration { name: "linear_history", description: "linear tangential spring k_t = ratio k_n with Coulomb limit", params: LINEAR_PARAMS, builder: StaticBuilder::Tangential(build_linear) }
}
inventory::submit! {
    Registration { name: "none", description: "frictionless (no tangential force)", params: &[], builder: StaticBuilder::Tangential(build_none) }
}
