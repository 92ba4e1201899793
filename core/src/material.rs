//! Materials and the pair properties derived from two of them (thesis Eq. 4.3, Mindlin's G*),
//! with a slot per contact-law part for the constants a part derives from them once per pair.

use crate::error::{CoreError, Result};
use serde::{Deserialize, Serialize};

/// The bulk properties of one material (particles or walls). Validated on construction.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    pub name: String,
    /// Particle (skeletal) density.
    pub density_kg_m3: f64,
    pub youngs_modulus_pa: f64,
    pub poisson_ratio: f64,
    /// Coefficient of restitution, in (0, 1].
    pub restitution: f64,
    /// Coulomb sliding friction coefficient.
    pub sliding_friction: f64,
    /// Rolling friction coefficient (used by rolling-resistance parts only).
    #[serde(default)]
    pub rolling_friction: f64,
}

impl Material {
    /// Checks every property against its physical range.
    pub fn validate(&self) -> Result<()> {
        let owner = format!("material `{}`", self.name);
        let bad = |param: &str, value: f64, spec: &str| {
            Err(CoreError::OutOfRange { owner: owner.clone(), param: param.into(), value: value.to_string(), spec: spec.into() })
        };
        if !(self.density_kg_m3 > 0.0 && self.density_kg_m3.is_finite()) {
            return bad("density_kg_m3", self.density_kg_m3, "a positive density in kg/m^3");
        }
        if !(self.youngs_modulus_pa > 0.0 && self.youngs_modulus_pa.is_finite()) {
            return bad("youngs_modulus_pa", self.youngs_modulus_pa, "a positive Young's modulus in Pa");
        }
        if !(self.poisson_ratio > -1.0 && self.poisson_ratio < 0.5) {
            return bad("poisson_ratio", self.poisson_ratio, "a Poisson's ratio in (-1, 0.5)");
        }
        if !(self.restitution > 0.0 && self.restitution <= 1.0) {
            return bad("restitution", self.restitution, "a coefficient of restitution in (0, 1]");
        }
        if !(self.sliding_friction >= 0.0 && self.sliding_friction.is_finite()) {
            return bad("sliding_friction", self.sliding_friction, "a friction coefficient >= 0");
        }
        if !(self.rolling_friction >= 0.0 && self.rolling_friction.is_finite()) {
            return bad("rolling_friction", self.rolling_friction, "a rolling friction coefficient >= 0");
        }
        Ok(())
    }

    /// A material given by the pair modulus `e_star` two of its particles make (Eq. 4.3
    /// inverted), as rigs take it from their Pi groups.
    pub fn from_pair_modulus(
        name: &str,
        density_kg_m3: f64,
        e_star: f64,
        poisson_ratio: f64,
        restitution: f64,
        sliding_friction: f64,
        rolling_friction: f64,
    ) -> Self {
        Material {
            name: name.into(),
            density_kg_m3,
            youngs_modulus_pa: Self::youngs_modulus_for_pair_modulus(e_star, poisson_ratio),
            poisson_ratio,
            restitution,
            sliding_friction,
            rolling_friction,
        }
    }

    /// A material with the given Young's modulus such that two of them make the pair modulus
    /// `e_star` (Eq. 4.3 with equal materials: E' = E / (2 (1 - nu^2))).
    pub fn youngs_modulus_for_pair_modulus(e_star: f64, poisson_ratio: f64) -> f64 {
        2.0 * e_star * (1.0 - poisson_ratio * poisson_ratio)
    }
}

/// Per-pair overrides of the combined restitution and friction (EDEM's "interactions").
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InteractionOverride {
    pub materials: [String; 2],
    pub restitution: Option<f64>,
    pub sliding_friction: Option<f64>,
    pub rolling_friction: Option<f64>,
}

/// What a contact law reads of the two materials of a pair.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(from = "PairPropertiesWire", into = "PairPropertiesWire")]
pub struct PairProperties {
    /// Eq. 4.3: 1/E' = (1 - nu_i^2)/E_i + (1 - nu_j^2)/E_j.
    pub e_star: f64,
    /// Mindlin: 1/G* = 2 (2 - nu_i)(1 + nu_i)/E_i + 2 (2 - nu_j)(1 + nu_j)/E_j.
    pub g_star: f64,
    pub restitution: f64,
    pub sliding_friction: f64,
    pub rolling_friction: f64,
    /// A constant of the pair for each part of its contact law, in the order [`Self::NORMAL`],
    /// [`Self::DAMPING`], [`Self::TANGENTIAL`], [`Self::ROLLING`]: what the part derives from
    /// the fields above (`derive_pair_constant` of the part traits), once per material pair
    /// when a simulation is built, so that a contact reads it instead of computing it (a
    /// logarithm, say). Zero until then.
    pub derived: [f64; 4],
}

impl PairProperties {
    /// The slots of [`PairProperties::derived`].
    pub const NORMAL: usize = 0;
    pub const DAMPING: usize = 1;
    pub const TANGENTIAL: usize = 2;
    pub const ROLLING: usize = 3;
}

/// [`PairProperties`] as checkpoints store it: six numbers, the damping part's constant fourth
/// (the layout of every checkpoint format; the constants are derived again when a simulation
/// is built from a checkpoint).
#[derive(Clone, Copy, Serialize, Deserialize)]
struct PairPropertiesWire {
    e_star: f64,
    g_star: f64,
    restitution: f64,
    damping_constant: f64,
    sliding_friction: f64,
    rolling_friction: f64,
}

impl From<PairProperties> for PairPropertiesWire {
    fn from(p: PairProperties) -> Self {
        PairPropertiesWire {
            e_star: p.e_star,
            g_star: p.g_star,
            restitution: p.restitution,
            damping_constant: p.derived[PairProperties::DAMPING],
            sliding_friction: p.sliding_friction,
            rolling_friction: p.rolling_friction,
        }
    }
}

impl From<PairPropertiesWire> for PairProperties {
    fn from(w: PairPropertiesWire) -> Self {
        let mut derived = [0.0; 4];
        derived[PairProperties::DAMPING] = w.damping_constant;
        PairProperties {
            e_star: w.e_star,
            g_star: w.g_star,
            restitution: w.restitution,
            sliding_friction: w.sliding_friction,
            rolling_friction: w.rolling_friction,
            derived,
        }
    }
}

impl PairProperties {
    /// Combines two materials. Restitution and friction of unlike materials default to the
    /// mean of the two unless an [`InteractionOverride`] names the pair.
    pub fn combine(a: &Material, b: &Material, over: Option<&InteractionOverride>) -> Self {
        let e_star = 1.0 / ((1.0 - a.poisson_ratio.powi(2)) / a.youngs_modulus_pa + (1.0 - b.poisson_ratio.powi(2)) / b.youngs_modulus_pa);
        let g_inv = |m: &Material| 2.0 * (2.0 - m.poisson_ratio) * (1.0 + m.poisson_ratio) / m.youngs_modulus_pa;
        let g_star = 1.0 / (g_inv(a) + g_inv(b));
        let mean = |x: f64, y: f64| if x == y { x } else { 0.5 * (x + y) };
        let restitution = over.and_then(|o| o.restitution).unwrap_or(mean(a.restitution, b.restitution));
        PairProperties {
            e_star,
            g_star,
            restitution,
            sliding_friction: over.and_then(|o| o.sliding_friction).unwrap_or(mean(a.sliding_friction, b.sliding_friction)),
            rolling_friction: over.and_then(|o| o.rolling_friction).unwrap_or(mean(a.rolling_friction, b.rolling_friction)),
            derived: [0.0; 4],
        }
    }
}

/// The materials of a scene and the pair properties of every pair, cached.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct MaterialTable {
    materials: Vec<Material>,
    overrides: Vec<InteractionOverride>,
    pairs: Vec<PairProperties>,
}

impl MaterialTable {
    pub fn new(materials: Vec<Material>, overrides: Vec<InteractionOverride>) -> Result<Self> {
        for (i, m) in materials.iter().enumerate() {
            m.validate()?;
            if materials[..i].iter().any(|o| o.name == m.name) {
                return Err(CoreError::config(format!("material `{}` is defined twice", m.name)));
            }
        }
        let mut t = MaterialTable { materials, overrides, pairs: Vec::new() };
        for o in &t.overrides {
            for name in &o.materials {
                t.index_of(name)?;
            }
        }
        t.rebuild_pairs();
        Ok(t)
    }

    fn rebuild_pairs(&mut self) {
        let n = self.materials.len();
        self.pairs = (0..n * n)
            .map(|k| {
                let (a, b) = (&self.materials[k / n], &self.materials[k % n]);
                let over = self
                    .overrides
                    .iter()
                    .find(|o| (o.materials[0] == a.name && o.materials[1] == b.name) || (o.materials[0] == b.name && o.materials[1] == a.name));
                PairProperties::combine(a, b, over)
            })
            .collect();
    }

    pub fn len(&self) -> usize {
        self.materials.len()
    }
    pub fn is_empty(&self) -> bool {
        self.materials.is_empty()
    }
    pub fn get(&self, id: usize) -> &Material {
        &self.materials[id]
    }
    pub fn materials(&self) -> &[Material] {
        &self.materials
    }
    /// The index of a material by name, or an error listing the defined ones.
    pub fn index_of(&self, name: &str) -> Result<usize> {
        self.materials.iter().position(|m| m.name == name).ok_or_else(|| CoreError::UnknownName {
            kind: "material".into(),
            name: name.into(),
            known: self.materials.iter().map(|m| m.name.clone()).collect(),
        })
    }
    /// The cached properties of the pair (a, b).
    #[inline]
    pub fn pair(&self, a: usize, b: usize) -> &PairProperties {
        &self.pairs[a * self.materials.len() + b]
    }
    /// Fills the derived constants of every pair: `derive(k, pair)` for pair `k = a n + b` (the
    /// index of its contact law).
    pub fn derive_pair_constants(&mut self, mut derive: impl FnMut(usize, &mut PairProperties) -> Result<()>) -> Result<()> {
        self.pairs.iter_mut().enumerate().try_for_each(|(k, pair)| derive(k, pair))
    }
    /// The index of the unordered pair (a, b) in `0..n*n` (same for (b, a)).
    #[inline]
    pub fn pair_index(&self, a: usize, b: usize) -> usize {
        let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
        lo * self.materials.len() + hi
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub fn steel_like(name: &str) -> Material {
        Material {
            name: name.into(),
            density_kg_m3: 7800.0,
            youngs_modulus_pa: 2e11,
            poisson_ratio: 0.3,
            restitution: 0.9,
            sliding_friction: 0.3,
            rolling_friction: 0.0,
        }
    }

    #[test]
    fn pair_modulus_of_equal_materials() {
        let m = steel_like("a");
        let p = PairProperties::combine(&m, &m, None);
        assert!((p.e_star - 2e11 / (2.0 * 0.91)).abs() / p.e_star < 1e-14);
        let g = 2e11 / (2.0 * 1.3);
        // G* = G / (2 (2 - nu)) for equal materials.
        assert!((p.g_star - g / (2.0 * 1.7)).abs() / p.g_star < 1e-14);
        let e = Material::youngs_modulus_for_pair_modulus(1e7, 0.3);
        let m2 = Material { youngs_modulus_pa: e, ..m };
        assert!((PairProperties::combine(&m2, &m2, None).e_star - 1e7).abs() < 1e-6);
    }

    #[test]
    fn rejects_bad_materials() {
        let mut m = steel_like("a");
        m.youngs_modulus_pa = -1.0;
        assert!(m.validate().unwrap_err().to_string().contains("youngs_modulus_pa"));
        let mut m = steel_like("a");
        m.restitution = 1.5;
        assert!(m.validate().unwrap_err().to_string().contains("(0, 1]"));
    }
}
