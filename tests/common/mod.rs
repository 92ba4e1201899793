//! What several integration tests share.

use std::path::{Path, PathBuf};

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
