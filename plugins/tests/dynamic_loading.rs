//! A contact law loaded at run time: the test builds the `demcal-dmt-dynamic` cdylib with cargo,
//! loads it, lists it, runs a two-particle pull-off and a bed with it and with the built-in `dmt`
//! and compares bit for bit; mismatched and foreign libraries are refused.

mod common;
use common::*;
use demcal_core::checkpoint;
use demcal_core::dynamic::abi;
use demcal_core::dynamic::{load_library, LoadedPlugin};
use demcal_core::math::Vec3;
use demcal_core::registry::{Origin, PluginKind, Registry};
use demcal_core::scene::SceneBuilder;
use demcal_core::simulation::Simulation;
use demcal_core::CoreError;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Mutex, OnceLock};

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// The target dir this test executable was built in (`<target>/release/deps/dynamic_loading-*`),
/// whether that is `./target` or `CARGO_TARGET_DIR`; building the plugin there reuses what
/// `cargo test --workspace` already built.
fn target_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().and_then(Path::parent).and_then(Path::parent).expect("test executable in <target>/<profile>/deps").to_path_buf()
}

/// Builds the plugin with `cargo build --release -p demcal-dmt-dynamic` (with `features` in
/// place of the default ones) in this test's target dir, so that demcal's crates, compiled into
/// the library, are those already built there, and copies the library to a folder of its own
/// (`name`): the builds share one output path, so they run one at a time. Returns the copy.
fn build_plugin(features: &[&str], name: &str) -> PathBuf {
    static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());
    let _building = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let target = target_dir();
    let mut cmd = Command::new(env!("CARGO"));
    cmd.current_dir(workspace_root()).args(["build", "--release", "-p", "demcal-dmt-dynamic"]).env("CARGO_TARGET_DIR", &target);
    if !features.is_empty() {
        // The broken builds test refusals only: without the pair law.
        cmd.args(["--no-default-features", "--features", &features.join(",")]);
    }
    let out = cmd.output().expect("running cargo");
    assert!(out.status.success(), "building the plugin failed:\n{}", String::from_utf8_lossy(&out.stderr));
    let file = format!("{}demcal_dmt_dynamic{}", std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX);
    let built = target.join("release").join(&file);
    assert!(built.exists(), "{} was not built", built.display());
    let dir = target.join("dynamic-plugin-tests").join(name);
    std::fs::create_dir_all(&dir).unwrap();
    let (lib, partial) = (dir.join(&file), dir.join(format!("{file}.partial")));
    std::fs::copy(&built, &partial).unwrap();
    std::fs::rename(&partial, &lib).unwrap();
    lib
}

/// The plugin as the workspace builds it.
fn plugin() -> &'static Path {
    static LIB: OnceLock<PathBuf> = OnceLock::new();
    LIB.get_or_init(|| build_plugin(&[], "default"))
}

/// A deliberately broken build.
fn broken_plugin(feature: &str) -> PathBuf {
    build_plugin(&[feature], feature)
}

fn loaded_registry() -> (Registry, LoadedPlugin) {
    let mut reg = registry();
    let loaded = load_library(&mut reg, plugin()).expect("loading the DMT plugin");
    (reg, loaded)
}

/// Two spheres (R = 0.1 mm, R* = 5e-5 m) bonded at the overlap where Hertz balances the DMT
/// pull-off, pulled apart at 2 x 0.2 m/s (kinetic energy 7x the bond's F_po delta_0), with Tsuji
/// damping and Mindlin friction (a small sideways velocity loads the tangential spring).
fn pull_off(reg: &Registry, normal: &str) -> Simulation {
    let spec = contact(reg, &format!("type = \"hertz_mindlin\"\nnormal = {{ type = \"{normal}\", surface_energy_j_m2 = 0.05, cutoff_gap_m = 2e-8 }}"));
    let e = 5e6;
    let mut sim =
        SceneBuilder::new(open_box(0.01)).material(material("m", e, 0.5, 0.3)).contact(spec).settings(settings(2e-8, 1e-5, Vec3::zeros())).build(reg).unwrap();
    let (r, r_star, gamma) = (1e-4, 5e-5, 0.05);
    let f_po = 4.0 * std::f64::consts::PI * gamma * r_star;
    let delta0 = (3.0 * f_po / (4.0 * e * r_star.sqrt())).powf(2.0 / 3.0);
    sphere(&mut sim, Vec3::new(-(r - 0.5 * delta0), 0.0, 0.0), Vec3::new(-0.2, 0.0, 0.004), r, false);
    sphere(&mut sim, Vec3::new(r - 0.5 * delta0, 0.0, 0.0), Vec3::new(0.2, 0.0, 0.0), r, false);
    sim
}

fn bits(sim: &Simulation) -> Vec<u64> {
    let p = sim.particles();
    let mut out: Vec<u64> = Vec::new();
    for i in 0..p.len() {
        for v in [p.position[i], p.velocity[i], p.angular_velocity[i], p.force[i], p.torque[i]] {
            out.extend(v.iter().map(|x| x.to_bits()));
        }
    }
    out.push(sim.elastic_energy().to_bits());
    out
}

#[test]
fn loaded_dmt_is_listed_chosen_and_bit_identical_to_the_builtin() {
    let (reg, loaded) = loaded_registry();
    println!("loaded {:?}", loaded);
    assert_eq!((loaded.name.as_str(), loaded.laws.len()), ("demcal-dmt-dynamic", 1));
    // Its pair law is listed and chosen for exactly its parts, as a built-in fused kernel is.
    assert_eq!(loaded.pair_laws.iter().map(|l| l.label()).collect::<Vec<_>>(), ["dmt_dynamic+tsuji+mindlin"]);
    assert_eq!(reg.pair_laws().map(|l| l.origin().to_path_buf()).collect::<Vec<_>>(), [plugin().to_path_buf()]);
    // Listed like a built-in, with its origin and the same parameters as the built-in `dmt`.
    assert!(reg.names(PluginKind::Normal).contains(&"dmt_dynamic".to_string()), "listed: {:?}", reg.names(PluginKind::Normal));
    let entry = reg.get(PluginKind::Normal, "dmt_dynamic").unwrap();
    assert_eq!(entry.info.origin, Origin::Library(plugin().to_path_buf()));
    let builtin = reg.get(PluginKind::Normal, "dmt").unwrap();
    assert_eq!(entry.info.params, builtin.info.params, "the same declared parameters");
    // Its parameters are validated like a built-in's.
    let bad = reg.resolve_contact(&"type = \"hertz_mindlin\"\nnormal = { type = \"dmt_dynamic\", surface_energy_j_m2 = -1.0 }".parse().unwrap());
    assert!(bad.unwrap_err().to_string().contains("surface_energy_j_m2"));

    // The pull-off, step by step, bit for bit: the built-in fused kernel against the library's
    // pair law (its outputs and its elastic energy too).
    let mut a = pull_off(&reg, "dmt");
    let mut b = pull_off(&reg, "dmt_dynamic");
    assert!(a.model(0, 0).is_fused() && b.model(0, 0).is_fused());
    assert_eq!(b.model(0, 0).spec().label(), "dmt_dynamic+tsuji+mindlin");
    let (mut separated_at, mut min_force) = (None, 0.0f64);
    for step in 0..1500 {
        a.step().unwrap();
        b.step().unwrap();
        assert_eq!(bits(&a), bits(&b), "built-in and loaded DMT differ at step {step}");
        let oa = a.pair_output(0);
        let ob = b.pair_output(0);
        assert_eq!(oa.map(|o| o.normal_force.to_bits()), ob.map(|o| o.normal_force.to_bits()));
        if let Some(o) = oa {
            min_force = min_force.min(o.normal_force);
        } else if separated_at.is_none() && step > 0 {
            separated_at = Some(step);
        }
    }
    let f_po = 4.0 * std::f64::consts::PI * 0.05 * 5e-5;
    println!("pull-off: separated at step {separated_at:?}, largest tension {:.4e} N (4 pi gamma R* = {f_po:.4e} N)", -min_force);
    assert!(separated_at.is_some(), "the spheres should separate");
    // The elastic part of the tension is bounded by F_po; Tsuji damping adds to it while they part.
    assert!(-min_force > 0.9 * f_po, "the bond should have pulled: {min_force}");

    // Checkpointed by name: restoring needs the library loaded; with it, the run continues bitwise.
    let state = checkpoint::from_bytes(&checkpoint::to_bytes(&b.state).unwrap()).unwrap();
    let err = Simulation::from_state(state.clone(), &registry()).err().expect("must need the library").to_string();
    println!("restore without the library: {err}");
    assert!(err.contains("dmt_dynamic") && err.contains("--plugin"), "{err}");
    let mut restored = Simulation::from_state(state, &reg).unwrap();
    a.run_steps(500).unwrap();
    restored.run_steps(500).unwrap();
    assert_eq!(bits(&a), bits(&restored), "restored run continues bit for bit");
}

/// A falling, sliding bed of 150 cohesive spheres on a floor.
fn dmt_bed(reg: &Registry, normal: &str) -> Simulation {
    falling_bed(reg, &format!("type = \"hertz_mindlin\"\nnormal = {{ type = \"{normal}\", surface_energy_j_m2 = 0.05, cutoff_gap_m = 2e-5 }}"), 150)
}

#[test]
fn a_bed_through_the_batched_interfaces_is_bit_identical_to_the_builtin() {
    // The built-in `dmt` runs its fused kernel; the library's pair law runs each run of listed
    // pairs in one C call (particles against the floor one contact per call), on 1 and on 2
    // threads; the library's normal law composed with the built-in parts runs in the staged
    // pair loop, a run of contacts per C call.
    let (reg, _) = loaded_registry();
    let mut parts_reg = reg.clone();
    parts_reg.set_fused_kernels(false);
    let mut a = dmt_bed(&reg, "dmt");
    let mut b = dmt_bed(&reg, "dmt_dynamic");
    let mut c = dmt_bed(&parts_reg, "dmt_dynamic");
    let mut d = dmt_bed(&reg, "dmt_dynamic");
    d.set_threads(2).unwrap();
    assert!(a.model(0, 0).is_fused() && b.model(0, 0).is_fused() && !c.model(0, 0).is_fused());
    let mut most_contacts = 0;
    for step in 0..8000 {
        for sim in [&mut a, &mut b, &mut c, &mut d] {
            sim.step().unwrap();
        }
        if step % 100 == 99 {
            assert_eq!(bits(&a), bits(&b), "built-in and the library's pair law differ by step {step}");
            assert_eq!(bits(&a), bits(&c), "built-in and the library's normal law differ by step {step}");
            assert_eq!(bits(&a), bits(&d), "the pair law on 2 threads differs by step {step}");
        }
        most_contacts = most_contacts.max(b.state.pair_active.iter().filter(|x| **x).count());
    }
    // Many contacts per run of listed pairs, so a call carries many.
    println!("at most {most_contacts} contacts");
    assert!(most_contacts > 150, "the bed should settle into many contacts: {most_contacts}");
}

#[test]
fn the_batched_interface_and_a_panic_inside_the_library() {
    let (reg, loaded) = loaded_registry();
    let spec = reg.resolve_contact(&"type = \"hertz_mindlin\"\nnormal = { type = \"dmt_dynamic\", surface_energy_j_m2 = 0.05 }".parse().unwrap()).unwrap();
    let law = loaded.laws[0].instance(&spec.normal.params);
    let input = |overlap: f64, r_star: f64| abi::NormalInput { overlap, r_star, m_star: 1e-9, v_n: 0.0, e_star: 5e6, g_star: 2e6, dt: 1e-8 };
    let inputs = [input(1e-7, 5e-5), input(0.0, 5e-5), input(-2e-9, 5e-5)];
    let mut outputs = [abi::NormalOutput::default(); 3];
    law.compute_batch(&inputs, &mut outputs).unwrap();
    for (i, o) in inputs.iter().zip(&outputs) {
        let s = demcal_plugins::dmt::compute(i.overlap, i.r_star, i.e_star, 0.05, 1e-9);
        assert_eq!((o.force.to_bits(), o.in_contact != 0), (s.force.to_bits(), s.in_contact));
    }
    // The plugin asserts r_star > 0: the panic is caught inside the library and reported.
    let err = law.compute_batch(&[input(1e-7, -1.0)], &mut outputs[..1]).unwrap_err();
    println!("panic reported as: {err}");
    assert!(matches!(&err, CoreError::Plugin { path, .. } if path == plugin()), "{err:?}");
    assert!(err.to_string().contains("panicked") && err.to_string().contains("r_star"), "{err}");
    // And the library still works afterwards.
    law.compute_batch(&inputs, &mut outputs).unwrap();
}

fn refused(path: &Path, reg: &mut Registry) -> String {
    let before = reg.names(PluginKind::Normal);
    let err = load_library(reg, path).expect_err("must be refused");
    assert!(matches!(&err, CoreError::Plugin { path: p, .. } if p == path), "a plugin error naming the path: {err:?}");
    assert_eq!(reg.names(PluginKind::Normal), before, "nothing of a refused library is registered");
    err.to_string()
}

#[test]
fn mismatched_foreign_and_duplicate_libraries_are_refused() {
    let mut reg = registry();
    let wrong = broken_plugin("wrong-abi-version");
    let e = refused(&wrong, &mut reg);
    println!("wrong version: {e}");
    assert!(
        e.contains(&format!("interface version {}", abi::INTERFACE_VERSION + 1))
            && e.contains(&format!("speaks version {}", abi::INTERFACE_VERSION))
            && e.contains("rebuild"),
        "{e}"
    );

    let e = refused(&broken_plugin("wrong-layout"), &mut reg);
    println!("wrong layout: {e}");
    assert!(e.contains("different struct sizes") && e.contains("rebuild"), "{e}");

    let e = refused(&broken_plugin("no-entry-point"), &mut reg);
    println!("no entry point: {e}");
    assert!(e.contains("no entry point `demcal_plugin_declare`"), "{e}");

    let e = refused(&workspace_root().join("no/such/libplugin.so"), &mut reg);
    assert!(e.contains("no such file"), "{e}");

    // A foreign shared library (the C math library): not a demcal plugin.
    let foreign = [
        "/lib/x86_64-linux-gnu/libm.so.6",
        "/usr/lib/x86_64-linux-gnu/libm.so.6",
        "/lib64/libm.so.6",
        "/usr/lib64/libm.so.6",
        "/lib/aarch64-linux-gnu/libm.so.6",
        "/usr/lib/libm.dylib",
    ]
    .iter()
    .map(PathBuf::from)
    .find(|p| p.exists());
    match foreign {
        Some(p) => {
            let e = refused(&p, &mut reg);
            println!("foreign: {e}");
            assert!(e.contains("not a demcal plugin"), "{e}");
        }
        None => println!("no system libm found; foreign-library case skipped"),
    }
    // A file that is not a shared library at all.
    let e = refused(&workspace_root().join("Cargo.toml"), &mut reg);
    assert!(e.contains("cannot be loaded as a shared library"), "{e}");

    // Loading the good library twice: the second is refused by name.
    load_library(&mut reg, plugin()).unwrap();
    let e = refused(plugin(), &mut reg);
    println!("duplicate: {e}");
    assert!(e.contains("`dmt_dynamic` is already loaded from"), "{e}");
}
