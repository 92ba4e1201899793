//! Random non-overlapping insertion of spheres into a region, seeded.

use crate::error::{CoreError, Result};
use crate::math::Vec3;
use crate::particles::SphereSpec;
use crate::simulation::Simulation;
use rand::Rng;
use rand_distr::{Distribution, LogNormal, Normal};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// The seeded generator used everywhere (ChaCha8: the same stream on every platform and
/// version of rand).
pub type SeededRng = rand_chacha::ChaCha8Rng;

pub fn seeded_rng(seed: u64) -> SeededRng {
    rand::SeedableRng::seed_from_u64(seed)
}

/// Diameter distributions (all in metres).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum SizeDistribution {
    Constant {
        diameter: f64,
    },
    /// Normal, truncated at `truncate_sigmas` standard deviations (resampled outside).
    Normal {
        mean: f64,
        std: f64,
        #[serde(default = "default_truncation")]
        truncate_sigmas: f64,
    },
    /// Log-normal with the given mean and standard deviation of the diameter itself.
    LogNormal {
        mean: f64,
        std: f64,
    },
}

fn default_truncation() -> f64 {
    2.0
}

impl SizeDistribution {
    pub fn validate(&self) -> Result<()> {
        let ok = match self {
            SizeDistribution::Constant { diameter } => *diameter > 0.0,
            SizeDistribution::Normal { mean, std, truncate_sigmas } => {
                *mean > 0.0 && *std >= 0.0 && *truncate_sigmas > 0.0 && mean - truncate_sigmas * std > 0.0
            }
            SizeDistribution::LogNormal { mean, std } => *mean > 0.0 && *std >= 0.0,
        };
        if ok {
            Ok(())
        } else {
            Err(CoreError::config(format!("size distribution {self:?}: diameters must stay positive (mean > 0, std >= 0, mean - truncate_sigmas * std > 0)")))
        }
    }

    pub fn sample(&self, rng: &mut SeededRng) -> f64 {
        match *self {
            SizeDistribution::Constant { diameter } => diameter,
            SizeDistribution::Normal { mean, std, truncate_sigmas } => {
                if std == 0.0 {
                    return mean;
                }
                let n = Normal::new(mean, std).unwrap();
                loop {
                    let d: f64 = n.sample(rng);
                    if (d - mean).abs() <= truncate_sigmas * std {
                        return d;
                    }
                }
            }
            SizeDistribution::LogNormal { mean, std } => {
                if std == 0.0 {
                    return mean;
                }
                let s2 = (1.0 + (std / mean).powi(2)).ln();
                LogNormal::new(mean.ln() - 0.5 * s2, s2.sqrt()).unwrap().sample(rng)
            }
        }
    }

    pub fn mean(&self) -> f64 {
        match *self {
            SizeDistribution::Constant { diameter } => diameter,
            SizeDistribution::Normal { mean, .. } | SizeDistribution::LogNormal { mean, .. } => mean,
        }
    }

    /// An upper bound used for grids (the truncation, or mean + 5 std for log-normal).
    pub fn max(&self) -> f64 {
        match *self {
            SizeDistribution::Constant { diameter } => diameter,
            SizeDistribution::Normal { mean, std, truncate_sigmas } => mean + truncate_sigmas * std,
            SizeDistribution::LogNormal { mean, std } => mean + 5.0 * std,
        }
    }
}

/// Where to insert.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Region {
    Box {
        lo: [f64; 3],
        hi: [f64; 3],
    },
    /// A vertical cylinder (axis z) from `base` up by `height`.
    Cylinder {
        base: [f64; 3],
        radius: f64,
        height: f64,
    },
}

impl Region {
    /// A random point where a sphere of radius `margin` lies inside the region.
    pub(crate) fn sample(&self, rng: &mut SeededRng, margin: f64) -> Vec3 {
        match self {
            Region::Box { lo, hi } => Vec3::new(
                rng.gen_range(lo[0] + margin..(hi[0] - margin).max(lo[0] + margin + 1e-300)),
                rng.gen_range(lo[1] + margin..(hi[1] - margin).max(lo[1] + margin + 1e-300)),
                rng.gen_range(lo[2] + margin..(hi[2] - margin).max(lo[2] + margin + 1e-300)),
            ),
            Region::Cylinder { base, radius, height } => {
                let r = (radius - margin).max(0.0);
                let (x, y) = loop {
                    let x: f64 = rng.gen_range(-1.0..1.0);
                    let y: f64 = rng.gen_range(-1.0..1.0);
                    if x * x + y * y <= 1.0 {
                        break (x * r, y * r);
                    }
                };
                Vec3::new(base[0] + x, base[1] + y, base[2] + rng.gen_range(margin..(height - margin).max(margin + 1e-300)))
            }
        }
    }
    pub fn volume(&self) -> f64 {
        match self {
            Region::Box { lo, hi } => (hi[0] - lo[0]) * (hi[1] - lo[1]) * (hi[2] - lo[2]),
            Region::Cylinder { radius, height, .. } => std::f64::consts::PI * radius * radius * height,
        }
    }
}

/// What to insert.
#[derive(Clone, Debug, PartialEq)]
pub struct InsertSpec {
    pub region: Region,
    pub sizes: SizeDistribution,
    pub material: u16,
    pub rotation_locked: bool,
    pub velocity: Vec3,
}

/// Inserts up to `count` spheres at random non-overlapping positions (not overlapping existing
/// particles or walls either). Returns how many were inserted; stops early when
/// `attempts_per_particle` successive tries fail.
pub fn insert_random(sim: &mut Simulation, spec: &InsertSpec, count: usize, rng: &mut SeededRng, attempts_per_particle: usize) -> Result<usize> {
    spec.sizes.validate()?;
    let density = sim.state.materials.get(spec.material as usize).density_kg_m3;
    let cell = spec.sizes.max().max(2.0 * sim.particles().max_radius());
    let domain = sim.state.domain;
    // Cells indexed from the domain's lower corner; periodic axes wrap modulo their count.
    // Along periodic axes a whole number of cells no smaller than `cell`, so the last and the
    // first cell are neighbours across the boundary.
    let ncell: [i64; 3] = std::array::from_fn(|a| ((domain.hi[a] - domain.lo[a]) / cell).floor().max(1.0) as i64);
    let size: [f64; 3] = std::array::from_fn(|a| if domain.periodic[a] { (domain.hi[a] - domain.lo[a]) / ncell[a] as f64 } else { cell });
    let index = |p: &Vec3| -> [i64; 3] {
        std::array::from_fn(|a| {
            let k = ((p[a] - domain.lo[a]) / size[a]).floor() as i64;
            if domain.periodic[a] {
                k.clamp(0, ncell[a] - 1)
            } else {
                k
            }
        })
    };
    let mut grid: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
    for (i, p) in sim.particles().position.iter().enumerate() {
        grid.entry(index(p)).or_default().push(i);
    }
    let mut inserted = 0;
    'outer: for _ in 0..count {
        let d = spec.sizes.sample(rng);
        let r = 0.5 * d;
        for _ in 0..attempts_per_particle {
            let x = domain.wrap(spec.region.sample(rng, r));
            if !sphere_is_free(sim, &grid, &index, &ncell, &x, r) {
                continue;
            }
            let k = index(&x);
            let i = sim.particles_mut().push(SphereSpec {
                position: x,
                velocity: spec.velocity,
                radius: r,
                material: spec.material,
                density,
                rotation_locked: spec.rotation_locked,
            });
            grid.entry(k).or_default().push(i);
            inserted += 1;
            continue 'outer;
        }
        break;
    }
    sim.after_particles_changed();
    Ok(inserted)
}

/// Repeats insert, settle, top up until the settled bed reaches `target_height` (its highest
/// sphere surface along z), at most `max_rounds` times. `settle` runs the simulation until
/// the bed is at rest. Returns the settled bed top.
pub fn fill_to_height(
    sim: &mut Simulation,
    spec: &InsertSpec,
    target_height: f64,
    rng: &mut SeededRng,
    max_rounds: usize,
    mut settle: impl FnMut(&mut Simulation) -> Result<()>,
) -> Result<f64> {
    let mean_vol = std::f64::consts::PI / 6.0 * spec.sizes.mean().powi(3);
    for _ in 0..max_rounds {
        let count = ((spec.region.volume() * 0.35 / mean_vol).ceil() as usize).max(1);
        let added = insert_random(sim, spec, count, rng, 200)?;
        settle(sim)?;
        let top = if sim.particles().is_empty() { f64::NEG_INFINITY } else { sim.bed_height(2, 0.97) + spec.sizes.mean() };
        if top >= target_height || added == 0 {
            return Ok(top);
        }
    }
    Ok(sim.bed_height(2, 0.97) + spec.sizes.mean())
}

/// Whether a sphere at `x` (radius `r`) overlaps no particle of the grid and no enabled wall.
pub(crate) fn sphere_is_free(
    sim: &Simulation,
    grid: &HashMap<[i64; 3], Vec<usize>>,
    index: &impl Fn(&Vec3) -> [i64; 3],
    ncell: &[i64; 3],
    x: &Vec3,
    r: f64,
) -> bool {
    let domain = sim.state.domain;
    let k = index(x);
    for dz in -1..=1i64 {
        for dy in -1..=1i64 {
            for dx in -1..=1i64 {
                let mut c = [k[0] + dx, k[1] + dy, k[2] + dz];
                for a in 0..3 {
                    if domain.periodic[a] {
                        c[a] = c[a].rem_euclid(ncell[a]);
                    }
                }
                if let Some(list) = grid.get(&c) {
                    for &j in list {
                        let p = sim.particles();
                        if domain.minimum_image(x - p.position[j]).norm() < r + p.radius[j] {
                            return false;
                        }
                    }
                }
            }
        }
    }
    for prim in &sim.state.primitives {
        let body = &sim.state.bodies[prim.body];
        if !body.enabled {
            continue;
        }
        let origin = prim.origin + body.displacement;
        if let Some(sp) = prim.shape.closest(&domain.minimum_image(x - origin)) {
            if sp.distance < r {
                return false;
            }
        }
    }
    true
}
