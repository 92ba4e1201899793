//! Scene configs in TOML: what `demcal run` reads. Errors name the line of the config.
//!
//! ```toml
//! [simulation]
//! duration_s = 0.2
//! dt = "auto"              # or a number in seconds
//! dt_fraction = 0.2        # of the Rayleigh time of the mean particle, with dt = "auto"
//! gravity_m_s2 = [0.0, 0.0, -9.81]
//! seed = 1
//!
//! [domain]
//! lo_m = [0.0, 0.0, 0.0]
//! hi_m = [0.02, 0.02, 0.04]
//! periodic = [true, true, false]
//!
//! [[material]]
//! name = "glass"
//! density_kg_m3 = 2500.0
//! youngs_modulus_pa = 1e7
//! poisson_ratio = 0.3
//! restitution = 0.6
//! sliding_friction = 0.4
//!
//! [contact]
//! type = "hertz_mindlin"
//!
//! [[wall]]
//! name = "floor"
//! type = "plane"
//! material = "glass"
//! origin_m = [0.01, 0.01, 0.0]
//! normal = [0.0, 0.0, 1.0]
//!
//! [[insert]]
//! material = "glass"
//! count = 500
//! region = { type = "box", lo = [0.0, 0.0, 0.002], hi = [0.02, 0.02, 0.04] }
//! sizes = { type = "normal", mean = 0.002, std = 0.0002 }
//! ```
//!
//! Walls sharing a `name` form one rigid body (a plate with its fins); its motion
//! (`velocity_m_s` or `servo`) is taken from the first.

use crate::contact::ContactSpec;
use crate::domain::Domain;
use crate::error::{CoreError, Result};
use crate::insertion::{insert_random, seeded_rng, InsertSpec, Region, SizeDistribution};
use crate::material::{InteractionOverride, Material};
use crate::math::Vec3;
use crate::registry::Registry;
use crate::scene::SceneBuilder;
use crate::simulation::{Settings, Simulation};
use crate::walls::{Servo, WallBody, WallMotion, WallShape};
use serde::Deserialize;
use toml::Spanned;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneConfig {
    /// Plugin libraries to load before names are resolved (see [`crate::dynamic::plugin_paths`]).
    #[serde(default)]
    pub plugins: Vec<String>,
    pub simulation: SimulationConfig,
    pub domain: DomainConfig,
    #[serde(rename = "material")]
    pub materials: Vec<Spanned<Material>>,
    #[serde(default, rename = "interaction")]
    pub interactions: Vec<InteractionOverride>,
    pub contact: Spanned<toml::Table>,
    #[serde(default, rename = "wall")]
    pub walls: Vec<Spanned<WallConfig>>,
    #[serde(default, rename = "insert")]
    pub inserts: Vec<InsertConfig>,
    #[serde(default)]
    pub output: OutputConfig,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
pub enum TimeStep {
    Fixed(f64),
    Word(String),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationConfig {
    pub duration_s: f64,
    #[serde(default = "auto_dt")]
    pub dt: TimeStep,
    #[serde(default = "default_dt_fraction")]
    pub dt_fraction: f64,
    #[serde(default = "default_gravity")]
    pub gravity_m_s2: [f64; 3],
    /// Verlet skin; default 10% of the mean diameter.
    pub skin_m: Option<f64>,
    #[serde(default = "default_seed")]
    pub seed: u64,
    #[serde(default = "default_threads")]
    pub threads: usize,
    #[serde(default = "default_overlap")]
    pub max_overlap_fraction: f64,
    /// Steps between spatial sorts of the particles, 0 for none (LAMMPS's `atom_modify sort`,
    /// whose default is also 1000): [`Settings::sort_every`].
    #[serde(default = "default_sort_every")]
    pub sort_every_steps: u64,
}

fn auto_dt() -> TimeStep {
    TimeStep::Word("auto".into())
}
fn default_dt_fraction() -> f64 {
    0.2
}
fn default_gravity() -> [f64; 3] {
    [0.0, 0.0, -9.81]
}
fn default_seed() -> u64 {
    1
}
fn default_threads() -> usize {
    1
}
fn default_overlap() -> f64 {
    0.25
}
fn default_sort_every() -> u64 {
    1000
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DomainConfig {
    pub lo_m: [f64; 3],
    pub hi_m: [f64; 3],
    #[serde(default)]
    pub periodic: [bool; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoConfig {
    /// The direction in which the wall compresses the particles.
    pub direction: [f64; 3],
    pub target_force_n: Option<f64>,
    pub target_stress_pa: Option<f64>,
    /// Area for a stress target (default: the domain's cross-section normal to `direction`).
    pub area_m2: Option<f64>,
    #[serde(default = "default_kp")]
    pub kp_m_s: f64,
    #[serde(default)]
    pub ki_m_s2: f64,
    #[serde(default = "default_max_speed")]
    pub max_speed_m_s: f64,
    #[serde(default = "default_window")]
    pub window: usize,
}
fn default_kp() -> f64 {
    0.01
}
fn default_max_speed() -> f64 {
    0.05
}
fn default_window() -> usize {
    1000
}

#[derive(Debug, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum WallConfig {
    Plane {
        name: String,
        material: String,
        origin_m: [f64; 3],
        normal: [f64; 3],
        /// An in-plane direction for the extents (any perpendicular by default).
        u: Option<[f64; 3]>,
        half_u_m: Option<f64>,
        half_v_m: Option<f64>,
        velocity_m_s: Option<[f64; 3]>,
        servo: Option<ServoConfig>,
    },
    Box {
        name: String,
        material: String,
        origin_m: [f64; 3],
        half_extent_m: [f64; 3],
        velocity_m_s: Option<[f64; 3]>,
        servo: Option<ServoConfig>,
    },
    Cylinder {
        name: String,
        material: String,
        origin_m: [f64; 3],
        #[serde(default = "z_axis")]
        axis: [f64; 3],
        radius_m: f64,
        half_length_m: f64,
        velocity_m_s: Option<[f64; 3]>,
        servo: Option<ServoConfig>,
    },
    OrificePlate {
        name: String,
        material: String,
        origin_m: [f64; 3],
        #[serde(default = "z_axis")]
        normal: [f64; 3],
        hole_radius_m: f64,
        outer_radius_m: f64,
        velocity_m_s: Option<[f64; 3]>,
        servo: Option<ServoConfig>,
    },
}
fn z_axis() -> [f64; 3] {
    [0.0, 0.0, 1.0]
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InsertConfig {
    pub material: String,
    pub count: usize,
    pub region: Region,
    pub sizes: SizeDistribution,
    #[serde(default)]
    pub rotation_locked: bool,
    #[serde(default)]
    pub velocity_m_s: [f64; 3],
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputConfig {
    /// Interval of the observables table and snapshots (default: duration / 20).
    pub every_s: Option<f64>,
    #[serde(default)]
    pub vtk: bool,
    /// Interval of checkpoints (none by default).
    pub checkpoint_every_s: Option<f64>,
}

fn v3(a: [f64; 3]) -> Vec3 {
    Vec3::new(a[0], a[1], a[2])
}

/// 1-based line of a byte offset.
pub fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].bytes().filter(|&b| b == b'\n').count() + 1
}

/// Parses a scene config; syntax and schema errors name the line.
pub fn parse_scene(text: &str, origin: &str) -> Result<SceneConfig> {
    toml::from_str(text).map_err(|e| CoreError::config(format!("{origin}: {}", e.to_string().trim_end())))
}

fn normalize(a: [f64; 3], what: &str) -> Result<Vec3> {
    let v = v3(a);
    if !(v.norm() > 0.0) {
        return Err(CoreError::config(format!("{what} must be a non-zero vector")));
    }
    Ok(v.normalize())
}

impl WallConfig {
    pub fn name(&self) -> &str {
        match self {
            WallConfig::Plane { name, .. } | WallConfig::Box { name, .. } | WallConfig::Cylinder { name, .. } | WallConfig::OrificePlate { name, .. } => name,
        }
    }
    fn parts(&self) -> Result<(WallShape, Vec3, &str, Option<[f64; 3]>, Option<&ServoConfig>)> {
        Ok(match self {
            WallConfig::Plane { material, origin_m, normal, u, half_u_m, half_v_m, velocity_m_s, servo, .. } => {
                let n = normalize(*normal, "plane normal")?;
                let u = match u {
                    Some(u) => {
                        let u = v3(*u);
                        (u - n * n.dot(&u)).try_normalize(1e-12).ok_or_else(|| CoreError::config("plane `u` must not be parallel to its normal"))?
                    }
                    None => crate::walls::any_perpendicular(&n),
                };
                let shape = WallShape::Plane { normal: n, u, half_u: half_u_m.unwrap_or(f64::INFINITY), half_v: half_v_m.unwrap_or(f64::INFINITY) };
                (shape, v3(*origin_m), material, *velocity_m_s, servo.as_ref())
            }
            WallConfig::Box { material, origin_m, half_extent_m, velocity_m_s, servo, .. } => {
                if half_extent_m.iter().any(|h| !(*h > 0.0)) {
                    return Err(CoreError::config("box half_extent_m must be positive"));
                }
                (WallShape::Box { half: v3(*half_extent_m) }, v3(*origin_m), material, *velocity_m_s, servo.as_ref())
            }
            WallConfig::Cylinder { material, origin_m, axis, radius_m, half_length_m, velocity_m_s, servo, .. } => {
                if !(*radius_m > 0.0 && *half_length_m > 0.0) {
                    return Err(CoreError::config("cylinder radius_m and half_length_m must be positive"));
                }
                (
                    WallShape::CylinderInner { axis: normalize(*axis, "cylinder axis")?, radius: *radius_m, half_length: *half_length_m },
                    v3(*origin_m),
                    material,
                    *velocity_m_s,
                    servo.as_ref(),
                )
            }
            WallConfig::OrificePlate { material, origin_m, normal, hole_radius_m, outer_radius_m, velocity_m_s, servo, .. } => {
                if !(*hole_radius_m >= 0.0 && outer_radius_m > hole_radius_m) {
                    return Err(CoreError::config("orifice plate needs 0 <= hole_radius_m < outer_radius_m"));
                }
                (
                    WallShape::OrificePlate { normal: normalize(*normal, "orifice normal")?, hole_radius: *hole_radius_m, outer_radius: *outer_radius_m },
                    v3(*origin_m),
                    material,
                    *velocity_m_s,
                    servo.as_ref(),
                )
            }
        })
    }
}

/// What `demcal run` needs besides the simulation.
pub struct RunPlan {
    pub duration: f64,
    pub every: f64,
    pub vtk: bool,
    pub checkpoint_every: Option<f64>,
}

/// Builds the simulation a scene config describes (particles inserted, dt set).
pub fn build_scene(cfg: &SceneConfig, text: &str, registry: &Registry) -> Result<(Simulation, RunPlan)> {
    let at = |span: std::ops::Range<usize>, e: CoreError| CoreError::config(format!("line {}: {e}", line_of(text, span.start)));
    let s = &cfg.simulation;
    if !(s.duration_s > 0.0) {
        return Err(CoreError::config("simulation.duration_s must be positive"));
    }
    let domain = Domain::new(v3(cfg.domain.lo_m), v3(cfg.domain.hi_m), cfg.domain.periodic);
    let contact: ContactSpec = registry.resolve_contact(cfg.contact.get_ref()).map_err(|e| at(cfg.contact.span(), e))?;
    let mut b = SceneBuilder::new(domain).settings(Settings {
        dt: 1.0,
        skin: 0.0,
        gravity: v3(s.gravity_m_s2),
        max_overlap_fraction: s.max_overlap_fraction,
        check_every: 100,
        threads: s.threads.max(1),
        sort_every: s.sort_every_steps,
    });
    for m in &cfg.materials {
        m.get_ref().validate().map_err(|e| at(m.span(), e))?;
        b = b.material(m.get_ref().clone());
    }
    for o in &cfg.interactions {
        b = b.interaction(o.clone());
    }
    b = b.contact(contact);
    if let Some(pairs) = cfg.contact.get_ref().get("pair") {
        let list = pairs.as_array().ok_or_else(|| at(cfg.contact.span(), CoreError::config("contact.pair must be an array of tables ([[contact.pair]])")))?;
        for p in list {
            let t = p.as_table().ok_or_else(|| at(cfg.contact.span(), CoreError::config("each [[contact.pair]] must be a table")))?;
            let mats = t
                .get("materials")
                .and_then(|m| m.as_array())
                .filter(|m| m.len() == 2)
                .and_then(|m| Some([m[0].as_str()?.to_string(), m[1].as_str()?.to_string()]))
                .ok_or_else(|| at(cfg.contact.span(), CoreError::config("[[contact.pair]] needs materials = [\"a\", \"b\"]")))?;
            let mut t = t.clone();
            t.remove("materials");
            let spec = registry.resolve_contact(&t).map_err(|e| at(cfg.contact.span(), e))?;
            b = b.pair_contact(&mats[0], &mats[1], spec);
        }
    }
    // Walls: same name, same body.
    let mut bodies: Vec<(String, WallBody, Vec<(WallShape, Vec3, String)>)> = Vec::new();
    for w in &cfg.walls {
        let (shape, origin, material, velocity, servo) = w.get_ref().parts().map_err(|e| at(w.span(), e))?;
        let name = w.get_ref().name();
        if !bodies.iter().any(|(n, _, _)| n == name) {
            let motion = match (velocity, servo) {
                (Some(_), Some(_)) => return Err(at(w.span(), CoreError::config(format!("wall `{name}`: give either velocity_m_s or servo, not both")))),
                (Some(v), None) => WallMotion::Velocity(v3(v)),
                (None, Some(sc)) => {
                    let dir = normalize(sc.direction, "servo direction").map_err(|e| at(w.span(), e))?;
                    let target = match (sc.target_force_n, sc.target_stress_pa) {
                        (Some(f), None) => f,
                        (None, Some(p)) => {
                            let area = sc.area_m2.unwrap_or_else(|| {
                                let l = domain.length();
                                let a = dir.iamax();
                                (0..3).filter(|&k| k != a).map(|k| l[k]).product()
                            });
                            p * area
                        }
                        _ => return Err(at(w.span(), CoreError::config(format!("wall `{name}` servo: give exactly one of target_force_n, target_stress_pa")))),
                    };
                    if !(target > 0.0) {
                        return Err(at(w.span(), CoreError::config(format!("wall `{name}` servo: the target must be positive (a compressive force)"))));
                    }
                    WallMotion::Servo(Servo::new(dir, target, sc.kp_m_s, sc.ki_m_s2, sc.max_speed_m_s, sc.window))
                }
                (None, None) => WallMotion::Fixed,
            };
            bodies.push((name.to_string(), WallBody::new(name, motion), Vec::new()));
        }
        let body = bodies.iter_mut().find(|(n, _, _)| n == name).unwrap();
        body.2.push((shape, origin, material.to_string()));
    }
    for (_, body, prims) in bodies {
        b = b.wall(body, prims.iter().map(|(s, o, m)| (s.clone(), *o, m.as_str())).collect());
    }
    let mut sim = b.build(registry)?;
    let mut rng = seeded_rng(s.seed);
    for ins in &cfg.inserts {
        let material = sim.state.materials.index_of(&ins.material)? as u16;
        let spec =
            InsertSpec { region: ins.region.clone(), sizes: ins.sizes.clone(), material, rotation_locked: ins.rotation_locked, velocity: v3(ins.velocity_m_s) };
        let n = insert_random(&mut sim, &spec, ins.count, &mut rng, 1000)?;
        if n < ins.count {
            return Err(CoreError::config(format!(
                "could insert only {n} of {} particles of `{}` into {:?}; enlarge the region or lower the count",
                ins.count, ins.material, ins.region
            )));
        }
    }
    if sim.particles().is_empty() {
        return Err(CoreError::config("the scene has no particles; add an [[insert]] table"));
    }
    let dt = match &s.dt {
        TimeStep::Fixed(dt) => {
            sim.set_dt(*dt)?;
            *dt
        }
        TimeStep::Word(w) if w == "auto" => {
            if !(s.dt_fraction > 0.0 && s.dt_fraction <= 1.0) {
                return Err(CoreError::config("simulation.dt_fraction must be in (0, 1]"));
            }
            sim.set_auto_dt(s.dt_fraction)?
        }
        TimeStep::Word(w) => return Err(CoreError::config(format!("simulation.dt = \"{w}\": give a number of seconds or \"auto\""))),
    };
    let _ = dt;
    let skin = s.skin_m.unwrap_or(0.2 * sim.particles().mean_radius());
    sim.set_skin(skin);
    let plan = RunPlan {
        duration: s.duration_s,
        every: cfg.output.every_s.unwrap_or(s.duration_s / 20.0),
        vtk: cfg.output.vtk,
        checkpoint_every: cfg.output.checkpoint_every_s,
    };
    Ok((sim, plan))
}
