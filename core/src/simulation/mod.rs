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

mod forces;
mod step;
mod walls;

use step::*;
use walls::*;

use crate::contact::batch::{pair_kinematics, ForceSums, PairBatch, PairBody, PairClearances, PairPoint, PairResults, PeriodicImages};
use crate::contact::{ContactKinematics, ContactLaw, ContactOutput, ContactSpec};
use crate::domain::Domain;
use crate::error::{CoreError, Result};
use crate::material::MaterialTable;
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
    /// Velocity-Verlet kicks and drift, the particles' displacements since the list was built
    /// (in the drift's sweep), wall motion, servos.
    pub integrate_s: f64,
    /// Rebuild decisions and neighbor-list rebuilds (pairs and walls).
    pub neighbor_s: f64,
    /// Pair contact evaluation.
    pub pair_s: f64,
    /// Particle-wall contact evaluation and wall body totals.
    pub wall_s: f64,
    /// Per-particle force and torque sums.
    pub sum_s: f64,
    /// Glued-sphere clumps: their kicks and drift, members placed on their bodies, member
    /// forces gathered on each body.
    pub clumps_s: f64,
    pub steps: u64,
    /// Listed pairs over the force evaluations, and those of them the pair loops skipped
    /// untested, known out of reach (the pair-level skin, [`PairClearances`]).
    pub pairs_listed: u64,
    pub pairs_skipped: u64,
}

impl StepTimings {
    pub fn total_s(&self) -> f64 {
        self.integrate_s + self.neighbor_s + self.pair_s + self.wall_s + self.sum_s + self.clumps_s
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
    /// Per listed pair, the pair-level skin's bound ([`PairClearances`]); true in
    /// `clearances_measured` where every bound was taken at positions that `max_displacement`
    /// covers (a step's, since the list was built).
    pair_clearances: Vec<f32>,
    clearances_measured: bool,
    /// Per particle, [`PairClearances::moved`] of its largest displacement from its position
    /// at the list's build, over the steps since (squared); and the same in the pair loop's
    /// slot order.
    moved: Vec<f32>,
    moved_slots: Vec<f32>,
    /// Whether the pair loops skip the pairs their clearances say are out of reach
    /// ([`Simulation::set_pair_skipping`]); and whether, for this list, skipping still pays
    /// (it skipped at least the break-even share of the pairs each time).
    pair_skipping: PairSkipping,
    skin_pays: bool,
    /// Whether this list's skin has had its first skipping evaluation; the lists in a row whose
    /// first one did not pay, and the lists built since the skin last tried.
    skin_probed: bool,
    skin_failures: u32,
    lists_since_probe: u32,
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
            pair_clearances: Vec::new(),
            clearances_measured: false,
            moved: Vec::new(),
            moved_slots: Vec::new(),
            pair_skipping: self.pair_skipping,
            skin_pays: true,
            skin_probed: false,
            skin_failures: 0,
            lists_since_probe: 0,
            models: self.models.clone(),
            gap_bound: self.gap_bound.clone(),
            pool: self.pool.clone(),
            last_checkpoint: None,
        }
    }
}

/// How the pair loops use the pair-level skin ([`PairClearances`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PairSkipping {
    /// Every listed pair tested at every step.
    Off,
    /// Skipped where the skin pays: off for the rest of a list's life once it skips less than
    /// the break-even share, and tried less often while it keeps not paying (a flowing bed).
    #[default]
    WherePays,
    /// Skipped wherever the bounds allow.
    Always,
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
            pair_clearances: Vec::new(),
            clearances_measured: false,
            moved: Vec::new(),
            moved_slots: Vec::new(),
            pair_skipping: PairSkipping::WherePays,
            skin_pays: true,
            skin_probed: false,
            skin_failures: 0,
            lists_since_probe: 0,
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
        // The clearances were measured against the old reach.
        self.clearances_measured = false;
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

    /// Whether the list must be rebuilt, given the particles' largest displacement since the
    /// build (`None`: the list belongs to other particles).
    fn needs_rebuild(&self, max_particle_move: Option<f64>) -> bool {
        let s = &self.state;
        let Some(max_p) = max_particle_move else { return true };
        if s.reference_wall_displacements.len() != s.bodies.len() {
            return true;
        }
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
        self.clearances_measured = false;
        // The skin tries every list while it pays, and backs off while it does not.
        self.lists_since_probe = self.lists_since_probe.saturating_add(1);
        self.skin_pays = match self.pair_skipping {
            PairSkipping::Off => false,
            PairSkipping::WherePays => self.lists_since_probe >= 1 << self.skin_failures.min(6),
            PairSkipping::Always => true,
        };
        if self.skin_pays {
            self.lists_since_probe = 0;
            self.skin_probed = false;
        }
        self.moved.clear();
        self.moved.resize(s.particles.len(), 0.0);
        s.pairs.rebuild(&s.domain, &s.particles, gap, s.settings.skin, stride);
        rebuild_wall_contacts(s, gap, stride);
        s.reference_positions.clone_from(&s.particles.position);
        s.reference_wall_displacements = s.bodies.iter().map(|b| b.displacement).collect();
        s.rebuilds += 1;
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

    /// The largest overlap of a particle pair over the smaller radius (0 without contacts): how
    /// far the stiffest force chain is from the blow-up check's limit.
    pub fn max_overlap_fraction(&self) -> f64 {
        let s = &self.state;
        let p = &s.particles;
        let mut worst: f64 = 0.0;
        for (n, [i, j]) in s.pairs.particle_pairs().enumerate() {
            if s.pair_active.get(n).copied().unwrap_or(false) {
                let d = s.domain.minimum_image(p.position[i] - p.position[j]).norm();
                worst = worst.max((p.radius[i] + p.radius[j] - d) / p.radius[i].min(p.radius[j]));
            }
        }
        worst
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

    /// Whether the pair loops skip the listed pairs known to be out of reach without testing
    /// their distance (the pair-level skin of [`PairClearances`]); [`PairSkipping::WherePays`]
    /// by default. The same bits whichever (a skipped pair is one its test would reject), so
    /// the others serve to measure and to test it. Not saved in checkpoints.
    pub fn set_pair_skipping(&mut self, skipping: PairSkipping) {
        self.pair_skipping = skipping;
        self.skin_pays = skipping != PairSkipping::Off;
        self.clearances_measured = false;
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
