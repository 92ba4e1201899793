//! Dashpots.

use demcal_core::contact::{ContactKinematics, DampingModel, NormalState};
use demcal_core::material::PairProperties;
use demcal_core::params::Params;
use demcal_core::registry::{Registration, StaticBuilder};
use demcal_core::Result;
use std::sync::Arc;

/// 2 sqrt(5/6).
pub(crate) const TSUJI_FACTOR: f64 = 1.825_741_858_350_553_8;

/// Tsuji damping: `F_n^d = -2 sqrt(5/6) beta sqrt(S_n m*) v_n` (Eq. 4.5, beta of Eq. 4.7), the
/// same form with `S_t` for the tangential dashpot (Eq. 4.11).
#[derive(Debug, Default)]
pub struct Tsuji;

impl DampingModel for Tsuji {
    #[inline(always)]
    fn normal_force(&self, kin: &ContactKinematics, pair: &PairProperties, normal: &NormalState) -> f64 {
        -TSUJI_FACTOR * pair.beta * (normal.stiffness.max(0.0) * kin.m_star).sqrt() * kin.v_n
    }
    #[inline(always)]
    fn tangential_coefficient(&self, kin: &ContactKinematics, pair: &PairProperties, _normal: &NormalState, stiffness_t: f64) -> f64 {
        TSUJI_FACTOR * pair.beta * (stiffness_t.max(0.0) * kin.m_star).sqrt()
    }
}

/// Linear viscous dashpot `c = 2 beta sqrt(k m*)`: exact restitution e for a linear spring.
#[derive(Debug, Default)]
pub struct LinearViscous;

impl DampingModel for LinearViscous {
    #[inline(always)]
    fn normal_force(&self, kin: &ContactKinematics, pair: &PairProperties, normal: &NormalState) -> f64 {
        -2.0 * pair.beta * (normal.stiffness.max(0.0) * kin.m_star).sqrt() * kin.v_n
    }
    #[inline(always)]
    fn tangential_coefficient(&self, kin: &ContactKinematics, pair: &PairProperties, _normal: &NormalState, stiffness_t: f64) -> f64 {
        2.0 * pair.beta * (stiffness_t.max(0.0) * kin.m_star).sqrt()
    }
}

/// No dashpot.
#[derive(Debug, Default)]
pub struct NoDamping;

impl DampingModel for NoDamping {
    fn normal_force(&self, _: &ContactKinematics, _: &PairProperties, _: &NormalState) -> f64 {
        0.0
    }
    fn tangential_coefficient(&self, _: &ContactKinematics, _: &PairProperties, _: &NormalState, _: f64) -> f64 {
        0.0
    }
}

fn build_tsuji(_: &Params) -> Result<Arc<dyn DampingModel>> {
    Ok(Arc::new(Tsuji))
}
fn build_linear(_: &Params) -> Result<Arc<dyn DampingModel>> {
    Ok(Arc::new(LinearViscous))
}
fn build_none(_: &Params) -> Result<Arc<dyn DampingModel>> {
    Ok(Arc::new(NoDamping))
}

inventory::submit! {
    Registration { name: "tsuji", description: "Tsuji dashpot from the restitution, 2 sqrt(5/6) beta sqrt(S m*) (Eq. 4.5, 4.7)", params: &[], builder: StaticBuilder::Damping(build_tsuji) }
}
inventory::submit! {
    Registration { name: "linear_viscous", description: "viscous dashpot 2 beta sqrt(k m*), exact restitution for a linear spring", params: &[], builder: StaticBuilder::Damping(build_linear) }
}
inventory::submit! {
    Registration { name: "none", description: "no damping", params: &[], builder: StaticBuilder::Damping(build_none) }
}
