//! The thesis's repeatability check (section 5.2: three fills of one parameter set, bulk
//! responses "within 5% of each other") on the `standard` cell (20 x 20 x 12 d, about 4,600
//! rotation-locked spheres): three seeds of `examples/ring_shear.toml`'s baseline with JKR
//! cohesion, run in parallel. Prints each fill's phi_inc, c and phi_crit and, per response,
//! the spread (max - min) / mean against 5%.
//!
//! `cargo run --release --example ring_shear_repeatability [-- PROFILE]` (default `standard`)

use demcal_core::rig::RigContext;
use rayon::prelude::*;

fn main() {
    let profile = std::env::args().nth(1).unwrap_or_else(|| "standard".into());
    demcal_plugins::link();
    let registry = demcal::builtin_registry().expect("registry");
    let config = |seed: u64| -> toml::Table {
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
sigma_end_pa = 2000.0
gravity_during_shear = false
"#
        )
        .parse()
        .unwrap()
    };
    let t = std::time::Instant::now();
    let runs: Vec<_> = [1u64, 2, 3]
        .into_par_iter()
        .map(|seed| {
            let rig = registry.build_rig(&config(seed)).expect("config");
            (seed, rig.run(&RigContext::new(&registry)).unwrap_or_else(|e| panic!("seed {seed}: {e}")))
        })
        .collect();
    println!("ring shear repeatability, profile `{profile}`, 3 fills ({:.0} s wall)", t.elapsed().as_secs_f64());
    println!("{:<6} {:>12} {:>14} {:>13} {:>10}", "seed", "phi_inc_deg", "cohesion_pa", "phi_crit_deg", "particles");
    for (seed, r) in &runs {
        let v = |k: &str| r.response(k).unwrap_or(f64::NAN);
        println!("{seed:<6} {:>12.2} {:>14.1} {:>13.2} {:>10.0}", v("phi_inc_deg"), v("cohesion_pa"), v("phi_crit_deg"), v("particle_count"));
    }
    let mut all_within = true;
    for key in ["phi_inc_deg", "cohesion_pa", "phi_crit_deg"] {
        let v: Vec<f64> = runs.iter().map(|(_, r)| r.response(key).unwrap_or(f64::NAN)).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let spread = (v.iter().cloned().fold(f64::MIN, f64::max) - v.iter().cloned().fold(f64::MAX, f64::min)) / mean.abs();
        let ok = spread <= 0.05;
        all_within &= ok;
        println!("{key:<14} mean {mean:>9.3}  spread (max - min)/mean {:>6.2}%  {}", 100.0 * spread, if ok { "within 5%" } else { "NOT within 5%" });
    }
    println!("{}", if all_within { "repeatable: every response within 5% over the three fills" } else { "not repeatable within 5% at this profile" });
}
