//! EEPA (Thakur et al. 2014) and the linear hysteretic spring (Walton and Braun) on single
//! contacts: the analytic branches of load-unload-reload loops, continuity at each switch, the
//! loop area, the Hertz limit, the square-root growth of the largest adhesive force with the
//! plastic overlap, and two-particle runs through the engine.

mod common;
use common::*;
use demcal_core::contact::{ContactKinematics, NormalModel};
use demcal_core::material::PairProperties;
use demcal_core::math::Vec3;
use demcal_core::scene::SceneBuilder;
use demcal_core::simulation::Simulation;
use demcal_plugins::eepa::{intersection_radius, linear_hysteretic, Branch, Eepa};
use std::f64::consts::PI;

const E: f64 = 1e7;
/// Two equal spheres of radius R = 2 R*.
const R_STAR: f64 = 5e-5;

fn pair() -> PairProperties {
    PairProperties { e_star: E, g_star: 0.4 * E, restitution: 0.5, sliding_friction: 0.3, rolling_friction: 0.0, derived: [0.0, 0.2, 0.0, 0.0] }
}

fn kin(overlap: f64) -> ContactKinematics {
    ContactKinematics {
        normal: Vec3::z(),
        overlap,
        r_star: R_STAR,
        m_star: 1e-9,
        radius_i: 2.0 * R_STAR,
        radius_j: 2.0 * R_STAR,
        lever_i: 2.0 * R_STAR,
        lever_j: 2.0 * R_STAR,
        v_n: 0.0,
        v_t: Vec3::zeros(),
        omega_i: Vec3::zeros(),
        omega_j: Vec3::zeros(),
        mass_i: 2e-9,
        mass_j: 2e-9,
        dt: 1e-9,
    }
}

fn law(gamma: f64, lambda_p: f64, f0: f64) -> Eepa {
    Eepa { surface_energy: gamma, plasticity_ratio: lambda_p, exponent: 1.5, adhesion_exponent: 1.5, constant_pull_off: f0, coulomb_includes_adhesion: true }
}

/// The overlap path through `waypoints` in steps of `h` (linear between waypoints).
fn path(waypoints: &[f64], h: f64) -> Vec<f64> {
    let mut out = vec![waypoints[0]];
    for w in waypoints.windows(2) {
        let n = ((w[1] - w[0]).abs() / h).ceil().max(1.0) as usize;
        out.extend((1..=n).map(|k| w[0] + (w[1] - w[0]) * k as f64 / n as f64));
    }
    out
}

/// The segment index of every point of `path(waypoints, h)`.
fn segments(waypoints: &[f64], h: f64) -> Vec<usize> {
    let mut out = vec![0];
    for (k, w) in waypoints.windows(2).enumerate() {
        let n = ((w[1] - w[0]).abs() / h).ceil().max(1.0) as usize;
        out.extend(std::iter::repeat_n(k, n));
    }
    out
}

/// Drives the law along `deltas`; returns (delta, force, branch) while in contact.
fn drive(model: &Eepa, deltas: &[f64]) -> Vec<(f64, f64, Option<Branch>)> {
    let mut h = vec![0.0; model.history_layout().len()];
    let p = pair();
    deltas
        .iter()
        .map(|&d| {
            let branch = if d > 0.0 {
                let mut probe = h.clone();
                Some(model.evaluate(d, R_STAR, 2.0 * R_STAR, 2.0 * R_STAR, E, &mut probe).1)
            } else {
                None
            };
            match model.compute(&kin(d), &p, &mut h) {
                Some(s) => (d, s.force, branch),
                None => {
                    h.iter_mut().for_each(|x| *x = 0.0);
                    (d, 0.0, None)
                }
            }
        })
        .collect()
}

/// The analytic constants of a contact: k1, k2, and (k_adh, f_min, delta_min) for a plastic
/// overlap delta_p, written out independently of the law's code.
fn analytic(gamma: f64, lambda_p: f64, delta_p: f64) -> (f64, f64, f64, f64, f64) {
    let k1 = 4.0 / 3.0 * E * R_STAR.sqrt();
    let k2 = k1 / (1.0 - lambda_p);
    let r = 2.0 * R_STAR;
    // Two equal spheres of radius r at centre distance 2r - delta_p: a^2 = r^2 - (r - delta_p/2)^2.
    let a_p = (r * r - (r - 0.5 * delta_p).powi(2)).sqrt();
    let f_min = (1.5 * PI * gamma * a_p).min(0.5 * k2 * delta_p.powf(1.5));
    let delta_min = ((k2 * delta_p.powf(1.5) - f_min) / k2).powf(2.0 / 3.0);
    let k_adh = if f_min > 0.0 { f_min / delta_min.powf(1.5) } else { 0.0 };
    (k1, k2, k_adh, f_min, delta_min)
}

#[test]
fn intersection_radius_is_the_geometric_circle() {
    // Equal spheres: a^2 = R delta - delta^2/4 = 2 R* delta (1 - delta / (8 R*)).
    let r = 1e-4;
    for delta in [1e-9, 1e-7, 1e-5] {
        let a = intersection_radius(r, r, delta);
        let exact = (r * delta - 0.25 * delta * delta).sqrt();
        assert!((a - exact).abs() < 1e-12 * exact, "{a} vs {exact}");
        assert!((a / (2.0 * 0.5 * r * delta).sqrt() - 1.0).abs() < delta / r, "about sqrt(2 R* delta)");
    }
    // Unequal spheres by the law of cosines, and a wall.
    let (ri, rj, delta) = (1e-4, 3e-4, 2e-6);
    let d: f64 = ri + rj - delta;
    let x = (d * d + ri * ri - rj * rj) / (2.0 * d);
    let exact = (ri * ri - x * x).sqrt();
    assert!((intersection_radius(ri, rj, delta) - exact).abs() < 1e-9 * exact);
    assert!((intersection_radius(ri, f64::INFINITY, delta) - (2.0 * ri * delta - delta * delta).sqrt()).abs() < 1e-15);
    assert_eq!(intersection_radius(ri, rj, 0.0), 0.0);
}

#[test]
fn elastic_limit_is_hertz() {
    // lambda_p = 0, no adhesion: k2 = k1, delta_p = 0, every branch is (4/3) E' sqrt(R*) delta^1.5.
    let model = law(0.0, 0.0, 0.0);
    let deltas = path(&[0.0, 2e-6, 5e-7, 3e-6, 1e-8], 1e-9);
    let mut worst: f64 = 0.0;
    let mut h = [0.0; 3];
    for &d in &deltas[1..] {
        let s = model.compute(&kin(d), &pair(), &mut h).unwrap();
        let hertz = 4.0 / 3.0 * E * R_STAR.sqrt() * d.powf(1.5);
        worst = worst.max((s.force - hertz).abs() / hertz);
        let s_n = 2.0 * E * (R_STAR * d).sqrt();
        assert!((s.stiffness - s_n).abs() < 1e-12 * s_n, "S_n = 2 E' a on loading");
        assert!((s.contact_radius - (R_STAR * d).sqrt()).abs() < 1e-15, "a = sqrt(R* delta)");
        assert_eq!(s.pull_off, 0.0);
    }
    println!("lambda_p = 0, gamma = 0: largest relative deviation from Hertz over {} steps: {worst:.2e}", deltas.len());
    assert!(worst < 1e-12, "{worst}");
    assert!(model.compute(&kin(0.0), &pair(), &mut h).is_none(), "contact ends at zero overlap");
}

#[test]
fn loops_follow_the_analytic_branches_and_are_continuous() {
    let (gamma, lambda_p, f0) = (0.2, 0.5, 2e-7);
    let model = law(gamma, lambda_p, f0);
    let d1 = 2e-6;
    let (k1, k2, k_adh, f_min, delta_min) = analytic(gamma, lambda_p, lambda_p.powf(2.0 / 3.0) * d1);
    let dp1 = lambda_p.powf(2.0 / 3.0) * d1;
    // Into the adhesive branch (below delta_min), reload past the previous maximum, a partial
    // elastic unload-reload, then unload to separation.
    let d_a = 0.5 * delta_min;
    let (d2, d3, d4) = (3e-6, 2.5e-6, 3.5e-6);
    println!("k1 = {k1:.4e}, k2 = {k2:.4e} N/m^1.5; after {d1:e} m: delta_p = {dp1:.4e} m, f_min = {f_min:.4e} N at delta_min = {delta_min:.4e} m, k_adh = {k_adh:.4e}");
    assert!(f_min < 0.5 * k2 * dp1.powf(1.5), "the cap is not active here");
    let h = 2e-10;
    let deltas = path(&[0.0, d1, d_a, d2, d3, d4, 0.0], h);
    let trace = drive(&model, &deltas);

    // Expected, segment by segment, from the analytic branches.
    let f_l = |d: f64| k1 * d.powf(1.5);
    let f_u = |d: f64, dp: f64| k2 * (d.powf(1.5) - dp.powf(1.5));
    let dp_reload = (d_a.powf(1.5) + k_adh / k2 * d_a.powf(1.5)).powf(2.0 / 3.0);
    let dp2 = lambda_p.powf(2.0 / 3.0) * d4; // after the last virgin loading
    let (.., k_adh4, _, _) = analytic(gamma, lambda_p, dp2);
    let segs = segments(&[0.0, d1, d_a, d2, d3, d4, 0.0], h);
    assert_eq!(segs.len(), deltas.len());
    let mut worst: f64 = 0.0;
    let mut seen = [false; 3];
    for (&(d, f, branch), &seg) in trace.iter().zip(&segs).skip(1) {
        let expected = match seg {
            0 => -f0 + f_l(d),
            1 => -f0 + f_u(d, dp1).max(-k_adh * d.powf(1.5)),
            2 => -f0 + f_u(d, dp_reload).min(f_l(d)),
            3 => -f0 + f_u(d, lambda_p.powf(2.0 / 3.0) * d2),
            4 => -f0 + f_u(d, lambda_p.powf(2.0 / 3.0) * d2).min(f_l(d)),
            _ if d > 0.0 => -f0 + f_u(d, dp2).max(-k_adh4 * d.powf(1.5)),
            _ => 0.0,
        };
        worst = worst.max((f - expected).abs());
        if let Some(b) = branch {
            seen[b as usize] = true;
        }
    }
    let scale = f_l(d4);
    println!("largest deviation from the analytic branches: {worst:.3e} N ({:.2e} of the peak force {scale:.4e} N)", worst / scale);
    assert!(worst < 1e-10 * scale, "branches: {worst}");
    assert!(seen.iter().all(|s| *s), "all three branches visited: {seen:?}");

    // Continuity: no step changes the force by more than the steepest branch slope times the step.
    let slope = 1.5 * k2.max(k_adh).max(k_adh4) * d4.sqrt();
    let mut worst_jump: f64 = 0.0;
    for w in trace.windows(2) {
        if w[1].2.is_some() && w[0].2.is_some() {
            worst_jump = worst_jump.max((w[1].1 - w[0].1).abs() / (w[1].0 - w[0].0).abs());
        }
    }
    println!("largest |dF/d delta| between steps: {worst_jump:.4e} N/m (steepest branch slope {slope:.4e})");
    assert!(worst_jump <= 1.0001 * slope, "a jump: {worst_jump} > {slope}");

    // The largest attraction on the first unloading is f_min + |f0|, and pull_off reports it.
    let min_f = trace.iter().zip(&segs).filter(|(_, &s)| s == 1).map(|(t, _)| t.1).fold(f64::INFINITY, f64::min);
    println!("first unloading: largest attraction {:.5e} N (f_min + |f0| = {:.5e} N)", -min_f, f_min + f0);
    assert!((-min_f - (f_min + f0)).abs() < 1e-3 * (f_min + f0));
    let mut hist = [0.0; 3];
    model.compute(&kin(d1), &pair(), &mut hist).unwrap();
    let s = model.compute(&kin(0.9 * d1), &pair(), &mut hist).unwrap();
    assert!((s.pull_off - (f_min + f0)).abs() < 1e-12 * (f_min + f0), "pull_off {} vs {}", s.pull_off, f_min + f0);
    let off = Eepa { coulomb_includes_adhesion: false, ..model };
    let mut hist = [0.0; 3];
    assert_eq!(off.compute(&kin(d1), &pair(), &mut hist).unwrap().pull_off, 0.0, "switch off: mu |F_n|");
}

/// Work done on the contact over a closed path: trapezoids of F d delta.
fn loop_work(trace: &[(f64, f64, Option<Branch>)]) -> f64 {
    trace.windows(2).map(|w| 0.5 * (w[0].1 + w[1].1) * (w[1].0 - w[0].0)).sum()
}

#[test]
fn loop_area_is_the_dissipated_work() {
    let d1 = 2e-6;
    let lambda_p: f64 = 0.5;
    let h = 1e-10;
    // Without adhesion: W = k1 d1^2.5 / 2.5 - k2 int_{dp}^{d1} (d^1.5 - dp^1.5).
    let (k1, k2, ..) = analytic(0.0, lambda_p, 0.0);
    let dp = lambda_p.powf(2.0 / 3.0) * d1;
    let exact = k1 * d1.powf(2.5) / 2.5 - k2 * ((d1.powf(2.5) - dp.powf(2.5)) / 2.5 - dp.powf(1.5) * (d1 - dp));
    let w = loop_work(&drive(&law(0.0, lambda_p, 0.0), &path(&[0.0, d1, 0.0], h)));
    println!("no adhesion: loop area {w:.6e} J, analytic {exact:.6e} J (elastic work {:.4e} J)", k1 * d1.powf(2.5) / 2.5);
    assert!(w > 0.0 && (w - exact).abs() < 1e-6 * exact, "{w} vs {exact}");
    // With adhesion the loop encloses the tensile part too: larger.
    let w_adh = loop_work(&drive(&law(0.2, lambda_p, 0.0), &path(&[0.0, d1, 0.0], h)));
    println!("gamma = 0.2 J/m^2: loop area {w_adh:.6e} J");
    assert!(w_adh > w);
    // The linear hysteretic spring: W = lambda_p k1 d1^2 / 2.
    let lin = linear_hysteretic(lambda_p);
    let k1_lin = 2.0 * E * R_STAR;
    let w_lin = loop_work(&drive(&lin, &path(&[0.0, d1, 0.0], h)));
    let exact_lin = 0.5 * lambda_p * k1_lin * d1 * d1;
    println!("linear_hysteretic: loop area {w_lin:.6e} J, analytic {exact_lin:.6e} J");
    assert!((w_lin - exact_lin).abs() < 1e-6 * exact_lin);
}

#[test]
fn largest_adhesive_force_grows_as_the_square_root_of_the_plastic_overlap() {
    let (gamma, lambda_p) = (0.1, 0.5);
    let model = law(gamma, lambda_p, 0.0);
    let preloads = [3e-7, 6e-7, 1.2e-6, 2.4e-6, 4.8e-6];
    let mut points = Vec::new();
    for &d in &preloads {
        // 200000 steps per unloading: the kink at delta_min is resolved to ~1e-5 of f_min.
        let trace = drive(&model, &path(&[0.0, d, 0.0], d / 200_000.0));
        let f_adh = -trace.iter().map(|t| t.1).fold(f64::INFINITY, f64::min);
        let dp = lambda_p.powf(2.0 / 3.0) * d;
        let (.., f_min, _) = analytic(gamma, lambda_p, dp);
        println!("preload {d:.2e} m: delta_p = {dp:.3e} m, largest attraction {f_adh:.5e} N (f_min {f_min:.5e} N)");
        assert!((f_adh - f_min).abs() < 1e-4 * f_min);
        points.push((dp.ln(), f_adh.ln()));
    }
    let n = points.len() as f64;
    let (mx, my) = (points.iter().map(|p| p.0).sum::<f64>() / n, points.iter().map(|p| p.1).sum::<f64>() / n);
    let slope = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>() / points.iter().map(|p| (p.0 - mx).powi(2)).sum::<f64>();
    // The tolerance: a_p^2 = 2 R* delta_p (1 - delta_p / (8 R*)) lowers the local slope by
    // about delta_p / (16 R*) <= 4e-3 at the largest preload (delta_p = 3e-6 m, R* = 5e-5 m);
    // the step resolution adds < 1e-4. 0.01 covers both with margin and would still fail a
    // law whose adhesion did not depend on the preload (slope 0) or followed a (slope 1).
    println!("log-log slope of the largest attraction against delta_p: {slope:.5} (expected 0.5)");
    assert!((slope - 0.5).abs() < 0.01, "{slope}");
}

/// Two equal spheres head on, no dashpot: the linear hysteretic spring rebounds with
/// e = sqrt(1 - lambda_p).
fn head_on(normal: &str, damping: &str, v: f64, dt: f64, steps: usize) -> (Simulation, Vec<(f64, f64)>) {
    let reg = registry();
    let spec = contact(&reg, &format!("normal = {normal}\ndamping = \"{damping}\"\ntangential = \"none\""));
    let mut sim =
        SceneBuilder::new(open_box(0.01)).material(material("m", E, 0.5, 0.3)).contact(spec).settings(settings(dt, 1e-5, Vec3::zeros())).build(&reg).unwrap();
    let r = 2.0 * R_STAR;
    sphere(&mut sim, Vec3::new(-r - 1e-7, 0.0, 0.0), Vec3::new(v, 0.0, 0.0), r, true);
    sphere(&mut sim, Vec3::new(r + 1e-7, 0.0, 0.0), Vec3::new(-v, 0.0, 0.0), r, true);
    let mut rec = Vec::new();
    for _ in 0..steps {
        sim.step().unwrap();
        if let Some(o) = sim.pair_output(0) {
            let p = sim.particles();
            let overlap = 2.0 * r - (p.position[1] - p.position[0]).norm();
            rec.push((overlap, o.normal_force));
        }
    }
    (sim, rec)
}

#[test]
fn two_particle_runs() {
    // Linear hysteretic: k1 = 2 E' R* = 1000 N/m, m* = 2.1e-9 kg, loading time ~2.3e-6 s.
    let (v, dt) = (0.1, 1e-9);
    for lambda_p in [0.3f64, 0.6] {
        let (sim, rec) = head_on(&format!("{{ type = \"linear_hysteretic\", plasticity_ratio = {lambda_p} }}"), "none", v, dt, 12_000);
        let e = (sim.particles().velocity[1].x - sim.particles().velocity[0].x) / (2.0 * v);
        let expected = (1.0 - lambda_p).sqrt();
        println!("linear_hysteretic lambda_p = {lambda_p}: restitution {e:.5} (sqrt(1 - lambda_p) = {expected:.5}), {} contact steps", rec.len());
        assert!((e - expected).abs() < 2e-3, "{e} vs {expected}");
        assert!(rec.iter().all(|r| r.1 >= 0.0), "never tensile");
    }
    // EEPA through the engine: the recorded (overlap, force) replayed through the law agrees.
    let (gamma, lambda_p) = (0.2, 0.5f64);
    let (sim, rec) = head_on(
        &format!("{{ type = \"eepa\", surface_energy_j_m2 = {gamma}, plasticity_ratio = {lambda_p}, constant_pull_off_n = 1e-7 }}"),
        "none",
        0.05,
        dt,
        60_000,
    );
    assert!(sim.pair_output(0).is_none(), "separated by the end of the run");
    let model = law(gamma, lambda_p, 1e-7);
    let mut h = [0.0; 3];
    let mut worst: f64 = 0.0;
    let mut peak: f64 = 0.0;
    let mut branches = [false; 3];
    for &(overlap, force) in &rec {
        let mut probe = h;
        branches[model.evaluate(overlap, R_STAR, 2.0 * R_STAR, 2.0 * R_STAR, E, &mut probe).1 as usize] = true;
        let s = model.compute(&kin(overlap), &pair(), &mut h).unwrap();
        worst = worst.max((s.force - force).abs());
        peak = peak.max(force.abs());
    }
    let e = (sim.particles().velocity[1].x - sim.particles().velocity[0].x) / (2.0 * 0.05);
    println!(
        "eepa head-on at 2 x 0.05 m/s: {} contact steps, peak {peak:.4e} N, replay deviation {worst:.2e} N, branches {branches:?}, restitution {e:.4}",
        rec.len()
    );
    // The overlap recomputed from positions differs from the engine's by rounding (~1e-20 m).
    assert!(worst < 1e-9 * peak, "{worst}");
    assert!(branches.iter().all(|b| *b), "the run visits all three branches: {branches:?}");
    assert!(e > 0.0 && e < (1.0 - lambda_p).sqrt(), "plasticity and adhesion dissipate: e = {e}");

    // With a dashpot the rebound is slower still.
    let (sim_d, _) = head_on(&format!("{{ type = \"linear_hysteretic\", plasticity_ratio = {lambda_p} }}"), "linear_viscous", v, dt, 12_000);
    let e_d = (sim_d.particles().velocity[1].x - sim_d.particles().velocity[0].x) / (2.0 * v);
    println!("linear_hysteretic + linear_viscous (e = 0.5): restitution {e_d:.4}");
    assert!(e_d < (1.0 - lambda_p).sqrt() - 0.05 && e_d > 0.0);
}

#[test]
fn registered_names_and_presets() {
    let reg = registry();
    let spec = contact(&reg, "type = \"hertz_mindlin_eepa\"\nplasticity_ratio = 0.4\nsurface_energy_j_m2 = 0.1\nstiffness_multiplier = 0.5");
    assert_eq!(spec.label(), "eepa+tsuji+mindlin_scaled");
    reg.build_contact(&spec).unwrap();
    let spec = contact(&reg, "type = \"walton_braun\"\nplasticity_ratio = 0.4");
    assert_eq!(spec.label(), "linear_hysteretic+linear_viscous+linear_history");
    let bad = reg.resolve_contact(&"type = \"hertz_mindlin_eepa\"\nplasticity_ratio = 1.0".parse().unwrap());
    assert!(bad.is_err(), "lambda_p = 1 is refused");
    let spec = contact(&reg, "type = \"hertz_mindlin_eepa\"\nexponent = 1.2");
    assert!(reg.build_contact(&spec).is_err(), "n must be 1 or 1.5");
}

/// The stored energy is what unloading gives back: dU/d delta = F along the unloading line and
/// the adhesive branch (history held at the state after loading), and Hertz's for lambda_p = 0.
#[test]
fn recoverable_energy_is_the_integral_of_the_unloading_force() {
    let model = law(0.2, 0.5, 2e-7);
    let d1 = 2e-6;
    let mut h = [0.0; 3];
    for d in path(&[0.0, d1], 1e-9).into_iter().skip(1) {
        model.compute(&kin(d), &pair(), &mut h).unwrap();
    }
    let (.., delta_min) = analytic(0.2, 0.5, 0.5f64.powf(2.0 / 3.0) * d1);
    let mut worst: f64 = 0.0;
    for frac in [0.99, 0.9, 0.75, 0.65, 0.5, 0.3, 0.1] {
        let d = frac * d1;
        let eps = 1e-6 * d;
        let u = |x: f64| model.elastic_energy(&kin(x), &pair(), &h);
        let du = (u(d + eps) - u(d - eps)) / (2.0 * eps);
        let mut probe = h;
        let f = model.compute(&kin(d), &pair(), &mut probe).unwrap().force;
        println!("delta = {d:.3e} m ({}): dU/d delta = {du:.6e} N, F = {f:.6e} N", if d > delta_min { "unloading line" } else { "adhesive" });
        worst = worst.max((du - f).abs());
    }
    let scale = 4.0 / 3.0 * E * R_STAR.sqrt() * d1.powf(1.5);
    assert!(worst < 1e-6 * scale, "{worst}");
    assert_eq!(model.elastic_energy(&kin(0.0), &pair(), &h), 0.0);
    // Hertz: (8/15) E' sqrt(R*) delta^(5/2).
    let hertz = law(0.0, 0.0, 0.0);
    let mut h = [0.0; 3];
    hertz.compute(&kin(1e-6), &pair(), &mut h).unwrap();
    let u = hertz.elastic_energy(&kin(1e-6), &pair(), &h);
    let exact = 8.0 / 15.0 * E * R_STAR.sqrt() * 1e-6f64.powf(2.5);
    assert!((u - exact).abs() < 1e-12 * exact, "{u} vs {exact}");
}
