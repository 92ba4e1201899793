//! The Flodex rig's config, with documented defaults.
//!
//! Geometry profiles:
//!
//! | profile | cylinder (inner D x H) | factory | disks | particle d |
//! | --- | --- | --- | --- | --- |
//! | `device` | 57 mm x 70 mm (assumed, see below) | D wide, 10 mm tall, at the top (factory 1) | Hanson's 4 to 34 mm | 1 mm (thesis section 6.5) |
//! | `reduced` | 12 d x 15 d | D wide, 10 d tall, at the top | Hanson's scale x d/4 (4 mm -> 1 d, 16 mm -> 4 d, 34 mm -> 8.5 d) | as configured |
//!
//! The device dimensions (57 mm inner diameter, 70 mm tall) are ASSUMED: they are the values
//! commonly quoted for Hanson's Flodex cylinder, not checked against the Hanson manual (which is
//! not in this repository), and the thesis does not print them. Override with
//! `geometry.cylinder_diameter_m` and `geometry.cylinder_height_m`.

use demcal_core::error::{CoreError, Result};
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GeometryProfile {
    Device,
    #[default]
    Reduced,
}

/// What one run of the rig does.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// One fill, settle and discharge through `geometry.orifice_*`.
    #[default]
    Single,
    /// The Hanson index search.
    Index,
    /// The percent-success curve: `curve.trials` runs per disk, in parallel.
    Curve,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParticlesConfig {
    /// Mean diameter d (default 1 mm: the thesis's reduced Flodex particle, section 6.5).
    #[serde(default = "d_d")]
    pub mean_diameter_m: f64,
    /// sigma_d / d (default 0: monodisperse).
    #[serde(default)]
    pub psd_relative_std: f64,
    /// Particle density (default 1000 kg/m^3, the thesis's fixed value).
    #[serde(default = "d_rho")]
    pub density_kg_m3: f64,
    /// The particle pair modulus E' (default 5e6 Pa, assumed).
    #[serde(default = "d_estar")]
    pub effective_modulus_pa: f64,
    #[serde(default = "d_nu")]
    pub poisson_ratio: f64,
    /// Coefficient of restitution (default 0.5, assumed).
    #[serde(default = "d_e")]
    pub restitution: f64,
    /// Particle-particle sliding friction (default 0.5, assumed).
    #[serde(default = "d_mu")]
    pub sliding_friction: f64,
    #[serde(default)]
    pub rolling_friction: f64,
    #[serde(default)]
    pub rotation_locked: bool,
}

fn d_d() -> f64 {
    1e-3
}
fn d_rho() -> f64 {
    1000.0
}
fn d_estar() -> f64 {
    5e6
}
fn d_nu() -> f64 {
    0.3
}
fn d_e() -> f64 {
    0.5
}
fn d_mu() -> f64 {
    0.5
}
impl Default for ParticlesConfig {
    fn default() -> Self {
        toml::from_str("").unwrap()
    }
}

/// The wall material; the particle-wall pair takes `sliding_friction` and `restitution` as given
/// (an interaction override), so `sliding_friction = 0` makes frictionless walls.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallConfig {
    /// Default: the particles' Young's modulus (E'_wall pair = E'_particle pair x 2).
    pub youngs_modulus_pa: Option<f64>,
    #[serde(default = "d_nu")]
    pub poisson_ratio: f64,
    #[serde(default = "d_e")]
    pub restitution: f64,
    /// Particle-wall sliding friction (default 0.3, assumed for polished steel).
    #[serde(default = "d_wmu")]
    pub sliding_friction: f64,
}
fn d_wmu() -> f64 {
    0.3
}
impl Default for WallConfig {
    fn default() -> Self {
        toml::from_str("").unwrap()
    }
}

/// Geometry; a key in metres wins over the same key in particle diameters; unset keys take the
/// profile's default.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeometryConfig {
    #[serde(default)]
    pub profile: GeometryProfile,
    pub cylinder_diameter_m: Option<f64>,
    pub cylinder_diameter_d: Option<f64>,
    pub cylinder_height_m: Option<f64>,
    pub cylinder_height_d: Option<f64>,
    /// The orifice of a `single` run (default: the start disk, 16 mm on Hanson's scale).
    pub orifice_diameter_m: Option<f64>,
    pub orifice_diameter_d: Option<f64>,
    /// Length of one "Hanson mm" of the disk scale (device: 1e-3 m; reduced: d / 4).
    pub disk_unit_m: Option<f64>,
    /// Factory diameter as a fraction of the cylinder diameter (1: factory 1 and 3 of Fig. 6.17
    /// use 1 and 0.5; default 1).
    pub factory_diameter_fraction: Option<f64>,
    /// Height of the factory's base above the cylinder's top (factory 3: 0.02 m; default 0).
    pub factory_raise_m: Option<f64>,
    /// Factory height (device 10 mm, reduced 10 d).
    pub factory_height_m: Option<f64>,
    pub factory_height_d: Option<f64>,
    /// Gap between the orifice plate and the stopper below it (default 0.05 d).
    pub stopper_gap_d: Option<f64>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProtocolConfig {
    /// Fill to this fraction of the cylinder height (default 2/3, thesis section 4.3).
    #[serde(default = "d_fill")]
    pub fill_fraction: f64,
    /// Solid fraction assumed to size the fill (default 0.6, random packing).
    #[serde(default = "d_phi")]
    pub fill_solid_fraction: f64,
    /// Settling time after the last particle has landed (default 1 s, the thesis's DEM).
    #[serde(default = "d_settle")]
    pub settle_time_s: f64,
    /// Longest discharge after opening (default 5 s).
    #[serde(default = "d_flow")]
    pub flow_time_limit_s: f64,
    /// The flow has stopped when less than one mean particle mass was discharged over this long
    /// (default 0.2 s).
    #[serde(default = "d_stall")]
    pub stall_time_s: f64,
    /// Discharge sampling interval (default 5 ms).
    #[serde(default = "d_sample")]
    pub sample_interval_s: f64,
    /// Particles falling this many d below the plate are removed (default 3).
    #[serde(default = "d_remove")]
    pub remove_below_d: f64,
    /// Recycle instead of remove (default false): a particle that falls `remove_below_d` below
    /// the plate is put back, at rest, at a random free position in a layer `recycle_layer_d`
    /// thick just above the settled bed's highest sphere, so the head stays constant and the
    /// discharge reaches a steady rate (Beverloo's law; `rigs/src/flodex/beverloo.rs`). Its mass
    /// keeps counting in the discharged mass. Unlike removal, recycling keeps every contact's
    /// history.
    #[serde(default)]
    pub recycle: bool,
    /// Thickness of the recycling layer in d (default 3).
    #[serde(default = "d_recycle_layer")]
    pub recycle_layer_d: f64,
    /// A pass leaves less than this fraction of the orifice covered seen from above (default 0.1).
    #[serde(default = "d_cover")]
    pub coverage_threshold: f64,
    /// The coverage is measured over the orifice disk inset by this many d (default 0.5: a sphere
    /// resting on the plate at the rim overhangs the hole by up to d/2 without blocking the view).
    #[serde(default = "d_inset")]
    pub coverage_inset_d: f64,
    /// Sample points across the orifice diameter (default 60).
    #[serde(default = "d_grid")]
    pub coverage_grid: usize,
    /// Time step as a fraction of the Rayleigh time (default 0.2).
    #[serde(default = "d_dt")]
    pub dt_fraction: f64,
    #[serde(default = "d_g")]
    pub gravity_m_s2: f64,
    /// The bottom forces are averaged over this window at the end of settling (default 0.02 s).
    #[serde(default = "d_window")]
    pub stress_window_s: f64,
}
fn d_fill() -> f64 {
    2.0 / 3.0
}
fn d_phi() -> f64 {
    0.6
}
fn d_settle() -> f64 {
    1.0
}
fn d_flow() -> f64 {
    5.0
}
fn d_stall() -> f64 {
    0.2
}
fn d_sample() -> f64 {
    5e-3
}
fn d_remove() -> f64 {
    3.0
}
fn d_recycle_layer() -> f64 {
    3.0
}
fn d_cover() -> f64 {
    0.1
}
fn d_inset() -> f64 {
    0.5
}
fn d_grid() -> usize {
    60
}
fn d_dt() -> f64 {
    0.2
}
fn d_g() -> f64 {
    9.81
}
fn d_window() -> f64 {
    0.02
}
impl Default for ProtocolConfig {
    fn default() -> Self {
        toml::from_str("").unwrap()
    }
}

/// The index search (mode `index`).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IndexConfig {
    /// Disks on Hanson's scale in mm (default Hanson's 19 disks), scaled by `geometry.disk_unit_m`.
    pub disks_mm: Option<Vec<f64>>,
    #[serde(default = "d_start")]
    pub start_mm: f64,
    #[serde(default = "d_conf")]
    pub confirmations: usize,
    #[serde(default = "d_runs")]
    pub max_runs: usize,
}
fn d_start() -> f64 {
    16.0
}
fn d_conf() -> usize {
    3
}
fn d_runs() -> usize {
    60
}
impl Default for IndexConfig {
    fn default() -> Self {
        toml::from_str("").unwrap()
    }
}

/// The percent-success curve (mode `curve`).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CurveConfig {
    /// Disks on Hanson's scale in mm (default: Hanson's disks).
    pub disks_mm: Option<Vec<f64>>,
    /// Trials per disk (default 10).
    #[serde(default = "d_trials")]
    pub trials: usize,
    /// Confidence level of the d50 interval (default 0.95).
    #[serde(default = "d_confidence")]
    pub confidence: f64,
}
fn d_trials() -> usize {
    10
}
fn d_confidence() -> f64 {
    0.95
}
impl Default for CurveConfig {
    fn default() -> Self {
        toml::from_str("").unwrap()
    }
}

/// A stress-dependent calibrated parameter to evaluate at the bed's bottom stress (section 6.5).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StressConfig {
    /// The parameter's name (e.g. `gamma_star`, gamma / (E' d)).
    pub name: String,
    /// The sigma_end values it was calibrated at (Pa), ascending.
    pub sigma_end_pa: Vec<f64>,
    pub values: Vec<f64>,
    /// `clamp` (default: the end value, with a warning outside the range) or `extrapolate`
    /// (linear in ln sigma from the two end points, with a warning).
    #[serde(default = "d_policy")]
    pub policy: String,
}
fn d_policy() -> String {
    "clamp".into()
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputConfig {
    /// VTK snapshots after settling and at the end of each run (default false).
    #[serde(default)]
    pub vtk: bool,
    /// The percent-success curve SVG (default true).
    #[serde(default = "d_true")]
    pub plot: bool,
    /// A side view SVG of the bed at the end of each run (default true).
    #[serde(default = "d_true")]
    pub side_view: bool,
    /// Half thickness of the side view's slab through the axis, in d (default 1).
    #[serde(default = "d_slab")]
    pub slab_half_d: f64,
}
fn d_true() -> bool {
    true
}
fn d_slab() -> f64 {
    1.0
}
impl Default for OutputConfig {
    fn default() -> Self {
        toml::from_str("").unwrap()
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlodexConfig {
    #[serde(rename = "type")]
    pub rig_type: String,
    #[serde(default)]
    pub mode: Mode,
    #[serde(default = "d_seed")]
    pub seed: u64,
    #[serde(default)]
    pub particles: ParticlesConfig,
    /// The contact model by name (default `hertz_mindlin`), e.g.
    /// `{ type = "hertz_mindlin_jkr", surface_energy_j_m2 = 0.01 }`.
    pub contact: Option<toml::Table>,
    #[serde(default)]
    pub wall: WallConfig,
    #[serde(default)]
    pub geometry: GeometryConfig,
    #[serde(default)]
    pub protocol: ProtocolConfig,
    #[serde(default)]
    pub index: IndexConfig,
    #[serde(default)]
    pub curve: CurveConfig,
    pub stress: Option<StressConfig>,
    #[serde(default)]
    pub output: OutputConfig,
}
fn d_seed() -> u64 {
    1
}

/// Every dimension resolved, in SI.
#[derive(Clone, Debug, Serialize)]
pub struct Dimensions {
    pub d: f64,
    pub cylinder_radius: f64,
    pub cylinder_height: f64,
    pub orifice_diameter: f64,
    pub disk_unit: f64,
    pub factory_radius: f64,
    pub factory_base: f64,
    pub factory_height: f64,
    pub stopper_gap: f64,
}

pub(crate) fn rig_err(m: impl std::fmt::Display) -> CoreError {
    CoreError::Rig { rig: "flodex".into(), message: m.to_string() }
}

impl FlodexConfig {
    pub fn from_table(table: &toml::Table) -> Result<Self> {
        let text = toml::to_string(table).map_err(|e| CoreError::config(e.to_string()))?;
        let cfg: FlodexConfig = toml::from_str(&text).map_err(|e| rig_err(e.to_string().trim_end()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    fn validate(&self) -> Result<()> {
        let p = &self.particles;
        if !(p.mean_diameter_m > 0.0 && p.psd_relative_std >= 0.0 && p.psd_relative_std < 0.5 && p.effective_modulus_pa > 0.0 && p.density_kg_m3 > 0.0) {
            return Err(rig_err("particles: mean_diameter_m, effective_modulus_pa and density_kg_m3 must be positive and psd_relative_std in [0, 0.5)"));
        }
        let pr = &self.protocol;
        if !(pr.fill_fraction > 0.0 && pr.fill_fraction <= 1.0) || !(pr.coverage_threshold > 0.0 && pr.coverage_threshold < 1.0) {
            return Err(rig_err("protocol: fill_fraction must be in (0, 1] and coverage_threshold in (0, 1)"));
        }
        if !(pr.settle_time_s >= 0.0 && pr.flow_time_limit_s > 0.0 && pr.sample_interval_s > 0.0 && pr.stall_time_s > 0.0 && pr.dt_fraction > 0.0) {
            return Err(rig_err("protocol: times and dt_fraction must be positive"));
        }
        if pr.recycle && !(pr.recycle_layer_d >= 1.0) {
            return Err(rig_err("protocol: recycle_layer_d must be at least 1 (one particle diameter)"));
        }
        if self.curve.trials == 0 || !(self.curve.confidence > 0.0 && self.curve.confidence < 1.0) {
            return Err(rig_err("curve: trials must be at least 1 and confidence in (0, 1)"));
        }
        if let Some(s) = &self.stress {
            if s.sigma_end_pa.is_empty()
                || s.sigma_end_pa.len() != s.values.len()
                || s.sigma_end_pa.windows(2).any(|w| !(w[0] < w[1]))
                || s.sigma_end_pa[0] <= 0.0
            {
                return Err(rig_err("stress: sigma_end_pa must be positive and ascending, one value each"));
            }
            if !["clamp", "extrapolate"].contains(&s.policy.as_str()) {
                return Err(rig_err(format!("stress.policy = \"{}\": use \"clamp\" or \"extrapolate\"", s.policy)));
            }
        }
        let dims = self.resolve();
        if dims.orifice_diameter >= 2.0 * dims.cylinder_radius {
            return Err(rig_err(format!(
                "the orifice ({:.4} m) must be smaller than the cylinder diameter ({:.4} m)",
                dims.orifice_diameter,
                2.0 * dims.cylinder_radius
            )));
        }
        let disks = if self.mode == Mode::Single { Vec::new() } else { self.disks(self.mode) };
        for disk in &disks {
            if disk * dims.disk_unit >= 2.0 * dims.cylinder_radius {
                return Err(rig_err(format!("disk {disk} (x {} m) does not fit the cylinder of diameter {:.4} m", dims.disk_unit, 2.0 * dims.cylinder_radius)));
            }
        }
        Ok(())
    }

    /// The disk list (Hanson mm, ascending) of a mode.
    pub fn disks(&self, mode: Mode) -> Vec<f64> {
        let list = match mode {
            Mode::Curve => self.curve.disks_mm.clone(),
            _ => self.index.disks_mm.clone(),
        };
        let mut v = list.unwrap_or_else(|| super::hanson::HANSON_DISKS_MM.to_vec());
        v.sort_by(f64::total_cmp);
        v.dedup();
        v
    }

    pub fn resolve(&self) -> Dimensions {
        let d = self.particles.mean_diameter_m;
        let g = &self.geometry;
        let device = g.profile == GeometryProfile::Device;
        let pick =
            |m: Option<f64>, dd: Option<f64>, device_m: f64, reduced_d: f64| m.or(dd.map(|x| x * d)).unwrap_or(if device { device_m } else { reduced_d * d });
        let diameter = pick(g.cylinder_diameter_m, g.cylinder_diameter_d, 0.057, 12.0);
        let height = pick(g.cylinder_height_m, g.cylinder_height_d, 0.070, 15.0);
        let disk_unit = g.disk_unit_m.unwrap_or(if device { 1e-3 } else { 0.25 * d });
        let orifice = g.orifice_diameter_m.or(g.orifice_diameter_d.map(|x| x * d)).unwrap_or(self.index.start_mm * disk_unit);
        let factory_height = pick(g.factory_height_m, g.factory_height_d, 0.010, 10.0);
        Dimensions {
            d,
            cylinder_radius: 0.5 * diameter,
            cylinder_height: height,
            orifice_diameter: orifice,
            disk_unit,
            factory_radius: 0.5 * diameter * g.factory_diameter_fraction.unwrap_or(1.0),
            factory_base: height + g.factory_raise_m.unwrap_or(0.0),
            factory_height,
            stopper_gap: g.stopper_gap_d.unwrap_or(0.05) * d,
        }
    }
}
