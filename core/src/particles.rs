//! Spheres in structure-of-arrays storage.

use crate::math::Vec3;
use serde::{Deserialize, Serialize};

/// No clump: the sphere is a free body.
pub const NO_CLUMP: u32 = u32::MAX;

/// Per-sphere state, one vector per field (index = particle id, stable for the run).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Particles {
    pub position: Vec<Vec3>,
    pub velocity: Vec<Vec3>,
    pub angular_velocity: Vec<Vec3>,
    pub force: Vec<Vec3>,
    pub torque: Vec<Vec3>,
    pub radius: Vec<f64>,
    pub mass: Vec<f64>,
    /// Moment of inertia about the centre (2/5 m r^2 for a solid sphere).
    pub inertia: Vec<f64>,
    pub material: Vec<u16>,
    /// Rotation locked (thesis section 4.1: frozen rotation stands in for shape).
    pub rotation_locked: Vec<bool>,
    /// Translation locked (a fixed particle).
    pub fixed: Vec<bool>,
    /// The rigid clump the sphere belongs to, or [`NO_CLUMP`].
    pub clump: Vec<u32>,
}

/// What is needed to add one sphere.
#[derive(Clone, Copy, Debug)]
pub struct SphereSpec {
    pub position: Vec3,
    pub velocity: Vec3,
    pub radius: f64,
    pub material: u16,
    pub density: f64,
    pub rotation_locked: bool,
}

impl Particles {
    pub fn len(&self) -> usize {
        self.position.len()
    }
    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }

    /// Adds a solid sphere; returns its index.
    pub fn push(&mut self, s: SphereSpec) -> usize {
        let mass = s.density * 4.0 / 3.0 * std::f64::consts::PI * s.radius.powi(3);
        self.position.push(s.position);
        self.velocity.push(s.velocity);
        self.angular_velocity.push(Vec3::zeros());
        self.force.push(Vec3::zeros());
        self.torque.push(Vec3::zeros());
        self.radius.push(s.radius);
        self.mass.push(mass);
        self.inertia.push(0.4 * mass * s.radius * s.radius);
        self.material.push(s.material);
        self.rotation_locked.push(s.rotation_locked);
        self.fixed.push(false);
        self.clump.push(NO_CLUMP);
        self.len() - 1
    }

    /// Keeps only the particles for which `keep` is true (ids are renumbered; only valid
    /// before contacts exist, or followed by a neighbor rebuild that drops the history).
    pub fn retain(&mut self, keep: &[bool]) {
        fn filter<T: Clone>(v: &mut Vec<T>, keep: &[bool]) {
            let mut k = keep.iter();
            v.retain(|_| *k.next().unwrap());
        }
        filter(&mut self.position, keep);
        filter(&mut self.velocity, keep);
        filter(&mut self.angular_velocity, keep);
        filter(&mut self.force, keep);
        filter(&mut self.torque, keep);
        filter(&mut self.radius, keep);
        filter(&mut self.mass, keep);
        filter(&mut self.inertia, keep);
        filter(&mut self.material, keep);
        filter(&mut self.rotation_locked, keep);
        filter(&mut self.fixed, keep);
        filter(&mut self.clump, keep);
    }

    /// Reorders the particles: the one at index `order[k]` moves to `k` (`order` a permutation).
    pub fn permute(&mut self, order: &[usize]) {
        fn gather<T: Clone>(v: &mut Vec<T>, order: &[usize]) {
            *v = order.iter().map(|&i| v[i].clone()).collect();
        }
        assert_eq!(order.len(), self.len(), "a permutation of every particle");
        gather(&mut self.position, order);
        gather(&mut self.velocity, order);
        gather(&mut self.angular_velocity, order);
        gather(&mut self.force, order);
        gather(&mut self.torque, order);
        gather(&mut self.radius, order);
        gather(&mut self.mass, order);
        gather(&mut self.inertia, order);
        gather(&mut self.material, order);
        gather(&mut self.rotation_locked, order);
        gather(&mut self.fixed, order);
        gather(&mut self.clump, order);
    }

    pub fn max_radius(&self) -> f64 {
        self.radius.iter().cloned().fold(0.0, f64::max)
    }
    pub fn mean_radius(&self) -> f64 {
        if self.is_empty() {
            0.0
        } else {
            self.radius.iter().sum::<f64>() / self.len() as f64
        }
    }
    pub fn volume(&self, i: usize) -> f64 {
        4.0 / 3.0 * std::f64::consts::PI * self.radius[i].powi(3)
    }
}
