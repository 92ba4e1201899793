//! `demcal diagnose` on a small library of the analytic rig (tests/fixtures/library: the
//! baseline `synthetic` and the candidate `stress_cohesion`, its family `synthetic_gain`;
//! planned and run here in about a second). The measured data come from the planted tester
//! (`demcal_calibration::planted`) at a truth drawn by seed and kept here: the diagnosis is
//! given only the measured file. It must name the planted stress-dependent cohesion and lower
//! the rig-verified residual, name `none` for a control drawn from the baseline, and refuse
//! bad input naming what is wrong, leaving no partial diagnosis.json.

mod common;

use common::demcal;
use demcal::calibration as cal;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/library").join(name)
}

/// A library root with both families planned and run, and the candidates file.
fn library(name: &str) -> PathBuf {
    let root = std::env::temp_dir().join(format!("demcal-diagnose-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    for fam in ["synthetic", "synthetic_gain"] {
        let dir = root.join(fam);
        std::fs::create_dir_all(&dir).unwrap();
        let cfg = dir.join("campaign.toml");
        std::fs::copy(fixture(fam).join("campaign.toml"), &cfg).unwrap();
        let (ok, _, err) = demcal(&["campaign", "plan", cfg.to_str().unwrap(), "--dir", dir.to_str().unwrap()]);
        assert!(ok, "{err}");
        let (ok, _, err) = demcal(&["campaign", "run", dir.to_str().unwrap(), "--quiet", "--jobs", "2"]);
        assert!(ok, "{err}");
    }
    std::fs::copy(fixture("candidates.toml"), root.join("candidates.toml")).unwrap();
    root
}

/// The effect size planted: a gain k of 6 to 8 at gamma* from 2e-5 to 4.34e-5 raises the
/// cohesion at 4 kPa by 90 to 150% and at 0.4 kPa by 14 to 22%; the control draws over
/// the central 80% of the baseline's design. At this size the diagnosis named the cause in 29
/// of 30 draws and raised no false alarm in 30 controls (docs/diagnosis.md, the power study).
fn within(cause: &str) -> BTreeMap<String, (f64, f64)> {
    match cause {
        "stress_cohesion" => [("gain".to_string(), (6.0, 8.0)), ("gamma_star".to_string(), (2e-5, 4.34e-5))].into(),
        _ => BTreeMap::new(),
    }
}

fn plant(root: &Path, cause: &str, seed: u64) -> (cal::planted::Truth, PathBuf) {
    let reg = demcal::builtin_registry().unwrap();
    let file = cal::diagnose::CandidatesFile::load(&root.join("candidates.toml")).unwrap();
    let truth = cal::planted::draw(&file, root, &reg, seed, Some(cause), 0.8, &within(cause)).unwrap();
    let text = cal::planted::measure(&truth, &file, root, &reg, "planted", &cal::planted::Tester::fills(1), 2).unwrap();
    let path = root.join(format!("measured-{cause}-{seed}.toml"));
    std::fs::write(&path, text).unwrap();
    (truth, path)
}

fn diagnose(root: &Path, measured: &Path, out: &Path, extra: &[&str]) -> (bool, String, String) {
    let mut args = vec![
        "diagnose",
        "--measured",
        measured.to_str().unwrap(),
        "--material",
        "planted",
        "--library",
        root.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--jobs",
        "2",
    ];
    args.extend_from_slice(extra);
    demcal(&args)
}

#[test]
fn the_diagnosis_names_a_planted_stress_dependent_cohesion_and_none_for_a_control() {
    let root = library("planted");
    for (cause, seed) in [("stress_cohesion", 3), ("none", 4)] {
        let (truth, measured) = plant(&root, cause, seed);
        let out = root.join(format!("diagnosis-{cause}"));
        let (ok, stdout, err) = diagnose(&root, &measured, &out, &["--verify-seeds", "2"]);
        assert!(ok, "{err}");
        let d: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("diagnosis.json")).unwrap()).unwrap();
        for key in ["material", "baseline", "residuals_before", "findings", "candidates", "named_cause", "residuals_after", "gain"] {
            assert!(!d[key].is_null(), "diagnosis.json lacks `{key}`");
        }
        for key in ["rms_before", "rms_after", "heldout_before", "heldout_after"] {
            assert!(d["gain"][key].is_number(), "gain lacks `{key}`");
        }
        // Nine residuals (three responses at three sigma_end), each verified by two rig runs.
        let before = d["residuals_before"].as_array().unwrap();
        assert_eq!(before.len(), 9);
        assert!(before.iter().all(|r| r["runs"].as_array().unwrap().len() == 2), "{before:?}");
        let named = d["named_cause"].as_str().unwrap();
        assert_eq!(named, truth.cause, "seed {seed}: named `{named}`, planted `{}` at {:?}\n{stdout}", truth.cause, truth.parameters);
        let g = &d["gain"];
        let f = |k: &str| g[k].as_f64().unwrap();
        if cause == "none" {
            assert_eq!(f("rms_after"), f("rms_before"));
        } else {
            assert!(f("rms_after") < f("rms_before"), "{g}");
            assert!(f("heldout_after") < f("heldout_before"), "{g}");
            // The stress-dependent cohesion shows in the baseline as a surface energy that
            // rises with sigma_end.
            let drift = d["findings"].as_array().unwrap().iter().find(|x| x["name"] == "drift_gamma_star").expect("a gamma* drift finding");
            assert!(drift["value"].as_f64().unwrap() > 0.0, "{drift}");
            // Its posterior interval holds the planted gain.
            let c = &d["candidates"][0];
            let (lo, hi) = (c["posterior"]["gain"]["low"].as_f64().unwrap(), c["posterior"]["gain"]["high"].as_f64().unwrap());
            assert!(lo <= truth.parameters["gain"] && truth.parameters["gain"] <= hi, "gain {} outside [{lo}, {hi}]", truth.parameters["gain"]);
        }
        // Run again into the same folder: every verification run is found with its config and
        // not run again, and the diagnosis is the same bits.
        let json = std::fs::read_to_string(out.join("diagnosis.json")).unwrap();
        let run_file = std::fs::read_dir(out.join("runs").join("baseline")).unwrap().next().unwrap().unwrap().path().join("results.json");
        let stamp = std::fs::metadata(&run_file).unwrap().modified().unwrap();
        // Runs of a candidate the diagnosis does not name (left by data that named it) go; the
        // named candidate's stay.
        let candidate_runs = out.join("runs").join("stress_cohesion");
        if cause == "none" {
            std::fs::create_dir_all(candidate_runs.join("0.4kPa-seed1")).unwrap();
            std::fs::write(candidate_runs.join("0.4kPa-seed1/results.json"), "{}").unwrap();
        }
        let (ok, _, err) = diagnose(&root, &measured, &out, &["--verify-seeds", "2"]);
        assert!(ok, "{err}");
        assert_eq!(candidate_runs.exists(), cause != "none", "runs/stress_cohesion after naming `{named}`");
        assert_eq!(std::fs::metadata(&run_file).unwrap().modified().unwrap(), stamp, "a verification run was repeated");
        assert_eq!(std::fs::read_to_string(out.join("diagnosis.json")).unwrap(), json);
        let md = std::fs::read_to_string(out.join("diagnosis.md")).unwrap();
        for section in ["## Baseline", "### Residuals of the global baseline", "## Findings", "## Candidates", "## Gain"] {
            assert!(md.contains(section), "diagnosis.md lacks `{section}`");
        }
        for fig in ["residuals", "evidence"] {
            assert!(out.join("figures").join(format!("{fig}.svg")).exists() && out.join("figures").join(format!("{fig}.png")).exists());
        }
    }
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn bad_input_is_refused_naming_the_problem_and_leaves_no_diagnosis() {
    let root = library("bad");
    let (_, measured) = plant(&root, "none", 5);
    let out = root.join("out");
    // An unknown candidate lists the known ones.
    let (ok, _, err) = diagnose(&root, &measured, &out, &["--no-verify", "--candidates", "eepa"]);
    assert!(!ok && err.contains("eepa") && err.contains("stress_cohesion"), "{err}");
    // A candidate whose family is missing names the command that builds it.
    let text = std::fs::read_to_string(root.join("candidates.toml")).unwrap().replace("family = \"synthetic_gain\"", "family = \"synthetic_rolling\"");
    let other = root.join("other-candidates.toml");
    std::fs::write(&other, text).unwrap();
    let (ok, _, err) = diagnose(&root, &measured, &out, &["--no-verify", "--candidates-file", other.to_str().unwrap()]);
    assert!(!ok && err.contains("synthetic_rolling") && err.contains("campaign plan"), "{err}");
    // A material the file lacks.
    let (ok, _, err) = demcal(&[
        "diagnose",
        "--measured",
        measured.to_str().unwrap(),
        "--material",
        "sugar",
        "--library",
        root.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("planted"), "{err}");
    assert!(!out.join("diagnosis.json").exists());
    // A consolidated bulk density that the families have no model of names the key to add.
    let text = std::fs::read_to_string(&measured).unwrap().replace("name = \"planted\"\n", "name = \"planted\"\napparent_density_g_cm3 = 1.5\n");
    let dense = root.join("dense.toml");
    std::fs::write(&dense, text.replacen(" },", ", bulk_density_g_cm3 = 0.6 },", 1)).unwrap();
    let (ok, _, err) = diagnose(&root, &dense, &out, &["--no-verify"]);
    assert!(!ok && err.contains("density_response") && err.contains("synthetic") && err.contains("campaign plan"), "{err}");
    assert!(!out.join("diagnosis.json").exists());
    // One sigma_end and no phi_crit: diagnosed as far as it goes, with the limitations stated.
    let text = std::fs::read_to_string(&measured).unwrap();
    let row = text.lines().find(|l| l.contains("sigma_end_kpa = 2")).unwrap();
    let row = row.split(", phi_crit_deg").next().unwrap().to_string() + " },";
    let single = root.join("single.toml");
    std::fs::write(&single, format!("schema = \"measured-powders/1\"\n[[material]]\nname = \"planted\"\nshear_cell = [\n{row}\n]\n")).unwrap();
    let (ok, _, err) = diagnose(&root, &single, &out, &["--no-verify"]);
    assert!(ok, "{err}");
    let d: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("diagnosis.json")).unwrap()).unwrap();
    let lim = d["limitations"].to_string();
    assert!(lim.contains("drift") && lim.contains("held-out") && lim.contains("phi_crit"), "{lim}");
    // --flodex needs the material's Flodex index.
    let _ = std::fs::remove_dir_all(&out);
    let (ok, _, err) = diagnose(&root, &measured, &out, &["--no-verify", "--flodex"]);
    assert!(!ok && err.contains("flodex_index_mm"), "{err}");
    assert!(!out.join("diagnosis.json").exists());
    // With one, and the library's Flodex template (a small cohesionless cylinder here), the
    // index search runs before and after and `independent` holds both against the measurement.
    std::fs::write(
        root.join("flodex.toml"),
        "type = \"flodex\"\nmode = \"index\"\nseed = 1\n[particles]\nmean_diameter_m = 0.002\npsd_relative_std = 0.05\neffective_modulus_pa = 5e6\nsliding_friction = 0.5\n\
         [geometry]\nprofile = \"reduced\"\ncylinder_diameter_d = 10.0\ncylinder_height_d = 5.0\nfactory_height_d = 5.0\n\
         [protocol]\nsettle_time_s = 0.05\nflow_time_limit_s = 0.4\nstress_window_s = 0.01\n[index]\ndisks_mm = [8.0, 24.0, 32.0]\nstart_mm = 24.0\nmax_runs = 5\n",
    )
    .unwrap();
    let with_index = root.join("with-index.toml");
    std::fs::write(&with_index, std::fs::read_to_string(&measured).unwrap().replace("name = \"planted\"", "name = \"planted\"\nflodex_index_mm = 24")).unwrap();
    let (ok, _, err) = diagnose(&root, &with_index, &out, &["--no-verify", "--flodex"]);
    assert!(ok, "{err}");
    let d: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("diagnosis.json")).unwrap()).unwrap();
    let ind = &d["independent"];
    assert_eq!(ind["name"], "flodex_index_mm", "{ind}");
    assert_eq!(ind["measured"].as_f64(), Some(24.0));
    assert!(ind["before"]["detail"].as_str().unwrap().contains("runs (factory 1)"), "{ind}");
    assert!(std::fs::read_to_string(out.join("diagnosis.md")).unwrap().contains("## Independent check: flodex_index_mm"));
    let _ = std::fs::remove_dir_all(&root);
}

/// The Asimov measurement that plans a power study (`planted::expected`): the truth family's
/// response models at the truth, without noise. The baseline fits a control's exactly (chi^2
/// below the rounding of the file's digits), a planted gain is named, and the reported
/// uncertainty falls toward the measurement's own (Schulze's 1 degree) as the tester averages
/// more fills, the values staying.
#[test]
fn an_asimov_measurement_is_the_truths_models_without_noise_at_the_testers_repeats() {
    let root = library("asimov");
    let reg = demcal::builtin_registry().unwrap();
    let file = cal::diagnose::CandidatesFile::load(&root.join("candidates.toml")).unwrap();
    let rows = |text: &str| cal::measured::MeasuredFile::parse(text, Path::new("asimov.toml")).unwrap().material("planted").unwrap().clone();
    let quiet = |_: &str| {};
    let opts = cal::diagnose::DiagnoseOptions { registry: &reg, verify_seeds: None, jobs: 2, runs_dir: None, log: &quiet, independent: None };
    for (cause, seed) in [("none", 4), ("stress_cohesion", 3)] {
        let truth = cal::planted::draw(&file, &root, &reg, seed, Some(cause), 0.8, &within(cause)).unwrap();
        let one = rows(&cal::planted::expected(&truth, &file, &root, &reg, "planted", &cal::planted::Tester::fills(1)).unwrap());
        let many = rows(&cal::planted::expected(&truth, &file, &root, &reg, "planted", &cal::planted::Tester::fills(10_000)).unwrap());
        assert_eq!(one.shear_cell.len(), 3);
        for (a, b) in one.shear_cell.iter().zip(&many.shear_cell) {
            assert_eq!((a.phi_inc_deg, a.cohesion_kpa, a.phi_crit_deg), (b.phi_inc_deg, b.cohesion_kpa, b.phi_crit_deg));
            let (ua, ub) = (a.phi_inc_uncertainty_deg.unwrap(), b.phi_inc_uncertainty_deg.unwrap());
            assert!(ub <= ua && (ub - 1.0).abs() < 0.02, "phi_inc uncertainty {ua} at 1 fill, {ub} at 10,000");
            assert!(b.cohesion_uncertainty_kpa.unwrap() <= a.cohesion_uncertainty_kpa.unwrap());
        }
        let d = cal::diagnose::diagnose(&root, &file, &file.candidates, &one, &opts).unwrap();
        assert_eq!(d.named_cause, cause, "seed {seed}: {:?}", truth.parameters);
        if cause == "none" {
            assert!(d.baseline_score.chi2 < 0.01, "the baseline fits its own models' values to chi^2 {}", d.baseline_score.chi2);
        }
    }
    let _ = std::fs::remove_dir_all(&root);
}
