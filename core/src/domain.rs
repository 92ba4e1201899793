//! The box domain, with a periodic flag per axis.

use crate::math::Vec3;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Domain {
    pub lo: Vec3,
    pub hi: Vec3,
    pub periodic: [bool; 3],
}

impl Domain {
    pub fn new(lo: Vec3, hi: Vec3, periodic: [bool; 3]) -> Self {
        Domain { lo, hi, periodic }
    }
    pub fn length(&self) -> Vec3 {
        self.hi - self.lo
    }
    pub fn volume(&self) -> f64 {
        let l = self.length();
        l.x * l.y * l.z
    }

    /// The minimum-image form of a separation vector (periodic axes only).
    #[inline]
    pub fn minimum_image(&self, mut d: Vec3) -> Vec3 {
        for a in 0..3 {
            if self.periodic[a] {
                let l = self.hi[a] - self.lo[a];
                if d[a] > 0.5 * l {
                    d[a] -= l * ((d[a] / l) + 0.5).floor();
                } else if d[a] < -0.5 * l {
                    d[a] += l * ((-d[a] / l) + 0.5).floor();
                }
            }
        }
        d
    }

    /// Maps a position back into the box along periodic axes.
    #[inline]
    pub fn wrap(&self, mut p: Vec3) -> Vec3 {
        for a in 0..3 {
            if self.periodic[a] {
                let l = self.hi[a] - self.lo[a];
                if p[a] < self.lo[a] || p[a] >= self.hi[a] {
                    p[a] -= l * ((p[a] - self.lo[a]) / l).floor();
                    if p[a] >= self.hi[a] {
                        p[a] -= l;
                    }
                }
            }
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn minimum_image_and_wrap() {
        let d = Domain::new(Vec3::zeros(), Vec3::new(1.0, 1.0, 1.0), [true, false, true]);
        let m = d.minimum_image(Vec3::new(0.9, 0.9, -0.8));
        assert!((m - Vec3::new(-0.1, 0.9, 0.2)).norm() < 1e-12);
        let w = d.wrap(Vec3::new(1.25, 1.5, -0.25));
        assert!((w - Vec3::new(0.25, 1.5, 0.75)).norm() < 1e-12);
    }
}
