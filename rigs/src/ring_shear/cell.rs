//! The periodic finned-plate cell (thesis section 4.2, Fig. 4.2) and its stages.

use super::config::{Resolved, RingShearConfig};
use crate::common;
use demcal_core::domain::Domain;
use demcal_core::error::{CoreError, Result};
use demcal_core::insertion::{fill_to_height, seeded_rng, InsertSpec, Region, SizeDistribution};
use demcal_core::math::Vec3;
use demcal_core::registry::Registry;
use demcal_core::rig::{StageClock, StageTime};
use demcal_core::scene::SceneBuilder;
use demcal_core::simulation::Simulation;
use demcal_core::walls::{Servo, WallBody, WallMotion, WallShape};

pub const BOTTOM: &str = "bottom_plate";
pub const TOP: &str = "top_plate";

/// One sample of the top plate's stresses during shear.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct Sample {
    pub time_s: f64,
    /// Bottom plate travel since the start of the stage (m).
    pub travel_m: f64,
    /// Shear stress on the top plate (Pa).
    pub tau_pa: f64,
    /// Normal stress on the top plate (Pa).
    pub sigma_pa: f64,
    /// Top plate height (m).
    pub top_z_m: f64,
}

pub struct Cell {
    pub sim: Simulation,
    pub dims: Resolved,
    pub area: f64,
    /// The largest pair overlap over the smaller radius seen at the shear samples.
    pub max_overlap_fraction: f64,
}

/// The top plate's servo (PI). The proportional gain keeps the loop gain `kp dt K / F` near
/// 0.05 for a bed stiffness `K = 0.2 E' A / H` (a dense bed's constrained modulus is a fraction
/// of E'); the integral time, 400 steps, is some twenty response times of the plate-bed loop, so
/// the plate follows the bed's dilation during shear without a standing error. It approaches
/// an untouched bed at 20 d/s.
pub fn servo(cfg: &RingShearConfig, dims: &Resolved, target_force: f64, dt: f64) -> Servo {
    let sigma = target_force / (dims.length * dims.width);
    let kp = 0.25 * sigma * dims.separation / (cfg.particles.effective_modulus_pa * dt);
    let ki = kp / (400.0 * dt);
    Servo::new(-Vec3::z(), target_force, kp, ki, 20.0 * dims.d, 200)
}

impl Cell {
    /// Builds the cell with the top plate raised, fills it until the settled bed reaches the
    /// plate separation, and settles.
    pub fn fill(cfg: &RingShearConfig, registry: &Registry, threads: usize) -> Result<Cell> {
        Self::fill_timed(cfg, registry, threads, &mut Vec::new())
    }

    /// [`Cell::fill`], adding the CPU times of its stages to `times`: `fill` (insertion, the
    /// trim to the plate separation and the seating of the top plate) and `settle` (the settling
    /// after each insertion round).
    pub fn fill_timed(cfg: &RingShearConfig, registry: &Registry, threads: usize, times: &mut Vec<StageTime>) -> Result<Cell> {
        let mut whole = StageClock::start();
        let mut settle_time = StageTime { stage: "settle".into(), cpu_s: 0.0, wall_s: 0.0 };
        let dims = cfg.resolve();
        let d = dims.d;
        let (l, w, sep) = (dims.length, dims.width, dims.separation);
        let top0 = 2.6 * sep + dims.fin_height;
        let domain = Domain::new(Vec3::zeros(), Vec3::new(l, w, top0 + 2.0 * d), [true, true, false]);
        let contact = common::contact(cfg.contact.as_ref(), registry)?;
        if cfg.particles.rolling_friction > 0.0 && contact.rolling.is_none() {
            return Err(CoreError::Rig {
                rig: "ring_shear".into(),
                message: format!(
                    "particles.rolling_friction = {} needs a rolling law in [contact]: rolling = \"epsd\" (type C) or \"constant_torque\" (type A)",
                    cfg.particles.rolling_friction
                ),
            });
        }
        let particle_material = cfg.particles.material();
        let wall_material = cfg.wall.material(&particle_material);
        let pitch = l / dims.fin_count as f64;
        let half_fin = Vec3::new(0.5 * dims.fin_thickness, w, 0.5 * dims.fin_height);
        let mut bottom = vec![(WallShape::infinite_plane(Vec3::z()), Vec3::new(0.5 * l, 0.5 * w, 0.0), "wall")];
        let mut top = vec![(WallShape::infinite_plane(-Vec3::z()), Vec3::new(0.5 * l, 0.5 * w, top0), "wall")];
        for k in 0..dims.fin_count {
            let x = (k as f64 + 0.5) * pitch;
            bottom.push((WallShape::Box { half: half_fin }, Vec3::new(x, 0.5 * w, 0.5 * dims.fin_height), "wall"));
            // Top fins offset by half a pitch.
            let xt = (x + 0.5 * pitch) % l;
            top.push((WallShape::Box { half: half_fin }, Vec3::new(xt, 0.5 * w, top0 - 0.5 * dims.fin_height), "wall"));
        }
        let mut settings = common::settings(d, cfg.protocol.gravity_m_s2, threads);
        settings.max_overlap_fraction = cfg.protocol.max_overlap_fraction;
        let mut sim = SceneBuilder::new(domain)
            .material(particle_material)
            .material(wall_material)
            .contact(contact)
            .settings(settings)
            .wall(WallBody::new(BOTTOM, WallMotion::Fixed), bottom)
            .wall(WallBody::new(TOP, WallMotion::Fixed), top)
            .build(registry)?;
        // The time step from the Rayleigh time of the spheres that touch: the mean particle's,
        // or for capsules their member spheres' (0.63 d at A_r = 3: a step from the
        // volume-equivalent diameter is too long for the spheres in contact), set before any
        // particle exists from the material directly.
        let contact_diameter = if cfg.particles.is_capsule() {
            demcal_core::clump_insertion::capsule_sphere_diameter(cfg.particles.spheres_per_capsule, cfg.particles.aspect_ratio, d)?
        } else {
            d
        };
        let dt = dims.dt_fraction * demcal_core::timestep::rayleigh_time(0.5 * contact_diameter, sim.state.materials.get(0));
        sim.set_dt(dt)?;
        let sd = cfg.particles.psd_relative_std * d;
        let sizes = match cfg.particles.distribution.as_str() {
            "log_normal" => SizeDistribution::LogNormal { mean: d, std: sd },
            _ => SizeDistribution::Normal { mean: d, std: sd, truncate_sigmas: 2.0 },
        };
        let spec = InsertSpec {
            region: Region::Box { lo: [0.0, 0.0, dims.fin_height], hi: [l, w, top0 - dims.fin_height - 0.05 * d] },
            sizes,
            material: 0,
            rotation_locked: cfg.particles.rotation_locked,
            velocity: Vec3::zeros(),
        };
        let mut rng = seeded_rng(cfg.seed);
        let g = cfg.protocol.gravity_m_s2.max(1e-12);
        let ke_fraction = cfg.protocol.settle_energy_fraction;
        let mut settle = |sim: &mut Simulation| {
            let mut clock = StageClock::start();
            let r = settle(sim, g, d, ke_fraction);
            let t = clock.lap("settle");
            settle_time.cpu_s += t.cpu_s;
            settle_time.wall_s += t.wall_s;
            r
        };
        if cfg.particles.is_capsule() {
            fill_capsules(&mut sim, cfg, &spec, sep, &mut rng, &mut settle)?;
        } else {
            fill_to_height(&mut sim, &spec, sep, &mut rng, 8, &mut settle)?;
        }
        // Scrape the bed flush with the plate separation, as a ring shear sample is levelled
        // with the top of the ring before the lid goes on: every particle (a clump as a whole)
        // that reaches above it is taken out. Then seat the lid on the levelled bed with its
        // fins in it: the plate face at the separation, and the particles in the fins' slots
        // taken out. A plate lowered onto the bed fin tips first, or seated on the one highest
        // particle of a rough top, carries the load on its fin tips (1/12 of the plate area at
        // `quick`, so 12 sigma_end) until its face reaches the bed; where the bed is cohesive
        // the face never does, and the spheres under the tips take overlaps of 0.3 of their
        // radius (capsules at sigma_end / E' = 6.9e-4: the bearing capacity of a strip 0.5 d
        // wide in a bed of c = 600 Pa and phi = 45 deg is some 100 kPa).
        let p = sim.particles();
        let keep: Vec<bool> = (0..p.len()).map(|i| p.position[i].z + p.radius[i] <= sep).collect();
        sim.remove_particles(&keep);
        let drop = top0 - sep;
        if drop > 0.0 {
            sim.body_mut(TOP)?.displacement.z = -drop;
            let clearance = 0.05 * d;
            let top = sim.body_index(TOP)?;
            let shift = sim.state.bodies[top].displacement;
            let fins: Vec<(WallShape, Vec3)> = sim
                .state
                .primitives
                .iter()
                .filter(|q| q.body == top && matches!(q.shape, WallShape::Box { .. }))
                .map(|q| (q.shape.clone(), q.origin + shift))
                .collect();
            let domain = sim.state.domain;
            let p = sim.particles();
            let keep: Vec<bool> = (0..p.len())
                .map(|i| {
                    fins.iter().all(|(shape, origin)| {
                        shape.closest(&domain.minimum_image(p.position[i] - origin)).is_none_or(|s| s.distance >= p.radius[i] + clearance)
                    })
                })
                .collect();
            sim.remove_particles(&keep);
            sim.invalidate_neighbors();
        }
        let area = l * w;
        let mut fill_time = whole.lap("fill");
        fill_time.cpu_s = (fill_time.cpu_s - settle_time.cpu_s).max(0.0);
        fill_time.wall_s = (fill_time.wall_s - settle_time.wall_s).max(0.0);
        times.push(fill_time);
        times.push(settle_time);
        Ok(Cell { sim, dims, area, max_overlap_fraction: 0.0 })
    }

    /// Lowers the top plate under servo control to the target normal stress and waits until
    /// the window mean holds it within 2%.
    pub fn consolidate(&mut self, cfg: &RingShearConfig, sigma: f64) -> Result<()> {
        let target = sigma * self.area;
        let servo = servo(cfg, &self.dims, target, self.sim.dt());
        self.sim.set_motion(TOP, WallMotion::Servo(servo))?;
        let dt = self.sim.dt();
        let max_steps = (3.0 / dt) as u64;
        let mut steps = 0;
        // Held when the servo's window mean is within 2% of the target and the plate has
        // stopped (moving less than 0.01 d per 1,000 steps).
        while steps < max_steps {
            let z0 = self.sim.body(TOP).unwrap().displacement.z;
            self.sim.run_steps(1000)?;
            steps += 1000;
            let b = self.sim.body(TOP).unwrap();
            let WallMotion::Servo(s) = &b.motion else { unreachable!() };
            if (s.window_mean() - target).abs() < 0.02 * target && (b.displacement.z - z0).abs() < 0.01 * self.dims.d {
                return Ok(());
            }
        }
        Err(CoreError::Rig { rig: "ring_shear".into(), message: format!("the top plate did not hold {sigma:.1} Pa within 3 s; check the servo or the bed") })
    }

    /// Moves the bottom plate by `travel` at the wall speed, sampling the top plate; the servo
    /// holds `sigma`.
    pub fn shear(&mut self, cfg: &RingShearConfig, travel: f64, mut progress: impl FnMut(f64)) -> Result<Vec<Sample>> {
        let v = self.dims.wall_speed;
        self.sim.set_motion(BOTTOM, WallMotion::Velocity(Vec3::new(v, 0.0, 0.0)))?;
        let dt = self.sim.dt();
        let sample_travel = self.dims.window_travel / cfg.protocol.samples_per_window.max(1) as f64;
        let every = ((sample_travel / v / dt).round() as u64).max(1);
        let steps = (travel / v / dt).round() as u64;
        let x0 = self.sim.body(BOTTOM).unwrap().displacement.x;
        let mut out = Vec::with_capacity((steps / every) as usize + 1);
        let mut done = 0;
        while done < steps {
            let n = every.min(steps - done);
            self.sim.run_steps(n)?;
            done += n;
            let top = self.sim.body(TOP).unwrap();
            let bottom = self.sim.body(BOTTOM).unwrap();
            out.push(Sample {
                time_s: self.sim.time(),
                travel_m: bottom.displacement.x - x0,
                tau_pa: top.force.x / self.area,
                sigma_pa: top.force.z / self.area,
                top_z_m: top.displacement.z,
            });
            self.max_overlap_fraction = self.max_overlap_fraction.max(self.sim.max_overlap_fraction());
            progress(done as f64 / steps as f64);
        }
        self.sim.set_motion(BOTTOM, WallMotion::Fixed)?;
        Ok(out)
    }

    /// Bulk density of the bed between the plates (particle mass over the volume between the
    /// plate surfaces, fins excluded).
    pub fn bulk_density(&self) -> f64 {
        let (h, mass) = self.bed_height_and_mass();
        let fins = 2.0 * self.dims.fin_count as f64 * self.dims.fin_thickness * self.dims.width * self.dims.fin_height;
        mass / (self.area * h - fins)
    }

    pub fn solid_fraction(&self) -> f64 {
        self.bulk_density() / self.sim.state.materials.get(0).density_kg_m3
    }

    /// Current plate gap and particle mass.
    pub fn bed_height_and_mass(&self) -> (f64, f64) {
        let top = self.sim.body(TOP).unwrap();
        let origin = self.sim.state.primitives.iter().find(|p| self.sim.state.bodies[p.body].name == TOP).unwrap().origin;
        let h = origin.z + top.displacement.z;
        (h, self.sim.particles().mass.iter().sum())
    }

    /// The bed weight over the plate area relative to `sigma` (gravity is not a Pi group).
    pub fn bed_weight_ratio(&self, sigma: f64, g: f64) -> f64 {
        let (_, m) = self.bed_height_and_mass();
        m * g / self.area / sigma
    }
}

/// Insert, settle, top up with capsules (random orientations) until the settled bed reaches
/// `target` (at most 8 rounds).
fn fill_capsules(
    sim: &mut Simulation,
    cfg: &RingShearConfig,
    spec: &InsertSpec,
    target: f64,
    rng: &mut demcal_core::insertion::SeededRng,
    settle: &mut impl FnMut(&mut Simulation) -> Result<()>,
) -> Result<()> {
    use demcal_core::clump_insertion::{capsules_by_volume_equivalent_diameter, insert_random_clumps, ClumpInsertSpec};
    let p = &cfg.particles;
    let mut shapes = capsules_by_volume_equivalent_diameter(p.spheres_per_capsule, p.aspect_ratio, spec.sizes.clone())?;
    let clump_spec = ClumpInsertSpec {
        region: spec.region.clone(),
        material: spec.material,
        rotation_locked: spec.rotation_locked,
        random_orientation: true,
        velocity: Vec3::zeros(),
    };
    let mean_volume = std::f64::consts::PI / 6.0 * spec.sizes.mean().powi(3);
    for _ in 0..8 {
        let count = ((spec.region.volume() * 0.25 / mean_volume).ceil() as usize).max(1);
        let added = insert_random_clumps(sim, &clump_spec, &mut shapes, count, rng, 300)?;
        settle(sim)?;
        if sim.bed_height(2, 0.97) + spec.sizes.mean() >= target || added == 0 {
            break;
        }
    }
    Ok(())
}

/// Runs until the mean kinetic energy per particle is below `fraction` of m g d (at most 3 s).
pub fn settle(sim: &mut Simulation, g: f64, d: f64, fraction: f64) -> Result<()> {
    let n = sim.particles().len().max(1) as f64;
    let mean_mass = sim.particles().mass.iter().sum::<f64>() / n;
    let threshold = fraction * mean_mass * g * d;
    let dt = sim.dt();
    let max = (3.0 / dt) as u64;
    let mut steps = 0;
    // At least 0.05 s so a freshly inserted cloud falls.
    sim.run_steps((0.05 / dt) as u64)?;
    while steps < max {
        sim.run_steps(200)?;
        steps += 200;
        if sim.kinetic_energy() / n < threshold {
            return Ok(());
        }
    }
    Ok(())
}
