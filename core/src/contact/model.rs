//! The composed contact model.

use super::*;
use crate::params::Params;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// A part by registered name with its validated parameters: what a checkpoint stores.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PartSpec {
    pub name: String,
    pub params: Params,
}

/// The names and parameters of a composed model, enough to rebuild it from the registry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContactSpec {
    pub normal: PartSpec,
    pub damping: PartSpec,
    pub tangential: PartSpec,
    pub rolling: Option<PartSpec>,
}

impl ContactSpec {
    /// `normal+damping+tangential[+rolling]`, as reported to users.
    pub fn label(&self) -> String {
        let mut s = format!("{}+{}+{}", self.normal.name, self.damping.name, self.tangential.name);
        if let Some(r) = &self.rolling {
            s.push('+');
            s.push_str(&r.name);
        }
        s
    }
}

/// Forces and torques of one evaluated contact.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ContactOutput {
    /// Force on body i (j receives the opposite).
    pub force_i: Vec3,
    pub torque_i: Vec3,
    pub torque_j: Vec3,
    /// Net normal force, positive repulsive.
    pub normal_force: f64,
    pub contact_radius: f64,
}

/// Parts composed in the fixed order normal, damping, tangential, rolling.
#[derive(Clone)]
pub struct ContactModel {
    spec: ContactSpec,
    normal: Arc<dyn NormalModel>,
    damping: Arc<dyn DampingModel>,
    tangential: Arc<dyn TangentialModel>,
    rolling: Option<Arc<dyn RollingModel>>,
    /// (offset, kind) of every history slot group, across parts.
    layout: Vec<(usize, HistoryKind)>,
    tangential_offset: usize,
    rolling_offset: usize,
    history_len: usize,
}

impl std::fmt::Debug for ContactModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ContactModel").field("spec", &self.spec.label()).field("history_len", &self.history_len).finish()
    }
}

impl ContactModel {
    /// Composes the parts; checks their compatibility once.
    pub fn new(
        spec: ContactSpec,
        normal: Arc<dyn NormalModel>,
        damping: Arc<dyn DampingModel>,
        tangential: Arc<dyn TangentialModel>,
        rolling: Option<Arc<dyn RollingModel>>,
    ) -> Result<Self> {
        damping.check_compatible(normal.as_ref())?;
        let mut layout = Vec::new();
        let mut offset = 0;
        let mut push = |kinds: &[HistoryKind], layout: &mut Vec<(usize, HistoryKind)>| {
            let start = offset;
            for k in kinds {
                layout.push((offset, *k));
                offset += k.len();
            }
            start
        };
        push(normal.history_layout(), &mut layout);
        let tangential_offset = push(tangential.history_layout(), &mut layout);
        let rolling_offset = match &rolling {
            Some(r) => push(r.history_layout(), &mut layout),
            None => offset,
        };
        Ok(ContactModel { spec, normal, damping, tangential, rolling, layout, tangential_offset, rolling_offset, history_len: offset })
    }

    pub fn spec(&self) -> &ContactSpec {
        &self.spec
    }
    pub fn history_len(&self) -> usize {
        self.history_len
    }
    pub fn normal(&self) -> &dyn NormalModel {
        self.normal.as_ref()
    }
    pub fn max_gap(&self, pair: &PairProperties, r_star: f64) -> f64 {
        self.normal.max_gap(pair, r_star).max(0.0)
    }

    /// Projects every tangent-vector history slot into the plane normal to `n`, keeping its
    /// magnitude (the contact has rotated since the last step).
    #[inline]
    fn rotate_history(&self, n: &Vec3, history: &mut [f64]) {
        for &(off, kind) in &self.layout {
            if kind == HistoryKind::TangentVector {
                let v = Vec3::new(history[off], history[off + 1], history[off + 2]);
                let mag2 = v.norm_squared();
                if mag2 == 0.0 {
                    continue;
                }
                let p = v - n * n.dot(&v);
                let pm2 = p.norm_squared();
                let w = if pm2 > 0.0 { p * (mag2 / pm2).sqrt() } else { Vec3::zeros() };
                history[off] = w.x;
                history[off + 1] = w.y;
                history[off + 2] = w.z;
            }
        }
    }

    /// Transforms the history for the same contact seen with i and j exchanged.
    pub fn flip_history(&self, history: &mut [f64]) {
        for &(off, kind) in &self.layout {
            if kind == HistoryKind::TangentVector {
                for h in &mut history[off..off + 3] {
                    *h = -*h;
                }
            }
        }
    }

    /// Evaluates the contact. Returns `None` (and zeroes the history) when not in contact.
    #[inline]
    pub fn evaluate(&self, kin: &ContactKinematics, pair: &PairProperties, history: &mut [f64]) -> Option<ContactOutput> {
        debug_assert!(history.len() >= self.history_len);
        self.rotate_history(&kin.normal, history);
        let (h_normal, rest) = history.split_at_mut(self.tangential_offset);
        let Some(normal) = self.normal.compute(kin, pair, h_normal) else {
            history[..self.history_len].iter_mut().for_each(|h| *h = 0.0);
            return None;
        };
        let normal_force = normal.force + self.damping.normal_force(kin, pair, &normal);
        let limit_normal_force = (normal_force + 2.0 * normal.pull_off).abs();
        let (h_tan, h_roll) = rest.split_at_mut(self.rolling_offset - self.tangential_offset);
        let input = TangentialInput {
            kin,
            pair,
            normal: &normal,
            normal_force,
            coulomb_limit: pair.sliding_friction * limit_normal_force,
            damping: self.damping.as_ref(),
        };
        let f_t = self.tangential.compute(&input, h_tan);
        let n_cross_ft = kin.normal.cross(&f_t);
        let mut out = ContactOutput {
            force_i: kin.normal * normal_force + f_t,
            torque_i: -kin.lever_i * n_cross_ft,
            torque_j: -kin.lever_j * n_cross_ft,
            normal_force,
            contact_radius: normal.contact_radius,
        };
        if let Some(rolling) = &self.rolling {
            let input = RollingInput { kin, pair, normal: &normal, normal_force, limit_normal_force };
            let (ti, tj) = rolling.compute(&input, h_roll);
            out.torque_i += ti;
            out.torque_j += tj;
        }
        Some(out)
    }

    /// Elastic energy stored in the contact (normal plus tangential spring).
    pub fn elastic_energy(&self, kin: &ContactKinematics, pair: &PairProperties, history: &[f64]) -> f64 {
        let (h_normal, rest) = history.split_at(self.tangential_offset);
        let mut h_copy = h_normal.to_vec();
        let Some(normal) = self.normal.compute(kin, pair, &mut h_copy) else { return 0.0 };
        let normal_force = normal.force + self.damping.normal_force(kin, pair, &normal);
        let input = TangentialInput {
            kin,
            pair,
            normal: &normal,
            normal_force,
            coulomb_limit: pair.sliding_friction * (normal_force + 2.0 * normal.pull_off).abs(),
            damping: self.damping.as_ref(),
        };
        self.normal.elastic_energy(kin, pair, h_normal) + self.tangential.elastic_energy(&input, &rest[..self.rolling_offset - self.tangential_offset])
    }
}
