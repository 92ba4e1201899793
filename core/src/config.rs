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
    /// Worker threads, 0 for all cores; `demcal run --threads` and RAYON_NUM_THREADS come first
    /// (default 1).
    pub threads: Option<usize>,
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
    /// Interval of checkpoints (none by default; `demcal run` writes one at the end).
    pub checkpoint_every_s: Option<f64>,
    /// The most frames (observables rows, snapshots) a run may write without being refused
    /// (default [`DEFAULT_MAX_FRAMES`]); `demcal run --max-frames` overrides it.
    pub max_frames: Option<u64>,
}

/// Frames (observables rows, VTK snapshots) a run may write unless `[output] max_frames`
/// allows more: past this many an `every_s` is most likely a slip (a frame every step).
pub const DEFAULT_MAX_FRAMES: u64 = 10_000;

/// Peak memory per sphere of a run, neighbor list included: the resident set less the empty
/// process's, measured on a settled bed of 160,000 spheres (869 B), rounded up.
pub const BYTES_PER_SPHERE: f64 = 870.0;

/// The memory the system can give a new process without swapping (`MemAvailable` of
/// /proc/meminfo), `None` where that is not known.
pub fn available_memory_bytes() -> Option<u64> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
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
    toml::from_str(text).map_err(|e| CoreError::config(format!("{origin}: {}", plain_types(e.to_string().trim_end()))))
}

/// serde's Rust type names in a schema error (`expected usize`) in the config's terms.
fn plain_types(message: &str) -> String {
    let mut out = message.to_string();
    for t in ["usize", "u64", "u32", "u16", "u8"] {
        out = out.replace(&format!("expected {t}"), "expected a non-negative integer (written without a decimal point or exponent: 1000000000, not 1e9)");
    }
    out
}

/// A number as a message shows it: plain where short, in exponent form otherwise.
fn num(v: f64) -> String {
    if v == 0.0 || !v.is_finite() || (1e-4..1e7).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// The line of every key of a TOML text, by dotted path: `simulation.duration_s`,
/// `material.0.youngs_modulus_pa` (elements of arrays by index), `insert.0.region.lo`.
pub struct KeyLines {
    offsets: std::collections::HashMap<String, usize>,
    text: String,
}

/// A TOML value with the spans of what it holds, for [`KeyLines`].
struct SpanNode(Vec<(String, Spanned<SpanNode>)>);

impl<'de> Deserialize<'de> for SpanNode {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct Visit;
        impl<'de> serde::de::Visitor<'de> for Visit {
            type Value = SpanNode;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a TOML value")
            }
            fn visit_bool<E>(self, _: bool) -> std::result::Result<SpanNode, E> {
                Ok(SpanNode(Vec::new()))
            }
            fn visit_i64<E>(self, _: i64) -> std::result::Result<SpanNode, E> {
                Ok(SpanNode(Vec::new()))
            }
            fn visit_u64<E>(self, _: u64) -> std::result::Result<SpanNode, E> {
                Ok(SpanNode(Vec::new()))
            }
            fn visit_f64<E>(self, _: f64) -> std::result::Result<SpanNode, E> {
                Ok(SpanNode(Vec::new()))
            }
            fn visit_str<E>(self, _: &str) -> std::result::Result<SpanNode, E> {
                Ok(SpanNode(Vec::new()))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> std::result::Result<SpanNode, A::Error> {
                let mut items = Vec::new();
                while let Some(item) = seq.next_element::<Spanned<SpanNode>>()? {
                    items.push((items.len().to_string(), item));
                }
                Ok(SpanNode(items))
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> std::result::Result<SpanNode, A::Error> {
                let mut items = Vec::new();
                while let Some(key) = map.next_key::<String>()? {
                    items.push((key, map.next_value::<Spanned<SpanNode>>()?));
                }
                Ok(SpanNode(items))
            }
        }
        d.deserialize_any(Visit)
    }
}

impl KeyLines {
    /// The keys of `text`; none where it does not parse (its errors are reported elsewhere).
    pub fn new(text: &str) -> Self {
        fn walk(prefix: &str, node: &SpanNode, out: &mut std::collections::HashMap<String, usize>) {
            for (key, child) in &node.0 {
                let path = if prefix.is_empty() { key.clone() } else { format!("{prefix}.{key}") };
                out.insert(path.clone(), child.span().start);
                walk(&path, child.get_ref(), out);
            }
        }
        let mut offsets = std::collections::HashMap::new();
        if let Ok(root) = toml::from_str::<SpanNode>(text) {
            walk("", &root, &mut offsets);
        }
        KeyLines { offsets, text: text.to_string() }
    }

    /// The 1-based line of the key at `path`, or of the nearest enclosing table the text has
    /// (a key left at its default).
    pub fn line(&self, path: &str) -> Option<usize> {
        let mut p = path;
        loop {
            if let Some(&offset) = self.offsets.get(p) {
                return Some(line_of(&self.text, offset));
            }
            p = &p[..p.rfind('.')?];
        }
    }

    /// `error` prefixed with the line of `path`.
    pub fn at(&self, path: &str, error: impl std::fmt::Display) -> CoreError {
        match self.line(path) {
            Some(n) => CoreError::config(format!("line {n}: {error}")),
            None => CoreError::config(error.to_string()),
        }
    }

    /// Checks that `ok` holds for the value of the key at `path`, else an error naming the
    /// key (`key`), its line, the value and what is expected.
    fn require(&self, ok: bool, path: &str, key: &str, value: impl std::fmt::Display, expected: &str) -> Result<()> {
        if ok {
            Ok(())
        } else {
            Err(self.at(path, format!("{key} = {value} is out of range; expected {expected}")))
        }
    }
    fn positive(&self, path: &str, key: &str, v: f64, unit: &str) -> Result<()> {
        self.require(v > 0.0 && v.is_finite(), path, key, num(v), &format!("a positive, finite number in {unit}"))
    }
    fn non_negative(&self, path: &str, key: &str, v: f64, unit: &str) -> Result<()> {
        self.require(v >= 0.0 && v.is_finite(), path, key, num(v), &format!("a finite number >= 0 in {unit}"))
    }
    fn finite3(&self, path: &str, key: &str, a: [f64; 3], unit: &str) -> Result<()> {
        let shown = format!("[{}, {}, {}]", num(a[0]), num(a[1]), num(a[2]));
        self.require(a.iter().all(|x| x.is_finite()), path, key, shown, &format!("three finite numbers in {unit}"))
    }
    fn direction(&self, path: &str, key: &str, a: [f64; 3]) -> Result<()> {
        self.finite3(path, key, a, "any unit")?;
        self.require(v3(a).norm() > 0.0, path, key, format!("{a:?}"), "a non-zero direction")
    }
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

/// Checks every number of a scene config against its range before anything is built, and the
/// memory its particles would take against the machine's; errors name the key, its line and
/// what is expected.
pub fn validate_scene(cfg: &SceneConfig, text: &str) -> Result<()> {
    let k = KeyLines::new(text);
    let s = &cfg.simulation;
    k.positive("simulation.duration_s", "simulation.duration_s", s.duration_s, "seconds")?;
    match &s.dt {
        TimeStep::Fixed(dt) => k.positive("simulation.dt", "simulation.dt", *dt, "seconds (or \"auto\")")?,
        TimeStep::Word(w) if w == "auto" => {}
        TimeStep::Word(w) => return Err(k.at("simulation.dt", format!("simulation.dt = \"{w}\": give a number of seconds or \"auto\""))),
    }
    let f = s.dt_fraction;
    k.require(f > 0.0 && f <= 1.0, "simulation.dt_fraction", "simulation.dt_fraction", num(f), "a fraction of the Rayleigh time in (0, 1]")?;
    k.finite3("simulation.gravity_m_s2", "simulation.gravity_m_s2", s.gravity_m_s2, "m/s^2")?;
    if let Some(skin) = s.skin_m {
        k.non_negative("simulation.skin_m", "simulation.skin_m", skin, "m")?;
    }
    let o = s.max_overlap_fraction;
    k.require(o > 0.0 && o <= 1.0, "simulation.max_overlap_fraction", "simulation.max_overlap_fraction", num(o), "a fraction of the radius in (0, 1]")?;

    let d = &cfg.domain;
    k.finite3("domain.lo_m", "domain.lo_m", d.lo_m, "m")?;
    k.finite3("domain.hi_m", "domain.hi_m", d.hi_m, "m")?;
    for a in 0..3 {
        k.require(d.hi_m[a] > d.lo_m[a], "domain.hi_m", "domain.hi_m", format!("{:?}", d.hi_m), &format!("hi_m[{a}] > lo_m[{a}] = {}", num(d.lo_m[a])))?;
    }

    for (i, m) in cfg.materials.iter().enumerate() {
        if let Err(e) = m.get_ref().validate() {
            let path = match &e {
                CoreError::OutOfRange { param, .. } => format!("material.{i}.{param}"),
                _ => format!("material.{i}"),
            };
            return Err(k.at(&path, e));
        }
    }
    for (i, o) in cfg.interactions.iter().enumerate() {
        let owner = format!("interaction {:?}", o.materials);
        if let Some(e) = o.restitution {
            k.require(
                e > 0.0 && e <= 1.0,
                &format!("interaction.{i}.restitution"),
                &format!("{owner}: restitution"),
                num(e),
                "a coefficient of restitution in (0, 1]",
            )?;
        }
        for (key, v) in [("sliding_friction", o.sliding_friction), ("rolling_friction", o.rolling_friction)] {
            if let Some(v) = v {
                k.non_negative(&format!("interaction.{i}.{key}"), &format!("{owner}: {key}"), v, "(a coefficient)")?;
            }
        }
    }

    for (i, w) in cfg.walls.iter().enumerate() {
        validate_wall(&k, i, w.get_ref())?;
    }

    let mut total = 0.0;
    let mut largest = None::<(usize, usize)>;
    for (i, ins) in cfg.inserts.iter().enumerate() {
        let path = |key: &str| format!("insert.{i}.{key}");
        let owner = format!("[[insert]] {} (`{}`)", i + 1, ins.material);
        match &ins.region {
            Region::Box { lo, hi } => {
                k.finite3(&path("region.lo"), &format!("{owner} region.lo"), *lo, "m")?;
                k.finite3(&path("region.hi"), &format!("{owner} region.hi"), *hi, "m")?;
                for a in 0..3 {
                    k.require(
                        hi[a] > lo[a],
                        &path("region.hi"),
                        &format!("{owner} region.hi"),
                        format!("{hi:?}"),
                        &format!("hi[{a}] > lo[{a}] = {}", num(lo[a])),
                    )?;
                }
            }
            Region::Cylinder { base, radius, height } => {
                k.finite3(&path("region.base"), &format!("{owner} region.base"), *base, "m")?;
                k.positive(&path("region.radius"), &format!("{owner} region.radius"), *radius, "m")?;
                k.positive(&path("region.height"), &format!("{owner} region.height"), *height, "m")?;
            }
        }
        match &ins.sizes {
            SizeDistribution::Constant { diameter } => k.positive(&path("sizes.diameter"), &format!("{owner} sizes.diameter"), *diameter, "m")?,
            SizeDistribution::Normal { mean, std, truncate_sigmas } => {
                k.positive(&path("sizes.mean"), &format!("{owner} sizes.mean"), *mean, "m")?;
                k.non_negative(&path("sizes.std"), &format!("{owner} sizes.std"), *std, "m")?;
                k.positive(&path("sizes.truncate_sigmas"), &format!("{owner} sizes.truncate_sigmas"), *truncate_sigmas, "standard deviations")?;
            }
            SizeDistribution::LogNormal { mean, std } => {
                k.positive(&path("sizes.mean"), &format!("{owner} sizes.mean"), *mean, "m")?;
                k.non_negative(&path("sizes.std"), &format!("{owner} sizes.std"), *std, "m")?;
            }
        }
        ins.sizes.validate().map_err(|e| k.at(&path("sizes"), e))?;
        k.finite3(&path("velocity_m_s"), &format!("{owner} velocity_m_s"), ins.velocity_m_s, "m/s")?;
        total += ins.count as f64;
        if largest.map_or(true, |(_, c)| ins.count > c) {
            largest = Some((i, ins.count));
        }
    }
    if let (Some((i, count)), Some(available)) = (largest, available_memory_bytes()) {
        let need = total * BYTES_PER_SPHERE;
        if need > available as f64 {
            return Err(k.at(
                &format!("insert.{i}.count"),
                format!(
                    "count = {count}: {} spheres in all need about {} at {BYTES_PER_SPHERE} B a sphere (neighbor list included), more than the {} this machine has available (MemAvailable); lower the count to at most {}",
                    total as u64,
                    bytes(need),
                    bytes(available as f64),
                    (available as f64 / BYTES_PER_SPHERE) as u64
                ),
            ));
        }
    }

    let out = &cfg.output;
    if let Some(e) = out.every_s {
        k.positive("output.every_s", "output.every_s", e, "seconds")?;
    }
    if let Some(c) = out.checkpoint_every_s {
        k.positive("output.checkpoint_every_s", "output.checkpoint_every_s", c, "seconds")?;
    }
    if let Some(m) = out.max_frames {
        k.require(m >= 1, "output.max_frames", "output.max_frames", m, "at least 1")?;
    }
    Ok(())
}

/// A byte count in decimal units.
fn bytes(b: f64) -> String {
    match b {
        b if b >= 1e12 => format!("{:.1} TB", b / 1e12),
        b if b >= 1e9 => format!("{:.1} GB", b / 1e9),
        b => format!("{:.1} MB", b / 1e6),
    }
}

fn validate_wall(k: &KeyLines, i: usize, w: &WallConfig) -> Result<()> {
    let path = |key: &str| format!("wall.{i}.{key}");
    let owner = format!("wall `{}`", w.name());
    let key = |key: &str| format!("{owner} {key}");
    let (origin, velocity, servo) = match w {
        WallConfig::Plane { origin_m, normal, u, half_u_m, half_v_m, velocity_m_s, servo, .. } => {
            k.direction(&path("normal"), &key("normal"), *normal)?;
            if let Some(u) = u {
                k.direction(&path("u"), &key("u"), *u)?;
            }
            for (name, h) in [("half_u_m", half_u_m), ("half_v_m", half_v_m)] {
                if let Some(h) = h {
                    k.positive(&path(name), &key(name), *h, "m")?;
                }
            }
            (origin_m, velocity_m_s, servo)
        }
        WallConfig::Box { origin_m, half_extent_m, velocity_m_s, servo, .. } => {
            let shown = format!("{half_extent_m:?}");
            k.require(
                half_extent_m.iter().all(|h| *h > 0.0 && h.is_finite()),
                &path("half_extent_m"),
                &key("half_extent_m"),
                shown,
                "three positive, finite half-lengths in m",
            )?;
            (origin_m, velocity_m_s, servo)
        }
        WallConfig::Cylinder { origin_m, axis, radius_m, half_length_m, velocity_m_s, servo, .. } => {
            k.direction(&path("axis"), &key("axis"), *axis)?;
            k.positive(&path("radius_m"), &key("radius_m"), *radius_m, "m")?;
            k.positive(&path("half_length_m"), &key("half_length_m"), *half_length_m, "m")?;
            (origin_m, velocity_m_s, servo)
        }
        WallConfig::OrificePlate { origin_m, normal, hole_radius_m, outer_radius_m, velocity_m_s, servo, .. } => {
            k.direction(&path("normal"), &key("normal"), *normal)?;
            k.non_negative(&path("hole_radius_m"), &key("hole_radius_m"), *hole_radius_m, "m")?;
            k.positive(&path("outer_radius_m"), &key("outer_radius_m"), *outer_radius_m, "m")?;
            (origin_m, velocity_m_s, servo)
        }
    };
    k.finite3(&path("origin_m"), &key("origin_m"), *origin, "m")?;
    if let Some(v) = velocity {
        k.finite3(&path("velocity_m_s"), &key("velocity_m_s"), *v, "m/s")?;
    }
    if let Some(sc) = servo {
        let path = |key: &str| format!("wall.{i}.servo.{key}");
        let key = |key: &str| format!("{owner} servo.{key}");
        k.direction(&path("direction"), &key("direction"), sc.direction)?;
        for (name, v) in [("target_force_n", sc.target_force_n), ("target_stress_pa", sc.target_stress_pa), ("area_m2", sc.area_m2)] {
            if let Some(v) = v {
                k.positive(&path(name), &key(name), v, if name == "area_m2" { "m^2" } else { "N or Pa (a compressive target)" })?;
            }
        }
        k.non_negative(&path("kp_m_s"), &key("kp_m_s"), sc.kp_m_s, "m/s")?;
        k.non_negative(&path("ki_m_s2"), &key("ki_m_s2"), sc.ki_m_s2, "m/s^2")?;
        k.positive(&path("max_speed_m_s"), &key("max_speed_m_s"), sc.max_speed_m_s, "m/s")?;
        k.require(sc.window >= 1, &path("window"), &key("window"), sc.window, "at least 1 step")?;
    }
    Ok(())
}

/// The speeds the Hertz estimate of the critical time step assumes: a sphere falls the
/// domain's height along gravity (`sqrt(2 g H)`) on top of its insertion speed; two spheres
/// close at twice that, a sphere and a wall at that plus the wall's speed (its velocity, or its
/// servo's speed limit). Returns `(particle-particle, particle-wall)` in m/s.
pub fn expected_impact_speeds(cfg: &SceneConfig) -> (f64, f64) {
    let g = v3(cfg.simulation.gravity_m_s2);
    let extent = v3(cfg.domain.hi_m) - v3(cfg.domain.lo_m);
    let height = if g.norm() > 0.0 { (0..3).map(|a| g[a].abs() / g.norm() * extent[a]).sum::<f64>() } else { 0.0 };
    let fall = (2.0 * g.norm() * height).sqrt();
    let inserted = cfg.inserts.iter().map(|i| v3(i.velocity_m_s).norm()).fold(0.0, f64::max);
    let wall = cfg
        .walls
        .iter()
        .map(|w| {
            let (velocity, servo) = match w.get_ref() {
                WallConfig::Plane { velocity_m_s, servo, .. }
                | WallConfig::Box { velocity_m_s, servo, .. }
                | WallConfig::Cylinder { velocity_m_s, servo, .. }
                | WallConfig::OrificePlate { velocity_m_s, servo, .. } => (velocity_m_s, servo),
            };
            velocity.map(|v| v3(v).norm()).unwrap_or(0.0).max(servo.as_ref().map(|s| s.max_speed_m_s).unwrap_or(0.0))
        })
        .fold(0.0, f64::max);
    let sphere = fall + inserted;
    (2.0 * sphere, sphere + wall)
}

/// What `demcal run` needs besides the simulation.
pub struct RunPlan {
    pub duration: f64,
    pub every: f64,
    pub vtk: bool,
    pub checkpoint_every: Option<f64>,
    /// Steps of the whole run, of a frame, of a checkpoint.
    pub steps: u64,
    pub every_steps: u64,
    pub checkpoint_every_steps: Option<u64>,
    /// Frames the run writes: the initial one and one every `every_steps` and at the end.
    pub frames: u64,
    /// The time step against the critical ones (none where the plan was made without the
    /// particles, as on resuming).
    pub critical: Option<crate::timestep::CriticalTimeSteps>,
}

/// Steps a run may count: beyond 2^53 a step count is no longer exact in the time it sums.
const MAX_STEPS: f64 = 9_007_199_254_740_992.0;

/// The run's steps and frames at time step `dt`; refused where it would write more frames than
/// `[output] max_frames` (default [`DEFAULT_MAX_FRAMES`]) allows, naming the estimate.
pub fn run_plan(cfg: &SceneConfig, text: &str, dt: f64) -> Result<RunPlan> {
    let k = KeyLines::new(text);
    let s = &cfg.simulation;
    let steps = s.duration_s / dt;
    if !(steps <= MAX_STEPS) {
        return Err(k.at(
            "simulation.duration_s",
            format!("simulation.duration_s = {} s is {} steps of {dt:.3e} s, more than a run can count (2^53); shorten the run", num(s.duration_s), num(steps)),
        ));
    }
    let steps = steps.round() as u64;
    let every = cfg.output.every_s.unwrap_or(s.duration_s / 20.0);
    let every_steps = ((every / dt).round() as u64).max(1);
    let frames = steps.div_ceil(every_steps) + 1;
    let limit = cfg.output.max_frames.unwrap_or(DEFAULT_MAX_FRAMES);
    if frames > limit {
        let what = if cfg.output.vtk { "observables rows and VTK snapshots" } else { "observables rows" };
        return Err(k.at(
            "output.every_s",
            format!(
                "output.every_s = {} s is a frame every {every_steps} step{} of {dt:.3e} s: {frames} frames ({what}) over {} s, more than max_frames = {limit}; choose a larger every_s, or allow them with max_frames = {frames} in [output] or --max-frames {frames}",
                num(every),
                if every_steps == 1 { "" } else { "s" },
                num(s.duration_s)
            ),
        ));
    }
    Ok(RunPlan {
        duration: s.duration_s,
        every,
        vtk: cfg.output.vtk,
        checkpoint_every: cfg.output.checkpoint_every_s,
        steps,
        every_steps,
        checkpoint_every_steps: cfg.output.checkpoint_every_s.map(|c| ((c / dt).round() as u64).max(1)),
        frames,
        critical: None,
    })
}

/// Builds the simulation a scene config describes (particles inserted, dt set), after
/// [`validate_scene`].
pub fn build_scene(cfg: &SceneConfig, text: &str, registry: &Registry) -> Result<(Simulation, RunPlan)> {
    validate_scene(cfg, text)?;
    let k = KeyLines::new(text);
    let at = |span: std::ops::Range<usize>, e: CoreError| CoreError::config(format!("line {}: {e}", line_of(text, span.start)));
    let s = &cfg.simulation;
    let domain = Domain::new(v3(cfg.domain.lo_m), v3(cfg.domain.hi_m), cfg.domain.periodic);
    let contact: ContactSpec = registry.resolve_contact(cfg.contact.get_ref()).map_err(|e| at(cfg.contact.span(), e))?;
    let mut b = SceneBuilder::new(domain).settings(Settings {
        dt: 1.0,
        skin: 0.0,
        gravity: v3(s.gravity_m_s2),
        max_overlap_fraction: s.max_overlap_fraction,
        check_every: 100,
        threads: match s.threads {
            None => 1,
            Some(0) => std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
            Some(t) => t,
        },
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
    for (i, ins) in cfg.inserts.iter().enumerate() {
        let material = sim.state.materials.index_of(&ins.material).map_err(|e| k.at(&format!("insert.{}.material", i), e))? as u16;
        let spec =
            InsertSpec { region: ins.region.clone(), sizes: ins.sizes.clone(), material, rotation_locked: ins.rotation_locked, velocity: v3(ins.velocity_m_s) };
        let n = insert_random(&mut sim, &spec, ins.count, &mut rng, 1000)?;
        if n < ins.count {
            return Err(k.at(
                &format!("insert.{i}.count"),
                format!("could insert only {n} of {} particles of `{}` into {:?}; enlarge the region or lower the count", ins.count, ins.material, ins.region),
            ));
        }
    }
    if sim.particles().is_empty() {
        return Err(CoreError::config("the scene has no particles; add an [[insert]] table"));
    }
    match &s.dt {
        TimeStep::Fixed(dt) => sim.set_dt(*dt).map_err(|e| k.at("simulation.dt", e))?,
        TimeStep::Word(_) => {
            sim.set_auto_dt(s.dt_fraction).map_err(|e| k.at("simulation.dt_fraction", e))?;
        }
    }
    let skin = s.skin_m.unwrap_or(0.2 * sim.particles().mean_radius());
    sim.set_skin(skin);
    let mut plan = run_plan(cfg, text, sim.dt())?;
    let (particle_speed, wall_speed) = expected_impact_speeds(cfg);
    plan.critical = sim.critical_time_steps(particle_speed, wall_speed);
    Ok((sim, plan))
}
