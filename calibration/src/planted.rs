//! A virtual tester for tests that hide an effect: it draws a hidden truth (a model of the
//! candidates file, or the baseline, with parameters inside its family's design range), runs the
//! DEM rig at it at each consolidation stress, adds measurement noise and writes what a tester
//! reports, a `measured-powders/1` file, and nothing else. The truth stays with the caller; the
//! diagnosis sees only the file.
//!
//! The reported uncertainty is the tester's repeatability: the measurement noise added here
//! (the documented defaults of [`crate::measured`]) combined with the scatter of the rig itself
//! from one fill to the next, which a tester would see in repeated tests. The latter is the
//! baseline family's seed scatter at that stress (its replicated cases), so it is known without
//! the truth. A [`Tester`] with `bulk_density` also reports the consolidated bulk density at
//! each stress (the runs' solid fraction times the particles' density, 2% noise), as ring shear
//! testers do beside the locus.

use crate::diagnose::CandidatesFile;
use crate::error::{CalibError, Result};
use crate::measured::{default_cohesion_uncertainty_kpa, ShearCellRow, DEFAULT_BULK_DENSITY_RELATIVE_UNCERTAINTY, DEFAULT_PHI_UNCERTAINTY_DEG};
use crate::workflow::CalibrationSettings;
use demcal_core::registry::Registry;
use demcal_core::rig::{RigContext, RigOutput};
use rand::{Rng, SeedableRng};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// The hidden truth of a planted measurement.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Truth {
    /// `none` (the baseline model) or a candidate's name.
    pub cause: String,
    pub family: String,
    /// The family's calibrated variables at the truth.
    pub parameters: BTreeMap<String, f64>,
    pub seed: u64,
}

/// What the virtual tester does: how many fills it averages per stress, and whether it reports
/// the consolidated bulk density beside the locus (as ring shear testers do).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tester {
    pub repeats: usize,
    pub bulk_density: bool,
}

impl Tester {
    /// A tester of `repeats` fills reporting the locus only.
    pub fn fills(repeats: usize) -> Self {
        Tester { repeats: repeats.max(1), bulk_density: false }
    }
}

/// The particles' density (g/cm^3) of a family's rig config, the apparent density a planted
/// material reports with a bulk density.
fn particle_density_g_cm3(campaign: &crate::campaign::Campaign) -> Result<f64> {
    crate::space::get_path(&campaign.plan.rig, "particles.density_kg_m3")
        .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
        .map(|rho| rho / 1e3)
        .ok_or_else(|| {
            CalibError::invalid(format!("family `{}`: its rig config sets no `particles.density_kg_m3`, which a bulk density needs", campaign.plan.name))
        })
}

/// The baseline family's responses a tester's uncertainty needs (the seed scatter of each).
fn scatter_responses(settings: &CalibrationSettings, tester: &Tester) -> Vec<String> {
    let mut r = settings.responses();
    if tester.bulk_density {
        r.push(settings.density_response_name());
    }
    r
}

/// A standard normal draw (Box-Muller).
fn normal(rng: &mut rand_chacha::ChaCha8Rng) -> f64 {
    let (u1, u2): (f64, f64) = (rng.gen::<f64>().max(1e-300), rng.gen());
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Draws a truth with `seed`: the cause (`cause`, or uniformly among `none` and the
/// candidates), and each variable of its family uniformly (in log10 for log variables) over
/// the central `inner` fraction of its design range, or of the range `within` gives it (the
/// effect size a test states; clipped to the design range).
pub fn draw(
    file: &CandidatesFile,
    library: &Path,
    registry: &Registry,
    seed: u64,
    cause: Option<&str>,
    inner: f64,
    within: &BTreeMap<String, (f64, f64)>,
) -> Result<Truth> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let names: Vec<String> = std::iter::once("none".to_string()).chain(file.candidates.iter().map(|c| c.name.clone())).collect();
    let cause = match cause {
        Some(c) if names.iter().any(|n| n == c) => c.to_string(),
        Some(c) => return Err(CalibError::unknown("cause", c, names)),
        None => names[rng.gen_range(0..names.len())].clone(),
    };
    let family =
        if cause == "none" { file.baseline.family.clone() } else { file.candidates.iter().find(|c| c.name == cause).expect("a known cause").family.clone() };
    let campaign = crate::library::open_family(library, &family, registry)?;
    let settings = CalibrationSettings::from_plan(&campaign.plan)?;
    let data = campaign.dataset(&settings.responses(), false)?;
    let space = campaign.plan.parameter_space();
    let mut parameters = BTreeMap::new();
    for v in &settings.variables {
        let l = data.levels(data.factor_index(v)?);
        let (mut lo, mut hi) = (l[0], l[l.len() - 1]);
        if let Some((a, b)) = within.get(v) {
            (lo, hi) = (a.max(lo), b.min(hi));
        }
        let f = 0.5 * (1.0 - inner) + inner * rng.gen::<f64>();
        let x = if space.entry(v)?.log { 10f64.powf(lo.log10() + f * (hi.log10() - lo.log10())) } else { lo + f * (hi - lo) };
        parameters.insert(v.clone(), x);
    }
    Ok(Truth { cause, family, parameters, seed })
}

/// Runs the rig at `truth` at each of the baseline family's stress levels, `tester.repeats`
/// fills per stress (seeds `1000 + 10 truth.seed + r`, apart from the library's seeds) averaged as
/// a tester averages repeated tests, adds the tester's noise and returns the measured-data file's
/// text (one material, `name`); the reported uncertainty is `sqrt(u^2 + s^2 / repeats)`, s the
/// baseline family's seed scatter at that stress. The bulk density's noise comes from a stream of
/// its own, so a tester that also reports it reports the same locus.
pub fn measure(truth: &Truth, file: &CandidatesFile, library: &Path, registry: &Registry, name: &str, tester: &Tester, jobs: usize) -> Result<String> {
    let repeats = tester.repeats.max(1);
    let campaign = crate::library::open_family(library, &truth.family, registry)?;
    let settings = CalibrationSettings::from_plan(&campaign.plan)?;
    let baseline = crate::library::open_family(library, &file.baseline.family, registry)?;
    let bset = CalibrationSettings::from_plan(&baseline.plan)?;
    let bdata = baseline.dataset(&scatter_responses(&bset, tester), false)?;
    let sk = bdata.factor_index(&bset.stress_factor)?;
    let levels = bdata.levels(sk);
    let responses = settings.responses();
    let mut jobs_list = Vec::new();
    for &s in &levels {
        let mut values = truth.parameters.clone();
        values.insert(settings.stress_factor.clone(), s);
        let base = crate::library::config_at(&campaign, &values, &responses)?;
        for r in 0..repeats {
            let mut cfg = base.clone();
            if let Some(k) = &campaign.plan.seed_key {
                crate::space::set_path_value(&mut cfg, k, toml::Value::Integer(1000 + 10 * truth.seed as i64 + r as i64))?;
            }
            jobs_list.push((s, cfg));
        }
    }
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..jobs.max(1).min(jobs_list.len()) {
            scope.spawn(|| loop {
                let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some((_, cfg)) = jobs_list.get(k) else { break };
                let r = registry.build_rig(cfg).and_then(|rig| rig.run(&RigContext { registry, output_dir: None, threads: 1, progress: None }));
                results.lock().unwrap_or_else(|p| p.into_inner()).push((k, r));
            });
        }
    });
    let mut results = results.into_inner().unwrap_or_else(|p| p.into_inner());
    results.sort_by_key(|r| r.0);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(truth.seed ^ 0x007e_57e5);
    let mut density_rng = rand_chacha::ChaCha8Rng::seed_from_u64(truth.seed ^ 0xde_5e);
    let e = settings.pair_modulus_pa;
    let apparent = if tester.bulk_density { Some(particle_density_g_cm3(&campaign)?) } else { None };
    let mut text = header(name, apparent);
    let mut outputs: Vec<RigOutput> = Vec::new();
    for (k, r) in results {
        outputs.push(r.map_err(|err| CalibError::invalid(format!("the planted measurement at level {} failed: {err}", jobs_list[k].0)))?);
    }
    for (li, &s) in levels.iter().enumerate() {
        let runs = &outputs[li * repeats..(li + 1) * repeats];
        let mean = |resp: &str| -> Result<f64> {
            let v: Vec<f64> = runs.iter().filter_map(|o| o.response(resp)).filter(|v| v.is_finite()).collect();
            if v.is_empty() {
                return Err(CalibError::invalid(format!("the planted runs at {s} give no `{resp}`")));
            }
            Ok(crate::stats::mean(&v))
        };
        let (phi_inc, phi_crit, c_star) = (mean("phi_inc_deg")?, mean("phi_crit_deg")?, mean("cohesion_star")?);
        let level = bdata.subset(sk, s);
        let mut row = Reported::at(s, e, phi_inc, c_star, phi_crit, &level, repeats);
        if let Some(rho_p) = apparent {
            row = row.with_bulk_density(mean(&settings.density_response_name())?, rho_p, &level, &bset.density_response_name(), repeats);
        }
        let noisy = Reported {
            phi_inc_deg: row.phi_inc_deg + DEFAULT_PHI_UNCERTAINTY_DEG * normal(&mut rng),
            cohesion_kpa: (row.cohesion_kpa + row.measurement_cohesion_kpa * normal(&mut rng)).max(1e-3),
            phi_crit_deg: row.phi_crit_deg + DEFAULT_PHI_UNCERTAINTY_DEG * normal(&mut rng),
            bulk_density_g_cm3: row.bulk_density_g_cm3.map(|rho| rho * (1.0 + DEFAULT_BULK_DENSITY_RELATIVE_UNCERTAINTY * normal(&mut density_rng))),
            ..row
        };
        noisy.write(&mut text);
    }
    text.push_str("]\n");
    Ok(text)
}

/// The consolidation stress of level `s` (sigma*, `e` = E') as a tester writes it, in kPa to
/// two decimals: 0.4, 2, 4.
fn tester_kpa(s: f64, e: f64) -> f64 {
    (s * e / 1e3 * 100.0).round() / 100.0
}

/// One stress level as a tester reports it: the values and their standard uncertainties.
#[derive(Clone, Copy, Debug)]
struct Reported {
    sigma_end_kpa: f64,
    phi_inc_deg: f64,
    cohesion_kpa: f64,
    phi_crit_deg: f64,
    /// The measurement's own cohesion uncertainty (the documented default), without the rig's.
    measurement_cohesion_kpa: f64,
    u_phi_inc_deg: f64,
    u_cohesion_kpa: f64,
    u_phi_crit_deg: f64,
    /// The consolidated bulk density (g/cm^3) and its uncertainty, where the tester reports it.
    bulk_density_g_cm3: Option<f64>,
    u_bulk_density_g_cm3: f64,
}

/// The measured file's text up to its shear-cell rows: one material, with its apparent density
/// where the tester reports bulk densities.
fn header(name: &str, apparent_g_cm3: Option<f64>) -> String {
    let apparent = apparent_g_cm3.map(|rho| format!("apparent_density_g_cm3 = {rho}\n")).unwrap_or_default();
    format!("schema = \"{}\"\n\n[[material]]\nname = \"{name}\"\n{apparent}shear_cell = [\n", crate::measured::MEASURED_SCHEMA)
}

impl Reported {
    /// The values at stress level `s` (sigma*, `e` = E') with the tester's uncertainty: the
    /// measurement's (the documented defaults) and the rig's fill-to-fill scatter `s_fill`
    /// (the baseline family's replicated cases at that level) over `repeats` averaged fills,
    /// `sqrt(u^2 + s_fill^2 / repeats)`.
    fn at(s: f64, e: f64, phi_inc_deg: f64, c_star: f64, phi_crit_deg: f64, level: &crate::factorial::Dataset, repeats: usize) -> Self {
        let sigma_end_kpa = tester_kpa(s, e);
        let row = ShearCellRow::new(sigma_end_kpa, phi_inc_deg, (c_star * e / 1e3).max(0.0), None);
        let u_c = default_cohesion_uncertainty_kpa(&row);
        let n = repeats.max(1) as f64;
        let scatter = |resp: &str| crate::library::seed_scatter(level, resp).ok().flatten().map(|x| x.0).unwrap_or(0.0);
        Reported {
            sigma_end_kpa,
            phi_inc_deg,
            cohesion_kpa: row.cohesion_kpa,
            phi_crit_deg,
            measurement_cohesion_kpa: u_c,
            u_phi_inc_deg: (DEFAULT_PHI_UNCERTAINTY_DEG.powi(2) + scatter("phi_inc_deg").powi(2) / n).sqrt(),
            u_cohesion_kpa: (u_c.powi(2) + (scatter("cohesion_star") * e / 1e3).powi(2) / n).sqrt(),
            u_phi_crit_deg: (DEFAULT_PHI_UNCERTAINTY_DEG.powi(2) + scatter("phi_crit_deg").powi(2) / n).sqrt(),
            bulk_density_g_cm3: None,
            u_bulk_density_g_cm3: 0.0,
        }
    }

    /// The row with the consolidated bulk density of solid fraction `solid_fraction` of
    /// particles of density `rho_p` (g/cm^3): 2% of the value (the documented default) with the
    /// baseline family's fill-to-fill scatter of the solid fraction over `repeats` fills.
    fn with_bulk_density(self, solid_fraction: f64, rho_p: f64, level: &crate::factorial::Dataset, scatter_response: &str, repeats: usize) -> Self {
        let rho = solid_fraction * rho_p;
        let s_fill = crate::library::seed_scatter(level, scatter_response).ok().flatten().map(|x| x.0).unwrap_or(0.0) * rho_p;
        let u = ((DEFAULT_BULK_DENSITY_RELATIVE_UNCERTAINTY * rho).powi(2) + s_fill.powi(2) / repeats.max(1) as f64).sqrt();
        Reported { bulk_density_g_cm3: Some(rho), u_bulk_density_g_cm3: u, ..self }
    }

    fn write(&self, text: &mut String) {
        let density = match self.bulk_density_g_cm3 {
            Some(rho) => format!(", bulk_density_g_cm3 = {rho:.4}, bulk_density_uncertainty_g_cm3 = {:.4}", self.u_bulk_density_g_cm3),
            None => String::new(),
        };
        let _ = writeln!(
            text,
            "  {{ sigma_end_kpa = {}, phi_inc_deg = {:.2}, cohesion_kpa = {:.4}, phi_crit_deg = {:.2}, phi_inc_uncertainty_deg = {:.2}, cohesion_uncertainty_kpa = {:.4}, phi_crit_uncertainty_deg = {:.2}{density} }},",
            self.sigma_end_kpa, self.phi_inc_deg, self.cohesion_kpa, self.phi_crit_deg, self.u_phi_inc_deg, self.u_cohesion_kpa, self.u_phi_crit_deg
        );
    }
}

/// The Asimov measurement of `truth` (Cowan, Cranmer, Gross and Vitells, Eur. Phys. J. C 71
/// (2011) 1554): the truth family's response models at the truth, without noise, reported with
/// the uncertainty of a tester averaging `repeats` fills. Its diagnosis gives the evidence a
/// study at that many repeats sees in its median draw, without a DEM run: a tool to plan a power
/// study (how many fills, which effect sizes), never a measurement, since it takes the truth's
/// own family's models for the rig.
pub fn expected(truth: &Truth, file: &CandidatesFile, library: &Path, registry: &Registry, name: &str, tester: &Tester) -> Result<String> {
    let repeats = tester.repeats.max(1);
    let baseline = crate::library::open_family(library, &file.baseline.family, registry)?;
    let bset = CalibrationSettings::from_plan(&baseline.plan)?;
    let bdata = baseline.dataset(&scatter_responses(&bset, tester), false)?;
    let sk = bdata.factor_index(&bset.stress_factor)?;
    let levels = bdata.levels(sk);
    let e = bset.pair_modulus_pa;
    let spec = if truth.cause == "none" {
        file.baseline.clone()
    } else {
        file.candidates
            .iter()
            .find(|c| c.name == truth.cause)
            .cloned()
            .ok_or_else(|| CalibError::unknown("cause", &truth.cause, file.candidates.iter().map(|c| c.name.clone())))?
    };
    // The models are fitted at the levels a tester reports; the values of this placeholder only
    // steer the per-sigma_end calibration that the fit also runs, which is not used here.
    // A placeholder bulk density makes the fit include the density's model.
    let placeholder = |kpa: f64| ShearCellRow { bulk_density_g_cm3: tester.bulk_density.then_some(0.5), ..ShearCellRow::new(kpa, 35.0, 0.1 * kpa, Some(40.0)) };
    let kpa: Vec<f64> = levels.iter().map(|&s| tester_kpa(s, e)).collect();
    let truth_family = crate::library::open_family(library, &spec.family, registry)?;
    let apparent = if tester.bulk_density { Some(particle_density_g_cm3(&truth_family)?) } else { None };
    let material = crate::measured::Material {
        name: name.to_string(),
        mean_diameter_um: None,
        apparent_density_g_cm3: apparent,
        poured_bulk_density_g_cm3: None,
        tapped_bulk_density_g_cm3: None,
        flodex_index_mm: None,
        aspect_ratio: None,
        shear_cell: kpa.iter().map(|&k| placeholder(k)).collect(),
        yield_locus: Vec::new(),
    };
    let model = crate::diagnose::FittedModel::fit(library, &spec, registry, &material)?;
    let mut text = header(name, apparent);
    for (&s, &k) in levels.iter().zip(&kpa) {
        let p = |resp: &str| model.predict(k, resp, &truth.parameters);
        let level = bdata.subset(sk, s);
        let mut row = Reported::at(s, e, p("phi_inc_deg")?, p("cohesion_star")?, p("phi_crit_deg")?, &level, repeats);
        if let Some(rho_p) = apparent {
            row = row.with_bulk_density(p(&model.settings.density_response_name())?, rho_p, &level, &bset.density_response_name(), repeats);
        }
        row.write(&mut text);
    }
    text.push_str("]\n");
    Ok(text)
}
