//! EEPA, the Edinburgh Elasto-Plastic Adhesion model (Thakur, Morrissey, Sun, Chen and Ooi 2014,
//! Granular Matter 16:383; Morrissey 2013), its cohesionless linear special case the linear
//! hysteretic spring (Walton and Braun 1986; the thesis's section 8), and the scaled Mindlin
//! tangential spring EEPA calibrations use.
//!
//! ## The normal law `eepa`
//!
//! Compression positive; overlap `delta > 0` (the contact ends at `delta <= 0`, history reset);
//! exponent `n` (1.5 or 1), adhesion exponent `chi`, stiffnesses `k1` (virgin loading),
//! `k2 = k1 / (1 - lambda_p)` (unloading and reloading), `k_adh` (adhesive), constant pull-off
//! `f0 = -constant_pull_off_n` (zero or attractive). With `f_L = k1 delta^n`,
//! `f_U = k2 (delta^n - delta_p^n)` and `f_A = -k_adh delta^chi`:
//!
//! - virgin loading, `f_U >= f_L`: `f = f0 + f_L`; the plastic overlap follows,
//!   `delta_p = lambda_p^(1/n) delta` (so `f_U = f_L` there), and `k_adh` is recomputed;
//! - unloading and reloading, `f_L > f_U > f_A`: `f = f0 + f_U`;
//! - adhesive, `f_A >= f_U`: `f = f0 + f_A`; `delta_p` moves so that the reloading line passes
//!   through the current point, `delta_p^n = delta^n + (k_adh / k2) delta^chi` (`k_adh` kept).
//!
//! The force is continuous at every switch (the branches meet there by construction).
//!
//! **Adhesion from the surface energy.** `k_adh` is recomputed whenever the plastic overlap grows
//! (virgin loading) from the surface energy `Delta_gamma` and the contact radius `a_p` at the plastic
//! overlap: `f_min = 1.5 pi Delta_gamma a_p`, capped at `0.5 k2 delta_p^n`;
//! `delta_min = ((k2 delta_p^n - f_min) / k2)^(1/n)` (where the unloading line reaches `-f_min`);
//! `k_adh = f_min / delta_min^chi`. `a_p` is the radius of the **geometric intersection circle** of the
//! two spheres at the overlap `delta_p` (computed exactly, [`intersection_radius`]:
//! `a^2 = delta (2 (R_i + R_j) - delta) (d^2 - (R_i - R_j)^2) / (4 d^2)` with `d = R_i + R_j - delta`,
//! and `a^2 = 2 R delta - delta^2` against a wall), which is about `sqrt(2 R* delta_p)`: not the Hertz
//! radius `sqrt(R* delta_p)`. The largest adhesive force of a contact is `f_min + |f0|`, so it grows
//! with how hard the contact was pressed, as `sqrt(delta_p)` (the stress-history dependence that
//! JKR lacks).
//!
//! **Stiffnesses.** `k1 = (4/3) E' sqrt(R*)` for `n = 1.5` (Hertz's: with `lambda_p = 0` and no
//! adhesion the law is Hertz), `k1 = 2 E' R*` for `n = 1`.
//!
//! **Damping** (`tsuji`, `linear_viscous`): `NormalState::stiffness` is the slope of the current
//! elastic branch, `n k1 delta^(n-1)` on virgin loading (`2 E' sqrt(R* delta)` for `n = 1.5`, Eq. 4.8)
//! and `n k2 delta^(n-1)` on the unloading/reloading and adhesive branches (the adhesive branch's own
//! slope is negative; the unloading slope keeps the dashpot continuous). Note that the plasticity
//! alone already dissipates energy: without a dashpot the restitution of the `n = 1` law is
//! `sqrt(1 - lambda_p)`.
//!
//! **Tangential.** `NormalState::contact_radius` is the Hertz radius `sqrt(R* delta)`, so
//! `mindlin` gives `8 G* sqrt(R* delta)`; EEPA's tangential stiffness multiplier is the tangential
//! part [`MindlinScaled`] (`mindlin_scaled`, `stiffness_multiplier`, 0.3 to 1 is usual), which
//! leaves the contact radius (reported, read by rolling parts) untouched.
//!
//! **Coulomb limit.** The engine's limit is `mu |F_n + 2 F_po|` with `F_n` the net normal force.
//! With `coulomb_includes_adhesion = true` (default) `F_po` is the contact's largest adhesive force
//! `f_min + |f0|` (the Thornton convention the JKR law of demcal uses: the adhesion presses the
//! surfaces together and raises the limit); with `false`, `F_po = 0` and the limit is `mu |F_n|`.
//!
//! **Energy.** `elastic_energy` is the energy the contact would give back on separating
//! ([`Eepa::recoverable_energy`]: along the unloading line, then the adhesive branch, with `f0`);
//! the plastic work is dissipated.
//!
//! **Per-contact history**: three [`HistoryKind::Scalar`] slots, the plastic overlap `delta_p` (m),
//! `k_adh` (N/m^chi) and `f_min` (N), the last two set on virgin loading.
//!
//! ## `linear_hysteretic`
//!
//! `eepa` with `n = 1`, no surface energy and no constant pull-off: Walton and Braun's linear
//! hysteretic spring, loading `k1 = 2 E' R*`, unloading/reloading `k2 = k1 / (1 - lambda_p)`, zero
//! force (never tensile) once the unloading line reaches zero, where the plastic overlap follows
//! the overlap down (the adhesive branch with `k_adh = 0`).

use demcal_core::contact::{ContactKinematics, HistoryKind, NormalModel, NormalState, TangentialInput, TangentialModel};
use demcal_core::material::PairProperties;
use demcal_core::math::Vec3;
use demcal_core::params::{ParamSpec, Params};
use demcal_core::registry::{Registration, StaticBuilder};
use demcal_core::{CoreError, Result};
use std::f64::consts::PI;
use std::sync::Arc;

/// Which branch of the law gave the force.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Branch {
    Loading,
    Unloading,
    Adhesive,
}

/// The EEPA normal law.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Eepa {
    /// Surface energy Delta_gamma (J/m^2) of `f_min = 1.5 pi Delta_gamma a_p`.
    pub surface_energy: f64,
    /// Plasticity ratio `lambda_p = 1 - k1/k2`, in [0, 1).
    pub plasticity_ratio: f64,
    /// Exponent `n`: 1.5 or 1.
    pub exponent: f64,
    /// Adhesion exponent `chi`.
    pub adhesion_exponent: f64,
    /// `|f0|` (N): the constant attraction while in contact.
    pub constant_pull_off: f64,
    /// Whether the Coulomb limit sees the adhesive force (through `NormalState::pull_off`).
    pub coulomb_includes_adhesion: bool,
}

const HISTORY: &[HistoryKind] = &[HistoryKind::Scalar, HistoryKind::Scalar, HistoryKind::Scalar];

/// Radius of the intersection circle of two spheres (radii `r_i`, `r_j`, either may be infinite
/// for a wall) overlapping by `delta` (0 for `delta <= 0`). About `sqrt(2 R* delta)` for small
/// overlaps.
pub fn intersection_radius(r_i: f64, r_j: f64, delta: f64) -> f64 {
    if !(delta > 0.0) {
        return 0.0;
    }
    let (lo, hi) = if r_i <= r_j { (r_i, r_j) } else { (r_j, r_i) };
    if hi.is_infinite() {
        // Sphere against a plane.
        return (delta * (2.0 * lo - delta)).max(0.0).sqrt();
    }
    let d = lo + hi - delta;
    let diff = hi - lo;
    let a2 = delta * (2.0 * (lo + hi) - delta) * (d - diff) * (d + diff) / (4.0 * d * d);
    a2.max(0.0).sqrt()
}

impl Eepa {
    /// The loading stiffness `k1`: `(4/3) E' sqrt(R*)` for `n = 1.5`, `2 E' R*` for `n = 1`.
    #[inline]
    pub fn k1(&self, e_star: f64, r_star: f64) -> f64 {
        if self.exponent == 1.0 {
            2.0 * e_star * r_star
        } else {
            4.0 / 3.0 * e_star * r_star.sqrt()
        }
    }
    /// `k2 = k1 / (1 - lambda_p)`.
    #[inline]
    pub fn k2(&self, e_star: f64, r_star: f64) -> f64 {
        self.k1(e_star, r_star) / (1.0 - self.plasticity_ratio)
    }
    #[inline]
    fn pow_n(&self, x: f64) -> f64 {
        if self.exponent == 1.0 {
            x
        } else {
            x * x.sqrt()
        }
    }
    #[inline]
    fn root_n(&self, x: f64) -> f64 {
        if self.exponent == 1.0 {
            x
        } else {
            x.cbrt() * x.cbrt()
        }
    }
    #[inline]
    fn pow_chi(&self, x: f64) -> f64 {
        if self.adhesion_exponent == 1.5 {
            x * x.sqrt()
        } else {
            x.powf(self.adhesion_exponent)
        }
    }

    /// `f_min`, the largest adhesive force of the `k_adh` branch (without `f0`), for a plastic
    /// overlap `delta_p`: `1.5 pi Delta_gamma a_p`, capped at `0.5 k2 delta_p^n`.
    pub fn adhesive_force_at(&self, k2: f64, a_p: f64, delta_p: f64) -> f64 {
        (1.5 * PI * self.surface_energy * a_p).min(0.5 * k2 * self.pow_n(delta_p))
    }

    /// `k_adh = f_min / delta_min^chi` for the plastic overlap `delta_p` (0 without adhesion).
    pub fn adhesive_stiffness(&self, k2: f64, a_p: f64, delta_p: f64) -> f64 {
        let f_min = self.adhesive_force_at(k2, a_p, delta_p);
        if !(f_min > 0.0) {
            return 0.0;
        }
        let delta_min = self.root_n((k2 * self.pow_n(delta_p) - f_min) / k2);
        f_min / self.pow_chi(delta_min)
    }

    /// The hysteretic force, its branch and its slope for damping, at overlap `delta > 0`;
    /// updates the history `[delta_p, k_adh, f_min]`. `r_i`, `r_j` give the intersection radius.
    pub fn evaluate(&self, delta: f64, r_star: f64, r_i: f64, r_j: f64, e_star: f64, history: &mut [f64]) -> (f64, Branch, f64) {
        let k1 = self.k1(e_star, r_star);
        let k2 = k1 / (1.0 - self.plasticity_ratio);
        let dn = self.pow_n(delta);
        let f_l = k1 * dn;
        let f_u = k2 * (dn - self.pow_n(history[0]));
        let f_a = -history[1] * self.pow_chi(delta);
        // n k delta^(n-1).
        let slope = |k: f64| if self.exponent == 1.0 { k } else { 1.5 * k * delta.sqrt() };
        let f0 = -self.constant_pull_off;
        if f_u >= f_l {
            let dp = self.root_n(self.plasticity_ratio) * delta;
            history[0] = dp;
            let a_p = intersection_radius(r_i, r_j, dp);
            history[1] = self.adhesive_stiffness(k2, a_p, dp);
            history[2] = if history[1] > 0.0 { self.adhesive_force_at(k2, a_p, dp) } else { 0.0 };
            (f0 + f_l, Branch::Loading, slope(k1))
        } else if f_u > f_a {
            (f0 + f_u, Branch::Unloading, slope(k2))
        } else {
            history[0] = self.root_n(dn + history[1] / k2 * self.pow_chi(delta));
            (f0 + f_a, Branch::Adhesive, slope(k2))
        }
    }

    /// The energy the contact gives back when it separates from overlap `delta` with history
    /// `[delta_p, k_adh, ..]`, along the path unloading would take: the unloading line
    /// `f0 + k2 (x^n - delta_p^n)` down to where it meets the adhesive branch (`delta_m`), then the
    /// adhesive branch `f0 - k_adh x^chi` to zero overlap. For `lambda_p = 0` and no adhesion it is
    /// Hertz's `(8/15) E' sqrt(R*) delta^(5/2)`.
    pub fn recoverable_energy(&self, delta: f64, r_star: f64, e_star: f64, history: &[f64]) -> f64 {
        if delta <= 0.0 {
            return 0.0;
        }
        let k2 = self.k2(e_star, r_star);
        let (dp_n, k_adh) = (self.pow_n(history[0]), history[1]);
        let g = |x: f64| k2 * (self.pow_n(x) - dp_n) + k_adh * self.pow_chi(x);
        let delta_m = if g(delta) <= 0.0 {
            delta
        } else {
            // g is increasing in x; g(0) <= 0 < g(delta).
            let (mut lo, mut hi) = (0.0f64, delta);
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if mid <= lo || mid >= hi {
                    break;
                }
                if g(mid) > 0.0 {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            0.5 * (lo + hi)
        };
        let n1 = self.exponent + 1.0;
        let line = k2 * ((delta.powf(n1) - delta_m.powf(n1)) / n1 - dp_n * (delta - delta_m));
        let adhesive = k_adh * delta_m.powf(self.adhesion_exponent + 1.0) / (self.adhesion_exponent + 1.0);
        line - adhesive - self.constant_pull_off * delta
    }
}

impl NormalModel for Eepa {
    fn history_layout(&self) -> &[HistoryKind] {
        HISTORY
    }
    #[inline]
    fn compute(&self, kin: &ContactKinematics, pair: &PairProperties, history: &mut [f64]) -> Option<NormalState> {
        let delta = kin.overlap;
        if delta <= 0.0 {
            return None;
        }
        let (force, _, stiffness) = self.evaluate(delta, kin.r_star, kin.radius_i, kin.radius_j, pair.e_star, history);
        let pull_off = if self.coulomb_includes_adhesion { history[2] + self.constant_pull_off } else { 0.0 };
        Some(NormalState { force, contact_radius: (kin.r_star * delta).sqrt(), stiffness, pull_off })
    }
    /// [`Eepa::recoverable_energy`]: what the contact would give back on separating (the
    /// plastic work is gone).
    fn elastic_energy(&self, kin: &ContactKinematics, pair: &PairProperties, history: &[f64]) -> f64 {
        self.recoverable_energy(kin.overlap, kin.r_star, pair.e_star, history)
    }
    fn is_cohesive(&self) -> bool {
        self.surface_energy > 0.0 || self.constant_pull_off > 0.0
    }
}

/// Mindlin's no-slip spring scaled by a multiplier: `S_t = m 8 G* a` (EEPA's tangential stiffness
/// multiplier; `m = 1` is `mindlin`).
#[derive(Debug, Clone, Copy)]
pub struct MindlinScaled {
    pub multiplier: f64,
}

const SPRING: &[HistoryKind] = &[HistoryKind::TangentVector];

impl TangentialModel for MindlinScaled {
    fn history_layout(&self) -> &[HistoryKind] {
        SPRING
    }
    #[inline]
    fn compute(&self, input: &TangentialInput<'_>, history: &mut [f64]) -> Vec3 {
        crate::tangential::spring_dashpot(input, self.multiplier * 8.0 * input.pair.g_star * input.normal.contact_radius, history)
    }
    fn elastic_energy(&self, input: &TangentialInput<'_>, history: &[f64]) -> f64 {
        let s = self.multiplier * 8.0 * input.pair.g_star * input.normal.contact_radius;
        0.5 * s * (history[0] * history[0] + history[1] * history[1] + history[2] * history[2])
    }
}

const PARAMS: &[ParamSpec] = &[
    ParamSpec::number(
        "surface_energy_j_m2",
        "J/m^2",
        "surface energy Delta_gamma: f_min = 1.5 pi Delta_gamma a_p with a_p the intersection radius at the plastic overlap (about sqrt(2 R* delta_p))",
    )
    .at_least(0.0)
    .default(0.0),
    ParamSpec::number("plasticity_ratio", "-", "plasticity ratio lambda_p = 1 - k1/k2 (0 is elastic)").at_least(0.0).below(1.0).default(0.5),
    ParamSpec::number_or("exponent", "-", "exponent n of the loading and unloading branches: 1.5 (Hertz-like) or 1 (linear)", 1.0, 1.5, 1.5),
    ParamSpec::number("adhesion_exponent", "-", "exponent chi of the adhesive branch -k_adh delta^chi").at_least(1.0).at_most(10.0).default(1.5),
    ParamSpec::number("constant_pull_off_n", "N", "magnitude of the constant attraction f0 (f0 = -value) while in contact").at_least(0.0).default(0.0),
    ParamSpec::flag(
        "coulomb_includes_adhesion",
        "the Coulomb limit is mu |F_n + 2 F_po| with F_po the largest adhesive force (true), or mu |F_n| (false)",
        true,
    ),
];

const LINEAR_PARAMS: &[ParamSpec] =
    &[ParamSpec::number("plasticity_ratio", "-", "plasticity ratio lambda_p = 1 - k1/k2 (restitution sqrt(1 - lambda_p) without a dashpot)")
        .at_least(0.0)
        .below(1.0)
        .default(0.5)];

const SCALED_PARAMS: &[ParamSpec] =
    &[ParamSpec::number("stiffness_multiplier", "-", "multiplier on the Mindlin stiffness 8 G* a (EEPA: 0.3 to 1)").above(0.0).at_most(10.0).default(1.0)];

pub(crate) fn make(p: &Params) -> Result<Eepa> {
    let exponent = p.number("exponent");
    if exponent != 1.0 && exponent != 1.5 {
        return Err(CoreError::config(format!("normal `eepa`: exponent must be 1.5 or 1, not {exponent}")));
    }
    Ok(Eepa {
        surface_energy: p.number("surface_energy_j_m2"),
        plasticity_ratio: p.number("plasticity_ratio"),
        exponent,
        adhesion_exponent: p.number("adhesion_exponent"),
        constant_pull_off: p.number("constant_pull_off_n"),
        coulomb_includes_adhesion: p.flag("coulomb_includes_adhesion"),
    })
}
fn build(p: &Params) -> Result<Arc<dyn NormalModel>> {
    Ok(Arc::new(make(p)?))
}

/// Walton and Braun's linear hysteretic spring: `eepa` with n = 1 and no adhesion.
pub fn linear_hysteretic(plasticity_ratio: f64) -> Eepa {
    Eepa { surface_energy: 0.0, plasticity_ratio, exponent: 1.0, adhesion_exponent: 1.5, constant_pull_off: 0.0, coulomb_includes_adhesion: false }
}

pub(crate) fn make_linear(p: &Params) -> Result<Eepa> {
    Ok(linear_hysteretic(p.number("plasticity_ratio")))
}
fn build_linear(p: &Params) -> Result<Arc<dyn NormalModel>> {
    Ok(Arc::new(make_linear(p)?))
}

pub(crate) fn make_scaled(p: &Params) -> Result<MindlinScaled> {
    Ok(MindlinScaled { multiplier: p.number("stiffness_multiplier") })
}
fn build_scaled(p: &Params) -> Result<Arc<dyn TangentialModel>> {
    Ok(Arc::new(make_scaled(p)?))
}

inventory::submit! {
    Registration {
        name: "eepa",
        description: "EEPA elasto-plastic adhesion (Thakur et al. 2014): loading k1, unloading k2 = k1/(1-lambda_p), adhesive branch from the surface energy at the plastic overlap, constant pull-off f0",
        params: PARAMS,
        builder: StaticBuilder::Normal(build),
    }
}
inventory::submit! {
    Registration {
        name: "linear_hysteretic",
        description: "Walton-Braun linear hysteretic spring (thesis section 8): eepa with n = 1, no adhesion; k1 = 2 E' R*, k2 = k1/(1-lambda_p)",
        params: LINEAR_PARAMS,
        builder: StaticBuilder::Normal(build_linear),
    }
}
inventory::submit! {
    Registration {
        name: "mindlin_scaled",
        description: "Mindlin no-slip tangential spring times a multiplier, S_t = m 8 G* a, with Coulomb limit (EEPA's tangential stiffness multiplier)",
        params: SCALED_PARAMS,
        builder: StaticBuilder::Tangential(build_scaled),
    }
}
