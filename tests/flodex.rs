//! Flodex rig tests on the reduced geometry (rigs/src/flodex): d = 2 mm spheres, E' = 5e6 Pa, a
//! cylinder of 12 d x 15 d filled to two thirds (about 1,300 particles), short settling.

use demcal::core::registry::Registry;
use demcal::core::rig::Rig;
use demcal::rigs::flodex::config::FlodexConfig;
use demcal::rigs::flodex::hanson::{scripted_search, IndexOutcome, SearchRule, HANSON_DISKS_MM};
use demcal::rigs::flodex::{interpolate_at_stress, FlodexRig};
use rayon::prelude::*;

const D: f64 = 2e-3;

fn registry() -> Registry {
    demcal::builtin_registry().unwrap()
}

/// The reduced test rig; `extra` is TOML merged over the base.
fn rig(extra: &str) -> FlodexRig {
    let base = r#"
type = "flodex"
seed = 1
[particles]
mean_diameter_m = 0.002
psd_relative_std = 0.05
effective_modulus_pa = 5e6
sliding_friction = 0.5
restitution = 0.5
[geometry]
profile = "reduced"
[protocol]
settle_time_s = 0.1
flow_time_limit_s = 1.0
stall_time_s = 0.1
stress_window_s = 0.01
[output]
side_view = true
"#;
    let mut t: toml::Table = toml::from_str(base).unwrap();
    let e: toml::Table = toml::from_str(extra).unwrap();
    merge(&mut t, e);
    FlodexRig::new(FlodexConfig::from_table(&t).unwrap())
}

fn merge(a: &mut toml::Table, b: toml::Table) {
    for (k, v) in b {
        match (a.get_mut(&k), v) {
            (Some(toml::Value::Table(x)), toml::Value::Table(y)) => merge(x, y),
            (_, v) => {
                a.insert(k, v);
            }
        }
    }
}

fn out_dir() -> std::path::PathBuf {
    let d = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("flodex");
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn pool() -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap()
}

/// Cohesionless spheres (hertz_mindlin, mu = 0.5) pass through an orifice of 10 d and jam behind
/// one of 2 d.
#[test]
fn passes_at_10d_and_jams_at_2d() {
    let reg = registry();
    let r = rig("");
    let clock = std::time::Instant::now();
    let runs: Vec<_> = pool().install(|| [10.0, 2.0].par_iter().map(|&k| r.trial(&reg, k * D, 7, 1, true).unwrap()).collect());
    for (k, t) in [10.0, 2.0].iter().zip(&runs) {
        eprintln!(
            "orifice {k} d: n {} pass {} coverage {:.3} discharged {:.3} stopped {} after {:.3} s, rate {:.2e} kg/s, fill {:.2}",
            t.particle_count, t.pass, t.coverage_fraction, t.discharged_fraction, t.flow_stopped, t.flow_time_s, t.mass_flow_rate_kg_s, t.fill_height_ratio
        );
        t.side_view_svg.as_ref().unwrap().write(&out_dir().join(format!("side_view_{k}d.svg"))).unwrap();
    }
    eprintln!("wall time {:.1} s", clock.elapsed().as_secs_f64());
    let (big, small) = (&runs[0], &runs[1]);
    // The fill reaches about two thirds of the height (the count is sized for a solid fraction of
    // 0.6; a looser or denser pack moves the top by a few d).
    assert!(big.fill_height_ratio > 0.5 && big.fill_height_ratio < 0.85, "fill ratio {}", big.fill_height_ratio);
    // 10 d: the flow runs until the bed above the orifice is gone; what is left is the ring on the
    // plate outside the orifice (at most (1 - (5/6)^2) = 31% of the plate area, a thin heap), so
    // well over half the mass leaves and the hole is clear.
    assert!(big.pass && big.flow_stopped, "10 d must pass: coverage {}", big.coverage_fraction);
    assert!(big.coverage_fraction < 0.05 && big.discharged_fraction > 0.6, "10 d: coverage {} discharged {}", big.coverage_fraction, big.discharged_fraction);
    // 2 d: an arch forms at once (D/d = 2 is far below the 4 to 5 d where spheres stop jamming), so
    // a handful of particles falls and the orifice stays covered.
    assert!(!small.pass && small.flow_stopped, "2 d must jam: coverage {}", small.coverage_fraction);
    assert!(
        small.coverage_fraction > 0.5 && small.discharged_fraction < 0.05,
        "2 d: coverage {} discharged {}",
        small.coverage_fraction,
        small.discharged_fraction
    );
    // The discharge series is monotone (removed particles keep counting).
    assert!(big.discharge.windows(2).all(|w| w[1].mass_kg >= w[0].mass_kg - 1e-12));
}

/// The discharged fraction through a fixed orifice (8 d in a 10 d x 12 d cylinder, about 700
/// particles, 0.3 s after opening) falls as the JKR surface energy rises tenfold (0.01, 0.0316,
/// 0.1 J/m^2: pull-off 3 pi gamma R* = 1.1 to 11 particle weights), on two fill seeds. The time
/// step is 0.15 of the Rayleigh time and rotation is locked (thesis section 4.1). Free-rotation
/// JKR runs used to blow up intermittently, at any dt_fraction: a sphere stuck under the plate
/// rolled around its outer rim to the outside of the cylinder; the skirt below the plate closes
/// that path (rigs/src/flodex/mod.rs).
#[test]
#[ignore = "validation tier: discharge over a tenfold range of surface energy, six Flodex trials"]
fn cohesion_reduces_discharge() {
    let reg = registry();
    let gammas = [0.01, 0.0316, 0.1];
    let seeds = [3u64, 4];
    let clock = std::time::Instant::now();
    let jobs: Vec<(usize, u64)> = (0..3).flat_map(|g| seeds.iter().map(move |&s| (g, s))).collect();
    let runs: Vec<_> = pool().install(|| {
        jobs.par_iter()
            .map(|&(g, s)| {
                let r = rig(&format!("[contact]\ntype = \"hertz_mindlin_jkr\"\nsurface_energy_j_m2 = {}\n[geometry]\ncylinder_diameter_d = 10.0\ncylinder_height_d = 12.0\n[particles]\nrotation_locked = true\n[protocol]\nflow_time_limit_s = 0.3\ndt_fraction = 0.15\n", gammas[g]));
                r.trial(&reg, 8.0 * D, s, 1, true).unwrap()
            })
            .collect()
    });
    let mut mean = [0.0; 3];
    let mut spread: f64 = 0.0;
    for g in 0..3 {
        let f: Vec<f64> = jobs.iter().zip(&runs).filter(|(j, _)| j.0 == g).map(|(_, t)| t.discharged_fraction).collect();
        mean[g] = f.iter().sum::<f64>() / f.len() as f64;
        spread = spread.max((f[0] - f[1]).abs());
        eprintln!("gamma {}: discharged {:?}", gammas[g], f);
    }
    eprintln!("wall time {:.1} s; means {:?}, largest seed spread {:.3}", clock.elapsed().as_secs_f64(), mean, spread);
    for (j, t) in jobs.iter().zip(&runs) {
        if j.1 == seeds[0] {
            t.side_view_svg.as_ref().unwrap().write(&out_dir().join(format!("side_view_gamma{}.svg", gammas[j.0]))).unwrap();
        }
    }
    // Monotone in the seed means, and the drop over the tenfold range is larger than twice the
    // largest difference between the two seeds at any gamma (the effect is not fill noise).
    assert!(mean[0] > mean[1] && mean[1] > mean[2], "means {mean:?}");
    assert!(mean[0] - mean[2] > 2.0 * spread, "drop {} vs seed spread {spread}", mean[0] - mean[2]);
}

/// With frictionless walls the wall carries nothing, so the bottom pressure is the bed weight over
/// the area, rho_bulk g h (and Janssen's estimate reduces to it).
#[test]
fn frictionless_walls_bottom_pressure_is_hydrostatic() {
    let reg = registry();
    let r = rig(
        "[wall]\nsliding_friction = 0.0\n[geometry]\ncylinder_diameter_d = 16.0\ncylinder_height_d = 6.0\nfactory_height_d = 6.0\n[protocol]\nsettle_time_s = 0.3\nstress_window_s = 0.05\n[particles]\nrestitution = 0.3\n",
    );
    let clock = std::time::Instant::now();
    let t = r.trial(&reg, 4.0 * D, 5, 2, false).unwrap();
    let s = &t.stress;
    eprintln!(
        "n {} p_wall {:.2} Pa, rho_b g h {:.2} Pa, Janssen {:.2} Pa, h {:.4} m, rho_b {:.1}, K {:.3}, mu_w {:.4}, wall load {:.4}; {:.1} s",
        t.particle_count,
        s.wall_pressure_pa,
        s.hydrostatic_pa,
        s.janssen_pa,
        s.bed_height_m,
        s.bulk_density_kg_m3,
        s.janssen_k,
        s.wall_friction_mobilized,
        s.wall_load_fraction,
        clock.elapsed().as_secs_f64()
    );
    // 5%: the bed is at rest after 0.3 s (restitution 0.3) and the forces are averaged over 0.05 s;
    // what remains is the bed's residual vibration.
    let rel = (s.wall_pressure_pa - s.hydrostatic_pa).abs() / s.hydrostatic_pa;
    assert!(rel < 0.05, "bottom pressure {} vs rho_b g h {} ({:.1}%)", s.wall_pressure_pa, s.hydrostatic_pa, 100.0 * rel);
    assert!(s.wall_load_fraction.abs() < 0.01, "a frictionless wall carries {}", s.wall_load_fraction);
    assert!((s.janssen_pa - s.hydrostatic_pa).abs() / s.hydrostatic_pa < 0.01);
    // A short bed: h about 2/3 of 6 d.
    assert!(s.bed_height_m > 3.0 * D && s.bed_height_m < 6.0 * D, "h {}", s.bed_height_m);
}

fn disk(mm: f64) -> usize {
    HANSON_DISKS_MM.iter().position(|&d| d == mm).unwrap()
}

fn search(script: &[bool]) -> (IndexOutcome, Vec<f64>) {
    let r = scripted_search(&HANSON_DISKS_MM, disk(16.0), &SearchRule::default(), script).unwrap();
    (r.outcome, r.attempts.iter().map(|a| a.diameter).collect())
}

const P: bool = true;
const F: bool = false;

/// Hanson's rule on scripted pass/fail sequences (no DEM), edge cases included.
#[test]
fn hanson_rule_on_scripted_sequences() {
    assert_eq!(HANSON_DISKS_MM.len(), 19);
    // Down while passing, a failure sends it back up, the passing disk is confirmed in place; the
    // pass on the way down counts toward the three consecutive passes.
    let (o, path) = search(&[P, P, F, P, P]);
    assert_eq!(o, IndexOutcome::Index { disk: disk(14.0), diameter: 14.0 });
    assert_eq!(path, vec![16.0, 14.0, 12.0, 14.0, 14.0]);
    // A failure during the confirmation resets the streak and moves up; 16's earlier pass counts.
    let (o, path) = search(&[P, P, F, F, P, P]);
    assert_eq!(o, IndexOutcome::Index { disk: disk(16.0), diameter: 16.0 });
    assert_eq!(path, vec![16.0, 14.0, 12.0, 14.0, 16.0, 16.0]);
    // Up after failures, then three passes at the first passing disk.
    let (o, path) = search(&[F, F, P, P, P]);
    assert_eq!(o, IndexOutcome::Index { disk: disk(20.0), diameter: 20.0 });
    assert_eq!(path, vec![16.0, 18.0, 20.0, 20.0, 20.0]);
    // Passing all the way: the 1 mm steps below 10 mm, then the smallest disk is reported once it
    // has three consecutive passes (there is no smaller disk to go to).
    let (o, path) = search(&[P; 12]);
    assert_eq!(o, IndexOutcome::Index { disk: 0, diameter: 4.0 });
    assert_eq!(path, vec![16.0, 14.0, 12.0, 10.0, 9.0, 8.0, 7.0, 6.0, 5.0, 4.0, 4.0, 4.0]);
    // A failure at the smallest disk during its confirmation: back to 5 mm, which needs its own three.
    let mut s = vec![P; 10];
    s.extend([F, P, P]);
    let (o, path) = search(&s);
    assert_eq!(o, IndexOutcome::Index { disk: 1, diameter: 5.0 });
    assert_eq!(&path[9..], &[4.0, 4.0, 5.0, 5.0]);
    // Failing all the way up: a failure at the largest disk reports "above 34 mm".
    let (o, path) = search(&[F; 10]);
    assert_eq!(o, IndexOutcome::AboveLargest { largest: 34.0 });
    assert_eq!(path.last(), Some(&34.0));
    assert_eq!(path.len(), 10);
    // A pass at 34 after failures below: index 34 after three passes there.
    let mut s = vec![F; 9];
    s.extend([P, P, P]);
    assert_eq!(search(&s).0, IndexOutcome::Index { disk: 18, diameter: 34.0 });
    // A failure at 34 after a pass there: above the largest.
    let mut s = vec![F; 9];
    s.extend([P, F]);
    assert_eq!(search(&s).0, IndexOutcome::AboveLargest { largest: 34.0 });
    // Undecided after max_runs; running out of script is an error.
    let rule = SearchRule { confirmations: 3, max_runs: 4 };
    let r = scripted_search(&HANSON_DISKS_MM, disk(16.0), &rule, &[P, F, P, F]).unwrap();
    assert_eq!(r.outcome, IndexOutcome::Undecided);
    assert_eq!(r.attempts.len(), 4);
    assert!(scripted_search(&HANSON_DISKS_MM, disk(16.0), &SearchRule::default(), &[P, P]).is_err());
    // One disk only.
    assert_eq!(scripted_search(&[10.0], 0, &SearchRule::default(), &[P, P, P]).unwrap().outcome, IndexOutcome::Index { disk: 0, diameter: 10.0 });
    assert_eq!(scripted_search(&[10.0], 0, &SearchRule::default(), &[P, F]).unwrap().outcome, IndexOutcome::AboveLargest { largest: 10.0 });
}

/// The logistic fit recovers d50 from many synthetic trials, brackets it with its interval, and
/// reports separated data as the gap.
#[test]
fn logistic_fit_of_the_percent_success_curve() {
    use demcal::rigs::flodex::curve::{fit_logistic, DiskTrials};
    // Expected counts of P = 1 / (1 + exp(-(D - 20) / 2)) at 1000 trials per disk: the MLE of
    // exact expected counts is the true curve (to rounding of the counts, < 0.05 mm).
    let data: Vec<DiskTrials> = [14.0, 16.0, 18.0, 20.0, 22.0, 24.0, 26.0]
        .iter()
        .map(|&d: &f64| DiskTrials { diameter: d, trials: 1000, passes: (1000.0 / (1.0 + (-(d - 20.0) / 2.0).exp())).round() as usize })
        .collect();
    let f = fit_logistic(&data, 0.95).unwrap();
    assert!((f.d50 - 20.0).abs() < 0.05 && (f.b - 0.5).abs() < 0.01, "{f:?}");
    assert!(f.ci_low < 20.0 && f.ci_high > 20.0 && f.ci_high - f.ci_low < 0.5);
    // 10 trials per disk: a wider interval, still around d50.
    let few: Vec<DiskTrials> =
        [16.0, 18.0, 20.0, 22.0, 24.0].iter().zip([1, 2, 5, 8, 9]).map(|(&d, p)| DiskTrials { diameter: d, trials: 10, passes: p }).collect();
    let g = fit_logistic(&few, 0.95).unwrap();
    assert!((g.d50 - 20.0).abs() < 0.5 && g.ci_high - g.ci_low > 1.0 && !g.separated, "{g:?}");
    // Separated data: the gap between the largest all-fail and the smallest all-pass disk.
    let sep: Vec<DiskTrials> = [(16.0, 0), (18.0, 0), (20.0, 10), (22.0, 10)].iter().map(|&(d, p)| DiskTrials { diameter: d, trials: 10, passes: p }).collect();
    let s = fit_logistic(&sep, 0.95).unwrap();
    assert!(s.separated && s.d50 == 19.0 && s.ci_low == 18.0 && s.ci_high == 20.0);
    // All passes: no fit.
    assert!(fit_logistic(&sep[2..], 0.95).is_none());
    let svg = demcal::rigs::flodex::curve::curve_svg(&few, Some(&g), "mm").to_svg();
    assert!(svg.contains("<svg") && svg.contains("d50"));
}

/// The stress-dependent parameter policy: log-linear inside the calibrated range, clamp (or
/// extrapolate) with a warning outside; the Bond number and the thesis's density scaling.
#[test]
fn stress_interpolation_and_scaling() {
    use demcal::rigs::flodex::{bond_number, density_for_bond_scaling, particle_density_from_poured};
    let s = [400.0, 2000.0, 4000.0];
    let v = [3.0, 2.0, 1.0];
    let r = interpolate_at_stress(&s, &v, 2000.0, "clamp").unwrap();
    assert_eq!((r.value, r.warning.is_none()), (2.0, true));
    let mid = interpolate_at_stress(&s, &v, (400.0f64 * 2000.0).sqrt(), "clamp").unwrap();
    assert!((mid.value - 2.5).abs() < 1e-12, "log-linear midpoint");
    let low = interpolate_at_stress(&s, &v, 150.0, "clamp").unwrap();
    assert_eq!(low.value, 3.0);
    assert_eq!(low.how, "clamped_low");
    assert!(low.warning.unwrap().contains("below the lowest"));
    let ex = interpolate_at_stress(&s, &v, 80.0, "extrapolate").unwrap();
    assert!((ex.value - 4.0).abs() < 1e-12 && ex.warning.is_some(), "{ex:?}");
    assert!(interpolate_at_stress(&s, &v, -1.0, "clamp").is_err());
    // Bond number rho g d^2 / gamma: 1000 * 9.81 * (1e-3)^2 / 0.01 = 0.981.
    assert!((bond_number(1000.0, 9.81, 1e-3, 0.01) - 0.981).abs() < 1e-12);
    assert!(bond_number(1000.0, 9.81, 1e-3, 0.0).is_infinite());
    // Section 6.5's ABT-089 numbers: 0.330 g/cm^3 poured -> 0.550; halving d doubles it -> 1.1.
    let rho = particle_density_from_poured(330.0, 0.6);
    assert!((rho - 550.0).abs() < 1e-9);
    assert!((density_for_bond_scaling(rho, 2e-3, 1e-3) - 1100.0).abs() < 1e-9);
}

/// The rig is registered, the example config parses, and bad keys are named.
#[test]
fn rig_registration_and_config() {
    use demcal::core::registry::PluginKind;
    let reg = registry();
    assert!(reg.names(PluginKind::Rig).contains(&"flodex".to_string()));
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/flodex.toml")).unwrap();
    let t: toml::Table = toml::from_str(&text).unwrap();
    let cfg = FlodexConfig::from_table(&t).unwrap();
    let dims = cfg.resolve();
    assert!(dims.cylinder_radius > 0.0 && dims.orifice_diameter < 2.0 * dims.cylinder_radius);
    let mut bad = t.clone();
    bad.insert("orifce".into(), toml::Value::Float(1.0));
    assert!(FlodexConfig::from_table(&bad).unwrap_err().to_string().contains("orifce"));
    // Device defaults: 57 x 70 mm cylinder, 16 mm start disk at 1 mm per Hanson mm.
    let dev: toml::Table = toml::from_str("type = \"flodex\"\n[geometry]\nprofile = \"device\"\n").unwrap();
    let d = FlodexConfig::from_table(&dev).unwrap().resolve();
    assert!((d.cylinder_radius - 0.0285).abs() < 1e-12 && (d.cylinder_height - 0.070).abs() < 1e-12 && (d.orifice_diameter - 0.016).abs() < 1e-12);
}

// Beverloo's law is an example, not a test: `cargo run --release --example beverloo`
// (examples/beverloo.rs; the result is stated in rigs/src/flodex/mod.rs).

/// The rig through the registry in `curve` mode on a tiny cell (8 d x 8 d, about 300 particles):
/// two trials at a 1.5 d and a 7 d orifice (d/4 per Hanson mm: disks 6 and 28), the responses,
/// the curve SVG and the side views.
#[test]
fn curve_mode_through_the_registry() {
    use demcal::core::registry::{Builder, PluginKind};
    use demcal::core::rig::RigContext;
    let reg = registry();
    let text = r#"
type = "flodex"
mode = "curve"
seed = 2
[particles]
mean_diameter_m = 0.002
psd_relative_std = 0.05
[geometry]
cylinder_diameter_d = 8.0
cylinder_height_d = 8.0
factory_height_d = 8.0
[protocol]
settle_time_s = 0.05
flow_time_limit_s = 0.6
stall_time_s = 0.08
stress_window_s = 0.005
[curve]
disks_mm = [6.0, 28.0]
trials = 2
[stress]
name = "gamma_star"
sigma_end_pa = [400.0, 2000.0, 4000.0]
values = [1.0e-3, 1.4e-3, 1.6e-3]
"#;
    let t: toml::Table = toml::from_str(text).unwrap();
    let Builder::Rig(build) = &reg.get(PluginKind::Rig, "flodex").unwrap().builder else { panic!("flodex is not a rig") };
    let rig = build(&t, &reg).unwrap();
    let dir = out_dir().join("curve");
    std::fs::create_dir_all(&dir).unwrap();
    let mut ctx = RigContext::new(&reg);
    ctx.output_dir = Some(dir.clone());
    ctx.threads = 2;
    let clock = std::time::Instant::now();
    let out = rig.run(&ctx).unwrap();
    let get = |n: &str| out.response(n).unwrap_or_else(|| panic!("no response {n}"));
    eprintln!(
        "curve: d50 {} [{}, {}], bottom {:.1} Pa, hydro {:.1} Pa, Janssen {:.1} Pa, K {:.2}, mu_w {:.2}, gamma* {}; {:.1} s",
        get("d50_mm"),
        get("d50_ci_low_mm"),
        get("d50_ci_high_mm"),
        get("bottom_pressure_pa"),
        get("hydrostatic_pressure_pa"),
        get("janssen_pressure_pa"),
        get("janssen_k"),
        get("wall_friction_mobilized"),
        get("gamma_star_at_bottom_stress"),
        clock.elapsed().as_secs_f64()
    );
    // 1.5 d always jams and 7 d always passes (the 2 d / 10 d test above): separated data, d50 at
    // the midpoint of the disks, the interval the gap between them.
    assert_eq!(get("d50_mm"), 17.0);
    assert_eq!((get("d50_ci_low_mm"), get("d50_ci_high_mm")), (6.0, 28.0));
    // The bed's bottom stress is far below 400 Pa: the calibrated value is clamped to the lowest.
    assert!(get("bottom_pressure_pa") < 400.0 && get("gamma_star_at_bottom_stress") == 1.0e-3);
    // With wall friction (0.3) the wall carries part of the bed, so the bottom sees no more than
    // rho_b g h (a 5% allowance for the residual motion of a 0.05 s settle).
    assert!(get("bottom_pressure_pa") < 1.05 * get("hydrostatic_pressure_pa"));
    assert!(get("bond_number_flodex").is_infinite());
    let series = out.series.iter().find(|s| s.name == "success_fraction").unwrap();
    assert_eq!(series.values, vec![0.0, 1.0]);
    assert!(dir.join("percent_success.svg").exists() && dir.join("curve_disk6_side_view.svg").exists() && dir.join("curve_disk28_side_view.svg").exists());
}

/// Section 6.5's rule applied, not only reported: with `stress.apply` the rig measures the
/// bottom stress of a probe fill and runs with the law's surface energy gamma* E' d, gamma*
/// interpolated there (log-linear between the calibrated sigma_end).
#[test]
fn stress_apply_sets_the_surface_energy_at_the_probes_bottom_stress() {
    let reg = registry();
    let r = rig("mode = \"single\"\n[contact]\ntype = \"hertz_mindlin_jkr\"\nsurface_energy_j_m2 = 0.001\n\
         [geometry]\ncylinder_diameter_d = 10.0\ncylinder_height_d = 5.0\nfactory_height_d = 5.0\norifice_diameter_d = 6.0\n\
         [protocol]\nflow_time_limit_s = 0.05\n\
         [stress]\nname = \"gamma_star\"\nsigma_end_pa = [10.0, 1000.0]\nvalues = [1.0e-6, 3.0e-6]\napply = true\n");
    let out = r.run(&demcal::core::rig::RigContext { registry: &reg, output_dir: None, threads: 2, progress: None }).unwrap();
    let v = |n: &str| out.response(n).unwrap_or_else(|| panic!("no {n}"));
    let probe = v("probe_bottom_pressure_pa");
    assert!(probe > 10.0 && probe < 1000.0, "probe bottom stress {probe} Pa");
    let expected = interpolate_at_stress(&[10.0, 1000.0], &[1.0e-6, 3.0e-6], probe, "clamp").unwrap().value;
    assert_eq!(v("gamma_star_applied"), expected);
    // The law ran with gamma* E' d (E' = 5e6 Pa, d = 2 mm), not the configured 0.001 J/m^2.
    let gamma = v("surface_energy_applied_j_m2");
    assert!((gamma - expected * 5e6 * D).abs() < 1e-15, "surface energy {gamma}");
    assert_eq!(out.details["surface_energy_j_m2"].as_f64(), Some(gamma));
    // A name other than gamma_star cannot be applied.
    let mut t: toml::Table = toml::from_str("type = \"flodex\"\n[stress]\nname = \"mu\"\nsigma_end_pa = [1.0]\nvalues = [0.3]\napply = true").unwrap();
    t.insert("seed".into(), 1.into());
    let e = FlodexConfig::from_table(&t).unwrap_err().to_string();
    assert!(e.contains("stress.apply") && e.contains("gamma_star"), "{e}");
}

/// Hanson's index search on the reduced geometry with rotation-locked spheres (mu = 0.25, the
/// thesis's lactose particles): without cohesion the index is the clogging threshold of
/// cohesionless spheres, which in 3D lies near 5 d (Zuriguel et al., Phys. Rev. E 71, 051303
/// (2005): 4.94 d for glass beads), so between 4 and 6 d (16 to 24 on the reduced disk scale of
/// d / 4 per mm); with a JKR surface energy of 0.26 particle weights per d^2 (gamma / (rho g d^2))
/// it is at least two disks higher. This floor, 20 mm on the reduced scale against about 5 mm for
/// the thesis's 1 mm spheres, is why the reduced geometry's cohesive indices sit above the
/// thesis's (`cargo run --release --example flodex_bond_scan`).
#[test]
#[ignore = "validation tier: two index searches, 90 s on 2 cores"]
fn the_cohesionless_index_is_the_clogging_threshold_and_cohesion_raises_it() {
    let reg = registry();
    let rho = 2826.67;
    let gammas = [0.0, 0.26 * rho * 9.81 * D * D];
    let outs: Vec<_> = pool().install(|| {
        gammas
            .par_iter()
            .map(|&gamma| {
                let r = rig(&format!(
                    "mode = \"index\"\n[particles]\nsliding_friction = 0.25\nrotation_locked = true\nrestitution = 0.9\npsd_relative_std = 0.1\n\
                     effective_modulus_pa = 5.76e6\ndensity_kg_m3 = {rho}\n\
                     [contact]\ntype = \"hertz_mindlin_jkr\"\nsurface_energy_j_m2 = {gamma}\n\
                     [protocol]\nsettle_time_s = 0.2\nflow_time_limit_s = 1.5\nstall_time_s = 0.1\nstress_window_s = 0.02\n"
                ));
                r.run(&demcal::core::rig::RigContext { registry: &reg, output_dir: None, threads: 1, progress: None }).unwrap()
            })
            .collect()
    });
    let index_d: Vec<f64> = outs
        .iter()
        .map(|o| {
            let runs: Vec<String> = o.details["runs"].as_array().unwrap().iter().map(|r| format!("{}:{}", r["disk_mm"], r["pass"])).collect();
            eprintln!("index {:?} mm after {}", o.response("flowability_index_mm"), runs.join(" "));
            // Above the largest disk counts as higher than any.
            if o.response("index_above_largest") == Some(1.0) {
                f64::INFINITY
            } else {
                o.response("flowability_index_mm").unwrap() * 0.25
            }
        })
        .collect();
    assert!(index_d[0] >= 4.0 && index_d[0] <= 6.0, "cohesionless index {} d, outside 4 to 6 d", index_d[0]);
    assert!(index_d[1] >= index_d[0] + 2.0 * 0.5, "cohesive index {} d, not two disks above the cohesionless {} d", index_d[1], index_d[0]);
}

/// A cohesive powder poured through a narrow factory arches in it before the cylinder is full
/// (thesis Fig. 6.20): the index search ends with no index and says why, as a result that is
/// kept, not as a failed run.
#[test]
fn an_index_search_whose_factory_clogs_has_no_index_and_says_why() {
    let reg = registry();
    let r = rig("mode = \"index\"\n[contact]\ntype = \"hertz_mindlin_jkr\"\nsurface_energy_j_m2 = 0.3\n\
         [geometry]\ncylinder_diameter_d = 10.0\ncylinder_height_d = 5.0\nfactory_height_d = 5.0\nfactory_diameter_fraction = 0.2\n");
    let out = r.run(&demcal::core::rig::RigContext { registry: &reg, output_dir: None, threads: 2, progress: None }).unwrap();
    let reason = out.undefined_reason("flowability_index_mm").expect("the index is undefined, with a reason");
    assert!(reason.contains("factory is clogged") && reason.contains("wider factory"), "{reason}");
    assert!(out.response("flowability_index_mm").unwrap().is_nan());
    assert_eq!(out.details["index"].as_str(), Some("factory clogged"));
    assert!(out.warnings.iter().any(|w| w.contains("clogged")), "{:?}", out.warnings);
}

/// Capsules of five glued spheres (A_r = 2, the ring shear rig's HPMC shape) fill the cylinder
/// as whole clumps and discharge through a wide orifice, leaving with every member sphere.
#[test]
fn capsules_fill_and_discharge_as_whole_clumps() {
    let reg = registry();
    let r = rig("[particles]\nshape = \"capsule\"\naspect_ratio = 2.0\nspheres_per_capsule = 5\nrotation_locked = true\n\
         [geometry]\ncylinder_diameter_d = 10.0\ncylinder_height_d = 6.0\nfactory_height_d = 6.0\n\
         [protocol]\nflow_time_limit_s = 0.6\n");
    let t = r.trial(&reg, 7.0 * D, 3, 2, true).unwrap();
    eprintln!("{} spheres, fill {:.2}, discharged {:.2}, coverage {:.2}", t.particle_count, t.fill_height_ratio, t.discharged_fraction, t.coverage_fraction);
    assert_eq!(t.particle_count % 5, 0, "a capsule's spheres come in fives");
    assert!(t.fill_height_ratio > 0.4 && t.fill_height_ratio < 0.95, "fill {}", t.fill_height_ratio);
    assert!(t.discharged_fraction > 0.3, "discharged {}", t.discharged_fraction);
    // Capsules cannot be recycled as single spheres.
    let mut bad: toml::Table = toml::from_str("type = \"flodex\"\n[particles]\nshape = \"capsule\"\n[protocol]\nrecycle = true").unwrap();
    bad.insert("seed".into(), 1.into());
    assert!(FlodexConfig::from_table(&bad).unwrap_err().to_string().contains("protocol.recycle"));
}
