//! Rigid clumps of glued spheres: exact union properties, free flight, coming to rest.

mod common;
use common::*;
use demcal_core::clump::{union_properties, ClumpShape, ClumpSpec, ClumpSphere};
use demcal_core::material::Material;
use demcal_core::math::{Quat, Vec3};
use demcal_core::scene::SceneBuilder;
use demcal_core::simulation::Simulation;
use std::f64::consts::PI;

/// Exact union of equal spheres (radius r) in a row along z with no gaps, by antiderivatives:
/// the profile at z is that of the nearest centre, rho^2 = r^2 - (z - z_k)^2, over the slab
/// between the midplanes to its neighbours. Returns (volume, centroid z, I_axial, I_perp) per
/// unit density.
fn exact_equal_row(r: f64, zs: &[f64]) -> (f64, f64, f64, f64) {
    let n = zs.len();
    let slab = |k: usize| {
        let lo = if k == 0 { zs[0] - r } else { 0.5 * (zs[k - 1] + zs[k]) };
        let hi = if k == n - 1 { zs[n - 1] + r } else { 0.5 * (zs[k] + zs[k + 1]) };
        (lo - zs[k], hi - zs[k]) // in t = z - z_k
    };
    let sum = |f: &dyn Fn(usize, f64) -> f64| {
        (0..n)
            .map(|k| {
                let (a, b) = slab(k);
                f(k, b) - f(k, a)
            })
            .sum::<f64>()
    };
    let i0 = sum(&|_, t| r * r * t - t.powi(3) / 3.0);
    let i1 = sum(&|k, t| r * r * t * t / 2.0 - t.powi(4) / 4.0 + zs[k] * (r * r * t - t.powi(3) / 3.0));
    let zc = i1 / i0;
    let i4 = sum(&|_, t| r.powi(4) * t - 2.0 * r * r * t.powi(3) / 3.0 + t.powi(5) / 5.0);
    let i2c = sum(&|k, t| {
        let c = zs[k] - zc;
        r * r * t.powi(3) / 3.0 + c * r * r * t * t + c * c * r * r * t - t.powi(5) / 5.0 - c * t.powi(4) / 2.0 - c * c * t.powi(3) / 3.0
    });
    (PI * i0, zc, 0.5 * PI * i4, 0.25 * PI * i4 + PI * i2c)
}

fn row(r: f64, zs: &[f64]) -> Vec<ClumpSphere> {
    zs.iter().map(|&z| ClumpSphere { centre: Vec3::new(0.0, 0.0, z), radius: r }).collect()
}

#[test]
fn union_volume_and_inertia_are_exact_for_two_three_and_five_spheres() {
    let r = 1e-3;
    let cases: [(&str, Vec<f64>); 3] = [
        ("2 spheres, spacing r", vec![0.0, r]),
        ("3 spheres, spacing 1.5 r", vec![0.0, 1.5 * r, 3.0 * r]),
        ("5 spheres, A_r = 2 capsule (spacing r/2)", (0..5).map(|k| k as f64 * 0.5 * r).collect()),
    ];
    for (name, zs) in &cases {
        let (v, zc, ia, ip) = exact_equal_row(r, zs);
        let u = union_properties(&row(r, zs)).unwrap();
        let rel = |x: f64, y: f64| ((x - y) / y).abs();
        let errs = [rel(u.volume, v), rel(u.inertia_axial, ia), rel(u.inertia_perpendicular, ip), (u.centroid.z - zc).abs() / r];
        println!(
            "{name}: V = {:.6e} m^3, I_axial/rho = {:.6e}, I_perp/rho = {:.6e} m^5; rel errors V {:.1e}, I_ax {:.1e}, I_perp {:.1e}, centre {:.1e}",
            u.volume, u.inertia_axial, u.inertia_perpendicular, errs[0], errs[1], errs[2], errs[3]
        );
        // 1e-3 would do for a DEM mass property; the piecewise Gauss rule is exact, so this is rounding.
        assert!(errs.iter().all(|e| *e < 1e-3), "{name}: errors {errs:?}");
        assert!(errs.iter().all(|e| *e < 1e-10), "{name}: the integration should be exact, errors {errs:?}");
        // The tensor in the input frame: axial about z, perpendicular about x and y.
        assert!((u.inertia[(2, 2)] - u.inertia_axial).abs() < 1e-12 * ia && (u.inertia[(0, 0)] - u.inertia_perpendicular).abs() < 1e-12 * ip);
    }
    // Two spheres: also the textbook lens, V = 2 (4/3) pi r^3 - pi (4r + d)(2r - d)^2 / 12.
    let d = r;
    let lens = 2.0 * 4.0 / 3.0 * PI * r.powi(3) - PI * (4.0 * r + d) * (2.0 * r - d).powi(2) / 12.0;
    let u = union_properties(&row(r, &[0.0, d])).unwrap();
    assert!(((u.volume - lens) / lens).abs() < 1e-12, "{} vs lens {lens}", u.volume);
    // A single sphere: (4/3) pi r^3 and (2/5) m r^2 per unit density.
    let one = union_properties(&row(r, &[0.0])).unwrap();
    let v1 = 4.0 / 3.0 * PI * r.powi(3);
    assert!(((one.volume - v1) / v1).abs() < 1e-13 && ((one.inertia_axial - 0.4 * v1 * r * r) / (0.4 * v1 * r * r)).abs() < 1e-13);
}

#[test]
fn unequal_spheres_off_axis_match_a_brute_force_profile_integral() {
    // Radii 1.0, 0.6, 0.8 mm on a tilted row; compare with a 200,000-interval Simpson rule on
    // rho^2 = max_k (r_k^2 - (z - z_k)^2) (kinks make it second order: ~1e-10 relative).
    let axis = Vec3::new(1.0, 2.0, 2.0) / 3.0;
    let origin = Vec3::new(1e-3, -2e-3, 5e-4);
    let pos = [(0.0, 1.0e-3), (1.2e-3, 0.6e-3), (2.0e-3, 0.8e-3)];
    let spheres: Vec<ClumpSphere> = pos.iter().map(|&(z, r)| ClumpSphere { centre: origin + axis * z, radius: r }).collect();
    let u = union_properties(&spheres).unwrap();
    let rho2 = |z: f64| pos.iter().map(|&(zk, r)| r * r - (z - zk) * (z - zk)).fold(0.0f64, f64::max);
    let (lo, hi, n) = (-1.0e-3, 2.8e-3, 200_000);
    let simpson = |f: &dyn Fn(f64) -> f64| {
        let h = (hi - lo) / n as f64;
        (0..=n)
            .map(|k| {
                f(lo + k as f64 * h)
                    * if k == 0 || k == n {
                        1.0
                    } else if k % 2 == 1 {
                        4.0
                    } else {
                        2.0
                    }
            })
            .sum::<f64>()
            * h
            / 3.0
    };
    let v = PI * simpson(&|z| rho2(z));
    let zc = PI * simpson(&|z| rho2(z) * z) / v;
    let ia = 0.5 * PI * simpson(&|z| rho2(z).powi(2));
    let ip = simpson(&|z| 0.25 * PI * rho2(z).powi(2) + PI * rho2(z) * (z - zc).powi(2));
    let centre = origin + axis * zc;
    println!("unequal: V {:.3e} (Simpson {v:.3e}), centre error {:.1e} m", u.volume, (u.centroid - centre).norm());
    assert!(((u.volume - v) / v).abs() < 1e-6 && ((u.inertia_axial - ia) / ia).abs() < 1e-6 && ((u.inertia_perpendicular - ip) / ip).abs() < 1e-6);
    assert!((u.centroid - centre).norm() < 1e-9);
    // The tensor in the input frame has the row axis as an eigenvector.
    assert!((u.inertia * axis - axis * u.inertia_axial).norm() < 1e-9 * ia);
    // Not in a row: refused with a clear error.
    let bent = [spheres[0], spheres[1], ClumpSphere { centre: origin + Vec3::new(0.0, 0.0, 1e-3), radius: 1e-3 }];
    assert!(union_properties(&bent).unwrap_err().to_string().contains("not in a row"));
}

#[test]
fn capsule_builder_gives_the_aspect_ratio() {
    let c = ClumpShape::capsule(5, 2.0, 2e-3).unwrap();
    assert_eq!(c.spheres.len(), 5);
    assert!((c.length() / 2e-3 - 2.0).abs() < 1e-12, "A_r = length / diameter = {}", c.length() / 2e-3);
    let spacing = c.spheres[1].centre.z - c.spheres[0].centre.z;
    assert!((spacing - 0.5e-3).abs() < 1e-15, "Fig. 6.13: five spheres, spacing d/4");
    assert!(c.spheres.iter().map(|s| s.centre.z).sum::<f64>().abs() < 1e-15, "centred on its centre of mass");
    assert!(ClumpShape::capsule(2, 4.0, 1e-3).is_err(), "gaps refused");
}

fn scene(rolling_friction: f64, dt: f64) -> Simulation {
    let reg = registry();
    let spec = contact(&reg, "type = \"hertz_mindlin\"\nrolling = \"epsd\"");
    let m = Material { rolling_friction, ..material("m", 1e7, 0.3, 0.5) };
    let b = SceneBuilder::new(open_box(0.05)).material(m).contact(spec).settings(settings(dt, 2e-4, Vec3::new(0.0, 0.0, -9.81)));
    with_floor(b, Vec3::z(), "m").build(&reg).unwrap()
}

#[test]
fn falling_capsule_keeps_its_angular_momentum_in_flight_and_comes_to_rest_lying_down() {
    let dt = 1e-6;
    let mut sim = scene(0.1, dt);
    let shape = ClumpShape::capsule(5, 2.0, 2e-3).unwrap();
    let q0 = Quat::from_axis_angle(&Vec3::x_axis(), 0.7);
    let (x0, v0) = (Vec3::new(0.0, 0.0, 6e-3), Vec3::new(0.02, 0.0, 0.0));
    let spec =
        ClumpSpec { shape, position: x0, orientation: q0, velocity: v0, angular_velocity: Vec3::new(30.0, 10.0, 40.0), material: 0, rotation_locked: false };
    let id = sim.add_clump(&spec).unwrap();
    let body0 = sim.state.clumps.bodies[id].clone();
    let (l0, a0) = (body0.angular_momentum, body0.axis());
    let e_rot0 = body0.kinetic_energy() - 0.5 * body0.mass * v0.norm_squared();
    let i_perp = body0.inertia.x;
    assert_eq!(body0.inertia.x, body0.inertia.y, "a capsule is axisymmetric");
    let members = body0.members.clone();
    let g = sim.state.settings.gravity;
    // Flight: until the first wall contact.
    let (mut steps, mut max_dl, mut max_de, mut max_da, mut max_dx) = (0u64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    loop {
        sim.step().unwrap();
        if sim.state.wall_outputs.iter().any(|o| o.is_some()) {
            break;
        }
        steps += 1;
        let t = sim.time();
        let b = &sim.state.clumps.bodies[id];
        // Angular momentum about the centre, R I R^T omega.
        let l = b.inertia_world() * b.angular_velocity();
        max_dl = max_dl.max((l - l0).norm() / l0.norm());
        let e_rot = 0.5 * l.dot(&b.angular_velocity());
        max_de = max_de.max(((e_rot - e_rot0) / e_rot0).abs());
        // Free axisymmetric rotor: the axis precesses about L at Omega = |L| / I_perp. The axis
        // is measured from the member spheres' positions.
        let p = sim.particles();
        let a = (p.position[members[4] as usize] - p.position[members[0] as usize]).normalize();
        let a_pred = Quat::from_axis_angle(&nalgebra::Unit::new_normalize(l0), l0.norm() / i_perp * t) * a0;
        max_da = max_da.max((a - a_pred).norm());
        max_dx = max_dx.max((b.position - (x0 + v0 * t + 0.5 * g * t * t)).norm());
    }
    println!("flight: {steps} steps ({:.4} s); max |dL|/|L| {max_dl:.1e}, max |dE_rot|/E_rot {max_de:.1e}, axis vs free precession {max_da:.1e}, centre vs parabola {max_dx:.1e} m", steps as f64 * dt);
    assert!(steps > 10_000, "the flight must be long enough to test ({steps} steps)");
    // L is integrated exactly in flight (the NO_SQUISH drift keeps it; gravity has no torque
    // about the centre): rounding only.
    assert!(max_dl < 1e-12, "angular momentum drifted by {max_dl}");
    // The splitting's energy error is O((omega dt)^2) ~ 1e-9 and bounded.
    assert!(max_de < 1e-6, "rotational energy drifted by {max_de}");
    // Phase error of the splitting over ~1.5 turns of precession: O(t omega^3 dt^2) ~ 1e-8.
    assert!(max_da < 1e-6, "axis off the free precession by {max_da}");
    assert!(max_dx < 1e-12, "centre of mass off the parabola by {max_dx}");
    assert!(sim.state.pairs.is_empty(), "no contacts inside a body");

    // Landing and settling.
    let mut rest_time = None;
    for _ in 0..400 {
        sim.run_steps(1000).unwrap();
        let b = &sim.state.clumps.bodies[id];
        let ke = b.kinetic_energy();
        if ke < 1e-9 * body0.mass * 9.81 * 1e-3 && rest_time.is_none() {
            rest_time = Some(sim.time());
            break;
        }
    }
    let b = &sim.state.clumps.bodies[id];
    let axis_tilt = b.axis().z.abs();
    println!(
        "rest after {:?} s: KE {:.2e} J, axis z component {axis_tilt:.2e}, centre height {:.4e} m (r = 1e-3)",
        rest_time,
        b.kinetic_energy(),
        b.position.z
    );
    assert!(rest_time.is_some(), "the capsule should come to rest within 0.4 s (KE {:.2e} J)", b.kinetic_energy());
    // Lying down: both end spheres on the floor, so the axis is horizontal to within the
    // difference of their overlaps (< 1e-5 m over 2 mm).
    assert!(axis_tilt < 5e-3, "the capsule should lie down; axis z component {axis_tilt}");
    assert!((b.position.z - 1e-3).abs() < 2e-5, "centre height {} should be r minus a small overlap", b.position.z);
}

#[test]
fn clumps_are_thread_count_independent_and_checkpoint_exactly() {
    let run = |threads: usize, restore: bool| {
        let mut sim = scene(0.05, 1e-6);
        sim.set_threads(threads).unwrap();
        for k in 0..3 {
            let spec = ClumpSpec {
                shape: ClumpShape::capsule(5, 2.0, 2e-3).unwrap(),
                // A crossed stack of lying capsules, 10 um apart, falling onto each other.
                position: Vec3::new(1e-4 * k as f64, 0.0, 1.01e-3 + 2.01e-3 * k as f64),
                orientation: Quat::from_axis_angle(&Vec3::z_axis(), 0.7 * k as f64) * Quat::from_axis_angle(&Vec3::y_axis(), 0.5 * PI),
                velocity: Vec3::new(0.0, 0.0, -0.1),
                angular_velocity: Vec3::new(3.0, -4.0, 5.0 * k as f64),
                material: 0,
                rotation_locked: false,
            };
            sim.add_clump(&spec).unwrap();
        }
        let mut touched = 0;
        for _ in 0..40 {
            sim.run_steps(100).unwrap();
            touched = touched.max(sim.contact_counts().0);
        }
        if restore {
            let bytes = demcal_core::checkpoint::to_bytes(&sim.state).unwrap();
            sim = Simulation::from_state(demcal_core::checkpoint::from_bytes(&bytes).unwrap(), &registry()).unwrap();
            sim.set_threads(threads).unwrap();
        }
        sim.run_steps(4000).unwrap();
        let bits: Vec<u64> =
            sim.state.clumps.bodies.iter().flat_map(|b| b.position.iter().chain(b.angular_momentum.iter()).map(|x| x.to_bits()).collect::<Vec<_>>()).collect();
        (bits, touched)
    };
    let one = run(1, false);
    assert!(one.1 > 0, "the capsules should touch each other");
    assert_eq!(one, run(2, false), "1 and 2 threads must agree bitwise");
    assert_eq!(one, run(1, true), "a restored checkpoint must continue bitwise");
}

/// Capsules (A_r = 2, five spheres; half rotation-locked, half free) thrown into one of the
/// rigs' wall sets: the ring shear cell's finned floor with a finned lid on a servo, periodic in
/// x and y (`cell`), or the Flodex cylinder standing on its orifice plate with the stopper under
/// the hole (`flodex`). Periodic spatial sorts every 500 steps renumber the members.
fn capsule_bed_with_walls(cell: bool, threads: usize) -> Simulation {
    use demcal_core::domain::Domain;
    use demcal_core::walls::{Servo, WallBody, WallMotion, WallShape};
    use rand::Rng;
    let reg = registry();
    let l = 0.012;
    let (domain, walls) = if cell {
        let fin = Vec3::new(0.5e-3, l, 1.5e-3);
        let mut bottom = vec![(WallShape::infinite_plane(Vec3::z()), Vec3::zeros(), "m")];
        let mut top = vec![(WallShape::infinite_plane(-Vec3::z()), Vec3::new(0.5 * l, 0.5 * l, 0.03), "m")];
        for k in 0..2 {
            let x = (k as f64 + 0.5) * 0.5 * l;
            bottom.push((WallShape::Box { half: fin }, Vec3::new(x, 0.5 * l, 1.5e-3), "m"));
            top.push((WallShape::Box { half: fin }, Vec3::new((x + 0.25 * l) % l, 0.5 * l, 0.03 - 1.5e-3), "m"));
        }
        let servo = Servo::new(-Vec3::z(), 0.05, 0.5, 0.0, 0.2, 200);
        (
            Domain::new(Vec3::zeros(), Vec3::new(l, l, 0.034), [true, true, false]),
            vec![(WallBody::new("bottom", WallMotion::Fixed), bottom), (WallBody::new("top", WallMotion::Servo(servo)), top)],
        )
    } else {
        let r = 0.5 * l;
        (
            Domain::new(Vec3::new(-l, -l, -0.004), Vec3::new(l, l, 0.03), [false; 3]),
            vec![
                (
                    WallBody::new("cylinder", WallMotion::Fixed),
                    vec![(WallShape::CylinderInner { axis: Vec3::z(), radius: r, half_length: 0.015 }, Vec3::new(0.0, 0.0, 0.015), "m")],
                ),
                (
                    WallBody::new("plate", WallMotion::Fixed),
                    vec![(WallShape::OrificePlate { normal: Vec3::z(), hole_radius: 2.5e-3, outer_radius: r + 1e-3 }, Vec3::zeros(), "m")],
                ),
                (
                    WallBody::new("stopper", WallMotion::Fixed),
                    vec![(WallShape::Plane { normal: Vec3::z(), u: Vec3::x(), half_u: 3e-3, half_v: 3e-3 }, Vec3::new(0.0, 0.0, -1e-3), "m")],
                ),
            ],
        )
    };
    let mut s = settings(5e-6, 2e-4, Vec3::new(0.0, 0.0, -9.81));
    s.threads = threads;
    s.sort_every = 500;
    let mut b = SceneBuilder::new(domain).material(material("m", 1e7, 0.5, 0.5)).contact(contact(&reg, "type = \"hertz_mindlin\"")).settings(s);
    for (body, prims) in walls {
        b = b.wall(body, prims);
    }
    let mut sim = b.build(&reg).unwrap();
    let mut rng = demcal_core::insertion::seeded_rng(7);
    // A 3 x 3 x 4 lattice of capsules 4 mm apart (each reaches 2.2 mm from its centre at most).
    let origin = if cell { Vec3::new(2e-3, 2e-3, 5e-3) } else { Vec3::new(-4e-3, -4e-3, 3e-3) };
    let mut k = 0;
    for z in 0..4 {
        for y in 0..3 {
            for x in 0..3 {
                let d = 2e-3 * rng.gen_range(0.9..1.1);
                let axis = Vec3::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)).normalize();
                let spec = ClumpSpec {
                    shape: ClumpShape::capsule(5, 2.0, d).unwrap(),
                    position: origin + Vec3::new(x as f64, y as f64, z as f64) * 4.4e-3,
                    orientation: Quat::rotation_between(&Vec3::z(), &axis).unwrap(),
                    velocity: Vec3::new(rng.gen_range(-0.1..0.1), rng.gen_range(-0.1..0.1), -0.2),
                    angular_velocity: Vec3::new(rng.gen_range(-20.0..20.0), rng.gen_range(-20.0..20.0), rng.gen_range(-20.0..20.0)),
                    material: 0,
                    rotation_locked: k % 2 == 0,
                };
                sim.add_clump(&spec).unwrap();
                k += 1;
            }
        }
    }
    sim
}

/// The bits of every member sphere and every body.
fn clump_bits(sim: &Simulation) -> Vec<u64> {
    let p = sim.particles();
    let mut out: Vec<u64> =
        p.position.iter().chain(&p.velocity).chain(&p.angular_velocity).flat_map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>()).collect();
    for b in &sim.state.clumps.bodies {
        out.extend(b.position.iter().chain(b.velocity.iter()).chain(b.angular_momentum.iter()).map(|x| x.to_bits()));
        out.extend(b.orientation.coords.iter().map(|x| x.to_bits()));
    }
    out.extend(sim.state.bodies.iter().flat_map(|w| w.displacement.iter().map(|x| x.to_bits()).collect::<Vec<_>>()));
    out
}

/// The same bits on 1 and 2 threads for capsule beds in the ring shear cell's and the Flodex's
/// walls, through landing, sorts and a checkpoint restart in the middle of the run.
#[test]
fn capsule_beds_with_walls_give_the_same_bits_on_one_and_two_threads_and_across_a_restart() {
    for cell in [true, false] {
        let what = if cell { "cell" } else { "flodex" };
        let mut a = capsule_bed_with_walls(cell, 1);
        let mut b = capsule_bed_with_walls(cell, 2);
        a.run_steps(12_000).unwrap();
        b.run_steps(12_000).unwrap();
        let dir = std::env::temp_dir().join(format!("demcal-capsule-walls-{what}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("mid.ck");
        b.save_checkpoint(&path).unwrap();
        let mut c = Simulation::load_checkpoint(&path, &registry()).unwrap();
        c.set_threads(2).unwrap();
        a.run_steps(12_000).unwrap();
        b.run_steps(12_000).unwrap();
        c.run_steps(12_000).unwrap();
        std::fs::remove_dir_all(&dir).ok();
        let (pairs, walls) = (a.state.pairs.len(), a.state.wall_contacts.pairs.len());
        let h: u64 = clump_bits(&a).iter().fold(0xcbf29ce484222325u64, |h, x| (h ^ x).wrapping_mul(0x100000001b3));
        println!("{what}: {} capsules, {pairs} pair and {walls} wall contacts in reach, bits hash {h:016x}", a.state.clumps.len());
        assert!(pairs > 50 && walls > 10, "{what}: the bed must be in contact ({pairs} pairs, {walls} wall contacts in reach)");
        assert!(a.state.clumps.bodies.iter().all(|q| q.position.z > -1.5e-3), "{what}: every capsule stays in the rig");
        assert_eq!(clump_bits(&a), clump_bits(&b), "{what}: 1 and 2 threads");
        assert_eq!(clump_bits(&b), clump_bits(&c), "{what}: restarted from the checkpoint");
    }
}
