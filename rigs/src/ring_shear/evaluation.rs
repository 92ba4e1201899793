//! Ring shear test evaluation (Schulze; ASTM D6773) and the post-processing of shear series.
//!
//! # Yield locus and Mohr circles
//!
//! [`evaluate_locus`] takes the pre-shear (steady-state) point and the shear (incipient failure)
//! points of one pre-shear level and returns the Schulze evaluation:
//!
//! - the linearized yield locus `tau = tau_c + sigma tan(phi_lin)`, a least-squares line through
//!   the shear points only ([`LocusFit::ShearPointsOnly`], Schulze's convention and the default)
//!   or also through the pre-shear point ([`LocusFit::WithPreShear`], the thesis's convention), with
//!   its coefficient of determination R^2;
//! - the unconfined yield strength `f_c = 2 tau_c (1 + sin phi) / cos phi` (the Mohr circle through
//!   the origin tangent to the locus);
//! - the major consolidation stress `sigma_1` (and `sigma_2`) of the Mohr circle through the
//!   pre-shear point tangent to the locus, the smaller of the two such circles (the pre-shear point
//!   lies on its right-hand side, as in Schulze's construction);
//! - `sin(phi_e) = (sigma_1 - sigma_2) / (sigma_1 + sigma_2)`, `phi_sf = atan(tau_pre / sigma_pre)`,
//!   `ff_c = sigma_1 / f_c` with Jenike's [`FlowClass`], and `ff_rho = ff_c rho_b / 1000 kg/m^3`.
//!
//! The consolidation circle is computed in the unshifted axis, which is the closed form of
//! `contact-models.md` (`s = sigma_pre + tau_c / tan phi`, centre `c' = (s - sqrt(s^2 - cos^2 phi
//! (s^2 + tau_pre^2))) / cos^2 phi`, `sigma_1,2 = c' (1 +- sin phi) - tau_c / tan phi`) translated
//! by `tau_c / tan phi`, so that it stays exact as `phi -> 0`: with `tau_L = tau_c + sigma_pre tan
//! phi` (the locus at `sigma_pre`), the centre is
//! `sigma_m = (B - sqrt(D)) / cos^2 phi`, `B = sigma_pre + tau_c sin phi cos phi`,
//! `D = cos^2 phi (tau_L - tau_pre)(tau_L + tau_pre)` (the same discriminant as the closed form's
//! `s^2 - cos^2 phi (s^2 + tau_pre^2)`), the radius `R = sigma_m sin phi + tau_c cos phi`, and
//! `sigma_1,2 = sigma_m +- R`.
//!
//! A pre-shear point above the extended locus (`tau_pre > tau_L`) makes `D < 0`: no circle through
//! it touches the locus, and [`LocusError::PreShearAboveLocus`] says so. A point that is on the
//! locus up to rounding, `(tau_L^2 - tau_pre^2) / (tau_L^2 + tau_pre^2) >= -1e-12`
//! ([`DISCRIMINANT_ROUNDING`]), is clamped to `D = 0` (the circle touches the locus at the
//! pre-shear point) and flagged in [`LocusEvaluation::discriminant_clamped`].
//!
//! # Series post-processing
//!
//! Every window and span is expressed in wall travel (the abscissa the caller passes, any length
//! unit, metres in this crate), never in samples or time, so the wall speed and the output rate can
//! change without changing the result:
//!
//! - [`window_mean`]: a trailing, travel-weighted moving average (the trapezoidal integral of the
//!   series over the last `window_travel` of travel, divided by that travel);
//! - [`steady_state`]: the travel-weighted mean over the last `last_travel`, converged when the
//!   smoothed series stays within a relative tolerance of that mean over that span;
//! - [`failure_peak`]: the running maximum of the smoothed series up to its first drop by
//!   `drop_fraction` of the maximum (Schulze's tester stops shearing at that drop);
//! - [`dilatancy_angle_deg`]: `psi_max = atan(max d(rise)/d(travel))` from the slope of the top
//!   plate's rise smoothed over a travel window (Bolton; thesis Eq. 6.4).

use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;

/// The relative size of a negative discriminant that is treated as rounding and clamped to zero:
/// `(tau_L^2 - tau_pre^2) / (tau_L^2 + tau_pre^2) >= -DISCRIMINANT_ROUNDING`.
pub const DISCRIMINANT_ROUNDING: f64 = 1e-12;

/// The thesis's window mean (1 s at 3 mm/s, 100 samples), as wall travel in metres.
pub const DEFAULT_WINDOW_TRAVEL_M: f64 = 3e-3;
/// The thesis's steady-state span (the last 2 s at 3 mm/s), as wall travel in metres.
pub const DEFAULT_STEADY_TRAVEL_M: f64 = 6e-3;
/// The thesis's steady-state convergence tolerance (relative).
pub const DEFAULT_STEADY_TOLERANCE: f64 = 0.05;
/// The default relative drop after the maximum that marks a failure peak.
pub const DEFAULT_DROP_FRACTION: f64 = 0.02;

/// A point of the (sigma, tau) plane, in Pa.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StressPoint {
    pub sigma_pa: f64,
    pub tau_pa: f64,
}

impl StressPoint {
    pub fn new(sigma_pa: f64, tau_pa: f64) -> Self {
        StressPoint { sigma_pa, tau_pa }
    }
}

/// Which points the linearized yield locus is fitted through.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LocusFit {
    /// Schulze's convention (RST-CONTROL, ASTM D6773): the shear points only.
    #[default]
    ShearPointsOnly,
    /// The thesis's convention: the shear points and the pre-shear (steady-state) point.
    WithPreShear,
}

/// Jenike's flowability classes of the flow function `ff_c = sigma_1 / f_c`.
///
/// Each class includes its lower bound: `ff_c < 1` not flowing, `1 <= ff_c < 2` very cohesive,
/// `2 <= ff_c < 4` cohesive, `4 <= ff_c < 10` easy-flowing, `ff_c >= 10` free-flowing (an infinite
/// `ff_c`, from `f_c <= 0`, is free-flowing; NaN is not flowing).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FlowClass {
    NotFlowing,
    VeryCohesive,
    Cohesive,
    EasyFlowing,
    FreeFlowing,
}

impl FlowClass {
    /// The class of a flow function value (see the type's documentation for the bounds).
    pub fn from_ff_c(ff_c: f64) -> Self {
        if ff_c >= 10.0 {
            FlowClass::FreeFlowing
        } else if ff_c >= 4.0 {
            FlowClass::EasyFlowing
        } else if ff_c >= 2.0 {
            FlowClass::Cohesive
        } else if ff_c >= 1.0 {
            FlowClass::VeryCohesive
        } else {
            FlowClass::NotFlowing
        }
    }
}

impl fmt::Display for FlowClass {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(match self {
            FlowClass::NotFlowing => "not flowing",
            FlowClass::VeryCohesive => "very cohesive",
            FlowClass::Cohesive => "cohesive",
            FlowClass::EasyFlowing => "easy-flowing",
            FlowClass::FreeFlowing => "free-flowing",
        })
    }
}

/// The Schulze evaluation of one pre-shear level. Stresses in Pa, angles in degrees.
///
/// `ff_c` is infinite when `f_c <= 0` (no cohesion; serde_json writes it as `null`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LocusEvaluation {
    /// The points the locus was fitted through.
    pub fit: LocusFit,
    /// The pre-shear (steady-state) point.
    pub sigma_pre_pa: f64,
    pub tau_pre_pa: f64,
    /// Number of points in the least-squares fit.
    pub n_fit_points: usize,
    /// Slope angle of the linearized yield locus.
    pub phi_lin_deg: f64,
    /// Intercept tau_c of the linearized yield locus (the bulk cohesion).
    pub cohesion_pa: f64,
    /// Coefficient of determination of the fit (1 when the fitted taus are all equal).
    pub r_squared: f64,
    /// Unconfined yield strength.
    pub f_c_pa: f64,
    /// Major and minor principal stresses of the consolidation Mohr circle.
    pub sigma_1_pa: f64,
    pub sigma_2_pa: f64,
    /// Flow function sigma_1 / f_c and Jenike's class.
    pub ff_c: f64,
    pub flow_class: FlowClass,
    /// Effective angle of internal friction.
    pub phi_e_deg: f64,
    /// Angle of internal friction at steady-state flow, atan(tau_pre / sigma_pre).
    pub phi_sf_deg: f64,
    pub bulk_density_kg_m3: Option<f64>,
    /// Relative flow function ff_c rho_b / (1000 kg/m^3), when the bulk density is given.
    pub ff_rho: Option<f64>,
    /// True when a rounding-level negative discriminant was clamped to zero.
    pub discriminant_clamped: bool,
}

impl LocusEvaluation {
    /// The Mohr circle of the major consolidation stress.
    pub fn consolidation_circle(&self) -> MohrCircle {
        MohrCircle { centre_pa: 0.5 * (self.sigma_1_pa + self.sigma_2_pa), radius_pa: 0.5 * (self.sigma_1_pa - self.sigma_2_pa) }
    }
    /// The Mohr circle of the unconfined yield strength (through the origin).
    pub fn unconfined_circle(&self) -> MohrCircle {
        MohrCircle { centre_pa: 0.5 * self.f_c_pa, radius_pa: 0.5 * self.f_c_pa }
    }
}

/// A Mohr circle on the sigma axis.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MohrCircle {
    pub centre_pa: f64,
    pub radius_pa: f64,
}

impl MohrCircle {
    pub fn sigma_1_pa(&self) -> f64 {
        self.centre_pa + self.radius_pa
    }
    pub fn sigma_2_pa(&self) -> f64 {
        self.centre_pa - self.radius_pa
    }
}

/// Why a yield locus could not be evaluated. Every message names the fix.
#[derive(Clone, Debug, PartialEq)]
pub enum LocusError {
    /// Fewer than two shear points.
    TooFewShearPoints { n: usize },
    /// A NaN or infinite input.
    NonFinite { what: String, value: f64 },
    /// A stress or density that must be positive is not.
    NonPositive { what: String, value: f64 },
    /// A shear point at a normal stress not below the pre-shear normal stress.
    ShearNotBelowPreShear { index: usize, sigma_pa: f64, sigma_pre_pa: f64 },
    /// Every point of the fit at the same normal stress: no line.
    DegenerateNormalStresses { sigma_pa: f64 },
    /// The fitted locus slopes downwards.
    NegativeSlope { phi_lin_deg: f64, cohesion_pa: f64 },
    /// The pre-shear point lies above the extended locus: no Mohr circle through it is tangent
    /// to the locus.
    PreShearAboveLocus {
        sigma_pre_pa: f64,
        tau_pre_pa: f64,
        /// The locus at sigma_pre.
        tau_locus_pa: f64,
        phi_lin_deg: f64,
        cohesion_pa: f64,
        fit: LocusFit,
    },
    /// The consolidation circle reaches into tension (sigma_2 < 0), so phi_e is undefined.
    MinorStressNotCompressive { sigma_1_pa: f64, sigma_2_pa: f64 },
}

impl fmt::Display for LocusError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LocusError::TooFewShearPoints { n } => write!(
                f,
                "{n} shear point(s): a yield locus needs at least 2 (Schulze: 3 to 5, between 0.2 and \
                 0.8 sigma_pre); add shear points"
            ),
            LocusError::NonFinite { what, value } => {
                write!(f, "{what} is {value}: give a finite number")
            }
            LocusError::NonPositive { what, value } => {
                write!(f, "{what} is {value}: it must be positive (check the sign and the units)")
            }
            LocusError::ShearNotBelowPreShear { index, sigma_pa, sigma_pre_pa } => write!(
                f,
                "shear point {} has sigma = {sigma_pa} Pa, not below the pre-shear sigma = \
                 {sigma_pre_pa} Pa: shear points are measured at lower normal stresses than the \
                 pre-shear (Schulze: 0.2 to 0.8 sigma_pre); check the points' kinds and units",
                index + 1
            ),
            LocusError::DegenerateNormalStresses { sigma_pa } => write!(
                f,
                "every point of the fit is at sigma = {sigma_pa} Pa, so no line fits them: measure \
                 the shear points at different normal stresses"
            ),
            LocusError::NegativeSlope { phi_lin_deg, cohesion_pa } => write!(
                f,
                "the fitted yield locus slopes downwards (phi_lin = {phi_lin_deg:.3} deg, tau_c = \
                 {cohesion_pa:.4} Pa): check that the sigma and tau columns are not swapped and that \
                 the shear values are failure peaks, or add shear points"
            ),
            LocusError::PreShearAboveLocus { sigma_pre_pa, tau_pre_pa, tau_locus_pa, phi_lin_deg, cohesion_pa, fit } => {
                write!(
                    f,
                    "the pre-shear point (sigma = {sigma_pre_pa} Pa, tau = {tau_pre_pa} Pa) lies \
                     above the extended yield locus (tau = {tau_locus_pa:.6} Pa there; phi_lin = \
                     {phi_lin_deg:.3} deg, tau_c = {cohesion_pa:.4} Pa), so no Mohr circle through \
                     it is tangent to the locus: check that tau_pre is the steady-state value (not \
                     a peak) and that the shear points belong to this pre-shear level"
                )?;
                if *fit == LocusFit::WithPreShear {
                    write!(
                        f,
                        ", or fit the locus through the shear points only (Schulze's convention: \
                         drop --with-preshear / use LocusFit::ShearPointsOnly)"
                    )?;
                }
                Ok(())
            }
            LocusError::MinorStressNotCompressive { sigma_1_pa, sigma_2_pa } => write!(
                f,
                "the consolidation Mohr circle (sigma_1 = {sigma_1_pa:.4} Pa) reaches into tension \
                 (sigma_2 = {sigma_2_pa:.4} Pa), so phi_e is undefined: the cohesion is too large \
                 for the pre-shear stress; check the units of the columns and the pre-shear point"
            ),
        }
    }
}

impl std::error::Error for LocusError {}

/// A least-squares line `tau = intercept + slope sigma`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct LineFit {
    /// tan(phi_lin).
    pub slope: f64,
    /// tau at sigma = 0 (the cohesion tau_c), Pa.
    pub intercept_pa: f64,
    pub phi_deg: f64,
    /// 1 - SS_res / SS_tot (1 when SS_tot = 0).
    pub r_squared: f64,
    pub n: usize,
}

fn check_finite(what: impl Fn() -> String, value: f64) -> Result<(), LocusError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(LocusError::NonFinite { what: what(), value })
    }
}

fn check_positive(what: impl Fn() -> String, value: f64) -> Result<(), LocusError> {
    check_finite(&what, value)?;
    if value > 0.0 {
        Ok(())
    } else {
        Err(LocusError::NonPositive { what: what(), value })
    }
}

/// The least-squares line through `points` (no sign checks; see [`evaluate_locus`] for those).
pub fn fit_line(points: &[StressPoint]) -> Result<LineFit, LocusError> {
    if points.len() < 2 {
        return Err(LocusError::TooFewShearPoints { n: points.len() });
    }
    for (i, p) in points.iter().enumerate() {
        check_finite(|| format!("sigma of point {}", i + 1), p.sigma_pa)?;
        check_finite(|| format!("tau of point {}", i + 1), p.tau_pa)?;
    }
    let n = points.len() as f64;
    let ms = points.iter().map(|p| p.sigma_pa).sum::<f64>() / n;
    let mt = points.iter().map(|p| p.tau_pa).sum::<f64>() / n;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points {
        let (dx, dy) = (p.sigma_pa - ms, p.tau_pa - mt);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    if sxx.is_nan() || sxx <= 0.0 {
        return Err(LocusError::DegenerateNormalStresses { sigma_pa: ms });
    }
    let slope = sxy / sxx;
    let intercept = mt - slope * ms;
    let ss_res: f64 = points
        .iter()
        .map(|p| {
            let r = p.tau_pa - (intercept + slope * p.sigma_pa);
            r * r
        })
        .sum();
    let r_squared = if syy > 0.0 { 1.0 - ss_res / syy } else { 1.0 };
    Ok(LineFit { slope, intercept_pa: intercept, phi_deg: slope.atan().to_degrees(), r_squared, n: points.len() })
}

/// Unconfined yield strength `f_c = 2 tau_c (1 + sin phi) / cos phi` of a linear locus.
pub fn unconfined_yield_strength_pa(phi_lin_deg: f64, cohesion_pa: f64) -> f64 {
    let phi = phi_lin_deg.to_radians();
    2.0 * cohesion_pa * (1.0 + phi.sin()) / phi.cos()
}

/// [`unconfined_yield_strength_pa`] of a fitted line, from its slope (the form the evaluation
/// uses): `f_c = 2 tau_c (1 + sin phi) / cos phi`, `cos phi = 1 / sqrt(1 + slope^2)`.
pub fn unconfined_yield_strength_of_line(line: &LineFit) -> f64 {
    let cos = 1.0 / (1.0 + line.slope * line.slope).sqrt();
    let sin = line.slope * cos;
    2.0 * line.intercept_pa * (1.0 + sin) / cos
}

/// The Mohr circle through `pre_shear` tangent to the locus `tau = cohesion + slope sigma`
/// (the smaller of the two), and whether a rounding-level negative discriminant was clamped.
fn consolidation_circle_slope(pre: StressPoint, slope: f64, cohesion_pa: f64) -> Result<(MohrCircle, bool), LocusError> {
    let cos = 1.0 / (1.0 + slope * slope).sqrt();
    let sin = slope * cos;
    let cos2 = cos * cos;
    let (sp, tp, c) = (pre.sigma_pa, pre.tau_pa, cohesion_pa);
    let tau_l = c + sp * slope;
    let above = || LocusError::PreShearAboveLocus {
        sigma_pre_pa: sp,
        tau_pre_pa: tp,
        tau_locus_pa: tau_l,
        phi_lin_deg: slope.atan().to_degrees(),
        cohesion_pa: c,
        fit: LocusFit::ShearPointsOnly,
    };
    if tau_l.is_nan() || tau_l <= 0.0 {
        return Err(above());
    }
    let rel = (tau_l * tau_l - tp * tp) / (tau_l * tau_l + tp * tp);
    let (disc, clamped) = if rel >= 0.0 {
        (cos2 * (tau_l - tp) * (tau_l + tp), false)
    } else if rel >= -DISCRIMINANT_ROUNDING {
        (0.0, true)
    } else {
        return Err(above());
    };
    let b = sp + c * sin * cos;
    let centre = (b - disc.max(0.0).sqrt()) / cos2;
    let radius = centre * sin + c * cos;
    Ok((MohrCircle { centre_pa: centre, radius_pa: radius }, clamped))
}

/// The Mohr circle of the major consolidation stress: through `pre_shear`, tangent to the locus
/// `tau = cohesion_pa + sigma tan(phi_lin_deg)`, the smaller of the two such circles.
/// Returns the circle and whether a rounding-level negative discriminant was clamped.
pub fn consolidation_circle(pre_shear: StressPoint, phi_lin_deg: f64, cohesion_pa: f64) -> Result<(MohrCircle, bool), LocusError> {
    check_positive(|| "the pre-shear sigma".into(), pre_shear.sigma_pa)?;
    check_positive(|| "the pre-shear tau".into(), pre_shear.tau_pa)?;
    check_finite(|| "phi_lin".into(), phi_lin_deg)?;
    check_finite(|| "the cohesion".into(), cohesion_pa)?;
    consolidation_circle_slope(pre_shear, phi_lin_deg.to_radians().tan(), cohesion_pa)
}

/// The validated linearized yield locus of one level: the input checks of [`evaluate_locus`]
/// and the least-squares line (`fit` chooses its points), without the Mohr analysis. For callers
/// that need `phi_lin` and `tau_c` even where the consolidation circle does not exist (a pre-shear
/// point above the locus, as a cohesionless DEM bed with phi_crit > phi_lin gives).
///
/// Errors: fewer than 2 shear points, a non-finite value, a non-positive stress, a shear point at
/// or above the pre-shear normal stress, all fit points at one normal stress, a negative slope.
pub fn fit_locus(pre_shear: StressPoint, shear_points: &[StressPoint], fit: LocusFit) -> Result<LineFit, LocusError> {
    check_positive(|| "the pre-shear sigma".into(), pre_shear.sigma_pa)?;
    check_positive(|| "the pre-shear tau".into(), pre_shear.tau_pa)?;
    if shear_points.len() < 2 {
        return Err(LocusError::TooFewShearPoints { n: shear_points.len() });
    }
    for (i, p) in shear_points.iter().enumerate() {
        check_positive(|| format!("sigma of shear point {}", i + 1), p.sigma_pa)?;
        check_positive(|| format!("tau of shear point {}", i + 1), p.tau_pa)?;
        if p.sigma_pa >= pre_shear.sigma_pa {
            return Err(LocusError::ShearNotBelowPreShear { index: i, sigma_pa: p.sigma_pa, sigma_pre_pa: pre_shear.sigma_pa });
        }
    }
    let line = match fit {
        LocusFit::ShearPointsOnly => fit_line(shear_points)?,
        LocusFit::WithPreShear => {
            let mut all = shear_points.to_vec();
            all.push(pre_shear);
            fit_line(&all)?
        }
    };
    if line.slope < 0.0 {
        return Err(LocusError::NegativeSlope { phi_lin_deg: line.phi_deg, cohesion_pa: line.intercept_pa });
    }
    Ok(line)
}

/// The Schulze evaluation of one pre-shear level (see the module documentation for the formulas
/// and the rounding clamp).
///
/// Errors: those of [`fit_locus`], a non-positive bulk density, a pre-shear point above the
/// extended locus ([`LocusError::PreShearAboveLocus`], which carries the fitted phi_lin and
/// tau_c), a consolidation circle reaching into tension. [`evaluate_locus_keeping_defined`]
/// keeps the evaluation in that last case with phi_e alone undefined.
pub fn evaluate_locus(
    pre_shear: StressPoint,
    shear_points: &[StressPoint],
    fit: LocusFit,
    bulk_density_kg_m3: Option<f64>,
) -> Result<LocusEvaluation, LocusError> {
    let partial = evaluate_locus_keeping_defined(pre_shear, shear_points, fit, bulk_density_kg_m3)?;
    match partial.tension {
        Some(e) => Err(e),
        None => Ok(partial.evaluation),
    }
}

/// A locus evaluation with the quantities the locus does not define named, not fatal.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PartialEvaluation {
    /// The evaluation; an undefined quantity is NaN (`null` in JSON).
    pub evaluation: LocusEvaluation,
    /// The undefined quantities by their [`LocusEvaluation`] field name (`phi_e_deg`), with the
    /// reason.
    pub undefined: std::collections::BTreeMap<String, String>,
    /// The error [`evaluate_locus`] gives for a consolidation circle reaching into tension.
    #[serde(skip)]
    pub tension: Option<LocusError>,
}

/// [`evaluate_locus`] for a caller that keeps what the locus defines: a consolidation circle
/// reaching into tension (`sigma_2 < 0`: a large cohesion at a low pre-shear stress) defines
/// phi_lin, tau_c, f_c, sigma_1, sigma_2, ff_c and phi_sf but not phi_e, whose
/// `sin(phi_e) = (sigma_1 - sigma_2) / (sigma_1 + sigma_2)` then exceeds 1: phi_e is NaN and
/// named in [`PartialEvaluation::undefined`] with the reason.
///
/// Errors: those of [`evaluate_locus`] except the circle in tension.
pub fn evaluate_locus_keeping_defined(
    pre_shear: StressPoint,
    shear_points: &[StressPoint],
    fit: LocusFit,
    bulk_density_kg_m3: Option<f64>,
) -> Result<PartialEvaluation, LocusError> {
    let line = fit_locus(pre_shear, shear_points, fit)?;
    if let Some(rho) = bulk_density_kg_m3 {
        check_positive(|| "the bulk density".into(), rho)?;
    }
    let c = line.intercept_pa;
    let (circle, clamped) = consolidation_circle_slope(pre_shear, line.slope, c).map_err(|e| match e {
        LocusError::PreShearAboveLocus { sigma_pre_pa, tau_pre_pa, tau_locus_pa, phi_lin_deg, cohesion_pa, .. } => {
            LocusError::PreShearAboveLocus { sigma_pre_pa, tau_pre_pa, tau_locus_pa, phi_lin_deg, cohesion_pa, fit }
        }
        other => other,
    })?;
    let (s1, s2) = (circle.sigma_1_pa(), circle.sigma_2_pa());
    let tension = (s2.is_nan() || s2 < 0.0).then_some(LocusError::MinorStressNotCompressive { sigma_1_pa: s1, sigma_2_pa: s2 });
    let f_c = unconfined_yield_strength_of_line(&line);
    let ff_c = if f_c > 0.0 { s1 / f_c } else { f64::INFINITY };
    let phi_e = if tension.is_some() { f64::NAN } else { ((s1 - s2) / (s1 + s2)).clamp(-1.0, 1.0).asin().to_degrees() };
    let mut undefined = std::collections::BTreeMap::new();
    if tension.is_some() {
        undefined.insert(
            "phi_e_deg".to_string(),
            format!(
                "the consolidation Mohr circle (sigma_1 = {s1:.1} Pa, sigma_2 = {s2:.1} Pa) reaches into tension, so \
                 sin(phi_e) = (sigma_1 - sigma_2) / (sigma_1 + sigma_2) = {:.4} exceeds 1: phi_e is undefined (the \
                 cohesion is large against the pre-shear stress)",
                (s1 - s2) / (s1 + s2)
            ),
        );
    }
    let evaluation = LocusEvaluation {
        fit,
        sigma_pre_pa: pre_shear.sigma_pa,
        tau_pre_pa: pre_shear.tau_pa,
        n_fit_points: line.n,
        phi_lin_deg: line.phi_deg,
        cohesion_pa: c,
        r_squared: line.r_squared,
        f_c_pa: f_c,
        sigma_1_pa: s1,
        sigma_2_pa: s2,
        ff_c,
        flow_class: FlowClass::from_ff_c(ff_c),
        phi_e_deg: phi_e,
        phi_sf_deg: steady_state_flow_angle_deg(pre_shear),
        bulk_density_kg_m3,
        ff_rho: bulk_density_kg_m3.map(|rho| ff_c * rho / 1000.0),
        discriminant_clamped: clamped,
    };
    Ok(PartialEvaluation { evaluation, undefined, tension })
}

/// The angle of internal friction at steady-state flow, `phi_sf = atan(tau_pre / sigma_pre)`
/// (Schulze; contact-models.md): the slope of the line from the origin through the pre-shear
/// point. It needs the pre-shear point alone (no locus).
pub fn steady_state_flow_angle_deg(pre_shear: StressPoint) -> f64 {
    (pre_shear.tau_pa / pre_shear.sigma_pa).atan().to_degrees()
}

/// The critical state angle of internal friction, thesis Eq. 2.1: `atan(tau_ss / sigma_end)` in
/// degrees (NaN unless `sigma_end_pa > 0`).
pub fn critical_state_angle_deg(tau_ss_pa: f64, sigma_end_pa: f64) -> f64 {
    if sigma_end_pa > 0.0 {
        (tau_ss_pa / sigma_end_pa).atan().to_degrees()
    } else {
        f64::NAN
    }
}

// ---------------------------------------------------------------------------------------------
// Series post-processing, in wall travel.

/// Why a series could not be processed.
#[derive(Clone, Debug, PartialEq)]
pub enum SeriesError {
    /// The travel and value slices differ in length.
    LengthMismatch { travel: usize, values: usize },
    /// No samples.
    Empty,
    /// A NaN or infinite sample.
    NonFinite { what: &'static str, index: usize, value: f64 },
    /// The travel goes backwards (it must be non-decreasing: the accumulated wall travel).
    TravelDecreasing { index: usize, previous: f64, value: f64 },
    /// A window, span, tolerance or fraction out of its range.
    BadParameter { name: &'static str, value: f64, expected: &'static str },
    /// The series covers less travel than the evaluation needs.
    TooShort { what: &'static str, travel: f64, needed: f64 },
}

impl fmt::Display for SeriesError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SeriesError::LengthMismatch { travel, values } => write!(f, "{travel} travel samples but {values} values: pass one travel per sample"),
            SeriesError::Empty => {
                write!(f, "the series is empty: record samples before evaluating")
            }
            SeriesError::NonFinite { what, index, value } => write!(
                f,
                "{what} sample {index} is {value}: the simulation produced a non-finite value \
                 (check for a blow-up) or the series is corrupt"
            ),
            SeriesError::TravelDecreasing { index, previous, value } => write!(
                f,
                "travel decreases at sample {index} ({previous} -> {value}): pass the accumulated \
                 wall travel (non-decreasing), not the periodic position"
            ),
            SeriesError::BadParameter { name, value, expected } => {
                write!(f, "{name} = {value}: expected {expected}")
            }
            SeriesError::TooShort { what, travel, needed } => write!(
                f,
                "the series covers {travel} of travel but {what} needs {needed}: shear for longer \
                 or shorten the window"
            ),
        }
    }
}

impl std::error::Error for SeriesError {}

fn check_series(x: &[f64], y: &[f64], y_name: &'static str) -> Result<(), SeriesError> {
    if x.len() != y.len() {
        return Err(SeriesError::LengthMismatch { travel: x.len(), values: y.len() });
    }
    if x.is_empty() {
        return Err(SeriesError::Empty);
    }
    for i in 0..x.len() {
        if !x[i].is_finite() {
            return Err(SeriesError::NonFinite { what: "travel", index: i, value: x[i] });
        }
        if !y[i].is_finite() {
            return Err(SeriesError::NonFinite { what: y_name, index: i, value: y[i] });
        }
        if i > 0 && x[i] < x[i - 1] {
            return Err(SeriesError::TravelDecreasing { index: i, previous: x[i - 1], value: x[i] });
        }
    }
    Ok(())
}

fn check_positive_param(name: &'static str, value: f64) -> Result<(), SeriesError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SeriesError::BadParameter { name, value, expected: "a positive finite travel" })
    }
}

/// Cumulative trapezoidal integral of y over x.
fn cumulative_integral(x: &[f64], y: &[f64]) -> Vec<f64> {
    let mut cum = Vec::with_capacity(x.len());
    let mut acc = 0.0;
    cum.push(0.0);
    for i in 1..x.len() {
        acc += 0.5 * (y[i] + y[i - 1]) * (x[i] - x[i - 1]);
        cum.push(acc);
    }
    cum
}

/// The integral of the piecewise-linear series from `x[0]` to `a`, for `x[j] <= a < x[j+1]`.
fn integral_to(x: &[f64], y: &[f64], cum: &[f64], j: usize, a: f64) -> f64 {
    if j + 1 >= x.len() || a <= x[j] {
        return cum[j];
    }
    let h = x[j + 1] - x[j];
    let ya = y[j] + (y[j + 1] - y[j]) * (a - x[j]) / h;
    cum[j] + 0.5 * (y[j] + ya) * (a - x[j])
}

/// [`window_mean`] with the input checks as an error instead of a panic.
pub fn try_window_mean(x_travel: &[f64], y: &[f64], window_travel: f64) -> Result<Vec<f64>, SeriesError> {
    check_series(x_travel, y, "value")?;
    check_positive_param("window_travel", window_travel)?;
    let (x, n) = (x_travel, x_travel.len());
    let cum = cumulative_integral(x, y);
    let mut out = Vec::with_capacity(n);
    let mut j = 0usize;
    let mut start_sum = 0.0;
    for i in 0..n {
        let a = x[i] - window_travel;
        if a <= x[0] {
            let len = x[i] - x[0];
            if len > 0.0 {
                out.push(cum[i] / len);
            } else {
                // No travel yet (the first sample, or a wall that has not moved): the sample mean.
                start_sum += y[i];
                out.push(start_sum / (i + 1) as f64);
            }
        } else {
            while j + 1 < i && x[j + 1] <= a {
                j += 1;
            }
            out.push((cum[i] - integral_to(x, y, &cum, j, a)) / window_travel);
        }
    }
    Ok(out)
}

/// Trailing, travel-weighted moving average: sample `i` becomes the mean of the piecewise-linear
/// series over the travel `[x_i - window_travel, x_i]` (its trapezoidal integral divided by
/// `window_travel`), so that the result does not depend on the sampling density or on the wall
/// speed. Near the start the window is shortened to `[x_0, x_i]`; where no travel has accumulated
/// yet (`x_i = x_0`) the value is the mean of the samples so far.
///
/// # Panics
/// On invalid input (mismatched lengths, an empty or non-finite series, decreasing travel, a
/// non-positive window); [`try_window_mean`] returns these as errors.
pub fn window_mean(x_travel: &[f64], y: &[f64], window_travel: f64) -> Vec<f64> {
    match try_window_mean(x_travel, y, window_travel) {
        Ok(v) => v,
        Err(e) => panic!("window_mean: {e}"),
    }
}

/// The steady state of a series (see [`steady_state`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SteadyState {
    /// Travel-weighted mean of the raw series over the span.
    pub mean: f64,
    /// Whether the smoothed series stays within the tolerance of `mean` over the span.
    pub converged: bool,
    /// max |smoothed - mean| / |mean| over the span's samples.
    pub max_relative_deviation: f64,
    /// (last smoothed - first smoothed) / |mean| over the span (a drift indicator).
    pub relative_drift: f64,
    /// The span, in travel.
    pub start_travel: f64,
    pub end_travel: f64,
    /// Samples in the span.
    pub samples: usize,
}

/// The steady-state value of a series: the travel-weighted mean of the raw series over the last
/// `last_travel` of travel, `[x_end - last_travel, x_end]`. Converged when every sample of the
/// smoothed series ([`window_mean`] over `window_travel`) inside that span lies within
/// `tolerance` (relative, e.g. 0.05) of that mean. Errors if the series covers less than
/// `last_travel` (the smoothing windows at the span's start are full when it covers at least
/// `last_travel + window_travel`).
pub fn steady_state(x_travel: &[f64], y: &[f64], window_travel: f64, last_travel: f64, tolerance: f64) -> Result<SteadyState, SeriesError> {
    check_series(x_travel, y, "value")?;
    check_positive_param("window_travel", window_travel)?;
    check_positive_param("last_travel", last_travel)?;
    if !(tolerance.is_finite() && tolerance > 0.0) {
        return Err(SeriesError::BadParameter { name: "tolerance", value: tolerance, expected: "a positive relative tolerance (e.g. 0.05)" });
    }
    let x = x_travel;
    let n = x.len();
    let (x0, xe) = (x[0], x[n - 1]);
    let covered = xe - x0;
    // Tolerate rounding in accumulated travel.
    if covered < last_travel * (1.0 - 1e-9) {
        return Err(SeriesError::TooShort { what: "the steady-state span", travel: covered, needed: last_travel });
    }
    let a = (xe - last_travel).max(x0);
    let smooth = try_window_mean(x, y, window_travel)?;
    let cum = cumulative_integral(x, y);
    // j with x[j] <= a < x[j+1] (or the last index).
    let j = match x.partition_point(|&v| v <= a) {
        0 => 0,
        p => p - 1,
    };
    let len = xe - a;
    let mean = if len > 0.0 { (cum[n - 1] - integral_to(x, y, &cum, j, a)) / len } else { y[n - 1] };
    let first = x.partition_point(|&v| v < a);
    let span = &smooth[first..];
    let scale = mean.abs();
    let rel = |d: f64| {
        if scale > 0.0 {
            d / scale
        } else if d == 0.0 {
            0.0
        } else {
            f64::INFINITY
        }
    };
    let max_dev = span.iter().map(|s| (s - mean).abs()).fold(0.0, f64::max);
    let max_relative_deviation = rel(max_dev);
    let drift = span.last().unwrap() - span.first().unwrap();
    Ok(SteadyState {
        mean,
        converged: max_relative_deviation <= tolerance,
        max_relative_deviation,
        relative_drift: if scale > 0.0 { drift / scale } else { rel(drift.abs()) },
        start_travel: a,
        end_travel: xe,
        samples: span.len(),
    })
}

/// A failure peak (see [`failure_peak`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Peak {
    /// The peak of the smoothed series (Pa when the series is a stress).
    pub tau_pa: f64,
    /// The travel of the sample where the smoothed series peaks (the end of its trailing window,
    /// so about half a window after the raw peak).
    pub travel_m: f64,
    /// The sample index.
    pub index: usize,
    /// True when the smoothed series dropped by `drop_fraction` after the peak (failure
    /// detected); false when it never did and `tau_pa` is the maximum of the whole series.
    pub dropped: bool,
}

/// The failure peak of a shear-to-failure series. Rule: smooth with [`window_mean`] over
/// `window_travel`; consider only samples whose trailing window is full (`x_i - x_0 >=
/// window_travel`); scan forward keeping the running maximum; the first sample at which the
/// smoothed series has fallen to `max - drop_fraction |max|` or below ends the scan, and the
/// running maximum is the failure peak (`dropped = true`), as Schulze's tester stops at the drop.
/// If no such drop occurs, the maximum of the considered samples is returned with
/// `dropped = false`. Errors if the series covers less than one window.
pub fn failure_peak(x_travel: &[f64], y: &[f64], window_travel: f64, drop_fraction: f64) -> Result<Peak, SeriesError> {
    check_series(x_travel, y, "value")?;
    check_positive_param("window_travel", window_travel)?;
    if !(drop_fraction > 0.0 && drop_fraction < 1.0) {
        return Err(SeriesError::BadParameter { name: "drop_fraction", value: drop_fraction, expected: "a fraction in (0, 1), e.g. 0.02" });
    }
    let x = x_travel;
    let x0 = x[0];
    let full = window_travel * (1.0 - 1e-9);
    let Some(first) = x.iter().position(|&v| v - x0 >= full) else {
        return Err(SeriesError::TooShort { what: "one full smoothing window", travel: x[x.len() - 1] - x0, needed: window_travel });
    };
    let smooth = try_window_mean(x, y, window_travel)?;
    let mut best = first;
    for i in first..x.len() {
        if smooth[i] > smooth[best] {
            best = i;
        } else if smooth[best] - smooth[i] >= drop_fraction * smooth[best].abs() {
            return Ok(Peak { tau_pa: smooth[best], travel_m: x[best], index: best, dropped: true });
        }
    }
    Ok(Peak { tau_pa: smooth[best], travel_m: x[best], index: best, dropped: false })
}

/// The maximum dilatancy of a shear series (see [`dilatancy_angle_deg`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Dilatancy {
    /// atan of the largest slope, degrees (negative when the bed only contracts).
    pub psi_max_deg: f64,
    /// The largest smoothed slope d(rise)/d(travel).
    pub max_slope: f64,
    /// The travel at the centre of the window of the largest slope.
    pub travel_m: f64,
}

/// [`dilatancy_angle_deg`] with the slope and the travel where it occurs.
pub fn dilatancy(travel: &[f64], rise: &[f64], window_travel: f64) -> Result<Dilatancy, SeriesError> {
    check_series(travel, rise, "rise")?;
    check_positive_param("window_travel", window_travel)?;
    let (x, y, n) = (travel, rise, travel.len());
    let x0 = x[0];
    let cum = cumulative_integral(x, y);
    // The integral of the piecewise-linear rise from x0 to a (x0 <= a <= x_end).
    let integral = |a: f64| {
        let j = match x.partition_point(|&v| v <= a) {
            0 => 0,
            p => p - 1,
        };
        integral_to(x, y, &cum, j, a)
    };
    let h = 0.5 * window_travel;
    let full = window_travel * (1.0 - 1e-9);
    let mut best: Option<Dilatancy> = None;
    for i in 0..n {
        if x[i] - x0 < full {
            continue;
        }
        let (a, m) = ((x[i] - window_travel).max(x0), x[i] - h);
        // The difference of the two half-window means, over the distance of their centres.
        let slope = (cum[i] - 2.0 * integral(m) + integral(a)) / (h * h);
        if !matches!(best, Some(d) if d.max_slope >= slope) {
            best = Some(Dilatancy { psi_max_deg: slope.atan().to_degrees(), max_slope: slope, travel_m: m });
        }
    }
    best.ok_or(SeriesError::TooShort { what: "one full slope window", travel: x[n - 1] - x0, needed: window_travel })
}

/// The maximum dilatancy angle psi_max (Bolton 1986; thesis Eq. 6.4) in degrees, from the top
/// plate's rise against the shear travel (both in the same length unit). The slope at travel `x`
/// is the difference of the travel-weighted means of the rise over `[x - w, x - w/2]` and
/// `[x - w/2, x]` divided by `w/2`, the distance between their centres (`w = window_travel`;
/// only windows inside the series): the derivative of the rise smoothed with a triangular kernel
/// of width `w`, exact for a linear rise and independent of the sample density. `psi_max =
/// atan(max slope)`.
pub fn dilatancy_angle_deg(travel: &[f64], rise: &[f64], window_travel: f64) -> Result<f64, SeriesError> {
    dilatancy(travel, rise, window_travel).map(|d| d.psi_max_deg)
}

// ---------------------------------------------------------------------------------------------
// Plot.

/// Points of the upper half of a Mohr circle, in kPa.
fn half_circle_kpa(circle: MohrCircle) -> (Vec<f64>, Vec<f64>) {
    let k = 180;
    (0..=k)
        .map(|i| {
            let t = std::f64::consts::PI * i as f64 / k as f64;
            ((circle.centre_pa + circle.radius_pa * t.cos()) / 1000.0, circle.radius_pa * t.sin() / 1000.0)
        })
        .unzip()
}

/// The yield locus plot as an SVG document (axes in kPa): the shear points, the pre-shear point,
/// the linearized locus (solid up to the consolidation circle's tangent point, dashed beyond), the
/// unconfined yield strength circle (through 0) and the major consolidation circle (through the
/// pre-shear point).
pub fn locus_svg(pre_shear: StressPoint, shear_points: &[StressPoint], eval: &LocusEvaluation) -> demcal_plot::Figure {
    use demcal_plot::{Plot, Style};
    let title =
        format!("Yield locus: phi_lin = {:.1} deg, c = {:.3} kPa, ff_c = {:.2} ({})", eval.phi_lin_deg, eval.cohesion_pa / 1000.0, eval.ff_c, eval.flow_class);
    let mut p = Plot::new(&title, "normal stress sigma (kPa)", "shear stress tau (kPa)");
    let slope = eval.phi_lin_deg.to_radians().tan();
    let big = eval.consolidation_circle();
    let small = eval.unconfined_circle();
    let sin = eval.phi_lin_deg.to_radians().sin();
    let sigma_tangent = big.centre_pa - big.radius_pa * sin;
    let x_hi_pa = [eval.sigma_1_pa, pre_shear.sigma_pa].into_iter().chain(shear_points.iter().map(|q| q.sigma_pa)).fold(0.0, f64::max) * 1.08;
    let x_hi = x_hi_pa / 1000.0;
    let tau_at = |s_pa: f64| (eval.cohesion_pa + slope * s_pa) / 1000.0;
    let solid_end = sigma_tangent.max(shear_points.iter().map(|q| q.sigma_pa).fold(0.0, f64::max));
    // Equal scales on both axes (circles look round): the plot area is 550 x 352 px by default.
    let y_data = [tau_at(solid_end), pre_shear.tau_pa / 1000.0, big.radius_pa / 1000.0]
        .into_iter()
        .chain(shear_points.iter().map(|q| q.tau_pa / 1000.0))
        .fold(0.0, f64::max)
        * 1.08;
    let y_hi = (x_hi * 352.0 / 550.0).max(y_data);
    p.equal_aspect = true;
    p.x_range(0.0, x_hi).y_range(0.0, y_hi);
    p.line(&[0.0, solid_end / 1000.0], &[tau_at(0.0), tau_at(solid_end)], Style::color(0), Some("linearized yield locus"));
    p.line(&[solid_end / 1000.0, x_hi], &[tau_at(solid_end), tau_at(x_hi_pa)], Style::color(0).dashed(), None);
    if eval.f_c_pa > 0.0 {
        let (x, y) = half_circle_kpa(small);
        p.line(&x, &y, Style::color(2), Some("unconfined (f_c)"));
        // Labels inside the circles, above the sigma axis (text is left-anchored and clipped).
        p.text((small.centre_pa - 0.35 * small.radius_pa) / 1000.0, 0.03 * y_hi, &format!("f_c = {:.3}", eval.f_c_pa / 1000.0));
    }
    let (x, y) = half_circle_kpa(big);
    p.line(&x, &y, Style::color(1), Some("consolidation (sigma_1)"));
    p.text((big.centre_pa + 0.1 * big.radius_pa) / 1000.0, 0.03 * y_hi, &format!("sigma_1 = {:.3}", eval.sigma_1_pa / 1000.0));
    scatter_stress_points(&mut p, pre_shear, shear_points);
    p.into()
}

/// The measured points of a locus figure: the shear points and the pre-shear point, in kPa.
fn scatter_stress_points(p: &mut demcal_plot::Plot, pre_shear: StressPoint, shear_points: &[StressPoint]) {
    use demcal_plot::Style;
    let sx: Vec<f64> = shear_points.iter().map(|q| q.sigma_pa / 1000.0).collect();
    let sy: Vec<f64> = shear_points.iter().map(|q| q.tau_pa / 1000.0).collect();
    p.scatter(&sx, &sy, Style::color(7), Some("shear points"));
    let mut pre_style = Style::color(1);
    pre_style.radius = 4.5;
    p.scatter(&[pre_shear.sigma_pa / 1000.0], &[pre_shear.tau_pa / 1000.0], pre_style, Some("pre-shear point"));
}

/// The yield locus without Mohr circles, where none through the pre-shear point is tangent to
/// the locus (the pre-shear point lies above the extended line, as in a bed of little cohesion
/// whose phi_crit exceeds phi_inc): the shear points, the fitted line (Eq. 2.4's linearized
/// locus) and the pre-shear point, so that such a run is still seen.
pub fn locus_line_svg(pre_shear: StressPoint, shear_points: &[StressPoint], line: &LineFit) -> demcal_plot::Figure {
    use demcal_plot::{Plot, Style};
    let title =
        format!("Yield locus: phi_lin = {:.1} deg, c = {:.3} kPa (no Mohr circle: pre-shear point above the locus)", line.phi_deg, line.intercept_pa / 1000.0);
    let mut p = Plot::new(&title, "normal stress sigma (kPa)", "shear stress tau (kPa)");
    let x_hi_pa = std::iter::once(pre_shear.sigma_pa).chain(shear_points.iter().map(|q| q.sigma_pa)).fold(0.0, f64::max) * 1.08;
    let tau_at = |s_pa: f64| (line.intercept_pa + line.slope * s_pa) / 1000.0;
    let solid_end = shear_points.iter().map(|q| q.sigma_pa).fold(0.0, f64::max);
    let y_hi = [tau_at(x_hi_pa), pre_shear.tau_pa / 1000.0].into_iter().chain(shear_points.iter().map(|q| q.tau_pa / 1000.0)).fold(0.0, f64::max) * 1.08;
    p.x_range(0.0, x_hi_pa / 1000.0).y_range(0.0, y_hi);
    p.line(&[0.0, solid_end / 1000.0], &[tau_at(0.0).max(0.0), tau_at(solid_end)], Style::color(0), Some("linearized yield locus"));
    p.line(&[solid_end / 1000.0, x_hi_pa / 1000.0], &[tau_at(solid_end), tau_at(x_hi_pa)], Style::color(0).dashed(), None);
    scatter_stress_points(&mut p, pre_shear, shear_points);
    p.into()
}

/// Writes [`locus_svg`] as `path` (`.svg`) and beside it as `.png`, each atomically (a temporary
/// file in the same folder, then a rename).
pub fn write_locus_svg(path: &Path, pre_shear: StressPoint, shear_points: &[StressPoint], eval: &LocusEvaluation) -> demcal_core::Result<()> {
    locus_svg(pre_shear, shear_points, eval).write(path)
}
