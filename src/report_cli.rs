//! `demcal report`: the thesis's calibration on the response library, as one Markdown report
//! with its figures (SVG and PNG) and `report.json`: the library's provenance and cost, the
//! factorial analysis and response models of each family (R^2, residual standard error against
//! the seed scatter), each powder calibrated per sigma_end (Table 6.3 layout) and verified by
//! DEM at the calibrated values, beside the thesis's own figures, the calibrated surface
//! energy's trend over sigma_end, and the attainable (phi_inc, phi_crit) region of each family
//! with the powders' measured points.

use clap::Args;
use demcal::calibration as cal;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct ReportArgs {
    /// The response library root (one folder per model family).
    #[arg(long, default_value = "library")]
    pub library: PathBuf,
    /// Measured powders (`schema = "measured-powders/1"`).
    #[arg(long)]
    pub measured: PathBuf,
    /// Materials to calibrate, comma separated (default: every material of the file).
    #[arg(long, value_delimiter = ',')]
    pub material: Vec<String>,
    /// Families to use, comma separated (default: every family of the library).
    #[arg(long, value_delimiter = ',')]
    pub family: Vec<String>,
    /// Where report.md, report.json and the figures go.
    #[arg(long)]
    pub out: PathBuf,
    /// DEM verification runs per calibrated row (seeds).
    #[arg(long, default_value_t = 2)]
    pub verify_seeds: usize,
    /// Skip the DEM verification (the report then says the calibration is unverified).
    #[arg(long)]
    pub no_verify: bool,
    /// Set a rig config key in the verification runs only, KEY=VALUE (repeatable), e.g.
    /// `profile=standard` to check on a larger cell what the library's cell calibrated.
    #[arg(long, value_name = "KEY=VALUE", value_parser = crate::calibration_cli::parse_config_setting)]
    pub verify_set: Vec<(String, toml::Value)>,
    /// Runs at once (default: the number of cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// The thesis's own DEM figures to compare with (default: data/thesis-simulation-results.toml
    /// where it exists).
    #[arg(long)]
    pub thesis: Option<PathBuf>,
    /// Run the Flodex index search (thesis section 6.5, `<library>/flodex.toml`) with each
    /// material's calibrated set, against its measured `flodex_index_mm` (minutes per search).
    #[arg(long)]
    pub flodex: bool,
    /// The thesis's particle factories to run with --flodex (Fig. 6.17), comma separated.
    #[arg(long, value_delimiter = ',', default_value = "1")]
    pub flodex_factories: Vec<u8>,
}

/// One Flodex index search of Table 6.6.
#[derive(Serialize)]
struct FlodexRow {
    material: String,
    /// The thesis's particle factory (Fig. 6.17).
    factory: u8,
    measured_mm: f64,
    within_one_disk: bool,
    /// The thesis's DEM index for this material and factory (where its shape matches).
    thesis_mm: Option<f64>,
    measured_poured_kg_m3: Option<f64>,
    /// Poured bulk over apparent (particle) density: the powder's poured solid fraction.
    measured_solid_fraction: Option<f64>,
    mu: f64,
    outcome: crate::flodex_validation::FlodexOutcome,
}

fn e2s<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// A row of the thesis's Table 6.3 / 6.4.
#[derive(Clone, Debug, Default, Serialize)]
struct ThesisRow {
    sigma_end_kpa: f64,
    mu: Option<f64>,
    gamma_star: Option<f64>,
    gamma_j_m2: Option<f64>,
    partial_validation_error_pct: Option<f64>,
}

/// The thesis's calibrations of `material` (aspect ratio 1: spheres).
fn thesis_rows(thesis: &Option<toml::Table>, material: &str, aspect_ratio: f64) -> Vec<ThesisRow> {
    let Some(t) = thesis else { return vec![] };
    let Some(list) = t.get("calibration").and_then(|c| c.as_array()) else { return vec![] };
    let num = |v: &toml::Value, k: &str| v.get(k).and_then(|x| x.as_float().or_else(|| x.as_integer().map(|i| i as f64)));
    list.iter()
        .filter(|c| c.get("material").and_then(|m| m.as_str()) == Some(material) && num(c, "aspect_ratio") == Some(aspect_ratio))
        .flat_map(|c| c.get("rows").and_then(|r| r.as_array()).cloned().unwrap_or_default())
        .map(|r| ThesisRow {
            sigma_end_kpa: num(&r, "sigma_end_kpa").unwrap_or(f64::NAN),
            mu: num(&r, "mu"),
            gamma_star: num(&r, "gamma_star"),
            gamma_j_m2: num(&r, "gamma_j_m2"),
            partial_validation_error_pct: num(&r, "partial_validation_error_pct"),
        })
        .collect()
}

#[derive(Serialize)]
struct ModelRow {
    response: String,
    sigma_end_kpa: f64,
    equation: String,
    r2: f64,
    n: usize,
    residual_std_error: f64,
    seed_scatter: Option<f64>,
    /// Where design points are replicated: the R^2 of the point means (section 6.3's check),
    /// runs per point and the lack-of-fit p-value.
    r2_means: Option<f64>,
    runs_per_point: Option<f64>,
    lack_of_fit_p: Option<f64>,
}

#[derive(Serialize)]
struct RegionRow {
    material: String,
    sigma_end_kpa: f64,
    measured: (f64, f64),
    inside: bool,
    distance_deg: f64,
    nearest: BTreeMap<String, f64>,
    nearest_point: (f64, f64),
}

#[derive(Serialize)]
struct FamilyReport {
    family: String,
    /// E' of the Pi groups (Pa) and the model particles' mean diameter (m).
    pair_modulus_pa: f64,
    model_diameter_m: f64,
    /// The particles' aspect ratio (1: spheres).
    aspect_ratio: f64,
    manifest: Option<cal::library::Manifest>,
    models: Vec<ModelRow>,
    materials: Vec<cal::workflow::MaterialReport>,
    gamma_trends: Vec<(String, Option<cal::region::Trend>)>,
    regions: Vec<RegionRow>,
    flodex: Vec<FlodexRow>,
    warnings: Vec<String>,
}

/// The thesis's DEM Flodex index (Tables 6.6 and 6.7) for a material, factory and shape.
fn thesis_flodex(thesis: &Option<toml::Table>, material: &str, factory: u8, aspect_ratio: f64) -> Option<f64> {
    let rows = thesis.as_ref()?.get("flodex")?.as_array()?;
    let row = rows.iter().find(|r| r.get("material").and_then(|v| v.as_str()) == Some(material))?;
    let ar = row.get("aspect_ratio").and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))?;
    if (ar - aspect_ratio).abs() > 1e-9 {
        return None;
    }
    let v = row.get("dem_mm")?.get(format!("factory{factory}"))?;
    v.as_float().or_else(|| v.as_integer().map(|i| i as f64))
}

fn fmt_opt(v: Option<f64>, f: impl Fn(f64) -> String) -> String {
    v.map(f).unwrap_or_else(|| "-".into())
}

/// Runs `demcal report`.
pub fn run(a: ReportArgs, plugins: &[PathBuf]) -> Result<(), String> {
    let mut reg = demcal::builtin_registry().map_err(e2s)?;
    demcal::core::dynamic::load_libraries(&mut reg, plugins).map_err(e2s)?;
    let measured = cal::measured::MeasuredFile::load(&a.measured).map_err(e2s)?;
    let materials: Vec<&cal::measured::Material> = if a.material.is_empty() {
        measured.materials.iter().collect()
    } else {
        a.material.iter().map(|m| measured.material(m)).collect::<cal::Result<_>>().map_err(e2s)?
    };
    // Without --family: every family whose [calibration] does not say `report = false`.
    let families = if a.family.is_empty() {
        cal::library::families(&a.library)
            .map_err(e2s)?
            .into_iter()
            .filter(|f| {
                cal::campaign::Campaign::open(&a.library.join(f))
                    .ok()
                    .and_then(|c| cal::workflow::CalibrationSettings::from_plan(&c.plan).ok())
                    .is_none_or(|s| s.report)
            })
            .collect()
    } else {
        a.family.clone()
    };
    if families.is_empty() {
        return Err(format!("the library {} holds no family; build one with {}", a.library.display(), cal::library::build_commands(&a.library, "spheres_jkr")));
    }
    let thesis_path = a.thesis.clone().or_else(|| Some(PathBuf::from("data/thesis-simulation-results.toml")).filter(|p| p.exists()));
    let thesis: Option<toml::Table> = match &thesis_path {
        Some(p) => Some(std::fs::read_to_string(p).map_err(|e| format!("reading {}: {e}", p.display()))?.parse().map_err(|e| format!("{}: {e}", p.display()))?),
        None => None,
    };
    let fig = a.out.join("figures");
    std::fs::create_dir_all(&fig).map_err(|e| format!("creating {}: {e}", fig.display()))?;
    let jobs = a.jobs.unwrap_or_else(rayon::current_num_threads);
    let mut reports = Vec::new();
    for family in &families {
        // A family that models none of the requested materials is left out before it is checked.
        if let Ok(plan) = cal::campaign::Campaign::open(&a.library.join(family)) {
            let s = cal::workflow::CalibrationSettings::from_plan(&plan.plan).map_err(e2s)?;
            if !s.materials.is_empty() && !materials.iter().any(|m| s.materials.contains(&m.name)) {
                eprintln!("family {family}: models {} only; left out", s.materials.join(", "));
                continue;
            }
        }
        let c = cal::library::open_family(&a.library, family, &reg).map_err(e2s)?;
        let settings = cal::workflow::CalibrationSettings::from_plan(&c.plan).map_err(e2s)?;
        if settings.targets.is_empty() {
            return Err(format!(
                "family `{family}` has no [calibration] settings in {}; add them (see library/spheres_jkr/campaign.toml) and replan",
                c.dir.join(cal::library::FAMILY_CONFIG).display()
            ));
        }
        eprintln!("family {family}: {} cases", c.plan.design.cases.len());
        let manifest = cal::library::Manifest::load(&c.dir).ok();
        let responses = settings.responses();
        let data = c.dataset(&responses, false).map_err(e2s)?;
        // Factorial analysis: main effects, interactions and Pareto charts per response.
        let fam_fig = fig.join(family);
        cal::workflow::analyze(
            &data,
            &responses,
            &cal::factorial::AnovaOptions { alpha: settings.alpha, holm: settings.holm, interactions: true },
            Some(&fam_fig),
        )
        .map_err(e2s)?;
        // The model particles' d: the Pi groups' reference `d` (a value or a rig config path).
        let model_diameter_m = match c.plan.references.get("d") {
            Some(cal::space::Reference::Value(v)) => *v,
            Some(cal::space::Reference::Path(p)) => cal::space::get_path(&c.plan.rig, p).and_then(|v| v.as_float()).unwrap_or(f64::NAN),
            None => f64::NAN,
        };
        let shape = cal::space::get_path(&c.plan.rig, "particles.shape").and_then(|v| v.as_str()).unwrap_or("sphere");
        let aspect_ratio =
            if shape == "sphere" { 1.0 } else { cal::space::get_path(&c.plan.rig, "particles.aspect_ratio").and_then(|v| v.as_float()).unwrap_or(1.0) };
        let mut fr = FamilyReport {
            family: family.clone(),
            pair_modulus_pa: settings.pair_modulus_pa,
            model_diameter_m,
            aspect_ratio,
            manifest,
            models: vec![],
            materials: vec![],
            gamma_trends: vec![],
            regions: vec![],
            flodex: vec![],
            warnings: vec![],
        };
        let mut drawn_regions = std::collections::BTreeSet::new();
        for m in materials.iter().filter(|m| settings.materials.is_empty() || settings.materials.contains(&m.name)) {
            eprintln!("  calibrating {} ...", m.name);
            let options = cal::workflow::CalibrateOptions {
                verify: (!a.no_verify).then_some(&reg),
                verify_seeds: crate::calibration_cli::verify_seeds(&c, a.verify_seeds),
                jobs,
                verify_out: Some(a.out.join("runs").join(family).join(&m.name)),
                verify_set: a.verify_set.clone(),
                interpolate_kpa: vec![],
                skip_failed: false,
                allow_unconverged: true,
            };
            let mut quiet = cal::optimize::NoObserver;
            let r = cal::workflow::calibrate_material(&c, m, &settings, &options, &mut quiet).map_err(e2s)?;
            // Response models and their residual standard error against the seed scatter, per
            // sigma_end (the models are the same for every material; record them once).
            if fr.models.is_empty() {
                for row in &r.rows {
                    for model in &row.models {
                        let p = model.coefficients.len();
                        let rse = (model.residuals.iter().map(|e| e * e).sum::<f64>() / (model.n.saturating_sub(p)).max(1) as f64).sqrt();
                        fr.models.push(ModelRow {
                            response: model.response.clone(),
                            sigma_end_kpa: row.sigma_end_kpa,
                            equation: model.equation(),
                            r2: model.r2,
                            n: model.n,
                            residual_std_error: rse,
                            seed_scatter: model.replication.as_ref().map(|r| r.pure_error_sd),
                            r2_means: model.replication.as_ref().map(|r| r.r2_means),
                            runs_per_point: model.replication.as_ref().map(|r| r.runs_per_point),
                            lack_of_fit_p: model.replication.as_ref().and_then(|r| r.lack_of_fit_p),
                        });
                    }
                }
            }
            // Pareto fronts of each row.
            let names: Vec<String> = settings.targets.iter().map(|t| t.response.clone()).collect();
            for row in &r.rows {
                cal::plots::calibration_front_svg(&row.calibration, &format!("{} at {} kPa ({family})", m.name, row.sigma_end_kpa), &names)
                    .write(&fam_fig.join(format!("front-{}-{}kPa", m.name, row.sigma_end_kpa)))
                    .map_err(e2s)?;
            }
            // The surface energy's trend over sigma_end.
            let gamma_var = settings.variables.iter().find(|v| v.contains("gamma")).cloned();
            if let Some(g) = &gamma_var {
                let x: Vec<f64> = r.rows.iter().map(|row| row.sigma_end_kpa).collect();
                let y: Vec<f64> = r.rows.iter().map(|row| row.calibration.best().values[g]).collect();
                fr.gamma_trends.push((m.name.clone(), cal::region::linear_trend(&x, &y).ok()));
            }
            // The attainable (phi_inc, phi_crit) region at each sigma_end, and this material's point.
            let target_x = settings.targets.first().map(|t| t.response.clone());
            let target_y = settings.validation.as_ref().map(|t| t.response.clone());
            if let (Some(xr), Some(yr)) = (target_x, target_y) {
                for (row, srow) in r.rows.iter().zip(&m.shear_cell) {
                    let (Some(xm), Some(ym)) = (row.models.iter().find(|md| md.response == xr), row.models.iter().find(|md| md.response == yr)) else {
                        continue;
                    };
                    let (Ok(mx), Ok(my)) = (
                        cal::workflow::measured_value(srow, &settings.targets[0].measured, settings.pair_modulus_pa),
                        cal::workflow::measured_value(srow, &settings.validation.as_ref().unwrap().measured, settings.pair_modulus_pa),
                    ) else {
                        continue;
                    };
                    let vars = design_variables(&c, &data, &settings).map_err(e2s)?;
                    let mut fixed = BTreeMap::new();
                    fixed.insert(settings.stress_factor.clone(), row.stress_value);
                    for (k, v) in &settings.fixed {
                        fixed.insert(k.clone(), *v);
                    }
                    for f in &data.factors {
                        if !fixed.contains_key(f) && !settings.variables.contains(f) {
                            let l = data.levels(data.factor_index(f).map_err(e2s)?);
                            fixed.insert(f.clone(), 0.5 * (l[0] + l[l.len() - 1]));
                        }
                    }
                    let reg = cal::region::attainable(xm, ym, &vars, &fixed, (mx, my), 41).map_err(e2s)?;
                    fr.regions.push(RegionRow {
                        material: m.name.clone(),
                        sigma_end_kpa: row.sigma_end_kpa,
                        measured: reg.measured,
                        inside: reg.inside,
                        distance_deg: reg.distance,
                        nearest: reg.nearest.clone(),
                        nearest_point: reg.nearest_point,
                    });
                    // The region is the models' (the same for every material); drawn once per stress.
                    if drawn_regions.insert(row.sigma_end_kpa.to_bits()) {
                        region_figure(&reg, family, row.sigma_end_kpa, &materials, &settings)
                            .write(&fam_fig.join(format!("attainable-{}kPa", row.sigma_end_kpa)))
                            .map_err(e2s)?;
                    }
                }
            }
            // Section 6.5: the Flodex index with the calibrated set (mu of the lowest sigma_end,
            // the nearest to the bed's stress; gamma* over sigma_end applied at the bottom stress).
            if let (true, Some(measured_mm), Some(lowest)) = (a.flodex, m.flodex_index_mm, r.rows.first()) {
                let template = crate::flodex_validation::template(&a.library)?;
                let gamma_var = settings.variables.iter().find(|v| v.contains("gamma")).cloned();
                let stress = gamma_var.map(|g| {
                    (r.rows.iter().map(|row| 1000.0 * row.sigma_end_kpa).collect(), r.rows.iter().map(|row| row.calibration.best().values[&g]).collect())
                });
                let mu = lowest.calibration.best().values.get("mu").copied().unwrap_or(f64::NAN);
                for &factory in &a.flodex_factories {
                    eprintln!("  Flodex index search for {} (factory {factory}) ...", m.name);
                    let inputs = crate::flodex_validation::FlodexInputs {
                        poured_bulk_density_kg_m3: m.poured_bulk_density_g_cm3.map(|g| 1000.0 * g),
                        gamma_star_over_sigma_end: stress.clone(),
                        factory,
                        seed: 1,
                    };
                    let cfg = crate::flodex_validation::config(&template, &lowest.rig_config, &inputs)?;
                    let dir = a.out.join("runs").join(family).join(&m.name).join(format!("flodex-factory{factory}"));
                    let outcome = crate::flodex_validation::run(&reg, &cfg, &dir)?;
                    let disks = demcal_rigs::flodex::hanson::index_disks_mm(&template);
                    fr.flodex.push(FlodexRow {
                        material: m.name.clone(),
                        factory,
                        measured_mm,
                        within_one_disk: crate::flodex_validation::within_one_disk(&disks, measured_mm, outcome.index_mm),
                        thesis_mm: thesis_flodex(&thesis, &m.name, factory, aspect_ratio),
                        measured_poured_kg_m3: m.poured_bulk_density_g_cm3.map(|g| 1000.0 * g),
                        measured_solid_fraction: m.poured_bulk_density_g_cm3.zip(m.apparent_density_g_cm3).map(|(p, a)| p / a),
                        mu,
                        outcome,
                    });
                }
            }
            fr.materials.push(r);
        }
        params_figure(&fr, &settings, &thesis).write(&fam_fig.join("calibrated-over-sigma_end")).map_err(e2s)?;
        reports.push(fr);
    }
    let md = markdown(&a, &reports, &thesis, &materials, thesis_path.as_deref());
    cal::campaign::write_atomic(&a.out.join("report.md"), md.as_bytes()).map_err(e2s)?;
    let json = serde_json::to_string_pretty(&reports).map_err(e2s)?;
    cal::campaign::write_atomic(&a.out.join("report.json"), json.as_bytes()).map_err(e2s)?;
    print!("{}", summary(&reports));
    println!("wrote {} and {}", a.out.join("report.md").display(), a.out.join("report.json").display());
    Ok(())
}

/// The calibrated variables with their design ranges (the levels the library spans).
fn design_variables(
    c: &cal::campaign::Campaign,
    data: &cal::factorial::Dataset,
    s: &cal::workflow::CalibrationSettings,
) -> cal::Result<Vec<cal::calibrate::Variable>> {
    let space = c.plan.parameter_space();
    s.variables
        .iter()
        .map(|v| {
            let l = data.levels(data.factor_index(v)?);
            Ok(cal::calibrate::Variable { name: v.clone(), low: l[0], high: l[l.len() - 1], log: space.entry(v)?.log })
        })
        .collect()
}

fn region_figure(
    reg: &cal::region::Attainable,
    family: &str,
    sigma_end_kpa: f64,
    materials: &[&cal::measured::Material],
    s: &cal::workflow::CalibrationSettings,
) -> demcal::plot::Figure {
    use demcal::plot::{Plot, Style};
    let mut p = Plot::new(&format!("attainable region of {family} at {sigma_end_kpa} kPa"), &reg.x_response, &reg.y_response);
    let x: Vec<f64> = reg.nodes.iter().map(|n| n.0).collect();
    let y: Vec<f64> = reg.nodes.iter().map(|n| n.1).collect();
    p.scatter(&x, &y, Style { radius: 1.2, ..Style::named("#999999") }, Some("models over the design's mu x gamma*"));
    for (i, m) in materials.iter().enumerate() {
        if let Some(row) = m.shear_cell.iter().find(|r| r.sigma_end_kpa == sigma_end_kpa) {
            let mx = cal::workflow::measured_value(row, &s.targets[0].measured, s.pair_modulus_pa);
            let my = s.validation.as_ref().map(|v| cal::workflow::measured_value(row, &v.measured, s.pair_modulus_pa));
            if let (Ok(mx), Some(Ok(my))) = (mx, my) {
                p.scatter(&[mx], &[my], Style { radius: 6.0, ..Style::color(i + 1) }, Some(&format!("{} (measured)", m.name)));
            }
        }
    }
    p.into()
}

fn params_figure(fr: &FamilyReport, s: &cal::workflow::CalibrationSettings, thesis: &Option<toml::Table>) -> demcal::plot::Figure {
    use demcal::plot::{Figure, Plot, Style};
    let mut plots = Vec::new();
    for v in &s.variables {
        let mut p = Plot::new(&format!("calibrated {v} over sigma_end ({})", fr.family), "sigma_end (kPa)", v);
        for (i, r) in fr.materials.iter().enumerate() {
            let x: Vec<f64> = r.rows.iter().map(|row| row.sigma_end_kpa).collect();
            let y: Vec<f64> = r.rows.iter().map(|row| row.calibration.best().values[v]).collect();
            p.line(&x, &y, Style::color(i + 1), Some(&format!("{} (demcal)", r.material)));
            p.scatter(&x, &y, Style::color(i + 1), None);
            let t = thesis_rows(thesis, &r.material, fr.aspect_ratio);
            let (tx, ty): (Vec<f64>, Vec<f64>) =
                t.iter().filter_map(|row| if v == "mu" { row.mu } else { row.gamma_star }.map(|y| (row.sigma_end_kpa, y))).unzip();
            if !tx.is_empty() {
                p.line(&tx, &ty, Style::color(i + 1).dashed(), Some(&format!("{} (thesis, EDEM)", r.material)));
            }
        }
        plots.push(p);
    }
    Figure::grid(plots, 2)
}

fn summary(reports: &[FamilyReport]) -> String {
    let mut s = String::new();
    for fr in reports {
        for m in &fr.materials {
            let _ = writeln!(s, "{} on {}:", m.material, fr.family);
            for row in &m.rows {
                let b = row.calibration.best();
                let v: Vec<String> = b.values.iter().map(|(k, v)| format!("{k} = {v:.4e}")).collect();
                let ver: Vec<String> = row
                    .verify
                    .iter()
                    .map(|v| {
                        let (k, name) = if v.response == "cohesion_star" { (fr.pair_modulus_pa, "c_pa") } else { (1.0, v.response.as_str()) };
                        format!("{name} {:.3} vs {:.3} ({:.1}%)", k * v.mean, k * v.measured, 100.0 * v.rel_error)
                    })
                    .collect();
                let _ = writeln!(
                    s,
                    "  {:>4} kPa: {}; DEM: {}",
                    row.sigma_end_kpa,
                    v.join(", "),
                    if ver.is_empty() { "not verified".into() } else { ver.join(", ") }
                );
            }
        }
    }
    s
}

fn value_of<'a>(row: &'a cal::workflow::RowReport, response: &str) -> Option<&'a cal::workflow::Verified> {
    row.verify.iter().find(|v| v.response == response)
}

fn markdown(
    a: &ReportArgs,
    reports: &[FamilyReport],
    thesis: &Option<toml::Table>,
    materials: &[&cal::measured::Material],
    thesis_path: Option<&Path>,
) -> String {
    let p = demcal::provenance();
    let mut s = String::new();
    let _ = writeln!(s, "# The thesis's calibration on demcal's DEM\n");
    let _ = writeln!(
        s,
        "Written by `demcal report --library {} --measured {} --out {}{}` (demcal {}, commit {}). \
         Every calibrated row is verified by DEM: the ring shear rig run at the calibrated values{}. \
         Measured data: `{}`{}.\n",
        a.library.display(),
        a.measured.display(),
        a.out.display(),
        format!(
            "{}{}{}{}",
            if a.no_verify { " --no-verify" } else { "" },
            a.verify_set.iter().map(|(k, v)| format!(" --verify-set {k}={v}")).collect::<String>(),
            if a.flodex { " --flodex" } else { "" },
            if a.flodex && a.flodex_factories != [1] {
                format!(" --flodex-factories {}", a.flodex_factories.iter().map(|f| f.to_string()).collect::<Vec<_>>().join(","))
            } else {
                String::new()
            }
        ),
        p.demcal_version,
        p.commit,
        if a.no_verify {
            " (skipped in this report: `--no-verify`)".to_string()
        } else if a.verify_set.is_empty() {
            format!(", {} seeds each", a.verify_seeds)
        } else {
            format!(
                ", {} seeds each, with {} (the response models stay the library's)",
                a.verify_seeds,
                a.verify_set.iter().map(|(k, v)| format!("`{k} = {v}`")).collect::<Vec<_>>().join(", ")
            )
        },
        a.measured.display(),
        thesis_path.map(|t| format!("; the thesis's own DEM figures: `{}`", t.display())).unwrap_or_default()
    );
    let _ = writeln!(s, "## The response library\n");
    let _ = writeln!(s, "| family | rig | fidelity | cases (ok) | seeds | CPU-s total | CPU-s per case (median) | config hash | commit |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
    for fr in reports {
        match &fr.manifest {
            Some(m) => {
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} ({}) | {:?} | {:.0} | {:.1} | `{}` | `{}` |",
                    fr.family,
                    m.rig,
                    m.fidelity.clone().unwrap_or_default(),
                    m.cases,
                    m.ok,
                    m.seeds,
                    m.cpu_s_total,
                    m.cpu_s_median.unwrap_or(f64::NAN),
                    m.config_hash,
                    m.provenance.commit
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "| {} | - | - | - | - | - | - | no manifest.json: `demcal campaign collect {}/{}` | - |",
                    fr.family,
                    a.library.display(),
                    fr.family
                );
            }
        }
    }
    // Where a case's time goes: the stages of the verification runs (each a full rig case).
    let mut stages: Vec<(String, Vec<f64>)> = Vec::new();
    let mut runs = 0;
    if let Ok(families) = std::fs::read_dir(a.out.join("runs")) {
        for f in families.flatten() {
            for m in std::fs::read_dir(f.path()).into_iter().flatten().flatten() {
                for r in std::fs::read_dir(m.path()).into_iter().flatten().flatten() {
                    let Ok(text) = std::fs::read_to_string(r.path().join("results.json")) else { continue };
                    let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else { continue };
                    // Ring shear runs only (a Flodex search's details name its mode).
                    let output = v.get("output").unwrap_or(&v);
                    if output["details"]["mode"].is_string() {
                        continue;
                    }
                    let Some(times) = output["stage_times"].as_array().filter(|t| !t.is_empty()) else { continue };
                    runs += 1;
                    for st in times {
                        let (name, cpu) = (st["stage"].as_str().unwrap_or("?").to_string(), st["wall_s"].as_f64().unwrap_or(0.0));
                        match stages.iter_mut().find(|(n, _)| *n == name) {
                            Some((_, v)) => v.push(cpu),
                            None => stages.push((name, vec![cpu])),
                        }
                    }
                }
            }
        }
    }
    if runs > 0 && !stages.is_empty() {
        let total: f64 = stages.iter().map(|(_, v)| v.iter().sum::<f64>()).sum();
        let _ = writeln!(
            s,
            "\nWhere a case's time goes, over this report's {runs} verification runs (wall seconds of each stage; each run \
             single-threaded, as many at once as there are cores, so wall is CPU time):\n"
        );
        let _ = writeln!(s, "| stage | mean s | share |");
        let _ = writeln!(s, "|---|---|---|");
        for (name, v) in &stages {
            let sum: f64 = v.iter().sum();
            let _ = writeln!(s, "| {name} | {:.1} | {:.0}% |", sum / v.len() as f64, 100.0 * sum / total.max(1e-300));
        }
    }
    let _ = writeln!(
        s,
        "\nRegenerate a family with `demcal campaign plan {0}/FAMILY/campaign.toml --dir {0}/FAMILY && demcal campaign run {0}/FAMILY`.\n",
        a.library.display()
    );
    for fr in reports {
        let _ = writeln!(s, "## Family `{}`\n", fr.family);
        let _ = writeln!(s, "### Response models\n");
        let _ = writeln!(
            s,
            "Fitted per sigma_end (thesis section 6.3), each with a constant. RSE: the residual standard error; seed scatter: \
             the pooled standard deviation of runs that differ only in their seed. A model whose RSE is near the seed scatter \
             explains all the library can resolve. Where every design point has several seeds, section 6.3's R^2 >= 0.95 is \
             checked on the point means (one run of the thesis's larger cell averages its own scatter; seeds of the quick cell \
             average theirs), and the lack-of-fit F test says whether the residual exceeds the seed scatter (p < 0.01: a trend \
             the terms miss).\n"
        );
        let _ = writeln!(
            s,
            "| response | sigma_end (kPa) | model | R^2 of the runs | R^2 of the point means | runs (per point) | RSE | seed scatter | lack of fit p |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
        for m in &fr.models {
            let checked = m.r2_means.unwrap_or(m.r2);
            let _ = writeln!(
                s,
                "| {} | {} | `{}` | {:.3} | {}{} | {} ({}) | {:.3e} | {} | {} |",
                m.response,
                m.sigma_end_kpa,
                m.equation,
                m.r2,
                fmt_opt(m.r2_means, |v| format!("{v:.3}")),
                if checked < 0.95 { " (< 0.95)" } else { "" },
                m.n,
                fmt_opt(m.runs_per_point, |v| format!("{v:.0}")),
                m.residual_std_error,
                fmt_opt(m.seed_scatter, |v| format!("{v:.3e}")),
                fmt_opt(m.lack_of_fit_p, |v| format!("{v:.3}"))
            );
        }
        let responses: Vec<&str> = {
            let mut v: Vec<&str> = fr.models.iter().map(|m| m.response.as_str()).collect();
            v.dedup();
            v.sort();
            v.dedup();
            v
        };
        let _ = writeln!(s, "\nFactorial analysis (main effects, interactions, Pareto of standardized effects):\n");
        for r in &responses {
            let _ = writeln!(
                s,
                "- `{r}`: [main effects](figures/{f}/main-effects-{r}.svg), [interactions](figures/{f}/interactions-{r}.svg), [Pareto](figures/{f}/pareto-{r}.svg)",
                f = fr.family
            );
        }
        for m in &fr.materials {
            let mat = materials.iter().find(|x| x.name == m.material).expect("reported materials come from the list");
            let d_um = mat.mean_diameter_um;
            let _ = writeln!(s, "\n### {} (Table 6.3 layout)\n", m.material);
            let _ = writeln!(
                s,
                "gamma = gamma* E' d at the model's d = {} mm (the thesis's column) and at the powder's d = {} (E' = {} MPa kept): \
                 the Pi group gamma* is what transfers.\n",
                fr.model_diameter_m * 1e3,
                fmt_opt(d_um, |d| format!("{d} um")),
                fr.pair_modulus_pa / 1e6
            );
            let _ = writeln!(s, "| sigma_end (kPa) | mu | gamma* | gamma at model d (J/m^2) | gamma at powder d (J/m^2) | error phi_inc (%) | error c (%) | partial validation, model (%) | solutions |");
            let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
            for row in &m.rows {
                let b = row.calibration.best();
                let g = b.values.get("gamma_star").copied();
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | {} | {:.2} | {:.2} | {} | {}{}{} |",
                    row.sigma_end_kpa,
                    fmt_opt(b.values.get("mu").copied(), |v| format!("{v:.3}")),
                    fmt_opt(g, |v| format!("{v:.3e}")),
                    fmt_opt(g, |v| format!("{:.3}", v * fr.pair_modulus_pa * fr.model_diameter_m)),
                    fmt_opt(g.zip(d_um).map(|(v, d)| v * fr.pair_modulus_pa * d * 1e-6), |v| format!("{v:.2e}")),
                    100.0 * b.errors.first().copied().unwrap_or(f64::NAN),
                    100.0 * b.errors.get(1).copied().unwrap_or(f64::NAN),
                    fmt_opt(row.validation.as_ref().map(|v| v.3), |v| format!("{:.2}", 100.0 * v)),
                    row.calibration.solutions.len(),
                    if row.calibration.converged { "" } else { ", not converged" },
                    if b.extrapolated.is_empty() { String::new() } else { format!(", extrapolated: {}", b.extrapolated.join(", ")) }
                );
            }
            if m.rows.iter().any(|r| !r.verify.is_empty()) {
                let _ = writeln!(s, "\nVerified by DEM at the calibrated values (mean +- standard deviation over the seeds; error of the mean):\n");
                let _ = writeln!(s, "| sigma_end (kPa) | response | simulated | measured | error (%) | seeds |");
                let _ = writeln!(s, "|---|---|---|---|---|---|");
                for row in &m.rows {
                    for v in &row.verify {
                        let (scale, name) = if v.response == "cohesion_star" { (fr.pair_modulus_pa, "c (Pa)") } else { (1.0, v.response.as_str()) };
                        let _ = writeln!(
                            s,
                            "| {} | {} | {:.3}{} | {:.3} | {:.1} | {:?} |",
                            row.sigma_end_kpa,
                            name,
                            v.mean * scale,
                            fmt_opt(v.std, |d| format!(" +- {:.3}", d * scale)),
                            v.measured * scale,
                            100.0 * v.rel_error,
                            v.seeds
                        );
                    }
                }
                let loci: Vec<String> = m
                    .rows
                    .iter()
                    .flat_map(|row| {
                        row.verify.first().map(|v| v.seeds.clone()).unwrap_or_default().into_iter().map(move |seed| {
                            (row.sigma_end_kpa, seed, format!("runs/{}/{}/{}kPa-seed{seed}/yield_locus.svg", fr.family, m.material, row.sigma_end_kpa))
                        })
                    })
                    .filter(|(_, _, p)| a.out.join(p).exists())
                    .map(|(kpa, seed, p)| format!("[{kpa} kPa, seed {seed}]({p})"))
                    .collect();
                if !loci.is_empty() {
                    let _ = writeln!(s, "\nYield loci with Mohr circles of the verification runs: {}", loci.join(", "));
                }
            }
            let t = thesis_rows(thesis, &m.material, fr.aspect_ratio);
            if !t.is_empty() {
                let what = if fr.aspect_ratio == 1.0 { "spheres, Table 6.3".to_string() } else { format!("A_r = {}, Table 6.4", fr.aspect_ratio) };
                let _ = writeln!(s, "\nThe thesis's figures (EDEM, {what}) beside demcal's:\n");
                let _ = writeln!(
                    s,
                    "| sigma_end (kPa) | mu thesis | mu demcal | gamma* thesis | gamma* demcal | partial validation thesis (%) | phi_crit by DEM, demcal (%) |"
                );
                let _ = writeln!(s, "|---|---|---|---|---|---|---|");
                for tr in &t {
                    let row = m.rows.iter().find(|r| r.sigma_end_kpa == tr.sigma_end_kpa);
                    let b = row.map(|r| r.calibration.best());
                    let _ = writeln!(
                        s,
                        "| {} | {} | {} | {} | {} | {} | {} |",
                        tr.sigma_end_kpa,
                        fmt_opt(tr.mu, |v| format!("{v:.3}")),
                        fmt_opt(b.and_then(|b| b.values.get("mu").copied()), |v| format!("{v:.3}")),
                        fmt_opt(tr.gamma_star, |v| format!("{v:.2e}")),
                        fmt_opt(b.and_then(|b| b.values.get("gamma_star").copied()), |v| format!("{v:.2e}")),
                        fmt_opt(tr.partial_validation_error_pct, |v| format!("{v:.2}")),
                        fmt_opt(row.and_then(|r| value_of(r, "phi_crit_deg")).map(|v| v.rel_error), |v| format!("{:.1}", 100.0 * v))
                    );
                }
            }
            for w in m.rows.iter().flat_map(|r| r.warnings.iter()).collect::<std::collections::BTreeSet<_>>() {
                let _ = writeln!(s, "\n> note: {w}");
            }
        }
        let _ = writeln!(s, "\n### The calibrated surface energy over sigma_end\n");
        let _ = writeln!(s, "Least-squares slope of gamma* over sigma_end (three points, one degree of freedom: the interval is wide). [figure](figures/{}/calibrated-over-sigma_end.svg)\n", fr.family);
        let _ = writeln!(s, "| material | slope (1/kPa) | 95% interval | p |");
        let _ = writeln!(s, "|---|---|---|---|");
        for (m, t) in &fr.gamma_trends {
            match t {
                Some(t) => {
                    let _ = writeln!(s, "| {m} | {:.3e} | [{:.3e}, {:.3e}] | {:.3} |", t.slope, t.slope_ci95.0, t.slope_ci95.1, t.p_value);
                }
                None => {
                    let _ = writeln!(s, "| {m} | - | fewer than three sigma_end | - |");
                }
            }
        }
        if !fr.flodex.is_empty() {
            let _ = writeln!(s, "\n### Flodex validation (Table 6.6)\n");
            let _ = writeln!(
                s,
                "Hanson's index search with each powder's calibrated set (thesis section 6.5): `library/flodex.toml`'s geometry, \
                 the calibrated particles and contact law, mu of the lowest sigma_end, gamma* over sigma_end evaluated at the bed's \
                 bottom stress on a probe fill (below 0.4 kPa: the 0.4 kPa value) and applied to the law, particle density = poured \
                 bulk density / 0.6 times d / (the disk scale's mm), the thesis's Bond-number scaling carried to the reduced \
                 geometry (4 at d / 4 per mm). One seed per search: on the reduced geometry the index moves by up to 1 disk from \
                 fill to fill without cohesion and by up to 3 with it (4 seeds each, sd 1.2 and 2.8 mm; `cargo run --release \
                 --example flodex_bond_scan -- --gammas 0,0.0144 --seeds 1,2,3,4`). Within one disk of the measurement counts as a \
                 match (the thesis's lactose and HPMC were one disk off).\n"
            );
            let _ = writeln!(
                s,
                "| material | factory | simulated index | measured (mm) | within one disk | thesis DEM (mm) | mu | gamma* applied | bottom stress (Pa) | particle density (kg/m^3) | bed solid fraction | measured poured solid fraction | runs | CPU-s |"
            );
            let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
            for f in &fr.flodex {
                let o = &f.outcome;
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | {} | {} | {:.3} | {} | {} | {} | {} | {} | {} | {} |",
                    f.material,
                    f.factory,
                    o.label,
                    f.measured_mm,
                    if f.within_one_disk { "yes" } else { "no" },
                    fmt_opt(f.thesis_mm, |v| format!("{v}")),
                    f.mu,
                    fmt_opt(o.gamma_star_applied, |v| format!("{v:.3e}")),
                    fmt_finite(o.bottom_pressure_pa, 0),
                    fmt_finite(o.particle_density_kg_m3, 0),
                    fmt_finite(o.bulk_density_kg_m3 / o.particle_density_kg_m3, 3),
                    fmt_opt(f.measured_solid_fraction, |v| format!("{v:.3}")),
                    o.runs,
                    fmt_finite(o.cpu_s, 0)
                );
            }
            if fr.flodex.iter().any(|f| !f.within_one_disk) {
                let _ = writeln!(
                    s,
                    "\nWhy the reduced geometry lands above the measurement: its index in mean diameters is the clogging \
                     threshold of cohesionless spheres (5 d measured here, 4.94 d in Zuriguel et al. 2005) plus a cohesive term. \
                     The density rule carries the cohesive term between disk scales but not the constant, which is 20 mm on the \
                     reduced scale (d / 4 per mm) and 5 mm on the thesis's (1 mm spheres), so every cohesive index here sits about \
                     seven disks above the thesis's. `cargo run --release --example flodex_bond_scan` measures the line; \
                     docs/diagnosis.md gives it with the candidates ruled out."
                );
            }
            let _ = writeln!(s, "\nSide views of each run: `runs/{}/<material>/flodex-factory<N>/`.", fr.family);
        }
        if !fr.regions.is_empty() {
            let _ = writeln!(s, "\n### What the family can reach\n");
            let _ = writeln!(
                s,
                "The response models' image of the design's calibrated-variable box at each sigma_end (other factors at the \
                 centre of their levels), against each powder's measured (phi_inc, phi_crit). Outside: the family cannot match \
                 both within its design space (thesis section 6.4).\n"
            );
            let _ = writeln!(s, "| material | sigma_end (kPa) | measured (phi_inc, phi_crit) | inside | distance (deg) | nearest attainable | at |");
            let _ = writeln!(s, "|---|---|---|---|---|---|---|");
            for r in &fr.regions {
                let at: Vec<String> =
                    r.nearest.iter().filter(|(k, _)| k.as_str() != "sigma_star" && k.as_str() != "psd").map(|(k, v)| format!("{k} = {v:.3e}")).collect();
                let _ = writeln!(
                    s,
                    "| {} | {} | ({:.1}, {:.1}) | {} | {:.2} | ({:.1}, {:.1}) | {} |",
                    r.material,
                    r.sigma_end_kpa,
                    r.measured.0,
                    r.measured.1,
                    if r.inside { "yes" } else { "no" },
                    r.distance_deg,
                    r.nearest_point.0,
                    r.nearest_point.1,
                    at.join(", ")
                );
            }
            let mut levels: Vec<f64> = fr.regions.iter().map(|r| r.sigma_end_kpa).collect();
            levels.sort_by(f64::total_cmp);
            levels.dedup();
            let _ = writeln!(
                s,
                "\nFigures: {}",
                levels.iter().map(|l| format!("[{l} kPa](figures/{}/attainable-{l}kPa.svg)", fr.family)).collect::<Vec<_>>().join(", ")
            );
        }
    }
    s
}

/// `v` with `digits` decimals, or `-` where it is not a number (a run that stopped early).
fn fmt_finite(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "-".into()
    }
}
