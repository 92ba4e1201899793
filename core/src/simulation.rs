//! The simulation: state, velocity-Verlet integration with a fixed time step, force
//! evaluation through the composed contact models, blow-up detection.
//!
//! Each particle's force and torque are summed in one fixed order, its weight first, then its
//! pairs in the order of the pair list's schedule, then its walls, whatever the thread count:
//! runs with the same seed and config are bit-reproducible. The schedule
//! ([`crate::neighbor::PairSchedule`]) stores the list in groups of which those of one phase
//! touch disjoint particles, so several threads run the groups of a phase at once and each adds
//! its pairs' outputs to both particles as it goes (no per-pair buffer, no second pass). Within
//! a chunk of a group, each run of pairs that share a law goes to
//! [`ContactLaw::evaluate_pairs`] in one call (see [`crate::contact::batch`]).

use crate::contact::batch::{pair_kinematics, ForceSums, PairBatch, PairBody, PairPoint, PairResults, PeriodicImages};
use crate::contact::{ContactKinematics, ContactLaw, ContactOutput, ContactSpec};
use crate::domain::Domain;
use crate::error::{CoreError, Result};
use crate::material::{MaterialTable, PairProperties};
use crate::math::Vec3;
use crate::neighbor::{PairList, BLOCK_PHASES};
use crate::particles::Particles;
use crate::registry::Registry;
use crate::walls::{WallBody, WallMotion, WallPrimitive};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::Arc;

/// Integration and search settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Settings {
    /// Fixed time step (s).
    pub dt: f64,
    /// Verlet skin (m).
    pub skin: f64,
    pub gravity: Vec3,
    /// A contact whose overlap exceeds this fraction of the smaller radius stops the run.
    pub max_overlap_fraction: f64,
    /// Steps between blow-up checks.
    pub check_every: u64,
    /// Worker threads (0: rayon's default).
    pub threads: usize,
    /// Steps between spatial sorts of the particles (0: never), LAMMPS's `atom_modify sort`:
    /// at the first step, and then at the first neighbor rebuild this many steps after the last
    /// sort, where the rebuilt list runs in column slots (its column order puts a tenth more
    /// pairs in index blocks than storage order: a bed filled layer by layer over a box wider
    /// than an index block, or one whose particles have mixed), the particles are renumbered in
    /// that order ([`Simulation::sort_particles_spatially`]) and the list runs in storage order.
    /// A bed whose storage order serves as well is left as it is. Particles keep their
    /// [`Particles::id`]; their indices change. Off by default in the library, whose rigs and
    /// callers may hold indices; `demcal run` sorts every 1000 steps unless its config says
    /// otherwise.
    pub sort_every: u64,
}

impl Default for Settings {
    fn default() -> Self {
        Settings { dt: 1e-6, skin: 0.0, gravity: Vec3::new(0.0, 0.0, -9.81), max_overlap_fraction: 0.25, check_every: 100, threads: 1, sort_every: 0 }
    }
}

/// Particle-wall candidate contacts with their history, sorted by (particle, primitive).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct WallContactList {
    pub pairs: Vec<[u32; 2]>,
    pub stride: usize,
    pub history: Vec<f64>,
    /// Per-particle CSR into `pairs` (contacts of one particle are contiguous).
    pub offsets: Vec<u32>,
}

/// Everything a checkpoint stores.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct State {
    pub domain: Domain,
    pub particles: Particles,
    pub materials: MaterialTable,
    /// The contact model of every material pair, row-major `n x n` (symmetric).
    pub contact_specs: Vec<ContactSpec>,
    pub bodies: Vec<WallBody>,
    pub primitives: Vec<WallPrimitive>,
    pub settings: Settings,
    pub time: f64,
    pub step: u64,
    pub pairs: PairList,
    pub wall_contacts: WallContactList,
    /// Positions and wall displacements at the last neighbor build.
    pub reference_positions: Vec<Vec3>,
    pub reference_wall_displacements: Vec<Vec3>,
    pub rebuilds: u64,
    /// The output of every listed pair where outputs are recorded
    /// ([`Simulation::set_record_pair_outputs`]); `pair_active` says which are in contact. The
    /// others keep what they held, so read an output only where its pair is active.
    pub pair_outputs: Vec<ContactOutput>,
    pub pair_active: Vec<bool>,
    pub wall_outputs: Vec<Option<ContactOutput>>,
    pub clumps: crate::clump::Clumps,
    /// The step of the last spatial sort ([`Settings::sort_every`]), if any.
    pub sorted_at_step: Option<u64>,
}

/// Wall-clock seconds spent in each phase of the step since the last reset: LAMMPS's timing
/// breakdown (Pair, Neigh, Modify, ...), for the throughput benchmark and for users.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct StepTimings {
    /// Velocity-Verlet kicks and drift, wall motion, servos.
    pub integrate_s: f64,
    /// Rebuild checks and neighbor-list rebuilds (pairs and walls).
    pub neighbor_s: f64,
    /// Pair contact evaluation.
    pub pair_s: f64,
    /// Particle-wall contact evaluation and wall body totals.
    pub wall_s: f64,
    /// Per-particle force and torque sums.
    pub sum_s: f64,
    pub steps: u64,
}

impl StepTimings {
    pub fn total_s(&self) -> f64 {
        self.integrate_s + self.neighbor_s + self.pair_s + self.wall_s + self.sum_s
    }
}

pub struct Simulation {
    pub state: State,
    /// Time per phase since [`Simulation::reset_timings`].
    pub timings: StepTimings,
    /// Scratch: the particles' state packed per particle for the pair loop (positions for the
    /// distance test, velocities and masses for the law).
    points: Vec<PairPoint>,
    bodies: Vec<PairBody>,
    /// Scratch: the pair loop's force and torque sums by slot, where the list runs in a
    /// spatial order ([`PairList::slots`]).
    slot_sums: (Vec<Vec3>, Vec<Vec3>),
    /// Scratch: each wall contact's contact point, from its kinematics, for the wall's torque.
    wall_contact_points: Vec<Vec3>,
    /// The last evaluation of the current pair list left `pair_active` false only on pairs
    /// with zero history (see [`PairResults::inactive_history_is_zero`]).
    inactive_history_is_zero: bool,
    /// Whether a step stores each pair contact's output (see [`Simulation::set_record_pair_outputs`]).
    record_pair_outputs: bool,
    /// Per material pair (shared, so a step takes them with one reference count).
    models: Arc<[Arc<dyn ContactLaw>]>,
    /// Per material pair: a gap beyond which no model acts (quick reject).
    gap_bound: Vec<f64>,
    pool: Arc<rayon::ThreadPool>,
    /// The last checkpoint written by [`Simulation::save_checkpoint`] (kept on blow-up).
    pub last_checkpoint: Option<PathBuf>,
}

impl Clone for Simulation {
    fn clone(&self) -> Self {
        Simulation {
            state: self.state.clone(),
            timings: StepTimings::default(),
            points: Vec::new(),
            bodies: Vec::new(),
            slot_sums: Default::default(),
            wall_contact_points: Vec::new(),
            inactive_history_is_zero: false,
            record_pair_outputs: self.record_pair_outputs,
            models: self.models.clone(),
            gap_bound: self.gap_bound.clone(),
            pool: self.pool.clone(),
            last_checkpoint: None,
        }
    }
}

fn make_pool(threads: usize) -> Result<Arc<rayon::ThreadPool>> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map(Arc::new)
        .map_err(|e| CoreError::config(format!("cannot start {threads} worker threads: {e}")))
}

impl Simulation {
    /// A simulation from a complete state; models are built from their names by `registry`.
    pub fn from_state(mut state: State, registry: &Registry) -> Result<Self> {
        let n = state.materials.len();
        if state.contact_specs.len() != n * n {
            return Err(CoreError::config(format!("{} contact models for {} materials; expected {}", state.contact_specs.len(), n, n * n)));
        }
        let mut models: Vec<Arc<dyn ContactLaw>> = Vec::with_capacity(n * n);
        for spec in &state.contact_specs {
            // Share one model between identical specs.
            if let Some(m) = models.iter().find(|m| m.spec() == spec) {
                models.push(m.clone());
            } else {
                models.push(registry.build_law(spec)?);
            }
        }
        state.materials.derive_pair_constants(|k, pair| registry.build_contact(&state.contact_specs[k]).map(|parts| parts.derive_pair_constants(pair)))?;
        let pool = make_pool(state.settings.threads)?;
        // A state put together by hand may lack ids for some particles.
        state.particles.give_ids_to_new();
        let mut sim = Simulation {
            state,
            timings: StepTimings::default(),
            points: Vec::new(),
            bodies: Vec::new(),
            slot_sums: Default::default(),
            wall_contact_points: Vec::new(),
            inactive_history_is_zero: false,
            record_pair_outputs: true,
            models: models.into(),
            gap_bound: Vec::new(),
            pool,
            last_checkpoint: None,
        };
        sim.update_gap_bounds();
        // A list read from a checkpoint without a schedule that holds (one written before the
        // pair list had one) is rebuilt at the first step, its history carried over.
        let n = sim.state.particles.len();
        if !sim.state.pairs.check_schedule(n) && !sim.state.pairs.is_empty() {
            sim.invalidate_neighbors();
        }
        Ok(sim)
    }

    fn update_gap_bounds(&mut self) {
        let n = self.state.materials.len();
        let r_max = self.state.particles.max_radius().max(1e-300);
        self.gap_bound = (0..n * n).map(|k| self.models[k].max_gap(self.state.materials.pair(k / n, k % n), r_max)).collect();
    }

    /// The largest interaction gap of any model (what the neighbor search must reach).
    pub fn max_gap(&self) -> f64 {
        self.gap_bound.iter().cloned().fold(0.0, f64::max)
    }

    pub fn history_stride(&self) -> usize {
        self.models.iter().map(|m| m.history_len()).max().unwrap_or(0).max(1)
    }

    pub fn set_threads(&mut self, threads: usize) -> Result<()> {
        self.state.settings.threads = threads;
        self.pool = make_pool(threads)?;
        Ok(())
    }

    pub fn model(&self, mat_a: usize, mat_b: usize) -> &dyn ContactLaw {
        &*self.models[mat_a * self.state.materials.len() + mat_b]
    }

    pub fn particles(&self) -> &Particles {
        &self.state.particles
    }
    pub fn particles_mut(&mut self) -> &mut Particles {
        &mut self.state.particles
    }
    pub fn time(&self) -> f64 {
        self.state.time
    }
    pub fn dt(&self) -> f64 {
        self.state.settings.dt
    }
    pub fn step_count(&self) -> u64 {
        self.state.step
    }
    pub fn body(&self, name: &str) -> Option<&WallBody> {
        self.state.bodies.iter().find(|b| b.name == name)
    }
    pub fn body_index(&self, name: &str) -> Result<usize> {
        self.state.bodies.iter().position(|b| b.name == name).ok_or_else(|| CoreError::UnknownName {
            kind: "wall".into(),
            name: name.into(),
            known: self.state.bodies.iter().map(|b| b.name.clone()).collect(),
        })
    }
    pub fn body_mut(&mut self, name: &str) -> Result<&mut WallBody> {
        let i = self.body_index(name)?;
        Ok(&mut self.state.bodies[i])
    }

    /// Sets how a wall body moves from now on.
    pub fn set_motion(&mut self, name: &str, motion: WallMotion) -> Result<()> {
        let b = self.body_mut(name)?;
        b.velocity = match &motion {
            WallMotion::Velocity(v) => *v,
            WallMotion::Servo(_) => b.velocity,
            WallMotion::Fixed => Vec3::zeros(),
        };
        b.motion = motion;
        Ok(())
    }

    /// Forces a neighbor rebuild at the next step (after particles were added or moved).
    pub fn invalidate_neighbors(&mut self) {
        self.state.reference_positions.clear();
    }

    /// Adds particles after the start: call before stepping on; contact history is kept.
    pub fn after_particles_changed(&mut self) {
        let n = self.state.particles.len();
        let p = &mut self.state.particles;
        p.force.resize(n, Vec3::zeros());
        p.torque.resize(n, Vec3::zeros());
        p.give_ids_to_new();
        self.update_gap_bounds();
        self.invalidate_neighbors();
    }

    /// Renumbers the particles in the pair list's column order, once (LAMMPS's `atom_modify
    /// sort`, which sorts its atoms in memory as it goes): a bed filled layer by layer over a
    /// box wider than an index block is then stored column by column, and the pair loop reads it
    /// in storage order, without the copies in and out of slot order that it makes for a bed
    /// stored otherwise ([`PairList::slots`]). Returns the old index of each particle, in the new
    /// order. Everything the simulation holds is renumbered with the particles (contacts with
    /// their history, clumps), so a run goes on as it would have, up to rounding; a rig, an
    /// output or a caller that holds particle indices must map them through the returned order,
    /// so call it before they are taken.
    pub fn sort_particles_spatially(&mut self) -> Vec<usize> {
        let reach = self.max_gap() + self.state.settings.skin;
        let columns = crate::neighbor::spatial_order(&self.state.domain, &self.state.particles, reach);
        let new_of = crate::neighbor::invert(&columns);
        let order: Vec<usize> = columns.into_iter().map(|i| i as usize).collect();
        let nmat = self.state.materials.len();
        // A list built for the current step is rebuilt at once, so the step goes on with the
        // forces it has (a rebuild at the next step would evaluate them again, at the full
        // step's velocities); before the first step, the first step builds it.
        let listed = self.state.reference_positions.len() == self.state.particles.len();
        let s = &mut self.state;
        // Pairs by particle, the lower new index first; a pair whose roles swap has its history
        // turned over by its law.
        let stride = s.pairs.stride;
        let (mut pairs, mut history) = (Vec::with_capacity(s.pairs.len()), Vec::with_capacity(s.pairs.history.len()));
        for (n, [i, j]) in s.pairs.particle_pairs().enumerate() {
            let (a, b) = (new_of[i], new_of[j]);
            let mut h = s.pairs.history[n * stride..(n + 1) * stride].to_vec();
            if a > b {
                let (mi, mj) = (s.particles.material[i] as usize, s.particles.material[j] as usize);
                self.models[mi * nmat + mj].flip_history(&mut h);
            }
            pairs.push([a.min(b), a.max(b)]);
            history.extend(h);
        }
        s.pairs = PairList::unscheduled(pairs, stride, history);
        // Wall contacts by particle, in the order their list keeps (particle, primitive).
        let wstride = s.wall_contacts.stride;
        let mut walls: Vec<([u32; 2], &[f64])> = s
            .wall_contacts
            .pairs
            .iter()
            .enumerate()
            .map(|(c, p)| ([new_of[p[0] as usize], p[1]], &s.wall_contacts.history[c * wstride..(c + 1) * wstride]))
            .collect();
        walls.sort_by_key(|(p, _)| *p);
        let wpairs: Vec<[u32; 2]> = walls.iter().map(|(p, _)| *p).collect();
        let whistory: Vec<f64> = walls.iter().flat_map(|(_, h)| h.iter().copied()).collect();
        let offsets = wall_contact_offsets(&wpairs, s.particles.len());
        s.wall_contacts = WallContactList { pairs: wpairs, stride: wstride, history: whistory, offsets };
        s.particles.permute(&order);
        for b in &mut s.clumps.bodies {
            b.members.iter_mut().for_each(|m| *m = new_of[*m as usize]);
        }
        s.pair_outputs.clear();
        s.pair_active.clear();
        s.wall_outputs.clear();
        s.sorted_at_step = Some(s.step);
        if listed {
            self.rebuild();
        } else {
            self.invalidate_neighbors();
        }
        order
    }

    /// A neighbor rebuild; where [`Settings::sort_every`] asks for a sort and the new list runs
    /// in column slots (its column order puts a tenth more pairs in index blocks than storage
    /// order), the particles are renumbered in that order, and the list rebuilt in it.
    fn rebuild_and_sort_if_due(&mut self) {
        self.rebuild();
        if self.state.pairs.slots().is_some() && self.sort_due() {
            self.sort_particles_spatially();
        }
    }

    /// Whether [`Settings::sort_every`] asks for a sort at this step's rebuild.
    fn sort_due(&self) -> bool {
        let s = &self.state;
        let every = s.settings.sort_every;
        every > 0 && s.sorted_at_step.is_none_or(|last| s.step >= last.saturating_add(every))
    }

    /// Removes particles (indices are renumbered, ids kept, and all contact history is dropped).
    pub fn remove_particles(&mut self, keep: &[bool]) {
        // A clump goes as a whole when any of its spheres goes.
        let keep = &crate::clump::whole_clumps(&self.state.clumps, keep);
        crate::clump::renumber(&mut self.state.clumps, &mut self.state.particles, keep);
        self.state.particles.retain(keep);
        self.state.pairs = PairList::default();
        self.state.wall_contacts = WallContactList::default();
        self.state.pair_outputs.clear();
        self.state.pair_active.clear();
        self.state.wall_outputs.clear();
        self.after_particles_changed();
    }

    fn needs_rebuild(&self) -> bool {
        let s = &self.state;
        if s.reference_positions.len() != s.particles.len() || s.reference_wall_displacements.len() != s.bodies.len() {
            return true;
        }
        let max_p = s
            .particles
            .position
            .par_iter()
            .zip(s.reference_positions.par_iter())
            .map(|(p, r)| s.domain.minimum_image(p - r).norm_squared())
            .reduce(|| 0.0, f64::max)
            .sqrt();
        let max_w = s.bodies.iter().zip(&s.reference_wall_displacements).map(|(b, r)| (b.displacement - r).norm()).fold(0.0, f64::max);
        2.0 * max_p > s.settings.skin || max_p + max_w > s.settings.skin
    }

    fn rebuild(&mut self) {
        let gap = self.max_gap();
        let stride = self.history_stride();
        let s = &mut self.state;
        // The outputs belong to the old list and the next force evaluation rewrites them: freed
        // here, they do not add to the rebuild's peak (old and new list side by side).
        s.pair_outputs = Vec::new();
        s.pair_active = Vec::new();
        self.inactive_history_is_zero = false;
        s.pairs.rebuild(&s.domain, &s.particles, gap, s.settings.skin, stride);
        rebuild_wall_contacts(s, gap, stride);
        s.reference_positions.clone_from(&s.particles.position);
        s.reference_wall_displacements = s.bodies.iter().map(|b| b.displacement).collect();
        s.rebuilds += 1;
    }

    /// Advances one time step.
    pub fn step(&mut self) -> Result<()> {
        let pool = self.pool.clone();
        let models = self.models.clone();
        pool.install(|| self.step_with(&models[..]))
    }

    /// Advances `n` steps.
    pub fn run_steps(&mut self, n: u64) -> Result<()> {
        let pool = self.pool.clone();
        let models = self.models.clone();
        pool.install(|| {
            for _ in 0..n {
                self.step_with(&models[..])?;
            }
            Ok(())
        })
    }

    /// [`Simulation::run_steps`] with every contact law called as the concrete type `L`, with
    /// no virtual call: the static dispatch that the dispatch benchmark compares the engine's
    /// `Arc<dyn ContactLaw>` with. The same numbers, bit for bit. An error, naming the law,
    /// where a material pair's law is not an `L`.
    pub fn run_steps_static<L: ContactLaw + 'static>(&mut self, n: u64) -> Result<()> {
        let models = self.models.clone();
        let nmat = self.state.materials.len();
        let mut laws = Vec::with_capacity(models.len());
        for (k, m) in models.iter().enumerate() {
            let any: &dyn std::any::Any = &**m;
            let law = any.downcast_ref::<L>().ok_or_else(|| {
                CoreError::config(format!(
                    "the contact law of materials {} and {} is `{}` (fused: {}), not the type `{}` asked for",
                    k / nmat,
                    k % nmat,
                    m.spec().label(),
                    m.is_fused(),
                    std::any::type_name::<L>()
                ))
            })?;
            laws.push(law);
        }
        let table = StaticLaws(laws);
        let pool = self.pool.clone();
        pool.install(|| {
            for _ in 0..n {
                self.step_with(&table)?;
            }
            Ok(())
        })
    }

    /// Advances by (at least) `duration` seconds, calling `observe` after every step.
    pub fn run_for(&mut self, duration: f64, mut observe: impl FnMut(&Simulation)) -> Result<()> {
        let steps = (duration / self.state.settings.dt).round().max(0.0) as u64;
        for _ in 0..steps {
            self.step()?;
            observe(self);
        }
        Ok(())
    }

    fn step_with<T: LawTable + ?Sized>(&mut self, laws: &T) -> Result<()> {
        let dt = self.state.settings.dt;
        if self.state.reference_positions.len() != self.state.particles.len() {
            // First step (or particles changed): forces at the current positions. The history
            // is restored so this evaluation does not advance the tangential springs twice.
            self.rebuild_and_sort_if_due();
            let w = self.state.wall_contacts.history.clone();
            self.evaluate_forces(laws, true);
            self.state.wall_contacts.history = w;
        }
        let t0 = std::time::Instant::now();
        self.half_kick(dt);
        self.drift(dt);
        for b in &mut self.state.bodies {
            b.displacement += b.velocity * dt;
        }
        let t1 = std::time::Instant::now();
        if self.needs_rebuild() {
            self.rebuild_and_sort_if_due();
        }
        self.timings.integrate_s += (t1 - t0).as_secs_f64();
        self.timings.neighbor_s += t1.elapsed().as_secs_f64();
        self.evaluate_forces(laws, false);
        let t2 = std::time::Instant::now();
        self.half_kick(dt);
        self.update_servos(dt);
        self.timings.integrate_s += t2.elapsed().as_secs_f64();
        self.timings.steps += 1;
        self.state.time += dt;
        self.state.step += 1;
        if self.state.step % self.state.settings.check_every.max(1) == 0 {
            self.check_health()?;
        }
        Ok(())
    }

    fn half_kick(&mut self, dt: f64) {
        if !self.state.clumps.is_empty() {
            crate::clump::half_kick(&mut self.state.clumps, &mut self.state.particles, dt);
        }
        let p = &mut self.state.particles;
        let h = 0.5 * dt;
        let clumps = &p.clump;
        p.velocity
            .par_iter_mut()
            .zip(p.angular_velocity.par_iter_mut())
            .zip(p.force.par_iter().zip(p.torque.par_iter()))
            .zip(p.mass.par_iter().zip(p.inertia.par_iter()))
            .zip(p.rotation_locked.par_iter().zip(p.fixed.par_iter()))
            .zip(clumps.par_iter())
            .for_each(|(((((v, w), (f, t)), (m, inertia)), (locked, fixed)), clump)| {
                if *clump != crate::particles::NO_CLUMP {
                    return;
                }
                if !*fixed {
                    *v += f * (h / m);
                }
                if !*locked {
                    *w += t * (h / inertia);
                }
            });
    }

    fn drift(&mut self, dt: f64) {
        if !self.state.clumps.is_empty() {
            let domain = self.state.domain;
            crate::clump::drift(&mut self.state.clumps, &mut self.state.particles, &domain, dt);
        }
        let domain = self.state.domain;
        let p = &mut self.state.particles;
        p.position.par_iter_mut().zip(p.velocity.par_iter()).zip(p.fixed.par_iter()).zip(p.clump.par_iter()).for_each(|(((x, v), fixed), clump)| {
            if *clump != crate::particles::NO_CLUMP || *fixed {
                return;
            }
            *x = domain.wrap(*x + v * dt);
        });
    }

    fn update_servos(&mut self, dt: f64) {
        for b in &mut self.state.bodies {
            if let WallMotion::Servo(servo) = &mut b.motion {
                b.velocity = servo.update(&b.force, dt);
            }
        }
    }

    /// Kinematics of the pair contact `(i, j)`.
    #[inline]
    fn pair_kinematics(s: &State, i: usize, j: usize) -> (ContactKinematics, Vec3) {
        let p = &s.particles;
        let d = s.domain.minimum_image(p.position[i] - p.position[j]);
        (pair_kinematics(&pair_body(p, i), &pair_body(p, j), d, d.norm_squared(), s.settings.dt), d)
    }

    /// Kinematics of the wall contact of particle `i` with primitive `k`; `None` if the
    /// primitive does not see the particle (past a cylinder's open end).
    #[inline]
    fn wall_kinematics(s: &State, i: usize, k: usize) -> Option<(ContactKinematics, Vec3)> {
        let p = &s.particles;
        let prim = &s.primitives[k];
        let body = &s.bodies[prim.body];
        let origin = prim.origin + body.displacement;
        let r = s.domain.minimum_image(p.position[i] - origin);
        let sp = prim.shape.closest(&r)?;
        let n = sp.normal;
        let ri = p.radius[i];
        let overlap = ri - sp.distance;
        let lever_i = (ri - overlap).max(0.0);
        let wi = p.angular_velocity[i];
        let v_rel = p.velocity[i] - body.velocity;
        let v_n = v_rel.dot(&n);
        let v_t = v_rel - n * v_n - (wi * lever_i).cross(&n);
        let mi = effective_mass(p, i);
        let contact_point = origin + r - n * sp.distance;
        Some((
            ContactKinematics {
                normal: n,
                overlap,
                r_star: ri,
                m_star: mi,
                radius_i: ri,
                radius_j: f64::INFINITY,
                lever_i,
                lever_j: f64::INFINITY,
                v_n,
                v_t,
                omega_i: wi,
                omega_j: Vec3::zeros(),
                mass_i: mi,
                mass_j: f64::INFINITY,
                dt: s.settings.dt,
            },
            contact_point,
        ))
    }

    /// Clears [`Simulation::timings`].
    pub fn reset_timings(&mut self) {
        self.timings = StepTimings::default();
    }

    /// Evaluates every contact and sums forces and torques on particles and walls.
    pub fn compute_forces(&mut self) {
        let models = self.models.clone();
        self.evaluate_forces(&models[..], false)
    }

    /// [`Simulation::compute_forces`]; with `keep_pair_history` the pairs' history is left as
    /// it was (each chunk of pairs restores its own, so no copy of the whole history is made).
    fn evaluate_forces<T: LawTable + ?Sized>(&mut self, models: &T, keep_pair_history: bool) {
        let t_pair = std::time::Instant::now();
        let nmat = self.state.materials.len();
        let gap_bound = &self.gap_bound;
        let s = &mut self.state;
        // Pair contacts, group by group.
        let stride = s.pairs.stride.max(1);
        if s.pairs.history.len() != s.pairs.len() * stride {
            s.pairs.history.resize(s.pairs.len() * stride, 0.0);
        }
        let mut history = std::mem::take(&mut s.pairs.history);
        let mut outputs = std::mem::take(&mut s.pair_outputs);
        let mut active = std::mem::take(&mut s.pair_active);
        let npairs = s.pairs.len();
        let inactive_history_is_zero = self.inactive_history_is_zero && active.len() == npairs;
        // Outputs only where an observable reads them. Grown to the list with 1/16 head room,
        // not doubled: the list's length wanders by a few pairs from rebuild to rebuild, and a
        // doubled buffer of outputs would hold as much memory as everything else together.
        let single_thread = rayon::current_num_threads() == 1;
        if self.record_pair_outputs {
            reserve_for(&mut outputs, npairs);
            outputs.resize(npairs, ContactOutput::default());
        } else {
            outputs = Vec::new();
        }
        reserve_for(&mut active, npairs);
        active.resize(npairs, false);
        let mut bodies = std::mem::take(&mut self.bodies);
        let mut points = std::mem::take(&mut self.points);
        // The particle in each slot of the pair loop (the list's spatial order, or the indices).
        let slots = s.pairs.slots();
        let particle_in = |k: usize| slots.map_or(k, |o| o[k] as usize);
        // Each particle's force sum starts from its weight and takes its pairs' outputs group
        // by group as they are evaluated, then its walls' (below). In a spatial order the pairs
        // add to sums by slot, copied to the particles' after the pairs.
        let (mut force, mut torque) = (std::mem::take(&mut s.particles.force), std::mem::take(&mut s.particles.torque));
        let mut slot_sums = std::mem::take(&mut self.slot_sums);
        if slots.is_some() {
            slot_sums.0.resize(force.len(), Vec3::zeros());
            slot_sums.1.resize(force.len(), Vec3::zeros());
        } else {
            slot_sums = Default::default();
        }
        let (pair_force, pair_torque) = if slots.is_some() { (&mut slot_sums.0, &mut slot_sums.1) } else { (&mut force, &mut torque) };
        {
            // The copies and the sums' start, in one pass.
            let p = &s.particles;
            let gravity = s.settings.gravity;
            bodies.resize(p.len(), PairBody::default());
            points.resize(p.len(), PairPoint::default());
            bodies
                .par_iter_mut()
                .zip(points.par_iter_mut())
                .zip(pair_force.par_iter_mut().zip(pair_torque.par_iter_mut()))
                .enumerate()
                .with_min_len(2048)
                .for_each(|(k, ((b, x), (f, t)))| {
                    let i = particle_in(k);
                    *b = pair_body(p, i);
                    *x = PairPoint { position: p.position[i], radius: p.radius[i] };
                    *f = weight(gravity, p.mass[i]);
                    *t = Vec3::zeros();
                });
        }
        {
            let st: &State = s;
            let (bodies, points) = (&bodies[..], &points[..]);
            let images = PeriodicImages::new(&st.domain);
            let dt = st.settings.dt;
            // Within a chunk of pairs, each run of pairs with the same material pair goes to
            // its law in one call (one run for a single material).
            let run_chunk = |pairs: &[[u32; 2]], h: &mut [f64], mut out: Option<&mut [ContactOutput]>, act: &mut [bool], mut sums: ForceSums<'_>| {
                let saved_history = keep_pair_history.then(|| h.to_vec());
                let material = |k: u32| st.particles.material[particle_in(k as usize)] as usize;
                let model_of = |pair: &[u32; 2]| material(pair[0]) * nmat + material(pair[1]);
                let mut start = 0;
                while start < pairs.len() {
                    let k = model_of(&pairs[start]);
                    let end = if nmat == 1 { pairs.len() } else { start + pairs[start..].iter().position(|p| model_of(p) != k).unwrap_or(pairs.len() - start) };
                    let (mi, mj) = (k / nmat, k % nmat);
                    let batch = PairBatch {
                        points,
                        bodies,
                        pairs: &pairs[start..end],
                        images: &images,
                        gap_bound: gap_bound[k],
                        properties: st.materials.pair(mi, mj),
                        dt,
                    };
                    let mut results = PairResults {
                        history: &mut h[start * stride..end * stride],
                        stride,
                        outputs: out.as_deref_mut().map(|o| &mut o[start..end]),
                        active: &mut act[start..end],
                        inactive_history_is_zero,
                        sums: Some(sums.reborrow()),
                    };
                    models.evaluate_pairs(k, &batch, &mut results);
                    start = end;
                }
                if let Some(saved) = saved_history {
                    h.copy_from_slice(&saved);
                }
            };
            // The groups of the schedule, each with its slices of the per-pair arrays (a list
            // without a schedule that holds is one group).
            let schedule = st.pairs.schedule();
            let ranges: Vec<std::ops::Range<usize>> = match schedule {
                Some(sc) => (0..sc.group_count()).map(|g| sc.group(g)).collect(),
                None => std::iter::once(0..npairs).collect(),
            };
            let phases: Vec<std::ops::Range<usize>> = match schedule {
                Some(sc) => sc.phases().collect(),
                None => std::iter::once(0..1).collect(),
            };
            let mut groups = Vec::with_capacity(ranges.len());
            {
                let (mut h_rest, mut act_rest) = (&mut history[..], &mut active[..]);
                let mut out_rest = (!outputs.is_empty()).then_some(&mut outputs[..]);
                for r in &ranges {
                    let (h, hr) = std::mem::take(&mut h_rest).split_at_mut(r.len() * stride);
                    let (a, ar) = std::mem::take(&mut act_rest).split_at_mut(r.len());
                    let (o, or) = match out_rest.take() {
                        Some(o) => {
                            let (o, or) = o.split_at_mut(r.len());
                            (Some(o), Some(or))
                        }
                        None => (None, None),
                    };
                    (h_rest, act_rest, out_rest) = (hr, ar, or);
                    groups.push((&st.pairs.pairs()[r.clone()], h, o, a));
                }
            }
            let sums = SharedSums { force: pair_force.as_mut_ptr(), torque: pair_torque.as_mut_ptr(), len: pair_force.len() };
            let run_group = |(pairs, h, out, act): &mut GroupSlices<'_>| {
                let mut out_chunks = out.as_deref_mut().map(|o| o.chunks_mut(PAIR_CHUNK));
                for ((pairs, h), act) in pairs.chunks(PAIR_CHUNK).zip(h.chunks_mut(PAIR_CHUNK * stride)).zip(act.chunks_mut(PAIR_CHUNK)) {
                    // SAFETY: the groups of one phase add to disjoint particles (the schedule
                    // holds for these pairs), one phase runs at a time, and `force` and `torque`
                    // are touched by nothing else until the phases are done.
                    let group_sums = unsafe { sums.get() };
                    run_chunk(pairs, h, out_chunks.as_mut().and_then(|c| c.next()), act, group_sums);
                }
            };
            // On one thread the block phases run as one sweep (the same sums to the bit, and a
            // large bed's particles read from memory once instead of once per phase). On
            // several, the first two run as tasks of two blocks and the even boundary between
            // them (`PairSchedule::block_pair_tasks`, the same bits), which let the threads
            // balance as they go, where a sweep per thread is a fixed share (measured slower on
            // 2 threads).
            let first_phase = match schedule {
                Some(sc) if single_thread => match sc.block_sweep() {
                    Some(sweep) => {
                        // Each group of the block phases once (`PairSchedule::block_sweep`).
                        sweep.into_iter().for_each(|g| run_group(&mut groups[g]));
                        BLOCK_PHASES
                    }
                    None => 0,
                },
                Some(sc) => match sc.block_pair_tasks() {
                    Some(tasks) => {
                        let mut each: Vec<Option<&mut GroupSlices<'_>>> = groups.iter_mut().map(Some).collect();
                        let mut tasks: Vec<Vec<&mut GroupSlices<'_>>> =
                            tasks.iter().map(|t| t.iter().map(|&g| each[g].take().expect("a group in one task")).collect()).collect();
                        tasks.par_iter_mut().with_max_len(1).for_each(|task| task.iter_mut().for_each(|g| run_group(g)));
                        BLOCK_PHASES - 1
                    }
                    None => 0,
                },
                None => 0,
            };
            for phase in phases.into_iter().skip(first_phase) {
                let items = &mut groups[phase];
                if single_thread || items.len() < 2 {
                    items.iter_mut().for_each(run_group);
                } else {
                    items.par_iter_mut().with_max_len(1).for_each(run_group);
                }
            }
        }
        if slots.is_some() {
            let slot_of = s.pairs.slot_of().expect("a list with slots has their inverse (PairList::check_schedule)");
            let (slot_force, slot_torque) = (&slot_sums.0, &slot_sums.1);
            force.par_iter_mut().zip(torque.par_iter_mut()).zip(slot_of.par_iter()).with_min_len(4096).for_each(|((f, t), &k)| {
                *f = slot_force[k as usize];
                *t = slot_torque[k as usize];
            });
        }
        self.slot_sums = slot_sums;
        self.bodies = bodies;
        self.points = points;
        s.pairs.history = history;
        s.pair_outputs = outputs;
        s.pair_active = active;
        // Restored history may be non-zero on a pair this evaluation found out of contact.
        self.inactive_history_is_zero = !keep_pair_history;
        let t_wall = std::time::Instant::now();
        self.timings.pair_s += (t_wall - t_pair).as_secs_f64();

        // Wall contacts.
        let wstride = s.wall_contacts.stride.max(1);
        let mut whistory = std::mem::take(&mut s.wall_contacts.history);
        if whistory.len() != s.wall_contacts.pairs.len() * wstride {
            whistory.resize(s.wall_contacts.pairs.len() * wstride, 0.0);
        }
        let mut woutputs = std::mem::take(&mut s.wall_outputs);
        let mut wpoints = std::mem::take(&mut self.wall_contact_points);
        {
            let st: &State = s;
            let none = (None, Vec3::zeros());
            st.wall_contacts
                .pairs
                .par_iter()
                .zip(whistory.par_chunks_mut(wstride))
                .map(|(pair, h)| {
                    let (i, kprim) = (pair[0] as usize, pair[1] as usize);
                    let prim = &st.primitives[kprim];
                    if !st.bodies[prim.body].enabled {
                        h.iter_mut().for_each(|x| *x = 0.0);
                        return none;
                    }
                    let mi = st.particles.material[i] as usize;
                    let mw = prim.material as usize;
                    let k = mi * nmat + mw;
                    let Some((kin, contact_point)) = Self::wall_kinematics(st, i, kprim) else {
                        h.iter_mut().for_each(|x| *x = 0.0);
                        return none;
                    };
                    if kin.overlap < -gap_bound[k] {
                        if h.iter().any(|x| *x != 0.0) {
                            h.iter_mut().for_each(|x| *x = 0.0);
                        }
                        return none;
                    }
                    (models.evaluate(k, &kin, st.materials.pair(mi, mw), h), contact_point)
                })
                .unzip_into_vecs(&mut woutputs, &mut wpoints);
        }
        s.wall_contacts.history = whistory;
        s.wall_outputs = woutputs;

        let t_sum = std::time::Instant::now();
        // The walls' outputs, after the pairs', in contact order (each particle's in turn).
        for (pair, o) in s.wall_contacts.pairs.iter().zip(&s.wall_outputs) {
            if let Some(o) = o {
                let i = pair[0] as usize;
                force[i] += o.force_i;
                torque[i] += o.torque_i;
            }
        }
        s.particles.force = force;
        s.particles.torque = torque;
        let t_bodies = std::time::Instant::now();
        self.timings.sum_s += (t_bodies - t_sum).as_secs_f64();

        // Wall body totals, sequentially in contact order.
        for b in &mut s.bodies {
            b.force = Vec3::zeros();
            b.torque = Vec3::zeros();
        }
        // A body's torque is taken about its first primitive's origin, moved with the body.
        let mut references = vec![None; s.bodies.len()];
        for p in s.primitives.iter().rev() {
            references[p.body] = Some(p.origin);
        }
        for (c, pair) in s.wall_contacts.pairs.iter().enumerate() {
            if let Some(o) = &s.wall_outputs[c] {
                // The contact point of the kinematics the output came from.
                let cp = wpoints[c];
                let body = s.primitives[pair[1] as usize].body;
                let reference = references[body].unwrap_or_default() + s.bodies[body].displacement;
                let b = &mut s.bodies[body];
                b.force -= o.force_i;
                b.torque += s.domain.minimum_image(cp - reference).cross(&(-o.force_i));
            }
        }
        self.wall_contact_points = wpoints;
        if !s.clumps.is_empty() {
            let g = s.settings.gravity;
            crate::clump::gather_forces(&mut s.clumps, &s.particles, g);
        }
        self.timings.wall_s += (t_sum - t_wall).as_secs_f64() + t_bodies.elapsed().as_secs_f64();
    }

    /// Stops the run with a named error on a non-finite value or an excessive overlap.
    pub fn check_health(&self) -> Result<()> {
        let s = &self.state;
        let p = &s.particles;
        let blow =
            |particle: usize, reason: String| CoreError::BlowUp { step: s.step, time: s.time, particle, reason, checkpoint: self.last_checkpoint.clone() };
        for i in 0..p.len() {
            let ok = p.position[i].iter().all(|x| x.is_finite())
                && p.velocity[i].iter().all(|x| x.is_finite())
                && p.angular_velocity[i].iter().all(|x| x.is_finite());
            if !ok {
                return Err(blow(i, "non-finite position or velocity".into()));
            }
        }
        let limit = s.settings.max_overlap_fraction;
        for (n, [i, j]) in s.pairs.particle_pairs().enumerate() {
            if s.pair_active.get(n).copied().unwrap_or(false) {
                let d = s.domain.minimum_image(p.position[i] - p.position[j]).norm();
                let overlap = p.radius[i] + p.radius[j] - d;
                let r = p.radius[i].min(p.radius[j]);
                if overlap > limit * r {
                    return Err(blow(i, format!("overlap with particle {j} is {:.3} of its radius (limit {limit})", overlap / r)));
                }
            }
        }
        for (c, pair) in s.wall_contacts.pairs.iter().enumerate() {
            if s.wall_outputs.get(c).map(|o| o.is_some()).unwrap_or(false) {
                let i = pair[0] as usize;
                if let Some((kin, _)) = Self::wall_kinematics(s, i, pair[1] as usize) {
                    if kin.overlap > limit * p.radius[i] {
                        let wall = &s.bodies[s.primitives[pair[1] as usize].body].name;
                        return Err(blow(i, format!("overlap with wall `{wall}` is {:.3} of its radius (limit {limit})", kin.overlap / p.radius[i])));
                    }
                }
            }
        }
        Ok(())
    }

    /// Kinetic energy, translational plus rotational (clump members count once, as their body).
    pub fn kinetic_energy(&self) -> f64 {
        let p = &self.state.particles;
        let mut e: f64 = (0..p.len())
            .filter(|&i| p.clump[i] == crate::particles::NO_CLUMP)
            .map(|i| {
                0.5 * p.mass[i] * p.velocity[i].norm_squared()
                    + if p.rotation_locked[i] { 0.0 } else { 0.5 * p.inertia[i] * p.angular_velocity[i].norm_squared() }
            })
            .sum();
        e += self.state.clumps.kinetic_energy();
        e
    }

    /// Elastic energy stored in all contacts (pairs and walls).
    pub fn elastic_energy(&self) -> f64 {
        let s = &self.state;
        let nmat = s.materials.len();
        let mut e = 0.0;
        for (n, [i, j]) in s.pairs.particle_pairs().enumerate() {
            if s.pair_active.get(n).copied().unwrap_or(false) {
                let (mi, mj) = (s.particles.material[i] as usize, s.particles.material[j] as usize);
                let (kin, _) = Self::pair_kinematics(s, i, j);
                let h = &s.pairs.history[n * s.pairs.stride.max(1)..(n + 1) * s.pairs.stride.max(1)];
                e += self.models[mi * nmat + mj].elastic_energy(&kin, s.materials.pair(mi, mj), h);
            }
        }
        for (c, pair) in s.wall_contacts.pairs.iter().enumerate() {
            if s.wall_outputs.get(c).map(|o| o.is_some()).unwrap_or(false) {
                let (i, k) = (pair[0] as usize, pair[1] as usize);
                let (mi, mw) = (s.particles.material[i] as usize, s.primitives[k].material as usize);
                if let Some((kin, _)) = Self::wall_kinematics(s, i, k) {
                    let w = s.wall_contacts.stride.max(1);
                    e += self.models[mi * nmat + mw].elastic_energy(&kin, s.materials.pair(mi, mw), &s.wall_contacts.history[c * w..(c + 1) * w]);
                }
            }
        }
        e
    }

    /// Active pair contacts and, per particle, the number of active contacts (pairs and walls).
    pub fn contact_counts(&self) -> (usize, Vec<u32>) {
        let s = &self.state;
        let mut per = vec![0u32; s.particles.len()];
        let mut active = 0;
        for (n, [i, j]) in s.pairs.particle_pairs().enumerate() {
            if s.pair_active.get(n).copied().unwrap_or(false) {
                active += 1;
                per[i] += 1;
                per[j] += 1;
            }
        }
        for (c, pair) in s.wall_contacts.pairs.iter().enumerate() {
            if s.wall_outputs.get(c).map(|o| o.is_some()).unwrap_or(false) {
                per[pair[0] as usize] += 1;
            }
        }
        (active, per)
    }

    /// Each active pair contact: particle ids, branch vector `x_i - x_j` and force on i.
    ///
    /// # Panics
    /// Where the last step did not record outputs ([`Simulation::set_record_pair_outputs`]).
    pub fn pair_contacts(&self) -> impl Iterator<Item = (usize, usize, Vec3, &ContactOutput)> + '_ {
        self.assert_outputs_recorded();
        let s = &self.state;
        s.pairs
            .particle_pairs()
            .zip(s.pair_outputs.iter().zip(&s.pair_active))
            .filter_map(move |([i, j], (o, active))| active.then(|| (i, j, s.domain.minimum_image(s.particles.position[i] - s.particles.position[j]), o)))
    }

    /// The output of the `n`-th listed pair, `None` when it is not in contact.
    ///
    /// # Panics
    /// Where the last step did not record outputs ([`Simulation::set_record_pair_outputs`]).
    pub fn pair_output(&self, n: usize) -> Option<ContactOutput> {
        let s = &self.state;
        self.assert_outputs_recorded();
        s.pair_active.get(n).copied().unwrap_or(false).then(|| s.pair_outputs[n])
    }

    /// Whether a step stores each pair contact's output (force on i and both torques): what
    /// [`Simulation::pair_output`], [`Simulation::pair_contacts`] and
    /// [`Simulation::contact_stress`] read. On by default. Off, a step neither stores the 80
    /// bytes per contact nor keeps the output array, on any thread count (LAMMPS and LIGGGHTS
    /// keep no per-pair forces either unless a compute asks). Not saved in checkpoints.
    pub fn set_record_pair_outputs(&mut self, record: bool) {
        self.record_pair_outputs = record;
    }

    /// Panics, naming the fix, where the pair flags are newer than the outputs.
    fn assert_outputs_recorded(&self) {
        let s = &self.state;
        assert!(
            s.pair_outputs.len() == s.pair_active.len(),
            "the last step did not record pair outputs: call Simulation::set_record_pair_outputs(true) before stepping to read contact forces"
        );
    }

    /// The history of the pair `(i, j)` (for tests and diagnostics).
    pub fn pair_history(&self, i: usize, j: usize) -> Option<&[f64]> {
        self.state.pairs.history_of(i, j)
    }

    /// The contact model specs by material pair (for reports).
    pub fn contact_specs(&self) -> &[ContactSpec] {
        &self.state.contact_specs
    }
}

/// The pair loop's record of particle `i`.
#[inline(always)]
fn pair_body(p: &Particles, i: usize) -> PairBody {
    PairBody { velocity: p.velocity[i], radius: p.radius[i], angular_velocity: p.angular_velocity[i], mass: effective_mass(p, i) }
}

/// Makes room for `len` elements in `v` with 1/16 head room when it has too little.
fn reserve_for<T>(v: &mut Vec<T>, len: usize) {
    if v.capacity() < len {
        v.reserve_exact(len + len / 16 - v.len());
    }
}

/// The weight `m g` a particle's force sum starts from, with -0.0 made +0.0 (`x + 0.0`). Then
/// no partial sum is ever -0.0 (a sum is -0.0 only when both terms are), so adding the zero
/// output of a pair not in contact changes nothing, and one thread may skip it.
#[inline(always)]
fn weight(gravity: Vec3, mass: f64) -> Vec3 {
    gravity * mass + Vec3::zeros()
}

/// How the force loop reaches the law of material pair `k`: through the engine's trait
/// objects, or as one concrete type ([`Simulation::run_steps_static`]).
trait LawTable: Sync {
    fn evaluate_pairs(&self, k: usize, batch: &PairBatch<'_>, results: &mut PairResults<'_>);
    fn evaluate(&self, k: usize, kin: &ContactKinematics, pair: &PairProperties, history: &mut [f64]) -> Option<ContactOutput>;
}

impl LawTable for [Arc<dyn ContactLaw>] {
    #[inline]
    fn evaluate_pairs(&self, k: usize, batch: &PairBatch<'_>, results: &mut PairResults<'_>) {
        self[k].evaluate_pairs(batch, results)
    }
    #[inline]
    fn evaluate(&self, k: usize, kin: &ContactKinematics, pair: &PairProperties, history: &mut [f64]) -> Option<ContactOutput> {
        self[k].evaluate(kin, pair, history)
    }
}

/// Every material pair's law as the concrete type `L`.
struct StaticLaws<'a, L>(Vec<&'a L>);

impl<L: ContactLaw> LawTable for StaticLaws<'_, L> {
    #[inline]
    fn evaluate_pairs(&self, k: usize, batch: &PairBatch<'_>, results: &mut PairResults<'_>) {
        self.0[k].evaluate_pairs(batch, results)
    }
    #[inline]
    fn evaluate(&self, k: usize, kin: &ContactKinematics, pair: &PairProperties, history: &mut [f64]) -> Option<ContactOutput> {
        self.0[k].evaluate(kin, pair, history)
    }
}

/// Pairs per parallel work item of the pair loop.
const PAIR_CHUNK: usize = 512;

/// A group of the pair list's schedule: its pairs and its slices of the history, the outputs
/// (where recorded) and the contact flags.
type GroupSlices<'a> = (&'a [[u32; 2]], &'a mut [f64], Option<&'a mut [ContactOutput]>, &'a mut [bool]);

/// The particles' force and torque arrays, for the groups of pairs that add to them from
/// several threads (each to its own particles, see [`ForceSums::shared`]).
struct SharedSums {
    force: *mut Vec3,
    torque: *mut Vec3,
    len: usize,
}

// SAFETY: only read as pointers; what is written through them is ForceSums::shared's contract.
unsafe impl Sync for SharedSums {}

impl SharedSums {
    /// # Safety
    /// That of [`ForceSums::shared`].
    unsafe fn get(&self) -> ForceSums<'_> {
        ForceSums::shared(self.force, self.torque, self.len)
    }
}

#[inline]
fn effective_mass(p: &Particles, i: usize) -> f64 {
    if p.fixed[i] {
        f64::INFINITY
    } else {
        p.mass[i]
    }
}

/// The per-particle CSR offsets of wall contacts sorted by particle ([`WallContactList::offsets`]).
fn wall_contact_offsets(pairs: &[[u32; 2]], n: usize) -> Vec<u32> {
    let mut offsets = vec![0u32; n + 1];
    for p in pairs {
        offsets[p[0] as usize + 1] += 1;
    }
    for i in 0..n {
        offsets[i + 1] += offsets[i];
    }
    offsets
}

fn rebuild_wall_contacts(s: &mut State, gap: f64, stride: usize) {
    let reach = gap + s.settings.skin;
    let prims = &s.primitives;
    let bodies = &s.bodies;
    let domain = s.domain;
    let particles = &s.particles;
    const CHUNK: usize = 1024;
    let n = particles.len();
    let chunks: Vec<Vec<[u32; 2]>> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut out = Vec::new();
            for i in c * CHUNK..((c + 1) * CHUNK).min(n) {
                if particles.fixed[i] {
                    continue;
                }
                for (k, prim) in prims.iter().enumerate() {
                    if !bodies[prim.body].enabled {
                        continue;
                    }
                    let origin = prim.origin + bodies[prim.body].displacement;
                    let r = domain.minimum_image(particles.position[i] - origin);
                    if let Some(sp) = prim.shape.closest(&r) {
                        if sp.distance - particles.radius[i] < reach {
                            out.push([i as u32, k as u32]);
                        }
                    }
                }
            }
            out
        })
        .collect();
    let old = std::mem::take(&mut s.wall_contacts);
    let pairs = chunks.concat();
    drop(chunks);
    let offsets = wall_contact_offsets(&pairs, n);
    let mut history = vec![0.0; pairs.len() * stride];
    if old.stride == stride {
        let mut k = 0;
        for (n, p) in pairs.iter().enumerate() {
            while k < old.pairs.len() && old.pairs[k] < *p {
                k += 1;
            }
            if k < old.pairs.len() && old.pairs[k] == *p {
                history[n * stride..(n + 1) * stride].copy_from_slice(&old.history[k * stride..(k + 1) * stride]);
            }
        }
    }
    s.wall_contacts = WallContactList { pairs, stride, history, offsets };
}

impl Simulation {
    /// Adds a rigid clump (its member spheres become particles of the clump); returns the
    /// body's index in `state.clumps.bodies`. The density is the material's.
    pub fn add_clump(&mut self, spec: &crate::clump::ClumpSpec) -> Result<usize> {
        let material = spec.material as usize;
        if material >= self.state.materials.len() {
            return Err(CoreError::config(format!("clump: material index {material} is not defined ({} materials)", self.state.materials.len())));
        }
        if spec.shape.spheres.is_empty() {
            return Err(CoreError::config("clump: the shape has no spheres"));
        }
        let density = self.state.materials.get(material).density_kg_m3;
        let domain = self.state.domain;
        let State { clumps, particles, .. } = &mut self.state;
        let id = crate::clump::add(clumps, particles, &domain, spec, density);
        self.after_particles_changed();
        Ok(id)
    }
}
