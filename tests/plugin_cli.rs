//! A law loaded at run time is listed and chosen by the CLI like a compiled-in one, from
//! `--plugin PATH` or a config's `plugins = [...]`.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn plugin() -> PathBuf {
    common::dmt_plugin()
}

#[test]
fn plugin_flag_lists_the_loaded_law_and_a_config_chooses_it() {
    let lib = plugin();
    let out = Command::new(env!("CARGO_BIN_EXE_demcal")).arg("--plugin").arg(&lib).args(["plugins", "list"]).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("dmt_dynamic") && text.contains("loaded from") && text.contains("surface_energy_j_m2"), "{text}");
    // Its pair law is listed with the built-in fused kernels.
    assert!(text.contains("dmt+tsuji+mindlin\n") && text.contains("dmt_dynamic+tsuji+mindlin [loaded from"), "{text}");

    // A scene naming the loaded law through `plugins = [...]`.
    let example = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/settle.toml")).unwrap();
    let scene = format!("plugins = [{:?}]\n", lib.display().to_string())
        + &example
            .replace("type = \"hertz_mindlin\"", "type = \"hertz_mindlin\"\nnormal = { type = \"dmt_dynamic\", surface_energy_j_m2 = 0.01 }")
            .replace("duration_s = 0.15", "duration_s = 0.01")
            .replace("count = 600", "count = 100")
            .replace("vtk = true", "vtk = false");
    let dir = std::env::temp_dir().join(format!("demcal-plugin-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("scene.toml"), scene).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_demcal")).arg("run").arg(dir.join("scene.toml")).arg("--output").arg(dir.join("out")).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("dmt_dynamic+tsuji+mindlin (fused kernel)"), "{err}");
    // Without the library the name is unknown, and the error lists what is registered.
    let out = Command::new(env!("CARGO_BIN_EXE_demcal")).args(["plugins", "list"]).output().unwrap();
    assert!(!String::from_utf8_lossy(&out.stdout).contains("dmt_dynamic"));
}

/// docs/contact-laws.md and docs/rig-reference.md are what `plugins list --format markdown`
/// prints from the registry; a stale copy fails with the command that regenerates it.
#[test]
fn committed_references_match_the_registry() {
    for (kind, doc) in [("laws", "docs/contact-laws.md"), ("rigs", "docs/rig-reference.md")] {
        let out = Command::new(env!("CARGO_BIN_EXE_demcal")).args(["plugins", "list", "--format", "markdown", "--kind", kind]).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let printed = String::from_utf8(out.stdout).unwrap();
        let committed = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(doc)).unwrap_or_default();
        assert!(
            printed == committed,
            "{doc} is stale (or missing); regenerate it with\n    cargo run --release -- plugins list --format markdown --kind {kind} > {doc}"
        );
    }
    let text = String::from_utf8(Command::new(env!("CARGO_BIN_EXE_demcal")).args(["plugins", "list"]).output().unwrap().stdout).unwrap();
    assert!(text.contains("particles.mean_diameter_m") && text.contains("geometry.cylinder_diameter_m") && text.contains("unset: profile: quick 12"), "{text}");
}
