//! Time stepping: velocity-Verlet with the servos and the clumps' rigid-body update.

use super::*;

impl Simulation {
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

    pub(super) fn step_with<T: LawTable + ?Sized>(&mut self, laws: &T) -> Result<()> {
        let dt = self.state.settings.dt;
        if self.state.reference_positions.len() != self.state.particles.len() {
            // First step (or particles changed): forces at the current positions. The history
            // is restored so this evaluation does not advance the tangential springs twice.
            self.rebuild_and_sort_if_due();
            let w = self.state.wall_contacts.history.clone();
            self.evaluate_forces(laws, true, true);
            self.state.wall_contacts.history = w;
        }
        let t0 = std::time::Instant::now();
        let clumps0 = self.timings.clumps_s;
        let max_particle_move = self.kick_drift_and_track(dt);
        for b in &mut self.state.bodies {
            b.displacement += b.velocity * dt;
        }
        let t1 = std::time::Instant::now();
        if self.needs_rebuild(max_particle_move) {
            self.rebuild_and_sort_if_due();
        }
        self.timings.integrate_s += (t1 - t0).as_secs_f64() - (self.timings.clumps_s - clumps0);
        self.timings.neighbor_s += t1.elapsed().as_secs_f64();
        self.evaluate_forces(laws, false, true);
        let t2 = std::time::Instant::now();
        let clumps1 = self.timings.clumps_s;
        self.half_kick(dt, true);
        self.update_servos(dt);
        self.timings.integrate_s += t2.elapsed().as_secs_f64() - (self.timings.clumps_s - clumps1);
        self.timings.steps += 1;
        self.state.time += dt;
        self.state.step += 1;
        if self.state.step % self.state.settings.check_every.max(1) == 0 {
            self.check_health()?;
        }
        Ok(())
    }

    /// Half kick; `clump_members`: the members of clumps take their bodies' new velocities
    /// (not needed before a drift, which sets them).
    pub(super) fn half_kick(&mut self, dt: f64, clump_members: bool) {
        if !self.state.clumps.is_empty() {
            let t = std::time::Instant::now();
            crate::clump::half_kick(&mut self.state.clumps, &mut self.state.particles, dt, clump_members);
            self.timings.clumps_s += t.elapsed().as_secs_f64();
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

    /// The first half kick and the drift in one pass over the particles (clumps move as rigid
    /// bodies first), keeping each particle's largest displacement since the list was built
    /// (`moved`). Returns the largest displacement, or `None` where the list was built for other
    /// particles. The same arithmetic as [`Self::half_kick`] then a drift, particle by
    /// particle: one sweep of the particle arrays instead of three.
    fn kick_drift_and_track(&mut self, dt: f64) -> Option<f64> {
        if !self.state.clumps.is_empty() {
            let t = std::time::Instant::now();
            let domain = self.state.domain;
            // The drift right after sets every clump member's velocity from its body again.
            crate::clump::half_kick(&mut self.state.clumps, &mut self.state.particles, dt, false);
            crate::clump::drift(&mut self.state.clumps, &mut self.state.particles, &domain, dt);
            self.timings.clumps_s += t.elapsed().as_secs_f64();
        }
        let s = &mut self.state;
        let n = s.particles.len();
        let tracked = s.reference_positions.len() == n;
        self.moved.resize(n, 0.0);
        let domain = s.domain;
        let h = 0.5 * dt;
        let p = &mut s.particles;
        let (force, torque, mass, inertia) = (&p.force, &p.torque, &p.mass, &p.inertia);
        let (locked, fixed, clump) = (&p.rotation_locked, &p.fixed, &p.clump);
        let reference = &s.reference_positions;
        // In chunks, each a plain loop over slices: tight where a zip of a dozen parallel
        // producers per particle is not.
        const CHUNK: usize = 2048;
        let max2 = p
            .position
            .par_chunks_mut(CHUNK)
            .zip(p.velocity.par_chunks_mut(CHUNK))
            .zip(p.angular_velocity.par_chunks_mut(CHUNK))
            .zip(self.moved.par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(c, (((x, v), w), m))| {
                let r = c * CHUNK..c * CHUNK + x.len();
                let (f, t, mass, inertia) = (&force[r.clone()], &torque[r.clone()], &mass[r.clone()], &inertia[r.clone()]);
                let (locked, fixed, clump) = (&locked[r.clone()], &fixed[r.clone()], &clump[r.clone()]);
                for k in 0..x.len() {
                    if clump[k] != crate::particles::NO_CLUMP {
                        continue;
                    }
                    if !fixed[k] {
                        v[k] += f[k] * (h / mass[k]);
                    }
                    if !locked[k] {
                        w[k] += t[k] * (h / inertia[k]);
                    }
                    if !fixed[k] {
                        x[k] = domain.wrap(x[k] + v[k] * dt);
                    }
                }
                let mut max = 0.0f64;
                if tracked {
                    for ((x, r), m) in x.iter().zip(&reference[r]).zip(m.iter_mut()) {
                        let d2 = domain.minimum_image(x - r).norm_squared();
                        let now = PairClearances::moved(d2);
                        *m = if now > *m { now } else { *m };
                        max = max.max(d2);
                    }
                }
                max
            })
            .reduce(|| 0.0, f64::max);
        tracked.then(|| max2.sqrt())
    }

    pub(super) fn update_servos(&mut self, dt: f64) {
        for b in &mut self.state.bodies {
            if let WallMotion::Servo(servo) = &mut b.motion {
                b.velocity = servo.update(&b.force, dt);
            }
        }
    }
}

/// How the force loop reaches the law of material pair `k`: through the engine's trait
/// objects, or as one concrete type ([`Simulation::run_steps_static`]).
pub(super) trait LawTable: Sync {
    type Law: ContactLaw + ?Sized;
    /// The law of material pair `k`.
    fn law(&self, k: usize) -> &Self::Law;
}

impl LawTable for [Arc<dyn ContactLaw>] {
    type Law = dyn ContactLaw;
    #[inline]
    fn law(&self, k: usize) -> &dyn ContactLaw {
        &*self[k]
    }
}

/// Every material pair's law as the concrete type `L`.
pub(super) struct StaticLaws<'a, L>(Vec<&'a L>);

impl<L: ContactLaw> LawTable for StaticLaws<'_, L> {
    type Law = L;
    #[inline]
    fn law(&self, k: usize) -> &L {
        self.0[k]
    }
}
