//! The diagnosis against effects hidden in DEM-made measurements. A seeded draw picks the
//! hidden truth (a candidate extension of `library/candidates.toml` at an effect size where the
//! power study names it, or none) and its parameters; the DEM rig runs at it at 0.4, 2 and 4
//! kPa, the tester's noise is added, and only the measured-data file reaches `demcal diagnose`,
//! which must name the planted cause (and `none` for the control) and, where it names one,
//! lower the DEM-verified residual.
//!
//! The tester reports the consolidated bulk density beside the locus, as ring shear testers do.
//! With the locus alone the `quick` cell's fill-to-fill scatter (4.3 degrees on phi_inc at 0.4
//! kPa, 0.10 to 0.19 kPa on c at 2 to 4 kPa) hides the planted effects (docs/diagnosis.md,
//! "Power and size"). Validation tier: six planted runs and up to nine verification runs, about
//! 4 minutes on 2 cores. `DEMCAL_PLANT_SEED=N` draws another truth; the seed is printed on failure.

use demcal::calibration as cal;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn library() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("library")
}

fn seed() -> u64 {
    std::env::var("DEMCAL_PLANT_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(7)
}

/// The candidates and effect sizes at which the DEM power study (docs/diagnosis.md, a tester of
/// one fill reporting the bulk density) names the planted cause in 80% of draws or more, with no
/// false alarm in 20 controls: free rotation over the central 80% of its design (17 of 20 draws)
/// and EEPA at the top of its surface energy (18 of 20). An odd seed (the default 7) plants
/// EEPA, an even one free rotation, whose runs take about three times as long. At these powers
/// about one seed in eight misses: seed 8 plants free rotation at mu 0.21, mu_r 0.24, whose
/// ln B of 4.79 names nothing because its held-out error (1.08) is above the baseline's (0.90).
fn powered() -> Vec<(&'static str, BTreeMap<String, (f64, f64)>)> {
    vec![("rolling_resistance", BTreeMap::new()), ("eepa_plasticity", [("gamma_star".to_string(), (4e-4, 6.944e-4))].into())]
}

/// Plants `truth`, writes the measured file into `dir` and runs `demcal diagnose` on it (the
/// binary, which is given nothing but the file); returns diagnosis.json.
fn diagnose_planted(truth: &cal::planted::Truth, dir: &Path, reg: &demcal::core::registry::Registry) -> serde_json::Value {
    let file = cal::diagnose::CandidatesFile::load(&library().join(cal::diagnose::CANDIDATES_FILE)).unwrap();
    let tester = cal::planted::Tester { repeats: 1, bulk_density: true };
    let text = cal::planted::measure(truth, &file, &library(), reg, "planted", &tester, 2).unwrap();
    std::fs::create_dir_all(dir).unwrap();
    let measured = dir.join("measured.toml");
    std::fs::write(&measured, &text).unwrap();
    eprintln!("measured (planted, seed {}):\n{text}", truth.seed);
    let out = dir.join("diagnosis");
    let st = Command::new(env!("CARGO_BIN_EXE_demcal"))
        .args(["diagnose", "--measured"])
        .arg(&measured)
        .args(["--material", "planted", "--library"])
        .arg(library())
        .arg("--out")
        .arg(&out)
        .args(["--verify-seeds", "1", "--jobs", "2"])
        .status()
        .unwrap();
    assert!(st.success(), "demcal diagnose failed (seed {})", truth.seed);
    serde_json::from_str(&std::fs::read_to_string(out.join("diagnosis.json")).unwrap()).unwrap()
}

#[test]
#[ignore = "validation tier: a DEM-planted cause and a control through `demcal diagnose`, about 4 minutes on 2 cores (13 with an even DEMCAL_PLANT_SEED)"]
fn the_diagnosis_names_a_planted_cause_and_none_for_the_control() {
    let reg = demcal::builtin_registry().unwrap();
    let file = cal::diagnose::CandidatesFile::load(&library().join(cal::diagnose::CANDIDATES_FILE)).unwrap();
    let seed = seed();
    // The planted cause is drawn among the powered candidates; the control has none, over the
    // central 80% of the baseline's design.
    let causes = powered();
    let (planted_cause, within) = &causes[(seed as usize) % causes.len()];
    let planted = cal::planted::draw(&file, &library(), &reg, seed, Some(planted_cause), 0.8, within).unwrap();
    let control = cal::planted::draw(&file, &library(), &reg, seed + 1, Some("none"), 0.8, &Default::default()).unwrap();
    let tmp = std::env::temp_dir().join(format!("demcal-diagnosis-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    for (truth, label) in [(&control, "control"), (&planted, "planted")] {
        let d = diagnose_planted(truth, &tmp.join(label), &reg);
        let named = d["named_cause"].as_str().unwrap().to_string();
        let gain = &d["gain"];
        eprintln!(
            "{label} (seed {}): truth {} {:?}; named {named}; RMS {} -> {}; candidates {}",
            truth.seed,
            truth.cause,
            truth.parameters,
            gain["rms_before"],
            gain["rms_after"],
            d["candidates"]
                .as_array()
                .unwrap()
                .iter()
                .map(|c| format!("{} ln B {:.2}", c["name"].as_str().unwrap(), c["evidence"].as_f64().unwrap()))
                .collect::<Vec<_>>()
                .join(", ")
        );
        assert_eq!(named, truth.cause, "{label}: the diagnosis named `{named}`, the planted cause is `{}` (DEMCAL_PLANT_SEED={seed})", truth.cause);
        if truth.cause != "none" {
            let (b, a) = (gain["rms_before"].as_f64().unwrap(), gain["rms_after"].as_f64().unwrap());
            assert!(a < b, "{label}: the DEM-verified RMS residual does not fall ({b:.2} -> {a:.2}; DEMCAL_PLANT_SEED={seed})");
        }
    }
    let _ = std::fs::remove_dir_all(&tmp);
}

/// A tester that also reports the consolidated bulk density (as ring shear testers do beside
/// the locus) gives the diagnosis a fourth response at each stress. On the library's Asimov
/// measurement (the truth family's response models at the truth, without noise or DEM): the
/// locus rows are the locus-only tester's, the bulk density is the family's solid fraction times
/// its particles' density, the control is named `none` with the baseline fitting its own models,
/// and an EEPA truth that the locus alone leaves below the naming threshold is named.
#[test]
fn a_tester_reporting_bulk_density_names_an_eepa_truth_that_the_locus_alone_misses() {
    let reg = demcal::builtin_registry().unwrap();
    let file = cal::diagnose::CandidatesFile::load(&library().join(cal::diagnose::CANDIDATES_FILE)).unwrap();
    let quiet = |_: &str| {};
    let opts = cal::diagnose::DiagnoseOptions { registry: &reg, verify_seeds: None, jobs: 2, runs_dir: None, log: &quiet, independent: None };
    let material = |text: &str| cal::measured::MeasuredFile::parse(text, Path::new("asimov.toml")).unwrap().material("planted").unwrap().clone();
    let locus_only = cal::planted::Tester::fills(1);
    let with_density = cal::planted::Tester { repeats: 1, bulk_density: true };
    let evidence = |d: &cal::diagnose::Diagnosis, name: &str| d.candidates.iter().find(|c| c.name == name).unwrap().evidence;
    // Seeds of the power study's draws (docs/diagnosis/power): a control and an EEPA truth.
    for (cause, seed) in [("none", 10_000), ("eepa_plasticity", 10_103)] {
        let truth = cal::planted::draw(&file, &library(), &reg, seed, Some(cause), 0.8, &Default::default()).unwrap();
        let a = material(&cal::planted::expected(&truth, &file, &library(), &reg, "planted", &locus_only).unwrap());
        let b = material(&cal::planted::expected(&truth, &file, &library(), &reg, "planted", &with_density).unwrap());
        assert_eq!(b.apparent_density_g_cm3, Some(1.0), "the library's particles are 1000 kg/m^3");
        for (ra, rb) in a.shear_cell.iter().zip(&b.shear_cell) {
            assert_eq!(ra.bulk_density_g_cm3, None);
            assert_eq!(cal::measured::ShearCellRow { bulk_density_g_cm3: None, bulk_density_uncertainty_g_cm3: None, ..rb.clone() }, *ra);
            let (rho, u) = (rb.bulk_density_g_cm3.unwrap(), rb.bulk_density_uncertainty_g_cm3.unwrap());
            assert!(rho > 0.25 && rho < 0.65 && u >= 0.02 * rho - 1e-4, "a solid fraction of a sphere bed: {rho} +- {u}");
        }
        let da = cal::diagnose::diagnose(&library(), &file, &file.candidates, &a, &opts).unwrap();
        let db = cal::diagnose::diagnose(&library(), &file, &file.candidates, &b, &opts).unwrap();
        assert_eq!(db.observations.iter().filter(|o| o.quantity == "bulk_density_g_cm3").count(), 3);
        assert_eq!(db.residuals_before.len(), da.residuals_before.len() + 3);
        assert_eq!(db.named_cause, cause, "seed {seed} with the bulk density: {:?}", truth.parameters);
        if cause == "none" {
            assert_eq!(da.named_cause, "none");
            assert!(db.baseline_score.chi2 < 0.01, "the baseline fits its own models' values to chi^2 {}", db.baseline_score.chi2);
        } else {
            let (ea, eb) = (evidence(&da, cause), evidence(&db, cause));
            assert!(ea < file.decision.min_ln_bayes_factor && eb > ea, "seed {seed}: ln B {ea:.2} from the locus, {eb:.2} with the bulk density");
        }
    }
}
