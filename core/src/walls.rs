//! Walls: finite planes, boxes (fins), the inner surface of a cylinder and a plate with a
//! circular orifice. Each primitive belongs to a wall body that moves as a whole: fixed, at a
//! prescribed velocity, or under a servo that holds a normal force or stress.
//!
//! Contact detection finds the closest point of the primitive to the sphere centre, so faces,
//! edges and corners of a box and the rim of an orifice are all contacts, with the normal from
//! the closest point to the centre. Walls are flat for the contact law (R_wall = infinity).
//! Along periodic axes a primitive is found through the minimum image, so a fin that leaves
//! one side of the box acts on the other.

use crate::math::Vec3;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// The geometry of one primitive, in a frame centred on its origin.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum WallShape {
    /// A rectangle through the origin with unit normal `normal` and in-plane unit axis `u`
    /// (`v = normal x u`); half extents may be infinite. Both faces are solid.
    Plane { normal: Vec3, u: Vec3, half_u: f64, half_v: f64 },
    /// An axis-aligned box (a fin) with the given half extents.
    Box { half: Vec3 },
    /// The inner surface of a cylinder about the unit `axis` through the origin, open ends.
    CylinderInner { axis: Vec3, radius: f64, half_length: f64 },
    /// A flat annulus with unit normal `normal`: a disk of radius `outer_radius` with a hole of
    /// radius `hole_radius` at the origin (its rim is a contact too).
    OrificePlate { normal: Vec3, hole_radius: f64, outer_radius: f64 },
}

/// The surface point closest to a sphere centre.
#[derive(Clone, Copy, Debug)]
pub struct SurfacePoint {
    /// Signed distance from the surface to the centre (negative inside a box).
    pub distance: f64,
    /// Unit normal from the wall to the centre.
    pub normal: Vec3,
}

impl WallShape {
    /// A plane of the given normal, infinite in both in-plane directions.
    pub fn infinite_plane(normal: Vec3) -> Self {
        let n = normal.normalize();
        WallShape::Plane { normal: n, u: any_perpendicular(&n), half_u: f64::INFINITY, half_v: f64::INFINITY }
    }

    /// Closest point to `r`, the centre relative to the origin.
    pub fn closest(&self, r: &Vec3) -> Option<SurfacePoint> {
        match self {
            WallShape::Plane { normal, u, half_u, half_v } => {
                let v = normal.cross(u);
                let su = r.dot(u).clamp(-half_u, *half_u);
                let sv = r.dot(&v).clamp(-half_v, *half_v);
                let d = r - u * su - v * sv;
                let dist = d.norm();
                let sn = r.dot(normal);
                let n = if dist > 1e-300 {
                    d / dist
                } else if sn >= 0.0 {
                    *normal
                } else {
                    -normal
                };
                Some(SurfacePoint { distance: dist, normal: n })
            }
            WallShape::Box { half } => {
                let q = Vec3::new(r.x.clamp(-half.x, half.x), r.y.clamp(-half.y, half.y), r.z.clamp(-half.z, half.z));
                let d = r - q;
                let dist = d.norm();
                if dist > 0.0 {
                    return Some(SurfacePoint { distance: dist, normal: d / dist });
                }
                // Centre inside: leave through the nearest face.
                let mut best = (f64::INFINITY, Vec3::zeros());
                for a in 0..3 {
                    let depth = half[a] - r[a].abs();
                    if depth < best.0 {
                        let mut n = Vec3::zeros();
                        n[a] = if r[a] >= 0.0 { 1.0 } else { -1.0 };
                        best = (depth, n);
                    }
                }
                Some(SurfacePoint { distance: -best.0, normal: best.1 })
            }
            WallShape::CylinderInner { axis, radius, half_length } => {
                let h = r.dot(axis);
                if h.abs() > *half_length {
                    return None;
                }
                let radial = r - axis * h;
                let rho = radial.norm();
                let n = if rho > 1e-300 { -radial / rho } else { -any_perpendicular(axis) };
                Some(SurfacePoint { distance: radius - rho, normal: n })
            }
            WallShape::OrificePlate { normal, hole_radius, outer_radius } => {
                let sn = r.dot(normal);
                let inplane = r - normal * sn;
                let rho = inplane.norm();
                let dir = if rho > 1e-300 { inplane / rho } else { any_perpendicular(normal) };
                let q = dir * rho.clamp(*hole_radius, *outer_radius);
                let d = r - q;
                let dist = d.norm();
                let n = if dist > 1e-300 {
                    d / dist
                } else if sn >= 0.0 {
                    *normal
                } else {
                    -normal
                };
                Some(SurfacePoint { distance: dist, normal: n })
            }
        }
    }

    /// A bound on the distance from the origin to any point of the primitive (for culling).
    pub fn bounding_radius(&self) -> f64 {
        match self {
            WallShape::Plane { half_u, half_v, .. } => (half_u * half_u + half_v * half_v).sqrt(),
            WallShape::Box { half } => half.norm(),
            WallShape::CylinderInner { radius, half_length, .. } => (radius * radius + half_length * half_length).sqrt(),
            WallShape::OrificePlate { outer_radius, .. } => *outer_radius,
        }
    }
}

/// A unit vector perpendicular to `n`.
pub fn any_perpendicular(n: &Vec3) -> Vec3 {
    let a = if n.x.abs() < 0.9 { Vec3::x() } else { Vec3::y() };
    n.cross(&a).normalize()
}

/// One primitive of a wall body.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WallPrimitive {
    pub shape: WallShape,
    /// Origin at the start of the run; the current origin adds the body's displacement.
    pub origin: Vec3,
    pub material: u16,
    pub body: usize,
}

/// A servo holding a normal force on a wall body (LIGGGHTS's servo walls work alike).
///
/// The body moves along `direction` (the direction that compresses the particles) with
/// `v = clamp(kp e + ki integral(e) dt, -max_speed, max_speed)`, where
/// `e = (F_target - F_measured) / F_target` is the relative force error and `F_measured` the
/// compressive force the particles exert (against `direction`). The integral term is frozen
/// while the speed is clamped (no wind-up). While nothing touches the wall (`F_measured <= 0`)
/// it approaches at `max_speed`. The held value is reported as the mean over the last `window`
/// samples. For stability keep the loop gain `kp dt K / F_target` well below 1, with `K` the
/// stiffness of the particle bed against the wall.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Servo {
    pub direction: Vec3,
    pub target_force: f64,
    /// Proportional gain (m/s per unit relative error).
    pub kp: f64,
    /// Integral gain (m/s per unit relative error and second).
    pub ki: f64,
    pub max_speed: f64,
    pub window: usize,
    integral: f64,
    samples: VecDeque<f64>,
    sum: f64,
}

impl Servo {
    pub fn new(direction: Vec3, target_force: f64, kp: f64, ki: f64, max_speed: f64, window: usize) -> Self {
        Servo { direction: direction.normalize(), target_force, kp, ki, max_speed, window: window.max(1), integral: 0.0, samples: VecDeque::new(), sum: 0.0 }
    }

    /// Changes the target (keeps the integral state).
    pub fn set_target(&mut self, target_force: f64) {
        self.target_force = target_force;
        self.samples.clear();
        self.sum = 0.0;
    }

    /// The compressive force the particles exert on the body.
    pub fn measured(&self, wall_force: &Vec3) -> f64 {
        -wall_force.dot(&self.direction)
    }

    /// New velocity from the latest wall force.
    pub fn update(&mut self, wall_force: &Vec3, dt: f64) -> Vec3 {
        let measured = self.measured(wall_force);
        if self.samples.len() == self.window {
            self.sum -= self.samples.pop_front().unwrap();
        }
        self.samples.push_back(measured);
        self.sum += measured;
        let e = (self.target_force - measured) / self.target_force.abs().max(1e-300);
        if measured <= 0.0 && e > 0.0 {
            // Free approach: nothing touches the wall yet.
            return self.direction * self.max_speed;
        }
        let trial = self.kp * e + self.ki * (self.integral + e * dt);
        let speed = trial.clamp(-self.max_speed, self.max_speed);
        if speed == trial {
            self.integral += e * dt;
        }
        self.direction * speed
    }

    /// The mean measured force over the window.
    pub fn window_mean(&self) -> f64 {
        if self.samples.is_empty() {
            0.0
        } else {
            self.sum / self.samples.len() as f64
        }
    }
}

/// How a wall body moves.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum WallMotion {
    Fixed,
    Velocity(Vec3),
    Servo(Servo),
}

/// A rigid wall body: one or more primitives moving together.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WallBody {
    pub name: String,
    pub motion: WallMotion,
    /// Current velocity.
    pub velocity: Vec3,
    /// Displacement since the start of the run.
    pub displacement: Vec3,
    /// Force and torque (about the displaced first primitive's origin) the particles exert
    /// on the body at the last step.
    pub force: Vec3,
    pub torque: Vec3,
    /// Whether the body takes part in contacts (a removed stopper is disabled).
    pub enabled: bool,
}

impl WallBody {
    pub fn new(name: &str, motion: WallMotion) -> Self {
        let velocity = match &motion {
            WallMotion::Velocity(v) => *v,
            _ => Vec3::zeros(),
        };
        WallBody { name: name.into(), motion, velocity, displacement: Vec3::zeros(), force: Vec3::zeros(), torque: Vec3::zeros(), enabled: true }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_edges_and_corners() {
        let b = WallShape::Box { half: Vec3::new(1.0, 1.0, 1.0) };
        let p = b.closest(&Vec3::new(2.0, 2.0, 0.0)).unwrap();
        assert!((p.distance - 2f64.sqrt()).abs() < 1e-12);
        assert!((p.normal - Vec3::new(1.0, 1.0, 0.0).normalize()).norm() < 1e-12);
        let p = b.closest(&Vec3::new(0.0, 0.0, 0.9)).unwrap();
        assert!((p.distance + 0.1).abs() < 1e-12 && p.normal == Vec3::z());
    }

    #[test]
    fn orifice_rim() {
        let o = WallShape::OrificePlate { normal: Vec3::z(), hole_radius: 1.0, outer_radius: 5.0 };
        // Centre above the hole, off axis: closest point on the rim.
        let p = o.closest(&Vec3::new(0.5, 0.0, 0.5)).unwrap();
        assert!((p.distance - (0.25f64 + 0.25).sqrt()).abs() < 1e-12);
        assert!((p.normal - Vec3::new(-1.0, 0.0, 1.0).normalize()).norm() < 1e-12);
        let p = o.closest(&Vec3::new(2.0, 0.0, 0.3)).unwrap();
        assert!((p.distance - 0.3).abs() < 1e-12 && (p.normal - Vec3::z()).norm() < 1e-12);
    }
}
