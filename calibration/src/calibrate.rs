//! The calibration of thesis section 6.3: find the material parameters (mu, gamma_star) at
//! which the response models match the measurements at one sigma_end, by minimizing the
//! absolute relative errors of Eq. 6.5 and 6.6 with NSGA-II, then polishing deterministically
//! (Nelder-Mead on the sum of squared errors) from the Pareto front and a seeded Latin
//! hypercube of starts. Converged when every error is under the tolerance (5%). Distinct
//! converged solutions are clustered and all reported; solutions outside the design's range
//! are flagged as extrapolation. Also: interpolation of a calibrated value over sigma_end.

use crate::design::{latin_hypercube, Factor};
use crate::error::{CalibError, Result};
use crate::optimize::{Counted, NelderMead, NoObserver, Nsga2, Observer, Problem, Scalarize, Scalarized, Solver};
use crate::response::ResponseModel;
use serde::Serialize;
use std::collections::BTreeMap;

/// A calibrated variable and its search range (log: searched in log10).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Variable {
    pub name: String,
    pub low: f64,
    pub high: f64,
    pub log: bool,
}

/// One objective: a response model against a measured value.
#[derive(Clone, Debug, Serialize)]
pub struct Target {
    pub model: ResponseModel,
    pub measured: f64,
}

/// Eq. 6.5 and 6.6: |model(x) - measured| / |measured| for each target.
pub struct CalibrationProblem {
    pub variables: Vec<Variable>,
    /// Values of the other factors the models need (sigma_star, psd, ...).
    pub fixed: BTreeMap<String, f64>,
    pub targets: Vec<Target>,
}

impl CalibrationProblem {
    pub fn new(variables: Vec<Variable>, fixed: BTreeMap<String, f64>, targets: Vec<Target>) -> Result<Self> {
        for v in &variables {
            if !(v.low < v.high) || (v.log && v.low <= 0.0) {
                return Err(CalibError::invalid(format!("variable `{}`: range [{}, {}] must be increasing (and positive when log)", v.name, v.low, v.high)));
            }
        }
        for t in &targets {
            if t.measured == 0.0 || !t.measured.is_finite() {
                return Err(CalibError::invalid(format!("measured `{}` = {} cannot be a relative-error target", t.model.response, t.measured)));
            }
        }
        let p = CalibrationProblem { variables, fixed, targets };
        let mid: Vec<f64> = p.bounds().iter().map(|(l, h)| 0.5 * (l + h)).collect();
        for t in &p.targets {
            t.model.predict(&p.point(&mid))?;
        }
        Ok(p)
    }
    /// Internal coordinates (log10 for log variables) to named values with the fixed ones.
    pub fn point(&self, z: &[f64]) -> BTreeMap<String, f64> {
        let mut m = self.fixed.clone();
        for (v, z) in self.variables.iter().zip(z) {
            m.insert(v.name.clone(), if v.log { 10f64.powf(*z) } else { *z });
        }
        m
    }
    pub fn to_internal(&self, values: &[f64]) -> Vec<f64> {
        self.variables.iter().zip(values).map(|(v, x)| if v.log { x.log10() } else { *x }).collect()
    }
    /// The relative errors at named values.
    pub fn errors_at(&self, point: &BTreeMap<String, f64>) -> Vec<f64> {
        self.targets.iter().map(|t| t.model.predict(point).map(|y| ((y - t.measured) / t.measured).abs()).unwrap_or(f64::INFINITY)).collect()
    }
}

impl Problem for CalibrationProblem {
    fn n_var(&self) -> usize {
        self.variables.len()
    }
    fn n_obj(&self) -> usize {
        self.targets.len()
    }
    fn bounds(&self) -> Vec<(f64, f64)> {
        self.variables.iter().map(|v| if v.log { (v.low.log10(), v.high.log10()) } else { (v.low, v.high) }).collect()
    }
    fn evaluate(&self, z: &[f64]) -> Vec<f64> {
        self.errors_at(&self.point(z))
    }
}

#[derive(Clone, Debug)]
pub struct CalibrationOptions {
    /// Converged when every relative error is below this (section 6.3: 5%).
    pub tolerance: f64,
    pub nsga: Nsga2,
    pub polish: NelderMead,
    /// Extra polish starts from a seeded Latin hypercube.
    pub lhs_starts: usize,
    /// Solutions closer than this (fraction of each range, internal coordinates) are one.
    pub distinct: f64,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        CalibrationOptions {
            tolerance: 0.05,
            nsga: Nsga2 { pop_size: 60, generations: 120, ..Default::default() },
            polish: NelderMead { max_iter: 4000, f_tol: 0.0, x_tol: 1e-12, step: 0.05 },
            lhs_starts: 16,
            distinct: 0.01,
        }
    }
}

/// A candidate solution.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Solution {
    pub values: BTreeMap<String, f64>,
    /// Relative error of each target (Eq. 6.5, 6.6).
    pub errors: Vec<f64>,
    pub max_error: f64,
    pub converged: bool,
    /// Variables outside the design's range (extrapolation).
    pub extrapolated: Vec<String>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Calibration {
    /// Distinct converged solutions (or the best compromise when none converged), best first.
    pub solutions: Vec<Solution>,
    /// NSGA-II's final first front.
    pub pareto: Vec<Solution>,
    pub converged: bool,
    pub unique: bool,
    pub warnings: Vec<String>,
    pub evaluations: usize,
}

impl Calibration {
    /// The chosen solution: a converged one inside the design before one outside it, then the
    /// smallest largest error.
    pub fn best(&self) -> &Solution {
        &self.solutions[0]
    }
}

/// Runs the calibration; `design_range` gives each variable's range in the design (for the
/// extrapolation warning).
pub fn calibrate(problem: &CalibrationProblem, design_range: &BTreeMap<String, (f64, f64)>, opts: &CalibrationOptions) -> Result<Calibration> {
    calibrate_observed(problem, design_range, opts, &mut NoObserver)
}

/// [`calibrate`], reporting NSGA-II's generations and each polish's iterations to `observer`.
pub fn calibrate_observed(
    problem: &CalibrationProblem,
    design_range: &BTreeMap<String, (f64, f64)>,
    opts: &CalibrationOptions,
    observer: &mut dyn Observer,
) -> Result<Calibration> {
    let counted = Counted::new(problem);
    let p = &counted;
    let bounds = p.bounds();
    let nsga = Nsga2 { stop_below: None, ..opts.nsga.clone() };
    let run = nsga.solve(p, &[], observer);
    let make = |z: &[f64]| -> Solution {
        let pt = problem.point(z);
        let values: BTreeMap<String, f64> = problem.variables.iter().map(|v| (v.name.clone(), pt[&v.name])).collect();
        let errors = p.evaluate(z);
        let max_error = errors.iter().copied().fold(0.0, f64::max);
        let extrapolated = problem
            .variables
            .iter()
            .filter(|v| design_range.get(&v.name).is_some_and(|(lo, hi)| values[&v.name] < lo * (1.0 - 1e-9) || values[&v.name] > hi * (1.0 + 1e-9)))
            .map(|v| v.name.clone())
            .collect();
        Solution { values, errors, max_error, converged: max_error < opts.tolerance, extrapolated }
    };
    let mut front: Vec<Solution> = run.front.iter().map(|i| make(&i.x)).collect();
    front.sort_by(|a, b| a.max_error.partial_cmp(&b.max_error).unwrap());
    front.dedup_by(|a, b| a.values == b.values);
    // Polish starts: the front (best first) and a seeded Latin hypercube.
    let mut starts: Vec<Vec<f64>> = run.front.iter().map(|i| i.x.clone()).collect();
    starts.sort_by(|a, b| {
        let fa = p.evaluate(a).iter().copied().fold(0.0, f64::max);
        let fb = p.evaluate(b).iter().copied().fold(0.0, f64::max);
        fa.partial_cmp(&fb).unwrap()
    });
    starts.dedup();
    starts.truncate(30);
    if opts.lhs_starts > 0 {
        let f: Vec<Factor> = bounds.iter().enumerate().map(|(i, (l, h))| Factor::range(&format!("v{i}"), *l, *h, false)).collect();
        starts.extend(latin_hypercube(&f, opts.lhs_starts, opts.nsga.seed ^ 0x5eed)?.cases.into_iter().map(|c| c.values));
    }
    let cost = Scalarized(&p, Scalarize::SumOfSquares);
    let mut polished: Vec<(Vec<f64>, Solution)> = starts
        .iter()
        .map(|s| {
            let z = opts.polish.solve(&cost, std::slice::from_ref(s), observer).x;
            let sol = make(&z);
            (z, sol)
        })
        .collect();
    polished.sort_by(|a, b| a.1.max_error.partial_cmp(&b.1.max_error).unwrap());
    let norm_dist = |a: &[f64], b: &[f64]| a.iter().zip(b).zip(&bounds).map(|((x, y), (l, h))| ((x - y) / (h - l)).abs()).fold(0.0, f64::max);
    let mut distinct: Vec<(Vec<f64>, Solution)> = Vec::new();
    for (z, s) in polished.iter().filter(|(_, s)| s.converged) {
        if !distinct.iter().any(|(w, _)| norm_dist(w, z) < opts.distinct) {
            distinct.push((z.clone(), s.clone()));
        }
    }
    let converged = !distinct.is_empty();
    let mut warnings = Vec::new();
    let solutions: Vec<Solution> = if converged {
        // Every converged solution meets the tolerance; one the response models were fitted
        // around (inside the design) comes before one they extrapolate to.
        let mut v: Vec<Solution> = distinct.into_iter().map(|(_, s)| s).collect();
        v.sort_by_key(|s| !s.extrapolated.is_empty());
        v
    } else {
        let best = polished
            .first()
            .map(|(_, s)| s.clone())
            .into_iter()
            .chain(front.first().cloned())
            .min_by(|a, b| a.max_error.partial_cmp(&b.max_error).unwrap())
            .unwrap();
        warnings.push(format!(
            "not converged: the smallest largest error is {:.2}% (tolerance {:.2}%); the models cannot match these measurements within the bounds",
            100.0 * best.max_error,
            100.0 * opts.tolerance
        ));
        vec![best]
    };
    if solutions.len() > 1 {
        warnings.push(format!("the solution is not unique: {} distinct parameter sets match within {:.1}%", solutions.len(), 100.0 * opts.tolerance));
    }
    for s in &solutions {
        if !s.extrapolated.is_empty() {
            warnings.push(format!(
                "solution {} lies outside the design's range in {} (extrapolation: the response models are fitted only inside it)",
                fmt_values(&s.values),
                s.extrapolated.join(", ")
            ));
        }
    }
    let unique = solutions.len() == 1;
    Ok(Calibration { solutions, pareto: front, converged, unique, warnings, evaluations: counted.count() })
}

pub fn fmt_values(v: &BTreeMap<String, f64>) -> String {
    v.iter().map(|(k, x)| format!("{k} = {x:.4e}")).collect::<Vec<_>>().join(", ")
}

/// A value interpolated over sigma_end, linearly and log-log.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Interpolated {
    pub at: f64,
    pub linear: f64,
    pub log_log: f64,
    /// `at` lies outside the calibrated points (end segments extended).
    pub extrapolated: bool,
}

/// Piecewise-linear interpolation of (x, y) points at `at`, in linear and in log-log axes.
pub fn interpolate(points: &[(f64, f64)], at: f64) -> Result<Interpolated> {
    let mut p = points.to_vec();
    p.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap());
    p.dedup_by(|a, b| a.0 == b.0);
    if p.len() < 2 {
        return Err(CalibError::invalid("interpolation needs calibrated values at two or more sigma_end"));
    }
    let seg = |x: f64, q: &[(f64, f64)]| {
        let i = q.windows(2).position(|w| x <= w[1].0).unwrap_or(q.len() - 2).min(q.len() - 2);
        let (a, b) = (q[i], q[i + 1]);
        a.1 + (x - a.0) * (b.1 - a.1) / (b.0 - a.0)
    };
    let linear = seg(at, &p);
    let log_log = if at > 0.0 && p.iter().all(|(x, y)| *x > 0.0 && *y > 0.0) {
        let q: Vec<(f64, f64)> = p.iter().map(|(x, y)| (x.ln(), y.ln())).collect();
        seg(at.ln(), &q).exp()
    } else {
        f64::NAN
    };
    Ok(Interpolated { at, linear, log_log, extrapolated: at < p[0].0 || at > p[p.len() - 1].0 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_linear_and_log_log() {
        let pts = [(0.4, 3.13e-6), (2.0, 1.88e-5), (4.0, 3.57e-5)];
        let i = interpolate(&pts, 1.0).unwrap();
        assert!(!i.extrapolated);
        assert!((i.linear - (3.13e-6 + 0.6 / 1.6 * (1.88e-5 - 3.13e-6))).abs() < 1e-15);
        let want = ((3.13e-6f64).ln() + (1.0f64.ln() - 0.4f64.ln()) / (2.0f64.ln() - 0.4f64.ln()) * ((1.88e-5f64).ln() - (3.13e-6f64).ln())).exp();
        assert!((i.log_log - want).abs() < 1e-15);
        assert!(interpolate(&pts, 8.0).unwrap().extrapolated);
        assert!(interpolate(&pts[..1], 1.0).is_err());
    }
}
