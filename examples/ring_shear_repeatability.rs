//! The thesis's repeatability check (section 5.2: three fills of one parameter set, bulk
//! responses "within 5% of each other") on the `standard` cell (20 x 20 x 12 d, about 4,600
//! rotation-locked spheres): three seeds of `examples/ring_shear.toml`'s baseline with JKR
//! cohesion, run in parallel.
//!
//! Each fill is sheared at four locus stresses (20, 40, 60 and 80% of sigma_end) from its one
//! pre-sheared state, so one set of runs gives three evaluations of the same fills:
//! - Schulze's default (the shear points at 40, 60, 80%: the rig's default locus),
//! - Schulze with four shear points (20 to 80%),
//! - the thesis's (section 5.2: "this steady state value and the maximum shear stress values are
//!   then tabulated to get the incipient yield locus"): the four shear points and the pre-shear
//!   point.
//!
//! Per evaluation and response it prints the spread (max - min) / mean against 5%. The thesis's
//! check is the third. Each fill's rig output is written atomically to
//! `target/ring_shear_repeatability/PROFILE/seed_N.json` with its config; a rerun reuses a file
//! whose config matches (delete it to rerun the DEM).
//!
//! `cargo run --release --example ring_shear_repeatability [-- PROFILE]` (default `standard`)

use demcal_core::rig::{RigContext, RigOutput};
use demcal_rigs::ring_shear::evaluation::{fit_locus, LocusFit, StressPoint};
use rayon::prelude::*;
use std::path::PathBuf;

const FRACTIONS: [f64; 4] = [0.2, 0.4, 0.6, 0.8];
const SIGMA_END_PA: f64 = 2000.0;

/// The config of one fill. The wall speed is pinned to the rig's automatic speed for its
/// default locus (lowest stress 40% of sigma_end), so the added 20% point does not slow the
/// pre-shear; the inertial number at 20% is then sqrt(2) x 1.8e-3 = 2.5e-3, where mu(I)
/// (GDR MiDi, I_0 = 0.28) adds under 0.3% to the friction coefficient.
fn config(profile: &str, seed: u64) -> toml::Table {
    let base = config_with(profile, seed, "");
    let speed = demcal_rigs::ring_shear::config::RingShearConfig::from_table(&base).expect("example config").resolve().wall_speed;
    config_with(profile, seed, &format!("locus_fractions = {FRACTIONS:?}\nwall_speed_m_s = {speed:e}\n"))
}

fn config_with(profile: &str, seed: u64, protocol_extra: &str) -> toml::Table {
    format!(
        r#"type = "ring_shear"
profile = "{profile}"
seed = {seed}
[particles]
mean_diameter_m = 0.002
effective_modulus_pa = 5.76e6
sliding_friction = 0.4
rotation_locked = true
[contact]
type = "hertz_mindlin_jkr"
surface_energy_j_m2 = 0.1
[protocol]
sigma_end_pa = {SIGMA_END_PA}
gravity_during_shear = false
{protocol_extra}"#
    )
    .parse()
    .expect("example config")
}

/// The shear points (fraction of sigma_end, measured point) and the pre-shear point of one fill.
fn locus_of(output: &RigOutput) -> (StressPoint, Vec<(f64, StressPoint)>) {
    let pre = StressPoint::new(SIGMA_END_PA, output.response("tau_preshear_pa").expect("tau_preshear_pa"));
    let points = output.details["shear_points"]
        .as_array()
        .expect("shear_points in the rig details")
        .iter()
        .map(|p| (p["fraction"].as_f64().unwrap(), StressPoint::new(p["sigma_pa"].as_f64().unwrap(), p["tau_peak_pa"].as_f64().unwrap())))
        .collect();
    (pre, points)
}

fn spread(v: &[f64]) -> (f64, f64) {
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    let max = v.iter().cloned().fold(f64::MIN, f64::max);
    let min = v.iter().cloned().fold(f64::MAX, f64::min);
    (mean, (max - min) / mean.abs())
}

fn main() {
    let profile = std::env::args().nth(1).unwrap_or_else(|| "standard".into());
    demcal_plugins::link();
    let registry = demcal::builtin_registry().expect("registry");
    let dir = PathBuf::from("target/ring_shear_repeatability").join(&profile);
    std::fs::create_dir_all(&dir).expect("output directory");
    let t = std::time::Instant::now();
    let runs: Vec<(u64, RigOutput)> = [1u64, 2, 3]
        .into_par_iter()
        .map(|seed| {
            let path = dir.join(format!("seed_{seed}.json"));
            let cfg = config(&profile, seed);
            let cfg_text = toml::to_string(&cfg).unwrap();
            // A saved fill is reused only if it was run with this very config.
            let saved = std::fs::read(&path).ok().and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok());
            if let Some(saved) = saved.filter(|v| v["config"].as_str() == Some(cfg_text.as_str())) {
                return (seed, serde_json::from_value(saved["output"].clone()).expect("saved rig output"));
            }
            let rig = registry.build_rig(&cfg).expect("config");
            let out = rig.run(&RigContext::new(&registry)).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
            let record = serde_json::json!({ "config": cfg_text, "output": out });
            demcal_core::io::write_atomic(&path, &serde_json::to_vec_pretty(&record).unwrap()).expect("write the fill's result");
            (seed, out)
        })
        .collect();
    println!("ring shear repeatability, profile `{profile}`, 3 fills ({:.0} s wall; results in {})", t.elapsed().as_secs_f64(), dir.display());
    println!(
        "{:<6} {:>13} {:>11} {:>10} {:>14} {:>10} {:>8} {:>28}",
        "seed", "phi_crit_deg", "tau_pre_pa", "particles", "preshear_d", "converged", "failed", "tau_peak_pa at 20/40/60/80%"
    );
    let loci: Vec<_> = runs.iter().map(|(_, r)| locus_of(r)).collect();
    for ((seed, r), (pre, points)) in runs.iter().zip(&loci) {
        let taus: Vec<String> = points.iter().map(|(_, p)| format!("{:.1}", p.tau_pa)).collect();
        let v = |k: &str| r.response(k).unwrap_or(f64::NAN);
        println!(
            "{seed:<6} {:>13.2} {:>11.1} {:>10.0} {:>14.1} {:>10} {:>8} {:>28}",
            v("phi_crit_deg"),
            pre.tau_pa,
            v("particle_count"),
            v("preshear_travel_d"),
            v("preshear_converged"),
            format!("{}/{}", v("shear_points_failed"), points.len()),
            taus.join(" ")
        );
    }
    let phi_crit: Vec<f64> = runs.iter().map(|(_, r)| r.response("phi_crit_deg").unwrap()).collect();
    let (m, s) = spread(&phi_crit);
    println!("phi_crit_deg mean {m:.2}, spread (max - min)/mean {:.2}% {}", 100.0 * s, verdict(s));
    let evaluations: [(&str, &[f64], LocusFit); 3] = [
        ("Schulze, shear points 40-80% (the rig's default)", &[0.4, 0.6, 0.8], LocusFit::ShearPointsOnly),
        ("Schulze, shear points 20-80%", &FRACTIONS, LocusFit::ShearPointsOnly),
        ("thesis: shear points 20-80% and the pre-shear point", &FRACTIONS, LocusFit::WithPreShear),
    ];
    let mut thesis_within = true;
    for (i, (name, fractions, fit)) in evaluations.iter().enumerate() {
        let lines: Vec<_> = loci
            .iter()
            .map(|(pre, points)| {
                let chosen: Vec<StressPoint> = points.iter().filter(|(f, _)| fractions.iter().any(|g| (g - f).abs() < 1e-9)).map(|(_, p)| *p).collect();
                fit_locus(*pre, &chosen, *fit).expect("locus fit")
            })
            .collect();
        let phi: Vec<f64> = lines.iter().map(|l| l.phi_deg).collect();
        let c: Vec<f64> = lines.iter().map(|l| l.intercept_pa).collect();
        let (mp, sp) = spread(&phi);
        let (mc, sc) = spread(&c);
        let list = |v: &[f64], p: usize| v.iter().map(|x| format!("{x:.p$}")).collect::<Vec<_>>().join("/");
        println!("{name}:");
        println!("  phi_inc_deg {} mean {mp:.2}, spread {:.2}% {}", list(&phi, 2), 100.0 * sp, verdict(sp));
        println!("  cohesion_pa {} mean {mc:.1}, spread {:.2}% {}", list(&c, 1), 100.0 * sc, verdict(sc));
        if i == 2 {
            thesis_within = sp <= 0.05 && sc <= 0.05 && s <= 0.05;
        }
    }
    println!(
        "{}",
        if thesis_within {
            "repeatable by the thesis's evaluation: phi_inc, c and phi_crit within 5% over the three fills"
        } else {
            "not repeatable within 5% by the thesis's evaluation at this profile"
        }
    );
}

fn verdict(spread: f64) -> &'static str {
    if spread <= 0.05 {
        "within 5%"
    } else {
        "NOT within 5%"
    }
}
