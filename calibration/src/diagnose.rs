//! The diagnosis of a calibrated model against a material's measurements: what the baseline
//! model gets wrong, which candidate extension explains it, and what the extension gains.
//!
//! 1. **Baseline.** The baseline family (rotation-locked spheres with Hertz-Mindlin + JKR, the
//!    thesis's) is calibrated per sigma_end (Table 6.3's procedure, [`calibrate_material`]) and
//!    globally: one parameter set for every sigma_end, the weighted least squares of all
//!    measured responses, each residual over its standard uncertainty
//!    `u^2 = u_measured^2 + u_model^2` (`u_model^2`: the response model's mean prediction
//!    variance, `RSE^2 p / n`).
//! 2. **Findings**, each a named statistic with its p-value: a calibrated variable's drift over
//!    sigma_end (slope, 95% interval; Student t), a response off at every sigma_end with one
//!    sign (the mean standardized residual; normal), the measured point outside the attainable
//!    (phi_inc, phi_crit) region (distance over its uncertainty; normal, one-sided), the held-out
//!    response off (phi_crit predicted from the targets' global fit; chi-square), and the global
//!    fit's misfit (chi-square with n - k degrees of freedom).
//! 3. **Candidates.** Each candidate extension names the library family that models it and its
//!    extra parameters (`library/candidates.toml`, schema `demcal-candidates/1`). Every model is
//!    calibrated globally, scored by its leave-one-sigma_end-out error (the RMS standardized
//!    residual of each sigma_end predicted from the others), by BIC (`chi^2 + k ln n`, k the
//!    fitted and the family-fixed parameters) and by its evidence over a uniform prior on the
//!    family's design box (sequential Monte Carlo, [`Smc`]), which also gives the parameters'
//!    posterior intervals. The Bayes factor against the baseline decides: a candidate is the
//!    named cause only when its ln B reaches `min_ln_bayes_factor` (3: "strong" on Kass and
//!    Raftery's scale, B > 20) and it predicts the held-out sigma_end better than the baseline;
//!    candidates within `tie_ln_bayes_factor` (1: "not worth more than a bare mention") of the
//!    best are reported as explaining the data equally.
//! 4. **Gain.** The baseline's and the named extension's global calibrations are run by DEM at
//!    each sigma_end (seeds as asked); the residual tables before and after, their weighted RMS
//!    and the held-out errors before and after.

use crate::calibrate::Variable;
use crate::campaign::Campaign;
use crate::design::{latin_hypercube, Factor};
use crate::error::{CalibError, Result};
use crate::measured::Material;
use crate::optimize::{NelderMead, NoObserver, Problem, Scalarize, Scalarized, Smc};
use crate::response::ResponseModel;
use crate::stats::{chi2_sf, normal_cdf, normal_two_sided_p, quantile_sorted};
use crate::workflow::{calibrate_material, measured_value, CalibrateOptions, CalibrationSettings, MaterialReport};
use demcal_core::registry::Registry;
use demcal_core::rig::{RigContext, RigOutput};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub const CANDIDATES_SCHEMA: &str = "demcal-candidates/1";
/// The candidates file of a library root.
pub const CANDIDATES_FILE: &str = "candidates.toml";

/// An extra parameter of a candidate: a design factor of its family (fitted), or a property the
/// family holds fixed (`config_path`: where its value is in the family's rig config).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtraParameter {
    pub name: String,
    pub unit: String,
    pub description: String,
    #[serde(default)]
    pub config_path: Option<String>,
}

/// A model: a name, the library family that holds its DEM responses, and its parameters beyond
/// the baseline's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSpec {
    pub name: String,
    pub family: String,
    pub description: String,
    #[serde(default)]
    pub parameters: Vec<ExtraParameter>,
}

/// How a candidate is named (the thresholds and the sampler's size).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Decision {
    pub min_ln_bayes_factor: f64,
    pub tie_ln_bayes_factor: f64,
    pub smc_particles: usize,
    pub seed: u64,
}

impl Default for Decision {
    fn default() -> Self {
        Decision { min_ln_bayes_factor: 3.0, tie_ln_bayes_factor: 1.0, smc_particles: 2000, seed: 1 }
    }
}

/// `library/candidates.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CandidatesFile {
    pub schema: String,
    pub baseline: ModelSpec,
    #[serde(rename = "candidate", default)]
    pub candidates: Vec<ModelSpec>,
    #[serde(default)]
    pub decision: Decision,
}

impl CandidatesFile {
    pub fn parse(text: &str, origin: &Path) -> Result<Self> {
        let f: CandidatesFile = toml::from_str(text).map_err(|e| CalibError::file(origin, format!("not a valid `{CANDIDATES_SCHEMA}` file: {e}")))?;
        if f.schema != CANDIDATES_SCHEMA {
            return Err(CalibError::file(origin, format!("schema `{}` is not `{CANDIDATES_SCHEMA}`", f.schema)));
        }
        let mut names = vec![f.baseline.name.clone()];
        for c in &f.candidates {
            if names.contains(&c.name) {
                return Err(CalibError::file(origin, format!("the model name `{}` is used twice", c.name)));
            }
            names.push(c.name.clone());
        }
        if !(f.decision.min_ln_bayes_factor > 0.0) || !(f.decision.tie_ln_bayes_factor >= 0.0) || f.decision.smc_particles < 100 {
            return Err(CalibError::file(
                origin,
                "[decision]: min_ln_bayes_factor must be positive, tie_ln_bayes_factor non-negative, smc_particles 100 or more".to_string(),
            ));
        }
        Ok(f)
    }
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| CalibError::io(format!("reading the candidates {}", path.display()), e))?;
        Self::parse(&text, path)
    }
    /// The candidates named in `names` (all when empty); an unknown name lists the known ones.
    pub fn select(&self, names: &[String]) -> Result<Vec<ModelSpec>> {
        if names.is_empty() {
            return Ok(self.candidates.clone());
        }
        names
            .iter()
            .map(|n| {
                self.candidates
                    .iter()
                    .find(|c| &c.name == n)
                    .cloned()
                    .ok_or_else(|| CalibError::unknown("candidate", n, self.candidates.iter().map(|c| c.name.clone())))
            })
            .collect()
    }
}

/// One measured value the models are held against.
#[derive(Clone, Debug, Serialize)]
pub struct Observation {
    pub sigma_end_kpa: f64,
    /// The rig response (`phi_inc_deg`, `cohesion_star`, ...).
    pub response: String,
    /// The measured quantity it is compared with.
    pub quantity: String,
    pub measured: f64,
    /// Standard uncertainty of the measurement (the response's units).
    pub uncertainty: f64,
    /// A calibration target (true) or the validation response (false).
    pub target: bool,
}

/// A family's response models at one measured sigma_end.
#[derive(Clone, Debug, Serialize)]
pub struct LevelFit {
    pub sigma_end_kpa: f64,
    /// The factors held (stress level, held factors), without the calibrated variables.
    pub held: BTreeMap<String, f64>,
    pub models: BTreeMap<String, ResponseModel>,
    /// Mean prediction variance of each model, RSE^2 p / n.
    pub model_variance: BTreeMap<String, f64>,
}

/// A model fitted on its library family for one material.
pub struct FittedModel {
    pub spec: ModelSpec,
    pub campaign: Campaign,
    pub settings: CalibrationSettings,
    /// The calibrated variables over the family's design range.
    pub variables: Vec<Variable>,
    /// Properties the family holds fixed that the model names (e.g. the aspect ratio).
    pub fixed_parameters: BTreeMap<String, f64>,
    pub levels: Vec<LevelFit>,
    /// Table 6.3's calibration, per sigma_end.
    pub per_sigma: MaterialReport,
}

impl FittedModel {
    /// Opens `spec`'s family under `library` (checked complete and current) and fits its
    /// response models at each of `material`'s sigma_end, with the per-sigma_end calibration.
    pub fn fit(library: &Path, spec: &ModelSpec, registry: &Registry, material: &Material) -> Result<Self> {
        let campaign = crate::library::open_family(library, &spec.family, registry)?;
        let settings = CalibrationSettings::from_plan(&campaign.plan)?;
        let data = campaign.dataset(&settings.responses(), false)?;
        let space = campaign.plan.parameter_space();
        let mut variables = Vec::new();
        for v in &settings.variables {
            let l = data.levels(data.factor_index(v)?);
            variables.push(Variable { name: v.clone(), low: l[0], high: l[l.len() - 1], log: space.entry(v)?.log });
        }
        let mut fixed_parameters = BTreeMap::new();
        for p in &spec.parameters {
            match &p.config_path {
                Some(path) => {
                    let v = crate::space::get_path(&campaign.plan.rig, path)
                        .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
                        .ok_or_else(|| {
                            CalibError::invalid(format!(
                                "model `{}`: parameter `{}` names `{path}`, which the rig config of family `{}` lacks",
                                spec.name, p.name, spec.family
                            ))
                        })?;
                    fixed_parameters.insert(p.name.clone(), v);
                }
                None => {
                    if !settings.variables.contains(&p.name) {
                        return Err(CalibError::invalid(format!(
                            "model `{}`: parameter `{}` is neither a calibrated variable of family `{}` ({}) nor given a `config_path`",
                            spec.name,
                            p.name,
                            spec.family,
                            settings.variables.join(", ")
                        )));
                    }
                }
            }
        }
        let options = CalibrateOptions { allow_unconverged: true, ..Default::default() };
        let per_sigma = calibrate_material(&campaign, material, &settings, &options, &mut NoObserver)?;
        let mut levels = per_sigma
            .rows
            .iter()
            .map(|row| {
                let held: BTreeMap<String, f64> = row.point.iter().filter(|(k, _)| !settings.variables.contains(k)).map(|(k, v)| (k.clone(), *v)).collect();
                let models: BTreeMap<String, ResponseModel> = row.models.iter().map(|m| (m.response.clone(), m.clone())).collect();
                let model_variance = row.models.iter().map(|m| (m.response.clone(), prediction_variance(m))).collect();
                LevelFit { sigma_end_kpa: row.sigma_end_kpa, held, models, model_variance }
            })
            .collect::<Vec<LevelFit>>();
        // The consolidated bulk density's model (a solid fraction), where the material reports one.
        if let Some(r) = settings.density_response.as_ref().filter(|_| material.shear_cell.iter().any(|row| row.bulk_density_g_cm3.is_some())) {
            let density_data = campaign.dataset(std::slice::from_ref(r), false)?;
            let terms = match settings.models.get(r) {
                Some(t) => t.clone(),
                None => crate::factorial::anova(
                    &density_data.varying().0,
                    r,
                    &crate::factorial::AnovaOptions { alpha: settings.alpha, holm: settings.holm, interactions: true },
                )?
                .selected(),
            };
            // A factor the density's model uses that is neither calibrated nor held by the
            // other models is held as they hold theirs: fixed by the settings, else the centre
            // of its levels.
            let mut extra_held = BTreeMap::new();
            for (k, f) in density_data.factors.iter().enumerate() {
                if settings.variables.contains(f) || *f == settings.stress_factor || !terms.iter().any(|t| t.split('*').any(|x| x == f)) {
                    continue;
                }
                let l = density_data.levels(k);
                extra_held.insert(f.clone(), settings.fixed.get(f).copied().unwrap_or(0.5 * (l[0] + l[l.len() - 1])));
            }
            for (level, row) in levels.iter_mut().zip(&per_sigma.rows) {
                for (f, v) in &extra_held {
                    level.held.entry(f.clone()).or_insert(*v);
                }
                let fit_fixed: BTreeMap<String, f64> =
                    if row.at_design_level { [(settings.stress_factor.clone(), row.point[&settings.stress_factor])].into() } else { BTreeMap::new() };
                let m = crate::response::fit_model(&density_data, r, &terms, &settings.log10, &fit_fixed)?;
                level.model_variance.insert(r.clone(), prediction_variance(&m));
                level.models.insert(r.clone(), m);
            }
        }
        Ok(FittedModel { spec: spec.clone(), campaign, settings, variables, fixed_parameters, levels, per_sigma })
    }

    /// The number of parameters an information criterion charges: the fitted variables and
    /// the properties the family fixes.
    pub fn charged_parameters(&self) -> usize {
        self.variables.len() + self.fixed_parameters.len()
    }

    fn level(&self, sigma_end_kpa: f64) -> Option<&LevelFit> {
        self.levels.iter().find(|l| l.sigma_end_kpa == sigma_end_kpa)
    }

    /// The response model's value at `sigma_end_kpa` and `theta`.
    pub fn predict(&self, sigma_end_kpa: f64, response: &str, theta: &BTreeMap<String, f64>) -> Result<f64> {
        let l = self.level(sigma_end_kpa).ok_or_else(|| CalibError::invalid(format!("model `{}` has no fit at {sigma_end_kpa} kPa", self.spec.name)))?;
        let m = l.models.get(response).ok_or_else(|| CalibError::invalid(format!("model `{}` has no model of `{response}`", self.spec.name)))?;
        let mut p = l.held.clone();
        p.extend(theta.iter().map(|(k, v)| (k.clone(), *v)));
        m.predict(&p)
    }

    /// The standardized residual of an observation at `theta`.
    pub fn z(&self, o: &Observation, theta: &BTreeMap<String, f64>) -> f64 {
        let var = self.level(o.sigma_end_kpa).and_then(|l| l.model_variance.get(&o.response)).copied().unwrap_or(0.0);
        match self.predict(o.sigma_end_kpa, &o.response, theta) {
            Ok(y) => (y - o.measured) / (o.uncertainty * o.uncertainty + var).sqrt(),
            Err(_) => f64::INFINITY,
        }
    }

    /// ln of the Gaussian normalization of the observations' likelihood, -sum ln(sqrt(2 pi) u).
    pub fn ln_normalization(&self, obs: &[Observation]) -> f64 {
        obs.iter()
            .map(|o| {
                let var = self.level(o.sigma_end_kpa).and_then(|l| l.model_variance.get(&o.response)).copied().unwrap_or(0.0);
                -0.5 * (std::f64::consts::TAU * (o.uncertainty * o.uncertainty + var)).ln()
            })
            .sum()
    }

    /// The rig config of the family at `theta` and `sigma_end_kpa` (held factors as fitted).
    pub fn rig_config(&self, sigma_end_kpa: f64, theta: &BTreeMap<String, f64>) -> Result<toml::Table> {
        let l = self.level(sigma_end_kpa).ok_or_else(|| CalibError::invalid(format!("model `{}` has no fit at {sigma_end_kpa} kPa", self.spec.name)))?;
        let mut values = l.held.clone();
        values.extend(theta.iter().map(|(k, v)| (k.clone(), *v)));
        crate::library::config_at(&self.campaign, &values, &self.settings.responses())
    }
}

/// The observations of a material the models are held against: the calibration targets and
/// the validation response at every sigma_end where the material has them.
pub fn observations(material: &Material, settings: &CalibrationSettings) -> Vec<Observation> {
    let mut obs = Vec::new();
    for row in &material.shear_cell {
        let specs = settings.targets.iter().map(|t| (t, true)).chain(settings.validation.iter().map(|t| (t, false)));
        for (t, target) in specs {
            let (Ok(measured), Some(u)) = (measured_value(row, &t.measured, settings.pair_modulus_pa), row.uncertainty(&t.measured, settings.pair_modulus_pa))
            else {
                continue;
            };
            obs.push(Observation {
                sigma_end_kpa: row.sigma_end_kpa,
                response: t.response.clone(),
                quantity: t.measured.clone(),
                measured,
                uncertainty: u,
                target,
            });
        }
        // The consolidated bulk density as a solid fraction (bulk over apparent density), a
        // target of the global calibration; the measured file's parser checks that the apparent
        // density is there.
        if let (Some(rho), Some(u), Some(apparent)) = (row.bulk_density_g_cm3, row.bulk_density_uncertainty(), material.apparent_density_g_cm3) {
            obs.push(Observation {
                sigma_end_kpa: row.sigma_end_kpa,
                response: settings.density_response_name(),
                quantity: "bulk_density_g_cm3".into(),
                measured: rho / apparent,
                uncertainty: u / apparent,
                target: true,
            });
        }
    }
    obs
}

/// A response model's mean prediction variance, RSE^2 p / n.
fn prediction_variance(m: &ResponseModel) -> f64 {
    let p = m.coefficients.len();
    let sse: f64 = m.residuals.iter().map(|e| e * e).sum();
    sse / (m.n.saturating_sub(p)).max(1) as f64 * p as f64 / m.n.max(1) as f64
}

/// The rig response a measured bulk density is compared with where a family names none.
pub const DENSITY_RESPONSE: &str = "solid_fraction";

/// Each model holds a model of every observed response, or the error names the family and the
/// key that gives it one (a bulk density needs the family's `density_response`).
fn check_models_cover(model: &FittedModel, obs: &[Observation]) -> Result<()> {
    for o in obs {
        if model.level(o.sigma_end_kpa).is_some_and(|l| !l.models.contains_key(&o.response)) {
            let fix = if o.quantity == "bulk_density_g_cm3" {
                format!(
                    "add `density_response = \"{}\"` (and its `models` terms) to the [calibration] of library/{}/campaign.toml, then `demcal campaign plan library/{}/campaign.toml --dir library/{} --force` (no case reruns)",
                    o.response, model.spec.family, model.spec.family, model.spec.family
                )
            } else {
                format!("add `{}` to the family's responses and rerun its campaign", o.response)
            };
            return Err(CalibError::invalid(format!(
                "model `{}` (family `{}`) has no model of `{}`, which the measured `{}` at {} kPa needs: {fix}",
                model.spec.name, model.spec.family, o.response, o.quantity, o.sigma_end_kpa
            )));
        }
    }
    Ok(())
}

/// The weighted least squares of a model against observations, in internal coordinates
/// (log10 for log variables) over the design box.
struct Fit<'a> {
    model: &'a FittedModel,
    obs: Vec<&'a Observation>,
}

impl Fit<'_> {
    fn theta(&self, z: &[f64]) -> BTreeMap<String, f64> {
        self.model.variables.iter().zip(z).map(|(v, z)| (v.name.clone(), if v.log { 10f64.powf(*z) } else { *z })).collect()
    }
}

impl Problem for Fit<'_> {
    fn n_var(&self) -> usize {
        self.model.variables.len()
    }
    fn n_obj(&self) -> usize {
        self.obs.len()
    }
    fn bounds(&self) -> Vec<(f64, f64)> {
        self.model.variables.iter().map(|v| if v.log { (v.low.log10(), v.high.log10()) } else { (v.low, v.high) }).collect()
    }
    fn evaluate(&self, z: &[f64]) -> Vec<f64> {
        let theta = self.theta(z);
        self.obs.iter().map(|o| self.model.z(o, &theta)).collect()
    }
}

/// The calibrated variables within 1% of their design range's ends (in log10 for log factors),
/// each as `name = value (low|high end)`.
fn edge_variables(model: &FittedModel, theta: &BTreeMap<String, f64>) -> Vec<String> {
    model
        .variables
        .iter()
        .filter_map(|v| {
            let x = *theta.get(&v.name)?;
            let f = |a: f64| if v.log { a.log10() } else { a };
            let (lo, hi, t) = (f(v.low), f(v.high), f(x));
            let tol = 0.01 * (hi - lo);
            let shown = if v.log { format!("{x:.3e}") } else { format!("{x:.3}") };
            if t <= lo + tol {
                Some(format!("{} = {shown} (low end)", v.name))
            } else if t >= hi - tol {
                Some(format!("{} = {shown} (high end)", v.name))
            } else {
                None
            }
        })
        .collect()
}

/// A global calibration: one parameter set for every sigma_end.
#[derive(Clone, Debug, Serialize)]
pub struct GlobalFit {
    pub parameters: BTreeMap<String, f64>,
    pub chi2: f64,
    pub n: usize,
}

/// Minimizes chi^2 over the design box: Nelder-Mead from the per-sigma_end solutions, the box's
/// centre and a seeded Latin hypercube; the best end point.
fn global_fit(model: &FittedModel, obs: Vec<&Observation>, seed: u64) -> Result<GlobalFit> {
    let n = obs.len();
    let fit = Fit { model, obs };
    let b = fit.bounds();
    let mut starts: Vec<Vec<f64>> = vec![b.iter().map(|(l, h)| 0.5 * (l + h)).collect()];
    for row in &model.per_sigma.rows {
        let v = &row.calibration.best().values;
        starts.push(model.variables.iter().map(|x| if x.log { v[&x.name].log10() } else { v[&x.name] }).collect());
    }
    let f: Vec<Factor> = b.iter().enumerate().map(|(i, (l, h))| Factor::range(&format!("v{i}"), *l, *h, false)).collect();
    starts.extend(latin_hypercube(&f, 12, seed)?.cases.into_iter().map(|c| c.values));
    let cost = Scalarized(&fit, Scalarize::SumOfSquares);
    let nm = NelderMead { max_iter: 3000, f_tol: 1e-12, x_tol: 1e-10, step: 0.1 };
    let mut best: Option<(Vec<f64>, f64)> = None;
    for s in &starts {
        let s: Vec<f64> = s.iter().zip(&b).map(|(x, (l, h))| x.clamp(*l, *h)).collect();
        let (x, c) = nm.minimize(&cost, &s);
        if best.as_ref().is_none_or(|(_, bc)| c < *bc) {
            best = Some((x, c));
        }
    }
    let (x, chi2) = best.expect("at least one start");
    Ok(GlobalFit { parameters: fit.theta(&x), chi2, n })
}

/// A residual of a calibrated model against a measurement.
#[derive(Clone, Debug, Serialize)]
pub struct Residual {
    pub response: String,
    pub sigma_end_kpa: f64,
    pub measured: f64,
    /// The DEM runs' mean at the calibrated values (the response model's value when unverified).
    pub simulated: f64,
    /// The response model's value.
    pub surrogate: f64,
    /// The DEM runs' values per seed (empty when unverified).
    pub runs: Vec<f64>,
    /// simulated - measured.
    pub error: f64,
    /// error over sqrt(u_measured^2 + s_runs^2 / runs), s_runs the runs' scatter (or the
    /// model's prediction variance when unverified).
    pub z: f64,
}

/// A named, testable symptom.
#[derive(Clone, Debug, Serialize)]
pub struct Finding {
    pub name: String,
    /// What `value` is.
    pub statistic: String,
    pub value: f64,
    pub p_value: f64,
    /// Where it applies (a response, a sigma_end) and the statistic's interval, in words.
    pub detail: String,
    /// p below 0.05.
    pub significant: bool,
}

/// 2.5%, 50% and 97.5% posterior quantiles of a parameter.
#[derive(Clone, Debug, Serialize)]
pub struct Interval {
    pub low: f64,
    pub median: f64,
    pub high: f64,
}

/// A model scored against the measurements.
#[derive(Clone, Debug, Serialize)]
pub struct Scored {
    pub name: String,
    pub family: String,
    pub description: String,
    /// The global calibration.
    pub parameters: BTreeMap<String, f64>,
    pub fixed_parameters: BTreeMap<String, f64>,
    pub posterior: BTreeMap<String, Interval>,
    pub chi2: f64,
    pub n: usize,
    /// Parameters charged by the information criterion.
    pub k: usize,
    /// BIC = chi^2 + k ln n.
    pub information_criterion: f64,
    /// Leave-one-sigma_end-out: the RMS standardized residual of each sigma_end's observations
    /// predicted by the global fit to the others (`None` with one sigma_end).
    pub heldout_error: Option<f64>,
    pub ln_evidence: f64,
    /// ln of the Bayes factor against the baseline (the baseline: 0).
    pub evidence: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Gain {
    pub rms_before: f64,
    pub rms_after: f64,
    pub heldout_before: Option<f64>,
    pub heldout_after: Option<f64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Baseline {
    pub model: String,
    pub family: String,
    /// Table 6.3's calibration: (sigma_end_kpa, parameters, largest relative error).
    pub per_sigma_end: Vec<(f64, BTreeMap<String, f64>, f64)>,
    /// One parameter set for every sigma_end (all measured responses).
    pub global: BTreeMap<String, f64>,
    /// One parameter set from the targets alone (the held-out response left out).
    pub global_targets_only: BTreeMap<String, f64>,
}

/// `diagnosis.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Diagnosis {
    pub material: String,
    /// E' of the dimensionless responses (c* = c / E').
    pub pair_modulus_pa: f64,
    pub baseline: Baseline,
    pub observations: Vec<Observation>,
    pub residuals_before: Vec<Residual>,
    pub findings: Vec<Finding>,
    /// Every candidate, best evidence first (the baseline is not among them).
    pub candidates: Vec<Scored>,
    pub baseline_score: Scored,
    pub named_cause: String,
    /// Candidates within the tie margin of the named one (explaining the data equally).
    pub tied_with: Vec<String>,
    /// The named model's global calibration (the baseline's when none is named).
    pub extended: Option<BTreeMap<String, f64>>,
    pub residuals_after: Vec<Residual>,
    pub gain: Gain,
    pub decision: Decision,
    /// What could not be diagnosed and why.
    pub limitations: Vec<String>,
    /// DEM verification seeds (empty: the residuals are the response models').
    pub verify_seeds: Vec<i64>,
    /// The independent check (e.g. the Flodex index) before and after; `None` where none was run.
    pub independent: Option<IndependentResult>,
}

/// An independent validation on another rig (the CLI's Flodex index search, thesis section
/// 6.5): a measured value and a run from a calibrated rig config of the library.
pub struct IndependentCheck<'a> {
    /// The measured quantity, e.g. `flodex_index_mm`.
    pub name: String,
    pub unit: String,
    pub measured: f64,
    /// How a value is judged against the measurement, in words (e.g. "within one disk").
    pub tolerance: String,
    /// Runs the check from the library family's rig config at the calibrated values (`label`:
    /// `baseline` or the candidate's name).
    pub run: &'a (dyn Fn(&toml::Table, &str) -> Result<IndependentValue> + Sync),
}

/// One run of the independent check.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct IndependentValue {
    /// NaN where the check gave no number (say why in `detail`).
    pub value: f64,
    /// Within the check's tolerance of the measurement.
    pub matches: bool,
    pub detail: String,
}

/// The independent check before (the global baseline) and after (the named extension).
#[derive(Clone, Debug, Serialize)]
pub struct IndependentResult {
    pub name: String,
    pub unit: String,
    pub measured: f64,
    pub tolerance: String,
    pub before: IndependentValue,
    pub after: Option<IndependentValue>,
}

/// How the diagnosis runs.
pub struct DiagnoseOptions<'a> {
    pub registry: &'a Registry,
    /// Run DEM at the calibrated values (None: residuals from the response models only).
    pub verify_seeds: Option<Vec<i64>>,
    pub jobs: usize,
    /// Where the verification runs write their files.
    pub runs_dir: Option<PathBuf>,
    /// Progress lines (to stderr in the CLI).
    pub log: &'a (dyn Fn(&str) + Sync),
    /// An independent check run before and after (None: not run).
    pub independent: Option<&'a IndependentCheck<'a>>,
}

fn rms(z: &[f64]) -> f64 {
    if z.is_empty() {
        return f64::NAN;
    }
    (z.iter().map(|v| v * v).sum::<f64>() / z.len() as f64).sqrt()
}

fn score(model: &FittedModel, obs: &[Observation], decision: &Decision, baseline_ln_z: Option<f64>) -> Result<Scored> {
    let all: Vec<&Observation> = obs.iter().collect();
    let g = global_fit(model, all.clone(), decision.seed)?;
    let k = model.charged_parameters();
    let n = g.n;
    let ic = g.chi2 + k as f64 * (n as f64).ln();
    // Leave one sigma_end out.
    let mut sigmas: Vec<f64> = obs.iter().map(|o| o.sigma_end_kpa).collect();
    sigmas.sort_by(|a, b| a.partial_cmp(b).unwrap());
    sigmas.dedup();
    let heldout_error = if sigmas.len() >= 2 {
        let mut z = Vec::new();
        for s in &sigmas {
            let train: Vec<&Observation> = obs.iter().filter(|o| o.sigma_end_kpa != *s).collect();
            let gf = global_fit(model, train, decision.seed)?;
            z.extend(obs.iter().filter(|o| o.sigma_end_kpa == *s).map(|o| model.z(o, &gf.parameters)));
        }
        Some(rms(&z))
    } else {
        None
    };
    // Posterior and evidence.
    let fit = Fit { model, obs: all };
    let smc = Smc { particles: decision.smc_particles, seed: decision.seed, ..Default::default() };
    let r = smc.run(&fit, &mut NoObserver);
    // The prior is uniform on the box: Z is the likelihood averaged over it.
    let ln_evidence = r.ln_evidence + model.ln_normalization(obs);
    let mut posterior = BTreeMap::new();
    for (i, v) in model.variables.iter().enumerate() {
        let mut xs: Vec<f64> = r.particles.iter().map(|p| if v.log { 10f64.powf(p[i]) } else { p[i] }).collect();
        xs.sort_by(|a, b| a.partial_cmp(b).unwrap());
        posterior.insert(v.name.clone(), Interval { low: quantile_sorted(&xs, 0.025), median: quantile_sorted(&xs, 0.5), high: quantile_sorted(&xs, 0.975) });
    }
    Ok(Scored {
        name: model.spec.name.clone(),
        family: model.spec.family.clone(),
        description: model.spec.description.clone(),
        parameters: g.parameters,
        fixed_parameters: model.fixed_parameters.clone(),
        posterior,
        chi2: g.chi2,
        n,
        k,
        information_criterion: ic,
        heldout_error,
        ln_evidence,
        evidence: baseline_ln_z.map(|b| ln_evidence - b).unwrap_or(0.0),
    })
}

/// Runs the rig at each (sigma_end, seed) and returns the responses per sigma_end.
fn run_dem(
    model: &FittedModel,
    theta: &BTreeMap<String, f64>,
    sigmas: &[f64],
    seeds: &[i64],
    opts: &DiagnoseOptions<'_>,
    label: &str,
) -> Result<BTreeMap<u64, Vec<RigOutput>>> {
    let mut jobs = Vec::new();
    for &s in sigmas {
        let cfg = model.rig_config(s, theta)?;
        for &seed in seeds {
            let mut c = cfg.clone();
            if let Some(k) = &model.campaign.plan.seed_key {
                crate::space::set_path_value(&mut c, k, toml::Value::Integer(seed))?;
            }
            jobs.push((s, seed, c));
        }
    }
    (opts.log)(&format!("  {label}: {} DEM runs ({} sigma_end x {} seeds) on {} jobs", jobs.len(), sigmas.len(), seeds.len(), opts.jobs.max(1)));
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..opts.jobs.max(1).min(jobs.len().max(1)) {
            scope.spawn(|| loop {
                let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some((s, seed, cfg)) = jobs.get(k) else { break };
                // Kept in its folder: a stopped diagnosis resumes.
                let run = match opts.runs_dir.as_ref().map(|d| d.join(label).join(format!("{s}kPa-seed{seed}"))) {
                    Some(dir) => crate::library::run_kept(opts.registry, cfg, &dir).map(|k| k.output).map_err(|e| e.to_string()),
                    None => opts
                        .registry
                        .build_rig(cfg)
                        .and_then(|rig| rig.run(&RigContext { registry: opts.registry, output_dir: None, threads: 1, progress: None }))
                        .map_err(|e| e.to_string()),
                };
                results.lock().unwrap_or_else(|p| p.into_inner()).push((k, *s, *seed, run));
            });
        }
    });
    let mut results = results.into_inner().unwrap_or_else(|p| p.into_inner());
    results.sort_by_key(|r| r.0);
    let mut by: BTreeMap<u64, Vec<RigOutput>> = BTreeMap::new();
    for (_, s, seed, r) in results {
        let o = r.map_err(|e| CalibError::invalid(format!("{label}: the DEM run at {s} kPa (seed {seed}) failed: {e}")))?;
        by.entry(s.to_bits()).or_default().push(o);
    }
    Ok(by)
}

/// The residual table of `model` at `theta`: DEM-verified where `runs` holds the runs.
fn residuals(model: &FittedModel, theta: &BTreeMap<String, f64>, obs: &[Observation], runs: Option<&BTreeMap<u64, Vec<RigOutput>>>) -> Vec<Residual> {
    obs.iter()
        .map(|o| {
            let surrogate = model.predict(o.sigma_end_kpa, &o.response, theta).unwrap_or(f64::NAN);
            let vals: Vec<f64> = runs
                .and_then(|r| r.get(&o.sigma_end_kpa.to_bits()))
                .map(|v| v.iter().filter_map(|x| x.response(&o.response)).filter(|x| x.is_finite()).collect())
                .unwrap_or_default();
            let (simulated, var) = if vals.is_empty() {
                let mv = model.level(o.sigma_end_kpa).and_then(|l| l.model_variance.get(&o.response)).copied().unwrap_or(0.0);
                (surrogate, mv)
            } else {
                let m = crate::stats::mean(&vals);
                // The runs' scatter: their own with two or more, else the model's residual variance.
                let s2 = if let Some(v) = crate::stats::sample_variance(&vals) {
                    v
                } else {
                    model
                        .level(o.sigma_end_kpa)
                        .and_then(|l| l.models.get(&o.response))
                        .map(|md| {
                            let p = md.coefficients.len();
                            md.residuals.iter().map(|e| e * e).sum::<f64>() / (md.n.saturating_sub(p)).max(1) as f64
                        })
                        .unwrap_or(0.0)
                };
                (m, s2 / vals.len() as f64)
            };
            let error = simulated - o.measured;
            Residual {
                response: o.response.clone(),
                sigma_end_kpa: o.sigma_end_kpa,
                measured: o.measured,
                simulated,
                surrogate,
                runs: vals,
                error,
                z: error / (o.uncertainty * o.uncertainty + var).sqrt(),
            }
        })
        .collect()
}

fn findings(
    base: &FittedModel,
    obs: &[Observation],
    global: &BTreeMap<String, f64>,
    targets_only: &BTreeMap<String, f64>,
    limitations: &mut Vec<String>,
) -> Result<Vec<Finding>> {
    let mut out = Vec::new();
    let rows = &base.per_sigma.rows;
    // Drift of each calibrated variable over sigma_end (Table 6.3's rising surface energy).
    if rows.len() >= 3 {
        let x: Vec<f64> = rows.iter().map(|r| r.sigma_end_kpa).collect();
        for v in &base.variables {
            let y: Vec<f64> = rows.iter().map(|r| r.calibration.best().values[&v.name]).collect();
            if let Ok(t) = crate::region::linear_trend(&x, &y) {
                out.push(Finding {
                    name: format!("drift_{}", v.name),
                    statistic: format!("slope of the per-sigma_end calibrated {} over sigma_end (per kPa)", v.name),
                    value: t.slope,
                    p_value: t.p_value,
                    detail: format!("95% interval [{:.3e}, {:.3e}] per kPa, {} dof", t.slope_ci95.0, t.slope_ci95.1, t.dof),
                    significant: t.p_value < 0.05,
                });
            }
        }
    } else {
        limitations.push(format!(
            "{} sigma_end measured: a drift of the calibrated parameters over sigma_end needs three or more (a slope with an interval) and is not tested",
            rows.len()
        ));
    }
    // A response off at every sigma_end with one sign, under the global calibration.
    let mut responses: Vec<&str> = obs.iter().map(|o| o.response.as_str()).collect();
    responses.dedup();
    responses.sort();
    responses.dedup();
    for r in responses {
        let z: Vec<f64> = obs.iter().filter(|o| o.response == r).map(|o| base.z(o, global)).collect();
        if z.len() < 2 {
            continue;
        }
        let one_sign = z.iter().all(|v| *v > 0.0) || z.iter().all(|v| *v < 0.0);
        let mz = crate::stats::mean(&z);
        let stat = mz * (z.len() as f64).sqrt();
        let p = normal_two_sided_p(stat);
        if one_sign {
            out.push(Finding {
                name: format!("one_sign_{r}"),
                statistic: format!("mean standardized residual of {r} over the sigma_end (global calibration)"),
                value: mz,
                p_value: p,
                detail: format!(
                    "{} at every one of {} sigma_end; z = {}",
                    if mz > 0.0 { "over" } else { "under" },
                    z.len(),
                    z.iter().map(|v| format!("{v:.2}")).collect::<Vec<_>>().join(", ")
                ),
                significant: p < 0.05,
            });
        }
    }
    // The measured (phi_inc, phi_crit) against the attainable region of the baseline.
    let s = &base.settings;
    if let (Some(tx), Some(ty)) = (s.targets.first(), s.validation.as_ref()) {
        let mut worst: Option<(f64, f64, f64)> = None;
        for l in &base.levels {
            let (Some(mx), Some(my)) = (
                obs.iter().find(|o| o.sigma_end_kpa == l.sigma_end_kpa && o.response == tx.response),
                obs.iter().find(|o| o.sigma_end_kpa == l.sigma_end_kpa && o.response == ty.response),
            ) else {
                continue;
            };
            let (Some(xm), Some(ym)) = (l.models.get(&tx.response), l.models.get(&ty.response)) else { continue };
            let vars: Vec<Variable> = base.variables.iter().take(2).cloned().collect();
            if vars.len() < 2 {
                continue;
            }
            let mut fixed = l.held.clone();
            for v in base.variables.iter().skip(2) {
                fixed.insert(v.name.clone(), global[&v.name]);
            }
            let reg = crate::region::attainable(xm, ym, &vars, &fixed, (mx.measured, my.measured), 41)?;
            let u = (mx.uncertainty.powi(2) + my.uncertainty.powi(2)).sqrt();
            if worst.is_none_or(|w| reg.distance > w.1) {
                worst = Some((l.sigma_end_kpa, reg.distance, u));
            }
        }
        if let Some((at, d, u)) = worst {
            let p = 1.0 - normal_cdf(d / u);
            out.push(Finding {
                name: "outside_attainable".into(),
                statistic: format!(
                    "largest distance of the measured ({}, {}) from the baseline's attainable region over the design (deg)",
                    tx.response, ty.response
                ),
                value: d,
                p_value: if d > 0.0 { p } else { 1.0 },
                detail: format!("at {at} kPa; measurement uncertainty {u:.2} deg"),
                significant: d > 0.0 && p < 0.05,
            });
        }
    }
    // The held-out response predicted by the targets' global calibration.
    let held: Vec<&Observation> = obs.iter().filter(|o| !o.target).collect();
    if !held.is_empty() {
        let z: Vec<f64> = held.iter().map(|o| base.z(o, targets_only)).collect();
        let chi2: f64 = z.iter().map(|v| v * v).sum();
        let p = chi2_sf(chi2, z.len() as f64);
        out.push(Finding {
            name: format!("heldout_{}", held[0].response),
            statistic: format!("RMS standardized residual of {} predicted from the targets' global calibration", held[0].response),
            value: rms(&z),
            p_value: p,
            detail: format!("z = {} (chi-square {chi2:.2}, {} dof)", z.iter().map(|v| format!("{v:.2}")).collect::<Vec<_>>().join(", "), z.len()),
            significant: p < 0.05,
        });
    } else {
        limitations.push("the material has no measured validation response (phi_crit): the held-out check is not made".into());
    }
    // The global calibration's misfit.
    let z: Vec<f64> = obs.iter().map(|o| base.z(o, global)).collect();
    let chi2: f64 = z.iter().map(|v| v * v).sum();
    let dof = z.len() as f64 - base.variables.len() as f64;
    if dof >= 1.0 {
        let p = chi2_sf(chi2, dof);
        out.push(Finding {
            name: "global_misfit".into(),
            statistic: "chi-square of the global calibration over every measured response".into(),
            value: chi2,
            p_value: p,
            detail: format!("{} observations, {} parameters, {dof} dof", z.len(), base.variables.len()),
            significant: p < 0.05,
        });
    }
    Ok(out)
}

/// Runs the diagnosis of `material` against the library's baseline and `candidates`.
pub fn diagnose(library: &Path, file: &CandidatesFile, candidates: &[ModelSpec], material: &Material, opts: &DiagnoseOptions<'_>) -> Result<Diagnosis> {
    let decision = file.decision.clone();
    let mut limitations = Vec::new();
    (opts.log)(&format!("baseline {} (family {})", file.baseline.name, file.baseline.family));
    let base = FittedModel::fit(library, &file.baseline, opts.registry, material)?;
    let obs = observations(material, &base.settings);
    if obs.is_empty() {
        return Err(CalibError::invalid(format!(
            "material `{}` has no shear-cell row with the responses the models need ({})",
            material.name,
            base.settings.responses().join(", ")
        )));
    }
    for t in base.settings.targets.iter().chain(base.settings.validation.iter()) {
        let missing: Vec<String> = material
            .shear_cell
            .iter()
            .filter(|r| measured_value(r, &t.measured, base.settings.pair_modulus_pa).is_err())
            .map(|r| format!("{} kPa", r.sigma_end_kpa))
            .collect();
        if !missing.is_empty() {
            limitations.push(format!("`{}` is not measured at {}: left out there", t.measured, missing.join(", ")));
        }
    }
    check_models_cover(&base, &obs)?;
    if material.poured_bulk_density_g_cm3.is_some() {
        limitations
            .push("the poured bulk density is measured without consolidation, the rig's solid fraction at sigma_end: no residual is formed from it".into());
    }
    let mut sigmas: Vec<f64> = obs.iter().map(|o| o.sigma_end_kpa).collect();
    sigmas.sort_by(|a, b| a.partial_cmp(b).unwrap());
    sigmas.dedup();
    if sigmas.len() < 2 {
        limitations.push("one sigma_end measured: no sigma_end can be left out, so no held-out error is formed".into());
    }
    let targets_only = global_fit(&base, obs.iter().filter(|o| o.target).collect(), decision.seed)?;
    let base_score = score(&base, &obs, &decision, None)?;
    let found = findings(&base, &obs, &base_score.parameters, &targets_only.parameters, &mut limitations)?;
    let mut scored = Vec::new();
    let mut fitted = Vec::new();
    for c in candidates {
        (opts.log)(&format!("candidate {} (family {})", c.name, c.family));
        let m = FittedModel::fit(library, c, opts.registry, material)?;
        check_models_cover(&m, &obs)?;
        scored.push(score(&m, &obs, &decision, Some(base_score.ln_evidence))?);
        fitted.push(m);
    }
    let mut order: Vec<usize> = (0..scored.len()).collect();
    order.sort_by(|a, b| scored[*b].evidence.partial_cmp(&scored[*a].evidence).unwrap_or(std::cmp::Ordering::Equal));
    let beats = |s: &Scored| s.evidence >= decision.min_ln_bayes_factor && s.heldout_error.zip(base_score.heldout_error).is_none_or(|(c, b)| c < b);
    let named = order.first().copied().filter(|&i| beats(&scored[i]));
    let tied_with: Vec<String> = match named {
        Some(i) => order
            .iter()
            .skip(1)
            .filter(|&&j| beats(&scored[j]) && scored[i].evidence - scored[j].evidence < decision.tie_ln_bayes_factor)
            .map(|&j| scored[j].name.clone())
            .collect(),
        None => vec![],
    };
    // DEM at the calibrated values, before and after.
    let (runs_before, runs_after, seeds) = match &opts.verify_seeds {
        Some(seeds) if !seeds.is_empty() => {
            let before = run_dem(&base, &base_score.parameters, &sigmas, seeds, opts, "baseline")?;
            let after = match named {
                Some(i) => Some(run_dem(&fitted[i], &scored[i].parameters, &sigmas, seeds, opts, &scored[i].name)?),
                None => None,
            };
            (Some(before), after, seeds.clone())
        }
        _ => {
            limitations.push("not verified by DEM: the residuals are the response models' values".into());
            (None, None, vec![])
        }
    };
    let residuals_before = residuals(&base, &base_score.parameters, &obs, runs_before.as_ref());
    let (residuals_after, extended, heldout_after) = match named {
        Some(i) => {
            (residuals(&fitted[i], &scored[i].parameters, &obs, runs_after.as_ref().or(None)), Some(scored[i].parameters.clone()), scored[i].heldout_error)
        }
        None => (residuals_before.clone(), None, base_score.heldout_error),
    };
    let zb: Vec<f64> = residuals_before.iter().map(|r| r.z).collect();
    let za: Vec<f64> = residuals_after.iter().map(|r| r.z).collect();
    let gain = Gain { rms_before: rms(&zb), rms_after: rms(&za), heldout_before: base_score.heldout_error, heldout_after };
    // A global calibration on the edge of its family's design: the evidence is what the box
    // allows, and the family's design should extend there.
    for (m, sc) in std::iter::once((&base, &base_score)).chain(named.map(|i| (&fitted[i], &scored[i]))) {
        let edges = edge_variables(m, &sc.parameters);
        if !edges.is_empty() {
            limitations.push(format!(
                "`{}`'s global calibration lies on the edge of family `{}`'s design in {}: the response models do not reach beyond it; extend the family's design there and rerun",
                sc.name,
                sc.family,
                edges.join(", ")
            ));
        }
    }
    // The independent check, from the rig config at the lowest sigma_end (the global
    // calibration's particles and contact law are the same at every sigma_end).
    let independent = match opts.independent {
        Some(ch) => {
            (opts.log)(&format!("independent check {} (baseline)", ch.name));
            let before = (ch.run)(&base.rig_config(sigmas[0], &base_score.parameters)?, "baseline")?;
            let after = match named {
                Some(i) => {
                    (opts.log)(&format!("independent check {} ({})", ch.name, scored[i].name));
                    Some((ch.run)(&fitted[i].rig_config(sigmas[0], &scored[i].parameters)?, &scored[i].name)?)
                }
                None => None,
            };
            Some(IndependentResult { name: ch.name.clone(), unit: ch.unit.clone(), measured: ch.measured, tolerance: ch.tolerance.clone(), before, after })
        }
        None => None,
    };
    let ranked: Vec<Scored> = order.iter().map(|&i| scored[i].clone()).collect();
    Ok(Diagnosis {
        independent,
        material: material.name.clone(),
        pair_modulus_pa: base.settings.pair_modulus_pa,
        baseline: Baseline {
            model: file.baseline.name.clone(),
            family: file.baseline.family.clone(),
            per_sigma_end: base.per_sigma.rows.iter().map(|r| (r.sigma_end_kpa, r.calibration.best().values.clone(), r.calibration.best().max_error)).collect(),
            global: base_score.parameters.clone(),
            global_targets_only: targets_only.parameters,
        },
        observations: obs,
        residuals_before,
        findings: found,
        candidates: ranked,
        baseline_score: base_score,
        named_cause: named.map(|i| scored[i].name.clone()).unwrap_or_else(|| "none".into()),
        tied_with,
        extended,
        residuals_after,
        gain,
        decision,
        limitations,
        verify_seeds: seeds,
    })
}
