//! One Flodex run (thesis section 4.3, Fig. 4.5 and 4.6): build the cylinder, the orifice plate
//! and the stopper, fill from the factory with random positions and zero velocity, settle, measure
//! the bottom stress, open the orifice and discharge until the flow stops or the time limit, then
//! judge the clear hole.

use super::config::{rig_err, Dimensions, FlodexConfig};
use crate::common;
use demcal_core::clump_insertion::{capsules_by_volume_equivalent_diameter, insert_random_clumps, ClumpInsertSpec};
use demcal_core::domain::Domain;
use demcal_core::error::Result;
use demcal_core::insertion::{insert_random, seeded_rng, InsertSpec, Region, SizeDistribution};
use demcal_core::material::InteractionOverride;
use demcal_core::math::Vec3;
use demcal_core::registry::Registry;
use demcal_core::scene::SceneBuilder;
use demcal_core::simulation::Simulation;
use demcal_core::walls::{WallBody, WallMotion, WallShape};
use demcal_plot::{Figure, Plot, Style};
use serde::Serialize;
use std::path::PathBuf;

pub const CYLINDER: &str = "cylinder";
pub const PLATE: &str = "orifice_plate";
pub const STOPPER: &str = "stopper";
pub const SKIRT: &str = "skirt";

/// The bottom stress of the settled bed (section 6.5).
#[derive(Clone, Debug, Default, Serialize)]
pub struct BottomStress {
    /// Vertical force on the plate and stopper over the bottom area pi R^2 (time mean over the
    /// stress window).
    pub wall_pressure_pa: f64,
    /// rho_bulk g h.
    pub hydrostatic_pa: f64,
    /// Janssen: rho_b g R / (2 K mu_w) (1 - exp(-2 K mu_w h / R)).
    pub janssen_pa: f64,
    /// Bed height: the mean over a grid of the top surface (highest sphere top per cell).
    pub bed_height_m: f64,
    /// Particle mass over pi R^2 h.
    pub bulk_density_kg_m3: f64,
    /// Lateral stress ratio from the simulation: the depth integral of the wall's radial stress
    /// over that of the mean vertical stress (weight above a level less the wall's support above
    /// it, over the area).
    pub janssen_k: f64,
    /// Mobilized wall friction: the wall's vertical support over its radial load.
    pub wall_friction_mobilized: f64,
    /// The wall's vertical support over the bed weight.
    pub wall_load_fraction: f64,
    pub bed_mass_kg: f64,
}

/// One discharge sample.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct DischargeSample {
    /// Time since opening (s).
    pub t_s: f64,
    /// Mass below the orifice plane, removed particles included (kg).
    pub mass_kg: f64,
}

/// The result of one run.
#[derive(Clone, Debug, Serialize)]
pub struct Trial {
    pub orifice_diameter_m: f64,
    pub seed: u64,
    pub pass: bool,
    pub coverage_fraction: f64,
    pub flow_stopped: bool,
    pub flow_time_s: f64,
    pub discharged_mass_kg: f64,
    pub discharged_fraction: f64,
    /// Mean rate between 20% and 80% of the final discharged mass (kg/s), NaN if too little flowed.
    pub mass_flow_rate_kg_s: f64,
    pub particle_count: usize,
    pub fill_height_ratio: f64,
    /// Simulated time of the fill (insertion until the last batch has landed), s.
    pub fill_time_s: f64,
    /// Particles put back on top with `protocol.recycle` (0 without).
    pub recycled_count: usize,
    /// Bed surface height ([`bed_surface_height`]) at the end of the run.
    pub end_bed_height_m: f64,
    pub stress: BottomStress,
    pub discharge: Vec<DischargeSample>,
    /// CPU time of the trial's stages: `fill` (the cylinder built and filled), `settle` (the
    /// settling and the bottom-stress reading), `flow` (the stopper out until the flow stops).
    pub stage_times: Vec<demcal_core::rig::StageTime>,
    #[serde(skip)]
    pub side_view_svg: Option<Figure>,
}

/// What a run needs besides the config.
pub struct RunOptions<'a> {
    pub registry: &'a Registry,
    pub threads: usize,
    /// Where VTK snapshots go (only with `output.vtk`), and the file stem.
    pub vtk: Option<(PathBuf, String)>,
    /// Whether to open the orifice (false: fill, settle and measure the stress only).
    pub open: bool,
}

/// Builds the empty device: the cylinder (inner surface), the orifice plate at z = 0, the
/// stopper (a square plate just below the orifice, covering it) and a skirt (the cylinder's
/// surface continued below the plate down to the removal level).
///
/// The skirt keeps particles that stick to the plate's underside (cohesive laws) inside the
/// cylinder's radius: without it such a particle could roll out under the plate, around the
/// plate's outer rim (at R + d) and up outside the cylinder, which the inner-surface cylinder then
/// sees as an overlap of r + (rho - R) and expels at tens of m/s (the intermittent blow-ups of
/// JKR runs with free rotation).
pub fn build(cfg: &FlodexConfig, dims: &Dimensions, orifice: f64, registry: &Registry, threads: usize) -> Result<Simulation> {
    let d = dims.d;
    let r = dims.cylinder_radius;
    let top = dims.factory_base + dims.factory_height;
    let below = cfg.protocol.remove_below_d * d + 2.0 * d;
    let domain = Domain::new(Vec3::new(-r - 2.0 * d, -r - 2.0 * d, -below), Vec3::new(r + 2.0 * d, r + 2.0 * d, top + 2.0 * d), [false; 3]);
    let contact = common::contact(cfg.contact.as_ref(), registry)?;
    let pm = cfg.particles.material();
    let w = &cfg.wall;
    let wall = w.material(&pm);
    let over = InteractionOverride {
        materials: ["powder".into(), "wall".into()],
        restitution: Some(w.restitution),
        sliding_friction: Some(w.sliding_friction),
        rolling_friction: Some(0.0),
    };
    let settings = common::settings(d, cfg.protocol.gravity_m_s2, threads);
    let hole = 0.5 * orifice;
    // The cylinder extends from the plate to the top of the factory (so a raised factory's
    // particles cannot miss it); its height for the fill is `dims.cylinder_height`.
    let cyl_half = 0.5 * top;
    let skirt = (cfg.protocol.remove_below_d + 1.0) * d;
    let mut sim = SceneBuilder::new(domain)
        .material(pm)
        .material(wall)
        .interaction(over)
        .contact(contact)
        .settings(settings)
        .wall(
            WallBody::new(CYLINDER, WallMotion::Fixed),
            vec![(WallShape::CylinderInner { axis: Vec3::z(), radius: r, half_length: cyl_half }, Vec3::new(0.0, 0.0, cyl_half), "wall")],
        )
        .wall(
            WallBody::new(SKIRT, WallMotion::Fixed),
            vec![(WallShape::CylinderInner { axis: Vec3::z(), radius: r, half_length: 0.5 * skirt }, Vec3::new(0.0, 0.0, -0.5 * skirt), "wall")],
        )
        .wall(
            WallBody::new(PLATE, WallMotion::Fixed),
            vec![(WallShape::OrificePlate { normal: Vec3::z(), hole_radius: hole, outer_radius: r + d }, Vec3::zeros(), "wall")],
        )
        .wall(
            WallBody::new(STOPPER, WallMotion::Fixed),
            vec![(
                WallShape::Plane { normal: Vec3::z(), u: Vec3::x(), half_u: hole + 0.5 * d, half_v: hole + 0.5 * d },
                Vec3::new(0.0, 0.0, -dims.stopper_gap),
                "wall",
            )],
        )
        .build(registry)?;
    // Capsules: the Rayleigh time of their member spheres, the ones that touch.
    let contact_d = if cfg.particles.is_capsule() {
        demcal_core::clump_insertion::capsule_sphere_diameter(cfg.particles.spheres_per_capsule, cfg.particles.aspect_ratio, d)?
    } else {
        d
    };
    let dt = cfg.protocol.dt_fraction * demcal_core::timestep::rayleigh_time(0.5 * contact_d, sim.state.materials.get(0));
    sim.set_dt(dt)?;
    Ok(sim)
}

fn sizes(cfg: &FlodexConfig) -> SizeDistribution {
    let d = cfg.particles.mean_diameter_m;
    let sd = cfg.particles.psd_relative_std * d;
    if sd == 0.0 {
        SizeDistribution::Constant { diameter: d }
    } else {
        SizeDistribution::Normal { mean: d, std: sd, truncate_sigmas: 2.0 }
    }
}

/// Fills from the factory in batches (random positions, zero velocity): each batch is inserted
/// into the free room of the factory and falls for the time it takes to clear it, until the
/// particle count that fills `fill_fraction` of the height at `fill_solid_fraction` is in. Then
/// waits for the last batch to land (free fall from the factory top to the fill level).
pub fn fill(sim: &mut Simulation, cfg: &FlodexConfig, dims: &Dimensions, seed: u64) -> Result<()> {
    let d = dims.d;
    let pr = &cfg.protocol;
    let g = pr.gravity_m_s2.max(1e-9);
    let fill_h = pr.fill_fraction * dims.cylinder_height;
    let solid = pr.fill_solid_fraction.unwrap_or(if cfg.particles.is_capsule() { 0.4 } else { 0.6 });
    let vol = std::f64::consts::PI * dims.cylinder_radius.powi(2) * fill_h * solid;
    let mean_v = std::f64::consts::PI / 6.0 * d.powi(3) * (1.0 + 3.0 * cfg.particles.psd_relative_std.powi(2));
    let target = (vol / mean_v).round() as usize;
    let spec = InsertSpec {
        region: Region::Cylinder { base: [0.0, 0.0, dims.factory_base], radius: dims.factory_radius.min(dims.cylinder_radius), height: dims.factory_height },
        sizes: sizes(cfg),
        material: 0,
        rotation_locked: cfg.particles.rotation_locked,
        velocity: Vec3::zeros(),
    };
    let mut rng = seeded_rng(seed);
    let batch_time = (2.0 * dims.factory_height / g).sqrt();
    let dt = sim.dt();
    let mut idle = 0;
    // Capsules (random orientations) count as particles of their volume-equivalent diameter.
    let mut shapes = if cfg.particles.is_capsule() {
        Some(capsules_by_volume_equivalent_diameter(cfg.particles.spheres_per_capsule, cfg.particles.aspect_ratio, spec.sizes.clone())?)
    } else {
        None
    };
    let clump_spec =
        ClumpInsertSpec { region: spec.region.clone(), material: 0, rotation_locked: spec.rotation_locked, random_orientation: true, velocity: Vec3::zeros() };
    let count = |sim: &Simulation| if cfg.particles.is_capsule() { sim.state.clumps.len() } else { sim.particles().len() };
    while count(sim) < target {
        let left = target - count(sim);
        let added = match shapes.as_mut() {
            Some(shapes) => insert_random_clumps(sim, &clump_spec, shapes, left, &mut rng, 60)?,
            None => insert_random(sim, &spec, left, &mut rng, 60)?,
        };
        if added == 0 {
            idle += 1;
            // The factory is blocked by particles piled up to it (thesis Fig. 6.20).
            if idle > 20 {
                return Err(rig_err(format!(
                    "{CLOGGED}: {} of {target} particles inserted; the column reached the factory (use a wider factory or less cohesion)",
                    sim.particles().len()
                )));
            }
        } else {
            idle = 0;
        }
        sim.run_steps((batch_time / dt).ceil() as u64)?;
    }
    let fall = (2.0 * (dims.factory_base + dims.factory_height - fill_h).max(d) / g).sqrt();
    sim.run_steps((fall / dt).ceil() as u64)?;
    Ok(())
}

/// The bed's top surface: mean over square cells of 1.5 d inside R - d of the highest sphere top.
pub fn bed_surface_height(sim: &Simulation, dims: &Dimensions) -> f64 {
    let p = sim.particles();
    let cell = 1.5 * dims.d;
    let rr = dims.cylinder_radius - dims.d;
    let n = (2.0 * rr / cell).ceil().max(1.0) as usize;
    let mut top = vec![f64::NEG_INFINITY; n * n];
    for i in 0..p.len() {
        let x = p.position[i];
        if x.z < 0.0 || x.x * x.x + x.y * x.y > rr * rr {
            continue;
        }
        let ix = (((x.x + rr) / cell) as usize).min(n - 1);
        let iy = (((x.y + rr) / cell) as usize).min(n - 1);
        top[iy * n + ix] = top[iy * n + ix].max(x.z + p.radius[i]);
    }
    let v: Vec<f64> = top.into_iter().filter(|t| t.is_finite()).collect();
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// Runs the stress window and evaluates the bottom stress of the settled bed.
pub fn bottom_stress(sim: &mut Simulation, cfg: &FlodexConfig, dims: &Dimensions) -> Result<BottomStress> {
    let g = cfg.protocol.gravity_m_s2;
    let dt = sim.dt();
    let steps = ((cfg.protocol.stress_window_s / dt).ceil() as u64).max(1);
    let every = (steps / 50).max(1);
    let (mut f_bottom, mut f_wall_z, mut f_radial, mut samples) = (0.0, 0.0, 0.0, 0.0);
    let mut done = 0;
    let (ip, is, ic) = (sim.body_index(PLATE)?, sim.body_index(STOPPER)?, sim.body_index(CYLINDER)?);
    while done < steps {
        let k = every.min(steps - done);
        sim.run_steps(k)?;
        done += k;
        let b = &sim.state.bodies;
        f_bottom += -(b[ip].force.z + b[is].force.z);
        f_wall_z += -b[ic].force.z;
        f_radial += wall_radial_load(sim, ic).0;
        samples += 1.0;
    }
    f_bottom /= samples;
    f_wall_z /= samples;
    f_radial /= samples;
    let p = sim.particles();
    let in_bed: Vec<usize> = (0..p.len()).filter(|&i| p.position[i].z > -p.radius[i]).collect();
    let mass: f64 = in_bed.iter().map(|&i| p.mass[i]).sum();
    let r = dims.cylinder_radius;
    let area = std::f64::consts::PI * r * r;
    let h = bed_surface_height(sim, dims);
    let rho_b = if h > 0.0 { mass / (area * h) } else { f64::NAN };
    let hydro = rho_b * g * h;
    // K from depth bands of the final state: radial wall stress per band over the mean vertical
    // stress at the band's middle.
    let nb = ((h / (2.0 * dims.d)).floor() as usize).max(2);
    let dz = h / nb as f64;
    let (_, per_contact) = wall_radial_load(sim, ic);
    let (mut int_h, mut int_v) = (0.0, 0.0);
    for k in 0..nb {
        let (z0, z1) = (k as f64 * dz, (k + 1) as f64 * dz);
        let zm = 0.5 * (z0 + z1);
        let radial: f64 = per_contact.iter().filter(|c| c.0 >= z0 && c.0 < z1).map(|c| c.1).sum();
        let sigma_h = radial / (2.0 * std::f64::consts::PI * r * dz);
        let weight_above: f64 = in_bed.iter().filter(|&&i| p.position[i].z >= zm).map(|&i| p.mass[i] * g).sum();
        let support_above: f64 = per_contact.iter().filter(|c| c.0 >= zm).map(|c| c.2).sum();
        let sigma_v = (weight_above - support_above) / area;
        int_h += sigma_h;
        int_v += sigma_v;
    }
    let k = if int_v > 0.0 { int_h / int_v } else { f64::NAN };
    let mu_w = if f_radial > 0.0 { (f_wall_z / f_radial).max(0.0) } else { 0.0 };
    let km = k * mu_w;
    let janssen = if km.is_finite() && km > 1e-9 { rho_b * g * r / (2.0 * km) * (1.0 - (-2.0 * km * h / r).exp()) } else { hydro };
    Ok(BottomStress {
        wall_pressure_pa: f_bottom / area,
        hydrostatic_pa: hydro,
        janssen_pa: janssen,
        bed_height_m: h,
        bulk_density_kg_m3: rho_b,
        janssen_k: k,
        wall_friction_mobilized: mu_w,
        wall_load_fraction: if mass > 0.0 { f_wall_z / (mass * g) } else { f64::NAN },
        bed_mass_kg: mass,
    })
}

/// The cylinder's total radial load (outward, N) and per contact (height, radial load, vertical
/// support of the particle by the wall).
fn wall_radial_load(sim: &Simulation, body: usize) -> (f64, Vec<(f64, f64, f64)>) {
    let s = &sim.state;
    let mut out = Vec::new();
    let mut total = 0.0;
    for (c, pair) in s.wall_contacts.pairs.iter().enumerate() {
        let Some(Some(o)) = s.wall_outputs.get(c) else { continue };
        let (i, k) = (pair[0] as usize, pair[1] as usize);
        if s.primitives[k].body != body {
            continue;
        }
        let x = s.particles.position[i];
        let rho = (x.x * x.x + x.y * x.y).sqrt().max(1e-300);
        // Force on the wall is -force_i; its outward radial part.
        let radial = -(o.force_i.x * x.x + o.force_i.y * x.y) / rho;
        total += radial;
        out.push((x.z, radial, o.force_i.z));
    }
    (total, out)
}

/// The fraction of the orifice disk (inset by `inset`) covered by the vertical projection of any
/// sphere not entirely below the plate, sampled on a square grid of `grid` points per diameter.
pub fn orifice_coverage(sim: &Simulation, hole_radius: f64, inset: f64, grid: usize) -> f64 {
    let re = (hole_radius - inset).max(0.25 * hole_radius);
    let p = sim.particles();
    let n = grid.max(4);
    let step = 2.0 * re / n as f64;
    let mut covered = vec![false; n * n];
    let inside = |ix: usize, iy: usize| {
        let (x, y) = (-re + (ix as f64 + 0.5) * step, -re + (iy as f64 + 0.5) * step);
        (x * x + y * y <= re * re, x, y)
    };
    for i in 0..p.len() {
        let c = p.position[i];
        let r = p.radius[i];
        if c.z < -r {
            continue;
        }
        if (c.x * c.x + c.y * c.y).sqrt() > re + r {
            continue;
        }
        let lo = |v: f64| (((v - r + re) / step).floor().max(0.0) as usize).min(n - 1);
        let hi = |v: f64| (((v + r + re) / step).ceil().max(0.0) as usize).min(n - 1);
        for iy in lo(c.y)..=hi(c.y) {
            for ix in lo(c.x)..=hi(c.x) {
                let (ok, x, y) = inside(ix, iy);
                if ok && (x - c.x).powi(2) + (y - c.y).powi(2) <= r * r {
                    covered[iy * n + ix] = true;
                }
            }
        }
    }
    let (mut total, mut hit) = (0usize, 0usize);
    for iy in 0..n {
        for ix in 0..n {
            if inside(ix, iy).0 {
                total += 1;
                hit += covered[iy * n + ix] as usize;
            }
        }
    }
    hit as f64 / total.max(1) as f64
}

/// A side view of the bed: the circles of the spheres cut by a slab |y| < `slab` through the axis
/// (their section radius), the cylinder, the plate and (if closed) the stopper.
pub fn side_view_svg(sim: &Simulation, dims: &Dimensions, hole_radius: f64, slab: f64, title: &str) -> Figure {
    let p = sim.particles();
    let mut plot = Plot::new(title, "x (m)", "z (m)");
    plot.equal_aspect = true;
    let r = dims.cylinder_radius;
    let h = dims.cylinder_height;
    for i in 0..p.len() {
        let c = p.position[i];
        if c.y.abs() < slab && c.y.abs() < p.radius[i] {
            let rs = (p.radius[i].powi(2) - c.y * c.y).sqrt();
            plot.circle(c.x, c.z, rs, Style::color(0), None);
        }
    }
    let wall = Style::named("#222222");
    plot.line(&[-r, -r], &[0.0, h], wall.clone(), Some("walls"));
    plot.line(&[r, r], &[0.0, h], wall.clone(), None);
    plot.line(&[-r, -hole_radius], &[0.0, 0.0], wall.clone(), None);
    plot.line(&[hole_radius, r], &[0.0, 0.0], wall.clone(), None);
    if sim.body(STOPPER).map(|b| b.enabled).unwrap_or(false) {
        plot.line(&[-hole_radius, hole_radius], &[-dims.stopper_gap, -dims.stopper_gap], Style::named("#c03030"), Some("stopper"));
    }
    plot.x_range(-r - dims.d, r + dims.d);
    plot.y_range(-(2.0 * dims.d), h + dims.d);
    plot.into()
}

/// How a fill that the factory blocks begins its error (thesis Fig. 6.20).
pub(crate) const CLOGGED: &str = "the factory is clogged";

/// Whether `e` is a fill blocked by its factory: an outcome of the powder in that factory (it
/// arches in the funnel, as a cohesive powder does in a narrow one), not a failure of the run.
pub fn is_clogged(e: &demcal_core::error::CoreError) -> bool {
    matches!(e, demcal_core::error::CoreError::Rig { rig, message } if rig == "flodex" && message.starts_with(CLOGGED))
}

/// One complete run through an orifice of diameter `orifice` with fill seed `seed`.
pub fn run_trial(cfg: &FlodexConfig, orifice: f64, seed: u64, opts: &RunOptions<'_>) -> Result<Trial> {
    let mut dims = cfg.resolve();
    dims.orifice_diameter = orifice;
    let d = dims.d;
    let pr = &cfg.protocol;
    let mut clock = demcal_core::rig::StageClock::start();
    let mut sim = build(cfg, &dims, orifice, opts.registry, opts.threads)?;
    fill(&mut sim, cfg, &dims, seed)?;
    let mut stage_times = vec![clock.lap("fill")];
    let fill_time_s = sim.time();
    let dt = sim.dt();
    sim.run_steps((pr.settle_time_s / dt).round() as u64)?;
    let stress = bottom_stress(&mut sim, cfg, &dims)?;
    stage_times.push(clock.lap("settle"));
    let count = sim.particles().len();
    let total_mass: f64 = sim.particles().mass.iter().sum();
    let fill_height_ratio = stress.bed_height_m / dims.cylinder_height;
    if let (true, Some((dir, stem))) = (cfg.output.vtk, &opts.vtk) {
        sim.write_vtk(&dir.join(format!("{stem}_settled.vtk")))?;
    }
    let hole = 0.5 * orifice;
    let mut discharge = vec![DischargeSample { t_s: 0.0, mass_kg: 0.0 }];
    let (mut stopped, mut t) = (false, 0.0);
    let mut removed = 0.0;
    let mut recycled_count = 0;
    // The recycling layer sits just above the settled bed's highest sphere.
    let layer_base = {
        let p = sim.particles();
        (0..p.len()).filter(|&i| p.position[i].z > 0.0).map(|i| p.position[i].z + p.radius[i]).fold(0.0, f64::max) + 0.1 * d
    };
    let mut rng = SplitMix(seed ^ 0x5EED_0F_FA11);
    if opts.open {
        sim.body_mut(STOPPER)?.enabled = false;
        sim.invalidate_neighbors();
        let every = ((pr.sample_interval_s / dt).round() as u64).max(1);
        let mean_mass = total_mass / count.max(1) as f64;
        let stall_samples = ((pr.stall_time_s / (every as f64 * dt)).ceil() as usize).max(1);
        let remove_z = -pr.remove_below_d * d;
        while t < pr.flow_time_limit_s {
            sim.run_steps(every)?;
            t += every as f64 * dt;
            let mut keep: Vec<bool> = sim.particles().position.iter().map(|x| x.z > remove_z).collect();
            if keep.iter().any(|k| !k) {
                let p = sim.particles();
                removed += (0..p.len()).filter(|&i| !keep[i]).map(|i| p.mass[i]).sum::<f64>();
                if pr.recycle {
                    let fallen: Vec<usize> = (0..keep.len()).filter(|&i| !keep[i]).collect();
                    let layer = (layer_base, pr.recycle_layer_d * d);
                    let placed = recycle(&mut sim, &fallen, layer, dims.cylinder_radius, &mut rng);
                    recycled_count += placed.iter().filter(|&&ok| ok).count();
                    for (&i, ok) in fallen.iter().zip(placed) {
                        keep[i] = ok;
                    }
                }
                // Removal drops every contact's history (the engine renumbers the particles);
                // with recycling only the particles that found no room go.
                if keep.iter().any(|k| !k) {
                    sim.remove_particles(&keep);
                }
            }
            let p = sim.particles();
            let below: f64 = (0..p.len()).filter(|&i| p.position[i].z < -p.radius[i]).map(|i| p.mass[i]).sum();
            let mass = below + removed;
            discharge.push(DischargeSample { t_s: t, mass_kg: mass });
            let above = sim.particles().position.iter().zip(&sim.particles().radius).filter(|(x, r)| x.z >= -**r).count();
            let n = discharge.len();
            // Stopped: nothing left above the plate, or less than one particle mass discharged
            // over the stall time (and nothing still falling below the plate).
            let falling = sim.particles().len() - above;
            if above == 0 || (n > stall_samples && discharge[n - 1].mass_kg - discharge[n - 1 - stall_samples].mass_kg < mean_mass && falling == 0) {
                stopped = true;
                break;
            }
        }
    }
    if opts.open {
        stage_times.push(clock.lap("flow"));
    }
    let coverage = orifice_coverage(&sim, hole, pr.coverage_inset_d * d, pr.coverage_grid);
    let final_mass = discharge.last().map(|s| s.mass_kg).unwrap_or(0.0);
    let rate = flow_rate(&discharge);
    if let (true, Some((dir, stem))) = (cfg.output.vtk, &opts.vtk) {
        sim.write_vtk(&dir.join(format!("{stem}_end.vtk")))?;
    }
    let side_view_svg = cfg.output.side_view.then(|| {
        let outcome = if !opts.open {
            "closed".to_string()
        } else if coverage < pr.coverage_threshold {
            format!("pass, {:.0}% covered", 100.0 * coverage)
        } else {
            format!("fail, {:.0}% covered", 100.0 * coverage)
        };
        side_view_svg(&sim, &dims, hole, cfg.output.slab_half_d * d, &format!("Flodex side view, orifice {:.2} mm: {outcome}", orifice * 1e3))
    });
    Ok(Trial {
        orifice_diameter_m: orifice,
        seed,
        pass: opts.open && coverage < pr.coverage_threshold,
        coverage_fraction: coverage,
        flow_stopped: stopped,
        flow_time_s: t,
        discharged_mass_kg: final_mass,
        discharged_fraction: final_mass / total_mass.max(1e-300),
        mass_flow_rate_kg_s: rate,
        particle_count: count,
        fill_height_ratio,
        fill_time_s,
        recycled_count,
        end_bed_height_m: bed_surface_height(&sim, &dims),
        stage_times,
        stress,
        discharge,
        side_view_svg,
    })
}

/// A small deterministic generator for the recycling positions (SplitMix64).
struct SplitMix(u64);

impl SplitMix {
    /// Uniform in [0, 1).
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Puts the `fallen` particles back, at rest, at random positions inside the cylinder (radius
/// `radius`) in the layer `(base, thickness)` where they overlap no other sphere; returns for each
/// whether it found room (200 tries each). Particle ids and the contact history are kept.
fn recycle(sim: &mut Simulation, fallen: &[usize], (base, thickness): (f64, f64), radius: f64, rng: &mut SplitMix) -> Vec<bool> {
    let p = sim.particles();
    // Whatever reaches into the layer (the fallen ones are far below it).
    let mut occupants: Vec<(Vec3, f64)> = (0..p.len()).filter(|&i| p.position[i].z + p.radius[i] > base).map(|i| (p.position[i], p.radius[i])).collect();
    let mut placed = Vec::with_capacity(fallen.len());
    for &i in fallen {
        let r = sim.particles().radius[i];
        let rr = (radius - r).max(0.0);
        let spot = (0..200).find_map(|_| {
            let (x, y) = loop {
                let (x, y) = (2.0 * rng.next() - 1.0, 2.0 * rng.next() - 1.0);
                if x * x + y * y <= 1.0 {
                    break (x * rr, y * rr);
                }
            };
            let z = base + r + rng.next() * (thickness - 2.0 * r).max(0.0);
            let c = Vec3::new(x, y, z);
            occupants.iter().all(|(o, ro)| (o - c).norm_squared() >= (r + ro).powi(2)).then_some(c)
        });
        if let Some(c) = spot {
            let pm = sim.particles_mut();
            pm.position[i] = c;
            pm.velocity[i] = Vec3::zeros();
            pm.angular_velocity[i] = Vec3::zeros();
            occupants.push((c, r));
        }
        placed.push(spot.is_some());
    }
    sim.invalidate_neighbors();
    placed
}

/// Mean mass flow rate between 20% and 80% of the final discharged mass (NaN when the discharge
/// is shorter than three samples across that range).
pub fn flow_rate(s: &[DischargeSample]) -> f64 {
    let m = s.last().map(|x| x.mass_kg).unwrap_or(0.0);
    if m <= 0.0 {
        return f64::NAN;
    }
    let a = s.iter().find(|x| x.mass_kg >= 0.2 * m);
    let b = s.iter().find(|x| x.mass_kg >= 0.8 * m);
    match (a, b) {
        (Some(a), Some(b)) if b.t_s > a.t_s => (b.mass_kg - a.mass_kg) / (b.t_s - a.t_s),
        _ => f64::NAN,
    }
}
