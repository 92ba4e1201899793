//! Engine behaviour: energy conservation, periodic history, wall geometry, restart and
//! thread-count determinism.

mod common;
use common::*;
use demcal_core::domain::Domain;
use demcal_core::insertion::{insert_random, seeded_rng, InsertSpec, Region, SizeDistribution};
use demcal_core::math::Vec3;
use demcal_core::scene::SceneBuilder;
use demcal_core::simulation::{PairSkipping, Simulation};
use demcal_core::timestep::hertz_contact_time;
use demcal_core::walls::{Servo, WallBody, WallMotion, WallShape};
use rand::Rng;

const E_STAR: f64 = 1e7;
const R: f64 = 1e-3;

fn mass(r: f64) -> f64 {
    1000.0 * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3)
}

#[test]
fn elastic_frictionless_gas_conserves_energy_without_drift() {
    let reg = registry();
    let l = 0.012;
    let domain = Domain::new(Vec3::zeros(), Vec3::new(l, l, l), [true; 3]);
    let vmax: f64 = 0.3;
    // dt is a fiftieth of the Hertz contact time at twice the largest speed (head-on).
    let tc = hertz_contact_time(mass(R) / 2.0, R / 2.0, E_STAR, 2.0 * vmax * 3f64.sqrt());
    let spec = contact(&reg, "normal = \"hertz\"\ndamping = \"none\"\ntangential = \"none\"");
    let mut sim = SceneBuilder::new(domain)
        .material(material("m", E_STAR, 1.0, 0.0))
        .contact(spec)
        .settings(settings(tc / 50.0, 2e-4, Vec3::zeros()))
        .build(&reg)
        .unwrap();
    let mut rng = seeded_rng(7);
    let spec = InsertSpec {
        region: Region::Box { lo: [0.0; 3], hi: [l; 3] },
        sizes: SizeDistribution::Constant { diameter: 2.0 * R },
        material: 0,
        rotation_locked: false,
        velocity: Vec3::zeros(),
    };
    let n = insert_random(&mut sim, &spec, 40, &mut rng, 1000).unwrap();
    assert_eq!(n, 40);
    for v in sim.particles_mut().velocity.iter_mut() {
        *v = Vec3::new(rng.gen_range(-vmax..vmax), rng.gen_range(-vmax..vmax), rng.gen_range(-vmax..vmax));
    }
    sim.step().unwrap();
    let e0 = sim.kinetic_energy() + sim.elastic_energy();
    let mut worst = 0.0f64;
    let (mut first, mut last) = (0.0, 0.0);
    let steps = 100_000;
    let mut contacts_seen = 0usize;
    for k in 0..steps {
        sim.step().unwrap();
        if k % 10 == 0 {
            let e = sim.kinetic_energy() + sim.elastic_energy();
            worst = worst.max(((e - e0) / e0).abs());
            if k < steps / 10 {
                first += e;
            }
            if k >= steps - steps / 10 {
                last += e;
            }
            contacts_seen += sim.contact_counts().0;
        }
    }
    assert!(contacts_seen > 1000, "the gas must collide ({contacts_seen} contact samples)");
    assert!(worst < 5e-4, "largest relative energy error {worst}");
    // No drift: the mean over the last tenth equals the mean over the first tenth.
    let drift = ((last - first) / first).abs();
    assert!(drift < 1e-4, "energy drift {drift}");
}

/// A rotation-locked sphere pushed by gravity (along +x) onto a fixed one and set sliding
/// sideways, either straddling the periodic x boundary or in the middle of the box: the
/// tangential history and every force must agree.
fn sheared_pair(straddle: bool) -> (Vec<f64>, u64) {
    let reg = registry();
    let l = 0.02;
    let domain = Domain::new(Vec3::zeros(), Vec3::new(l, l, l), [true, true, true]);
    let spec = contact(&reg, "type = \"hertz_mindlin\"");
    let mut sim = SceneBuilder::new(domain)
        .material(material("m", E_STAR, 0.5, 0.5))
        .contact(spec)
        .settings(settings(1e-6, 1e-6, Vec3::new(9.81, 0.0, 0.0)))
        .build(&reg)
        .unwrap();
    let cx = if straddle { 0.3 * R } else { 0.5 * l };
    let overlap = 1e-6;
    let a = domain.wrap(Vec3::new(cx - 2.0 * R + overlap, 0.01, 0.01));
    let b = domain.wrap(Vec3::new(cx, 0.01, 0.01));
    sphere(&mut sim, a, Vec3::new(0.0, 0.01, 0.0), R, true);
    let ib = sphere(&mut sim, b, Vec3::zeros(), R, true);
    sim.particles_mut().fixed[ib] = true;
    sim.invalidate_neighbors();
    let mut trace = Vec::new();
    for _ in 0..4000 {
        sim.step().unwrap();
        let h = sim.pair_history(0, 1).expect("pair listed");
        trace.extend_from_slice(&h[..3]);
        trace.push(sim.particles().force[0].y);
    }
    (trace, sim.state.rebuilds)
}

#[test]
fn contact_across_periodic_boundary_keeps_its_history() {
    let (straddling, rebuilds) = sheared_pair(true);
    let (centred, _) = sheared_pair(false);
    assert!(rebuilds > 3, "the list must be rebuilt during the test ({rebuilds})");
    let scale = centred.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(scale > 0.0);
    let worst = straddling.iter().zip(&centred).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    // Only the rounding of the wrapped coordinates differs.
    assert!(worst < 1e-6 * scale, "histories differ by {worst} (scale {scale})");
    // The spring built up while sliding, and the sphere came to a stop held by it.
    let last = &centred[centred.len() - 4..];
    assert!(last[1].abs() > 1e-9, "tangential spring at rest: {last:?}");
}

fn first_contact_force_direction(shape: WallShape, start: Vec3, velocity: Vec3) -> Vec3 {
    let reg = registry();
    let spec = contact(&reg, "type = \"hertz_mindlin\"");
    let mut sim = SceneBuilder::new(open_box(0.1))
        .material(material("m", E_STAR, 0.5, 0.0))
        .contact(spec)
        .settings(settings(1e-6, 1e-4, Vec3::zeros()))
        .wall(WallBody::new("w", WallMotion::Fixed), vec![(shape, Vec3::zeros(), "m")])
        .build(&reg)
        .unwrap();
    sphere(&mut sim, start, velocity, R, true);
    for _ in 0..100_000 {
        sim.step().unwrap();
        let f = sim.particles().force[0];
        if f.norm() > 0.0 {
            return f.normalize();
        }
    }
    panic!("no contact");
}

#[test]
fn fin_edge_and_orifice_rim_push_along_the_closest_point_normal() {
    // A fin (box) edge along y at x = 1 mm, z = 1 mm; the sphere approaches diagonally.
    let fin = WallShape::Box { half: Vec3::new(1e-3, 5e-3, 1e-3) };
    let diag = Vec3::new(1.0, 0.0, 1.0).normalize();
    let start = Vec3::new(1e-3, 0.0, 1e-3) + diag * (R + 1e-5);
    let n = first_contact_force_direction(fin, start, -diag * 0.1);
    assert!((n - diag).norm() < 1e-6, "edge normal {n:?}");
    // A corner.
    let corner = Vec3::new(1.0, 1.0, 1.0).normalize();
    let start = Vec3::new(1e-3, 5e-3, 1e-3) + corner * (R + 1e-5);
    let n = first_contact_force_direction(WallShape::Box { half: Vec3::new(1e-3, 5e-3, 1e-3) }, start, -corner * 0.1);
    assert!((n - corner).norm() < 1e-6, "corner normal {n:?}");
    // An orifice rim (hole radius 2 mm) met by a sphere falling off-axis.
    let plate = WallShape::OrificePlate { normal: Vec3::z(), hole_radius: 2e-3, outer_radius: 2e-2 };
    let rim_dir = Vec3::new(-0.6, 0.0, 0.8);
    let start = Vec3::new(2e-3, 0.0, 0.0) + rim_dir * (R + 1e-5);
    let n = first_contact_force_direction(plate, start, -rim_dir * 0.1);
    assert!((n - rim_dir).norm() < 1e-6, "rim normal {n:?}");
}

#[test]
fn a_wall_takes_the_reaction_and_its_torque_about_its_first_primitive() {
    // One wall body of two primitives: a ceiling the sphere never reaches (first, so the torque
    // is taken about its origin) and the floor it lands on, 15 mm from that origin along x.
    let reg = registry();
    let spec = contact(&reg, "type = \"hertz_mindlin\"");
    let reference = Vec3::new(0.02, 0.0, 0.05);
    let primitives = vec![(WallShape::infinite_plane(-Vec3::z()), reference, "m"), (WallShape::infinite_plane(Vec3::z()), Vec3::zeros(), "m")];
    let mut sim = SceneBuilder::new(open_box(0.1))
        .material(material("m", E_STAR, 0.5, 0.3))
        .contact(spec)
        .settings(settings(1e-6, 1e-4, Vec3::new(0.0, 0.0, -9.81)))
        .wall(WallBody::new("w", WallMotion::Fixed), primitives)
        .build(&reg)
        .unwrap();
    let x0 = 0.005;
    sphere(&mut sim, Vec3::new(x0, 0.0, R + 1e-5), Vec3::new(0.02, 0.0, -0.1), R, false);
    let mut touched = 0;
    for _ in 0..2_000 {
        sim.step().unwrap();
        let f = sim.particles().force[0];
        let body = &sim.state.bodies[0];
        if body.force.norm() == 0.0 {
            continue;
        }
        touched += 1;
        // The reaction: the contact force on the sphere (its weight apart) taken by the wall.
        let weight = Vec3::new(0.0, 0.0, -9.81 * sim.particles().mass[0]);
        assert!((body.force + (f - weight)).norm() <= 1e-9 * body.force.norm(), "reaction {:?} against {:?}", body.force, f - weight);
        // The contact point is the sphere's foot on the floor.
        let foot = Vec3::new(sim.particles().position[0].x, sim.particles().position[0].y, 0.0);
        let expected = (foot - reference).cross(&body.force);
        assert!((body.torque - expected).norm() <= 1e-9 * expected.norm(), "torque {:?} against {:?}", body.torque, expected);
    }
    assert!(touched > 10, "the sphere touched the floor in {touched} steps");
}

/// A frictional bed under gravity with a servo-held lid: rich state (history, servo).
fn bed(threads: usize) -> Simulation {
    bed_with(threads, "type = \"hertz_mindlin\"")
}

/// [`bed`] with the contact law `contact_toml`.
fn bed_with(threads: usize, contact_toml: &str) -> Simulation {
    let reg = registry();
    let l = 0.01;
    let domain = Domain::new(Vec3::zeros(), Vec3::new(l, l, 0.03), [true, true, false]);
    let spec = contact(&reg, contact_toml);
    let mut s = settings(4e-6, 2e-4, Vec3::new(0.0, 0.0, -9.81));
    s.threads = threads;
    let mut sim = SceneBuilder::new(domain)
        .material(material("m", E_STAR, 0.5, 0.5))
        .contact(spec)
        .settings(s)
        .wall(WallBody::new("floor", WallMotion::Fixed), vec![(WallShape::infinite_plane(Vec3::z()), Vec3::zeros(), "m")])
        .wall(
            WallBody::new("lid", WallMotion::Servo(Servo::new(-Vec3::z(), 0.05, 0.5, 0.0, 0.2, 200))),
            vec![(WallShape::infinite_plane(-Vec3::z()), Vec3::new(0.0, 0.0, 0.025), "m")],
        )
        .build(&reg)
        .unwrap();
    let mut rng = seeded_rng(3);
    let spec = InsertSpec {
        region: Region::Box { lo: [0.0, 0.0, 0.0], hi: [l, l, 0.024] },
        sizes: SizeDistribution::Normal { mean: 2e-3, std: 2e-4, truncate_sigmas: 2.0 },
        material: 0,
        rotation_locked: false,
        velocity: Vec3::new(0.0, 0.0, -0.3),
    };
    insert_random(&mut sim, &spec, 120, &mut rng, 1000).unwrap();
    sim
}

fn bits(sim: &Simulation) -> Vec<u64> {
    let p = sim.particles();
    p.position.iter().chain(&p.velocity).chain(&p.angular_velocity).flat_map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>()).collect()
}

#[test]
fn restart_from_checkpoint_is_bit_identical() {
    let dir = std::env::temp_dir().join(format!("demcal-restart-{}", std::process::id()));
    let path = dir.join("state.ckpt");
    let mut a = bed(1);
    a.run_steps(15000).unwrap();
    a.save_checkpoint(&path).unwrap();
    a.run_steps(3000).unwrap();
    let mut b = Simulation::load_checkpoint(&path, &registry()).unwrap();
    assert_eq!(b.step_count(), 15000);
    b.run_steps(3000).unwrap();
    assert!(a.contact_counts().0 > 50, "the bed must be in contact");
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(a.body("lid").unwrap().displacement, b.body("lid").unwrap().displacement);
    let _ = std::fs::remove_dir_all(dir);
}

/// Checkpoints of formats 3 (before the pair list's slots), 4 (before the particles' ids) and
/// 5 (before the checksum) resume bit-identically, their particles numbered in order where they
/// had no ids. One of the format before the
/// pair list's schedule (version 2, whose per-particle pair index has the schedule's layout) is
/// read, its list run in order and rebuilt at the first step with the history carried over; a
/// later format is refused with the fix named.
#[test]
fn a_checkpoint_from_before_the_schedule_is_read_and_its_list_rebuilt() {
    let mut a = bed(2);
    a.run_steps(15000).unwrap();
    assert!(a.state.pairs.slots().is_none(), "a narrow bed runs in its own order");
    let n = a.particles().len() as u64;
    assert_eq!(a.particles().id, (0..n).collect::<Vec<_>>(), "ids in the order the particles were added");
    // Formats 3, 4 and 5, read as they were written, resume to the same bits.
    let mut going_on = a.clone();
    going_on.run_steps(300).unwrap();
    for version in [3, 4, 5] {
        let bytes = demcal_core::checkpoint::to_bytes_of_format(&a.state, version).unwrap();
        let mut resumed = Simulation::from_state(demcal_core::checkpoint::from_bytes(&bytes).unwrap(), &registry()).unwrap();
        assert!(resumed.particles().id == a.particles().id && resumed.particles().next_id == n, "format {version}: ids by index");
        resumed.run_steps(300).unwrap();
        assert_eq!(bits(&resumed), bits(&going_on), "format {version} resumes bit-identically");
    }
    let err = demcal_core::checkpoint::to_bytes_of_format(&a.state, 6).unwrap_err().to_string();
    assert!(err.contains("format 6 is not an older format"), "{err}");
    let mut bytes = demcal_core::checkpoint::to_bytes_of_format(&a.state, 3).unwrap();
    // Format 2 has format 3's layout.
    bytes[8..12].copy_from_slice(&2u32.to_le_bytes());
    let mut b = Simulation::from_state(demcal_core::checkpoint::from_bytes(&bytes).unwrap(), &registry()).unwrap();
    assert!(b.state.pairs.schedule().is_none(), "no schedule is trusted from format 2");
    let contacts = a.contact_counts().0;
    let rebuilds = b.state.rebuilds;
    b.run_steps(200).unwrap();
    assert!(b.state.pairs.schedule().is_some() && b.state.rebuilds > rebuilds, "rebuilt with a schedule");
    assert!(b.contact_counts().0 >= contacts * 9 / 10, "contacts kept: {} of {contacts}", b.contact_counts().0);
    bytes[8..12].copy_from_slice(&9u32.to_le_bytes());
    let err = demcal_core::checkpoint::from_bytes(&bytes).unwrap_err().to_string();
    assert!(err.contains("format 9") && err.contains("rerun with the demcal that wrote it"), "{err}");
}

/// A checkpoint with any one byte changed (the header, the state, the checksum) is refused as
/// corrupt, naming its path, and never loaded; the file as written loads.
#[test]
fn a_checkpoint_with_a_flipped_byte_is_refused_as_corrupt() {
    let dir = std::env::temp_dir().join(format!("demcal-corrupt-{}", std::process::id()));
    let path = dir.join("state.ckpt");
    let mut a = bed(1);
    a.run_steps(2000).unwrap();
    a.save_checkpoint(&path).unwrap();
    let good = std::fs::read(&path).unwrap();
    assert_eq!(&good[..8], b"DEMCKSUM");
    assert_eq!(u32::from_le_bytes(good[8..12].try_into().unwrap()), demcal_core::checkpoint::CHECKPOINT_VERSION);
    Simulation::load_checkpoint(&path, &registry()).unwrap();
    let mut rng = seeded_rng(29);
    // The magic, the format, the last bytes (the checksum) and bytes drawn across the state.
    let mut places: Vec<usize> = vec![0, 7, 8, 11, 12, good.len() - 8, good.len() - 1];
    places.extend((0..40).map(|_| rng.gen_range(0..good.len())));
    for at in places {
        let mut bytes = good.clone();
        bytes[at] ^= 1 << rng.gen_range(0..8);
        let bad = dir.join("flipped.ckpt");
        std::fs::write(&bad, &bytes).unwrap();
        let err = Simulation::load_checkpoint(&bad, &registry()).err().unwrap_or_else(|| panic!("byte {at} flipped: loaded")).to_string();
        assert!(err.contains("corrupt checkpoint") && err.contains(&bad.display().to_string()), "byte {at} of {}: {err}", good.len());
    }
    // Cut short.
    let bad = dir.join("short.ckpt");
    std::fs::write(&bad, &good[..good.len() / 2]).unwrap();
    let err = Simulation::load_checkpoint(&bad, &registry()).err().expect("a checkpoint cut short is refused").to_string();
    assert!(err.contains("corrupt checkpoint") && err.contains("short.ckpt"), "{err}");
    let _ = std::fs::remove_dir_all(dir);
}

/// A state that cannot be run is refused when read, whatever the format, naming what is wrong.
#[test]
fn a_checkpoint_of_an_invalid_state_is_refused_naming_what_is_wrong() {
    use demcal_core::checkpoint::{from_bytes, to_bytes, to_bytes_of_format};
    let mut a = bed(1);
    a.run_steps(200).unwrap();
    let refused = |state: &demcal_core::simulation::State| {
        let mut errs = vec![from_bytes(&to_bytes(state).unwrap()).err().expect("refused").to_string()];
        for version in [3, 4, 5] {
            errs.push(from_bytes(&to_bytes_of_format(state, version).unwrap()).err().expect("refused in an older format").to_string());
        }
        for e in &errs[1..] {
            assert_eq!(e, &errs[0], "the same refusal in every format");
        }
        errs.swap_remove(0)
    };
    let mut s = a.state.clone();
    s.domain.hi.y = f64::NAN;
    let err = refused(&s);
    assert!(err.contains("invalid state") && err.contains("domain: y bounds") && err.contains("not finite"), "{err}");
    let mut s = a.state.clone();
    s.domain.lo.z = s.domain.hi.z;
    assert!(refused(&s).contains("lo must be below hi"));
    let mut s = a.state.clone();
    s.particles.radius[12] = -1e-3;
    let err = refused(&s);
    assert!(err.contains("particle 12: radius -1e-3 m"), "{err}");
    let mut s = a.state.clone();
    s.particles.mass[3] = 0.0;
    assert!(refused(&s).contains("particle 3: mass 0e0 kg"));
    let mut s = a.state.clone();
    s.particles.velocity[5].x = f64::INFINITY;
    assert!(refused(&s).contains("particle 5: velocity (inf"));
    let mut s = a.state.clone();
    s.particles.angular_velocity[7].z = f64::NAN;
    assert!(refused(&s).contains("particle 7: angular velocity"));
    let mut s = a.state.clone();
    s.bodies[1].displacement.z = f64::NAN;
    assert!(refused(&s).contains("wall `lid`"));
    let mut s = a.state.clone();
    s.wall_contacts.pairs[0][1] = 7;
    assert!(refused(&s).contains("wall contact 0: particle"));
    let mut s = a.state.clone();
    s.particles.material[0] = 9;
    assert!(refused(&s).contains("particle 0: material 9 of 1"));
    let mut s = a.state.clone();
    s.particles.clump[2] = 4;
    assert!(refused(&s).contains("particle 2: clump 4 of 0"));
    // Half the particles gone, the contacts of the others name particles past the last.
    let mut s = a.state.clone();
    assert!(s.pairs.len() > 10, "a bed in contact");
    let n = s.particles.len();
    s.particles.retain(&(0..n).map(|i| i < n / 2).collect::<Vec<_>>());
    let err = refused(&s);
    assert!(err.contains("pair contact") && err.contains(&format!("({} particles)", n / 2)), "{err}");
    // The untouched state loads.
    assert!(from_bytes(&to_bytes(&a.state).unwrap()).is_ok());
}

#[test]
fn one_and_two_threads_give_identical_trajectories() {
    let mut a = bed(1);
    let mut b = bed(2);
    a.run_steps(15000).unwrap();
    b.run_steps(15000).unwrap();
    assert!(a.contact_counts().0 > 50);
    assert_eq!(bits(&a), bits(&b));
}

/// The pair-level skin: a run whose pair loops skip the pairs known out of reach, always or where
/// it pays, gives the bits of one that tests every listed pair, on 1 and 2 threads, with and
/// without cohesion (a gap in the reach), through the fall, the rebuilds and the settling under
/// the servo; and it does skip.
#[test]
fn skipping_pairs_known_out_of_reach_changes_no_bit() {
    for law in ["type = \"hertz_mindlin\"", "type = \"hertz_mindlin_jkr\"\nnormal = { type = \"jkr\", surface_energy_j_m2 = 0.5 }"] {
        let mut tested = bed_with(1, law);
        tested.set_pair_skipping(PairSkipping::Off);
        let (mut one, mut two, mut paying) = (bed_with(1, law), bed_with(2, law), bed_with(1, law));
        one.set_pair_skipping(PairSkipping::Always);
        two.set_pair_skipping(PairSkipping::Always);
        for _ in 0..15 {
            tested.run_steps(1000).unwrap();
            one.run_steps(1000).unwrap();
            two.run_steps(1000).unwrap();
            paying.run_steps(1000).unwrap();
        }
        assert!(tested.contact_counts().0 > 50 && tested.state.rebuilds > 10, "{law}: a bed in contact, rebuilt along the way");
        assert_eq!(tested.timings.pairs_skipped, 0, "{law}: nothing skipped where skipping is off");
        let share = |sim: &Simulation| sim.timings.pairs_skipped as f64 / sim.timings.pairs_listed as f64;
        println!("{law}: {:.2} of the listed pairs skipped on 1 thread, {:.2} on 2; {:.2} where it pays", share(&one), share(&two), share(&paying));
        assert!(share(&one) > 0.15 && share(&two) > 0.15, "{law}: {:.3} and {:.3} of the listed pairs skipped", share(&one), share(&two));
        let first_difference = |sim: &Simulation| bits(sim).iter().zip(bits(&tested)).position(|(a, b)| *a != b);
        assert_eq!(first_difference(&one), None, "{law}: skipping, 1 thread: the first number that differs");
        assert_eq!(first_difference(&two), None, "{law}: skipping, 2 threads: the first number that differs");
        assert_eq!(first_difference(&paying), None, "{law}: skipping where it pays: the first number that differs");
    }
}

/// Pair outputs off: the same trajectory on 1 and 2 threads as with them on, and reading them
/// is refused with the fix named; on again, they are those of the run that kept them all along.
#[test]
fn pair_outputs_off_change_nothing_but_what_can_be_read() {
    let mut on = bed(1);
    let mut off = bed(1);
    let mut off2 = bed(2);
    off.set_record_pair_outputs(false);
    off2.set_record_pair_outputs(false);
    for sim in [&mut on, &mut off, &mut off2] {
        sim.run_steps(15000).unwrap();
    }
    assert!(on.contact_counts().0 > 50, "the bed must be in contact");
    assert_eq!(bits(&on), bits(&off));
    assert_eq!(bits(&on), bits(&off2));
    assert!(on.state.pair_outputs.len() == on.state.pairs.len(), "outputs kept");
    assert!(off.state.pair_outputs.is_empty() && off2.state.pair_outputs.is_empty(), "no output array on 1 or 2 threads");
    for sim in [&off, &off2] {
        let refused = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| sim.contact_stress(None))).unwrap_err();
        let msg = refused.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| refused.downcast_ref::<String>().cloned()).unwrap();
        assert!(msg.contains("set_record_pair_outputs(true)"), "{msg}");
    }
    off.set_record_pair_outputs(true);
    off2.set_record_pair_outputs(true);
    for sim in [&mut on, &mut off, &mut off2] {
        sim.step().unwrap();
    }
    let outputs = |sim: &Simulation| (0..sim.state.pairs.len()).filter_map(|n| sim.pair_output(n)).map(|o| o.force_i.map(f64::to_bits)).collect::<Vec<_>>();
    assert!(!outputs(&on).is_empty());
    assert_eq!(outputs(&on), outputs(&off));
    assert_eq!(outputs(&on), outputs(&off2));
    assert_eq!(off2.contact_stress(None), on.contact_stress(None));
}

/// Two materials with different laws (JKR between unlike spheres), mixed at random, and more
/// pairs than one chunk of the pair loop: runs of pairs change law inside a chunk, and 1 thread
/// must sum as 2 threads (the schedule's groups of a phase at once) do.
#[test]
fn mixed_materials_give_identical_trajectories_on_one_and_two_threads() {
    let run = |threads: usize| {
        let reg = registry();
        let l = 0.012;
        let domain = Domain::new(Vec3::zeros(), Vec3::new(l, l, 0.03), [true, true, false]);
        let mut s = settings(4e-6, 2e-4, Vec3::new(0.0, 0.0, -9.81));
        s.threads = threads;
        let mut sim = SceneBuilder::new(domain)
            .material(material("a", E_STAR, 0.5, 0.5))
            .material(material("b", 0.5 * E_STAR, 0.6, 0.3))
            .contact(contact(&reg, "type = \"hertz_mindlin\""))
            .pair_contact("a", "b", contact(&reg, "type = \"hertz_mindlin_jkr\"\nnormal = { type = \"jkr\", surface_energy_j_m2 = 0.05 }"))
            .settings(s)
            .wall(WallBody::new("floor", WallMotion::Fixed), vec![(WallShape::infinite_plane(Vec3::z()), Vec3::zeros(), "a")])
            .build(&reg)
            .unwrap();
        let mut rng = seeded_rng(5);
        for material in [0, 1] {
            let spec = InsertSpec {
                region: Region::Box { lo: [0.0, 0.0, 0.0], hi: [l, l, 0.028] },
                sizes: SizeDistribution::Normal { mean: 1.6e-3, std: 2e-4, truncate_sigmas: 2.0 },
                material,
                rotation_locked: false,
                velocity: Vec3::new(0.0, 0.0, -0.3),
            };
            insert_random(&mut sim, &spec, 300, &mut rng, 1000).unwrap();
        }
        sim.run_steps(12000).unwrap();
        sim
    };
    let (a, b) = (run(1), run(2));
    assert!(a.state.pairs.len() > 700, "{} listed pairs: too few for two chunks of 512", a.state.pairs.len());
    assert!(a.contact_counts().0 > 200, "{} contacts", a.contact_counts().0);
    assert_eq!(bits(&a), bits(&b));
}

/// A lattice of `nx` x `nx` x `layers` spheres 2 mm apart with random velocities, stored layer
/// by layer (as a bed filled from a lattice is), over a floor.
fn layered_bed(nx: usize, layers: usize, threads: usize) -> Simulation {
    let reg = registry();
    let spacing = 2.0e-3;
    let l = nx as f64 * spacing;
    let domain = Domain::new(Vec3::zeros(), Vec3::new(l, l, 0.05), [true, true, false]);
    let mut s = settings(4e-6, 2e-4, Vec3::new(0.0, 0.0, -9.81));
    s.threads = threads;
    let mut sim = SceneBuilder::new(domain)
        .material(material("m", E_STAR, 0.5, 0.5))
        .contact(contact(&reg, "type = \"hertz_mindlin\""))
        .settings(s)
        .wall(WallBody::new("floor", WallMotion::Fixed), vec![(WallShape::infinite_plane(Vec3::z()), Vec3::zeros(), "m")])
        .build(&reg)
        .unwrap();
    let mut rng = seeded_rng(11);
    for k in 0..layers {
        for j in 0..nx {
            for i in 0..nx {
                let position = Vec3::new((i as f64 + 0.5) * spacing, (j as f64 + 0.5) * spacing, (k as f64 + 0.55) * spacing);
                let velocity = Vec3::new(rng.gen_range(-0.05..0.05), rng.gen_range(-0.05..0.05), rng.gen_range(-0.05..0.05));
                let radius = 1e-3 * rng.gen_range(0.97..1.03);
                sim.particles_mut().push(demcal_core::particles::SphereSpec {
                    position,
                    velocity,
                    radius,
                    material: 0,
                    density: 1000.0,
                    rotation_locked: false,
                });
            }
        }
    }
    sim.after_particles_changed();
    sim
}

/// A bed of 6,000 spheres stored layer by layer: three index blocks of the pair schedule with
/// pairs across both block boundaries, so that one thread runs the block phases as a sweep
/// (each boundary right after its two blocks) and two threads run them phase by phase; the
/// trajectories must be the same to the bit.
#[test]
fn a_block_sweep_on_one_thread_sums_as_the_phases_on_two() {
    let run = |threads: usize| {
        let mut sim = layered_bed(20, 15, threads);
        sim.run_steps(400).unwrap();
        sim
    };
    let (a, b) = (run(1), run(2));
    let schedule = a.state.pairs.schedule().expect("a scheduled list");
    assert!(a.state.pairs.slots().is_none(), "a bed narrower than a block runs in its own order");
    assert!(schedule.block_sweep().is_some(), "a block sweep");
    assert_eq!(schedule.phases().next().map(|blocks| blocks.len()), Some(3), "three index blocks");
    let phases: Vec<usize> = schedule.phases().map(|p| p.map(|g| schedule.group(g).len()).sum()).collect();
    assert!(phases[0] > 0 && phases[1] > 0 && phases[2] > 0, "pairs within blocks and across both boundaries: {phases:?}");
    assert!(a.contact_counts().0 > 3000, "{} contacts", a.contact_counts().0);
    assert_eq!(bits(&a), bits(&b));
}

/// A bed wider than an index block, stored layer by layer (15,552 spheres, 5,184 a layer): the
/// pair loop runs in column slots. Each particle's force is still its own (its weight plus its
/// pair and wall outputs, summed here from the outputs by particle), 1 and 2 threads give the
/// same bits, and a checkpoint taken mid-run, its slots with it, resumes to the same bits.
#[test]
fn a_wide_layered_bed_runs_in_column_slots_and_each_particle_keeps_its_forces() {
    let dir = std::env::temp_dir().join(format!("demcal-slots-{}", std::process::id()));
    let path = dir.join("mid.ck");
    let mut a = layered_bed(72, 3, 1);
    a.run_steps(150).unwrap();
    a.save_checkpoint(&path).unwrap();
    a.run_steps(150).unwrap();
    assert!(a.state.pairs.slots().is_some(), "column slots");
    let mut b = layered_bed(72, 3, 2);
    b.run_steps(300).unwrap();
    assert_eq!(bits(&a), bits(&b), "1 and 2 threads");
    let mut c = Simulation::load_checkpoint(&path, &registry()).unwrap();
    c.run_steps(150).unwrap();
    assert_eq!(bits(&a), bits(&c), "resumed from the checkpoint");
    let _ = std::fs::remove_dir_all(dir);
    let p = a.particles();
    let gravity = Vec3::new(0.0, 0.0, -9.81);
    let mut force: Vec<Vec3> = p.mass.iter().map(|m| gravity * *m).collect();
    let mut contacts = 0;
    for (i, j, _, o) in a.pair_contacts() {
        force[i] += o.force_i;
        force[j] -= o.force_i;
        contacts += 1;
    }
    for (pair, o) in a.state.wall_contacts.pairs.iter().zip(&a.state.wall_outputs) {
        if let Some(o) = o {
            force[pair[0] as usize] += o.force_i;
        }
    }
    assert!(contacts > 10000, "{contacts} contacts");
    let scale = force.iter().map(|f| f.norm()).fold(0.0, f64::max);
    let worst = force.iter().zip(&p.force).map(|(f, g)| (f - g).norm()).fold(0.0, f64::max);
    // The same terms summed in another order: a few roundings of the largest force.
    assert!(worst <= 1e-12 * scale, "force off by {worst:e} of {scale:e}");
}

/// Sorting the wide layered bed's particles in column order mid-run renumbers it and changes
/// nothing else: every particle goes on where its unsorted self goes, to rounding (the sums
/// run in another order), with the same contacts and elastic energy (the tangential springs
/// kept, turned over where a pair's roles swap); the list then runs in storage order, without
/// slots.
#[test]
fn sorting_the_particles_spatially_renumbers_the_run_and_changes_nothing_else() {
    let mut a = layered_bed(72, 3, 2);
    a.run_steps(150).unwrap();
    let mut b = a.clone();
    let order = b.sort_particles_spatially();
    let n = order.len();
    let mut seen = order.clone();
    seen.sort_unstable();
    assert_eq!(seen, (0..n).collect::<Vec<_>>(), "a permutation");
    assert!(order.windows(2).filter(|w| w[1] != w[0] + 1).count() > n / 100, "renumbered");
    a.run_steps(150).unwrap();
    b.run_steps(150).unwrap();
    assert!(a.state.pairs.slots().is_some() && b.state.pairs.slots().is_none(), "slots before the sort, storage order after");
    let (pa, pb) = (a.particles(), b.particles());
    let worst = (0..n).map(|k| a.state.domain.minimum_image(pb.position[k] - pa.position[order[k]]).norm()).fold(0.0, f64::max);
    // Rounding only (3e-17 m measured), where a step evaluated at another velocity (a forced
    // rebuild's) moves spheres by microns: 1e-15 m is 1e-12 of a diameter.
    assert!(worst < 1e-15, "a particle {worst:e} m from its unsorted self");
    assert!(pb.radius.iter().enumerate().all(|(k, r)| *r == pa.radius[order[k]]), "radii renumbered");
    assert_eq!(a.contact_counts().0, b.contact_counts().0, "contacts");
    let (ea, eb) = (a.elastic_energy(), b.elastic_energy());
    assert!(ea > 0.0 && (ea - eb).abs() <= 1e-9 * ea, "elastic energy {ea:e} against {eb:e}");
}

/// The engine's periodic sort (`Settings::sort_every`, LAMMPS's `atom_modify sort`): a wide
/// layered bed, whose list runs in column slots, is sorted at its first step, or, with the sort
/// switched on mid-run, at its next rebuild; each particle keeps its id and goes on where its
/// unsorted self goes (to rounding); the list then runs in storage order, without slots; 1 and
/// 2 threads give the same bits, and a checkpoint taken before the sort resumes to the same
/// bits, the sort included. A bed whose own order serves the list is never sorted.
#[test]
fn the_periodic_sort_keeps_every_particles_id_and_its_trajectory() {
    let dir = std::env::temp_dir().join(format!("demcal-sort-{}", std::process::id()));
    let path = dir.join("mid.ck");
    let mut first = layered_bed(72, 3, 1);
    first.state.settings.sort_every = 100;
    first.run_steps(1).unwrap();
    assert_eq!(first.state.sorted_at_step, Some(0), "sorted at the first step");
    assert!(first.state.pairs.slots().is_none(), "then in storage order");
    let mut narrow = layered_bed(20, 15, 1);
    narrow.state.settings.sort_every = 100;
    narrow.run_steps(300).unwrap();
    let n_narrow = narrow.particles().len() as u64;
    assert!(narrow.state.sorted_at_step.is_none() && narrow.particles().id == (0..n_narrow).collect::<Vec<_>>(), "a narrow bed keeps its order");
    // Unsorted for 150 steps (in column slots), then with the sort on: sorted at the next rebuild.
    let sorted_later = |threads: usize, path: Option<&std::path::Path>| {
        let mut sim = layered_bed(72, 3, threads);
        sim.run_steps(150).unwrap();
        assert!(sim.state.pairs.slots().is_some(), "column slots");
        sim.state.settings.sort_every = 100;
        if let Some(path) = path {
            sim.save_checkpoint(path).unwrap();
        }
        sim.run_steps(250).unwrap();
        sim
    };
    let a = sorted_later(1, Some(&path));
    let mut plain = layered_bed(72, 3, 2);
    plain.run_steps(400).unwrap();
    let last = a.state.sorted_at_step.expect("sorted");
    assert!(last > 150 && a.state.pairs.slots().is_none(), "sorted at a rebuild after the switch (step {last}), then in storage order");
    let n = plain.particles().len();
    let mut ids = a.particles().id.clone();
    ids.sort_unstable();
    assert_eq!(ids, (0..n as u64).collect::<Vec<_>>(), "every id once");
    assert!(a.particles().id.windows(2).filter(|w| w[1] != w[0] + 1).count() > n / 100, "renumbered");
    let index = a.particles().index_by_id();
    let (pa, pp) = (a.particles(), plain.particles());
    let worst = (0..n).map(|i| a.state.domain.minimum_image(pa.position[index[&(i as u64)]] - pp.position[i]).norm()).fold(0.0, f64::max);
    // Rounding only, as for one sort (`sorting_the_particles_spatially_...`).
    assert!(worst < 1e-15, "a particle {worst:e} m from its unsorted self");
    assert_eq!(a.contact_counts().0, plain.contact_counts().0, "contacts");
    let b = sorted_later(2, None);
    assert_eq!(bits(&a), bits(&b), "1 and 2 threads");
    assert_eq!(a.particles().id, b.particles().id, "the same order on 2 threads");
    let mut c = Simulation::load_checkpoint(&path, &registry()).unwrap();
    c.run_steps(250).unwrap();
    assert_eq!((bits(&a), &a.particles().id, a.state.sorted_at_step), (bits(&c), &c.particles().id, c.state.sorted_at_step), "resumed from the checkpoint");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn blow_up_names_step_particle_and_cause() {
    let reg = registry();
    let spec = contact(&reg, "type = \"hertz_mindlin\"");
    let mut s = settings(1e-3, 1e-4, Vec3::zeros());
    s.check_every = 1;
    let mut sim = SceneBuilder::new(open_box(0.1)).material(material("m", E_STAR, 0.5, 0.3)).contact(spec).settings(s).build(&reg).unwrap();
    sphere(&mut sim, Vec3::new(-R, 0.0, 0.0), Vec3::new(1.0, 0.0, 0.0), R, false);
    sphere(&mut sim, Vec3::new(R, 0.0, 0.0), Vec3::new(-1.0, 0.0, 0.0), R, false);
    let err = sim.run_steps(100).unwrap_err().to_string();
    assert!(err.contains("blew up at step") && err.contains("particle") && err.contains("time step"), "{err}");
}
