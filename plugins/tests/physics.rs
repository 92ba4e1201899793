//! Contact physics against analytic results.

mod common;
use common::*;
use demcal_core::math::Vec3;
use demcal_core::scene::SceneBuilder;
use demcal_core::timestep::{hertz_contact_time, hertz_peak_overlap};

const E_STAR: f64 = 1e7;
const R: f64 = 1e-3;

fn mass(r: f64) -> f64 {
    1000.0 * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3)
}

/// Two equal spheres approach head-on at relative speed `v`; returns (contact time, peak
/// overlap, rebound speed over approach speed).
fn head_on(restitution: f64, v: f64, damping: &str, steps_per_contact: f64) -> (f64, f64, f64) {
    let reg = registry();
    let m_star = mass(R) / 2.0;
    let tc = hertz_contact_time(m_star, R / 2.0, E_STAR, v);
    let dt = tc / steps_per_contact;
    let spec = contact(&reg, &format!("type = \"hertz_mindlin\"\ndamping = \"{damping}\""));
    let mut sim = SceneBuilder::new(open_box(0.1))
        .material(material("m", E_STAR, restitution, 0.3))
        .contact(spec)
        .settings(settings(dt, 1e-4, Vec3::zeros()))
        .build(&reg)
        .unwrap();
    let gap = 1e-6;
    sphere(&mut sim, Vec3::new(-R - gap, 0.0, 0.0), Vec3::new(0.5 * v, 0.0, 0.0), R, false);
    sphere(&mut sim, Vec3::new(R + gap, 0.0, 0.0), Vec3::new(-0.5 * v, 0.0, 0.0), R, false);
    let (mut t_start, mut t_end, mut peak) = (None, None, 0.0f64);
    for _ in 0..(20.0 * steps_per_contact) as usize {
        sim.step().unwrap();
        let p = sim.particles();
        let overlap = 2.0 * R - (p.position[1] - p.position[0]).norm();
        peak = peak.max(overlap);
        if overlap > 0.0 && t_start.is_none() {
            // Interpolate the touching instant within the step.
            let vrel = (p.velocity[0] - p.velocity[1]).x;
            t_start = Some(sim.time() - overlap / vrel);
        }
        if overlap <= 0.0 && t_start.is_some() && t_end.is_none() {
            let vrel = (p.velocity[1] - p.velocity[0]).x;
            t_end = Some(sim.time() + overlap / vrel);
            break;
        }
    }
    let p = sim.particles();
    let rebound = (p.velocity[1] - p.velocity[0]).x / v;
    (t_end.unwrap() - t_start.unwrap(), peak, rebound)
}

#[test]
fn hertz_contact_time_and_peak_overlap_within_one_percent() {
    let v = 0.1;
    let (t, peak, e) = head_on(1.0, v, "none", 200.0);
    let m_star = mass(R) / 2.0;
    let tc = hertz_contact_time(m_star, R / 2.0, E_STAR, v);
    let dmax = hertz_peak_overlap(m_star, R / 2.0, E_STAR, v);
    assert!(((t - tc) / tc).abs() < 0.01, "contact time {t} vs Hertz {tc}");
    assert!(((peak - dmax) / dmax).abs() < 0.01, "peak overlap {peak} vs Hertz {dmax}");
    assert!((e - 1.0).abs() < 1e-3, "elastic rebound ratio {e}");
}

#[test]
fn tsuji_restitution_particle_particle_within_two_percent() {
    for e in [0.3, 0.6, 0.9] {
        let (_, _, measured) = head_on(e, 0.1, "tsuji", 200.0);
        assert!(((measured - e) / e).abs() < 0.02, "e = {e}: measured {measured}");
    }
}

#[test]
fn tsuji_restitution_particle_wall_within_two_percent() {
    let reg = registry();
    for e in [0.3, 0.6, 0.9] {
        let v = 0.2;
        let tc = hertz_contact_time(mass(R), R, E_STAR, v);
        let spec = contact(&reg, "type = \"hertz_mindlin\"");
        let b = SceneBuilder::new(open_box(0.1)).material(material("m", E_STAR, e, 0.3)).contact(spec).settings(settings(tc / 200.0, 1e-4, Vec3::zeros()));
        let mut sim = with_floor(b, Vec3::z(), "m").build(&reg).unwrap();
        sphere(&mut sim, Vec3::new(0.0, 0.0, R + 1e-6), Vec3::new(0.0, 0.0, -v), R, false);
        for _ in 0..4000 {
            sim.step().unwrap();
            if sim.particles().velocity[0].z > 0.0 && sim.particles().position[0].z > R + 1e-6 {
                break;
            }
        }
        let measured = sim.particles().velocity[0].z / v;
        assert!(((measured - e) / e).abs() < 0.02, "e = {e}: wall rebound {measured}");
    }
}

/// A rotation-locked sphere on a plane tilted by theta: gravity tilted instead of the plane.
fn incline(theta: f64, mu: f64) -> (f64, f64) {
    let reg = registry();
    let g = 9.81;
    let gravity = Vec3::new(g * theta.sin(), 0.0, -g * theta.cos());
    let spec = contact(&reg, "type = \"hertz_mindlin\"");
    let b = SceneBuilder::new(open_box(1.0)).material(material("m", E_STAR, 0.5, mu)).contact(spec).settings(settings(2e-6, 1e-4, gravity));
    let mut sim = with_floor(b, Vec3::z(), "m").build(&reg).unwrap();
    // Start at the static overlap so it sits still.
    let f = mass(R) * g * theta.cos();
    let delta = (3.0 * f / (4.0 * E_STAR * R.sqrt())).powf(2.0 / 3.0);
    sphere(&mut sim, Vec3::new(0.0, 0.0, R - delta), Vec3::zeros(), R, true);
    sim.run_steps(20_000).unwrap(); // 0.04 s to settle the normal oscillation and tangential spring
    let (x0, v0, t0) = (sim.particles().position[0].x, sim.particles().velocity[0].x, sim.time());
    sim.run_steps(25_000).unwrap();
    let (x1, v1, t1) = (sim.particles().position[0].x, sim.particles().velocity[0].x, sim.time());
    let _ = x0;
    ((v1 - v0) / (t1 - t0), x1 - x0)
}

#[test]
fn coulomb_incline_sticks_below_and_slides_above_the_friction_angle() {
    let mu: f64 = 0.4;
    let g = 9.81;
    // Below: tan(theta) = 0.8 mu -> at rest (creep far below the sliding distance).
    let theta = (0.8 * mu).atan();
    let (a, dx) = incline(theta, mu);
    assert!(a.abs() < 1e-3 * g && dx.abs() < 1e-7, "sticking: a = {a}, dx = {dx}");
    // Above: tan(theta) = 1.5 mu -> slides at g (sin - mu cos).
    let theta = (1.5 * mu).atan();
    let (a, _) = incline(theta, mu);
    let expected = g * (theta.sin() - mu * theta.cos());
    assert!(((a - expected) / expected).abs() < 0.01, "sliding: a = {a}, expected {expected}");
}
