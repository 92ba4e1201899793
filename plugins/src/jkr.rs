//! JKR cohesion as the thesis writes it (Eq. 4.1 and 4.2, after EDEM's "simplified JKR").
//!
//! Convention: `gamma` (`surface_energy_j_m2`) is the gamma of Eq. 4.1. The law is classical JKR
//! with work of adhesion `W = 2 gamma`, so its pull-off force (the force minimum) is
//! `3 pi gamma R* = 1.5 pi W R*`; EDEM's documentation prints `1.5 pi gamma R*`, mixing the two.
//!
//! The attraction continues to the negative overlap `-delta_c`, `delta_c = (3/4) (pi^2 W^2 R* / E'^2)^(1/3)`
//! (the end of the stable branch, d delta / d a = 0), where the force, then `-(5/6) pi W R*`, drops
//! to zero. Without `hysteretic` a pair attracts as soon as it comes within `delta_c` (EDEM); with
//! it, the bond forms only at first touch (positive overlap) and lasts until `-delta_c`.
//! Damping and the tangential stiffness read the contact radius `a` (`S_n = 2 E' a`, Eq. 4.8 and
//! 4.10 with `sqrt(R* delta)` replaced by `a`); the Coulomb limit is `mu |F_n + 2 F_po|`.
//! With `gamma = 0` the law is Hertz bit for bit.

use crate::lanes::{cube_roots, select, LaneNormal, Lanes, NormalIn, NormalOut, LANES};
use demcal_core::contact::{ContactKinematics, HistoryKind, NormalModel, NormalState};
use demcal_core::material::PairProperties;
use demcal_core::params::{ParamSpec, Params};
use demcal_core::registry::{Registration, StaticBuilder};
use demcal_core::Result;
use std::f64::consts::PI;
use std::sync::Arc;

/// JKR after Eq. 4.1 and 4.2.
#[derive(Debug, Clone, Copy)]
pub struct Jkr {
    /// gamma of Eq. 4.1 (J/m^2); W = 2 gamma.
    pub gamma: f64,
    /// Bond only at first touch.
    pub hysteretic: bool,
}

const BOND: &[HistoryKind] = &[HistoryKind::Scalar];

/// The coefficient `c = sqrt(4 pi gamma / E')` of Eq. 4.2: `delta = a^2 / R* - c sqrt(a)`.
#[inline]
pub(crate) fn coefficient(gamma: f64, e_star: f64) -> f64 {
    (4.0 * PI * gamma / e_star).sqrt()
}

/// `sqrt(a_c)` at the end of the stable branch: `4 u^3 = c R*`.
#[inline]
fn u_critical(c: f64, r_star: f64) -> f64 {
    (0.25 * c * r_star).cbrt()
}

/// `delta_c = (3/4) c sqrt(a_c)` (positive): the largest gap of the law.
#[inline]
pub fn critical_gap(gamma: f64, e_star: f64, r_star: f64) -> f64 {
    let c = coefficient(gamma, e_star);
    gap_from(c, u_critical(c, r_star))
}

/// `delta_c` from `c` and `u_c = sqrt(a_c)`.
#[inline]
fn gap_from(c: f64, u_c: f64) -> f64 {
    0.75 * c * u_c
}

/// The contact radius on the stable branch for an overlap `delta >= -delta_c` (Eq. 4.2 solved for
/// `a`). With `u = sqrt(a)`, Eq. 4.2 is `f(u) = u^4 - c R* u - R* delta = 0`, convex in `u`;
/// Newton's method from a point right of the root (`u^3 >= 2 c R*`, `u^4 >= 2 R* |delta|`, so
/// `f >= 0`) decreases monotonically to the root, also at `delta = 0`. Returns `u`.
#[inline]
pub fn solve_u(c: f64, r_star: f64, delta: f64) -> f64 {
    solve_u_from(c, r_star, delta, (2.0 * (c * r_star)).cbrt())
}

/// [`solve_u`] given `cbrt(2 c R*)`, which is `2 u_critical` exactly (the cube root is correctly
/// rounded and the factors are powers of two), so the cut-off and the start share one root.
#[inline]
fn solve_u_from(c: f64, r_star: f64, delta: f64, cbrt_2cr: f64) -> f64 {
    let cr = c * r_star;
    let mut u = cbrt_2cr.max((2.0 * r_star * delta.abs()).sqrt().sqrt());
    for _ in 0..200 {
        let u2 = u * u;
        let f = u2 * u2 - cr * u - r_star * delta;
        let df = 4.0 * u2 * u - cr;
        if !(df > 0.0) || f <= 0.0 {
            break;
        }
        let next = u - f / df;
        if !(next < u) {
            break;
        }
        u = next;
    }
    u
}

/// The contact radius `a` at `delta` (Eq. 4.2), or `None` beyond the cut-off `-delta_c`.
pub fn contact_radius(gamma: f64, e_star: f64, r_star: f64, delta: f64) -> Option<f64> {
    if gamma == 0.0 {
        return (delta > 0.0).then(|| (r_star * delta).sqrt());
    }
    let c = coefficient(gamma, e_star);
    let u_c = u_critical(c, r_star);
    if delta < -gap_from(c, u_c) {
        return None;
    }
    let u = solve_u_from(c, r_star, delta, 2.0 * u_c);
    Some(u * u)
}

/// Eq. 4.1: `F = 4 E' a^3 / (3 R*) - 4 sqrt(pi gamma E') a^(3/2)`.
#[inline]
pub fn force(gamma: f64, e_star: f64, r_star: f64, a: f64) -> f64 {
    4.0 * e_star * a * a * a / (3.0 * r_star) - 4.0 * (PI * gamma * e_star).sqrt() * a * a.sqrt()
}

impl Jkr {
    /// Pull-off force `3 pi gamma R*` (the force minimum of Eq. 4.1).
    #[inline]
    pub fn pull_off(&self, r_star: f64) -> f64 {
        3.0 * PI * self.gamma * r_star
    }

    /// Energy stored, from the cut-off `a_c`: the integral of `F(a) d delta/da` over `a`.
    fn energy_at(&self, e_star: f64, r_star: f64, a: f64) -> f64 {
        let c = coefficient(self.gamma, e_star);
        let (aa, bb) = (4.0 * e_star / (3.0 * r_star), 4.0 * (PI * self.gamma * e_star).sqrt());
        let g = |a: f64| 2.0 * aa / (5.0 * r_star) * a.powi(5) - (aa * c / 7.0 + 4.0 * bb / (7.0 * r_star)) * a.powi(3) * a.sqrt() + 0.25 * bb * c * a * a;
        let uc = u_critical(c, r_star);
        g(a) - g(uc * uc)
    }
}

impl NormalModel for Jkr {
    fn history_layout(&self) -> &[HistoryKind] {
        if self.hysteretic {
            BOND
        } else {
            &[]
        }
    }
    fn max_gap(&self, pair: &PairProperties, r_star: f64) -> f64 {
        if self.gamma == 0.0 {
            0.0
        } else {
            critical_gap(self.gamma, pair.e_star, r_star)
        }
    }
    #[inline(always)]
    fn compute(&self, kin: &ContactKinematics, pair: &PairProperties, history: &mut [f64]) -> Option<NormalState> {
        let delta = kin.overlap;
        if self.gamma == 0.0 {
            // Eq. 4.2 with gamma = 0: a = sqrt(R* delta); Eq. 4.1 is Hertz (same expression as `hertz`).
            if delta <= 0.0 {
                return None;
            }
            let a = (kin.r_star * delta).sqrt();
            return Some(NormalState { force: 4.0 / 3.0 * pair.e_star * a * delta, contact_radius: a, stiffness: 2.0 * pair.e_star * a, pull_off: 0.0 });
        }
        if self.hysteretic {
            if delta > 0.0 {
                history[0] = 1.0;
            } else if history[0] == 0.0 {
                return None;
            }
        }
        let a = contact_radius(self.gamma, pair.e_star, kin.r_star, delta)?;
        Some(NormalState {
            force: force(self.gamma, pair.e_star, kin.r_star, a),
            contact_radius: a,
            stiffness: 2.0 * pair.e_star * a,
            pull_off: self.pull_off(kin.r_star),
        })
    }
    fn elastic_energy(&self, kin: &ContactKinematics, pair: &PairProperties, history: &[f64]) -> f64 {
        let delta = kin.overlap;
        if self.gamma == 0.0 {
            return if delta <= 0.0 { 0.0 } else { 8.0 / 15.0 * pair.e_star * kin.r_star.sqrt() * delta.powf(2.5) };
        }
        if self.hysteretic && delta <= 0.0 && history.first().copied().unwrap_or(0.0) == 0.0 {
            return 0.0;
        }
        match contact_radius(self.gamma, pair.e_star, kin.r_star, delta) {
            Some(a) => self.energy_at(pair.e_star, kin.r_star, a),
            None => 0.0,
        }
    }
    fn is_cohesive(&self) -> bool {
        self.gamma > 0.0
    }
}

// Lane loops index several arrays by the lane; the comparisons are written as the scalar law
// writes them, NaN included.
#[allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]
impl LaneNormal for Jkr {
    fn history_slots(&self) -> usize {
        self.hysteretic as usize
    }
    /// With `gamma = 0` JKR is Hertz through the scalar loop.
    fn in_lanes(&self) -> bool {
        self.gamma > 0.0
    }
    /// As [`Jkr`]'s `compute`: the bond of a hysteretic law, the cut-off at `-delta_c`, and
    /// [`solve_u`]'s Newton iteration run lane by lane until every lane has stopped where
    /// the scalar iteration stops. One cube root per lane: `cbrt(2 c R*) = 2 cbrt(c R* / 4)`
    /// exactly, the cube root being correctly rounded and the factors powers of two (tested).
    #[inline(always)]
    fn normal_lanes(&self, p: &PairProperties, input: &NormalIn, out: &mut NormalOut) {
        let c = coefficient(self.gamma, p.e_star);
        let adhesion = (PI * self.gamma * p.e_star).sqrt();
        let mut scaled = Lanes::ZERO;
        for l in 0..LANES {
            scaled[l] = 0.25 * c * input.r_star[l];
        }
        let u_critical = cube_roots(&scaled);
        let mut u = Lanes::ZERO;
        let mut done = [false; LANES];
        for l in 0..LANES {
            let (delta, r_star) = (input.overlap[l], input.r_star[l]);
            let bonded = !self.hysteretic | (delta > 0.0) | (input.history[l] != 0.0);
            let within = !(delta < -(0.75 * c * u_critical[l]));
            out.contact[l] = bonded & within;
            done[l] = !out.contact[l];
            u[l] = (2.0 * u_critical[l]).max((2.0 * r_star * delta.abs()).sqrt().sqrt());
        }
        for _ in 0..200 {
            for l in 0..LANES {
                let (delta, r_star) = (input.overlap[l], input.r_star[l]);
                let cr = c * r_star;
                let u2 = u[l] * u[l];
                let f = u2 * u2 - cr * u[l] - r_star * delta;
                let df = 4.0 * u2 * u[l] - cr;
                let next = u[l] - f / df;
                let stop = !(df > 0.0) | (f <= 0.0) | !(next < u[l]);
                u[l] = select(done[l] | stop, u[l], next);
                done[l] |= stop;
            }
            if done.iter().all(|d| *d) {
                break;
            }
        }
        for l in 0..LANES {
            let (delta, r_star) = (input.overlap[l], input.r_star[l]);
            let a = u[l] * u[l];
            out.force[l] = 4.0 * p.e_star * a * a * a / (3.0 * r_star) - 4.0 * adhesion * a * a.sqrt();
            out.contact_radius[l] = a;
            out.stiffness[l] = 2.0 * p.e_star * a;
            out.pull_off[l] = 3.0 * PI * self.gamma * r_star;
            out.history[l] = select(self.hysteretic, select(delta > 0.0, 1.0, input.history[l]), 0.0);
        }
    }
}

const PARAMS: &[ParamSpec] = &[
    ParamSpec::number("surface_energy_j_m2", "J/m^2", "surface energy gamma of Eq. 4.1 (work of adhesion W = 2 gamma; pull-off 3 pi gamma R*)").at_least(0.0),
    ParamSpec::flag("hysteretic", "bond forms only at first touch (otherwise pairs within delta_c attract, as in EDEM)", false),
];

pub(crate) fn make(p: &Params) -> Result<Jkr> {
    Ok(Jkr { gamma: p.number("surface_energy_j_m2"), hysteretic: p.flag("hysteretic") })
}
fn build(p: &Params) -> Result<Arc<dyn NormalModel>> {
    Ok(Arc::new(make(p)?))
}

inventory::submit! {
    Registration {
        name: "jkr",
        description: "JKR cohesion as the thesis writes it (Eq. 4.1, 4.2; W = 2 gamma, pull-off 3 pi gamma R*), attraction to -delta_c",
        params: PARAMS,
        builder: StaticBuilder::Normal(build),
    }
}
