//! Rolling resistance: type A (constant torque, Eq. 4.12 in EDEM's form) and type C (EPSD, Ai et
//! al. 2011) on a sphere on a plane.

mod common;
use common::*;
use demcal_core::contact::{ContactKinematics, NormalState, RollingInput, RollingModel};
use demcal_core::material::{Material, PairProperties};
use demcal_core::math::Vec3;
use demcal_core::scene::SceneBuilder;
use demcal_core::simulation::Simulation;

const R: f64 = 1e-3;
const E_STAR: f64 = 1e9;
const MU_R: f64 = 0.1;
const G: f64 = 9.81;
const DT: f64 = 1e-6;

fn rolling_material() -> Material {
    Material { rolling_friction: MU_R, ..material("m", E_STAR, 0.5, 0.5) }
}

/// A sphere resting on a floor at its static overlap (E' = 1e9 Pa: overlap 1e-3 R, so the lever
/// R - delta is R within 0.1%), with the given rolling law, velocity and angular velocity.
fn sphere_on_floor(rolling: &str, v: Vec3, w: Vec3) -> Simulation {
    let reg = registry();
    let spec = contact(&reg, &format!("type = \"hertz_mindlin\"\nrolling = {{ type = \"{rolling}\" }}"));
    let b = SceneBuilder::new(open_box(1.0)).material(rolling_material()).contact(spec).settings(settings(DT, 1e-4, Vec3::new(0.0, 0.0, -G)));
    let mut sim = with_floor(b, Vec3::z(), "m").build(&reg).unwrap();
    let m = 1000.0 * 4.0 / 3.0 * std::f64::consts::PI * R.powi(3);
    let delta = (3.0 * m * G / (4.0 * E_STAR * R.sqrt())).powf(2.0 / 3.0);
    sphere(&mut sim, Vec3::new(0.0, 0.0, R - delta), v, R, false);
    sim.particles_mut().angular_velocity[0] = w;
    sim
}

/// Rolling without slip in +x: omega = (0, v/R, 0).
fn rolling_deceleration(law: &str) -> f64 {
    let v0 = 0.1;
    let mut sim = sphere_on_floor(law, Vec3::new(v0, 0.0, 0.0), Vec3::new(0.0, v0 / R, 0.0));
    sim.run_for(0.005, |_| {}).unwrap(); // let the start-up transient of the springs pass
    let (t0, x0) = (sim.time(), sim.particles().velocity[0].x);
    // Least-squares slope of v(t) over 0.08 s (v falls from ~0.1 to ~0.04 m/s).
    let (mut st, mut sv, mut stt, mut stv, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0);
    sim.run_for(0.08, |s| {
        let (t, v) = (s.time() - t0, s.particles().velocity[0].x);
        st += t;
        sv += v;
        stt += t * t;
        stv += t * v;
        n += 1.0;
    })
    .unwrap();
    let _ = x0;
    let p = sim.particles();
    let slip = p.velocity[0].x - p.angular_velocity[0].y * R;
    assert!(slip.abs() < 1e-3 * p.velocity[0].x.abs(), "{law}: the sphere must roll without slipping (slip {slip})");
    -(n * stv - st * sv) / (n * stt - st * st)
}

#[test]
fn type_a_rolling_sphere_decelerates_at_five_sevenths_mu_r_g() {
    let expected = 5.0 / 7.0 * MU_R * G;
    let a = rolling_deceleration("constant_torque");
    let err = (a - expected) / expected;
    println!("type A: deceleration {a:.5} m/s^2, (5/7) mu_r g = {expected:.5}, rel err {err:+.2e}");
    // 2%, within the spread of measured rolling decelerations; the lever R - delta and the tangential spring's transients are
    // below 0.2% here.
    assert!(err.abs() < 0.02, "type A deceleration {a} vs {expected}");
}

#[test]
fn type_c_rolling_sphere_at_its_limit_decelerates_alike() {
    // Rolling steadily, the EPSD spring sits at its limit mu_r R* |F_n|: the same torque as type A.
    let expected = 5.0 / 7.0 * MU_R * G;
    let a = rolling_deceleration("epsd");
    let err = (a - expected) / expected;
    println!("type C: deceleration {a:.5} m/s^2, (5/7) mu_r g = {expected:.5}, rel err {err:+.2e}");
    assert!(err.abs() < 0.02, "type C deceleration {a} vs {expected}");
}

/// Over the last `window` seconds of `total`: sign reversals between consecutive steps of the
/// angular velocity omega_y and of the contact torque on the sphere, counted only where both
/// values exceed their floor, and the largest |omega_y|.
fn at_rest(law: &str, total: f64, window: f64, w_floor: f64, t_floor: f64) -> (usize, usize, f64) {
    // At rest, disturbed by a tiny spin (as any sphere in a packing is).
    let mut sim = sphere_on_floor(law, Vec3::zeros(), Vec3::new(0.0, 1e-2, 0.0));
    sim.run_for(total - window, |_| {}).unwrap();
    let (mut w_rev, mut t_rev, mut max_w, mut last_w, mut last_t) = (0usize, 0usize, 0.0f64, 0.0f64, 0.0f64);
    sim.run_for(window, |s| {
        let (w, t) = (s.particles().angular_velocity[0].y, s.particles().torque[0].y);
        max_w = max_w.max(w.abs());
        if w.abs() > w_floor && last_w.abs() > w_floor && w.signum() != last_w.signum() {
            w_rev += 1;
        }
        if t.abs() > t_floor && last_t.abs() > t_floor && t.signum() != last_t.signum() {
            t_rev += 1;
        }
        (last_w, last_t) = (w, t);
    })
    .unwrap();
    (w_rev, t_rev, max_w)
}

#[test]
fn at_rest_type_a_chatters_and_type_c_settles() {
    let m = 1000.0 * 4.0 / 3.0 * std::f64::consts::PI * R.powi(3);
    // Floors: 1e-6 rad/s, and 1e-3 of the type-A torque mu_r m g R.
    let (total, window, w_floor, t_floor) = (0.03, 0.01, 1e-6, 1e-3 * MU_R * m * G * R);
    let (w_a, t_a, max_a) = at_rest("constant_torque", total, window, w_floor, t_floor);
    let (w_c, t_c, max_c) = at_rest("epsd", total, window, w_floor, t_floor);
    println!("last {window} s ({} steps): type A: {w_a} omega and {t_a} torque sign reversals, max |omega| {max_a:.2e} rad/s; type C: {w_c} and {t_c}, max |omega| {max_c:.2e} rad/s", (window / DT).round());
    // Type A flips its full torque mu_r m g R whenever the angular velocity it sees (the
    // mid-step one, kicked by mu_r g dt / (0.8 R) ~ 1e-3 rad/s per half step) changes sign: the
    // torque chatters at every step and the sphere never comes to rest (it creeps on).
    assert!(t_a >= 5_000, "type A should chatter: {t_a} torque reversals in {} steps", (window / DT).round());
    assert!(max_a > 10.0 * w_floor, "type A does not settle: max |omega| {max_a}");
    // Type C: below 1e-6 rad/s throughout the window (after 0.02 s, ~90 decay times
    // 1 / (eta_r omega_r) of the rolling dashpot), and no reversals of omega or torque.
    assert!(max_c < w_floor, "type C should settle: max |omega| {max_c}");
    assert!(w_c == 0 && t_c == 0, "type C: no sustained sign reversals ({w_c} of omega, {t_c} of the torque)");
}

#[test]
fn rolling_limits_read_the_repulsive_normal_force() {
    let kin = ContactKinematics {
        normal: Vec3::z(),
        overlap: 1e-6,
        r_star: R,
        m_star: 1e-6,
        radius_i: R,
        radius_j: f64::INFINITY,
        lever_i: R,
        lever_j: f64::INFINITY,
        v_n: 0.0,
        v_t: Vec3::zeros(),
        omega_i: Vec3::new(0.0, 3.0, 0.0),
        omega_j: Vec3::zeros(),
        mass_i: 1e-6,
        mass_j: f64::INFINITY,
        dt: DT,
    };
    let pair =
        PairProperties { e_star: E_STAR, g_star: 0.4 * E_STAR, restitution: 0.5, sliding_friction: 0.5, rolling_friction: MU_R, derived: [0.0, 0.2, 0.0, 0.0] };
    let normal = NormalState { force: -1e-4, contact_radius: 1e-5, stiffness: 100.0, pull_off: 3e-4 };
    // Cohesive contact: F_n = -1e-4 N but |F_n + 2 F_po| = 5e-4 N limits the torque.
    let input = RollingInput { kin: &kin, pair: &pair, normal: &normal, normal_force: -1e-4, limit_normal_force: 5e-4 };
    let (ti, tj) = demcal_plugins::rolling::ConstantTorque { relative: false }.compute(&input, &mut []);
    assert!((ti.y + MU_R * 5e-4 * R).abs() < 1e-18 && ti.x == 0.0 && tj == Vec3::zeros(), "type A torque {ti:?}");
    let epsd = demcal_plugins::rolling::Epsd { damping_ratio: 0.3 };
    let mut h = [0.0; 3];
    for _ in 0..100_000 {
        epsd.compute(&input, &mut h);
    }
    let spring = Vec3::new(h[0], h[1], h[2]).norm();
    assert!((spring - MU_R * R * 5e-4).abs() < 1e-15, "type C spring capped at mu_r R* |F_n + 2 F_po|: {spring}");
}
