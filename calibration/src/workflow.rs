//! The workflows behind `demcal campaign analyze` and `demcal calibrate`: factorial analysis of
//! a campaign's responses with plots, and the calibration of a measured material at each of its
//! sigma_end (thesis sections 6.1 to 6.3, Table 6.3).

use crate::calibrate::{calibrate, interpolate, Calibration, CalibrationOptions, CalibrationProblem, Interpolated, Target, Variable};
use crate::campaign::Campaign;
use crate::dimensional::THESIS_PAIR_MODULUS_PA;
use crate::error::{CalibError, Result};
use crate::factorial::{anova, main_effects, Anova, AnovaOptions, Dataset};
use crate::measured::{Material, ShearCellRow};
use crate::nsga2::Nsga2;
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
            models: BTreeMap::new(),
            log10: vec![],
            tolerance: 0.05,
            alpha: 0.05,
            holm: false,
            seed: 1,
            population: 60,
            generations: 120,
        }
    }
}

impl CalibrationSettings {
    pub fn from_plan(plan: &crate::campaign::Plan) -> Result<Self> {
        match &plan.calibration {
            None => Ok(Self::default()),
            Some(t) => t.clone().try_into().map_err(|e| CalibError::invalid(format!("[calibration] of the campaign config: {e}"))),
        }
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
        other => {
            Err(CalibError::unknown("measured quantity", other, ["phi_inc_deg", "phi_crit_deg", "cohesion_kpa", "cohesion_pa", "cohesion_star", "sigma_star"]))
        }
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
    /// Partial validation: (response, model prediction, measured, relative error).
    pub validation: Option<(String, f64, f64, f64)>,
    /// `--verify`: (response, rig value, measured, relative error) for every target and the validation.
    pub verify: Vec<(String, f64, f64, f64)>,
    pub warnings: Vec<String>,
}

#[derive(Clone, Debug, Serialize)]
pub struct MaterialReport {
    pub material: String,
    pub rows: Vec<RowReport>,
    /// Each variable interpolated at the requested sigma_end (kPa).
    pub interpolations: Vec<(String, Interpolated)>,
}

/// Calibrates `material` against the campaign's response models at each measured sigma_end.
pub fn calibrate_material(
    campaign: &Campaign,
    material: &Material,
    settings: &CalibrationSettings,
    verify: Option<&Registry>,
    interpolate_kpa: &[f64],
) -> Result<MaterialReport> {
    let data = campaign.dataset()?;
    let plan = &campaign.plan;
    let space = plan.parameter_space();
    let sk = data.factor_index(&settings.stress_factor)?;
    let levels = data.levels(sk);
    let mut responses: Vec<String> = settings.targets.iter().map(|t| t.response.clone()).collect();
    if let Some(v) = &settings.validation {
        responses.push(v.response.clone());
    }
    // Terms per response: given, or the significant ones of the ANOVA.
    let mut terms: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for r in &responses {
        data.response(r)?;
        let t = match settings.models.get(r) {
            Some(t) => t.clone(),
            None => anova(&data, r, &AnovaOptions { alpha: settings.alpha, holm: settings.holm, interactions: true })?.selected(),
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
    let mut held_notes = Vec::new();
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
        let cal = calibrate(&problem, &design_range, &opts)?;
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
        let values: Vec<f64> = names
            .iter()
            .enumerate()
            .map(|(k, n)| {
                point.get(n).copied().unwrap_or_else(|| {
                    let l = data.levels(k);
                    0.5 * (l[0] + l[l.len() - 1])
                })
            })
            .collect();
        let (cfg, set) = space.apply(&plan.rig, &names, &values)?;
        let mut verified = Vec::new();
        if let Some(reg) = verify {
            let rig = reg.build_rig(&cfg)?;
            let out = rig.run(&RigContext { registry: reg, output_dir: None, threads: 1, progress: None })?;
            let mut checks: Vec<&TargetSpec> = settings.targets.iter().collect();
            if let Some(v) = &settings.validation {
                checks.push(v);
            }
            for t in checks {
                if let (Some(y), Ok(meas)) = (out.response(&t.response), measured_value(row, &t.measured, settings.pair_modulus_pa)) {
                    verified.push((t.response.clone(), y, meas, ((y - meas) / meas).abs()));
                }
            }
        }
        rows.push(RowReport {
            sigma_end_kpa: row.sigma_end_kpa,
            stress_value: s,
            at_design_level: level.is_some(),
            models,
            calibration: cal,
            inputs: set.into_iter().collect(),
            validation,
            verify: verified,
            warnings,
        });
    }
    let mut interpolations = Vec::new();
    for v in &settings.variables {
        let pts: Vec<(f64, f64)> = rows.iter().map(|r| (r.sigma_end_kpa, r.calibration.best().values[v])).collect();
        for &at in interpolate_kpa {
            interpolations.push((v.clone(), interpolate(&pts, at)?));
        }
    }
    Ok(MaterialReport { material: material.name.clone(), rows, interpolations })
}
