//! Rigid clumps of overlapping spheres (glued spheres, thesis section 6: capsules of aspect ratio
//! A_r = 2 from five spheres, Fig. 6.13).
//!
//! A clump is one rigid body: its member spheres are ordinary particles (they take contacts
//! with other particles and walls as usual, never with each other: the neighbor search skips
//! pairs of one clump) whose motion the body dictates. Mass, centre of mass and inertia tensor
//! are those of the **union** of the spheres (overlaps counted once), computed exactly for a row
//! of spheres by integrating the axisymmetric profile piecewise ([`union_properties`]).
//!
//! Integration (velocity Verlet, like the spheres): the half kicks update the centre-of-mass
//! velocity and the angular momentum `L` (world frame) from the summed forces and torques; the
//! drift moves the centre and rotates the body by the exact free-rotor flow split about the
//! principal axes (NO_SQUISH, Miller et al. 2002: `R1(dt/2) R2(dt/2) R3(dt) R2(dt/2) R1(dt/2)`),
//! which keeps `L` exactly in flight and is symplectic. The orientation is a unit quaternion
//! (body to world; the body frame is the principal frame, a row along body z).
//!
//! Forces and torques are summed on a body over its members in member order (deterministic).
//! Gravity acts once, at the centre of mass, on the body's mass: the engine adds `m_i g` to each
//! member, which the sum removes. A member's `mass` is its share of the body's mass (by sphere
//! volume; the shares sum to the body's mass), which is what the contact laws see as its mass.

use crate::domain::Domain;
use crate::error::{CoreError, Result};
use crate::math::{Mat3, Quat, Vec3};
use crate::particles::{Particles, SphereSpec, NO_CLUMP};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// A sphere of a clump's shape.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClumpSphere {
    pub centre: Vec3,
    pub radius: f64,
}

/// Volume, centroid and inertia (per unit density) of a union of spheres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnionProperties {
    pub volume: f64,
    pub centroid: Vec3,
    /// Inertia tensor about the centroid per unit density (multiply by the density), in the
    /// frame of the input spheres.
    pub inertia: Mat3,
    /// The unit axis of the row.
    pub axis: Vec3,
    /// Principal moments per unit density: about an axis perpendicular to the row, and about
    /// the row.
    pub inertia_perpendicular: f64,
    pub inertia_axial: f64,
}

/// The unit axis through the centres, or an error when they are not in a row.
fn row_axis(spheres: &[ClumpSphere]) -> Result<Vec3> {
    let r_max = spheres.iter().map(|s| s.radius).fold(0.0, f64::max);
    let c0 = spheres[0].centre;
    let far = spheres.iter().map(|s| s.centre - c0).max_by(|a, b| a.norm().total_cmp(&b.norm())).unwrap();
    if far.norm() <= 1e-12 * r_max {
        // One sphere, or concentric ones: any axis.
        return Ok(Vec3::z());
    }
    let axis = far.normalize();
    for s in spheres {
        let d = s.centre - c0;
        if (d - axis * axis.dot(&d)).norm() > 1e-9 * r_max {
            return Err(CoreError::config(
                "clump: the sphere centres are not in a row; the exact union (mass, centre, inertia) is implemented for spheres in a row (capsules, Fig. 6.13)",
            ));
        }
    }
    Ok(axis)
}

/// Gauss-Legendre, 3 points: exact for the polynomials of degree <= 5 integrated here.
const GAUSS: [(f64, f64); 3] = [(-0.774_596_669_241_483_4, 5.0 / 9.0), (0.0, 8.0 / 9.0), (0.774_596_669_241_483_4, 5.0 / 9.0)];

/// Exact volume, centroid and inertia of the union of spheres in a row.
///
/// The cross-section of the union at the axial coordinate `z` is the disc of radius
/// `rho(z) = max_k sqrt(r_k^2 - (z - z_k)^2)` (concentric discs of the spheres cut there). Between
/// consecutive breakpoints (sphere ends and the planes where two profiles cross) one sphere gives
/// the maximum, so `rho^2` is one quadratic and `V = pi int rho^2`, `I_axial = (pi/2) int rho^4`,
/// `I_perp = int (pi/4 rho^4 + pi rho^2 (z - z_c)^2)` are integrated exactly by 3-point Gauss.
pub fn union_properties(spheres: &[ClumpSphere]) -> Result<UnionProperties> {
    if spheres.is_empty() {
        return Err(CoreError::config("clump: a clump needs at least one sphere"));
    }
    if let Some(s) = spheres.iter().find(|s| !(s.radius > 0.0 && s.radius.is_finite()) || !s.centre.iter().all(|x| x.is_finite())) {
        return Err(CoreError::config(format!("clump: sphere at {:?} with radius {} (radii must be positive, centres finite)", s.centre, s.radius)));
    }
    let axis = row_axis(spheres)?;
    let c0 = spheres[0].centre;
    let zs: Vec<(f64, f64)> = spheres.iter().map(|s| (axis.dot(&(s.centre - c0)), s.radius)).collect();
    let mut breaks: Vec<f64> = Vec::new();
    for (i, &(zi, ri)) in zs.iter().enumerate() {
        breaks.push(zi - ri);
        breaks.push(zi + ri);
        for &(zj, rj) in &zs[i + 1..] {
            if zi != zj {
                breaks.push((rj * rj - ri * ri + zi * zi - zj * zj) / (2.0 * (zi - zj)));
            }
        }
    }
    let lo = zs.iter().map(|&(z, r)| z - r).fold(f64::INFINITY, f64::min);
    let hi = zs.iter().map(|&(z, r)| z + r).fold(f64::NEG_INFINITY, f64::max);
    breaks.retain(|b| *b >= lo && *b <= hi);
    breaks.sort_by(f64::total_cmp);
    breaks.dedup();
    // Which sphere shapes each interval.
    let owner = |m: f64| -> Option<(f64, f64)> {
        zs.iter()
            .filter(|&&(z, r)| (m - z).abs() < r)
            .map(|&(z, r)| (z, r))
            .max_by(|a, b| (a.1 * a.1 - (m - a.0).powi(2)).total_cmp(&(b.1 * b.1 - (m - b.0).powi(2))))
    };
    let integrate = |f: &dyn Fn(f64, f64) -> f64| -> f64 {
        let mut total = 0.0;
        for w in breaks.windows(2) {
            let (a, b) = (w[0], w[1]);
            if b <= a {
                continue;
            }
            let Some((zk, rk)) = owner(0.5 * (a + b)) else { continue };
            let (mid, half) = (0.5 * (a + b), 0.5 * (b - a));
            for (x, wt) in GAUSS {
                let z = mid + half * x;
                let rho2 = (rk * rk - (z - zk) * (z - zk)).max(0.0);
                total += wt * half * f(z, rho2);
            }
        }
        total
    };
    let i0 = integrate(&|_, r2| r2);
    let zc = integrate(&|z, r2| r2 * z) / i0;
    let volume = PI * i0;
    let axial = 0.5 * PI * integrate(&|_, r2| r2 * r2);
    let perpendicular = integrate(&|z, r2| 0.25 * PI * r2 * r2 + PI * r2 * (z - zc) * (z - zc));
    let centroid = c0 + axis * zc;
    let aat = axis * axis.transpose();
    let inertia = aat * axial + (Mat3::identity() - aat) * perpendicular;
    Ok(UnionProperties { volume, centroid, inertia, axis, inertia_perpendicular: perpendicular, inertia_axial: axial })
}

/// A clump's shape in its body frame: centre of mass at the origin, principal axes along x, y,
/// z, a row of spheres along z.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClumpShape {
    pub spheres: Vec<ClumpSphere>,
    /// Volume of the union (m^3).
    pub volume: f64,
    /// Principal moments of inertia per unit density (m^5), about body x, y, z.
    pub inertia_per_density: Vec3,
}

impl ClumpShape {
    /// The shape of the union of `spheres` (in a row), moved to its centre of mass with the row
    /// along body z.
    pub fn from_spheres(spheres: &[ClumpSphere]) -> Result<Self> {
        let u = union_properties(spheres)?;
        let to_body = Quat::rotation_between(&u.axis, &Vec3::z()).unwrap_or_else(|| Quat::from_axis_angle(&Vec3::x_axis(), PI));
        let body: Vec<ClumpSphere> = spheres.iter().map(|s| ClumpSphere { centre: to_body * (s.centre - u.centroid), radius: s.radius }).collect();
        // Exactly on the axis (rounding of the rotation aside).
        let body = body.into_iter().map(|s| ClumpSphere { centre: Vec3::new(0.0, 0.0, s.centre.z), radius: s.radius }).collect();
        Ok(ClumpShape { spheres: body, volume: u.volume, inertia_per_density: Vec3::new(u.inertia_perpendicular, u.inertia_perpendicular, u.inertia_axial) })
    }

    /// A capsule of aspect ratio `aspect_ratio` = length / diameter from `n` equal spheres of
    /// diameter `diameter` in a row, centres spaced `(A_r - 1) d / (n - 1)` (A_r = 2 from five
    /// spheres: spacing d/4, Fig. 6.13). `n = 1` needs `A_r = 1`.
    pub fn capsule(n: usize, aspect_ratio: f64, diameter: f64) -> Result<Self> {
        if n == 0 || !(diameter > 0.0) || !(aspect_ratio >= 1.0) || !aspect_ratio.is_finite() {
            return Err(CoreError::config(format!(
                "capsule: need n >= 1 spheres, a diameter > 0 and an aspect ratio >= 1 (got n = {n}, d = {diameter}, A_r = {aspect_ratio})"
            )));
        }
        if n == 1 && aspect_ratio != 1.0 {
            return Err(CoreError::config("capsule: one sphere has aspect ratio 1; use n >= 2 spheres for A_r > 1"));
        }
        let spacing = if n == 1 { 0.0 } else { (aspect_ratio - 1.0) * diameter / (n - 1) as f64 };
        if spacing > diameter {
            return Err(CoreError::config(format!(
                "capsule: {n} spheres cannot make A_r = {aspect_ratio} without gaps (spacing {spacing} exceeds the diameter); use at least {} spheres",
                ((aspect_ratio - 1.0).ceil() as usize + 1)
            )));
        }
        let r = 0.5 * diameter;
        let spheres: Vec<ClumpSphere> = (0..n).map(|k| ClumpSphere { centre: Vec3::new(0.0, 0.0, k as f64 * spacing), radius: r }).collect();
        Self::from_spheres(&spheres)
    }

    /// Length along the row (end to end).
    pub fn length(&self) -> f64 {
        let lo = self.spheres.iter().map(|s| s.centre.z - s.radius).fold(f64::INFINITY, f64::min);
        let hi = self.spheres.iter().map(|s| s.centre.z + s.radius).fold(f64::NEG_INFINITY, f64::max);
        hi - lo
    }
}

/// How to place one clump.
#[derive(Clone, Debug)]
pub struct ClumpSpec {
    pub shape: ClumpShape,
    /// Centre of mass (world).
    pub position: Vec3,
    /// Body to world (the body's z axis is the row).
    pub orientation: Quat,
    pub velocity: Vec3,
    /// Angular velocity (world).
    pub angular_velocity: Vec3,
    pub material: u16,
    pub rotation_locked: bool,
}

/// One rigid clump.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClumpBody {
    /// Particle ids of the member spheres.
    pub members: Vec<u32>,
    /// Member centres in the body frame.
    pub offsets: Vec<Vec3>,
    pub mass: f64,
    /// Principal moments of inertia (kg m^2), about body x, y, z.
    pub inertia: Vec3,
    /// Centre of mass and its velocity.
    pub position: Vec3,
    pub velocity: Vec3,
    /// Body to world.
    pub orientation: Quat,
    /// Angular momentum about the centre of mass (world frame).
    pub angular_momentum: Vec3,
    /// Force and torque (about the centre of mass) of the last force evaluation.
    pub force: Vec3,
    pub torque: Vec3,
    pub rotation_locked: bool,
    /// The member offsets in the world frame at the current orientation (a cache).
    #[serde(skip)]
    pub(crate) arms: WorldArms,
}

/// `orientation * offset` for each member, kept until the orientation changes: a locked body
/// computes its arms once, a rotating one once per step, where every kick, drift and force
/// gathering would otherwise rotate every offset again. The same expression, so the same bits.
/// Not part of the state: two bodies compare equal whatever their caches hold.
#[derive(Clone, Debug, Default)]
pub(crate) struct WorldArms {
    orientation: Option<Quat>,
    arms: Vec<Vec3>,
}

impl PartialEq for WorldArms {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl ClumpBody {
    /// Brings the cached world-frame arms up to the current orientation.
    #[inline]
    fn refresh_arms(&mut self) {
        if self.arms.orientation != Some(self.orientation) || self.arms.arms.len() != self.offsets.len() {
            let q = self.orientation;
            self.arms.arms.clear();
            self.arms.arms.extend(self.offsets.iter().map(|off| q * off));
            self.arms.orientation = Some(q);
        }
    }

    /// Inertia tensor about the centre of mass in the world frame, `R I R^T`.
    pub fn inertia_world(&self) -> Mat3 {
        let r = self.orientation.to_rotation_matrix();
        r.matrix() * Mat3::from_diagonal(&self.inertia) * r.matrix().transpose()
    }
    /// `omega = R I^-1 R^T L`.
    pub fn angular_velocity(&self) -> Vec3 {
        if self.rotation_locked {
            return Vec3::zeros();
        }
        let pi = self.orientation.inverse() * self.angular_momentum;
        self.orientation * pi.component_div(&self.inertia)
    }
    /// The row axis (body z) in the world frame.
    pub fn axis(&self) -> Vec3 {
        self.orientation * Vec3::z()
    }
    pub fn kinetic_energy(&self) -> f64 {
        0.5 * self.mass * self.velocity.norm_squared() + 0.5 * self.angular_momentum.dot(&self.angular_velocity())
    }
    /// Sets member positions, velocities and angular velocities from the body's motion.
    fn place_members(&mut self, p: &mut Particles, domain: &crate::domain::Domain) {
        let w = self.angular_velocity();
        self.refresh_arms();
        for (&m, arm) in self.members.iter().zip(&self.arms.arms) {
            let i = m as usize;
            p.position[i] = domain.wrap(self.position + arm);
            p.velocity[i] = self.velocity + w.cross(arm);
            p.angular_velocity[i] = w;
        }
    }
}

/// All clump bodies of a scene.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Clumps {
    pub bodies: Vec<ClumpBody>,
}

impl Clumps {
    pub fn is_empty(&self) -> bool {
        self.bodies.is_empty()
    }
    pub fn len(&self) -> usize {
        self.bodies.len()
    }
    /// Translational plus rotational kinetic energy of all bodies.
    pub fn kinetic_energy(&self) -> f64 {
        self.bodies.iter().map(|b| b.kinetic_energy()).sum()
    }
}

/// `q <- q * rot_k(phi)` and `pi <- rot_k(-phi) pi` for body axis `k`: the exact flow of the
/// kinetic energy about one principal axis (`L = q pi` unchanged).
#[inline]
fn rotate_about(q: &mut Quat, pi: &mut Vec3, inertia: &Vec3, k: usize, tau: f64) {
    let phi = tau * pi[k] / inertia[k];
    if phi == 0.0 {
        return;
    }
    let axis = match k {
        0 => Vec3::x_axis(),
        1 => Vec3::y_axis(),
        _ => Vec3::z_axis(),
    };
    let r = Quat::from_axis_angle(&axis, phi);
    *q *= r;
    *pi = r.inverse() * *pi;
}

/// Free-rotor drift over `dt` (NO_SQUISH splitting, symmetric).
fn rotate(body: &mut ClumpBody, dt: f64) {
    let mut q = body.orientation;
    let mut pi = q.inverse() * body.angular_momentum;
    let h = 0.5 * dt;
    rotate_about(&mut q, &mut pi, &body.inertia, 0, h);
    rotate_about(&mut q, &mut pi, &body.inertia, 1, h);
    rotate_about(&mut q, &mut pi, &body.inertia, 2, dt);
    rotate_about(&mut q, &mut pi, &body.inertia, 1, h);
    rotate_about(&mut q, &mut pi, &body.inertia, 0, h);
    body.orientation = Quat::new_normalize(q.into_inner());
}

/// Bodies per parallel task of the clump loops: a body's update is tens of nanoseconds, so
/// smaller tasks would cost more to hand out than to run.
const BODIES_PER_TASK: usize = 256;

/// Writes to the member entries of a particle array from a parallel loop over bodies: every
/// particle is a member of at most one body, so the bodies' writes never meet. The loops
/// check it as they go ([`member_of`]): a member's `Particles::clump` names its body, and it
/// can name only one.
struct MemberWrites<T> {
    ptr: *mut T,
    len: usize,
}

// SAFETY: each index is written by one body alone (checked by `member_of` before each write:
// the particle's clump id is the writing body's), and nothing reads the array while the loop
// runs.
unsafe impl<T: Send> Send for MemberWrites<T> {}
unsafe impl<T: Send> Sync for MemberWrites<T> {}

/// Member `m` of body `k`, checked to belong to it (the writes' safety rests on it).
#[inline]
fn member_of(clump: &[u32], k: usize, m: u32) -> usize {
    let i = m as usize;
    assert!(clump.get(i) == Some(&(k as u32)), "particle {i} is listed in clump {k} but its clump id is {:?}", clump.get(i));
    i
}

impl<T> MemberWrites<T> {
    fn new(v: &mut [T]) -> Self {
        MemberWrites { ptr: v.as_mut_ptr(), len: v.len() }
    }
    #[inline]
    fn set(&self, i: usize, value: T) {
        assert!(i < self.len, "clump member {i} beyond the {} particles", self.len);
        // SAFETY: in bounds, and no other body writes index i (see the type's doc).
        unsafe { *self.ptr.add(i) = value }
    }
}

/// Half kick of every body; member velocities follow where `members` (a drift that follows
/// sets them anyway). The bodies run in parallel, each updated from its own values alone, so
/// the bits do not depend on the thread count.
pub(crate) fn half_kick(clumps: &mut Clumps, particles: &mut Particles, dt: f64, members: bool) {
    let h = 0.5 * dt;
    let kick = |b: &mut ClumpBody| {
        b.velocity += b.force * (h / b.mass);
        if !b.rotation_locked {
            b.angular_momentum += b.torque * h;
        }
    };
    if !members {
        clumps.bodies.par_iter_mut().with_min_len(BODIES_PER_TASK).for_each(kick);
        return;
    }
    let clump = &particles.clump;
    let velocity = MemberWrites::new(&mut particles.velocity);
    let angular = MemberWrites::new(&mut particles.angular_velocity);
    clumps.bodies.par_iter_mut().with_min_len(BODIES_PER_TASK).enumerate().for_each(|(k, b)| {
        kick(b);
        let w = b.angular_velocity();
        b.refresh_arms();
        for (&m, arm) in b.members.iter().zip(&b.arms.arms) {
            let i = member_of(clump, k, m);
            velocity.set(i, b.velocity + w.cross(arm));
            angular.set(i, w);
        }
    });
}

/// Drift of every body (translation and free rotation); members are placed on the body.
pub(crate) fn drift(clumps: &mut Clumps, particles: &mut Particles, domain: &Domain, dt: f64) {
    let clump = &particles.clump;
    let position = MemberWrites::new(&mut particles.position);
    let velocity = MemberWrites::new(&mut particles.velocity);
    let angular = MemberWrites::new(&mut particles.angular_velocity);
    clumps.bodies.par_iter_mut().with_min_len(BODIES_PER_TASK).enumerate().for_each(|(k, b)| {
        b.position = domain.wrap(b.position + b.velocity * dt);
        if !b.rotation_locked {
            rotate(b, dt);
        }
        let w = b.angular_velocity();
        b.refresh_arms();
        for (&m, arm) in b.members.iter().zip(&b.arms.arms) {
            let i = member_of(clump, k, m);
            position.set(i, domain.wrap(b.position + arm));
            velocity.set(i, b.velocity + w.cross(arm));
            angular.set(i, w);
        }
    });
}

/// Sums member forces and torques on each body, in member order; gravity once at the centre.
pub(crate) fn gather_forces(clumps: &mut Clumps, particles: &Particles, g: Vec3) {
    clumps.bodies.par_iter_mut().with_min_len(BODIES_PER_TASK).for_each(|b| {
        let mut f = g * b.mass;
        let mut t = Vec3::zeros();
        b.refresh_arms();
        for (&m, arm) in b.members.iter().zip(&b.arms.arms) {
            let i = m as usize;
            let contact = particles.force[i] - g * particles.mass[i];
            f += contact;
            t += particles.torque[i] + arm.cross(&contact);
        }
        b.force = f;
        b.torque = t;
    });
}

/// The removal mask with whole clumps: a clump goes when any of its members goes.
pub(crate) fn whole_clumps(clumps: &Clumps, keep: &[bool]) -> Vec<bool> {
    let mut keep = keep.to_vec();
    for b in &clumps.bodies {
        if b.members.iter().any(|&m| !keep[m as usize]) {
            for &m in &b.members {
                keep[m as usize] = false;
            }
        }
    }
    keep
}

/// Drops removed bodies and renumbers members and clump ids for `Particles::retain(keep)`
/// (`keep` from [`whole_clumps`]).
pub(crate) fn renumber(clumps: &mut Clumps, particles: &mut Particles, keep: &[bool]) {
    let mut new_id = vec![u32::MAX; keep.len()];
    let mut next = 0u32;
    for (i, k) in keep.iter().enumerate() {
        if *k {
            new_id[i] = next;
            next += 1;
        }
    }
    let old = std::mem::take(&mut clumps.bodies);
    let mut body_id = vec![NO_CLUMP; old.len()];
    for (k, mut b) in old.into_iter().enumerate() {
        if b.members.iter().all(|&m| keep[m as usize]) {
            body_id[k] = clumps.bodies.len() as u32;
            b.members.iter_mut().for_each(|m| *m = new_id[*m as usize]);
            clumps.bodies.push(b);
        }
    }
    for c in &mut particles.clump {
        if *c != NO_CLUMP {
            *c = body_id[*c as usize];
        }
    }
}

/// Adds a rigid clump of density `density` (its member spheres become particles of the clump);
/// returns the body's index in `clumps.bodies`.
pub(crate) fn add(clumps: &mut Clumps, particles: &mut Particles, domain: &Domain, spec: &ClumpSpec, density: f64) -> usize {
    let mass = density * spec.shape.volume;
    let sphere_volume = |r: f64| 4.0 / 3.0 * PI * r * r * r;
    let total: f64 = spec.shape.spheres.iter().map(|s| sphere_volume(s.radius)).sum();
    let id = clumps.bodies.len() as u32;
    let mut body = ClumpBody {
        members: Vec::new(),
        offsets: spec.shape.spheres.iter().map(|s| s.centre).collect(),
        mass,
        inertia: spec.shape.inertia_per_density * density,
        position: spec.position,
        velocity: spec.velocity,
        orientation: spec.orientation,
        angular_momentum: Vec3::zeros(),
        force: Vec3::zeros(),
        torque: Vec3::zeros(),
        rotation_locked: spec.rotation_locked,
        arms: WorldArms::default(),
    };
    if !spec.rotation_locked {
        body.angular_momentum = body.inertia_world() * spec.angular_velocity;
    }
    for s in &spec.shape.spheres {
        let p = &mut *particles;
        let i = p.push(SphereSpec {
            position: spec.position,
            velocity: spec.velocity,
            radius: s.radius,
            material: spec.material,
            density,
            rotation_locked: spec.rotation_locked,
        });
        let share = mass * sphere_volume(s.radius) / total;
        p.mass[i] = share;
        p.inertia[i] = 0.4 * share * s.radius * s.radius;
        p.clump[i] = id;
        body.members.push(i as u32);
    }
    body.place_members(particles, domain);
    clumps.bodies.push(body);
    id as usize
}
