//! Spheres in structure-of-arrays storage.

use crate::math::Vec3;
use serde::{Deserialize, Serialize};

/// No clump: the sphere is a free body.
pub const NO_CLUMP: u32 = u32::MAX;

/// Per-sphere state, one vector per field. A particle's index is stable unless particles are
/// removed or sorted ([`crate::simulation::Simulation::sort_particles_spatially`], and the
/// periodic sort of [`crate::simulation::Settings::sort_every`]); its `id` is stable for the
/// run whatever happens.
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
    /// Each particle's identity: given in the order particles are added, kept when they are
    /// sorted or others removed (LAMMPS's atom ID; outputs write it).
    pub id: Vec<u64>,
    /// The id the next particle added gets.
    pub next_id: u64,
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
        self.id.push(self.next_id);
        self.next_id += 1;
        self.len() - 1
    }

    /// Ids in index order, `0..n` (a state from before the ids, whose indices were identities).
    pub(crate) fn number_in_order(&mut self) {
        self.id = (0..self.len() as u64).collect();
        self.next_id = self.len() as u64;
    }

    /// Ids for particles added to the vectors without [`Particles::push`], from `next_id` on.
    pub(crate) fn give_ids_to_new(&mut self) {
        while self.id.len() < self.len() {
            self.id.push(self.next_id);
            self.next_id += 1;
        }
        self.id.truncate(self.len());
    }

    /// The index of each id, for a caller that follows particles by id across sorts.
    pub fn index_by_id(&self) -> std::collections::HashMap<u64, usize> {
        self.id.iter().enumerate().map(|(i, &id)| (id, i)).collect()
    }

    /// Keeps only the particles for which `keep` is true (indices are renumbered, ids kept; only valid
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
        filter(&mut self.id, keep);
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
        gather(&mut self.id, order);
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

#[cfg(test)]
mod tests {
    use super::*;

    fn sphere(x: f64) -> SphereSpec {
        SphereSpec { position: Vec3::new(x, 0.0, 0.0), velocity: Vec3::zeros(), radius: 1e-3, material: 0, density: 1000.0, rotation_locked: false }
    }

    /// Ids are given in the order particles are added and follow them through a reordering
    /// and a removal; a particle added after a removal gets a new id, not a freed one.
    #[test]
    fn ids_follow_the_particles_through_sorts_and_removals() {
        let mut p = Particles::default();
        for k in 0..5 {
            p.push(sphere(k as f64));
        }
        assert_eq!(p.id, [0, 1, 2, 3, 4]);
        p.permute(&[4, 2, 0, 1, 3]);
        assert_eq!(p.id, [4, 2, 0, 1, 3]);
        assert!(p.id.iter().zip(&p.position).all(|(id, x)| x.x == *id as f64), "each id with its particle");
        p.retain(&[true, false, true, true, false]);
        assert_eq!(p.id, [4, 0, 1]);
        assert_eq!(p.push(sphere(9.0)), 3);
        assert_eq!(p.id, [4, 0, 1, 5]);
        assert_eq!(p.index_by_id()[&5], 3);
        // Pushed to the vectors directly: ids from `next_id` on.
        p.position.push(Vec3::zeros());
        p.give_ids_to_new();
        assert_eq!(p.id, [4, 0, 1, 5, 6]);
    }
}
