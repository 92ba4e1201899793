//! Random insertion of capsules (glued-sphere clumps, A_r = 2 from five spheres) into a region:
//! how many, no overlaps (with each other, with spheres already there and with a wall, across
//! periodic boundaries), volume-equivalent diameters that follow the requested distribution,
//! random orientations, and bit-reproducibility from the seed.

mod common;
use common::*;
use demcal_core::clump::ClumpShape;
use demcal_core::clump_insertion::{capsule_sphere_diameter, capsules_by_volume_equivalent_diameter, insert_random_clumps, ClumpInsertSpec};
use demcal_core::domain::Domain;
use demcal_core::insertion::{insert_random, seeded_rng, InsertSpec, Region, SizeDistribution};
use demcal_core::math::Vec3;
use demcal_core::scene::SceneBuilder;
use demcal_core::simulation::Simulation;
use std::f64::consts::PI;

const MM: f64 = 1e-3;
const SIZES: SizeDistribution = SizeDistribution::Normal { mean: 1.0 * MM, std: 0.1 * MM, truncate_sigmas: 2.0 };
const COUNT: usize = 250;

/// A 10 mm box, periodic in x and y, with a two-sided plane wall at z = 0 through the region,
/// 40 spheres inserted first, then `COUNT` capsules.
fn fill(seed: u64, random_orientation: bool) -> (Simulation, usize, usize) {
    let reg = registry();
    let domain = Domain::new(Vec3::new(-5.0 * MM, -5.0 * MM, -6.0 * MM), Vec3::new(5.0 * MM, 5.0 * MM, 6.0 * MM), [true, true, false]);
    let b = SceneBuilder::new(domain).material(material("m", 1e7, 0.5, 0.3)).contact(contact(&reg, "type = \"hertz_mindlin\"")).settings(settings(
        1e-6,
        1e-4,
        Vec3::zeros(),
    ));
    let mut sim = with_floor(b, Vec3::z(), "m").build(&reg).unwrap();
    let region = Region::Box { lo: [-5.0 * MM, -5.0 * MM, -5.0 * MM], hi: [5.0 * MM, 5.0 * MM, 5.0 * MM] };
    let mut rng = seeded_rng(seed);
    let spheres = InsertSpec {
        region: region.clone(),
        sizes: SizeDistribution::Constant { diameter: 0.8 * MM },
        material: 0,
        rotation_locked: false,
        velocity: Vec3::zeros(),
    };
    let n_spheres = insert_random(&mut sim, &spheres, 40, &mut rng, 200).unwrap();
    let spec = ClumpInsertSpec { region, material: 0, rotation_locked: false, random_orientation, velocity: Vec3::zeros() };
    let shapes = capsules_by_volume_equivalent_diameter(5, 2.0, SIZES.clone()).unwrap();
    let n = insert_random_clumps(&mut sim, &spec, shapes, COUNT, &mut rng, 500).unwrap();
    (sim, n_spheres, n)
}

fn bits(sim: &Simulation) -> Vec<u64> {
    let p = sim.particles();
    let mut out: Vec<u64> = p.position.iter().flat_map(|x| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>()).collect();
    out.extend(p.radius.iter().map(|r| r.to_bits()));
    for b in &sim.state.clumps.bodies {
        out.extend(b.orientation.coords.iter().map(|v| v.to_bits()));
        out.push(b.mass.to_bits());
    }
    out
}

#[test]
fn capsules_fill_a_region_without_overlaps() {
    let t0 = std::time::Instant::now();
    let (sim, n_spheres, n) = fill(7, true);
    let p = sim.particles();
    println!("inserted {n_spheres} spheres and {n} of {COUNT} capsules ({} particles) in {:.2} s", p.len(), t0.elapsed().as_secs_f64());
    assert_eq!((n_spheres, n), (40, COUNT));
    assert_eq!(sim.state.clumps.len(), COUNT);
    assert_eq!(p.len(), 40 + 5 * COUNT);

    // No two spheres of different bodies overlap (minimum image across the periodic x and y).
    let body_of: Vec<i64> = (0..p.len()).map(|i| if p.clump[i] == u32::MAX { -(i as i64) - 1 } else { p.clump[i] as i64 }).collect();
    let (mut worst, mut pairs) = (f64::INFINITY, 0usize);
    let domain = sim.state.domain;
    for i in 0..p.len() {
        for j in i + 1..p.len() {
            if body_of[i] == body_of[j] {
                continue;
            }
            let gap = domain.minimum_image(p.position[i] - p.position[j]).norm() - p.radius[i] - p.radius[j];
            worst = worst.min(gap);
            pairs += 1;
        }
    }
    println!("smallest gap between spheres of different bodies over {pairs} pairs: {:.3e} m", worst);
    assert!(worst >= 0.0, "overlap: {worst}");
    // Nor the wall (a two-sided plane at z = 0), and all lie in the region along z.
    let wall = (0..p.len()).map(|i| p.position[i].z.abs() - p.radius[i]).fold(f64::INFINITY, f64::min);
    assert!(wall >= 0.0, "a sphere crosses the wall: {wall}");
    assert!((0..p.len()).all(|i| p.position[i].z.abs() + p.radius[i] <= 5.0 * MM * (1.0 + 1e-12)), "inside the region along z");
    // Some capsules straddle the periodic boundary (members on both sides).
    let straddling = sim
        .state
        .clumps
        .bodies
        .iter()
        .filter(|b| {
            let xs: Vec<f64> = b.members.iter().map(|&m| p.position[m as usize].x).collect();
            xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - xs.iter().cloned().fold(f64::INFINITY, f64::min) > 5.0 * MM
        })
        .count();
    println!("capsules straddling the periodic x boundary: {straddling}");
    assert!(straddling > 0, "periodic boundaries are used");

    // Orientations: uniform on the sphere, so E|cos theta| = 1/2 (std 1/sqrt(12) per body).
    let mean_cos = sim.state.clumps.bodies.iter().map(|b| b.axis().z.abs()).sum::<f64>() / COUNT as f64;
    let se = (1.0f64 / 12.0).sqrt() / (COUNT as f64).sqrt();
    println!("mean |axis . z| = {mean_cos:.4} (uniform: 0.5 +- {se:.4})");
    assert!((mean_cos - 0.5).abs() < 4.0 * se);
}

#[test]
fn volume_equivalent_diameters_follow_the_distribution() {
    let (sim, _, n) = fill(11, true);
    let rho = 1000.0;
    let d_v: Vec<f64> = sim.state.clumps.bodies.iter().map(|b| (6.0 * b.mass / (rho * PI)).cbrt()).collect();
    assert_eq!(d_v.len(), n);
    // Each body's mass is its union's: d_v from the mass is the capsule's own d_v, and its
    // member spheres have the diameter that capsule_sphere_diameter gives for that d_v.
    for b in &sim.state.clumps.bodies {
        let r = sim.particles().radius[b.members[0] as usize];
        let shape = ClumpShape::capsule(5, 2.0, 2.0 * r).unwrap();
        let expected = shape.volume_equivalent_diameter();
        let got = (6.0 * b.mass / (rho * PI)).cbrt();
        assert!((got - expected).abs() < 1e-12 * expected);
        assert!((capsule_sphere_diameter(5, 2.0, expected).unwrap() - 2.0 * r).abs() < 1e-12 * r, "d_s from d_v");
    }
    let mean = d_v.iter().sum::<f64>() / n as f64;
    let std = (d_v.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
    // A normal truncated at 2 sigma: std = sigma sqrt(1 - 2 * 2 phi(2) / (Phi(2) - Phi(-2))).
    let phi2 = (-2.0f64).exp() / (2.0 * PI).sqrt();
    let std_trunc = 0.1 * MM * (1.0 - 4.0 * phi2 / 0.954_499_736_103_642).sqrt();
    let se_mean = std_trunc / (n as f64).sqrt();
    println!(
        "volume-equivalent diameters of {n} capsules: mean {:.4} mm (1 mm +- {:.4}), std {:.4} mm (truncated normal {:.4}), range {:.4} to {:.4} mm",
        mean / MM,
        se_mean / MM,
        std / MM,
        std_trunc / MM,
        d_v.iter().cloned().fold(f64::INFINITY, f64::min) / MM,
        d_v.iter().cloned().fold(0.0, f64::max) / MM
    );
    assert!((mean - 1.0 * MM).abs() < 4.0 * se_mean, "mean");
    // The sample std of n = 250 has a relative standard error of about 1/sqrt(2 n) = 4.5%
    // (a little less for the light-tailed truncated normal): 4 of those.
    assert!((std / std_trunc - 1.0).abs() < 0.18, "std {std} vs {std_trunc}");
    assert!(d_v.iter().all(|d| (0.8 * MM * (1.0 - 1e-12)..=1.2 * MM * (1.0 + 1e-12)).contains(d)), "within the truncation");
    // The member spheres are smaller than d_v: five glued spheres of unit diameter (A_r = 2) hold
    // a little less than the spherocylinder of that size, pi/4 + pi/6 = 1.309.
    let shape = ClumpShape::capsule(5, 2.0, 1.0).unwrap();
    let spherocylinder = PI / 4.0 + PI / 6.0;
    println!(
        "A_r = 2 capsule of unit sphere diameter: V = {:.4} (spherocylinder {spherocylinder:.4}), d_v = {:.4}, d_s / d_v = {:.4}",
        shape.volume,
        shape.volume_equivalent_diameter(),
        1.0 / shape.volume_equivalent_diameter()
    );
    assert!(shape.volume < spherocylinder && shape.volume > 0.97 * spherocylinder);
}

#[test]
fn insertion_is_bit_reproducible_from_the_seed() {
    let (a, ..) = fill(3, true);
    let (b, ..) = fill(3, true);
    let (c, ..) = fill(4, true);
    assert_eq!(bits(&a), bits(&b), "same seed, same bits");
    assert_ne!(bits(&a), bits(&c), "another seed, another fill");
    // Without random orientation every row is along z.
    let (d, _, n) = fill(3, false);
    assert_eq!(n, COUNT);
    assert!(d.state.clumps.bodies.iter().all(|b| (b.axis() - Vec3::z()).norm() < 1e-12));
    println!("same seed: {} identical words; fixed orientation: all {n} rows along z", bits(&a).len());
}

#[test]
fn random_orientations_are_uniform() {
    // E|cos theta| = 1/2 and E cos^2 = 1/3 for every axis of a uniform rotation.
    let mut rng = seeded_rng(1);
    let n = 40_000;
    let (mut abs_z, mut x2) = (0.0, 0.0);
    for _ in 0..n {
        let q = demcal_core::clump_insertion::random_orientation(&mut rng);
        abs_z += (q * Vec3::z()).z.abs();
        x2 += (q * Vec3::x()).y.powi(2);
    }
    let (abs_z, x2) = (abs_z / n as f64, x2 / n as f64);
    let (se1, se2) = ((1.0f64 / 12.0 / n as f64).sqrt(), (4.0f64 / 45.0 / n as f64).sqrt());
    println!("{n} random rotations: E|z . R z| = {abs_z:.4} (0.5 +- {se1:.4}), E (y . R x)^2 = {x2:.4} (1/3 +- {se2:.4})");
    assert!((abs_z - 0.5).abs() < 4.0 * se1 && (x2 - 1.0 / 3.0).abs() < 4.0 * se2);
}
