//! Rolling resistance (Ai, Chen, Rotter and Ooi 2011, Powder Technology 206:269), with the
//! rolling friction coefficient `mu_r` of the pair's materials. Both limit the torque by the
//! repulsive normal force `|F_n + 2 F_po|`, so they work with cohesive normal laws.

use demcal_core::contact::{HistoryKind, RollingInput, RollingModel};
use demcal_core::math::Vec3;
use demcal_core::params::{ParamSpec, Params};
use demcal_core::registry::{Registration, StaticBuilder};
use demcal_core::Result;
use std::sync::Arc;

#[inline]
fn unit_or_zero(v: &Vec3) -> Vec3 {
    let n = v.norm();
    if n > 0.0 {
        v / n
    } else {
        Vec3::zeros()
    }
}

/// Type A, the directional constant torque (Eq. 4.12). In EDEM's form (the default) each body gets `tau_i = -mu_r |F_n + 2 F_po| R_i w_hat_i`, with `R_i` the distance
/// from its centre to the contact point and `w_hat_i` the unit vector of its own angular velocity.
/// `relative = true` is Eq. 4.12 as printed: `M = -mu_r |F_n + 2 F_po| R* w_hat_rel` on i and
/// `-M` on j, with `w_rel = w_i - w_j`. Discontinuous at zero angular velocity: bodies at rest
/// chatter.
#[derive(Debug, Clone, Copy)]
pub struct ConstantTorque {
    pub relative: bool,
}

impl RollingModel for ConstantTorque {
    #[inline(always)]
    fn compute(&self, input: &RollingInput<'_>, _history: &mut [f64]) -> (Vec3, Vec3) {
        let kin = input.kin;
        let m = input.pair.rolling_friction * input.limit_normal_force;
        if self.relative {
            let t = unit_or_zero(&(kin.omega_i - kin.omega_j)) * (-m * kin.r_star);
            return (t, -t);
        }
        let ti = unit_or_zero(&kin.omega_i) * (-m * kin.lever_i);
        // A wall (infinite radius) takes no rolling torque.
        let tj = if kin.lever_j.is_finite() { unit_or_zero(&kin.omega_j) * (-m * kin.lever_j) } else { Vec3::zeros() };
        (ti, tj)
    }
}

const SPRING: &[HistoryKind] = &[HistoryKind::TangentVector];

/// Type C, the elastic-plastic spring-dashpot (EPSD) of Ai et al. 2011. The relative rolling
/// rotation increment is `d theta = w_r dt`, with `w_r` the part of `w_i - w_j` in the tangent
/// plane (twisting excluded). The spring torque `M_k <- M_k - k_r d theta` (kept in the tangent
/// plane by the engine) has stiffness `k_r = 2.25 S_n mu_r^2 R*^2` and is capped at
/// `mu_r R* |F_n + 2 F_po|`; the viscous torque `-C_r w_r`, `C_r = eta_r 2 sqrt(I_r k_r)`,
/// `1/I_r = 1/(1.4 m_i R_i^2) + 1/(1.4 m_j R_j^2)`, acts only below the cap. Stable at rest.
#[derive(Debug, Clone, Copy)]
pub struct Epsd {
    /// eta_r, the damping ratio of the rolling dashpot.
    pub damping_ratio: f64,
}

impl RollingModel for Epsd {
    fn history_layout(&self) -> &[HistoryKind] {
        SPRING
    }
    #[inline(always)]
    fn compute(&self, input: &RollingInput<'_>, history: &mut [f64]) -> (Vec3, Vec3) {
        let kin = input.kin;
        let n = kin.normal;
        let w = kin.omega_i - kin.omega_j;
        let w_r = w - n * n.dot(&w);
        let mu = input.pair.rolling_friction;
        let r = kin.r_star;
        let k_r = 2.25 * input.normal.stiffness.max(0.0) * mu * mu * r * r;
        let limit = mu * r * input.limit_normal_force;
        let mut spring = Vec3::new(history[0], history[1], history[2]) - w_r * (k_r * kin.dt);
        let magnitude = spring.norm();
        let torque = if magnitude > limit {
            // Fully mobilised: the spring slides at the limit, no dashpot.
            spring *= if magnitude > 0.0 { limit / magnitude } else { 0.0 };
            spring
        } else {
            let inertia = |m: f64, radius: f64| 1.4 * m * radius * radius;
            let inv = 1.0 / inertia(kin.mass_i, kin.radius_i) + 1.0 / inertia(kin.mass_j, kin.radius_j);
            let i_r = if inv > 0.0 { 1.0 / inv } else { 0.0 };
            let c_r = self.damping_ratio * 2.0 * (i_r * k_r).sqrt();
            spring - w_r * c_r
        };
        history[0] = spring.x;
        history[1] = spring.y;
        history[2] = spring.z;
        (torque, -torque)
    }
}

const A_PARAMS: &[ParamSpec] =
    &[ParamSpec::flag("relative", "Eq. 4.12 as printed (R* and w_i - w_j, M on i and -M on j) instead of EDEM's per-body form", false)];

const C_PARAMS: &[ParamSpec] = &[ParamSpec::number_or("damping_ratio", "-", "eta_r, damping ratio of the rolling dashpot (Ai et al. 2011)", 0.0, 1.0, 0.3)];

pub(crate) fn make_a(p: &Params) -> Result<ConstantTorque> {
    Ok(ConstantTorque { relative: p.flag("relative") })
}
pub(crate) fn make_c(p: &Params) -> Result<Epsd> {
    Ok(Epsd { damping_ratio: p.number("damping_ratio") })
}
fn build_a(p: &Params) -> Result<Arc<dyn RollingModel>> {
    Ok(Arc::new(make_a(p)?))
}
fn build_c(p: &Params) -> Result<Arc<dyn RollingModel>> {
    Ok(Arc::new(make_c(p)?))
}

inventory::submit! {
    Registration {
        name: "constant_torque",
        description: "type A rolling resistance: constant torque mu_r |F_n + 2 F_po| R_i against the rotation (Eq. 4.12, EDEM's form)",
        params: A_PARAMS,
        builder: StaticBuilder::Rolling(build_a),
    }
}
inventory::submit! {
    Registration {
        name: "epsd",
        description: "type C rolling resistance: elastic-plastic spring-dashpot, k_r = 2.25 S_n mu_r^2 R*^2 (Ai et al. 2011)",
        params: C_PARAMS,
        builder: StaticBuilder::Rolling(build_c),
    }
}
