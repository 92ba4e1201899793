//! What the rigs share: the `[particles]` and `[wall]` tables, the simulation settings (seed,
//! contact model, gravity, the engine's settings), the parameter specs that declare them, and
//! reading a rig's config against the specs it registers.
//!
//! A rig registers every key of its config as a [`ParamSpec`] with a dotted name
//! (`particles.restitution` is `restitution` in `[particles]`); [`read_config`] checks a config
//! against them and fills in their defaults before the rig's config struct is read, so the
//! specs are the one place a name, unit, range or default is written. A spec marked `derived`
//! (a profile's value) stays unset, and the rig works it out; a key given in the config always
//! wins over the profile.

use demcal_core::contact::ContactSpec;
use demcal_core::error::{CoreError, Result};
use demcal_core::material::Material;
use demcal_core::math::Vec3;
use demcal_core::params::{fill_nested, ParamSpec};
use demcal_core::registry::Registry;
use demcal_core::simulation::Settings;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::mem::{ManuallyDrop, MaybeUninit};

/// The rig a shared spec's default is for: the rigs share their tables' keys, not every default.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RigDefaults {
    RingShear,
    Flodex,
}

/// The default of a shared key by rig.
const fn per_rig(rig: RigDefaults, ring_shear: f64, flodex: f64) -> f64 {
    match rig {
        RigDefaults::RingShear => ring_shear,
        RigDefaults::Flodex => flodex,
    }
}

/// The `[particles]` keys both rigs read. Ring shear: Table 5.3's particle (d = 2 mm, 10%
/// spread, e 0.9, mu 0.4, E' = 5.76 MPa, which reproduces Tables 5.4 and 6.5, rotation locked as
/// in section 4.1); Flodex: the reduced Flodex particle of section 6.5 (d = 1 mm, monodisperse),
/// E' 5 MPa, e 0.5 and mu 0.5 assumed, free rotation. Either rig takes spheres or capsules of
/// glued spheres in a row (section 6.4, Fig. 6.13).
pub const fn particle_specs(rig: RigDefaults) -> [ParamSpec; 12] {
    [
        ParamSpec::number("particles.mean_diameter_m", "m", "mean particle diameter d").above(0.0).default(per_rig(rig, 2e-3, 1e-3)),
        ParamSpec::number("particles.psd_relative_std", "-", "sigma_d / d of the diameter distribution (a Pi group of Table 5.2)")
            .at_least(0.0)
            .below(0.5)
            .default(per_rig(rig, 0.1, 0.0)),
        ParamSpec::number("particles.density_kg_m3", "kg/m^3", "particle density (the thesis's fixed value)").above(0.0).default(1000.0),
        ParamSpec::number("particles.effective_modulus_pa", "Pa", "pair modulus E' (Eq. 4.3); Young's modulus follows with the Poisson ratio")
            .above(0.0)
            .default(per_rig(rig, 5.76e6, 5e6)),
        ParamSpec::number("particles.poisson_ratio", "-", "Poisson's ratio").above(-1.0).below(0.5).default(0.3),
        ParamSpec::number("particles.restitution", "-", "coefficient of restitution").above(0.0).at_most(1.0).default(per_rig(rig, 0.9, 0.5)),
        ParamSpec::number("particles.sliding_friction", "-", "particle-particle sliding friction mu").at_least(0.0).default(per_rig(rig, 0.4, 0.5)),
        ParamSpec::number(
            "particles.rolling_friction",
            "-",
            "rolling friction mu_r, read by the contact model's rolling part (`rolling = \"epsd\"`, type C, or `\"constant_torque\"`, type A, in [contact]; a positive value without one is an error); acts only on free rotation",
        )
        .at_least(0.0)
        .default(0.0),
        ParamSpec::flag("particles.rotation_locked", "rotation frozen to stand in for shape (thesis section 4.1)", matches!(rig, RigDefaults::RingShear)),
        ParamSpec::choice(
            "particles.shape",
            "-",
            "glued spheres in a row for capsules (section 6.4); the size distribution is the volume-equivalent diameter's",
            &["sphere", "capsule"],
        )
        .default_word("sphere"),
        ParamSpec::number("particles.aspect_ratio", "-", "capsule aspect ratio A_r (length over width)").at_least(1.0).at_most(3.0).default(2.0),
        ParamSpec::integer("particles.spheres_per_capsule", "-", "spheres per capsule (5 for A_r = 2, Fig. 6.13)").at_least(2.0).at_most(8.0).default_int(5),
    ]
}

/// The `[wall]` keys: the walls' material (steel-like; the ring shear's plates, the Flodex
/// cylinder and plate). Flodex walls: mu 0.3, assumed for polished steel.
pub const fn wall_specs(rig: RigDefaults) -> [ParamSpec; 4] {
    let modulus = ParamSpec::number("wall.youngs_modulus_pa", "Pa", "the walls' Young's modulus").above(0.0);
    [
        match rig {
            RigDefaults::RingShear => modulus.default(2e11),
            RigDefaults::Flodex => modulus.derived("the particles' Young's modulus (the wall pair's E' is twice the particle pair's)"),
        },
        ParamSpec::number("wall.poisson_ratio", "-", "the walls' Poisson's ratio").above(-1.0).below(0.5).default(0.3),
        ParamSpec::number("wall.restitution", "-", "particle-wall coefficient of restitution").above(0.0).at_most(1.0).default(per_rig(rig, 0.9, 0.5)),
        ParamSpec::number("wall.sliding_friction", "-", "particle-wall sliding friction").at_least(0.0).default(per_rig(rig, 0.5, 0.3)),
    ]
}

/// The simulation settings every rig takes at the top: the seed and the contact model.
pub const fn simulation_specs() -> [ParamSpec; 2] {
    [
        ParamSpec::integer("seed", "-", "seed of the random fill").at_least(0.0).default_int(1),
        ParamSpec::table("contact", "the contact model by name (`type`) with its laws' parameters; see docs/contact-laws.md")
            .derived("type = \"hertz_mindlin\""),
    ]
}

/// Gravity, a key of every rig's `[protocol]`.
pub const fn gravity_spec() -> ParamSpec {
    ParamSpec::number("protocol.gravity_m_s2", "m/s^2", "gravitational acceleration, downwards").at_least(0.0).default(9.81)
}

/// Four spec arrays as one (`N` = A + B + C + D, checked when the constant is evaluated).
pub const fn concat<const A: usize, const B: usize, const C: usize, const D: usize, const N: usize>(
    a: [ParamSpec; A],
    b: [ParamSpec; B],
    c: [ParamSpec; C],
    d: [ParamSpec; D],
) -> [ParamSpec; N] {
    assert!(A + B + C + D == N, "concat: N must be the sum of the lengths");
    let parts = ManuallyDrop::new((a, b, c, d));
    let tuple = (&raw const parts).cast::<([ParamSpec; A], [ParamSpec; B], [ParamSpec; C], [ParamSpec; D])>();
    let mut out = [const { MaybeUninit::<ParamSpec>::uninit() }; N];
    let lens = [A, B, C, D];
    let mut k = 0;
    let mut part = 0;
    while part < 4 {
        // SAFETY: each element of the four arrays (held undropped in `parts`) is moved out
        // exactly once, into `out`, which is then fully initialized.
        let first: *const ParamSpec = unsafe {
            match part {
                0 => (&raw const (*tuple).0).cast(),
                1 => (&raw const (*tuple).1).cast(),
                2 => (&raw const (*tuple).2).cast(),
                _ => (&raw const (*tuple).3).cast(),
            }
        };
        let mut i = 0;
        while i < lens[part] {
            out[k] = MaybeUninit::new(unsafe { std::ptr::read(first.add(i)) });
            i += 1;
            k += 1;
        }
        part += 1;
    }
    unsafe { std::ptr::read((&raw const out).cast::<[ParamSpec; N]>()) }
}

/// Checks a rig's config table against its specs, fills in their defaults and reads it. Every
/// error is about a key (its dotted name, [`CoreError::key`]), so the caller holding the
/// config's text names its line.
pub fn read_config<T: DeserializeOwned>(rig: &str, specs: &[ParamSpec], table: &toml::Table) -> Result<T> {
    let filled = fill_nested(&format!("rig `{rig}`"), specs, table)?;
    toml::Value::Table(filled).try_into().map_err(|e: toml::de::Error| CoreError::Rig { rig: rig.into(), message: e.to_string().trim_end().to_string() })
}

/// The shared `[particles]` keys.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Particles {
    pub mean_diameter_m: f64,
    pub psd_relative_std: f64,
    pub density_kg_m3: f64,
    /// The pair modulus E' (Eq. 4.3).
    pub effective_modulus_pa: f64,
    pub poisson_ratio: f64,
    pub restitution: f64,
    pub sliding_friction: f64,
    pub rolling_friction: f64,
    pub rotation_locked: bool,
    /// `sphere` or `capsule`.
    pub shape: String,
    pub aspect_ratio: f64,
    pub spheres_per_capsule: usize,
}

impl Particles {
    pub fn is_capsule(&self) -> bool {
        self.shape == "capsule"
    }
    /// The particles' material, `powder`, with Young's modulus from the pair modulus.
    pub fn material(&self) -> Material {
        Material::from_pair_modulus(
            "powder",
            self.density_kg_m3,
            self.effective_modulus_pa,
            self.poisson_ratio,
            self.restitution,
            self.sliding_friction,
            self.rolling_friction,
        )
    }
}

/// The `[wall]` keys.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct WallMaterial {
    /// Unset: the particles' Young's modulus.
    pub youngs_modulus_pa: Option<f64>,
    pub poisson_ratio: f64,
    pub restitution: f64,
    pub sliding_friction: f64,
}

impl WallMaterial {
    /// The walls' material, `wall` (steel's density, no rolling friction).
    pub fn material(&self, particles: &Material) -> Material {
        Material {
            name: "wall".into(),
            density_kg_m3: 7800.0,
            youngs_modulus_pa: self.youngs_modulus_pa.unwrap_or(particles.youngs_modulus_pa),
            poisson_ratio: self.poisson_ratio,
            restitution: self.restitution,
            sliding_friction: self.sliding_friction,
            rolling_friction: 0.0,
        }
    }
}

/// The contact model a rig's `[contact]` names (`hertz_mindlin` without one).
pub fn contact(table: Option<&toml::Table>, registry: &Registry) -> Result<ContactSpec> {
    match table {
        Some(t) => registry.resolve_contact(t),
        None => registry.resolve_contact(&toml::toml! { type = "hertz_mindlin" }),
    }
}

/// The engine settings of a rig's simulation: a skin of 0.15 d, a blow-up at an overlap of 30%
/// of the smaller radius, checked every 200 steps, no spatial sort; the time step is set later.
pub fn settings(d: f64, gravity_m_s2: f64, threads: usize) -> Settings {
    Settings {
        dt: 1.0,
        skin: 0.15 * d,
        gravity: Vec3::new(0.0, 0.0, -gravity_m_s2),
        max_overlap_fraction: 0.3,
        check_every: 200,
        threads: threads.max(1),
        sort_every: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn concat_keeps_every_spec_in_order() {
        static ALL: [ParamSpec; 19] =
            concat(simulation_specs(), particle_specs(RigDefaults::Flodex), wall_specs(RigDefaults::Flodex), [ParamSpec::flag("x", "x", true)]);
        let names: Vec<&str> = ALL.iter().map(|s| s.name.as_ref()).collect();
        assert_eq!(names[0], "seed");
        assert_eq!(names[2], "particles.mean_diameter_m");
        assert_eq!(names[13], "particles.spheres_per_capsule");
        assert_eq!(names[14], "wall.youngs_modulus_pa");
        assert_eq!(names[18], "x");
        assert!(ALL[14].derived.is_some() && ALL[14].default.is_none());
    }
}
