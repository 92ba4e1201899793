//! The ring shear rig against the trends the thesis and the literature establish, at the
//! `quick` profile. Every run the tests need is made once, in parallel, and shared.
//!
//! Two tiers. The reduced tests (four runs, one seed) run with `cargo test --release`: phi_crit
//! rises with friction and the cohesion with the surface energy by margins an order of magnitude
//! beyond the seed scatter the full study measures (0.6 deg, tens of Pa), and the servo holds.
//! The full study (19 runs, three seeds per arm: the seed scatter itself, and the dimensional
//! analysis of section 5.1) is the validation tier:
//! `cargo test --release --test ring_shear -- --ignored --nocapture`.

use demcal_core::rig::{RigContext, RigOutput};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::sync::OnceLock;

const SEEDS: [u64; 3] = [1, 2, 3];

/// A quick-profile config. Gravity is off during consolidation and shear, so the top-plate
/// stresses are the shear plane's (the bed weight does not enter the locus).
fn config(mu: f64, gamma: f64, d: f64, g: f64, seed: u64, locus: bool) -> toml::Table {
    let contact = if gamma > 0.0 { format!("type = \"hertz_mindlin_jkr\"\nsurface_energy_j_m2 = {gamma:e}") } else { "type = \"hertz_mindlin\"".into() };
    format!(
        r#"type = "ring_shear"
profile = "quick"
seed = {seed}
[particles]
mean_diameter_m = {d:e}
sliding_friction = {mu}
[contact]
{contact}
[protocol]
sigma_end_pa = 2000.0
gravity_m_s2 = {g}
gravity_during_shear = false
yield_locus = {locus}
"#
    )
    .parse()
    .unwrap()
}

/// Every run of these tests, made once and shared: phi_crit over mu (3 seeds each; the mu = 0.3
/// seed-1 run carries the full locus and is the gamma = 0 cohesion run), the cohesion over gamma
/// (`base-s1` is the gamma = 0.1 run) and the dimensional-analysis study.
fn cases() -> Vec<(String, toml::Table)> {
    let mut cases: Vec<(String, toml::Table)> = Vec::new();
    for mu in [0.1, 0.3, 0.5] {
        for seed in SEEDS {
            cases.push((format!("mu{mu}-s{seed}"), config(mu, 0.0, 2e-3, 9.81, seed, mu == 0.3 && seed == 1)));
        }
    }
    cases.push(("gamma0.5-s1".into(), config(0.3, 0.5, 2e-3, 9.81, 1, true)));
    cases.extend(scaling_cases());
    cases
}

/// The dimensional-analysis study (thesis section 5.1), nine full runs (the base arm's seed 1 is
/// also the cohesion test's gamma = 0.1 run): halve d and sigma_d
/// (psd ratio held), halve gamma (gamma / (E' d) held), keep E', sigma_end, rho and v_wall
/// (sigma_end / E', E' / (rho v^2) held; the automatic wall speed keeps the inertial number),
/// double g (bed weight ratio rho g H / sigma_end held), cell in d (geometry held). The
/// negative control halves d but not gamma (gamma / (E' d) doubles).
fn scaling_cases() -> Vec<(String, toml::Table)> {
    let mut cases = Vec::new();
    for seed in SEEDS {
        cases.push((format!("base-s{seed}"), config(0.3, 0.1, 2e-3, 9.81, seed, true)));
        cases.push((format!("scaled-s{seed}"), config(0.3, 0.05, 1e-3, 19.62, seed, true)));
        cases.push((format!("control-s{seed}"), config(0.3, 0.1, 1e-3, 19.62, seed, true)));
    }
    cases
}

/// Runs cases in parallel (one thread per run). With `DEMCAL_TEST_CACHE=DIR` results are kept
/// in DIR by case name for local iteration (never set in CI).
fn run_cases(cases: Vec<(String, toml::Table)>) -> BTreeMap<String, RigOutput> {
    demcal_plugins::link();
    let registry = demcal::builtin_registry().unwrap();
    let cache = std::env::var_os("DEMCAL_TEST_CACHE").map(std::path::PathBuf::from);
    let t = std::time::Instant::now();
    let out: BTreeMap<String, RigOutput> = cases
        .into_par_iter()
        .map(|(name, cfg)| {
            let file = cache.as_ref().map(|d| d.join(format!("{name}.json")));
            if let Some(r) = file.as_ref().and_then(|f| std::fs::read(f).ok()).and_then(|b| serde_json::from_slice(&b).ok()) {
                return (name, r);
            }
            let rig = registry.build_rig(&cfg).unwrap();
            let r = rig.run(&RigContext::new(&registry)).unwrap_or_else(|e| panic!("{name}: {e}"));
            if let Some(f) = file {
                let _ = std::fs::create_dir_all(f.parent().unwrap());
                let _ = std::fs::write(f, serde_json::to_vec(&r).unwrap());
            }
            (name, r)
        })
        .collect();
    eprintln!("ring shear runs: {:.1} s", t.elapsed().as_secs_f64());
    for (name, r) in &out {
        let v = |k: &str| r.response(k).unwrap_or(f64::NAN);
        eprintln!(
            "{name:<14} phi_inc {:6.2} c {:7.1} Pa phi_crit {:6.2} servo {:.4} converged {} n {}",
            v("phi_inc_deg"),
            v("cohesion_pa"),
            v("phi_crit_deg"),
            v("servo_error"),
            v("preshear_converged"),
            v("particle_count")
        );
    }
    out
}

fn runs() -> &'static BTreeMap<String, RigOutput> {
    static RUNS: OnceLock<BTreeMap<String, RigOutput>> = OnceLock::new();
    RUNS.get_or_init(|| run_cases(cases()))
}

/// The reduced tier's four runs, seed 1: phi_crit at mu = 0.1 and 0.5 (pre-shear only), the
/// cohesion at gamma = 0 and 0.5 J/m^2 (mu = 0.3, full locus).
fn reduced_runs() -> &'static BTreeMap<String, RigOutput> {
    static RUNS: OnceLock<BTreeMap<String, RigOutput>> = OnceLock::new();
    RUNS.get_or_init(|| {
        run_cases(vec![
            ("mu0.1".into(), config(0.1, 0.0, 2e-3, 9.81, 1, false)),
            ("mu0.5".into(), config(0.5, 0.0, 2e-3, 9.81, 1, false)),
            ("gamma0".into(), config(0.3, 0.0, 2e-3, 9.81, 1, true)),
            ("gamma0.5".into(), config(0.3, 0.5, 2e-3, 9.81, 1, true)),
        ])
    })
}

fn reduced(name: &str, response: &str) -> f64 {
    let r = reduced_runs().get(name).unwrap_or_else(|| panic!("no run {name}"));
    r.response(response).unwrap_or_else(|| panic!("{name} has no {response}"))
}

/// phi_crit at mu = 0.1 and 0.5 (measured 23.0 and 47.5 deg over three seeds, scatter 0.6 deg):
/// one seed each must differ by far more than five times that scatter.
#[test]
fn reduced_critical_state_angle_rises_with_friction() {
    let (lo, hi) = (reduced("mu0.1", "phi_crit_deg"), reduced("mu0.5", "phi_crit_deg"));
    eprintln!("phi_crit at mu 0.1 and 0.5: {lo:.2}, {hi:.2} deg");
    assert!(hi - lo > 10.0, "phi_crit rises by only {:.2} deg from mu 0.1 to 0.5", hi - lo);
    assert!(lo > 10.0 && hi < 60.0, "phi_crit {lo:.2} / {hi:.2} deg outside any granular range");
}

/// Without surface energy the linearized locus keeps a small intercept: the incipient points of
/// the over-consolidated bed lie above its critical-state line and the locus of a cohesionless
/// bed curves down to the origin (Schulze, Powders and Bulk Solids, section 3.3), so the straight
/// line through 0.4 to 0.8 sigma_end meets the axis above zero (measured 76 Pa, 4% of
/// sigma_end, at `quick`); it stays below 10% of sigma_end. Surface energy raises it by more
/// than that again (measured 469 Pa at gamma = 0.5 J/m^2).
#[test]
fn reduced_cohesion_is_small_without_surface_energy_and_rises_with_it() {
    let (c0, c05) = (reduced("gamma0", "cohesion_pa"), reduced("gamma0.5", "cohesion_pa"));
    eprintln!("cohesion at gamma 0 and 0.5 J/m^2: {c0:.1}, {c05:.1} Pa");
    assert!(c0.abs() < 0.1 * 2000.0, "c = {c0} Pa at gamma = 0");
    assert!(c05 > c0 + 0.1 * 2000.0, "cohesion at gamma 0.5 ({c05:.1} Pa) is not above gamma 0 ({c0:.1} Pa)");
}

#[test]
fn reduced_servo_holds_the_normal_stress_within_two_percent_while_shearing() {
    check_servo(reduced_runs());
}

fn get(name: &str, response: &str) -> f64 {
    let r = runs().get(name).unwrap_or_else(|| panic!("no run {name}"));
    r.response(response).unwrap_or_else(|| panic!("{name} has no {response}"))
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Sample standard deviation.
fn sd(v: &[f64]) -> f64 {
    let m = mean(v);
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

fn arm(prefix: &str, response: &str) -> Vec<f64> {
    SEEDS.iter().map(|s| get(&format!("{prefix}-s{s}"), response)).collect()
}

#[test]
#[ignore = "validation tier: phi_crit over mu, three seeds each, against the measured seed scatter"]
fn critical_state_angle_rises_with_friction_beyond_the_seed_scatter() {
    let groups: Vec<Vec<f64>> = [0.1, 0.3, 0.5].iter().map(|mu| arm(&format!("mu{mu}"), "phi_crit_deg")).collect();
    // Pooled seed-to-seed standard deviation: the repeatability of phi_crit at `quick`.
    let scatter = (groups.iter().map(|g| sd(g).powi(2)).sum::<f64>() / groups.len() as f64).sqrt();
    let means: Vec<f64> = groups.iter().map(|g| mean(g)).collect();
    eprintln!("phi_crit by mu 0.1, 0.3, 0.5: {means:?} (per seed {groups:?}); seed scatter {scatter:.3} deg");
    for k in 0..2 {
        let step = means[k + 1] - means[k];
        assert!(step > 2.0 * scatter, "phi_crit step {step:.3} deg is not above twice the seed scatter {scatter:.3} deg");
    }
}

/// The cohesion over gamma 0, 0.1 and 0.5 J/m^2: the intercept without surface energy stays
/// below 10% of sigma_end (the curvature of a cohesionless locus, as in the reduced test) and
/// rises with gamma.
#[test]
#[ignore = "validation tier: the cohesion at gamma 0, 0.1 and 0.5 J/m^2 from the full study's runs"]
fn cohesion_is_small_without_surface_energy_and_rises_with_it() {
    let sigma_end = 2000.0;
    let c0 = get("mu0.3-s1", "cohesion_pa");
    let c01 = get("base-s1", "cohesion_pa");
    let c05 = get("gamma0.5-s1", "cohesion_pa");
    eprintln!("cohesion at gamma 0, 0.1, 0.5 J/m^2: {c0:.1}, {c01:.1}, {c05:.1} Pa");
    assert!(c0.abs() < 0.1 * sigma_end, "c = {c0} Pa at gamma = 0");
    assert!(c01 > c0 && c05 > c01, "cohesion must rise with gamma: {c0}, {c01}, {c05}");
}

#[test]
#[ignore = "validation tier: the servo over every run of the full study"]
fn servo_holds_the_normal_stress_within_two_percent_while_shearing() {
    check_servo(runs());
}

fn check_servo(runs: &BTreeMap<String, RigOutput>) {
    for (name, r) in runs {
        let Some(e) = r.response("servo_error") else { continue };
        assert!(e < 0.02, "{name}: window mean strays {:.2}% from sigma_end", 100.0 * e);
        let bed = r.response("bed_weight_ratio").unwrap();
        assert!(bed > 0.0 && bed < 0.2, "{name}: bed weight ratio {bed}");
    }
}

/// Section 5.1: every Pi group of Table 5.2 and the bed weight ratio held, the responses agree
/// within the seed scatter; the negative control (gamma / (E' d) doubled) does not.
#[test]
#[ignore = "validation tier: the dimensional analysis of section 5.1, nine full runs"]
fn scaling_that_holds_every_pi_group_leaves_the_responses_unchanged() {
    // Two-sided Student t at 1% with 4 degrees of freedom (3 seeds per arm): the difference of
    // two arm means is compared with t times its standard error, per response.
    let t_crit = 4.604;
    let se = |a: &[f64], b: &[f64]| ((sd(a).powi(2) + sd(b).powi(2)) / 2.0).sqrt() * (2.0 / SEEDS.len() as f64).sqrt();
    for response in ["phi_inc_deg", "phi_crit_deg", "cohesion_star"] {
        let (a, b, c) = (arm("base", response), arm("scaled", response), arm("control", response));
        let diff = (mean(&a) - mean(&b)).abs();
        eprintln!("{response}: base {a:?}, scaled {b:?}, control {c:?}; |diff| {diff:.3e}, standard error {:.3e}", se(&a, &b));
        assert!(diff <= t_crit * se(&a, &b), "{response}: the scaled arm differs by {diff:.3e}, beyond the seed scatter (t {t_crit} x {:.3e})", se(&a, &b));
    }
    // The negative control doubles gamma / (E' d): its cohesion must be larger (a directional
    // hypothesis: one-sided Student t at 1% with 4 degrees of freedom).
    let t_one_sided = 3.747;
    let (a, c) = (arm("base", "cohesion_star"), arm("control", "cohesion_star"));
    let diff = mean(&c) - mean(&a);
    eprintln!("negative control: c/E' larger by {diff:.3e}, {:.2} standard errors", diff / se(&a, &c));
    assert!(diff > t_one_sided * se(&a, &c), "negative control: c/E' larger by only {diff:.3e} (standard error {:.3e})", se(&a, &c));
}

/// The pre-shear goes on past its first travel until the steady state holds or the cap, and a
/// shear point until its failure drop or the cap (the `standard` and `thesis` protocol; `quick`
/// keeps fixed travels). A 6 x 6 x 6 d cell with short first travels, so that both extend.
#[test]
fn preshear_runs_to_steady_state_and_shear_points_to_failure_within_their_caps() {
    demcal_plugins::link();
    let registry = demcal::builtin_registry().unwrap();
    let (first_pre, cap_pre, first_shear, cap_shear) = (0.6, 3.0, 0.4, 1.6);
    let cfg: toml::Table = format!(
        r#"type = "ring_shear"
profile = "quick"
seed = 1
[particles]
sliding_friction = 0.3
[contact]
type = "hertz_mindlin"
[cell]
length_d = 6.0
width_d = 6.0
separation_d = 6.0
fin_count = 1
[protocol]
gravity_during_shear = false
locus_fractions = [0.5, 0.8]
preshear_travel_d = {first_pre}
preshear_max_travel_d = {cap_pre}
shear_travel_d = {first_shear}
shear_max_travel_d = {cap_shear}
steady_travel_d = 0.5
"#
    )
    .parse()
    .unwrap();
    let out = registry.build_rig(&cfg).unwrap().run(&RigContext::new(&registry)).unwrap();
    let travel = out.response("preshear_travel_d").unwrap();
    let converged = out.response("preshear_converged").unwrap() == 1.0;
    eprintln!("pre-shear travel {travel:.2} d, converged {converged}");
    assert!(travel > first_pre + 0.5, "the pre-shear was not extended past its first {first_pre} d: {travel} d");
    assert!(travel <= cap_pre + 1e-6, "the pre-shear ran past its cap {cap_pre} d: {travel} d");
    assert!(converged || travel > cap_pre - 0.5, "stopped at {travel} d neither converged nor at the cap");
    let d = 2e-3;
    for p in out.details["shear_points"].as_array().unwrap() {
        let (t, failed) = (p["travel_m"].as_f64().unwrap() / d, p["peak_followed_by_drop"].as_bool().unwrap());
        eprintln!("shear point {}: travel {t:.2} d, failed {failed}", p["fraction"]);
        assert!(t >= first_shear - 0.05 && t <= cap_shear + 1e-6, "shear point travel {t} d outside [{first_shear}, {cap_shear}]");
        assert!(failed || t > cap_shear - 0.5, "a shear point stopped at {t} d neither failed nor at the cap");
    }
    assert_eq!(
        out.response("shear_points_failed").unwrap() as usize,
        out.details["shear_points"].as_array().unwrap().iter().filter(|p| p["peak_followed_by_drop"] == true).count()
    );
}

/// The most demanding beds the rig accepts: rotation-locked capsules at the largest aspect
/// ratio and sphere count (A_r = 3, 8 spheres), cohesive (JKR, gamma = 0.03 J/m^2), at the
/// thesis's highest consolidation stress (4 kPa, sigma_end / E' = 6.94e-4) and beyond it
/// (8 kPa on a stiffer E' = 11.52 MPa, the same ratio), three seeds each, with the yield locus.
/// Every case runs to the end (the seed-13 bed blew up under a lid seated on its one highest
/// particle; at 8 kPa seeds 11 and 13 stopped on the engine's 0.3 overlap check while their
/// member spheres held steady overlaps near it), the largest overlap stays below the rig's
/// check, and the servo holds sigma_end within 2%.
#[test]
#[ignore = "validation tier: six capsule runs at A_r = 3, 4 and 8 kPa"]
fn the_most_demanding_capsule_beds_run_to_the_end() {
    let mut cases = Vec::new();
    for (sigma_end, modulus) in [(4000.0, 5.76e6), (8000.0, 11.52e6)] {
        for seed in [11, 12, 13] {
            let text = format!(
                r#"type = "ring_shear"
profile = "quick"
seed = {seed}
[particles]
mean_diameter_m = 0.002
effective_modulus_pa = {modulus:e}
sliding_friction = 0.45
rotation_locked = true
shape = "capsule"
aspect_ratio = 3.0
spheres_per_capsule = 8
[contact]
type = "hertz_mindlin_jkr"
surface_energy_j_m2 = 0.03
[protocol]
sigma_end_pa = {sigma_end:.1}
"#
            );
            cases.push((format!("caps{:.0}kPa-s{seed}", sigma_end / 1000.0), text.parse().unwrap()));
        }
    }
    let runs = run_cases(cases);
    assert_eq!(runs.len(), 6);
    for (name, r) in &runs {
        for k in ["phi_inc_deg", "cohesion_pa", "phi_crit_deg"] {
            assert!(r.response(k).is_some_and(f64::is_finite), "{name}: {k} = {:?}", r.response(k));
        }
        let overlap = r.response("max_overlap_fraction").unwrap();
        eprintln!("{name}: largest overlap {overlap:.3} of the smaller radius");
        assert!(overlap < 0.45, "{name}: overlap {overlap} close to the rig's 0.5 check");
    }
    check_servo(&runs);
}

/// The densest force chains the rig accepts: spheres of the widest PSD of Table 5.4 (0.13),
/// mu 0.5 and gamma 0.5 J/m^2 at 4 kPa (sigma_end / E' = 6.94e-4), seed 2, the pre-shear to
/// steady state. Its smallest spheres hold steady overlaps near 0.3 of their radius, which the
/// engine's default check (0.3) took for a blow-up; the rig's check (0.5) lets the case run,
/// and the largest overlap it reports stays clear of that limit.
#[test]
#[ignore = "validation tier: one ring shear case at 4 kPa, about 40 s"]
fn the_stiffest_force_chains_of_the_design_run_to_the_end() {
    let cfg: toml::Table = r#"type = "ring_shear"
profile = "quick"
seed = 2
[particles]
effective_modulus_pa = 5.76e6
mean_diameter_m = 2e-3
psd_relative_std = 0.13
sliding_friction = 0.5
rotation_locked = true
[contact]
type = "hertz_mindlin_jkr"
surface_energy_j_m2 = 0.499968
[protocol]
sigma_end_pa = 3999.744
preshear_max_travel_d = 12.0
"#
    .parse()
    .unwrap();
    let runs = run_cases(vec![("chains".into(), cfg)]);
    let r = &runs["chains"];
    let overlap = r.response("max_overlap_fraction").unwrap();
    eprintln!("largest overlap at the pre-shear samples: {overlap:.3} of the smaller radius");
    assert!(overlap > 0.2 && overlap < 0.45, "steady overlaps near 0.3 expected, clear of the 0.5 limit: {overlap}");
    for k in ["phi_inc_deg", "cohesion_pa", "phi_crit_deg"] {
        assert!(r.response(k).is_some_and(f64::is_finite), "{k}");
    }
}

/// The rig's looser overlap check still stops a run whose time step is past the stability
/// limit (the Rayleigh time itself, dt_fraction = 1): the overlaps run through the limit within
/// the first check intervals.
#[test]
fn a_time_step_past_the_stability_limit_still_stops_the_run() {
    demcal_plugins::link();
    let registry = demcal::builtin_registry().unwrap();
    let cfg: toml::Table =
        "type = \"ring_shear\"\nprofile = \"quick\"\n[particles]\nsliding_friction = 0.5\n[protocol]\nsigma_end_pa = 4000.0\ndt_fraction = 1.0\n"
            .parse()
            .unwrap();
    let e = registry.build_rig(&cfg).unwrap().run(&RigContext::new(&registry)).err().expect("the unstable run must stop").to_string();
    assert!(e.contains("blew up") && e.contains("limit 0.5") && e.contains("time step is too large"), "{e}");
}
