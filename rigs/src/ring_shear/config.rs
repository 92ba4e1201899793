//! The ring shear rig's config: its parameters ([`PARAMS`], registered with the rig) and the
//! defaults of each fidelity profile.
//!
//! A key given in the config always wins; a key marked "profile" in `demcal plugins list` (the
//! cell, the travels, the windows, the time step, the wall speed) takes the profile's value when
//! unset; every other key takes its registered default. The `[output]` table's absence and an
//! empty `[output]` mean the same.

use crate::common::{self, Particles, RigDefaults, WallMaterial};
use demcal_core::error::{CoreError, Result};
use demcal_core::params::ParamSpec;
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

/// The ring shear rig's own keys (besides the shared particles, wall and simulation settings).
const OWN_PARAMS: [ParamSpec; 30] = [
    ParamSpec::choice("profile", "-", "fidelity profile (cell size, travels, windows, time step)", &["quick", "standard", "thesis"]).default_word("quick"),
    ParamSpec::choice("particles.distribution", "-", "diameter distribution (normal truncated at 2 sigma)", &["normal", "log_normal"]).default_word("normal"),
    ParamSpec::number("cell.length_d", "d", "cell length in mean diameters").above(0.0).derived("profile: quick 12, standard 20, thesis 24"),
    ParamSpec::number("cell.width_d", "d", "cell width in mean diameters").above(0.0).derived("profile: quick 12, standard 20, thesis 20"),
    ParamSpec::number("cell.separation_d", "d", "plate separation the fill reaches before consolidation")
        .above(0.0)
        .derived("profile: quick 10, standard 12, thesis 12"),
    ParamSpec::number("cell.fin_height_d", "d", "fin height").above(0.0).default(1.5),
    ParamSpec::number("cell.fin_thickness_d", "d", "fin thickness").above(0.0).default(0.5),
    ParamSpec::integer("cell.fin_count", "-", "fins per plate (the pitch length / count lets a fin leaving the periodic boundary re-enter)")
        .at_least(1.0)
        .derived("profile: quick 2, standard 3, thesis 4"),
    ParamSpec::number("protocol.sigma_end_pa", "Pa", "end consolidation stress sigma_end").above(0.0).default(2000.0),
    common::gravity_spec(),
    ParamSpec::number("protocol.wall_speed_m_s", "m/s", "bottom plate speed")
        .above(0.0)
        .derived("profile: thesis 3e-3 (Table 5.3); quick and standard from protocol.target_inertial_number at the lowest locus stress"),
    ParamSpec::numbers("protocol.locus_fractions", "-", "normal stresses of the yield locus as fractions of sigma_end")
        .above(0.0)
        .below(1.0)
        .min_len(2)
        .default_numbers(&[0.4, 0.6, 0.8]),
    ParamSpec::flag(
        "protocol.gravity_during_shear",
        "keep gravity on while shearing (the thesis's); off removes the bed weight from the shear plane's normal stress",
        true,
    ),
    ParamSpec::number("protocol.preshear_travel_d", "d", "pre-shear travel before the first steady-state check")
        .above(0.0)
        .derived("profile: quick 2.5, standard 6, thesis 7.5"),
    ParamSpec::number(
        "protocol.preshear_max_travel_d",
        "d",
        "the pre-shear goes on past preshear_travel_d, 1 d at a time, until the steady state holds (section 5.2), up to this travel",
    )
    .above(0.0)
    .derived("profile: quick preshear_travel_d (fixed travel), standard 40, thesis 40; never below preshear_travel_d"),
    ParamSpec::number("protocol.shear_travel_d", "d", "shear-point travel before the first failure check")
        .above(0.0)
        .derived("profile: quick 1, standard 2, thesis 3"),
    ParamSpec::number(
        "protocol.shear_max_travel_d",
        "d",
        "a shear point goes on past shear_travel_d, 1 d at a time, until its smoothed series has peaked and dropped by peak_drop_fraction, up to this travel",
    )
    .above(0.0)
    .derived("profile: quick shear_travel_d, standard 10, thesis 10; never below shear_travel_d"),
    ParamSpec::number("protocol.window_travel_d", "d", "window of the moving mean (the thesis's 1 s at 3 mm/s = 1.5 d)")
        .above(0.0)
        .derived("profile: quick 0.3, standard 1.5, thesis 1.5"),
    ParamSpec::integer("protocol.samples_per_window", "-", "stress samples per moving-mean window").at_least(1.0).default_int(100),
    ParamSpec::number("protocol.steady_travel_d", "d", "the steady state is the mean over this last travel (the thesis's 2 s = 3 d)")
        .above(0.0)
        .derived("profile: quick 1, standard 3, thesis 3"),
    ParamSpec::number("protocol.steady_tolerance", "-", "relative tolerance of the steady state (section 5.2)").above(0.0).default(0.05),
    ParamSpec::number("protocol.peak_drop_fraction", "-", "a failure peak must be followed by a drop of this fraction of the peak")
        .at_least(0.0)
        .below(1.0)
        .default(0.02),
    ParamSpec::choice(
        "protocol.locus_fit",
        "-",
        "points of the locus fit: shear_points (Schulze's convention) or with_preshear (the thesis's)",
        &["shear_points", "with_preshear"],
    )
    .default_word("shear_points"),
    ParamSpec::number("protocol.dt_fraction", "-", "time step as a fraction of the Rayleigh time of the mean particle")
        .above(0.0)
        .at_most(1.0)
        .derived("profile: quick 0.35, standard 0.25, thesis 0.25"),
    ParamSpec::number("protocol.settle_energy_fraction", "-", "settled when the mean kinetic energy per particle falls below this fraction of m g d")
        .above(0.0)
        .default(1e-4),
    ParamSpec::number("protocol.target_inertial_number", "-", "inertial number the automatic wall speed aims at, at the lowest normal stress")
        .above(0.0)
        .default(1.8e-3),
    ParamSpec::flag("protocol.yield_locus", "shear the locus points (false: the critical state only)", true),
    // 0.5, not the engine's 0.3: at the largest accepted sigma_end / E' (1e-3) the stiffest force
    // chains on the smallest spheres hold steady overlaps of 0.28 to 0.30 of their radius
    // (spheres, psd 0.13, mu 0.5, gamma 0.5 J/m^2 at 4 kPa: the `max_overlap_fraction`
    // response), while a time step past the stability limit drives overlaps through 0.5 within
    // a check interval.
    ParamSpec::number(
        "protocol.max_overlap_fraction",
        "-",
        "the blow-up check: a run stops where a pair overlaps by more than this fraction of the smaller radius",
    )
    .above(0.0)
    .at_most(1.0)
    .default(0.5),
    ParamSpec::flag("output.vtk", "VTK snapshots at the end of each stage", false),
    ParamSpec::flag("output.plot", "a yield locus plot with its Mohr circles (yield_locus.svg)", true),
];

/// Every key of a ring shear config, registered with the rig.
pub const PARAMS: [ParamSpec; 48] =
    common::concat(common::simulation_specs(), common::particle_specs(RigDefaults::RingShear), common::wall_specs(RigDefaults::RingShear), OWN_PARAMS);

/// `[particles]`: the shared keys and the ring shear's distributions.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ParticlesConfig {
    #[serde(flatten)]
    pub base: Particles,
    /// `normal` (truncated at 2 sigma) or `log_normal`.
    pub distribution: String,
}

impl std::ops::Deref for ParticlesConfig {
    type Target = Particles;
    fn deref(&self) -> &Particles {
        &self.base
    }
}

/// Cell dimensions in mean particle diameters; unset values come from the profile.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CellConfig {
    pub length_d: Option<f64>,
    pub width_d: Option<f64>,
    pub separation_d: Option<f64>,
    pub fin_height_d: f64,
    pub fin_thickness_d: f64,
    pub fin_count: Option<usize>,
}

/// The protocol; unset values come from the profile. Windows and limits are in wall travel.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ProtocolConfig {
    pub sigma_end_pa: f64,
    pub wall_speed_m_s: Option<f64>,
    pub locus_fractions: Vec<f64>,
    pub gravity_m_s2: f64,
    pub gravity_during_shear: bool,
    pub preshear_travel_d: Option<f64>,
    pub preshear_max_travel_d: Option<f64>,
    pub shear_travel_d: Option<f64>,
    pub shear_max_travel_d: Option<f64>,
    pub window_travel_d: Option<f64>,
    pub samples_per_window: usize,
    pub steady_travel_d: Option<f64>,
    pub steady_tolerance: f64,
    pub peak_drop_fraction: f64,
    pub locus_fit: String,
    pub dt_fraction: Option<f64>,
    pub settle_energy_fraction: f64,
    pub target_inertial_number: f64,
    pub yield_locus: bool,
    pub max_overlap_fraction: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct OutputConfig {
    pub vtk: bool,
    pub plot: bool,
}

/// A ring shear config, every key in [`PARAMS`] (see there for meanings and defaults).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RingShearConfig {
    #[serde(rename = "type")]
    pub rig_type: String,
    pub profile: Profile,
    pub seed: u64,
    pub particles: ParticlesConfig,
    /// The contact model by name (default `hertz_mindlin`); see `demcal plugins list`.
    pub contact: Option<toml::Table>,
    pub wall: WallMaterial,
    pub cell: CellConfig,
    pub protocol: ProtocolConfig,
    pub output: OutputConfig,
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

/// The largest `sigma_end / E'` a ring shear run accepts (the thesis's design ends at 6.94e-4).
pub const MAX_SIGMA_OVER_MODULUS: f64 = 1.0e-3;

impl RingShearConfig {
    /// Reads a ring shear config table: checked against [`PARAMS`], defaults filled in; an
    /// error names its key ([`demcal_core::error::CoreError::key`]).
    pub fn from_table(table: &toml::Table) -> Result<Self> {
        let cfg: Self = common::read_config("ring_shear", &PARAMS, table)?;
        cfg.check_stress_over_stiffness()?;
        Ok(cfg)
    }

    /// The consolidation stress the particles' stiffness carries: `sigma_end / E'` at most
    /// [`MAX_SIGMA_OVER_MODULUS`]. Above it the static overlaps of the stiffest force chains
    /// reach the engine's limit of 0.3 radius, so the run would stop part way (capsules of
    /// A_r = 3 at 8 kPa on E' = 5.76 MPa, sigma_end / E' = 1.4e-3, do).
    fn check_stress_over_stiffness(&self) -> Result<()> {
        let (sigma, e) = (self.protocol.sigma_end_pa, self.particles.effective_modulus_pa);
        if sigma / e > MAX_SIGMA_OVER_MODULUS {
            return Err(CoreError::config(format!(
                "ring_shear: sigma_end / E' = {sigma} Pa / {e:e} Pa = {:.3e} exceeds {MAX_SIGMA_OVER_MODULUS:e}: the particles' overlaps \
                 would pass 0.3 of their radius; raise particles.effective_modulus_pa to at least {:e} Pa (the Pi group \
                 sigma_end / E' of the thesis's design reaches 6.94e-4) or lower protocol.sigma_end_pa",
                sigma / e,
                sigma / MAX_SIGMA_OVER_MODULUS
            ))
            .at_key("protocol.sigma_end_pa"));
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
            fin_height: c.fin_height_d * d,
            fin_thickness: c.fin_thickness_d * d,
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

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(text: &str) -> Result<RingShearConfig> {
        RingShearConfig::from_table(&format!("type = \"ring_shear\"\n{text}").parse().unwrap())
    }

    /// The README's yield-locus plot: an absent `[output]` and an empty one both plot.
    #[test]
    fn absent_and_empty_output_tables_mean_the_same() {
        for text in ["", "[output]\n"] {
            let o = cfg(text).unwrap().output;
            assert!(o.plot && !o.vtk, "{text:?}");
        }
        assert!(!cfg("[output]\nplot = false").unwrap().output.plot);
    }

    /// Every derived default's words name the value `resolve` takes for each profile.
    #[test]
    fn profile_words_match_the_resolved_profile() {
        let mut checked = 0;
        for spec in PARAMS.iter() {
            let Some(how) = spec.derived.as_deref().and_then(|h| h.strip_prefix("profile: ")) else { continue };
            for words in ["quick", "standard", "thesis"] {
                let Some(value) = how.split(", ").find_map(|w| w.strip_prefix(&format!("{words} "))).and_then(|v| v.split(' ').next()?.parse::<f64>().ok())
                else {
                    continue;
                };
                let c = cfg(&format!("profile = \"{words}\"")).unwrap();
                let r = c.resolve();
                let got = match spec.name.as_ref() {
                    "cell.length_d" => r.length / r.d,
                    "cell.width_d" => r.width / r.d,
                    "cell.separation_d" => r.separation / r.d,
                    "cell.fin_count" => r.fin_count as f64,
                    "protocol.preshear_travel_d" => r.preshear_travel / r.d,
                    "protocol.preshear_max_travel_d" => r.preshear_max_travel / r.d,
                    "protocol.shear_travel_d" => r.shear_travel / r.d,
                    "protocol.shear_max_travel_d" => r.shear_max_travel / r.d,
                    "protocol.window_travel_d" => r.window_travel / r.d,
                    "protocol.steady_travel_d" => r.steady_travel / r.d,
                    "protocol.dt_fraction" => r.dt_fraction,
                    "protocol.wall_speed_m_s" => r.wall_speed,
                    other => panic!("no resolved value for {other}"),
                };
                assert!((got - value).abs() <= 1e-12 * value, "{}: {words} {value} in the words, {got} resolved", spec.name);
                checked += 1;
            }
        }
        assert!(checked >= 30, "{checked} profile values checked");
    }

    #[test]
    fn every_default_is_in_its_own_range() {
        for spec in PARAMS.iter() {
            if let Some(d) = &spec.default {
                spec.check("ring_shear", d).unwrap();
            }
        }
    }

    /// Errors name the key they are about, so the CLI can name its line.
    #[test]
    fn errors_name_their_key() {
        let key = |text: &str| cfg(text).unwrap_err().key().map(str::to_string);
        assert_eq!(key("[particles]\nrestitution = 1.5").as_deref(), Some("particles.restitution"));
        assert_eq!(key("[protocol]\nlocus_fractions = [0.5]").as_deref(), Some("protocol.locus_fractions"));
        assert_eq!(key("[cell]\nfin_count = 2.5").as_deref(), Some("cell.fin_count"));
        assert_eq!(key("[particles]\nshape = \"cube\"").as_deref(), Some("particles.shape"));
        assert_eq!(key("profle = \"quick\"").as_deref(), Some("profle"));
        let e = cfg("[particles]\nsphere_per_capsule = 3").unwrap_err().to_string();
        assert!(e.contains("unknown parameter `sphere_per_capsule`") && e.contains("spheres_per_capsule"), "{e}");
    }

    #[test]
    fn a_stress_the_stiffness_cannot_carry_is_refused_naming_the_fix() {
        let table = |text: &str| -> toml::Table { text.parse().unwrap() };
        let e = RingShearConfig::from_table(&table("type = \"ring_shear\"\n[particles]\neffective_modulus_pa = 5.76e6\n[protocol]\nsigma_end_pa = 8000.0"))
            .unwrap_err();
        assert_eq!(e.key(), Some("protocol.sigma_end_pa"));
        let text = e.to_string();
        assert!(text.contains("1.389e-3") && text.contains("raise particles.effective_modulus_pa to at least 8e6"), "{text}");
        // The thesis's highest stress, and the same Pi group at twice the stress.
        RingShearConfig::from_table(&table("type = \"ring_shear\"\n[particles]\neffective_modulus_pa = 5.76e6\n[protocol]\nsigma_end_pa = 4000.0")).unwrap();
        RingShearConfig::from_table(&table("type = \"ring_shear\"\n[particles]\neffective_modulus_pa = 1.152e7\n[protocol]\nsigma_end_pa = 8000.0")).unwrap();
    }
}
