//! The Flodex index against cohesion on one geometry: Hanson's index search at a list of JKR
//! surface energies, with the particles, density and geometry of a Flodex config (default
//! `examples/flodex-thesis-lactose.toml`, the thesis's lactose particles on the reduced profile,
//! with its `[stress]` rule taken out so that each run has the surface energy it is given).
//!
//! Per surface energy it prints the cohesion over weight gamma / (rho g d^2) (the inverse of the
//! Bond number the rig reports), the index on Hanson's scale and in mean diameters D / d, and the
//! search's runs. At zero surface energy the index is the geometry's clogging threshold for
//! cohesionless spheres (Zuriguel et al., Phys. Rev. E 71, 051303 (2005): about 5 d in 3D); a
//! cohesive arch adds to it. A line D / d = a + b gamma / (rho g d^2) is fitted to the searches
//! that found an index, and evaluated at each `--at` value.
//!
//! `--seeds 1,2,3` repeats each search with other fills (the config's `seed` replaced) and
//! prints the index's seed scatter per surface energy.
//!
//! Each search is kept in `target/flodex_bond_scan/gamma_<J/m^2>/` (`gamma_<J/m^2>_seed<N>/`
//! for a seed other than the config's; `config.toml`, `results.json`, written atomically); a
//! rerun reuses a folder whose config matches.
//!
//! `cargo run --release --example flodex_bond_scan [-- --config FILE] [--gammas 0,0.0144,0.0288,0.0576] [--seeds 1] [--at 1.36,1.93]`

use demcal_core::rig::RigOutput;
use rayon::prelude::*;
use std::path::PathBuf;

fn arg_list(args: &[String], name: &str, default: &[f64]) -> Vec<f64> {
    match args.iter().position(|a| a == name) {
        Some(i) => args
            .get(i + 1)
            .unwrap_or_else(|| panic!("{name} needs a comma-separated list of numbers"))
            .split(',')
            .map(|v| v.trim().parse().unwrap_or_else(|e| panic!("{name} {v}: {e}")))
            .collect(),
        None => default.to_vec(),
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let config_path = match args.iter().position(|a| a == "--config") {
        Some(i) => PathBuf::from(args.get(i + 1).expect("--config needs a file")),
        None => PathBuf::from("examples/flodex-thesis-lactose.toml"),
    };
    let gammas = arg_list(&args, "--gammas", &[0.0, 0.0144, 0.0288, 0.0576]);
    let at = arg_list(&args, "--at", &[]);
    let text = std::fs::read_to_string(&config_path).unwrap_or_else(|e| panic!("{}: {e}", config_path.display()));
    let mut base: toml::Table = text.parse().unwrap_or_else(|e| panic!("{}: {e}", config_path.display()));
    base.remove("stress");
    base.insert("mode".into(), "index".into());
    let particles = base.get("particles").and_then(|v| v.as_table()).expect("[particles]");
    let d = particles.get("mean_diameter_m").and_then(|v| v.as_float()).expect("particles.mean_diameter_m");
    let rho = particles.get("density_kg_m3").and_then(|v| v.as_float()).expect("particles.density_kg_m3");
    let g = 9.81;
    let config_seed = base.get("seed").and_then(|v| v.as_integer()).unwrap_or(1);
    let seeds: Vec<i64> = arg_list(&args, "--seeds", &[config_seed as f64]).iter().map(|s| *s as i64).collect();
    let searches: Vec<(f64, i64)> = gammas.iter().flat_map(|&g| seeds.iter().map(move |&s| (g, s))).collect();

    demcal_plugins::link();
    let registry = demcal::builtin_registry().expect("registry");
    let dir = PathBuf::from("target/flodex_bond_scan");
    std::fs::create_dir_all(&dir).expect("output directory");
    let clock = std::time::Instant::now();
    let runs: Vec<(f64, i64, RigOutput)> = searches
        .par_iter()
        .map(|&(gamma, seed)| {
            let mut cfg = base.clone();
            let mut contact = toml::Table::new();
            contact.insert("type".into(), "hertz_mindlin_jkr".into());
            contact.insert("surface_energy_j_m2".into(), toml::Value::Float(gamma));
            cfg.insert("contact".into(), toml::Value::Table(contact));
            cfg.insert("seed".into(), toml::Value::Integer(seed));
            let folder = if seed == config_seed { format!("gamma_{gamma}") } else { format!("gamma_{gamma}_seed{seed}") };
            let kept = demcal::calibration::library::run_kept(&registry, &cfg, &dir.join(folder))
                .unwrap_or_else(|e| panic!("{}, gamma {gamma}, seed {seed}: {e}", config_path.display()));
            (gamma, seed, kept.output)
        })
        .collect();
    let unit = runs
        .first()
        .and_then(|(_, _, o)| o.details.get("dimensions_m").and_then(|v| v.get("disk_unit")).and_then(|v| v.as_f64()))
        .expect("the rig's disk unit");
    println!(
        "Flodex index against cohesion: {} (d = {:.1} mm, rho = {:.0} kg/m^3, disk unit {:.3} mm; {:.0} s wall, results in {})",
        config_path.display(),
        d * 1e3,
        rho,
        unit * 1e3,
        clock.elapsed().as_secs_f64(),
        dir.display()
    );
    println!("{:>14} {:>18} {:>5} {:>10} {:>8} {:>6}  runs (disk mm: pass or fail)", "gamma (J/m^2)", "gamma/(rho g d^2)", "seed", "index mm", "D/d", "runs");
    let mut fit_points = Vec::new();
    for (gamma, seed, out) in &runs {
        let cohesion = gamma / (rho * g * d * d);
        let index = out.response("flowability_index_mm").unwrap_or(f64::NAN);
        let label = out.details.get("index").and_then(|v| v.as_str()).unwrap_or("undecided");
        let trail: Vec<String> = out.details["runs"]
            .as_array()
            .map(|a| a.iter().map(|r| format!("{}:{}", r["disk_mm"], if r["pass"].as_bool() == Some(true) { "pass" } else { "fail" })).collect())
            .unwrap_or_default();
        let (index_text, dd_text) = if index.is_finite() {
            let dd = index * unit / d;
            fit_points.push((cohesion, dd));
            (format!("{index:.0}"), format!("{dd:.2}"))
        } else {
            (label.to_string(), "-".into())
        };
        println!("{gamma:>14.4} {cohesion:>18.3} {seed:>5} {index_text:>10} {dd_text:>8} {:>6}  {}", trail.len(), trail.join(" "));
    }
    if seeds.len() > 1 {
        // The range in steps of the config's disk list (Hanson's scale where it gives none).
        let disks = demcal_rigs::flodex::hanson::index_disks_mm(&base);
        let step = |mm: f64| disks.iter().position(|d| (d - mm).abs() < 1e-9);
        println!("seed scatter of the index, in disks of {disks:?} mm:");
        for &gamma in &gammas {
            let found: Vec<f64> = runs.iter().filter(|r| r.0 == gamma).filter_map(|r| r.2.response("flowability_index_mm")).filter(|v| v.is_finite()).collect();
            let (lo, hi) = found.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(*v), b.max(*v)));
            let range = match (step(lo), step(hi)) {
                (Some(a), Some(b)) => format!("{}", b - a),
                _ => "-".into(),
            };
            let sd = demcal::calibration::stats::sample_variance(&found).map_or(f64::NAN, f64::sqrt);
            println!(
                "  gamma {gamma:.4}: {} of {} seeds found an index; {} mm, range {range} disks, sd {sd:.1} mm",
                found.len(),
                seeds.len(),
                found.iter().map(|v| format!("{v:.0}")).collect::<Vec<_>>().join(", "),
            );
        }
    }
    if fit_points.len() >= 2 {
        let n = fit_points.len() as f64;
        let mx = fit_points.iter().map(|p| p.0).sum::<f64>() / n;
        let my = fit_points.iter().map(|p| p.1).sum::<f64>() / n;
        let sxx: f64 = fit_points.iter().map(|p| (p.0 - mx).powi(2)).sum();
        let sxy: f64 = fit_points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
        let b = sxy / sxx;
        let a = my - b * mx;
        println!("least-squares line over the {} searches with an index: D/d = {a:.2} + {b:.2} gamma/(rho g d^2)", fit_points.len());
        for x in at {
            println!(
                "  at gamma/(rho g d^2) = {x}: D/d = {:.1} (an extrapolation beyond {:.2})",
                a + b * x,
                fit_points.iter().map(|p| p.0).fold(0.0, f64::max)
            );
        }
    }
}
