//! The ring shear rig's config, with the defaults of each fidelity profile.

use demcal_core::error::{CoreError, Result};
use serde::{Deserialize, Serialize};

/// Fidelity profiles. Dimensions are in mean particle diameters d.
///
/// | profile | cell (l x w x H) | fins | particles | wall speed | pre-shear / shear travel |
/// | --- | --- | --- | --- | --- | --- |
/// | `quick` | 12 x 12 x 10 d | 2 per plate, 1.5 d high | about 1,400 | from inertial number 1.8e-3 at the lowest normal stress | 2.5 d / 1 d, fixed |
/// | `standard` | 20 x 20 x 12 d | 3 per plate | about 4,200 | as quick | at least 6 d / 2 d: to steady state (at most 40 d) / to failure (at most 10 d) |
/// | `thesis` | 24 x 20 x 12 d | 4 per plate | about 5,500 | 3 mm/s (Table 5.3) | at least 15 mm / 6 mm at d = 2 mm, then as standard |
///
/// `quick` is for tests and is exempt from the 20 d rule of contact-models.md; its travels are
/// fixed (the steady state and the failure drop are reported, not awaited).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Profile {
    #[default]
    Quick,
    Standard,
    Thesis,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParticlesConfig {
    #[serde(default = "d_mean")]
    pub mean_diameter_m: f64,
    /// sigma_d / d of the diameter distribution (a Pi group of Table 5.2).
    #[serde(default = "d_psd")]
    pub psd_relative_std: f64,
    /// `normal` (truncated at 2 sigma) or `log_normal`.
    #[serde(default = "d_dist")]
    pub distribution: String,
    #[serde(default = "d_rho")]
    pub density_kg_m3: f64,
    /// The pair modulus E' (Eq. 4.3); Young's modulus is derived with the Poisson ratio.
    #[serde(default = "d_estar")]
    pub effective_modulus_pa: f64,
    #[serde(default = "d_nu")]
    pub poisson_ratio: f64,
    #[serde(default = "d_e")]
    pub restitution: f64,
    #[serde(default = "d_mu")]
    pub sliding_friction: f64,
    /// Rolling friction coefficient mu_r, read by the contact model's rolling part, which is
    /// chosen by name in `[contact]`: `rolling = "epsd"` (type C, elastic-plastic
    /// spring-dashpot) or `rolling = "constant_torque"` (type A), for example
    /// `[contact] type = "hertz_mindlin"` with `rolling = "epsd"`. A positive value without a
    /// rolling part is an error (it would do nothing). Acts only on free rotation
    /// (`rotation_locked = false`).
    #[serde(default)]
    pub rolling_friction: f64,
    /// Thesis section 4.1: rotation frozen to stand in for shape.
    #[serde(default = "d_true")]
    pub rotation_locked: bool,
    /// `sphere` or `capsule` (glued spheres in a row, thesis section 6.4). For capsules the
    /// size distribution applies to the volume-equivalent diameter, which is the d of the Pi
    /// groups.
    #[serde(default = "d_shape")]
    pub shape: String,
    /// Capsule aspect ratio A_r (length over width).
    #[serde(default = "d_ar")]
    pub aspect_ratio: f64,
    /// Spheres per capsule (5 for A_r = 2, Fig. 6.13).
    #[serde(default = "d_nspheres")]
    pub spheres_per_capsule: usize,
}

fn d_shape() -> String {
    "sphere".into()
}
fn d_ar() -> f64 {
    2.0
}
fn d_nspheres() -> usize {
    5
}

fn d_mean() -> f64 {
    2e-3
}
fn d_psd() -> f64 {
    0.1
}
fn d_dist() -> String {
    "normal".into()
}
fn d_rho() -> f64 {
    1000.0
}
fn d_estar() -> f64 {
    5.76e6
}
fn d_nu() -> f64 {
    0.3
}
fn d_e() -> f64 {
    0.9
}
fn d_mu() -> f64 {
    0.4
}
fn d_true() -> bool {
    true
}

impl Default for ParticlesConfig {
    fn default() -> Self {
        toml::from_str("").unwrap()
    }
}

/// The plates' material (steel-like by default).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallMaterialConfig {
    #[serde(default = "w_e")]
    pub youngs_modulus_pa: f64,
    #[serde(default = "d_nu")]
    pub poisson_ratio: f64,
    #[serde(default = "d_e")]
    pub restitution: f64,
    #[serde(default = "w_mu")]
    pub sliding_friction: f64,
}
fn w_e() -> f64 {
    2e11
}
fn w_mu() -> f64 {
    0.5
}
impl Default for WallMaterialConfig {
    fn default() -> Self {
        toml::from_str("").unwrap()
    }
}

/// Cell dimensions in mean particle diameters; unset values come from the profile.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellConfig {
    pub length_d: Option<f64>,
    pub width_d: Option<f64>,
    /// Plate separation the fill reaches before consolidation.
    pub separation_d: Option<f64>,
    pub fin_height_d: Option<f64>,
    pub fin_thickness_d: Option<f64>,
    /// Fins per plate; the pitch length / count lets a fin leaving the periodic boundary
    /// re-enter on the other side.
    pub fin_count: Option<usize>,
}

/// The protocol; unset values come from the profile. Windows and limits are in wall travel.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProtocolConfig {
    #[serde(default = "p_sigma")]
    pub sigma_end_pa: f64,
    pub wall_speed_m_s: Option<f64>,
    /// Normal stresses of the yield locus as fractions of sigma_end.
    #[serde(default = "p_fractions")]
    pub locus_fractions: Vec<f64>,
    #[serde(default = "p_g")]
    pub gravity_m_s2: f64,
    /// Keep gravity on while shearing (the thesis's); off removes the bed weight from the
    /// shear plane's normal stress.
    #[serde(default = "d_true")]
    pub gravity_during_shear: bool,
    /// Pre-shear travel before the first steady-state check.
    pub preshear_travel_d: Option<f64>,
    /// The pre-shear goes on past `preshear_travel_d`, 1 d at a time, until the steady state
    /// holds (the last `steady_travel_d` within `steady_tolerance`, section 5.2), up to this
    /// travel; then it stops with `preshear_converged = 0`. Default: `preshear_travel_d` at
    /// `quick` (fixed travel), 40 d at `standard` and `thesis`.
    pub preshear_max_travel_d: Option<f64>,
    /// Shear-point travel before the first failure check.
    pub shear_travel_d: Option<f64>,
    /// A shear point goes on past `shear_travel_d`, 1 d at a time, until its smoothed series
    /// has peaked and dropped by `peak_drop_fraction` (failure), up to this travel. Default:
    /// `shear_travel_d` at `quick`, 10 d at `standard` and `thesis`.
    pub shear_max_travel_d: Option<f64>,
    /// Window of the moving mean (the thesis's 1 s at 3 mm/s = 3 mm = 1.5 d; 0.3 d at `quick`).
    pub window_travel_d: Option<f64>,
    #[serde(default = "p_samples")]
    pub samples_per_window: usize,
    /// The steady state is the mean over this last travel (the thesis's 2 s = 6 mm = 3 d).
    pub steady_travel_d: Option<f64>,
    #[serde(default = "p_tol")]
    pub steady_tolerance: f64,
    /// A failure peak must be followed by a drop of this fraction of the peak.
    #[serde(default = "p_drop")]
    pub peak_drop_fraction: f64,
    /// `shear_points` (Schulze's convention) or `with_preshear` (the thesis's).
    #[serde(default = "p_fit")]
    pub locus_fit: String,
    /// Time step as a fraction of the Rayleigh time of the mean particle (0.35 at `quick`,
    /// 0.25 otherwise).
    pub dt_fraction: Option<f64>,
    /// Settled when the mean kinetic energy per particle falls below this fraction of m g d.
    #[serde(default = "p_ke")]
    pub settle_energy_fraction: f64,
    /// Inertial number the automatic wall speed aims at, at the lowest normal stress.
    #[serde(default = "p_inertial")]
    pub target_inertial_number: f64,
    /// Shear the locus points (false: the critical state only).
    #[serde(default = "d_true")]
    pub yield_locus: bool,
}
fn p_sigma() -> f64 {
    2000.0
}
fn p_fractions() -> Vec<f64> {
    vec![0.4, 0.6, 0.8]
}
fn p_g() -> f64 {
    9.81
}
fn p_samples() -> usize {
    100
}
fn p_tol() -> f64 {
    0.05
}
fn p_drop() -> f64 {
    0.02
}
fn p_fit() -> String {
    "shear_points".into()
}
fn p_ke() -> f64 {
    1e-4
}
fn p_inertial() -> f64 {
    1.8e-3
}
impl Default for ProtocolConfig {
    fn default() -> Self {
        toml::from_str("").unwrap()
    }
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputConfig {
    /// VTK snapshots at the end of each stage.
    #[serde(default)]
    pub vtk: bool,
    /// A yield locus plot with its Mohr circles.
    #[serde(default = "d_true")]
    pub plot: bool,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RingShearConfig {
    #[serde(rename = "type")]
    pub rig_type: String,
    #[serde(default)]
    pub profile: Profile,
    #[serde(default = "seed")]
    pub seed: u64,
    #[serde(default)]
    pub particles: ParticlesConfig,
    /// The contact model by name (default `hertz_mindlin`); see `demcal plugins list`.
    pub contact: Option<toml::Table>,
    #[serde(default)]
    pub wall: WallMaterialConfig,
    #[serde(default)]
    pub cell: CellConfig,
    #[serde(default)]
    pub protocol: ProtocolConfig,
    #[serde(default)]
    pub output: OutputConfig,
}
fn seed() -> u64 {
    1
}

/// Every dimension and limit resolved, in SI.
#[derive(Clone, Debug, Serialize)]
pub struct Resolved {
    pub d: f64,
    pub length: f64,
    pub width: f64,
    pub separation: f64,
    pub fin_height: f64,
    pub fin_thickness: f64,
    pub fin_count: usize,
    pub wall_speed: f64,
    pub preshear_travel: f64,
    pub preshear_max_travel: f64,
    pub shear_travel: f64,
    pub shear_max_travel: f64,
    pub window_travel: f64,
    pub steady_travel: f64,
    pub dt_fraction: f64,
}

impl RingShearConfig {
    pub fn from_table(table: &toml::Table) -> Result<Self> {
        let text = toml::to_string(table).map_err(|e| CoreError::config(e.to_string()))?;
        let cfg: RingShearConfig =
            toml::from_str(&text).map_err(|e| CoreError::Rig { rig: "ring_shear".into(), message: e.to_string().trim_end().to_string() })?;
        cfg.validate()?;
        Ok(cfg)
    }

    fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(CoreError::Rig { rig: "ring_shear".into(), message: m });
        let p = &self.particles;
        if !(p.mean_diameter_m > 0.0) || !(p.psd_relative_std >= 0.0 && p.psd_relative_std < 0.5) {
            return bad("particles: mean_diameter_m must be positive and psd_relative_std in [0, 0.5)".into());
        }
        if !(p.effective_modulus_pa > 0.0) {
            return bad("particles.effective_modulus_pa must be positive".into());
        }
        let pr = &self.protocol;
        if !(pr.sigma_end_pa > 0.0) {
            return bad("protocol.sigma_end_pa must be positive".into());
        }
        if pr.locus_fractions.len() < 2 || pr.locus_fractions.iter().any(|f| !(*f > 0.0 && *f < 1.0)) {
            return bad("protocol.locus_fractions needs at least two fractions of sigma_end in (0, 1)".into());
        }
        for (name, v) in [
            ("preshear_travel_d", pr.preshear_travel_d),
            ("preshear_max_travel_d", pr.preshear_max_travel_d),
            ("shear_travel_d", pr.shear_travel_d),
            ("shear_max_travel_d", pr.shear_max_travel_d),
        ] {
            if let Some(v) = v {
                if !(v > 0.0 && v.is_finite()) {
                    return bad(format!("protocol.{name} = {v}: a travel in mean diameters must be positive"));
                }
            }
        }
        if !["shear_points", "with_preshear"].contains(&pr.locus_fit.as_str()) {
            return bad(format!("protocol.locus_fit = \"{}\": use \"shear_points\" or \"with_preshear\"", pr.locus_fit));
        }
        if !["sphere", "capsule"].contains(&p.shape.as_str()) {
            return bad(format!("particles.shape = \"{}\": use \"sphere\" or \"capsule\"", p.shape));
        }
        if p.shape == "capsule" && !(p.aspect_ratio >= 1.0 && p.spheres_per_capsule >= 2) {
            return bad("particles: a capsule needs aspect_ratio >= 1 and spheres_per_capsule >= 2".into());
        }
        if !["normal", "log_normal"].contains(&p.distribution.as_str()) {
            return bad(format!("particles.distribution = \"{}\": use \"normal\" or \"log_normal\"", p.distribution));
        }
        Ok(())
    }

    /// Dimensions and limits in SI, from the profile and any overrides.
    pub fn resolve(&self) -> Resolved {
        let d = self.particles.mean_diameter_m;
        let (l, w, h, fins, pre, shear) = match self.profile {
            Profile::Quick => (12.0, 12.0, 10.0, 2, 2.5, 1.0),
            Profile::Standard => (20.0, 20.0, 12.0, 3, 6.0, 2.0),
            Profile::Thesis => (24.0, 20.0, 12.0, 4, 7.5, 3.0),
        };
        let c = &self.cell;
        let quick = self.profile == Profile::Quick;
        let pre_travel = self.protocol.preshear_travel_d.unwrap_or(pre);
        let shear_travel = self.protocol.shear_travel_d.unwrap_or(shear);
        let separation = c.separation_d.unwrap_or(h) * d;
        let lowest = self.protocol.locus_fractions.iter().cloned().fold(1.0, f64::min) * self.protocol.sigma_end_pa;
        // Inertial number I = (v / H) d / sqrt(sigma / rho).
        let auto_speed = self.protocol.target_inertial_number * separation / d * (lowest / self.particles.density_kg_m3).sqrt();
        let wall_speed = self.protocol.wall_speed_m_s.unwrap_or(match self.profile {
            Profile::Thesis => 3e-3,
            _ => auto_speed,
        });
        Resolved {
            d,
            length: c.length_d.unwrap_or(l) * d,
            width: c.width_d.unwrap_or(w) * d,
            separation,
            fin_height: c.fin_height_d.unwrap_or(1.5) * d,
            fin_thickness: c.fin_thickness_d.unwrap_or(0.5) * d,
            fin_count: c.fin_count.unwrap_or(fins).max(1),
            wall_speed,
            preshear_travel: pre_travel * d,
            preshear_max_travel: self.protocol.preshear_max_travel_d.unwrap_or(if quick { pre_travel } else { 40.0 }).max(pre_travel) * d,
            shear_travel: shear_travel * d,
            shear_max_travel: self.protocol.shear_max_travel_d.unwrap_or(if quick { shear_travel } else { 10.0 }).max(shear_travel) * d,
            window_travel: self.protocol.window_travel_d.unwrap_or(match self.profile {
                Profile::Quick => 0.3,
                _ => 1.5,
            }) * d,
            dt_fraction: self.protocol.dt_fraction.unwrap_or(match self.profile {
                Profile::Quick => 0.35,
                _ => 0.25,
            }),
            steady_travel: self.protocol.steady_travel_d.unwrap_or(match self.profile {
                Profile::Quick => 1.0,
                _ => 3.0,
            }) * d,
        }
    }
}
