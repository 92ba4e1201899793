//! Random non-overlapping insertion of clumps (glued-sphere capsules) into a region, seeded.
//!
//! **Size of a clump: the volume-equivalent diameter.** A size distribution for clumps applies
//! to the diameter of the sphere of the same volume as the clump (the union of its spheres),
//! `d_v = (6 V / pi)^(1/3)`. That `d_v` is the particle size `d` of the thesis's Pi groups
//! (`W / (E' d)`, `sigma / E'` with `d` a length of the particle, Bond numbers `F / (sigma d^2)`):
//! a capsule and a sphere of the same `d` have the same mass, so beds of either at one packing
//! fraction hold the same number of bodies per volume. The member spheres of a capsule of aspect
//! ratio `A_r` from `n` spheres then have the diameter
//! `d_s = d_v (pi / (6 V_1))^(1/3)`, with `V_1` the volume of the same capsule of unit sphere
//! diameter ([`capsule_sphere_diameter`]).

use crate::clump::{ClumpShape, ClumpSpec};
use crate::error::{CoreError, Result};
use crate::insertion::{sphere_is_free, Region, SeededRng, SizeDistribution};
use crate::math::{Quat, Vec3};
use crate::simulation::Simulation;
use rand::Rng;
use std::collections::HashMap;
use std::f64::consts::PI;

/// How to place clumps.
#[derive(Clone, Debug, PartialEq)]
pub struct ClumpInsertSpec {
    /// Where the whole clump (every member sphere) must lie.
    pub region: Region,
    pub material: u16,
    pub rotation_locked: bool,
    /// Uniformly random orientations (otherwise every row along z).
    pub random_orientation: bool,
    pub velocity: Vec3,
}

impl ClumpShape {
    /// `(6 V / pi)^(1/3)`: the diameter of the sphere of the clump's volume (the `d` of the Pi
    /// groups, see [`crate::clump_insertion`]).
    pub fn volume_equivalent_diameter(&self) -> f64 {
        (6.0 * self.volume / PI).cbrt()
    }

    /// Distance from the centre of mass to the farthest point of the clump.
    pub fn bounding_radius(&self) -> f64 {
        self.spheres.iter().map(|s| s.centre.norm() + s.radius).fold(0.0, f64::max)
    }
}

/// The member sphere diameter of the capsule (`n` spheres, aspect ratio `aspect_ratio`) whose
/// volume-equivalent diameter is `d_v`.
pub fn capsule_sphere_diameter(n: usize, aspect_ratio: f64, d_v: f64) -> Result<f64> {
    let unit = ClumpShape::capsule(n, aspect_ratio, 1.0)?;
    Ok(d_v * (PI / (6.0 * unit.volume)).cbrt())
}

/// Shapes for [`insert_random_clumps`]: capsules of `n` spheres and aspect ratio `aspect_ratio`
/// whose volume-equivalent diameters follow `sizes`.
pub fn capsules_by_volume_equivalent_diameter(
    n: usize,
    aspect_ratio: f64,
    sizes: SizeDistribution,
) -> Result<impl FnMut(&mut SeededRng) -> Result<ClumpShape>> {
    sizes.validate()?;
    let unit = ClumpShape::capsule(n, aspect_ratio, 1.0)?;
    let scale = (PI / (6.0 * unit.volume)).cbrt();
    Ok(move |rng: &mut SeededRng| ClumpShape::capsule(n, aspect_ratio, sizes.sample(rng) * scale))
}

/// A uniformly random rotation (Shoemake's method: three uniforms, the same stream everywhere).
pub fn random_orientation(rng: &mut SeededRng) -> Quat {
    let (u1, u2, u3): (f64, f64, f64) = (rng.gen(), rng.gen(), rng.gen());
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    let (t2, t3) = (2.0 * PI * u2, 2.0 * PI * u3);
    Quat::new_normalize(nalgebra::Quaternion::new(b * t3.cos(), a * t2.sin(), a * t2.cos(), b * t3.sin()))
}

/// Inserts up to `count` rigid clumps at random positions (and orientations, with
/// `spec.random_orientation`) where none of their member spheres overlaps an existing particle
/// (of any clump or none) or an enabled wall, periodic boundaries respected. Every member lies
/// inside `spec.region`, except along a periodic axis that a box region spans whole, where
/// clumps may straddle the periodic boundary. The shapes are
/// drawn first, `count` of them, from `shape_for` (e.g. [`capsules_by_volume_equivalent_diameter`]);
/// then each is placed with up to `attempts_per_clump` tries. Returns how many were inserted; stops
/// at the first clump that finds no room. Reproducible bit for bit from the seed of `rng`.
pub fn insert_random_clumps(
    sim: &mut Simulation,
    spec: &ClumpInsertSpec,
    mut shape_for: impl FnMut(&mut SeededRng) -> Result<ClumpShape>,
    count: usize,
    rng: &mut SeededRng,
    attempts_per_clump: usize,
) -> Result<usize> {
    if spec.material as usize >= sim.state.materials.len() {
        return Err(CoreError::config(format!("clump insertion: material index {} is not defined", spec.material)));
    }
    let shapes: Vec<ClumpShape> = (0..count).map(|_| shape_for(rng)).collect::<Result<_>>()?;
    let r_max_new = shapes.iter().flat_map(|s| s.spheres.iter().map(|m| m.radius)).fold(0.0, f64::max);
    let cell = (2.0 * r_max_new).max(2.0 * sim.particles().max_radius());
    if !(cell > 0.0) {
        return Ok(0);
    }
    let domain = sim.state.domain;
    // Cells at least `cell` wide (a whole number of them along each axis, so that a periodic
    // axis wraps onto whole cells and the 3x3x3 stencil reaches every sphere within `cell`).
    let ncell: [i64; 3] = std::array::from_fn(|a| ((domain.hi[a] - domain.lo[a]) / cell).floor().max(1.0) as i64);
    let width: [f64; 3] = std::array::from_fn(|a| ((domain.hi[a] - domain.lo[a]) / ncell[a] as f64).max(cell));
    let index = |p: &Vec3| -> [i64; 3] { std::array::from_fn(|a| ((p[a] - domain.lo[a]) / width[a]).floor() as i64) };
    let mut grid: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
    for (i, p) in sim.particles().position.iter().enumerate() {
        grid.entry(index(p)).or_default().push(i);
    }
    let mut inserted = 0;
    let mut members: Vec<Vec3> = Vec::new();
    'outer: for shape in shapes {
        let margin = shape.bounding_radius();
        for _ in 0..attempts_per_clump {
            let mut centre = spec.region.sample(rng, margin);
            // Along a periodic axis that the region spans whole, a clump may straddle the
            // boundary: no margin there.
            if let Region::Box { lo, hi } = &spec.region {
                for a in 0..3 {
                    if domain.periodic[a] && lo[a] <= domain.lo[a] && hi[a] >= domain.hi[a] {
                        centre[a] = rng.gen_range(domain.lo[a]..domain.hi[a]);
                    }
                }
            }
            let centre = domain.wrap(centre);
            let orientation = if spec.random_orientation { random_orientation(rng) } else { Quat::identity() };
            members.clear();
            members.extend(shape.spheres.iter().map(|s| domain.wrap(centre + orientation * s.centre)));
            let free = shape.spheres.iter().zip(&members).all(|(s, x)| sphere_is_free(sim, &grid, &index, &ncell, x, s.radius));
            if !free {
                continue;
            }
            sim.add_clump(&ClumpSpec {
                shape: shape.clone(),
                position: centre,
                orientation,
                velocity: spec.velocity,
                angular_velocity: Vec3::zeros(),
                material: spec.material,
                rotation_locked: spec.rotation_locked,
            })?;
            let body = sim.state.clumps.bodies.last().expect("just added");
            for &m in &body.members {
                let i = m as usize;
                grid.entry(index(&sim.particles().position[i])).or_default().push(i);
            }
            inserted += 1;
            continue 'outer;
        }
        break;
    }
    Ok(inserted)
}
