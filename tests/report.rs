//! `demcal report` on a small library family of the analytic rig (tests/fixtures/library/
//! synthetic: planned and run here in about a second): every section and figure is written,
//! the calibration is verified by running the rig at the calibrated values with two seeds, and
//! bad libraries and materials are refused naming what is missing and the command that makes it.

mod common;

use common::demcal;
use std::path::{Path, PathBuf};

fn library(name: &str) -> PathBuf {
    let root = std::env::temp_dir().join(format!("demcal-report-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let fam = root.join("synthetic");
    std::fs::create_dir_all(&fam).unwrap();
    let cfg = fam.join("campaign.toml");
    std::fs::copy(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/library/synthetic/campaign.toml"), &cfg).unwrap();
    let (ok, _, err) = demcal(&["campaign", "plan", cfg.to_str().unwrap(), "--dir", fam.to_str().unwrap()]);
    assert!(ok, "{err}");
    let (ok, out, err) = demcal(&["campaign", "run", fam.to_str().unwrap(), "--quiet", "--jobs", "2"]);
    assert!(ok, "{err}");
    assert!(out.contains("manifest.json"), "{out}");
    root
}

fn measured() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/thesis-powders.toml").to_string_lossy().into_owned()
}

#[test]
fn the_report_writes_every_section_and_figure_and_verifies_each_row() {
    let root = library("full");
    let out = root.join("report");
    let (ok, stdout, err) = demcal(&["report", "--library", root.to_str().unwrap(), "--measured", &measured(), "--out", out.to_str().unwrap(), "--jobs", "2"]);
    assert!(ok, "{err}");
    assert!(stdout.contains("lactose on synthetic") && stdout.contains("c_pa"), "{stdout}");
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for section in [
        "## The response library",
        "### Response models",
        "seed scatter",
        "Factorial analysis",
        "### lactose (Table 6.3 layout)",
        "### HPMC (Table 6.3 layout)",
        "### ABT-089 (Table 6.3 layout)",
        "Verified by DEM at the calibrated values",
        "The thesis's figures (EDEM, spheres, Table 6.3)",
        "### The calibrated surface energy over sigma_end",
        "### What the family can reach",
    ] {
        assert!(md.contains(section), "report.md lacks `{section}`:\n{md}");
    }
    // Every linked figure exists, as SVG and PNG.
    let mut links = 0;
    for part in md.split("](").skip(1) {
        let link = &part[..part.find(')').unwrap()];
        if link.ends_with(".svg") {
            links += 1;
            assert!(out.join(link).exists(), "{link} is linked but missing");
            assert!(out.join(link.replace(".svg", ".png")).exists(), "{link} has no PNG");
        }
    }
    assert!(links >= 3 * 3 + 3 + 1, "only {links} figures linked");
    for fig in ["attainable-2kPa", "calibrated-over-sigma_end", "front-lactose-2kPa", "pareto-phi_inc_deg", "main-effects-cohesion_star"] {
        assert!(out.join("figures/synthetic").join(format!("{fig}.svg")).exists(), "{fig}");
    }
    // report.json: each material's rows verified with two seeds against the measurement.
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let fam = &json[0];
    assert_eq!(fam["family"], "synthetic");
    assert_eq!(fam["manifest"]["cases"], 54);
    let lactose = fam["materials"].as_array().unwrap().iter().find(|m| m["material"] == "lactose").unwrap();
    for row in lactose["rows"].as_array().unwrap() {
        let v = row["verify"].as_array().unwrap();
        assert_eq!(v.len(), 3, "phi_inc, c and phi_crit verified: {row}");
        for x in v {
            assert_eq!(x["seeds"].as_array().unwrap().len(), 2);
            // The synthetic rig's noise is 0.3 deg and 2%: two seeds differ, and the rig at the
            // calibrated values lands near the targets (phi_inc and c) it was calibrated on.
            assert!(x["std"].as_f64().unwrap() > 0.0, "{x}");
            if x["response"] != "phi_crit_deg" {
                assert!(x["rel_error"].as_f64().unwrap() < 0.08, "{x}");
            }
        }
    }
    assert_eq!(fam["gamma_trends"].as_array().unwrap().len(), 3);
    assert_eq!(fam["regions"].as_array().unwrap().len(), 9);
    // Two seeds of every design point: each model is judged on its point means too, and the
    // synthetic rig's Eq. 6.1-6.3 form leaves no lack of fit beyond its noise.
    assert!(md.contains("R^2 of the point means") && md.contains("lack of fit p"), "{md}");
    for m in fam["models"].as_array().unwrap() {
        let (r2, r2_means) = (m["r2"].as_f64().unwrap(), m["r2_means"].as_f64().unwrap());
        assert!(r2_means >= r2 && m["runs_per_point"] == 2.0, "{m}");
        assert!(m["lack_of_fit_p"].as_f64().unwrap() > 1e-3, "{m}");
    }
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_missing_family_a_stale_one_and_an_unknown_material_are_named() {
    let root = library("bad");
    let out = root.join("report");
    let (r, m, o) = (root.to_str().unwrap(), measured(), out.to_str().unwrap());
    let (ok, _, err) = demcal(&["report", "--library", r, "--measured", &m, "--out", o, "--family", "capsules_jkr", "--no-verify"]);
    assert!(!ok && err.contains("no family `capsules_jkr`") && err.contains("families there: synthetic") && err.contains("demcal campaign plan"), "{err}");
    let (ok, _, err) = demcal(&["report", "--library", r, "--measured", &m, "--out", o, "--material", "talc", "--no-verify"]);
    assert!(!ok && err.contains("talc") && err.contains("lactose"), "{err}");
    // The family's config edited after its cases ran: another config hash.
    let cfg = root.join("synthetic/campaign.toml");
    std::fs::write(&cfg, std::fs::read_to_string(&cfg).unwrap().replace("noise_std_deg = 0.3", "noise_std_deg = 0.4")).unwrap();
    let (ok, _, err) = demcal(&["report", "--library", r, "--measured", &m, "--out", o, "--no-verify"]);
    assert!(!ok && err.contains("another config") && err.contains("config hash") && err.contains("demcal campaign run"), "{err}");
    // Replanned with --force, nothing is kept (every case config changed): incomplete.
    let fam = root.join("synthetic");
    let (ok, _, err) = demcal(&["campaign", "plan", cfg.to_str().unwrap(), "--dir", fam.to_str().unwrap(), "--force"]);
    assert!(ok, "{err}");
    let (ok, _, err) = demcal(&["report", "--library", r, "--measured", &m, "--out", o, "--no-verify"]);
    assert!(!ok && err.contains("incomplete") && err.contains("54 of 54 cases pending") && err.contains("demcal campaign run"), "{err}");
    assert!(!out.join("report.md").exists(), "no partial report is left behind");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn verify_set_changes_only_the_verification_runs_and_refuses_a_value_of_another_kind() {
    let root = library("verifyset");
    let out = root.join("report");
    let (r, m, o) = (root.to_str().unwrap(), measured(), out.to_str().unwrap());
    // The synthetic rig without its angle noise: both seeds give the same friction angles, while
    // the response models (and so the calibrated values) stay those of the noisy library.
    let (ok, _, err) =
        demcal(&["report", "--library", r, "--measured", &m, "--out", o, "--material", "lactose", "--verify-set", "noise_std_deg=0", "--jobs", "2"]);
    assert!(ok, "{err}");
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("`noise_std_deg = 0`") && md.contains("--verify-set noise_std_deg=0"), "{md}");
    let cfg = std::fs::read_to_string(out.join("runs/synthetic/lactose/2kPa-seed2/config.toml")).unwrap();
    assert!(cfg.contains("noise_std_deg = 0") && cfg.contains("seed = 2"), "{cfg}");
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let lactose = &json[0]["materials"][0];
    for row in lactose["rows"].as_array().unwrap() {
        for x in row["verify"].as_array().unwrap() {
            let std = x["std"].as_f64().unwrap();
            if x["response"] == "cohesion_star" {
                assert!(std > 0.0, "cohesion keeps its noise: {x}");
            } else {
                assert_eq!(std, 0.0, "no angle noise left: {x}");
            }
        }
    }
    let (ok, _, err) = demcal(&["report", "--library", r, "--measured", &m, "--out", o, "--material", "lactose", "--verify-set", "noise_std_deg=none"]);
    assert!(!ok && err.contains("noise_std_deg") && err.contains("is a string") && err.contains("holds a float"), "{err}");
    let (ok, _, err) = demcal(&["report", "--library", r, "--measured", &m, "--out", o, "--verify-set", "profile"]);
    assert!(!ok && err.contains("KEY=VALUE") && err.contains("profile=standard"), "{err}");
    let _ = std::fs::remove_dir_all(&root);
}
