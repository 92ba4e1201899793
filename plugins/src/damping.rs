//! Dashpots.

use crate::lanes::LaneDamping;
use demcal_core::contact::{ContactKinematics, DampingModel, NormalState};
use demcal_core::material::PairProperties;
use demcal_core::params::Params;
use demcal_core::registry::{Registration, StaticBuilder};
use demcal_core::Result;
use std::sync::Arc;

/// 2 sqrt(5/6).
pub const TSUJI_FACTOR: f64 = 1.825_741_858_350_553_8;

/// Eq. 4.7: `beta = -ln e / sqrt(ln^2 e + pi^2)` of the restitution `e`.
pub fn beta_of_restitution(restitution: f64) -> f64 {
    let l = restitution.ln();
    -l / (l * l + std::f64::consts::PI * std::f64::consts::PI).sqrt()
}

/// The pair's beta, derived once per material pair (`derive_pair_constant`).
#[inline(always)]
fn beta(pair: &PairProperties) -> f64 {
    pair.derived[PairProperties::DAMPING]
}

/// Tsuji damping: `F_n^d = -2 sqrt(5/6) beta sqrt(S_n m*) v_n` (Eq. 4.5, beta of Eq. 4.7), the
/// same form with `S_t` for the tangential dashpot (Eq. 4.11).
#[derive(Debug, Default)]
pub struct Tsuji;

impl DampingModel for Tsuji {
    #[inline(always)]
    fn normal_force(&self, kin: &ContactKinematics, pair: &PairProperties, normal: &NormalState) -> f64 {
        self.normal_force_lane(pair, normal.stiffness, kin.m_star, kin.v_n)
    }
    #[inline(always)]
    fn tangential_coefficient(&self, kin: &ContactKinematics, pair: &PairProperties, _normal: &NormalState, stiffness_t: f64) -> f64 {
        self.tangential_coefficient_lane(pair, stiffness_t, kin.m_star)
    }
    /// Eq. 4.7's beta.
    fn derive_pair_constant(&self, pair: &PairProperties) -> f64 {
        beta_of_restitution(pair.restitution)
    }
}

/// Eq. 4.5 and 4.11, for the scalar and the lanes kernel alike.
impl LaneDamping for Tsuji {
    #[inline(always)]
    fn normal_force_lane(&self, pair: &PairProperties, stiffness: f64, m_star: f64, v_n: f64) -> f64 {
        -TSUJI_FACTOR * beta(pair) * (stiffness.max(0.0) * m_star).sqrt() * v_n
    }
    #[inline(always)]
    fn tangential_coefficient_lane(&self, pair: &PairProperties, stiffness_t: f64, m_star: f64) -> f64 {
        TSUJI_FACTOR * beta(pair) * (stiffness_t.max(0.0) * m_star).sqrt()
    }
}

/// Linear viscous dashpot `c = 2 beta sqrt(k m*)` (beta of Eq. 4.7): exact restitution e for a linear spring.
#[derive(Debug, Default)]
pub struct LinearViscous;

impl DampingModel for LinearViscous {
    #[inline(always)]
    fn normal_force(&self, kin: &ContactKinematics, pair: &PairProperties, normal: &NormalState) -> f64 {
        -2.0 * beta(pair) * (normal.stiffness.max(0.0) * kin.m_star).sqrt() * kin.v_n
    }
    #[inline(always)]
    fn tangential_coefficient(&self, kin: &ContactKinematics, pair: &PairProperties, _normal: &NormalState, stiffness_t: f64) -> f64 {
        2.0 * beta(pair) * (stiffness_t.max(0.0) * kin.m_star).sqrt()
    }
    /// Eq. 4.7's beta (the damping ratio giving restitution e for a linear spring).
    fn derive_pair_constant(&self, pair: &PairProperties) -> f64 {
        beta_of_restitution(pair.restitution)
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
