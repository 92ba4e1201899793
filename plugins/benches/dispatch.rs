//! Whole-step cost of one law dispatched several ways, from interleaved repeated samples with
//! 95% confidence intervals of the time ratios to the static dispatch (paired by round):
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
//! `cargo bench -p demcal-plugins --bench dispatch [-- ROUNDS STEPS N]`

use demcal_core::contact::{Composed, NoRolling};
use demcal_core::domain::Domain;
use demcal_core::insertion::{insert_random, seeded_rng, InsertSpec, Region, SizeDistribution};
use demcal_core::material::Material;
use demcal_core::math::Vec3;
use demcal_core::registry::Registry;
use demcal_core::scene::SceneBuilder;
use demcal_core::simulation::{Settings, Simulation, State};
use demcal_core::walls::{WallBody, WallMotion, WallShape};
use demcal_plugins::{damping::Tsuji, dmt::Dmt, lanes::HertzMindlinLanes, tangential::Mindlin};
use std::path::{Path, PathBuf};
use std::time::Instant;

fn settled_bed(reg: &Registry, contact: &str, n: usize) -> State {
    let l = (n as f64 / 25.0).sqrt().ceil() * 2.5e-3;
    let domain = Domain::new(Vec3::zeros(), Vec3::new(l, l, 0.08), [true, true, false]);
    let m = Material::from_pair_modulus("m", 1000.0, 1e7, 0.3, 0.9, 0.4, 0.1);
    let spec = reg.resolve_contact(&contact.parse().unwrap()).unwrap();
    let settings = Settings { dt: 8e-6, skin: 4e-4, gravity: Vec3::new(0.0, 0.0, -9.81), max_overlap_fraction: 0.3, check_every: 1000, threads: 1 };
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

/// Seconds for `steps` steps from `state`, stepped by `run` (after 10 steps of warm-up: the
/// first-step rebuild and warm caches).
fn time_steps(state: &State, reg: &Registry, steps: u64, run: fn(&mut Simulation, u64) -> demcal_core::Result<()>) -> f64 {
    let mut sim = Simulation::from_state(state.clone(), reg).unwrap();
    run(&mut sim, 10).unwrap();
    let t = Instant::now();
    run(&mut sim, steps).unwrap();
    t.elapsed().as_secs_f64()
}

fn dynamic(sim: &mut Simulation, steps: u64) -> demcal_core::Result<()> {
    sim.run_steps(steps)
}

/// Mean and 95% half-width (t with n-1 dof, n >= 2) of the per-round ratios.
fn ratio_ci(a: &[f64], b: &[f64]) -> (f64, f64) {
    let r: Vec<f64> = a.iter().zip(b).map(|(x, y)| x / y).collect();
    let n = r.len() as f64;
    let mean = r.iter().sum::<f64>() / n;
    let var = r.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    let t = [12.71, 4.30, 3.18, 2.78, 2.57, 2.45, 2.36, 2.31, 2.26, 2.23][((n as usize).saturating_sub(2)).min(9)];
    (mean, t * (var / n).sqrt())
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
    for (k, name) in names.iter().enumerate() {
        let mean = samples[k].iter().sum::<f64>() / samples[k].len() as f64;
        let (ratio, half) = ratio_ci(&samples[k], &samples[0]);
        println!("  {name:<12} {:>8.3} M particle-steps/s   time ratio to {} {ratio:.4} +- {half:.4} (95%)", n as f64 * steps as f64 / mean / 1e6, names[0]);
    }
}

type FusedDmt = Composed<Dmt, Tsuji, Mindlin, NoRolling>;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    let rounds: usize = args.first().and_then(|s| s.parse().ok()).unwrap_or(15);
    let steps: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(1000);
    let n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(4000);
    demcal_plugins::link();
    let fused = Registry::from_inventory().unwrap();
    let mut composed = fused.clone();
    composed.set_fused_kernels(false);

    let base = settled_bed(&fused, "type = \"hertz_mindlin\"", n);
    let mut samples = vec![Vec::new(), Vec::new(), Vec::new()];
    for _ in 0..rounds {
        samples[0].push(time_steps(&base, &fused, steps, |s, k| s.run_steps_static::<HertzMindlinLanes>(k)));
        samples[1].push(time_steps(&base, &fused, steps, dynamic));
        samples[2].push(time_steps(&base, &composed, steps, dynamic));
    }
    report(&format!("hertz_mindlin, {n} spheres, {steps} steps x {rounds} interleaved rounds"), &["static", "dyn", "composed"], &samples, n, steps);

    let dmt = "type = \"hertz_mindlin_dmt\"\nsurface_energy_j_m2 = 0.05";
    let dmt_state = settled_bed(&fused, dmt, n);
    let mut loaded = fused.clone();
    let mut loaded_parts = loaded.clone();
    let lib = dmt_library();
    let mut loaded_state = None;
    if let Some(lib) = &lib {
        demcal_core::dynamic::load_library(&mut loaded, lib).expect("loading the DMT plugin");
        loaded_parts = loaded.clone();
        loaded_parts.set_fused_kernels(false);
        // The same state with the loaded law named in place of the built-in one.
        let mut s = dmt_state.clone();
        for spec in &mut s.contact_specs {
            spec.normal.name = "dmt_dynamic".into();
        }
        loaded_state = Some(s);
    }
    let mut samples = vec![Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new()];
    for _ in 0..rounds {
        samples[0].push(time_steps(&dmt_state, &fused, steps, |s, k| s.run_steps_static::<FusedDmt>(k)));
        samples[1].push(time_steps(&dmt_state, &fused, steps, dynamic));
        samples[2].push(time_steps(&dmt_state, &composed, steps, dynamic));
        if let Some(s) = &loaded_state {
            samples[3].push(time_steps(s, &loaded, steps, dynamic));
            samples[4].push(time_steps(s, &loaded_parts, steps, dynamic));
        }
    }
    let mut names = vec!["static", "dyn", "composed", "loaded", "loaded part"];
    if loaded_state.is_none() {
        samples.truncate(3);
        names.truncate(3);
        eprintln!("the DMT plugin library could not be built; `loaded` skipped");
    }
    report(&format!("hertz_mindlin_dmt, {n} spheres, {steps} steps x {rounds} interleaved rounds"), &names, &samples, n, steps);
}
