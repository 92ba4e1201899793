//! The workflows behind `demcal campaign analyze` and `demcal calibrate`: factorial analysis of
//! a campaign's responses with plots, and the calibration of a measured material at each of its
//! sigma_end (thesis sections 6.1 to 6.3, Table 6.3).

use crate::calibrate::{calibrate_observed, interpolate, Calibration, CalibrationOptions, CalibrationProblem, Interpolated, Target, Variable};
use crate::campaign::Campaign;
use crate::dimensional::THESIS_PAIR_MODULUS_PA;
use crate::error::{CalibError, Result};
use crate::factorial::{anova, main_effects, Anova, AnovaOptions, Dataset};
use crate::measured::{Material, ShearCellRow};
use crate::optimize::{Nsga2, Observer};
use crate::response::{correlations, fit_model, Correlation, ResponseModel};
use demcal_core::registry::Registry;
use demcal_core::rig::RigContext;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// The analysis of one response.
#[derive(Clone, Debug, Serialize)]
pub struct ResponseAnalysis {
    pub anova: Anova,
    pub selected: Vec<String>,
    /// The response model on the selected terms (all runs).
    pub model: ResponseModel,
}

#[derive(Clone, Debug, Serialize)]
pub struct Analysis {
    pub responses: Vec<ResponseAnalysis>,
    pub correlations: Vec<Correlation>,
}

/// ANOVA, term selection and a model per response; plots into `out_dir` when given.
pub fn analyze(data: &Dataset, responses: &[String], opts: &AnovaOptions, out_dir: Option<&Path>) -> Result<Analysis> {
    // A factor held at one value in every run has no effect to estimate.
    let (varying, _held) = data.varying();
    let data = &varying;
    let mut out = Vec::new();
    if let Some(d) = out_dir {
        std::fs::create_dir_all(d).map_err(|e| CalibError::io(format!("creating {}", d.display()), e))?;
    }
    for r in responses {
        let a = anova(data, r, opts)?;
        let selected = a.selected();
        let model = fit_model(data, r, &selected, &[], &BTreeMap::new())?;
        if let Some(d) = out_dir {
            let w = |name: String, figure: demcal_plot::Figure| figure.write(&d.join(name));
            w(format!("main-effects-{r}.svg"), crate::plots::main_effects_svg(&main_effects(data, r)?, r))?;
            w(format!("interactions-{r}.svg"), crate::plots::interactions_svg(data, r))?;
            w(format!("pareto-{r}.svg"), crate::plots::pareto_svg(&a))?;
        }
        out.push(ResponseAnalysis { anova: a, selected, model });
    }
    let sub =
        Dataset { responses: data.responses.iter().filter(|(k, _)| responses.contains(k)).map(|(k, v)| (k.clone(), v.clone())).collect(), ..data.clone() };
    Ok(Analysis { responses: out, correlations: correlations(&sub) })
}

/// A target: a campaign response against a measured quantity (`phi_inc_deg`,
/// `phi_crit_deg`, `cohesion_star` = c / E', `cohesion_pa`, `cohesion_kpa`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetSpec {
    pub response: String,
    pub measured: String,
}

/// The `[calibration]` table of a campaign config; defaults follow the thesis.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrationSettings {
    /// E' used to make the measurements dimensionless (c* = c / E', sigma* = sigma_end / E').
    pub pair_modulus_pa: f64,
    pub variables: Vec<String>,
    /// The design factor set by the measurement's sigma_end (sigma_end / E').
    pub stress_factor: String,
    /// Values of other factors the models use.
    pub fixed: BTreeMap<String, f64>,
    pub targets: Vec<TargetSpec>,
    pub validation: Option<TargetSpec>,
    /// The rig response that a measured consolidated bulk density is held against, as a solid
    /// fraction (bulk over apparent density): `solid_fraction`. Used by the diagnosis where a
    /// material reports `bulk_density_g_cm3`; not a target of the per-sigma_end calibration.
    pub density_response: Option<String>,
    /// Model terms per response; a response without terms uses the significant ones.
    pub models: BTreeMap<String, Vec<String>>,
    /// Factors entering the models as log10.
    pub log10: Vec<String>,
    pub tolerance: f64,
    pub alpha: f64,
    pub holm: bool,
    pub seed: u64,
    pub population: usize,
    pub generations: usize,
    /// The measured materials this campaign is the model of (`demcal report` calibrates only
    /// these on it); empty: every material.
    pub materials: Vec<String>,
    /// Whether `demcal report` takes this family when no `--family` is given (false: a family
    /// only the diagnosis's candidates use).
    pub report: bool,
}

impl Default for CalibrationSettings {
    fn default() -> Self {
        CalibrationSettings {
            pair_modulus_pa: THESIS_PAIR_MODULUS_PA,
            variables: vec!["mu".into(), "gamma_star".into()],
            stress_factor: "sigma_star".into(),
            fixed: BTreeMap::new(),
            targets: vec![
                TargetSpec { response: "phi_inc_deg".into(), measured: "phi_inc_deg".into() },
                TargetSpec { response: "cohesion_star".into(), measured: "cohesion_star".into() },
            ],
            validation: Some(TargetSpec { response: "phi_crit_deg".into(), measured: "phi_crit_deg".into() }),
            density_response: None,
            models: BTreeMap::new(),
            log10: vec![],
            tolerance: 0.05,
            alpha: 0.05,
            holm: false,
            seed: 1,
            population: 60,
            generations: 120,
            materials: vec![],
            report: true,
        }
    }
}

/// The measured quantities a target may name.
pub const MEASURED_QUANTITIES: [&str; 6] = ["phi_inc_deg", "phi_crit_deg", "cohesion_kpa", "cohesion_pa", "cohesion_star", "sigma_star"];

/// The 1-based line of `key` in the `[calibration]` table (or a sub-table of it) of a TOML text.
fn calibration_key_line(text: &str, key: &str) -> Option<usize> {
    let mut in_table = false;
    for (n, line) in text.lines().enumerate() {
        let l = line.trim();
        if l.starts_with('[') {
            let name = l.trim_start_matches('[').split(']').next().unwrap_or("").trim();
            in_table = name == "calibration" || name.starts_with("calibration.");
            if name == format!("calibration.{key}") {
                return Some(n + 1);
            }
            continue;
        }
        if in_table && l.strip_prefix(key).is_some_and(|r| r.trim_start().starts_with('=') || r.starts_with('.')) {
            return Some(n + 1);
        }
    }
    None
}

impl CalibrationSettings {
    pub fn from_plan(plan: &crate::campaign::Plan) -> Result<Self> {
        match &plan.calibration {
            None => Ok(Self::default()),
            Some(t) => t.clone().try_into().map_err(|e| CalibError::invalid(format!("[calibration] of the campaign config: {e}"))),
        }
    }

    /// Checks the `[calibration]` table of a campaign config against its plan and the rig's
    /// responses: every key known (the TOML parser names key, line and column), every name a
    /// design factor, response or measured quantity, the calibrated variables bounded.
    pub fn check_config(text: &str, config_path: &Path, plan: &crate::campaign::Plan, rig_responses: &[String]) -> Result<Self> {
        #[derive(Deserialize)]
        struct Only {
            #[serde(default)]
            calibration: Option<CalibrationSettings>,
        }
        let Some(settings) =
            toml::from_str::<Only>(text).map_err(|e| CalibError::file(config_path, format!("[calibration]: {}", e.to_string().trim_end())))?.calibration
        else {
            // A campaign without the table need not be one for `calibrate`.
            return Ok(Self::default());
        };
        let bad = |key: &str, msg: String| {
            let at = calibration_key_line(text, key).map(|l| format!(":{l}")).unwrap_or_default();
            CalibError::invalid(format!("{}{at}: [calibration] {key}: {msg}", config_path.display()))
        };
        let factors = plan.design.factor_names();
        let factor = |key: &str, name: &str| -> Result<()> {
            if factors.iter().any(|f| f == name) {
                Ok(())
            } else {
                Err(bad(key, format!("`{name}` is no design factor; the design has {}", factors.join(", "))))
            }
        };
        let response = |key: &str, name: &str| -> Result<()> {
            if rig_responses.iter().any(|r| r == name) {
                Ok(())
            } else {
                Err(bad(key, format!("`{name}` is no response of the rig; it returns {}", rig_responses.join(", "))))
            }
        };
        for v in &settings.variables {
            factor("variables", v)?;
            let e = plan.space.iter().find(|e| &e.factor == v);
            if e.is_none_or(|e| e.bounds.is_none()) {
                return Err(bad("variables", format!("calibrated variable `{v}` needs `bounds = [low, high]` in its [[space]] entry")));
            }
        }
        if settings.variables.is_empty() {
            return Err(bad("variables", "names no variable to calibrate".into()));
        }
        factor("stress_factor", &settings.stress_factor)?;
        for f in settings.fixed.keys() {
            factor("fixed", f)?;
        }
        for f in &settings.log10 {
            factor("log10", f)?;
        }
        if settings.targets.is_empty() {
            return Err(bad("targets", "names no target".into()));
        }
        for (key, t) in settings.targets.iter().map(|t| ("targets", t)).chain(settings.validation.iter().map(|t| ("validation", t))) {
            response(key, &t.response)?;
            if !MEASURED_QUANTITIES.contains(&t.measured.as_str()) {
                return Err(bad(key, format!("unknown measured quantity `{}`; known: {}", t.measured, MEASURED_QUANTITIES.join(", "))));
            }
        }
        if let Some(r) = &settings.density_response {
            response("density_response", r)?;
        }
        for (r, terms) in &settings.models {
            response("models", r)?;
            for t in terms {
                crate::response::parse_term(t, &factors).map_err(|e| bad("models", format!("model of `{r}`: {e}")))?;
            }
        }
        if !(settings.tolerance > 0.0) {
            return Err(bad("tolerance", format!("{} must be positive (a relative error, 0.05 for 5%)", settings.tolerance)));
        }
        if !(settings.alpha > 0.0 && settings.alpha < 1.0) {
            return Err(bad("alpha", format!("{} must lie between 0 and 1", settings.alpha)));
        }
        if !(settings.pair_modulus_pa > 0.0) {
            return Err(bad("pair_modulus_pa", format!("{} must be positive", settings.pair_modulus_pa)));
        }
        if settings.population < 4 || settings.generations == 0 {
            return Err(bad(
                if settings.population < 4 { "population" } else { "generations" },
                "NSGA-II needs a population of 4 or more and 1 or more generations".into(),
            ));
        }
        Ok(settings)
    }

    /// The responses the calibration uses: the targets' and the validation's.
    /// The rig response a measured bulk density is held against: `density_response`, else
    /// `solid_fraction`.
    pub fn density_response_name(&self) -> String {
        self.density_response.clone().unwrap_or_else(|| crate::diagnose::DENSITY_RESPONSE.to_string())
    }

    pub fn responses(&self) -> Vec<String> {
        let mut r: Vec<String> = self.targets.iter().map(|t| t.response.clone()).collect();
        if let Some(v) = &self.validation {
            r.push(v.response.clone());
        }
        r
    }
}

/// A measured quantity of a shear-cell row by name.
pub fn measured_value(row: &ShearCellRow, name: &str, pair_modulus_pa: f64) -> Result<f64> {
    match name {
        "phi_inc_deg" => Ok(row.phi_inc_deg),
        "phi_crit_deg" => row.phi_crit_deg.ok_or_else(|| CalibError::invalid(format!("the row at {} kPa has no phi_crit_deg", row.sigma_end_kpa))),
        "cohesion_kpa" => Ok(row.cohesion_kpa),
        "cohesion_pa" => Ok(row.cohesion_kpa * 1e3),
        "cohesion_star" => Ok(row.cohesion_kpa * 1e3 / pair_modulus_pa),
        "sigma_star" => Ok(row.sigma_end_kpa * 1e3 / pair_modulus_pa),
        other => Err(CalibError::unknown("measured quantity", other, MEASURED_QUANTITIES)),
    }
}

/// The calibration at one sigma_end (a row of Table 6.3).
#[derive(Clone, Debug, Serialize)]
pub struct RowReport {
    pub sigma_end_kpa: f64,
    pub stress_value: f64,
    /// Whether the models were fitted at a design level of the stress factor (folded).
    pub at_design_level: bool,
    pub models: Vec<ResponseModel>,
    pub calibration: Calibration,
    /// Rig inputs at the best solution (path, value).
    pub inputs: BTreeMap<String, f64>,
    /// Every factor the models use at the best solution: the calibrated values, the stress
    /// factor's level and the held factors.
    pub point: BTreeMap<String, f64>,
    /// Partial validation: (response, model prediction, measured, relative error).
    pub validation: Option<(String, f64, f64, f64)>,
    /// `--verify`: the rig run at the calibrated values, per seed, against every target and
    /// the validation.
    pub verify: Vec<Verified>,
    /// The rig config at the calibrated values (what `--verify` runs).
    #[serde(skip)]
    pub rig_config: toml::Table,
    pub warnings: Vec<String>,
}

#[derive(Clone, Debug, Serialize)]
pub struct MaterialReport {
    pub material: String,
    pub rows: Vec<RowReport>,
    /// Each variable interpolated at the requested sigma_end (kPa).
    pub interpolations: Vec<(String, Interpolated)>,
}

/// A response of the rig run at the calibrated values (one run per seed) against its
/// measurement.
#[derive(Clone, Debug, Serialize)]
pub struct Verified {
    pub response: String,
    pub measured: f64,
    pub seeds: Vec<i64>,
    /// The rig's value per seed (`None`: undefined in that run).
    pub values: Vec<Option<f64>>,
    /// Mean over the seeds that define it.
    pub mean: f64,
    /// Sample standard deviation over the seeds (`None` below two runs).
    pub std: Option<f64>,
    /// |mean - measured| / |measured|.
    pub rel_error: f64,
}

/// The response a rig reports as 1 when its pre-shear reached steady state and 0 when not.
pub const PRESHEAR_CONVERGED: &str = "preshear_converged";

/// Which cases a calibration uses and what it reports.
#[derive(Clone, Default)]
pub struct CalibrateOptions<'a> {
    /// Run the rig at the calibrated values with this registry and compare.
    pub verify: Option<&'a Registry>,
    /// Seeds of the verification runs (the rig's `seed_key`; empty: the base config's seed).
    pub verify_seeds: Vec<i64>,
    /// Verification runs at once (default 1).
    pub jobs: usize,
    /// Where each verification run writes its files (`<dir>/<sigma_end>kPa-seed<N>/`).
    pub verify_out: Option<std::path::PathBuf>,
    /// Rig config keys set in the verification runs only (dotted path, value), e.g.
    /// `("profile", "standard")` to check on a larger cell what was calibrated on the library's.
    pub verify_set: Vec<(String, toml::Value)>,
    /// sigma_end (kPa) to interpolate the calibrated values at.
    pub interpolate_kpa: Vec<f64>,
    /// Leave failed cases out instead of stopping.
    pub skip_failed: bool,
    /// Use cases whose pre-shear did not reach steady state (`preshear_converged` = 0).
    pub allow_unconverged: bool,
}

/// Calibrates `material` against the campaign's response models at each measured sigma_end;
/// `observer` sees NSGA-II's generations and the polishes' iterations.
pub fn calibrate_material(
    campaign: &Campaign,
    material: &Material,
    settings: &CalibrationSettings,
    options: &CalibrateOptions<'_>,
    observer: &mut dyn Observer,
) -> Result<MaterialReport> {
    let responses = settings.responses();
    let unconverged = campaign.flagged(PRESHEAR_CONVERGED, options.skip_failed)?;
    let mut case_notes = Vec::new();
    if !unconverged.is_empty() {
        let which = format!(
            "{} of {} cases did not reach steady state in the pre-shear ({PRESHEAR_CONVERGED} = 0: cases {})",
            unconverged.len(),
            campaign.plan.design.cases.len(),
            crate::campaign::case_list(&unconverged)
        );
        if !options.allow_unconverged {
            return Err(CalibError::invalid(format!(
                "campaign {}: {which}; their responses are no critical-state values. Rerun them with a longer pre-shear (`preshear_max_travel_d`), or use them anyway with `--allow-unconverged`",
                campaign.dir.display()
            )));
        }
        case_notes.push(format!("{which}; used as told (--allow-unconverged)"));
    }
    let data = campaign.dataset(&responses, options.skip_failed)?;
    let plan = &campaign.plan;
    let space = plan.parameter_space();
    let sk = data.factor_index(&settings.stress_factor)?;
    let levels = data.levels(sk);
    // Terms per response: given, or the significant ones of the ANOVA.
    let mut terms: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for r in &responses {
        data.response(r)?;
        let t = match settings.models.get(r) {
            Some(t) => t.clone(),
            None => anova(&data.varying().0, r, &AnovaOptions { alpha: settings.alpha, holm: settings.holm, interactions: true })?.selected(),
        };
        terms.insert(r.clone(), t);
    }
    let mut variables = Vec::new();
    let mut design_range = BTreeMap::new();
    for v in &settings.variables {
        let k = data.factor_index(v)?;
        let e = space.entry(v)?;
        let [lo, hi] = e.bounds.ok_or_else(|| CalibError::invalid(format!("calibrated variable `{v}` needs `bounds = [low, high]` in its [[space]] entry")))?;
        variables.push(Variable { name: v.clone(), low: lo, high: hi, log: e.log });
        let l = data.levels(k);
        design_range.insert(v.clone(), (l[0], l[l.len() - 1]));
    }
    // Other factors the models use and the settings do not fix: held at the centre of their levels.
    let mut held = settings.fixed.clone();
    let mut held_notes = case_notes;
    for (k, f) in data.factors.iter().enumerate() {
        if settings.variables.contains(f) || *f == settings.stress_factor || held.contains_key(f) {
            continue;
        }
        let users: Vec<&String> = terms.iter().filter(|(_, t)| t.iter().any(|t| t.split('*').any(|x| x == f))).map(|(r, _)| r).collect();
        if !users.is_empty() {
            let l = data.levels(k);
            let c = 0.5 * (l[0] + l[l.len() - 1]);
            held.insert(f.clone(), c);
            held_notes.push(format!(
                "`{f}` enters the model of {} but is not calibrated; held at the centre of its levels, {c:.4e} (set `fixed = {{ {f} = ... }}` in [calibration] to choose)",
                users.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(", ")
            ));
        }
    }
    let mut rows = Vec::new();
    for row in &material.shear_cell {
        let s = measured_value(row, "sigma_star", settings.pair_modulus_pa)?;
        let level = levels.iter().copied().find(|l| (l - s).abs() <= 0.01 * l.abs());
        let mut warnings = held_notes.clone();
        let mut fixed = held.clone();
        let fit_fixed: BTreeMap<String, f64> = match level {
            Some(l) => [(settings.stress_factor.clone(), l)].into(),
            None => {
                warnings.push(format!("{} = {s:.3e} is no design level ({levels:?}); the full models are evaluated there", settings.stress_factor));
                BTreeMap::new()
            }
        };
        fixed.insert(settings.stress_factor.clone(), level.unwrap_or(s));
        let mut models = Vec::new();
        for r in &responses {
            let m = fit_model(&data, r, &terms[r], &settings.log10, &fit_fixed)?;
            warnings.extend(m.warnings.iter().cloned());
            models.push(m);
        }
        let targets: Vec<Target> = settings
            .targets
            .iter()
            .zip(&models)
            .map(|(t, m)| Ok(Target { model: m.clone(), measured: measured_value(row, &t.measured, settings.pair_modulus_pa)? }))
            .collect::<Result<_>>()?;
        let problem = CalibrationProblem::new(variables.clone(), fixed.clone(), targets)?;
        let opts = CalibrationOptions {
            tolerance: settings.tolerance,
            nsga: Nsga2 { pop_size: settings.population, generations: settings.generations, seed: settings.seed, ..Default::default() },
            ..Default::default()
        };
        let cal = calibrate_observed(&problem, &design_range, &opts, observer)?;
        warnings.extend(cal.warnings.iter().cloned());
        let best = cal.best().clone();
        let mut point = fixed.clone();
        point.extend(best.values.clone());
        let validation = match &settings.validation {
            Some(v) => match measured_value(row, &v.measured, settings.pair_modulus_pa) {
                Ok(meas) => {
                    let pred = models.last().unwrap().predict(&point)?;
                    Some((v.response.clone(), pred, meas, ((pred - meas) / meas).abs()))
                }
                Err(_) => None,
            },
            None => None,
        };
        // Rig inputs at the best solution: design factors from the solution, the fixed values,
        // or the centre of their levels.
        let names = plan.design.factor_names();
        let values = crate::library::factor_values(&names, &data, &point);
        let (cfg, set) = space.apply(&plan.rig, &names, &values)?;
        rows.push(RowReport {
            sigma_end_kpa: row.sigma_end_kpa,
            stress_value: s,
            at_design_level: level.is_some(),
            models,
            calibration: cal,
            inputs: set.into_iter().collect(),
            point: point.clone(),
            validation,
            verify: Vec::new(),
            rig_config: cfg,
            warnings,
        });
    }
    if let Some(reg) = options.verify {
        verify_rows(campaign, material, settings, &mut rows, reg, options)?;
    }
    let mut interpolations = Vec::new();
    for v in &settings.variables {
        let pts: Vec<(f64, f64)> = rows.iter().map(|r| (r.sigma_end_kpa, r.calibration.best().values[v])).collect();
        for &at in &options.interpolate_kpa {
            interpolations.push((v.clone(), interpolate(&pts, at)?));
        }
    }
    Ok(MaterialReport { material: material.name.clone(), rows, interpolations })
}

/// Sets one `verify_set` key of a verification run's rig config: a key the config holds keeps
/// its kind (a number stays a number, a name a name), so a misspelt value is refused here rather
/// than by the rig after the calibration.
fn set_verify_key(cfg: &mut toml::Table, path: &str, value: &toml::Value) -> Result<()> {
    crate::space::set_path_checked(cfg, path, value.clone(), |old, new| {
        let number = |v: &toml::Value| v.is_float() || v.is_integer();
        if old.type_str() == new.type_str() || (number(old) && number(new)) {
            Ok(())
        } else {
            Err(CalibError::invalid(format!(
                "verification key `{path}` = {new} is a {}, but the rig config holds a {} there ({old})",
                new.type_str(),
                old.type_str()
            )))
        }
    })
}

/// Runs the rig at each row's calibrated values once per seed (on `options.jobs` threads)
/// and fills the rows' `verify`: every target and the validation, simulated against measured.
fn verify_rows(
    campaign: &Campaign,
    material: &Material,
    settings: &CalibrationSettings,
    rows: &mut [RowReport],
    registry: &Registry,
    options: &CalibrateOptions<'_>,
) -> Result<()> {
    let plan = &campaign.plan;
    let base_seed = plan.seed_key.as_ref().and_then(|k| crate::space::get_path(&plan.rig, k)).and_then(|v| v.as_integer());
    let seeds: Vec<i64> = if options.verify_seeds.is_empty() { vec![base_seed.unwrap_or(1)] } else { options.verify_seeds.clone() };
    if seeds.len() > 1 && plan.seed_key.is_none() {
        return Err(CalibError::invalid(format!(
            "verification with {} seeds needs the campaign's `seed_key` (the rig config key of its seed, e.g. `seed_key = \"seed\"`) in {}",
            seeds.len(),
            campaign.dir.display()
        )));
    }
    let mut jobs_list = Vec::new();
    for (ri, row) in rows.iter().enumerate() {
        for &seed in &seeds {
            let mut cfg = row.rig_config.clone();
            for (path, value) in &options.verify_set {
                set_verify_key(&mut cfg, path, value)?;
            }
            if let Some(k) = &plan.seed_key {
                crate::space::set_path_value(&mut cfg, k, toml::Value::Integer(seed))?;
            }
            jobs_list.push((ri, seed, cfg));
        }
    }
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..options.jobs.max(1).min(jobs_list.len()) {
            scope.spawn(|| loop {
                let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some((ri, seed, cfg)) = jobs_list.get(k) else { break };
                // Each run kept beside its files (responses, details, stage times; not its time
                // series): a stopped report resumes, a rerun reads what it has.
                let run = match options.verify_out.as_ref().map(|d| d.join(format!("{}kPa-seed{seed}", rows[*ri].sigma_end_kpa))) {
                    Some(dir) => crate::library::run_kept(registry, cfg, &dir).map(|k| k.output).map_err(|e| e.to_string()),
                    None => registry
                        .build_rig(cfg)
                        .and_then(|rig| rig.run(&RigContext { registry, output_dir: None, threads: 1, progress: None }))
                        .map_err(|e| e.to_string()),
                };
                results.lock().unwrap_or_else(|p| p.into_inner()).push((*ri, *seed, run));
            });
        }
    });
    let mut results = results.into_inner().unwrap_or_else(|p| p.into_inner());
    results.sort_by_key(|(ri, seed, _)| (*ri, *seed));
    let mut checks: Vec<&TargetSpec> = settings.targets.iter().collect();
    checks.extend(settings.validation.iter());
    for (ri, row) in rows.iter_mut().enumerate() {
        let runs: Vec<(i64, demcal_core::rig::RigOutput)> = results
            .iter()
            .filter(|(r, _, _)| *r == ri)
            .map(|(_, seed, run)| match run {
                Ok(o) => Ok((*seed, o.clone())),
                Err(e) => Err(CalibError::invalid(format!("{}: the verification run at {} kPa (seed {seed}) failed: {e}", material.name, row.sigma_end_kpa))),
            })
            .collect::<Result<_>>()?;
        let shear_row = material.shear_cell.iter().find(|r| r.sigma_end_kpa == row.sigma_end_kpa).expect("rows follow the material's shear cell rows");
        for t in &checks {
            let Ok(measured) = measured_value(shear_row, &t.measured, settings.pair_modulus_pa) else { continue };
            let values: Vec<Option<f64>> = runs.iter().map(|(_, o)| o.response(&t.response).filter(|v| v.is_finite())).collect();
            let defined: Vec<f64> = values.iter().flatten().copied().collect();
            if defined.is_empty() {
                row.warnings.push(format!("verification: `{}` is undefined in every run", t.response));
                continue;
            }
            let mean = crate::stats::mean(&defined);
            let std = crate::stats::sample_variance(&defined).map(f64::sqrt);
            row.verify.push(Verified {
                response: t.response.clone(),
                measured,
                seeds: runs.iter().map(|(s, _)| *s).collect(),
                values,
                mean,
                std,
                rel_error: ((mean - measured) / measured).abs(),
            });
        }
    }
    Ok(())
}
