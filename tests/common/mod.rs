//! What several integration tests share.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_demcal");

/// A campaign config of Table 5.4's design (36 cases) on the synthetic rig, written to
/// `dir/campaign.toml`; `rig_extra` adds lines to its `[rig]` table.
#[allow(dead_code)] // each test crate uses what it needs
pub fn synthetic_campaign(dir: &Path, rig_extra: &str) -> PathBuf {
    let text = format!(
        r#"schema = "demcal-campaign/1"
name = "test"
responses = ["phi_inc_deg", "phi_crit_deg", "cohesion_star"]
case_index_key = "case_index"

[design]
kind = "full_factorial"
[[design.factor]]
name = "psd"
levels = [0.07, 0.13]
[[design.factor]]
name = "sigma_star"
levels = [0.70e-4, 3.47e-4, 6.94e-4]
[[design.factor]]
name = "gamma_star"
levels = [8.68e-7, 4.34e-6, 4.34e-5]
[[design.factor]]
name = "mu"
levels = [0.3, 0.5]

[rig]
type = "synthetic"
effective_modulus_pa = 5.76e6
mean_diameter_m = 2e-3
{rig_extra}

[references]
E_pair = "effective_modulus_pa"
d = "mean_diameter_m"

[[space]]
factor = "psd"
path = "psd_relative_std"
[[space]]
factor = "sigma_star"
path = "sigma_end_pa"
multiply = ["E_pair"]
[[space]]
factor = "gamma_star"
path = "surface_energy_j_m2"
multiply = ["E_pair", "d"]
bounds = [1e-8, 1e-3]
log = true
[[space]]
factor = "mu"
path = "sliding_friction"
bounds = [0.0, 1.5]
"#
    );
    let p = dir.join("campaign.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// Runs `demcal ARGS`: (success, stdout, stderr).
#[allow(dead_code)]
pub fn demcal(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(BIN).args(args).output().expect("run demcal");
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
}

/// The case indices that have a result file in a campaign's `cases/`.
#[allow(dead_code)]
pub fn result_files(cases: &Path) -> BTreeSet<usize> {
    std::fs::read_dir(cases)
        .map(|rd| {
            rd.flatten()
                .filter_map(|e| {
                    let n = e.file_name().to_string_lossy().into_owned();
                    n.strip_prefix("case-").and_then(|r| r.strip_suffix(".json")).and_then(|i| i.parse().ok())
                })
                .collect()
        })
        .unwrap_or_default()
}

/// The dynamic DMT library (`plugins-dynamic/dmt`), built into the tests' own target folder.
#[allow(dead_code)]
pub fn dmt_plugin() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let target = exe.parent().and_then(Path::parent).and_then(Path::parent).unwrap().to_path_buf();
    let out = Command::new(env!("CARGO"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["build", "--release", "-p", "demcal-dmt-dynamic"])
        .env("CARGO_TARGET_DIR", &target)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    target.join("release").join(format!("{}demcal_dmt_dynamic{}", std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX))
}
