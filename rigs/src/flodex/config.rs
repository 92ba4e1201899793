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
//!
//! Every key is a registered parameter ([`PARAMS`], `demcal plugins list`). A key given in the
//! config always wins; a geometry key in metres wins over the same key in particle diameters;
//! a key marked "profile" takes the geometry profile's value when unset.

use crate::common::{self, Particles, RigDefaults, WallMaterial};
use demcal_core::error::{CoreError, Result};
use demcal_core::params::ParamSpec;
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

/// The Flodex rig's own keys (besides the shared particles, wall and simulation settings).
const OWN_PARAMS: [ParamSpec; 45] = [
    ParamSpec::choice("mode", "-", "single: one run; index: the Hanson index search; curve: the percent-success curve", &["single", "index", "curve"])
        .default_word("single"),
    ParamSpec::choice("geometry.profile", "-", "geometry profile: device (57 x 70 mm, assumed) or reduced (12 d x 15 d)", &["device", "reduced"]).default_word("reduced"),
    ParamSpec::number("geometry.cylinder_diameter_m", "m", "cylinder inner diameter").above(0.0).derived("cylinder_diameter_d x d; else profile: device 0.057, reduced 12 d"),
    ParamSpec::number("geometry.cylinder_diameter_d", "d", "cylinder inner diameter in mean diameters").above(0.0).derived("see cylinder_diameter_m"),
    ParamSpec::number("geometry.cylinder_height_m", "m", "cylinder height").above(0.0).derived("cylinder_height_d x d; else profile: device 0.070, reduced 15 d"),
    ParamSpec::number("geometry.cylinder_height_d", "d", "cylinder height in mean diameters").above(0.0).derived("see cylinder_height_m"),
    ParamSpec::number("geometry.orifice_diameter_m", "m", "the orifice of a single run").above(0.0).derived("orifice_diameter_d x d; else the start disk, index.start_mm x disk_unit_m"),
    ParamSpec::number("geometry.orifice_diameter_d", "d", "the orifice of a single run in mean diameters").above(0.0).derived("see orifice_diameter_m"),
    ParamSpec::number("geometry.disk_unit_m", "m", "length of one \"Hanson mm\" of the disk scale").above(0.0).derived("profile: device 1e-3, reduced d / 4"),
    ParamSpec::number("geometry.factory_diameter_fraction", "-", "factory diameter over the cylinder diameter (factories 1 and 3 of Fig. 6.17: 1 and 0.5)")
        .above(0.0)
        .at_most(1.0)
        .default(1.0),
    ParamSpec::number("geometry.factory_raise_m", "m", "height of the factory's base above the cylinder's top (factory 3: 0.02)").at_least(0.0).default(0.0),
    ParamSpec::number("geometry.factory_height_m", "m", "factory height").above(0.0).derived("factory_height_d x d; else profile: device 0.010, reduced 10 d"),
    ParamSpec::number("geometry.factory_height_d", "d", "factory height in mean diameters").above(0.0).derived("see factory_height_m"),
    ParamSpec::number("geometry.stopper_gap_d", "d", "gap between the orifice plate and the stopper below it").above(0.0).default(0.05),
    ParamSpec::number("protocol.fill_fraction", "-", "fill to this fraction of the cylinder height (thesis section 4.3)").above(0.0).at_most(1.0).default(2.0 / 3.0),
    ParamSpec::number("protocol.fill_solid_fraction", "-", "solid fraction assumed to size the fill (random packing)")
        .above(0.0)
        .below(1.0)
        .derived("spheres 0.6; capsules 0.4 (rotation-locked A_r = 2 capsules pack that loosely here)"),
    ParamSpec::number("protocol.settle_time_s", "s", "settling time after the last particle has landed (the thesis's DEM: 1 s)").at_least(0.0).default(1.0),
    ParamSpec::number("protocol.flow_time_limit_s", "s", "longest discharge after opening").above(0.0).default(5.0),
    ParamSpec::number("protocol.stall_time_s", "s", "the flow has stopped when less than one mean particle mass was discharged over this long").above(0.0).default(0.2),
    ParamSpec::number("protocol.sample_interval_s", "s", "discharge sampling interval").above(0.0).default(5e-3),
    ParamSpec::number("protocol.remove_below_d", "d", "particles falling this many d below the plate are removed (or recycled)").above(0.0).default(3.0),
    ParamSpec::flag(
        "protocol.recycle",
        "put a particle that falls remove_below_d below the plate back, at rest, on top of the bed, so the head stays constant (Beverloo's law); its mass keeps counting as discharged",
        false,
    ),
    ParamSpec::number("protocol.recycle_layer_d", "d", "thickness of the recycling layer").at_least(1.0).default(3.0),
    ParamSpec::number("protocol.coverage_threshold", "-", "a pass leaves less than this fraction of the orifice covered seen from above").above(0.0).below(1.0).default(0.1),
    ParamSpec::number(
        "protocol.coverage_inset_d",
        "d",
        "the coverage is measured over the orifice disk inset by this much (a sphere resting on the rim overhangs the hole by up to d/2)",
    )
    .at_least(0.0)
    .default(0.5),
    ParamSpec::integer("protocol.coverage_grid", "-", "sample points across the orifice diameter").at_least(1.0).default_int(60),
    ParamSpec::number("protocol.dt_fraction", "-", "time step as a fraction of the Rayleigh time").above(0.0).at_most(1.0).default(0.2),
    common::gravity_spec(),
    ParamSpec::number("protocol.stress_window_s", "s", "the bottom forces are averaged over this window at the end of settling").above(0.0).default(0.02),
    ParamSpec::numbers("index.disks_mm", "mm", "disks on Hanson's scale, scaled by geometry.disk_unit_m").above(0.0).min_len(1).derived("Hanson's 19 disks, 4 to 34 mm"),
    ParamSpec::number("index.start_mm", "mm", "the disk the search starts from").above(0.0).default(16.0),
    ParamSpec::integer("index.confirmations", "-", "passes in a row that confirm the index").at_least(1.0).default_int(3),
    ParamSpec::integer("index.max_runs", "-", "most runs of the search").at_least(1.0).default_int(60),
    ParamSpec::numbers("curve.disks_mm", "mm", "disks on Hanson's scale, scaled by geometry.disk_unit_m").above(0.0).min_len(1).derived("Hanson's 19 disks, 4 to 34 mm"),
    ParamSpec::integer("curve.trials", "-", "trials per disk").at_least(1.0).default_int(10),
    ParamSpec::number("curve.confidence", "-", "confidence level of the d50 interval").above(0.0).below(1.0).default(0.95),
    ParamSpec::text("stress.name", "a stress-dependent calibrated parameter to evaluate at the bed's bottom stress (section 6.5), e.g. gamma_star = gamma / (E' d)"),
    ParamSpec::numbers("stress.sigma_end_pa", "Pa", "the sigma_end values it was calibrated at, ascending").above(0.0).min_len(1),
    ParamSpec::numbers("stress.values", "-", "its value at each sigma_end"),
    ParamSpec::choice("stress.policy", "-", "outside the calibrated range: the end value (clamp) or linear in ln sigma (extrapolate), with a warning", &["clamp", "extrapolate"])
        .default_word("clamp"),
    ParamSpec::flag(
        "stress.apply",
        "set the contact's surface energy to gamma_star E' d at the bottom stress of a probe fill (section 6.5); needs name = \"gamma_star\"",
        false,
    ),
    ParamSpec::flag("output.vtk", "VTK snapshots after settling and at the end of each run", false),
    ParamSpec::flag("output.plot", "the percent-success curve SVG", true),
    ParamSpec::flag("output.side_view", "a side view SVG of the bed at the end of each run", true),
    ParamSpec::number("output.slab_half_d", "d", "half thickness of the side view's slab through the axis").above(0.0).default(1.0),
];

/// Every key of a Flodex config, registered with the rig.
pub const PARAMS: [ParamSpec; 63] =
    common::concat(common::simulation_specs(), common::particle_specs(RigDefaults::Flodex), common::wall_specs(RigDefaults::Flodex), OWN_PARAMS);

/// Geometry; unset keys take the profile's default (see [`PARAMS`]).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct GeometryConfig {
    pub profile: GeometryProfile,
    pub cylinder_diameter_m: Option<f64>,
    pub cylinder_diameter_d: Option<f64>,
    pub cylinder_height_m: Option<f64>,
    pub cylinder_height_d: Option<f64>,
    pub orifice_diameter_m: Option<f64>,
    pub orifice_diameter_d: Option<f64>,
    pub disk_unit_m: Option<f64>,
    pub factory_diameter_fraction: f64,
    pub factory_raise_m: f64,
    pub factory_height_m: Option<f64>,
    pub factory_height_d: Option<f64>,
    pub stopper_gap_d: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ProtocolConfig {
    pub fill_fraction: f64,
    pub fill_solid_fraction: Option<f64>,
    pub settle_time_s: f64,
    pub flow_time_limit_s: f64,
    pub stall_time_s: f64,
    pub sample_interval_s: f64,
    pub remove_below_d: f64,
    /// Recycling keeps every contact's history, unlike removal (`rigs/src/flodex/beverloo.rs`).
    pub recycle: bool,
    pub recycle_layer_d: f64,
    pub coverage_threshold: f64,
    pub coverage_inset_d: f64,
    pub coverage_grid: usize,
    pub dt_fraction: f64,
    pub gravity_m_s2: f64,
    pub stress_window_s: f64,
}

/// The index search (mode `index`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct IndexConfig {
    pub disks_mm: Option<Vec<f64>>,
    pub start_mm: f64,
    pub confirmations: usize,
    pub max_runs: usize,
}

/// The percent-success curve (mode `curve`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CurveConfig {
    pub disks_mm: Option<Vec<f64>>,
    pub trials: usize,
    pub confidence: f64,
}

/// A stress-dependent calibrated parameter to evaluate at the bed's bottom stress (section 6.5).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StressConfig {
    pub name: String,
    pub sigma_end_pa: Vec<f64>,
    pub values: Vec<f64>,
    /// `clamp` or `extrapolate`.
    pub policy: String,
    /// Apply the value to the contact law (only for `gamma_star`), not only report it.
    pub apply: bool,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct OutputConfig {
    pub vtk: bool,
    pub plot: bool,
    pub side_view: bool,
    pub slab_half_d: f64,
}

/// A Flodex config, every key in [`PARAMS`] (see there for meanings and defaults).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FlodexConfig {
    #[serde(rename = "type")]
    pub rig_type: String,
    pub mode: Mode,
    pub seed: u64,
    pub particles: Particles,
    /// The contact model by name (default `hertz_mindlin`), e.g.
    /// `{ type = "hertz_mindlin_jkr", surface_energy_j_m2 = 0.01 }`.
    pub contact: Option<toml::Table>,
    pub wall: WallMaterial,
    pub geometry: GeometryConfig,
    pub protocol: ProtocolConfig,
    pub index: IndexConfig,
    pub curve: CurveConfig,
    pub stress: Option<StressConfig>,
    pub output: OutputConfig,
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
    /// Reads a Flodex config table: checked against [`PARAMS`], defaults filled in; an error
    /// names its key ([`CoreError::key`]).
    pub fn from_table(table: &toml::Table) -> Result<Self> {
        let cfg: FlodexConfig = common::read_config("flodex", &PARAMS, table)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// What the parameters' ranges cannot say: the stress table's points, the orifice and the
    /// disks against the cylinder.
    fn validate(&self) -> Result<()> {
        if self.particles.is_capsule() && self.protocol.recycle {
            return Err(
                rig_err("protocol.recycle puts single spheres back on top; capsules cannot be recycled (set recycle = false)").at_key("protocol.recycle")
            );
        }
        if let Some(s) = &self.stress {
            if s.sigma_end_pa.windows(2).any(|w| !(w[0] < w[1])) {
                return Err(rig_err("stress.sigma_end_pa must be ascending").at_key("stress.sigma_end_pa"));
            }
            if s.apply && s.name != "gamma_star" {
                return Err(rig_err(format!(
                    "stress.apply sets the surface energy from gamma_star = gamma / (E' d); `{}` cannot be applied (name it gamma_star or set apply = false)",
                    s.name
                ))
                .at_key("stress.apply"));
            }
            if s.sigma_end_pa.len() != s.values.len() {
                return Err(
                    rig_err(format!("stress.values needs one value per sigma_end ({}, not {})", s.sigma_end_pa.len(), s.values.len())).at_key("stress.values")
                );
            }
        }
        let dims = self.resolve();
        if dims.orifice_diameter >= 2.0 * dims.cylinder_radius {
            let g = &self.geometry;
            let key = match (g.orifice_diameter_m, g.orifice_diameter_d) {
                (Some(_), _) => "geometry.orifice_diameter_m",
                (None, Some(_)) => "geometry.orifice_diameter_d",
                (None, None) => "geometry",
            };
            return Err(rig_err(format!(
                "the orifice ({:.4} m) must be smaller than the cylinder diameter ({:.4} m)",
                dims.orifice_diameter,
                2.0 * dims.cylinder_radius
            ))
            .at_key(key));
        }
        let disks = if self.mode == Mode::Single { Vec::new() } else { self.disks(self.mode) };
        for disk in &disks {
            if disk * dims.disk_unit >= 2.0 * dims.cylinder_radius {
                let key = if self.mode == Mode::Curve { "curve.disks_mm" } else { "index.disks_mm" };
                return Err(rig_err(format!("disk {disk} (x {} m) does not fit the cylinder of diameter {:.4} m", dims.disk_unit, 2.0 * dims.cylinder_radius))
                    .at_key(key));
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
            factory_radius: 0.5 * diameter * g.factory_diameter_fraction,
            factory_base: height + g.factory_raise_m,
            factory_height,
            stopper_gap: g.stopper_gap_d * d,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(text: &str) -> Result<FlodexConfig> {
        FlodexConfig::from_table(&format!("type = \"flodex\"\n{text}").parse().unwrap())
    }

    #[test]
    fn every_default_is_in_its_own_range() {
        for spec in PARAMS.iter() {
            if let Some(d) = &spec.default {
                spec.check("flodex", d).unwrap();
            }
        }
    }

    /// The stress table is optional as a whole, its keys required once it is given; the checks
    /// the ranges cannot make name their key.
    #[test]
    fn stress_table_and_cross_checks_name_their_key() {
        assert!(cfg("").unwrap().stress.is_none());
        let s = cfg("[stress]\nname = \"g\"\nsigma_end_pa = [1.0, 2.0]\nvalues = [1, 2]").unwrap().stress.unwrap();
        assert_eq!((s.policy.as_str(), s.values), ("clamp", vec![1.0, 2.0]));
        let key = |text: &str| cfg(text).unwrap_err().key().map(str::to_string);
        assert_eq!(key("[stress]\nname = \"g\"").as_deref(), Some("stress"));
        assert_eq!(key("[stress]\nname = \"g\"\nsigma_end_pa = [2.0, 1.0]\nvalues = [1, 2]").as_deref(), Some("stress.sigma_end_pa"));
        assert_eq!(key("[geometry]\norifice_diameter_d = 40").as_deref(), Some("geometry.orifice_diameter_d"));
        assert_eq!(key("mode = \"curve\"\n[curve]\ndisks_mm = [100.0]").as_deref(), Some("curve.disks_mm"));
        assert_eq!(key("[curve]\ntrials = 0").as_deref(), Some("curve.trials"));
        assert_eq!(cfg("[output]\n").unwrap().output.side_view, cfg("").unwrap().output.side_view);
    }
}
