//! The model extensions in the ring shear rig, against the seed-to-seed scatter the
//! tests measure: EEPA's cohesion grows with the consolidation stress more than JKR's (the stress
//! dependence the thesis's calibrated surface energy shows and JKR lacks, sections 6.4 and 8),
//! free capsules of aspect ratio 2 and rolling resistance raise the critical state angle of free
//! spheres. Every run is made once, in parallel, and shared: `cargo test --release --test
//! model_extensions -- --ignored --nocapture` prints the runs and a table of the arms. These
//! are the validation tier (`cargo test --release --workspace -- --ignored`); the law-level
//! physics of EEPA, clumps and rolling resistance is tested in the fast tier (plugins/tests).
//!
//! Runs (3 seeds per arm; 520 to 560 CPU-s measured, some 4.5 to 5 minutes on 2 free cores):
//! - `jkr-400`, `jkr-4000`, `eepa-400`, `eepa-4000`: the `quick` cell (12 x 12 x 10 d,
//!   rotation locked, mu_pp = 0.3), full Schulze procedure at sigma_end = 400 and 4000 Pa;
//! - `sphere`, `capsule`, `rolling`: free rotation, mu_pp = 0.3, a smaller cell (8 x 6 x 7 d,
//!   about 350 spheres or 340 capsules), pre-shear only (phi_crit).

use demcal_core::rig::{RigContext, RigOutput};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};

const SEEDS: [u64; 3] = [1, 2, 3];

/// The two end consolidation stresses of the cohesion test (Pa).
const SIGMA_LO: f64 = 400.0;
const SIGMA_HI: f64 = 4000.0;

/// JKR's surface energy gamma (J/m^2, the gamma of Eq. 4.1): pull-off `3 pi gamma R*` = 0.94 mN
/// for d = 2 mm (R* = 0.5 mm), a Bond number F_po / (sigma d^2) of 0.59 at 0.4 kPa, 0.12 at
/// 2 kPa and 0.06 at 4 kPa.
const JKR_GAMMA: f64 = 0.2;

/// The EEPA parameters, and how they were chosen.
///
/// - Plasticity ratio lambda_p = 0.5, the common value (Thakur et al. 2014). Each contact's
///   plastic overlap is `lambda_p^(2/3)` = 0.63 of the largest overlap it was pressed to.
/// - No constant pull-off (f0 = 0): all of EEPA's adhesion then comes from the plastic overlap.
///   A constant f0 is stress-independent, JKR-like, and would only dilute the difference tested.
/// - Surface energy Delta_gamma = 2 J/m^2, chosen so that EEPA's pull-off at the mean contact
///   force of the middle stress, 2 kPa, equals JKR's: the mean contact force of a bed at solid
///   fraction phi ~ 0.45 and coordination Z ~ 4.5 is `pi sigma d^2 / (phi Z)` ~ 1.55 sigma d^2 =
///   12 mN, its Hertz overlap 17 um, plastic overlap 11 um, intersection radius
///   `a_p ~ sqrt(2 R* delta_p)` = 0.10 mm, so `f_min = 1.5 pi Delta_gamma a_p` ~ 0.98 mN against
///   JKR's 0.94 mN (`Delta_gamma = 2 gamma R* / a_p ~ 10 gamma`). The two laws then have about
///   the same cohesion near 2 kPa and differ in how it changes with the stress (measured by the
///   ignored 2 kPa test, seeds 1 to 3: 235 Pa with JKR, 252 Pa with EEPA, scatter 13 Pa).
/// - Per contact, `a_p` grows as the cube root of the largest force (Hertz), so from 0.4 to
///   4 kPa EEPA's pull-off grows 10^(1/3) = 2.15 times while JKR's is fixed. EEPA's cap
///   `f_min <= 0.5 k2 delta_p^n` = `0.5 lambda_p / (1 - lambda_p)` F_max = 0.5 F_max binds only for
///   contacts weaker than about a third of the mean at 0.4 kPa (a thirtieth at 4 kPa), so the
///   surface energy, not the cap, sets the adhesion.
/// - Exponents n = chi = 1.5, tangential stiffness multiplier 1 (Mindlin's, as JKR's arm), and the
///   Coulomb limit sees the adhesion (`mu |F_n + 2 F_po|`, JKR's convention here): the two arms
///   differ only in the normal law.
const EEPA: &str = r#"type = "hertz_mindlin_eepa"
plasticity_ratio = 0.5
surface_energy_j_m2 = 2.0
constant_pull_off_n = 0.0
exponent = 1.5
adhesion_exponent = 1.5
stiffness_multiplier = 1.0
coulomb_includes_adhesion = true"#;

/// Rolling friction coefficient mu_r of the rolling arm, with EPSD (type C) rolling resistance.
const MU_R: f64 = 0.2;

/// The `quick` profile's automatic wall speed at sigma_end = 2 kPa (inertial number 1.8e-3 at
/// the lowest default locus stress, 800 Pa), 0.0161 m/s, used at both stresses of the cohesion
/// test: the automatic speed scales with the square root of the lowest locus stress and would make
/// the 0.4 kPa runs 3.2 times longer. The inertial number is then 5.7e-3 at the lowest shear point
/// of the 0.4 kPa runs (80 Pa) and 1.8e-3 at that of the 4 kPa runs, quasi-static both.
fn wall_speed() -> f64 {
    1.8e-3 * 10.0 * (0.4f64 * 2000.0 / 1000.0).sqrt()
}

/// A cohesion run: the `quick` cell with its defaults (rotation locked as in the thesis), mu_pp =
/// 0.3, gravity off during consolidation and shear (the top-plate stresses are the shear plane's).
/// Two shear points, at 20 and 80% of sigma_end: the linear locus's intercept through them is
/// better determined than through the default 40, 60 and 80% (the extrapolation to sigma = 0 is
/// shorter; measured at seeds 1 to 3 the ratio's scatter was 0.30 against 0.35), and costs two
/// shear points instead of three.
fn cohesion_config(law: &str, sigma_end: f64, seed: u64) -> toml::Table {
    let contact = match law {
        "jkr" => format!("type = \"hertz_mindlin_jkr\"\nsurface_energy_j_m2 = {JKR_GAMMA}"),
        "eepa" => EEPA.to_string(),
        _ => unreachable!(),
    };
    format!(
        r#"type = "ring_shear"
profile = "quick"
seed = {seed}
[particles]
sliding_friction = 0.3
[contact]
{contact}
[protocol]
sigma_end_pa = {sigma_end:.1}
wall_speed_m_s = {speed:e}
locus_fractions = [0.2, 0.8]
gravity_during_shear = false
[output]
plot = false
"#,
        speed = wall_speed()
    )
    .parse()
    .unwrap()
}

/// A critical-state run of free-rotating bodies in a cell of 8 x 6 x 7 d (the `[cell]` options;
/// two fins per plate), pre-shear only, at sigma_end = 2 kPa.
fn shape_config(arm: &str, seed: u64) -> toml::Table {
    let (particles, rolling) = match arm {
        "sphere" => ("shape = \"sphere\"".to_string(), ""),
        "capsule" => ("shape = \"capsule\"\naspect_ratio = 2.0\nspheres_per_capsule = 5".to_string(), ""),
        "rolling" => (format!("shape = \"sphere\"\nrolling_friction = {MU_R}"), "rolling = \"epsd\""),
        _ => unreachable!(),
    };
    format!(
        r#"type = "ring_shear"
profile = "quick"
seed = {seed}
[particles]
sliding_friction = 0.3
rotation_locked = false
{particles}
[contact]
type = "hertz_mindlin"
{rolling}
[cell]
length_d = 8.0
width_d = 6.0
separation_d = 7.0
[protocol]
sigma_end_pa = 2000.0
gravity_during_shear = false
yield_locus = false
[output]
plot = false
"#
    )
    .parse()
    .unwrap()
}

/// Name, config and the run's cost in CPU-s measured on one core (for the work order).
type Case = (String, toml::Table, f64);

fn cases() -> Vec<Case> {
    let mut cases = Vec::new();
    for seed in SEEDS {
        for (law, sigma, cost) in [("jkr", SIGMA_HI, 43.0), ("jkr", SIGMA_LO, 36.0), ("eepa", SIGMA_HI, 30.0), ("eepa", SIGMA_LO, 23.0)] {
            cases.push((format!("{law}-{sigma:.0}-s{seed}"), cohesion_config(law, sigma, seed), cost));
        }
        for (arm, cost) in [("capsule", 35.0), ("sphere", 12.0), ("rolling", 11.0)] {
            cases.push((format!("{arm}-s{seed}"), shape_config(arm, seed), cost));
        }
    }
    cases
}

/// Runs the cases on the rayon pool's threads, longest first (one thread per run). With
/// `DEMCAL_TEST_CACHE=DIR` results are kept in DIR by case name for local iteration (never set
/// in CI).
fn run_cases(mut cases: Vec<Case>) -> BTreeMap<String, RigOutput> {
    demcal_plugins::link();
    let registry = demcal::builtin_registry().unwrap();
    let cache = std::env::var_os("DEMCAL_TEST_CACHE").map(std::path::PathBuf::from);
    cases.sort_by(|a, b| b.2.total_cmp(&a.2));
    let t = std::time::Instant::now();
    let next = AtomicUsize::new(0);
    let out = Mutex::new(BTreeMap::new());
    let seconds = Mutex::new(BTreeMap::new());
    let workers = rayon::current_num_threads().min(cases.len());
    (0..workers).into_par_iter().for_each(|_| loop {
        let i = next.fetch_add(1, Ordering::SeqCst);
        let Some((name, cfg, _)) = cases.get(i) else { break };
        let file = cache.as_ref().map(|d| d.join(format!("{name}.json")));
        let cached = file.as_ref().and_then(|f| std::fs::read(f).ok()).and_then(|b| serde_json::from_slice::<RigOutput>(&b).ok());
        let r = match cached {
            Some(r) => r,
            None => {
                let t0 = std::time::Instant::now();
                let rig = registry.build_rig(cfg).unwrap();
                let r = rig.run(&RigContext::new(&registry)).unwrap_or_else(|e| panic!("{name}: {e}"));
                seconds.lock().unwrap().insert(name.clone(), t0.elapsed().as_secs_f64());
                if let Some(f) = &file {
                    let _ = std::fs::create_dir_all(f.parent().unwrap());
                    let _ = std::fs::write(f, serde_json::to_vec(&r).unwrap());
                }
                r
            }
        };
        out.lock().unwrap().insert(name.clone(), r);
    });
    let out = out.into_inner().unwrap();
    let seconds = seconds.into_inner().unwrap();
    eprintln!("model extension runs: {:.1} s wall on {workers} threads ({:.1} s of runs)", t.elapsed().as_secs_f64(), seconds.values().sum::<f64>());
    for (name, r) in &out {
        let v = |k: &str| r.response(k).unwrap_or(f64::NAN);
        eprintln!(
            "{name:<14} {:6.1} s  c {:7.1} Pa phi_inc {:6.2} phi_crit {:6.2} solid {:.3} servo {:.4} spheres {}",
            seconds.get(name).copied().unwrap_or(0.0),
            v("cohesion_pa"),
            v("phi_inc_deg"),
            v("phi_crit_deg"),
            v("solid_fraction"),
            v("servo_error"),
            v("particle_count")
        );
    }
    out
}

fn runs() -> &'static BTreeMap<String, RigOutput> {
    static RUNS: OnceLock<BTreeMap<String, RigOutput>> = OnceLock::new();
    RUNS.get_or_init(|| run_cases(cases()))
}

/// The six runs of the ignored 2 kPa check.
fn runs_2kpa() -> &'static BTreeMap<String, RigOutput> {
    static RUNS: OnceLock<BTreeMap<String, RigOutput>> = OnceLock::new();
    RUNS.get_or_init(|| {
        let mut cases = Vec::new();
        for seed in SEEDS {
            cases.push((format!("jkr-2000-s{seed}"), cohesion_config("jkr", 2000.0, seed), 40.0));
            cases.push((format!("eepa-2000-s{seed}"), cohesion_config("eepa", 2000.0, seed), 27.0));
        }
        run_cases(cases)
    })
}

fn get(name: &str, response: &str) -> f64 {
    // The 2 kPa runs are only made by the ignored test that reads them.
    let all = if name.contains("-2000-") { runs_2kpa() } else { runs() };
    let r = all.get(name).unwrap_or_else(|| panic!("no run {name}"));
    let v = r.response(response).unwrap_or_else(|| panic!("{name} has no {response}"));
    assert!(v.is_finite(), "{name}: {response} = {v}");
    v
}

fn arm(prefix: &str, response: &str) -> Vec<f64> {
    SEEDS.iter().map(|s| get(&format!("{prefix}-s{s}"), response)).collect()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Sample standard deviation.
fn sd(v: &[f64]) -> f64 {
    let m = mean(v);
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

/// Pooled seed-to-seed standard deviation of two arms of equal size.
fn pooled(a: &[f64], b: &[f64]) -> f64 {
    ((sd(a).powi(2) + sd(b).powi(2)) / 2.0).sqrt()
}

fn row(label: &str, v: &[f64]) {
    eprintln!("  {label:<22} mean {:8.3}  sd {:7.3}  seeds {:?}", mean(v), sd(v), v.iter().map(|x| (x * 1000.0).round() / 1000.0).collect::<Vec<_>>());
}

#[test]
#[ignore = "validation tier: EEPA vs JKR cohesion at 0.4 and 4 kPa, three seeds each"]
fn eepa_cohesion_grows_with_the_consolidation_stress_more_than_jkr_cohesion() {
    let c = |law: &str, sigma: f64| arm(&format!("{law}-{sigma:.0}"), "cohesion_pa");
    let (jl, jh, el, eh) = (c("jkr", SIGMA_LO), c("jkr", SIGMA_HI), c("eepa", SIGMA_LO), c("eepa", SIGMA_HI));
    // JKR's cohesion grows with sigma_end too (about twice from 0.4 to 4 kPa): the bed
    // consolidates denser (solid fraction 0.42 to 0.48), with more contacts per area. EEPA adds the
    // growth of each contact's adhesion with its plastic overlap on top of that.
    // One seed gives one fill at both stresses (the fill does not depend on sigma_end): the
    // ratio is taken per seed, which removes the fill-to-fill variation both stresses share.
    let ratio = |hi: &[f64], lo: &[f64]| hi.iter().zip(lo).map(|(h, l)| h / l).collect::<Vec<_>>();
    let (rj, re) = (ratio(&jh, &jl), ratio(&eh, &el));
    let (scatter_lo, scatter_hi, scatter_ratio) = (pooled(&jl, &el), pooled(&jh, &eh), pooled(&rj, &re));
    let diff = mean(&re) - mean(&rj);
    eprintln!("cohesion from the yield locus (Pa) and c(4 kPa) / c(0.4 kPa), {} seeds:", SEEDS.len());
    row("JKR c(0.4 kPa)", &jl);
    row("JKR c(4 kPa)", &jh);
    row("EEPA c(0.4 kPa)", &el);
    row("EEPA c(4 kPa)", &eh);
    row("JKR ratio", &rj);
    row("EEPA ratio", &re);
    eprintln!(
        "  pooled scatter: c {scatter_lo:.1} Pa at 0.4 kPa, {scatter_hi:.1} Pa at 4 kPa, ratio {scatter_ratio:.3}; EEPA - JKR ratio {diff:.3} (threshold {:.3})",
        2.0 * scatter_ratio
    );
    // Both laws are cohesive well beyond the seed scatter at both stresses.
    for (label, v, s) in
        [("JKR at 0.4 kPa", &jl, scatter_lo), ("EEPA at 0.4 kPa", &el, scatter_lo), ("JKR at 4 kPa", &jh, scatter_hi), ("EEPA at 4 kPa", &eh, scatter_hi)]
    {
        assert!(mean(v) > 3.0 * s, "{label}: mean cohesion {:.1} Pa is not three seed scatters ({s:.1} Pa) above zero", mean(v));
    }
    assert!(
        diff > 2.0 * scatter_ratio,
        "c(4 kPa) / c(0.4 kPa): EEPA {:.3} - JKR {:.3} = {diff:.3} is not above twice the seed scatter {scatter_ratio:.3}",
        mean(&re),
        mean(&rj)
    );
}

/// The condition for comparing the laws at all: both give a bulk cohesion well above the seed
/// scatter at 2 kPa (six more full runs, about 200 CPU-s): `cargo test --release --test
/// model_extensions -- --ignored --nocapture`.
#[test]
#[ignore = "validation tier: JKR and EEPA cohesion at 2 kPa, six more full runs"]
fn both_laws_are_cohesive_well_beyond_the_seed_scatter_at_2_kpa() {
    let (j, e) = (arm("jkr-2000", "cohesion_pa"), arm("eepa-2000", "cohesion_pa"));
    let scatter = pooled(&j, &e);
    eprintln!("cohesion from the yield locus (Pa) at 2 kPa:");
    row("JKR c(2 kPa)", &j);
    row("EEPA c(2 kPa)", &e);
    eprintln!("  pooled scatter {scatter:.1} Pa");
    for (label, v) in [("JKR", &j), ("EEPA", &e)] {
        assert!(mean(v) > 3.0 * scatter, "{label} at 2 kPa: mean cohesion {:.1} Pa is not three seed scatters ({scatter:.1} Pa) above zero", mean(v));
    }
}

#[test]
#[ignore = "validation tier: capsules vs spheres phi_crit, three seeds each"]
fn free_capsules_of_aspect_ratio_two_have_a_larger_critical_state_angle_than_free_spheres() {
    let (s, c) = (arm("sphere", "phi_crit_deg"), arm("capsule", "phi_crit_deg"));
    // Five spheres per capsule: about 300 bodies.
    for n in arm("capsule", "particle_count") {
        let bodies = n / 5.0;
        assert!((250.0..=420.0).contains(&bodies), "{bodies} capsules");
    }
    let scatter = pooled(&s, &c);
    let diff = mean(&c) - mean(&s);
    eprintln!("phi_crit (deg), free rotation, mu_pp = 0.3, 8 x 6 x 7 d cell:");
    row("spheres", &s);
    row("capsules A_r = 2", &c);
    eprintln!("  capsules - spheres {diff:.3} deg, pooled scatter {scatter:.3} deg (threshold {:.3})", 2.0 * scatter);
    assert!(diff > 2.0 * scatter, "capsules raise phi_crit by {diff:.3} deg, not above twice the seed scatter {scatter:.3} deg");
}

#[test]
#[ignore = "validation tier: EPSD rolling resistance vs none, three seeds each"]
fn rolling_resistance_raises_the_critical_state_angle_of_free_spheres() {
    let (s, r) = (arm("sphere", "phi_crit_deg"), arm("rolling", "phi_crit_deg"));
    let scatter = pooled(&s, &r);
    let diff = mean(&r) - mean(&s);
    eprintln!("phi_crit (deg), free spheres, mu_pp = 0.3, 8 x 6 x 7 d cell:");
    row("no rolling resistance", &s);
    row(&format!("epsd mu_r = {MU_R}"), &r);
    eprintln!("  rolling - none {diff:.3} deg, pooled scatter {scatter:.3} deg (threshold {:.3})", 2.0 * scatter);
    assert!(diff > 2.0 * scatter, "rolling resistance raises phi_crit by {diff:.3} deg, not above twice the seed scatter {scatter:.3} deg");
}

/// Rolling resistance is chosen by name in `[contact]`; a rolling friction without a rolling part
/// would silently do nothing, so the rig refuses it (before filling).
#[test]
fn a_rolling_friction_without_a_rolling_law_is_refused() {
    demcal_plugins::link();
    let registry = demcal::builtin_registry().unwrap();
    let mut cfg = shape_config("rolling", 1);
    cfg["contact"].as_table_mut().unwrap().remove("rolling");
    let err = registry.build_rig(&cfg).unwrap().run(&RigContext::new(&registry)).err().expect("a rolling friction without a rolling law must be refused");
    assert!(err.to_string().contains("rolling = \"epsd\""), "{err}");
    // Types A and C by name.
    for law in ["epsd", "constant_torque"] {
        let mut cfg = shape_config("rolling", 1);
        cfg["contact"].as_table_mut().unwrap().insert("rolling".into(), law.into());
        assert!(registry.build_rig(&cfg).is_ok(), "{law}");
        let spec = registry.resolve_contact(cfg["contact"].as_table().unwrap()).unwrap();
        assert_eq!(spec.rolling.map(|r| r.name), Some(law.to_string()));
    }
}
