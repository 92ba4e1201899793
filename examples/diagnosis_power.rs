//! The diagnosis's power and size: over `--draws` planted truths per cause (each candidate of
//! `library/candidates.toml`, and `none` for the false-alarm rate), the rate at which the
//! diagnosis names the planted cause. Each draw is three DEM runs of the truth's family at 0.4, 2
//! and 4 kPa with the tester's noise (`demcal_calibration::planted`), diagnosed on the response
//! models (no verification runs). Resumable: each draw's result is kept in `--out` and not rerun.
//!
//! `cargo run --release --example diagnosis_power -- --draws 20 --out out/diagnosis-power`
//! (about 3 CPU-hours for 20 draws of four causes; `--causes none,eepa_plasticity` for fewer,
//! `--candidates a,b` to diagnose against some candidates only). `--rediagnose` scores the kept
//! draws' measured data again on the library as it is now (seconds per draw, no DEM), after a
//! family has gained cases. `--asimov` plans a study: each draw's measurement is then the truth
//! family's response models at the truth, without noise (the median draw), in seconds;
//! `--check-models` holds each kept DEM draw against its truth family's models at the truth;
//! `--bulk-density` has the tester report the consolidated bulk density at each stress too;
//! `--models` prints every family's response models (R^2, residual against seed scatter);
//! `--locus-only` scores kept draws without the bulk density they report (nothing written).

use demcal::calibration as cal;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn arg(args: &[String], key: &str) -> Option<String> {
    args.iter().position(|a| a == key).and_then(|i| args.get(i + 1)).cloned()
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let draws: u64 = arg(&args, "--draws").and_then(|s| s.parse().ok()).unwrap_or(20);
    // `--from K`: start at draw K (two processes share a study: `--draws 10` and `--from 10 --draws 20`).
    let from: u64 = arg(&args, "--from").and_then(|s| s.parse().ok()).unwrap_or(0);
    let out = PathBuf::from(arg(&args, "--out").unwrap_or_else(|| "out/diagnosis-power".into()));
    // `--repeats N`: the virtual tester averages N fills per stress (a tester's repeated tests).
    let repeats: usize = arg(&args, "--repeats").and_then(|s| s.parse().ok()).unwrap_or(1);
    // `--bulk-density`: the tester also reports the consolidated bulk density at each stress.
    let tester = cal::planted::Tester { repeats: repeats.max(1), bulk_density: args.iter().any(|a| a == "--bulk-density") };
    let rediagnose = args.iter().any(|a| a == "--rediagnose");
    // `--locus-only`: the kept draws scored without the bulk density their tester reported (the
    // same DEM runs, the locus alone; nothing is written), to measure what the density adds.
    let locus_only = args.iter().any(|a| a == "--locus-only");
    // `--asimov`: each draw's measurement is the truth family's response models at the truth,
    // without noise (`planted::expected`): the median draw's evidence at `--repeats`, in seconds
    // and without DEM, to plan a study. Its rates are not the power.
    let asimov = args.iter().any(|a| a == "--asimov");
    // `--check-models`: the truth family's response models at each kept DEM draw's truth against
    // the draw's DEM values (mean and RMS of (DEM - model) / u per stress and response): a test
    // of the models between the design's levels on runs they were not fitted to.
    let check_models = args.iter().any(|a| a == "--check-models");
    let mut checks: BTreeMap<(String, String, String), Vec<f64>> = BTreeMap::new();
    let jobs: usize = arg(&args, "--jobs").and_then(|s| s.parse().ok()).unwrap_or(2);
    let library = PathBuf::from(arg(&args, "--library").unwrap_or_else(|| "library".into()));
    let reg = demcal::builtin_registry().expect("the registry");
    let file = cal::diagnose::CandidatesFile::load(&library.join(cal::diagnose::CANDIDATES_FILE)).expect("the candidates file");
    let causes: Vec<String> = match arg(&args, "--causes") {
        Some(s) => s.split(',').map(|x| x.to_string()).collect(),
        None => std::iter::once("none".to_string()).chain(file.candidates.iter().map(|c| c.name.clone())).collect(),
    };
    // `--within gain=3:4,gamma_star=2e-5:4.34e-5`: the effect size drawn (ranges inside the
    // families' design ranges); the control draws over the central 80% of the baseline's.
    let within: BTreeMap<String, (f64, f64)> = arg(&args, "--within")
        .map(|s| {
            s.split(',')
                .map(|kv| {
                    let (k, r) = kv.split_once('=').expect("--within name=low:high");
                    let (a, b) = r.split_once(':').expect("--within name=low:high");
                    (k.to_string(), (a.parse().expect("a number"), b.parse().expect("a number")))
                })
                .collect()
        })
        .unwrap_or_default();
    let candidates = file
        .select(&arg(&args, "--candidates").map(|s| s.split(',').map(|x| x.to_string()).collect::<Vec<String>>()).unwrap_or_default())
        .expect("known candidates");
    // `--models`: each family's response models at the tester's stresses, the bulk density's
    // among them: R^2, residual standard error against the seed scatter, lack-of-fit p.
    if args.iter().any(|a| a == "--models") {
        print_models(&file, &library, &reg);
        return;
    }
    std::fs::create_dir_all(&out).expect("the output folder");
    // A study's draws are of one tester: a draw added by another (fewer fills, no bulk density,
    // the Asimov plan) would mix two studies in one rate. `--locus-only` reads the kept draws
    // without their bulk density on purpose and writes nothing.
    if !locus_only {
        if let Err(e) = same_tester(&out, &tester, asimov) {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    }
    let empty = BTreeMap::new();
    let mut table: BTreeMap<String, (usize, usize, BTreeMap<String, usize>, Vec<f64>)> = BTreeMap::new();
    // Draw by draw across the causes, so that a study stopped early holds as many draws of
    // each cause (the seeds do not depend on the order).
    // A cause's seeds follow its place among all causes (`none`, then the candidates file's),
    // so that studies of some causes (`--causes`) draw the same truths as the whole study.
    let all: Vec<String> = std::iter::once("none".to_string()).chain(file.candidates.iter().map(|c| c.name.clone())).collect();
    for i in from..draws {
        for cause in &causes {
            let ci = all.iter().position(|c| c == cause).unwrap_or(all.len());
            let seed = 10_000 + 100 * ci as u64 + i;
            let path = out.join(format!("{cause}-{i:03}.json"));
            let kept = std::fs::read_to_string(&path).ok().and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
            let record = match kept {
                Some(v) if locus_only => without_bulk_density(v).and_then(|v| diagnose_record(v, &file, &candidates, &library, &reg, jobs)).map(|r| r.0),
                Some(v) if rediagnose => rescore(v, &file, &candidates, &library, &reg, jobs, &path),
                Some(v) => Ok(v),
                None => run_draw(&file, &candidates, &library, &reg, cause, seed, jobs, &path, if cause == "none" { &empty } else { &within }, &tester, asimov),
            };
            let record = match record {
                Ok(r) => r,
                Err(e) => {
                    eprintln!("{cause} draw {i} (seed {seed}): {e}");
                    continue;
                }
            };
            if check_models && !record["asimov"].as_bool().unwrap_or(false) {
                if let Err(e) = check_draw(&record, &file, &library, &reg, &mut checks) {
                    eprintln!("{cause} draw {i}: the models' check failed: {e}");
                }
            }
            let named = record["named_cause"].as_str().unwrap_or("?").to_string();
            let e = table.entry(cause.clone()).or_default();
            e.0 += 1;
            if &named == cause {
                e.1 += 1;
            }
            *e.2.entry(named).or_default() += 1;
            // The evidence (ln B against the baseline) of the planted cause, its effect size.
            if let Some(ln_b) =
                record["candidates"].as_array().and_then(|cs| cs.iter().find(|c| c["name"] == cause.as_str())).and_then(|c| c["evidence"].as_f64())
            {
                e.3.push(ln_b);
            }
        }
    }
    println!(
        "| planted cause | draws | named correctly | rate | named as | ln B of the planted cause: median (range) |\n| --- | --- | --- | --- | --- | --- |"
    );
    for (cause, (n, ok, by, ln_b)) in &table {
        let named: Vec<String> = by.iter().map(|(k, v)| format!("{k} {v}")).collect();
        let evidence = match median_and_range(ln_b) {
            Some((m, lo, hi)) => format!("{m:.2} ({lo:.2} to {hi:.2}), {} at 3 or more", ln_b.iter().filter(|x| **x >= 3.0).count()),
            None => "-".to_string(),
        };
        println!("| {cause} | {n} | {ok} | {:.2} | {} | {evidence} |", *ok as f64 / (*n).max(1) as f64, named.join(", "));
    }
    if check_models {
        println!("\n| planted cause | sigma_end (kPa) | response | draws | mean (DEM - model) / u | RMS |\n| --- | --- | --- | --- | --- | --- |");
        for ((cause, kpa, response), z) in &checks {
            let n = z.len() as f64;
            let mean = z.iter().sum::<f64>() / n;
            let rms = (z.iter().map(|x| x * x).sum::<f64>() / n).sqrt();
            println!("| {cause} | {kpa} | {response} | {} | {mean:.2} | {rms:.2} |", z.len());
        }
    }
}

/// Every kept draw in `out` was made by `tester` (its fills and bulk density) and is or is not an
/// Asimov draw as asked; otherwise the first that is not, named with the options that match it.
fn same_tester(out: &Path, tester: &cal::planted::Tester, asimov: bool) -> Result<(), String> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(out)
        .map_err(|e| format!("{}: {e}", out.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    paths.sort();
    for p in paths {
        let Some(v) = std::fs::read_to_string(&p).ok().and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok()) else { continue };
        let kept = tester_of(&v);
        let kept_asimov = v["asimov"].as_bool().unwrap_or(false);
        if kept.repeats != tester.repeats || kept.bulk_density != tester.bulk_density || kept_asimov != asimov {
            let opts = |t: &cal::planted::Tester, a: bool| {
                format!("--repeats {}{}{}", t.repeats, if t.bulk_density { " --bulk-density" } else { "" }, if a { " --asimov" } else { "" })
            };
            return Err(format!(
                "{} is a draw of another study ({}), not of this one ({}): run with its options, or give this study another --out",
                p.display(),
                opts(&kept, kept_asimov),
                opts(tester, asimov)
            ));
        }
    }
    Ok(())
}

/// `--check-models`: one DEM draw's values against its truth family's models at the truth
/// (`planted::expected` at the draw's repeats), each difference over the draw's uncertainty.
fn check_draw(
    record: &serde_json::Value,
    file: &cal::diagnose::CandidatesFile,
    library: &Path,
    reg: &demcal::core::registry::Registry,
    checks: &mut BTreeMap<(String, String, String), Vec<f64>>,
) -> Result<(), String> {
    let truth: cal::planted::Truth = serde_json::from_value(record["truth"].clone()).map_err(|e| e.to_string())?;
    let dem = planted_material(record["measured"].as_str().ok_or("the draw's record holds no measured data")?)?;
    let model = planted_material(&cal::planted::expected(&truth, file, library, reg, "planted", &tester_of(record)).map_err(|e| e.to_string())?)?;
    for (d, m) in dem.shear_cell.iter().zip(&model.shear_cell) {
        let kpa = format!("{}", d.sigma_end_kpa);
        let mut push = |name: &str, dem: f64, model: f64, u: Option<f64>| {
            if let Some(u) = u.filter(|u| *u > 0.0) {
                checks.entry((truth.cause.clone(), kpa.clone(), name.to_string())).or_default().push((dem - model) / u);
            }
        };
        push("phi_inc_deg", d.phi_inc_deg, m.phi_inc_deg, d.phi_inc_uncertainty_deg);
        push("cohesion_kpa", d.cohesion_kpa, m.cohesion_kpa, d.cohesion_uncertainty_kpa);
        if let (Some(a), Some(b)) = (d.phi_crit_deg, m.phi_crit_deg) {
            push("phi_crit_deg", a, b, d.phi_crit_uncertainty_deg);
        }
        if let (Some(a), Some(b)) = (d.bulk_density_g_cm3, m.bulk_density_g_cm3) {
            push("bulk_density_g_cm3", a, b, d.bulk_density_uncertainty_g_cm3);
        }
    }
    Ok(())
}

/// `--models`: the response models of every family of the candidates file, fitted as the
/// diagnosis fits them for a material measured at 0.4, 2 and 4 kPa with a bulk density.
fn print_models(file: &cal::diagnose::CandidatesFile, library: &Path, reg: &demcal::core::registry::Registry) {
    let row = |kpa: f64| cal::measured::ShearCellRow { bulk_density_g_cm3: Some(0.5), ..cal::measured::ShearCellRow::new(kpa, 35.0, 0.1 * kpa, Some(40.0)) };
    let material = cal::measured::Material {
        name: "planted".into(),
        mean_diameter_um: None,
        apparent_density_g_cm3: Some(1.0),
        poured_bulk_density_g_cm3: None,
        tapped_bulk_density_g_cm3: None,
        flodex_index_mm: None,
        aspect_ratio: None,
        shear_cell: vec![row(0.4), row(2.0), row(4.0)],
        yield_locus: Vec::new(),
    };
    println!(
        "| family | sigma_end (kPa) | response | terms | R^2 | residual SE | seed scatter | lack-of-fit p |\n| --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    for spec in std::iter::once(file.baseline.clone()).chain(file.candidates.iter().cloned()) {
        let m = match cal::diagnose::FittedModel::fit(library, &spec, reg, &material) {
            Ok(m) => m,
            Err(e) => {
                eprintln!("{}: {e}", spec.family);
                continue;
            }
        };
        for l in &m.levels {
            for (r, md) in &l.models {
                let p = md.coefficients.len();
                let rse = (md.residuals.iter().map(|e| e * e).sum::<f64>() / md.n.saturating_sub(p).max(1) as f64).sqrt();
                let rep = md.replication.as_ref();
                let fmt = |v: f64| {
                    if v.abs() < 1e-3 {
                        format!("{v:.2e}")
                    } else if v.abs() < 0.1 {
                        format!("{v:.4}")
                    } else {
                        format!("{v:.2}")
                    }
                };
                println!(
                    "| {} | {} | {r} | {} | {:.3} | {} | {} | {} |",
                    spec.family,
                    l.sigma_end_kpa,
                    md.terms.len(),
                    md.r2,
                    fmt(rse),
                    rep.map(|x| fmt(x.pure_error_sd)).unwrap_or_else(|| "-".into()),
                    rep.and_then(|x| x.lack_of_fit_p).map(|p| format!("{p:.3}")).unwrap_or_else(|| "-".into())
                );
            }
        }
    }
}

/// The tester a kept draw's record was measured with.
fn tester_of(record: &serde_json::Value) -> cal::planted::Tester {
    cal::planted::Tester { repeats: record["repeats"].as_u64().unwrap_or(1).max(1) as usize, bulk_density: record["bulk_density"].as_bool().unwrap_or(false) }
}

/// The material `planted` of a draw's measured-data text.
fn planted_material(text: &str) -> Result<cal::measured::Material, String> {
    let f = cal::measured::MeasuredFile::parse(text, Path::new("planted.toml")).map_err(|e| e.to_string())?;
    f.material("planted").cloned().map_err(|e| e.to_string())
}

fn median_and_range(values: &[f64]) -> Option<(f64, f64, f64)> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    Some((cal::stats::quantile_sorted(&v, 0.5), v[0], v[v.len() - 1]))
}

/// The diagnosis of one draw's measured data on the library, merged into its record.
fn diagnose_record(
    mut record: serde_json::Value,
    file: &cal::diagnose::CandidatesFile,
    candidates: &[cal::diagnose::ModelSpec],
    library: &Path,
    reg: &demcal::core::registry::Registry,
    jobs: usize,
) -> Result<(serde_json::Value, String), String> {
    let material = planted_material(record["measured"].as_str().ok_or("the draw's record holds no measured data")?)?;
    let quiet = |_: &str| {};
    let opts = cal::diagnose::DiagnoseOptions { registry: reg, verify_seeds: None, jobs, runs_dir: None, log: &quiet, independent: None };
    let d = cal::diagnose::diagnose(library, file, candidates, &material, &opts).map_err(|e| e.to_string())?;
    record["named_cause"] = serde_json::json!(d.named_cause);
    record["candidates"] = serde_json::json!(d
        .candidates
        .iter()
        .map(|c| serde_json::json!({"name": c.name, "evidence": c.evidence, "heldout_error": c.heldout_error}))
        .collect::<Vec<_>>());
    record["baseline_chi2"] = serde_json::json!(d.baseline_score.chi2);
    Ok((record, d.named_cause))
}

/// A kept draw's record with the bulk density taken out of its measured file.
fn without_bulk_density(mut record: serde_json::Value) -> Result<serde_json::Value, String> {
    let text = record["measured"].as_str().ok_or("the draw's record holds no measured data")?;
    let mut f = cal::measured::MeasuredFile::parse(text, Path::new("planted.toml")).map_err(|e| e.to_string())?;
    for m in &mut f.materials {
        m.apparent_density_g_cm3 = None;
        for r in &mut m.shear_cell {
            (r.bulk_density_g_cm3, r.bulk_density_uncertainty_g_cm3) = (None, None);
        }
    }
    record["measured"] = serde_json::json!(toml::to_string(&f).map_err(|e| e.to_string())?);
    Ok(record)
}

/// `--rediagnose`: a kept draw scored again on the library as it is now.
fn rescore(
    record: serde_json::Value,
    file: &cal::diagnose::CandidatesFile,
    candidates: &[cal::diagnose::ModelSpec],
    library: &Path,
    reg: &demcal::core::registry::Registry,
    jobs: usize,
    path: &Path,
) -> Result<serde_json::Value, String> {
    let before = record["named_cause"].as_str().unwrap_or("?").to_string();
    let (record, named) = diagnose_record(record, file, candidates, library, reg, jobs)?;
    cal::campaign::write_atomic(path, serde_json::to_string_pretty(&record).unwrap().as_bytes()).map_err(|e| e.to_string())?;
    eprintln!("{}: named {named} (was {before})", path.display());
    Ok(record)
}

#[allow(clippy::too_many_arguments)]
fn run_draw(
    file: &cal::diagnose::CandidatesFile,
    candidates: &[cal::diagnose::ModelSpec],
    library: &Path,
    reg: &demcal::core::registry::Registry,
    cause: &str,
    seed: u64,
    jobs: usize,
    path: &Path,
    within: &BTreeMap<String, (f64, f64)>,
    tester: &cal::planted::Tester,
    asimov: bool,
) -> Result<serde_json::Value, String> {
    let t0 = std::time::Instant::now();
    let truth = cal::planted::draw(file, library, reg, seed, Some(cause), 0.8, within).map_err(|e| e.to_string())?;
    let text = if asimov {
        cal::planted::expected(&truth, file, library, reg, "planted", tester)
    } else {
        cal::planted::measure(&truth, file, library, reg, "planted", tester, jobs)
    }
    .map_err(|e| e.to_string())?;
    let record = serde_json::json!({ "truth": truth, "measured": text, "repeats": tester.repeats, "bulk_density": tester.bulk_density, "asimov": asimov });
    let (mut record, named) = diagnose_record(record, file, candidates, library, reg, jobs)?;
    record["wall_s"] = serde_json::json!(t0.elapsed().as_secs_f64());
    cal::campaign::write_atomic(path, serde_json::to_string_pretty(&record).unwrap().as_bytes()).map_err(|e| e.to_string())?;
    eprintln!("{cause} seed {seed}: named {named} ({:.0} s)", t0.elapsed().as_secs_f64());
    Ok(record)
}
