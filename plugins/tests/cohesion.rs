//! Cohesive normal laws: JKR (Eq. 4.1, 4.2) against contact-models.md's test vector and the
//! analytic pull-off, its gamma = 0 limit, the hysteretic bond, and DMT.

mod common;
use common::*;
use demcal_core::contact::{ContactKinematics, NormalModel};
use demcal_core::material::PairProperties;
use demcal_core::math::Vec3;
use demcal_core::scene::SceneBuilder;
use demcal_core::walls::{WallBody, WallMotion, WallShape};
use demcal_plugins::dmt::Dmt;
use demcal_plugins::jkr::{critical_gap, Jkr};
use std::f64::consts::PI;

fn pair(e_star: f64) -> PairProperties {
    PairProperties { e_star, g_star: 0.4 * e_star, restitution: 0.5, sliding_friction: 0.3, rolling_friction: 0.0, derived: [0.0, 0.2, 0.0, 0.0] }
}

fn kin(overlap: f64, r_star: f64) -> ContactKinematics {
    ContactKinematics {
        normal: Vec3::z(),
        overlap,
        r_star,
        m_star: 1e-9,
        radius_i: 2.0 * r_star,
        radius_j: 2.0 * r_star,
        lever_i: 2.0 * r_star,
        lever_j: 2.0 * r_star,
        v_n: 0.0,
        v_t: Vec3::zeros(),
        omega_i: Vec3::zeros(),
        omega_j: Vec3::zeros(),
        mass_i: 2e-9,
        mass_j: 2e-9,
        dt: 1e-7,
    }
}

/// contact-models.md: E' = 5e6 Pa, R* = 1e-4 m, W = 0.1 J/m^2 (gamma = 0.05 in Eq. 4.1).
const TABLE: [(f64, f64, f64); 4] =
    [(6.665105e-7, 1.414048e-5, 0.0), (6.665105e-6, 2.929827e-5, 1.114450e-3), (0.0, 1.079121e-5, -4.188790e-5), (-2.645049e-7, 8.907944e-6, -4.712389e-5)];

#[test]
fn jkr_matches_the_test_vector() {
    let law = Jkr { gamma: 0.05, hysteretic: false };
    let (e, r) = (5e6, 1e-4);
    let p = pair(e);
    for (delta, a_tab, f_tab) in TABLE {
        let s = law.compute(&kin(delta, r), &p, &mut []).expect("in contact");
        // The table has 7 significant digits: half a unit of the 7th digit is 5e-7 relative;
        // the overlaps are rounded too (5e-7 relative), which moves a by less than that.
        let a_err = (s.contact_radius - a_tab).abs() / a_tab;
        println!("delta = {delta:e}: a = {:.7e} (table {a_tab:e}, rel err {a_err:.1e}), F = {:.7e} (table {f_tab:e})", s.contact_radius, s.force);
        assert!(a_err < 1e-6, "a at delta = {delta}: {} vs {a_tab}", s.contact_radius);
        // Forces: relative 1e-6 of the entry, or for the zero-force entry 1e-6 of the force scale
        // pi W R* (the rounding of the tabulated overlap alone moves F by ~1e-11 N there).
        let scale = if f_tab == 0.0 { PI * 0.1 * r } else { f_tab.abs() };
        assert!((s.force - f_tab).abs() < 1e-6 * scale, "F at delta = {delta}: {} vs {f_tab}", s.force);
        assert_eq!(s.stiffness, 2.0 * e * s.contact_radius, "S_n = 2 E' a");
        assert_eq!(s.pull_off, 3.0 * PI * 0.05 * r, "pull-off 3 pi gamma R*");
    }
    // The cut-off: delta_c = (3/4) (pi^2 W^2 R* / E'^2)^(1/3), force there -(5/6) pi W R*.
    let x = (PI * PI * 0.1 * 0.1 * r / (e * e)).cbrt();
    let dc = critical_gap(0.05, e, r);
    assert!((dc - 0.75 * x).abs() < 1e-12 * dc, "delta_c {dc} vs {}", 0.75 * x);
    let at_cut = law.compute(&kin(-dc, r), &p, &mut []).expect("acts at -delta_c");
    let expected = -5.0 / 6.0 * PI * 0.1 * r;
    // Newton converges only linearly at the double root: 1e-6 relative is what it reaches there.
    assert!((at_cut.force - expected).abs() < 1e-6 * expected.abs(), "F(-delta_c) = {} vs {expected}", at_cut.force);
    assert!(law.compute(&kin(-dc * (1.0 + 1e-9), r), &p, &mut []).is_none(), "no force beyond -delta_c");
    assert!((law.max_gap(&p, r) - dc).abs() <= 1e-15 * dc, "neighbor search must reach delta_c");
}

/// The stored energy is the integral of the force: dU/d delta = F (central differences).
#[test]
fn jkr_energy_is_the_integral_of_the_force() {
    let law = Jkr { gamma: 0.05, hysteretic: false };
    let (e, r) = (5e6, 1e-4);
    let p = pair(e);
    let dc = critical_gap(0.05, e, r);
    assert!(law.elastic_energy(&kin(-dc, r), &p, &[]).abs() < 1e-25, "zero at the cut-off");
    for delta in [-0.5 * dc, 0.0, 6.665105e-7, 6.665105e-6] {
        let h = 1e-4 * dc;
        let du = (law.elastic_energy(&kin(delta + h, r), &p, &[]) - law.elastic_energy(&kin(delta - h, r), &p, &[])) / (2.0 * h);
        let f = law.compute(&kin(delta, r), &p, &mut []).unwrap().force;
        // Central differences: O(h^2) error, ~1e-8 of the force scale pi W R* here.
        assert!((du - f).abs() < 1e-6 * PI * 0.1 * r, "dU/d delta = {du} vs F = {f} at delta = {delta}");
    }
}

#[test]
fn jkr_hysteretic_bond_forms_at_first_touch_only() {
    let (e, r) = (5e6, 1e-4);
    let p = pair(e);
    let gap = 0.5 * critical_gap(0.05, e, r);
    let edem = Jkr { gamma: 0.05, hysteretic: false };
    assert!(edem.compute(&kin(-gap, r), &p, &mut []).unwrap().force < 0.0, "non-hysteretic JKR attracts within delta_c");
    let hyst = Jkr { gamma: 0.05, hysteretic: true };
    let mut h = [0.0];
    assert!(hyst.compute(&kin(-gap, r), &p, &mut h).is_none(), "no bond before touching");
    assert!(hyst.compute(&kin(1e-7, r), &p, &mut h).is_some());
    let s = hyst.compute(&kin(-gap, r), &p, &mut h).expect("bonded after touching");
    assert!(s.force < 0.0);
}

/// gamma = 0 is Hertz-Mindlin bit for bit: an oblique, spinning two-sphere impact plus a wall
/// contact with friction and damping, compared bitwise at every step.
#[test]
fn jkr_with_zero_surface_energy_is_hertz_mindlin_bitwise() {
    let reg = registry();
    let run = |contact_toml: &str| {
        let spec = contact(&reg, contact_toml);
        let b =
            SceneBuilder::new(open_box(0.05)).material(material("m", 1e7, 0.5, 0.4)).contact(spec).settings(settings(2e-7, 1e-4, Vec3::new(0.0, 0.0, -9.81)));
        let mut sim = with_floor(b, Vec3::z(), "m").build(&reg).unwrap();
        sphere(&mut sim, Vec3::new(0.0, 0.0, 1.0005e-3), Vec3::new(0.05, 0.0, -0.1), 1e-3, false);
        sphere(&mut sim, Vec3::new(1.5e-3, 2e-4, 2.6e-3), Vec3::new(-0.1, 0.02, -0.2), 1e-3, false);
        sim.particles_mut().angular_velocity[1] = Vec3::new(5.0, -20.0, 3.0);
        let mut trace = Vec::new();
        for _ in 0..20 {
            sim.run_steps(500).unwrap();
            let p = sim.particles();
            for i in 0..2 {
                for v in [p.position[i], p.velocity[i], p.angular_velocity[i], p.force[i], p.torque[i]] {
                    trace.extend(v.iter().map(|x| x.to_bits()));
                }
            }
        }
        let (active, _) = sim.contact_counts();
        (trace, active, sim.state.rebuilds)
    };
    let hm = run("type = \"hertz_mindlin\"");
    let jkr0 = run("type = \"hertz_mindlin_jkr\"\nsurface_energy_j_m2 = 0.0");
    assert!(hm.0.iter().zip(&jkr0.0).all(|(a, b)| a == b), "JKR with gamma = 0 must reproduce Hertz-Mindlin bitwise");
    assert_eq!(hm.0.len(), jkr0.0.len());
    assert_eq!((hm.1, hm.2), (jkr0.1, jkr0.2));
}

/// Quasi-static, force-controlled pull-off with damping off: a sphere stuck under a ceiling
/// while its weight grows slowly; it comes off when the load reaches 3 pi gamma R* (R* = R for a
/// wall).
#[test]
fn jkr_quasi_static_pull_off_is_three_pi_gamma_r() {
    const DT: f64 = 2.5e-7;
    let reg = registry();
    let (e, r, gamma) = (5e6, 1e-4, 0.05);
    let spec = contact(&reg, "normal = { type = \"jkr\", surface_energy_j_m2 = 0.05 }\ndamping = \"none\"\ntangential = \"mindlin\"");
    let b = SceneBuilder::new(open_box(0.01)).material(material("m", e, 0.5, 0.3)).contact(spec).settings(settings(DT, 1e-5, Vec3::zeros()));
    let mut sim = b.wall(WallBody::new("ceiling", WallMotion::Fixed), vec![(WallShape::infinite_plane(-Vec3::z()), Vec3::zeros(), "m")]).build(&reg).unwrap();
    // Start at the zero-force overlap delta0 = a0^2 / (3 R*), a0^3 = 9 pi W R*^2 / (2 E').
    let w = 2.0 * gamma;
    let a0 = (9.0 * PI * w * r * r / (2.0 * e)).cbrt();
    let delta0 = a0 * a0 / (3.0 * r);
    sphere(&mut sim, Vec3::new(0.0, 0.0, -(r - delta0)), Vec3::zeros(), r, true);
    let m = sim.particles().mass[0];
    let pull_off = 3.0 * PI * gamma * r;
    // Load ramp: 0 to 1.2 F_po over 0.05 s, about 1200 periods of the contact oscillation
    // (2 pi sqrt(m / (2 E' a0)) ~ 4e-5 s, 160 steps each), so the ramp excites a force
    // oscillation of order F_po / (omega T) ~ 1e-4 F_po.
    let ramp = 0.05;
    let steps = (1.2 * ramp / DT) as u64;
    let mut detach_load = None;
    for _ in 0..steps {
        let load = 1.2 * pull_off * (sim.time() / ramp).min(1.0);
        sim.state.settings.gravity = Vec3::new(0.0, 0.0, -load / m);
        sim.step().unwrap();
        if sim.state.wall_outputs.iter().all(|o| o.is_none()) {
            detach_load = Some(load);
            break;
        }
    }
    let load = detach_load.expect("the sphere must come off below 1.2 F_po");
    let err = (load - pull_off) / pull_off;
    println!("JKR pull-off: load at detachment {load:.6e} N, 3 pi gamma R* = {pull_off:.6e} N, rel err {err:+.2e}");
    // Within 1%: the conventions in use (3 and 1.5 pi gamma R*) differ twofold. The load keeps growing while the sphere escapes from the
    // fold (F = -F_po) to -delta_c, so the detachment load exceeds F_po by a delay that scales
    // as the ramp rate^(2/3): +0.55% at a 0.02 s ramp, +0.3% at this one.
    assert!(err.abs() < 0.01, "pull-off {load} vs 3 pi gamma R* = {pull_off} ({err:+.3e})");
    // And the other convention (1.5 pi gamma R*) is clearly excluded.
    assert!(load > 1.9 * 1.5 * PI * gamma * r);
}

#[test]
fn dmt_pull_off_and_zero_surface_energy() {
    let (e, r) = (5e6, 1e-4);
    let p = pair(e);
    let law = Dmt { gamma: 0.05, cutoff: 1e-9 };
    let s = law.compute(&kin(0.0, r), &p, &mut []).unwrap();
    assert_eq!(s.force, -4.0 * PI * 0.05 * r, "DMT pull-off 2 pi W R* = 4 pi gamma R*");
    assert!(law.compute(&kin(-0.5e-9, r), &p, &mut []).is_some(), "acts out to the cut-off");
    assert!(law.compute(&kin(-1.5e-9, r), &p, &mut []).is_none(), "not beyond the cut-off");
    let hertz = demcal_plugins::hertz::Hertz;
    let zero = Dmt { gamma: 0.0, cutoff: 1e-9 };
    for d in [1e-8, 3e-7, 2e-6] {
        assert_eq!(zero.compute(&kin(d, r), &p, &mut []), hertz.compute(&kin(d, r), &p, &mut []), "gamma = 0 is Hertz");
    }
    assert!(zero.compute(&kin(-1e-10, r), &p, &mut []).is_none());
}
