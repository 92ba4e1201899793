//! A cohesion law written outside the workspace, as docs/writing-a-cohesion-plugin.md tells a
//! user to: the test copies `templates/cohesion-plugin` to a temporary folder outside the
//! repository, points its `demcal-plugin-abi` path dependency at this checkout's `plugin-abi`,
//! builds it with cargo (offline: the crate's only dependency is that path), loads it, finds it
//! listed, and runs two-particle pull-offs with it, checking the force it applies.

mod common;
use common::*;
use demcal_core::dynamic::load_library;
use demcal_core::math::Vec3;
use demcal_core::registry::{Origin, PluginKind, Registry};
use demcal_core::scene::SceneBuilder;
use demcal_core::simulation::Simulation;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// `<target>` of this test executable (`<target>/release/deps/external_plugin-*`).
fn target_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().and_then(Path::parent).and_then(Path::parent).expect("test executable in <target>/<profile>/deps").to_path_buf()
}

/// The guide's steps 1 to 3: copy the template, point it at the C interface crate, build it.
fn build_external_plugin() -> PathBuf {
    let template = workspace_root().join("templates").join("cohesion-plugin");
    let crate_dir = std::env::temp_dir().join(format!("demcal-external-plugin-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&crate_dir);
    std::fs::create_dir_all(crate_dir.join("src")).unwrap();
    assert!(!crate_dir.starts_with(workspace_root()), "the crate must live outside the workspace");
    let manifest = std::fs::read_to_string(template.join("Cargo.toml")).unwrap();
    let dep = "demcal-plugin-abi = { path = \"../../plugin-abi\" }";
    assert!(manifest.contains(dep), "the template depends on the C interface crate by path");
    assert!(manifest.lines().any(|l| l.trim() == "[workspace]"), "the template is a workspace of its own");
    let abi = workspace_root().join("plugin-abi");
    let manifest = manifest.replace(dep, &format!("demcal-plugin-abi = {{ path = {:?} }}", abi.to_str().unwrap()));
    std::fs::write(crate_dir.join("Cargo.toml"), manifest).unwrap();
    for entry in std::fs::read_dir(template.join("src")).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), crate_dir.join("src").join(entry.file_name())).unwrap();
    }
    let target = target_dir().join("external-plugin-test");
    let out = Command::new(env!("CARGO"))
        .current_dir(&crate_dir)
        .args(["build", "--release", "--offline"])
        .env("CARGO_TARGET_DIR", &target)
        .output()
        .expect("running cargo");
    assert!(out.status.success(), "building the external plugin failed:\n{}", String::from_utf8_lossy(&out.stderr));
    let lib = target.join("release").join(format!("{}square_well_cohesion{}", std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX));
    assert!(lib.exists(), "{} was not built", lib.display());
    let _ = std::fs::remove_dir_all(&crate_dir);
    lib
}

fn plugin() -> &'static Path {
    static LIB: OnceLock<PathBuf> = OnceLock::new();
    LIB.get_or_init(build_external_plugin)
}

const E: f64 = 5e6;
const R: f64 = 1e-4;
const F_W: f64 = 1e-6;
const W: f64 = 1e-8;

/// Two spheres at the overlap where Hertz balances the well, moving apart at `v_rel`.
fn pull_off(reg: &Registry, v_rel: f64) -> (Simulation, f64) {
    let spec = contact(
        reg,
        &format!("normal = {{ type = \"square_well\", well_force_n = {F_W:e}, well_width_m = {W:e} }}\ndamping = \"none\"\ntangential = \"none\""),
    );
    let mut sim =
        SceneBuilder::new(open_box(0.01)).material(material("m", E, 0.5, 0.3)).contact(spec).settings(settings(1e-8, 1e-5, Vec3::zeros())).build(reg).unwrap();
    let r_star = 0.5 * R;
    let delta0 = (3.0 * F_W / (4.0 * E * r_star.sqrt())).powf(2.0 / 3.0);
    sphere(&mut sim, Vec3::new(-(R - 0.5 * delta0), 0.0, 0.0), Vec3::new(-0.5 * v_rel, 0.0, 0.0), R, true);
    sphere(&mut sim, Vec3::new(R - 0.5 * delta0, 0.0, 0.0), Vec3::new(0.5 * v_rel, 0.0, 0.0), R, true);
    (sim, delta0)
}

#[test]
fn a_cohesion_law_built_outside_the_workspace_is_loaded_and_pulls() {
    let t0 = std::time::Instant::now();
    let lib = plugin();
    println!("built {} in {:.1} s", lib.display(), t0.elapsed().as_secs_f64());
    let mut reg = registry();
    let loaded = load_library(&mut reg, lib).expect("loading the external plugin");
    println!("loaded {loaded:?}");
    assert_eq!((loaded.name.as_str(), loaded.version.as_str()), ("square-well-cohesion", "0.1.0"));
    assert!(reg.names(PluginKind::Normal).contains(&"square_well".to_string()), "listed: {:?}", reg.names(PluginKind::Normal));
    let entry = reg.get(PluginKind::Normal, "square_well").unwrap();
    assert_eq!(entry.info.origin, Origin::Library(lib.to_path_buf()));
    let names: Vec<&str> = entry.info.params.iter().map(|p| p.name.as_ref()).collect();
    assert_eq!(names, ["well_force_n", "well_width_m"]);
    let missing = reg.resolve_contact(&"type = \"hertz_mindlin\"\nnormal = \"square_well\"".parse().unwrap());
    assert!(missing.unwrap_err().to_string().contains("well_force_n"), "a required parameter is enforced");

    // Well energy from the rest overlap delta0 to the edge of the well: F_w (delta0 + w) minus
    // the Hertz energy stored at delta0.
    let r_star = 0.5 * R;
    let (_, delta0) = pull_off(&reg, 0.0);
    let well = F_W * (delta0 + W) - 8.0 / 15.0 * E * r_star.sqrt() * delta0.powf(2.5);
    let m = 1000.0 * 4.0 / 3.0 * std::f64::consts::PI * R.powi(3);
    let m_star = 0.5 * m;

    // Enough kinetic energy (3x the well): the pair separates, and leaves with what is left.
    let v_rel = (2.0 * 3.0 * well / m_star).sqrt();
    let (mut sim, _) = pull_off(&reg, v_rel);
    let (mut in_well, mut hertz_worst, mut separated) = (0usize, 0.0f64, None);
    for step in 0..20_000 {
        sim.step().unwrap();
        let p = sim.particles();
        let overlap = 2.0 * R - (p.position[1] - p.position[0]).norm();
        match sim.pair_output(0) {
            Some(o) if overlap <= 0.0 => {
                // Inside the well the law applies exactly -F_w (no dashpot, no friction).
                assert_eq!(o.normal_force, -F_W, "the well's force at gap {:e}", -overlap);
                in_well += 1;
            }
            Some(o) => {
                let expected = 4.0 / 3.0 * E * r_star.sqrt() * overlap.powf(1.5) - F_W;
                hertz_worst = hertz_worst.max((o.normal_force - expected).abs());
            }
            None => {
                separated = Some(step);
                assert!(overlap < -W, "contact ends at the gap w");
                break;
            }
        }
    }
    let v_after = sim.particles().velocity[1].x - sim.particles().velocity[0].x;
    let expected = (v_rel * v_rel - 2.0 * well / m_star).sqrt();
    println!(
        "pull-off at v_rel = {v_rel:.4e} m/s (3x the well energy {well:.3e} J): separated at step {separated:?} after {in_well} steps inside the well; \
         leaves at {v_after:.5e} m/s (energy balance {expected:.5e}); Hertz part deviation {hertz_worst:.1e} N"
    );
    assert!(separated.is_some() && in_well > 10, "the pair separates after crossing the well");
    assert!(hertz_worst < 1e-12, "Hertz part: {hertz_worst}");
    assert!((v_after - expected).abs() < 1e-3 * expected, "the well took F_w (delta0 + w) minus the Hertz energy");

    // Too little kinetic energy (0.9 of the well): the pair reaches into the gap, and the bond holds.
    let (mut sim, _) = pull_off(&reg, (2.0 * 0.9 * well / m_star).sqrt());
    let mut widest: f64 = 0.0;
    for _ in 0..20_000 {
        sim.step().unwrap();
        let p = sim.particles();
        widest = widest.max((p.position[1] - p.position[0]).norm() - 2.0 * R);
        assert!(sim.pair_output(0).is_some(), "the bond must hold");
    }
    // It climbs out of the Hertz overlap (F_w delta0 minus the Hertz energy), then F_w per unit gap.
    let hertz_energy = 8.0 / 15.0 * E * r_star.sqrt() * delta0.powf(2.5);
    let predicted = (0.9 * well - (F_W * delta0 - hertz_energy)) / F_W;
    println!("0.9 of the well energy: the pair stays bound (widest gap {widest:.4e} m, energy balance {predicted:.4e} m, w = {W:e} m)");
    assert!(widest > 0.0 && widest < W && (widest - predicted).abs() < 0.01 * predicted, "{widest} vs {predicted}");
}
