//! The calibration pipeline on the real ring shear rig, end to end through the CLI: plan, run,
//! analyze, calibrate, verify. A parameter set drawn at random inside the design space is run
//! by DEM as the "measurement" (a tester reports phi_inc and c, nothing else); the calibration,
//! which sees only that file, must recover it within the seed scatter the campaign's own
//! replicates measure, and the DEM run at the recovered values must reproduce the measurement.
//!
//! Reduced to stay in the fast tier: one consolidation stress (2 kPa), a 2 x 2 design in mu and
//! gamma* with two seeds per point (8 `quick` cases), one measurement and one verification run,
//! about a minute on 2 cores.

mod common;

use common::demcal;
use demcal::calibration::campaign::Campaign;
use demcal::calibration::factorial::main_effects;
use demcal::calibration::library::seed_scatter;
use rand::{Rng, SeedableRng};

const SEED: u64 = 20261222;

fn campaign_config() -> String {
    r#"schema = "demcal-campaign/1"
name = "recovery"
responses = ["phi_inc_deg", "cohesion_star", "phi_crit_deg"]
seed_key = "seed"

[design]
kind = "full_factorial"
replicates = 2
[[design.factor]]
name = "sigma_star"
levels = [3.472e-4]
[[design.factor]]
name = "gamma_star"
levels = [4.34e-6, 4.34e-5]
[[design.factor]]
name = "mu"
levels = [0.2, 0.45]

[rig]
type = "ring_shear"
profile = "quick"
seed = 1
[rig.particles]
effective_modulus_pa = 5.76e6
mean_diameter_m = 2e-3
psd_relative_std = 0.1
rotation_locked = true
[rig.contact]
type = "hertz_mindlin_jkr"
surface_energy_j_m2 = 0.05
[rig.protocol]
sigma_end_pa = 2000.0

[references]
E_pair = "particles.effective_modulus_pa"
d = "particles.mean_diameter_m"

[[space]]
factor = "sigma_star"
path = "protocol.sigma_end_pa"
multiply = ["E_pair"]
bounds = [1e-5, 1e-3]
log = true

[[space]]
factor = "gamma_star"
path = "contact.surface_energy_j_m2"
multiply = ["E_pair", "d"]
bounds = [1e-8, 1e-3]
log = true

[[space]]
factor = "mu"
path = "particles.sliding_friction"
bounds = [0.0, 1.5]

[calibration]
pair_modulus_pa = 5.76e6
variables = ["mu", "gamma_star"]
stress_factor = "sigma_star"
log10 = ["gamma_star"]
targets = [
  { response = "phi_inc_deg", measured = "phi_inc_deg" },
  { response = "cohesion_star", measured = "cohesion_star" },
]
[calibration.models]
phi_inc_deg = ["mu", "gamma_star", "mu*gamma_star"]
cohesion_star = ["mu", "gamma_star", "mu*gamma_star"]
"#
    .to_string()
}

fn ring_shear(mu: f64, gamma_j_m2: f64, seed: u64) -> String {
    format!(
        r#"type = "ring_shear"
profile = "quick"
seed = {seed}
[particles]
effective_modulus_pa = 5.76e6
mean_diameter_m = 2e-3
psd_relative_std = 0.1
rotation_locked = true
sliding_friction = {mu}
[contact]
type = "hertz_mindlin_jkr"
surface_energy_j_m2 = {gamma_j_m2}
[protocol]
sigma_end_pa = 2000.0
"#
    )
}

fn response(results: &serde_json::Value, name: &str) -> f64 {
    results["responses"][name].as_f64().unwrap_or(f64::NAN)
}

#[test]
fn a_hidden_parameter_set_run_by_dem_is_recovered_within_the_seed_scatter() {
    let dir = std::env::temp_dir().join(format!("demcal-recovery-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // The hidden truth, inside the design box, kept in this function only.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(SEED);
    let mu_true: f64 = rng.gen_range(0.25..0.40);
    let gamma_star_true = 10f64.powf(rng.gen_range((8e-6f64).log10()..(2.5e-5f64).log10()));
    let gamma_true = gamma_star_true * 5.76e6 * 2e-3;
    let tell = format!("seed {SEED}: hidden mu = {mu_true:.4}, gamma* = {gamma_star_true:.4e}");

    // The "tester": one DEM run at the truth (a seed the campaign does not use), reported as a
    // measured-powders file holding only what a ring shear tester gives.
    let meas_cfg = dir.join("measurement.toml");
    std::fs::write(&meas_cfg, ring_shear(mu_true, gamma_true, 101)).unwrap();
    let meas_out = dir.join("measurement");
    let (ok, _, err) = demcal(&["run", meas_cfg.to_str().unwrap(), "--output", meas_out.to_str().unwrap(), "--threads", "1"]);
    assert!(ok, "{tell}: {err}");
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(meas_out.join("results.json")).unwrap()).unwrap();
    let (phi_meas, c_meas) = (response(&m, "phi_inc_deg"), response(&m, "cohesion_pa"));
    assert!(phi_meas.is_finite() && c_meas > 0.0, "{tell}: measurement {phi_meas} deg, {c_meas} Pa");
    let measured = dir.join("measured.toml");
    std::fs::write(
        &measured,
        format!(
            "schema = \"measured-powders/1\"\n[[material]]\nname = \"hidden\"\nshear_cell = [ {{ sigma_end_kpa = 2.0, phi_inc_deg = {phi_meas}, cohesion_kpa = {} }} ]\n",
            c_meas / 1e3
        ),
    )
    .unwrap();

    // The campaign, planned, run, analyzed and calibrated through the CLI.
    let cfg = dir.join("campaign.toml");
    std::fs::write(&cfg, campaign_config()).unwrap();
    let camp = dir.join("camp");
    let c = camp.to_str().unwrap();
    for args in [
        vec!["campaign", "plan", cfg.to_str().unwrap(), "--dir", c],
        vec!["campaign", "run", c, "--jobs", "2", "--quiet"],
        vec!["campaign", "collect", c],
        vec!["campaign", "analyze", c],
    ] {
        let (ok, out, err) = demcal(&args);
        assert!(ok, "{tell}: {args:?}: {out}{err}");
    }
    // The replicates' scatter (the library's pooled seed scatter) from the campaign's cases.
    let data = Campaign::open(&camp).unwrap().dataset(&["phi_inc_deg".into(), "cohesion_star".into()], false).unwrap();
    let s_phi = seed_scatter(&data, "phi_inc_deg").unwrap().unwrap().0;
    let s_c = seed_scatter(&data, "cohesion_star").unwrap().unwrap().0 * 5.76e6;
    let out = dir.join("cal");
    let (ok, stdout, err) = demcal(&[
        "calibrate",
        "--campaign",
        c,
        "--measured",
        measured.to_str().unwrap(),
        "--material",
        "hidden",
        "--verify",
        "--verify-seeds",
        "1",
        "--allow-unconverged",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{tell}: {stdout}{err}");
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let row = &report["rows"][0];
    let best = &row["calibration"]["solutions"][0]["values"];
    let (mu_rec, gamma_rec) = (best["mu"].as_f64().unwrap(), best["gamma_star"].as_f64().unwrap());

    // The tolerance the replicates justify: a measurement and a verification run each scatter
    // by s, so their difference by s sqrt(2); three of those. In parameter space the same
    // through the design's slope of phi_inc over mu (the mean over the gamma* levels).
    let mu_effect = main_effects(&data, "phi_inc_deg").unwrap().into_iter().find(|e| e.factor == "mu").unwrap();
    let mean_at = |k: usize| mu_effect.values[k].iter().sum::<f64>() / mu_effect.values[k].len() as f64;
    let slope = (mean_at(1) - mean_at(0)) / (mu_effect.levels[1] - mu_effect.levels[0]);
    let k = 3.0 * 2f64.sqrt();
    let mu_tol = k * s_phi / slope.abs();
    eprintln!(
        "{tell}\nmeasured phi_inc {phi_meas:.2} deg, c {c_meas:.1} Pa; replicate scatter {s_phi:.2} deg, {s_c:.1} Pa; \
         recovered mu = {mu_rec:.4} (tolerance {mu_tol:.3}), gamma* = {gamma_rec:.3e}"
    );
    assert!(slope > 20.0, "{tell}: phi_inc must rise with mu across the design (slope {slope:.1} deg per unit mu)");
    assert!((mu_rec - mu_true).abs() <= mu_tol, "{tell}: recovered mu {mu_rec:.4}, |error| above {mu_tol:.3}");
    assert!(gamma_rec > 4.34e-6 * 0.5 && gamma_rec < 4.34e-5 * 2.0, "{tell}: recovered gamma* {gamma_rec:.3e} far outside the design");
    // Verified by DEM at the recovered values: the rig reproduces the measurement.
    let verify = row["verify"].as_array().unwrap();
    let v = |name: &str| verify.iter().find(|v| v["response"] == name).unwrap_or_else(|| panic!("{tell}: {name} not verified: {row}"));
    let phi_ver = v("phi_inc_deg")["mean"].as_f64().unwrap();
    let c_ver = v("cohesion_star")["mean"].as_f64().unwrap() * 5.76e6;
    eprintln!("verified by DEM: phi_inc {phi_ver:.2} deg, c {c_ver:.1} Pa");
    assert!((phi_ver - phi_meas).abs() <= k * s_phi, "{tell}: DEM at the recovered values gives phi_inc {phi_ver:.2}, measured {phi_meas:.2}");
    assert!((c_ver - c_meas).abs() <= k * s_c, "{tell}: DEM at the recovered values gives c {c_ver:.1} Pa, measured {c_meas:.1}");
    let _ = std::fs::remove_dir_all(&dir);
}
