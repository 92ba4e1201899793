//! Bulk observables: coordination number, Love-Weber stress, solid fraction in a slab, bed
//! height.

use crate::math::{Mat3, Vec3};
use crate::simulation::Simulation;

impl Simulation {
    /// Mean number of active contacts per particle (pairs counted at both ends, walls once).
    pub fn coordination_number(&self) -> f64 {
        let (_, per) = self.contact_counts();
        if per.is_empty() {
            0.0
        } else {
            per.iter().map(|&c| c as f64).sum::<f64>() / per.len() as f64
        }
    }

    /// Love-Weber bulk stress of the pair contacts, `sigma = (1/V) sum f (x) l` with `l` the
    /// branch vector from j to i and `f` the force on i; compression positive. `volume` is the
    /// averaging volume (the domain's if `None`).
    pub fn contact_stress(&self, volume: Option<f64>) -> Mat3 {
        let v = volume.unwrap_or_else(|| self.state.domain.volume());
        let mut s = Mat3::zeros();
        for (_, _, l, o) in self.pair_contacts() {
            s += o.force_i * l.transpose();
        }
        s / v
    }

    /// Solid fraction in the slab `z0 <= z < z1` along `axis` over the domain's cross-section:
    /// the exact volume of every sphere inside the slab (spherical caps) over the slab volume.
    pub fn solid_fraction_slab(&self, axis: usize, z0: f64, z1: f64) -> f64 {
        let p = self.particles();
        let d = &self.state.domain;
        let l = d.length();
        let area = (0..3).filter(|&a| a != axis).map(|a| l[a]).product::<f64>();
        let mut vol = 0.0;
        for i in 0..p.len() {
            vol += sphere_volume_between(p.radius[i], p.position[i][axis], z0, z1);
        }
        vol / (area * (z1 - z0))
    }

    /// Height (along `axis`) below which `fraction` of the particle volume lies.
    pub fn bed_height(&self, axis: usize, fraction: f64) -> f64 {
        let p = self.particles();
        let mut v: Vec<(f64, f64)> = (0..p.len()).map(|i| (p.position[i][axis], p.volume(i))).collect();
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        let total: f64 = v.iter().map(|x| x.1).sum();
        let mut acc = 0.0;
        for (z, vol) in &v {
            acc += vol;
            if acc >= fraction * total {
                return *z;
            }
        }
        v.last().map(|x| x.0).unwrap_or(0.0)
    }

    /// Top of the bed: the highest sphere surface along `axis`.
    pub fn bed_top(&self, axis: usize) -> f64 {
        let p = self.particles();
        (0..p.len()).map(|i| p.position[i][axis] + p.radius[i]).fold(f64::NEG_INFINITY, f64::max)
    }

    /// Total momentum of the free particles.
    pub fn momentum(&self) -> Vec3 {
        let p = self.particles();
        (0..p.len()).map(|i| p.velocity[i] * p.mass[i]).sum()
    }
}

/// Volume of a sphere of radius `r` centred at `c` between the planes `z0` and `z1`.
pub fn sphere_volume_between(r: f64, c: f64, z0: f64, z1: f64) -> f64 {
    // Volume below height h of a sphere (h measured from the centre, clamped to [-r, r]).
    let below = |z: f64| {
        let h = (z - c).clamp(-r, r) + r; // cap height from the bottom
        std::f64::consts::PI * h * h * (3.0 * r - h) / 3.0
    };
    (below(z1) - below(z0)).max(0.0)
}

#[cfg(test)]
mod tests {
    #[test]
    fn cap_volumes() {
        let full = super::sphere_volume_between(1.0, 0.0, -2.0, 2.0);
        assert!((full - 4.0 / 3.0 * std::f64::consts::PI).abs() < 1e-12);
        let half = super::sphere_volume_between(1.0, 0.0, 0.0, 5.0);
        assert!((half - 2.0 / 3.0 * std::f64::consts::PI).abs() < 1e-12);
    }
}
