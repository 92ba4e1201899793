//! Force evaluation: every pair and wall contact through the laws, summed in one fixed order.

use super::*;

impl Simulation {
    /// Kinematics of the pair contact `(i, j)`.
    #[inline]
    pub(super) fn pair_kinematics(s: &State, i: usize, j: usize) -> (ContactKinematics, Vec3) {
        let p = &s.particles;
        let d = s.domain.minimum_image(p.position[i] - p.position[j]);
        (pair_kinematics(&pair_body(p, i), &pair_body(p, j), d, d.norm_squared(), s.settings.dt), d)
    }

    /// Kinematics of the wall contact of particle `i` with primitive `k`; `None` if the
    /// primitive does not see the particle (past a cylinder's open end).
    #[inline]
    pub(super) fn wall_kinematics(s: &State, i: usize, k: usize) -> Option<(ContactKinematics, Vec3)> {
        Self::wall_kinematics_within(s, i, k, f64::INFINITY)
    }

    /// [`Simulation::wall_kinematics`] where the overlap is at least `-gap`; `None` also where
    /// the surfaces are further apart, found before the velocities are read (most pairs of a
    /// wall list are in reach but out of contact).
    #[inline]
    pub(super) fn wall_kinematics_within(s: &State, i: usize, k: usize, gap: f64) -> Option<(ContactKinematics, Vec3)> {
        let p = &s.particles;
        let prim = &s.primitives[k];
        let body = &s.bodies[prim.body];
        let origin = prim.origin + body.displacement;
        let r = s.domain.minimum_image(p.position[i] - origin);
        let sp = prim.shape.closest(&r)?;
        let n = sp.normal;
        let ri = p.radius[i];
        let overlap = ri - sp.distance;
        if overlap < -gap {
            return None;
        }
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
        self.evaluate_forces(&models[..], false, false)
    }

    /// [`Simulation::compute_forces`]; with `keep_pair_history` the pairs' history is left as
    /// it was (each chunk of pairs restores its own, so no copy of the whole history is made).
    /// `in_step`: the positions are a step's, measured by the rebuild check, so the pair loops
    /// may skip on and renew the clearances ([`PairClearances`]); elsewhere (a caller may have
    /// moved particles since) they neither skip nor keep what they measure.
    pub(super) fn evaluate_forces<T: LawTable + ?Sized>(&mut self, models: &T, keep_pair_history: bool, in_step: bool) {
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
        // Off, the loops neither skip nor keep bounds (what a loop without the skin does); also
        // off for the rest of a list's life once it skips too few to pay for itself.
        let keep_clearances = self.pair_skipping != PairSkipping::Off && self.skin_pays;
        // The pair-level skin: bounds kept from the tests since the build, where this list's
        // every bound was measured at a step's positions (else all unknown, and all tested).
        // Where the skin is off the array is only sliced with the list, never read or filled.
        let mut clearances = std::mem::take(&mut self.pair_clearances);
        if keep_clearances && (!self.clearances_measured || clearances.len() != npairs) {
            clearances.clear();
        }
        clearances.resize(npairs, f32::NEG_INFINITY);
        let skipped = std::sync::atomic::AtomicUsize::new(0);
        let skipping = keep_clearances && in_step && inactive_history_is_zero && self.moved.len() == s.particles.len();
        let mut moved_slots = std::mem::take(&mut self.moved_slots);
        moved_slots.resize(if skipping { s.particles.len() } else { 0 }, 0.0);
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
            if skipping {
                let moved = &self.moved;
                moved_slots.par_iter_mut().enumerate().with_min_len(4096).for_each(|(k, m)| *m = moved[particle_in(k)]);
            }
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
            let (bodies, points, moved_slots) = (&bodies[..], &points[..], &moved_slots[..]);
            let images = PeriodicImages::new(&st.domain);
            let dt = st.settings.dt;
            // Within a chunk of pairs, each run of pairs with the same material pair goes to
            // its law in one call (one run for a single material).
            let run_chunk =
                |pairs: &[[u32; 2]], h: &mut [f64], mut out: Option<&mut [ContactOutput]>, act: &mut [bool], clear: &mut [f32], mut sums: ForceSums<'_>| {
                    let saved_history = keep_pair_history.then(|| h.to_vec());
                    let material = |k: u32| st.particles.material[particle_in(k as usize)] as usize;
                    let model_of = |pair: &[u32; 2]| material(pair[0]) * nmat + material(pair[1]);
                    let mut start = 0;
                    while start < pairs.len() {
                        let k = model_of(&pairs[start]);
                        let end =
                            if nmat == 1 { pairs.len() } else { start + pairs[start..].iter().position(|p| model_of(p) != k).unwrap_or(pairs.len() - start) };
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
                            clearances: keep_clearances.then(|| PairClearances { values: &mut clear[start..end], moved: moved_slots, skipping, skipped: 0 }),
                        };
                        models.law(k).evaluate_pairs(&batch, &mut results);
                        if let Some(c) = &results.clearances {
                            skipped.fetch_add(c.skipped, std::sync::atomic::Ordering::Relaxed);
                        }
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
                let (mut h_rest, mut act_rest, mut clear_rest) = (&mut history[..], &mut active[..], &mut clearances[..]);
                let mut out_rest = (!outputs.is_empty()).then_some(&mut outputs[..]);
                for r in &ranges {
                    let (h, hr) = std::mem::take(&mut h_rest).split_at_mut(r.len() * stride);
                    let (a, ar) = std::mem::take(&mut act_rest).split_at_mut(r.len());
                    let (c, cr) = std::mem::take(&mut clear_rest).split_at_mut(r.len());
                    let (o, or) = match out_rest.take() {
                        Some(o) => {
                            let (o, or) = o.split_at_mut(r.len());
                            (Some(o), Some(or))
                        }
                        None => (None, None),
                    };
                    (h_rest, act_rest, clear_rest, out_rest) = (hr, ar, cr, or);
                    groups.push((&st.pairs.pairs()[r.clone()], h, o, a, c));
                }
            }
            let sums = SharedSums { force: pair_force.as_mut_ptr(), torque: pair_torque.as_mut_ptr(), len: pair_force.len() };
            let run_group = |(pairs, h, out, act, clear): &mut GroupSlices<'_>| {
                let mut out_chunks = out.as_deref_mut().map(|o| o.chunks_mut(PAIR_CHUNK));
                for (((pairs, h), act), clear) in
                    pairs.chunks(PAIR_CHUNK).zip(h.chunks_mut(PAIR_CHUNK * stride)).zip(act.chunks_mut(PAIR_CHUNK)).zip(clear.chunks_mut(PAIR_CHUNK))
                {
                    // SAFETY: the groups of one phase add to disjoint particles (the schedule
                    // holds for these pairs), one phase runs at a time, and `force` and `torque`
                    // are touched by nothing else until the phases are done.
                    let group_sums = unsafe { sums.get() };
                    run_chunk(pairs, h, out_chunks.as_mut().and_then(|c| c.next()), act, clear, group_sums);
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
        self.pair_clearances = clearances;
        self.moved_slots = moved_slots;
        self.clearances_measured = in_step && keep_clearances;
        let skipped = skipped.into_inner();
        self.timings.pairs_listed += npairs as u64;
        self.timings.pairs_skipped += skipped as u64;
        if skipping {
            let pays = skipped as f64 >= SKIN_BREAK_EVEN * npairs as f64;
            // The first skipping evaluation of a list decides how soon the next list probes.
            if !std::mem::replace(&mut self.skin_probed, true) {
                self.skin_failures = if pays { 0 } else { self.skin_failures + 1 };
            }
            self.skin_pays &= pays || self.pair_skipping == PairSkipping::Always;
        }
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
            let n_wall = st.wall_contacts.pairs.len();
            woutputs.clear();
            woutputs.resize(n_wall, None);
            wpoints.clear();
            wpoints.resize(n_wall, Vec3::zeros());
            // Chunk by chunk: the kinematics of each contact in reach, then each run of contacts
            // of one law in one call (`ContactLaw::evaluate_many`, vectorized where the law has
            // lanes), each contact computed as on its own.
            st.wall_contacts
                .pairs
                .par_chunks(WALL_CHUNK)
                .zip(whistory.par_chunks_mut(WALL_CHUNK * wstride))
                .zip(woutputs.par_chunks_mut(WALL_CHUNK).zip(wpoints.par_chunks_mut(WALL_CHUNK)))
                .for_each(|((pairs, h), (out, points))| {
                    let mut kins = Vec::with_capacity(pairs.len());
                    let mut at: Vec<(usize, usize)> = Vec::with_capacity(pairs.len());
                    for (c, pair) in pairs.iter().enumerate() {
                        let h = &mut h[c * wstride..(c + 1) * wstride];
                        let (i, kprim) = (pair[0] as usize, pair[1] as usize);
                        let prim = &st.primitives[kprim];
                        if !st.bodies[prim.body].enabled {
                            h.iter_mut().for_each(|x| *x = 0.0);
                            continue;
                        }
                        let k = st.particles.material[i] as usize * nmat + prim.material as usize;
                        // Out of sight of the primitive, or out of reach of the law: no contact.
                        let Some((kin, contact_point)) = Self::wall_kinematics_within(st, i, kprim, gap_bound[k]) else {
                            if h.iter().any(|x| *x != 0.0) {
                                h.iter_mut().for_each(|x| *x = 0.0);
                            }
                            continue;
                        };
                        kins.push(kin);
                        points[c] = contact_point;
                        at.push((c, k));
                    }
                    let mut histories = Vec::new();
                    let mut outcome = Vec::new();
                    let mut start = 0;
                    while start < at.len() {
                        let k = at[start].1;
                        let end = start + at[start..].iter().position(|e| e.1 != k).unwrap_or(at.len() - start);
                        histories.clear();
                        for &(c, _) in &at[start..end] {
                            histories.extend_from_slice(&h[c * wstride..(c + 1) * wstride]);
                        }
                        outcome.clear();
                        outcome.resize(end - start, None);
                        models.law(k).evaluate_many(&kins[start..end], st.materials.pair(k / nmat, k % nmat), &mut histories, wstride, &mut outcome);
                        for (e, &(c, _)) in at[start..end].iter().enumerate() {
                            h[c * wstride..(c + 1) * wstride].copy_from_slice(&histories[e * wstride..(e + 1) * wstride]);
                            out[c] = outcome[e];
                        }
                        start = end;
                    }
                });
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
        self.timings.wall_s += (t_sum - t_wall).as_secs_f64() + t_bodies.elapsed().as_secs_f64();
        if !s.clumps.is_empty() {
            let t_clumps = std::time::Instant::now();
            let g = s.settings.gravity;
            crate::clump::gather_forces(&mut s.clumps, &s.particles, g);
            self.timings.clumps_s += t_clumps.elapsed().as_secs_f64();
        }
    }
}

/// The pair loop's record of particle `i`.
#[inline(always)]
pub(super) fn pair_body(p: &Particles, i: usize) -> PairBody {
    PairBody { velocity: p.velocity[i], radius: p.radius[i], angular_velocity: p.angular_velocity[i], mass: effective_mass(p, i) }
}

/// Makes room for `len` elements in `v` with 1/16 head room when it has too little.
pub(super) fn reserve_for<T>(v: &mut Vec<T>, len: usize) {
    if v.capacity() < len {
        v.reserve_exact(len + len / 16 - v.len());
    }
}

/// The weight `m g` a particle's force sum starts from, with -0.0 made +0.0 (`x + 0.0`). Then
/// no partial sum is ever -0.0 (a sum is -0.0 only when both terms are), so adding the zero
/// output of a pair not in contact changes nothing, and one thread may skip it.
#[inline(always)]
pub(super) fn weight(gravity: Vec3, mass: f64) -> Vec3 {
    gravity * mass + Vec3::zeros()
}

/// Pairs per parallel work item of the pair loop.
pub(super) const PAIR_CHUNK: usize = 512;

/// Wall contacts per task of the wall loop.
const WALL_CHUNK: usize = 256;

/// A group of the pair list's schedule: its pairs and its slices of the history, the outputs
/// (where recorded) and the contact flags.
/// The share of listed pairs below which skipping costs more than it saves (see
/// [`PairClearances`]), the break-even of the settled throughput beds: skipping 45% of the
/// sphere bed's pairs saved 1% of a step, 89% of the capsule bed's 21%. Below it, the skin is off
/// until the list is rebuilt; after lists in a row where it did not pay from the start (a flowing
/// bed), it tries again every 2nd, 4th, ... up to every 64th list.
const SKIN_BREAK_EVEN: f64 = 0.5;

pub(super) type GroupSlices<'a> = (&'a [[u32; 2]], &'a mut [f64], Option<&'a mut [ContactOutput]>, &'a mut [bool], &'a mut [f32]);

/// The particles' force and torque arrays, for the groups of pairs that add to them from
/// several threads (each to its own particles, see [`ForceSums::shared`]).
pub(super) struct SharedSums {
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
pub(super) fn effective_mass(p: &Particles, i: usize) -> f64 {
    if p.fixed[i] {
        f64::INFINITY
    } else {
        p.mass[i]
    }
}
