//! Whole-step cost of one law dispatched several ways, from interleaved repeated samples: the
//! time ratio of each to the static dispatch, paired by round, as a median with its 95%
//! interval (and the mean with its own, and the quartiles):
//!
//! - `static`: every contact law called as its concrete type, no virtual call
//!   (`Simulation::run_steps_static`);
//! - `dyn`: the engine as it runs, the same law through `Arc<dyn ContactLaw>` (one virtual call
//!   per run of up to 512 pairs);
//! - `loaded`: the same law (DMT + Tsuji + Mindlin) as a pair law of the library
//!   `demcal-dmt-dynamic`, one call of its batched C interface per run of pairs (built on first
//!   use, or `DEMCAL_DMT_LIB=PATH`);
//! - `composed`: not a dispatch but a composition: the law's parts chosen by name, each through
//!   its trait object, in the staged pair loop (one virtual call per part and run of up to 64
//!   contacts); `loaded part` is the library's DMT normal law composed with the built-in parts.
//!
//! `cargo bench -p demcal-plugins --bench dispatch [-- ROUNDS STEPS N [hertz|dmt]]` (default 150 rounds of 100
//! steps, 4,000 spheres)

use demcal_core::contact::{Composed, NoRolling};
use demcal_core::domain::Domain;
use demcal_core::insertion::{insert_random, seeded_rng, InsertSpec, Region, SizeDistribution};
use demcal_core::material::Material;
use demcal_core::math::Vec3;
use demcal_core::registry::Registry;
use demcal_core::scene::SceneBuilder;
use demcal_core::simulation::{Settings, Simulation, State};
use demcal_core::walls::{WallBody, WallMotion, WallShape};
use demcal_plugins::{damping::Tsuji, dmt::Dmt, fused::HertzMindlinLanes, tangential::Mindlin};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[path = "support/paired.rs"]
mod paired;
use paired::{median_ci, sorted_ratios};

fn settled_bed(reg: &Registry, contact: &str, n: usize) -> State {
    let l = (n as f64 / 25.0).sqrt().ceil() * 2.5e-3;
    let domain = Domain::new(Vec3::zeros(), Vec3::new(l, l, 0.08), [true, true, false]);
    let m = Material::from_pair_modulus("m", 1000.0, 1e7, 0.3, 0.9, 0.4, 0.1);
    let spec = reg.resolve_contact(&contact.parse().unwrap()).unwrap();
    let settings =
        Settings { dt: 8e-6, skin: 4e-4, gravity: Vec3::new(0.0, 0.0, -9.81), max_overlap_fraction: 0.3, check_every: 1000, threads: 1, sort_every: 0 };
    let mut sim = SceneBuilder::new(domain)
        .material(m)
        .contact(spec)
        .settings(settings)
        .wall(WallBody::new("floor", WallMotion::Fixed), vec![(WallShape::infinite_plane(Vec3::z()), Vec3::zeros(), "m")])
        .build(reg)
        .unwrap();
    let insert = InsertSpec {
        region: Region::Box { lo: [0.0, 0.0, 0.0], hi: [l, l, 0.075] },
        sizes: SizeDistribution::Normal { mean: 2e-3, std: 2e-4, truncate_sigmas: 2.0 },
        material: 0,
        rotation_locked: false,
        velocity: Vec3::zeros(),
    };
    insert_random(&mut sim, &insert, n, &mut seeded_rng(1), 1000).unwrap();
    sim.run_steps(15_000).unwrap();
    sim.snapshot()
}

/// A way of stepping a simulation.
type Stepper = fn(&mut Simulation, u64) -> demcal_core::Result<()>;

fn dynamic(sim: &mut Simulation, steps: u64) -> demcal_core::Result<()> {
    sim.run_steps(steps)
}

/// Seconds per sample of `steps` steps of each variant, `rounds` samples each. Every variant
/// keeps its own simulation from `state` (warmed up by 50 steps), and the samples go round the
/// variants, the first of each round rotating, so that a slow spell of the machine falls on all
/// of them. Static and dynamic dispatch of one law give the same bits, so their simulations do
/// exactly the same work.
fn sample(variants: &[(&State, &Registry, Stepper)], rounds: usize, steps: u64) -> Vec<Vec<f64>> {
    let mut sims: Vec<Simulation> = variants
        .iter()
        .map(|(state, reg, run)| {
            let mut sim = Simulation::from_state((*state).clone(), reg).unwrap();
            run(&mut sim, 50).unwrap();
            sim
        })
        .collect();
    let mut samples = vec![Vec::with_capacity(rounds); variants.len()];
    for round in 0..rounds {
        for k in 0..variants.len() {
            let v = (round + k) % variants.len();
            let t = Instant::now();
            (variants[v].2)(&mut sims[v], steps).unwrap();
            samples[v].push(t.elapsed().as_secs_f64());
        }
    }
    samples
}

/// The per-round time ratios `a / b`, sorted.
/// Mean and 95% half-width (normal approximation) of values.
fn mean_ci(r: &[f64]) -> (f64, f64) {
    let n = r.len() as f64;
    let mean = r.iter().sum::<f64>() / n;
    let var = r.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (mean, 1.96 * (var / n).sqrt())
}

fn dmt_library() -> Option<PathBuf> {
    if let Ok(p) = std::env::var("DEMCAL_DMT_LIB") {
        return Some(PathBuf::from(p));
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let exe = std::env::current_exe().ok()?;
    let target = exe.parent()?.parent()?.parent()?.to_path_buf();
    let status = std::process::Command::new(env!("CARGO"))
        .current_dir(root)
        .args(["build", "--release", "-p", "demcal-dmt-dynamic"])
        .env("CARGO_TARGET_DIR", &target)
        .status()
        .ok()?;
    let lib = target.join("release").join(format!("{}demcal_dmt_dynamic{}", std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX));
    (status.success() && lib.exists()).then_some(lib)
}

fn report(title: &str, names: &[&str], samples: &[Vec<f64>], n: usize, steps: u64) {
    println!("{title}");
    println!("  {:<12} {:>9}   time ratio to {}: median [95% interval]   mean +- 95%   quartiles", "", "M p-st/s", names[0]);
    for (k, name) in names.iter().enumerate() {
        let mut t = samples[k].clone();
        t.sort_by(f64::total_cmp);
        let r = sorted_ratios(&samples[k], &samples[0]);
        let (median, lo, hi) = median_ci(&r);
        let (mean, half) = mean_ci(&r);
        let speed = n as f64 * steps as f64 / median_ci(&t).0 / 1e6;
        let q = |f: f64| r[((r.len() - 1) as f64 * f).round() as usize];
        println!("  {name:<12} {speed:>9.3}   {median:.4} [{lo:.4}, {hi:.4}]   {mean:.4} +- {half:.4}   {:.3} {:.3} {:.3}", q(0.25), q(0.5), q(0.75));
    }
}

type FusedDmt = Composed<Dmt, Tsuji, Mindlin, NoRolling>;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    let rounds: usize = args.first().and_then(|s| s.parse().ok()).unwrap_or(150);
    let steps: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(100);
    let n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(4000);
    demcal_plugins::link();
    let fused = Registry::from_inventory().unwrap();
    let mut composed = fused.clone();
    composed.set_fused_kernels(false);

    let only = args.get(3).map(String::as_str);
    if only != Some("dmt") {
        hertz_mindlin(&fused, &composed, n, rounds, steps);
    }
    if only != Some("hertz") {
        dmt(&fused, &composed, n, rounds, steps);
    }
}

fn hertz_mindlin(fused: &Registry, composed: &Registry, n: usize, rounds: usize, steps: u64) {
    let base = settled_bed(fused, "type = \"hertz_mindlin\"", n);
    let variants: [(&State, &Registry, Stepper); 3] =
        [(&base, fused, |s, k| s.run_steps_static::<HertzMindlinLanes>(k)), (&base, fused, dynamic), (&base, composed, dynamic)];
    let samples = sample(&variants, rounds, steps);
    report(&format!("hertz_mindlin, {n} spheres, {rounds} interleaved rounds of {steps} steps"), &["static", "dyn", "composed"], &samples, n, steps);
}

fn dmt(fused: &Registry, composed: &Registry, n: usize, rounds: usize, steps: u64) {
    let dmt = "type = \"hertz_mindlin_dmt\"\nsurface_energy_j_m2 = 0.05";
    let dmt_state = settled_bed(fused, dmt, n);
    let mut variants: Vec<(&State, &Registry, Stepper)> =
        vec![(&dmt_state, fused, |s, k| s.run_steps_static::<FusedDmt>(k)), (&dmt_state, fused, dynamic), (&dmt_state, composed, dynamic)];
    let mut names = vec!["static", "dyn", "composed"];
    let mut loaded = fused.clone();
    let loaded_parts: Registry;
    let mut loaded_state = dmt_state.clone();
    match dmt_library() {
        Some(lib) => {
            demcal_core::dynamic::load_library(&mut loaded, &lib).expect("loading the DMT plugin");
            let mut parts = loaded.clone();
            parts.set_fused_kernels(false);
            loaded_parts = parts;
            // The same state with the loaded law named in place of the built-in one.
            for spec in &mut loaded_state.contact_specs {
                spec.normal.name = "dmt_dynamic".into();
            }
            variants.push((&loaded_state, &loaded, dynamic));
            variants.push((&loaded_state, &loaded_parts, dynamic));
            names.extend(["loaded", "loaded part"]);
        }
        None => eprintln!("the DMT plugin library could not be built; `loaded` skipped"),
    }
    let samples = sample(&variants, rounds, steps);
    report(&format!("hertz_mindlin_dmt, {n} spheres, {rounds} interleaved rounds of {steps} steps"), &names, &samples, n, steps);
}
