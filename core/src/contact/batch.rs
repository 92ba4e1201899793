//! The pair loop's inner kernel: kinematics from two packed bodies, the quick reject on the
//! distance, and the law, over a run of listed pairs that share one contact law.
//!
//! [`ContactLaw::evaluate_pairs`] runs this kernel; its default method is monomorphized for
//! every law type, so for a fused kernel ([`super::Composed`] of concrete parts) the kinematics
//! and the four parts inline into one loop, with one virtual call per run of pairs instead of
//! one per pair. The numbers are those of [`ContactLaw::evaluate`] on the same kinematics,
//! bit for bit, whichever way the pairs are batched.
//!
//! A law may override [`ContactLaw::evaluate_pairs`] with a kernel of its own, as long as the
//! bits stay those of this loop: `demcal_plugins::lanes` computes Hertz-Mindlin and JKR-Mindlin
//! several contacts at a time in vector registers (with [`PeriodicImages::periodic_axes`] for
//! the distance test of several pairs). The particle data is packed for such kernels:
//! [`PairPoint`] (32 bytes) for the distance test, [`PairBody`] (one 64-byte cache line) for the
//! law.

use super::{ContactKinematics, ContactLaw, ContactOutput};
use crate::domain::Domain;
use crate::material::PairProperties;
use crate::math::Vec3;

/// What the distance test reads of a particle: 32 bytes, so one load holds it.
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(32))]
pub struct PairPoint {
    pub position: Vec3,
    pub radius: f64,
}

/// What the law reads of a particle in contact: one cache line, laid out as two groups of four
/// numbers (velocity and radius, angular velocity and mass) that a vectorized kernel loads
/// whole.
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(64))]
pub struct PairBody {
    pub velocity: Vec3,
    pub radius: f64,
    pub angular_velocity: Vec3,
    /// Infinite for a fixed particle.
    pub mass: f64,
}

/// The minimum image for separations of two wrapped positions (|d| < L on a periodic axis):
/// one compare per side, the same numbers as [`Domain::minimum_image`] there.
#[derive(Clone, Copy, Debug)]
pub struct PeriodicImages {
    length: [f64; 3],
    half: [f64; 3],
    periodic: [bool; 3],
    fallback: Domain,
}

impl PeriodicImages {
    pub fn new(domain: &Domain) -> Self {
        let l = domain.hi - domain.lo;
        PeriodicImages { length: [l.x, l.y, l.z], half: [0.5 * l.x, 0.5 * l.y, 0.5 * l.z], periodic: domain.periodic, fallback: *domain }
    }

    /// Half the box length and the box length of each periodic axis (`None` where the axis is
    /// not periodic), for kernels that apply the same minimum image to several pairs at once:
    /// `d - L` where `d > L/2`, `d + L` where `d < -L/2`, and [`PeriodicImages::minimum_image`]
    /// itself where `|d| > 3 L/2`.
    pub fn periodic_axes(&self) -> [Option<(f64, f64)>; 3] {
        std::array::from_fn(|a| self.periodic[a].then_some((self.half[a], self.length[a])))
    }

    #[inline(always)]
    pub fn minimum_image(&self, mut d: Vec3) -> Vec3 {
        for a in 0..3 {
            if self.periodic[a] {
                if d[a] > self.half[a] {
                    if d[a] > 3.0 * self.half[a] {
                        return self.fallback.minimum_image(d);
                    }
                    d[a] -= self.length[a];
                } else if d[a] < -self.half[a] {
                    if d[a] < -3.0 * self.half[a] {
                        return self.fallback.minimum_image(d);
                    }
                    d[a] += self.length[a];
                }
            }
        }
        d
    }
}

/// Kinematics of a pair from the two bodies and their minimum-image separation `d = x_i - x_j`
/// with `dist2 = |d|^2` (Eq. 4.4 and 4.6 for R* and m*).
#[inline(always)]
pub fn pair_kinematics(bi: &PairBody, bj: &PairBody, d: Vec3, dist2: f64, dt: f64) -> ContactKinematics {
    let dist = dist2.sqrt();
    let n = if dist > 0.0 { d / dist } else { Vec3::z() };
    let (ri, rj) = (bi.radius, bj.radius);
    let overlap = ri + rj - dist;
    let (mi, mj) = (bi.mass, bj.mass);
    let m_star = if mj.is_infinite() {
        mi
    } else if mi.is_infinite() {
        mj
    } else {
        mi * mj / (mi + mj)
    };
    let lever_i = ri - 0.5 * overlap;
    let lever_j = rj - 0.5 * overlap;
    let (wi, wj) = (bi.angular_velocity, bj.angular_velocity);
    let v_rel = bi.velocity - bj.velocity;
    let v_n = v_rel.dot(&n);
    let v_t = v_rel - n * v_n - (wi * lever_i + wj * lever_j).cross(&n);
    ContactKinematics {
        normal: n,
        overlap,
        r_star: ri * rj / (ri + rj),
        m_star,
        radius_i: ri,
        radius_j: rj,
        lever_i,
        lever_j,
        v_n,
        v_t,
        omega_i: wi,
        omega_j: wj,
        mass_i: mi,
        mass_j: mj,
        dt,
    }
}

/// A run of listed pairs that share one contact law and one material pair.
pub struct PairBatch<'a> {
    /// Positions and radii, indexed by particle.
    pub points: &'a [PairPoint],
    /// Velocities, radii and masses, indexed by particle.
    pub bodies: &'a [PairBody],
    pub pairs: &'a [[u32; 2]],
    pub images: &'a PeriodicImages,
    /// Beyond this gap (surface to surface) the law does not act: the pair is rejected on its
    /// distance before the kinematics are computed.
    pub gap_bound: f64,
    pub properties: &'a PairProperties,
    pub dt: f64,
}

/// A pair-level Verlet skin: what a pair loop knows of listed pairs out of reach without
/// reading their positions. `values[n]` bounds from below the square of a quarter of pair n's
/// distance less its reach, at its last distance test since the list was built
/// ([`PairClearances::bound`]); `moved[k]` bounds from above the square of the largest
/// displacement of the particle in slot `k` from its place at the build, over the steps since.
/// Pair `(i, j)` is out of reach now where its value exceeds both `moved[i]` and `moved[j]`:
/// each of the two has moved at most twice its largest displacement since the test, so the
/// distance has shrunk by at most four times the larger (the distance is a metric on the
/// periodic box too). Given only where `PairResults::inactive_history_is_zero` holds, so a pair
/// it skips is left as its test would leave it: out of contact, its history zero. With
/// `skipping` false nothing is skipped. A loop may ignore it, and should write the bound of
/// each pair it tests.
pub struct PairClearances<'a> {
    pub values: &'a mut [f32],
    pub moved: &'a [f32],
    pub skipping: bool,
    /// How many pairs the loop skipped (it adds to it).
    pub skipped: usize,
}

impl PairClearances<'_> {
    /// The margin [`PairClearances::bound`] takes off, relative to the distance plus the
    /// reach: far above the rounding of the two distance tests it stands between (about 1e-16
    /// relative).
    pub const MARGIN: f64 = 1e-9;

    /// The bound to store for a pair tested at `|d|^2 = dist2` against `reach`: `(c / 4)^2`
    /// for the distance less its reach less [`PairClearances::MARGIN`], `c`, one `f32` step
    /// below its nearest; negative where `c` is not positive (never skipped). Without
    /// branches: the pairs a loop tests come in no order a predictor could learn.
    #[inline(always)]
    pub fn bound(dist2: f64, reach: f64) -> f32 {
        let dist = dist2.sqrt();
        let c = (dist - reach) - Self::MARGIN * (dist + reach);
        let q = (0.25 * c) * (0.25 * c) * (1.0 - Self::MARGIN);
        let v = if c > 0.0 { q } else { -1.0 };
        // One step down: below `v` for a positive `v` (NaN for a zero, which skips nothing), a
        // negative number for a negative.
        f32::from_bits((v as f32).to_bits().wrapping_sub(1))
    }

    /// `moved` for a particle `sqrt(displacement2)` from its place at the build: the square,
    /// one `f32` step above its nearest.
    #[inline(always)]
    pub fn moved(displacement2: f64) -> f32 {
        f32::from_bits((displacement2 as f32).to_bits().wrapping_add(1))
    }

    /// Whether pair `n`, of the particles in slots `pair`, is known to be out of reach.
    #[inline(always)]
    pub fn skips(&self, n: usize, pair: [u32; 2]) -> bool {
        self.skipping && self.skips_at(self.values[n], pair)
    }

    /// [`PairClearances::skips`] for the value `value` of the pair `pair`, `skipping` taken as
    /// true (false where either number is NaN).
    #[inline(always)]
    pub fn skips_at(&self, value: f32, pair: [u32; 2]) -> bool {
        value > self.moved[pair[0] as usize] && value > self.moved[pair[1] as usize]
    }
}

/// Where a batch writes: `stride` history slots, one output and one flag per pair.
pub struct PairResults<'a> {
    pub history: &'a mut [f64],
    pub stride: usize,
    /// Written for the pairs in contact only: the output of a pair flagged inactive is stale,
    /// and every reader checks `active` first. `None` where no one reads them (the sums are
    /// given, and the engine records no outputs).
    pub outputs: Option<&'a mut [ContactOutput]>,
    pub active: &'a mut [bool],
    /// `active` holds, on entry, the flags of the previous evaluation of these same pairs, and
    /// every pair flagged inactive there has all-zero history: a pair out of reach then needs
    /// its history zeroed only where it was active. False where the engine cannot vouch for it
    /// (the first evaluation after a rebuild or a restore), and every history is checked.
    pub inactive_history_is_zero: bool,
    /// The per-particle sums (whole arrays, indexed by particle), added to in pair order as
    /// each pair in contact is evaluated. The engine always gives them (on several threads,
    /// each group of its schedule adds to its own particles); `None` leaves the sums to the
    /// caller, who reads the outputs.
    pub sums: Option<ForceSums<'a>>,
    /// The pairs known to be out of reach (see [`PairClearances`]); `None` where the engine
    /// keeps no such bounds.
    pub clearances: Option<PairClearances<'a>>,
}

impl PairResults<'_> {
    /// Writes the result of pair `n` (the particles `pair`): its output and contact flag, and,
    /// where `sums` is given, its force and torques added to both particles' sums.
    #[inline(always)]
    pub fn store(&mut self, n: usize, pair: [u32; 2], output: Option<ContactOutput>) {
        match output {
            Some(output) => {
                if let Some(outputs) = &mut self.outputs {
                    outputs[n] = output;
                }
                self.active[n] = true;
                if let Some(sums) = &mut self.sums {
                    sums.add_pair(pair, &output);
                }
            }
            None => self.active[n] = false,
        }
    }
}

/// Force and torque sums of every particle (whole arrays, indexed by particle). Several
/// threads may each hold one over the same arrays ([`ForceSums::shared`]) where they add to
/// disjoint particles: the engine's groups of pairs ([`crate::neighbor::PairSchedule`]).
pub struct ForceSums<'a> {
    force: *mut Vec3,
    torque: *mut Vec3,
    len: usize,
    _arrays: std::marker::PhantomData<&'a mut [Vec3]>,
}

impl<'a> ForceSums<'a> {
    pub fn new(force: &'a mut [Vec3], torque: &'a mut [Vec3]) -> Self {
        assert_eq!(force.len(), torque.len(), "a force and a torque per particle");
        ForceSums { force: force.as_mut_ptr(), torque: torque.as_mut_ptr(), len: force.len(), _arrays: std::marker::PhantomData }
    }

    /// Sums over the `len` forces and torques at `force` and `torque`.
    ///
    /// # Safety
    /// Both point to `len` valid elements for `'a`, which nothing reads or writes meanwhile but
    /// such sums, and no two sums used at the same time add to the same particle.
    pub unsafe fn shared(force: *mut Vec3, torque: *mut Vec3, len: usize) -> Self {
        ForceSums { force, torque, len, _arrays: std::marker::PhantomData }
    }

    /// The force and torque arrays and their length (for a law of a library, which adds to
    /// them under the contract of [`ForceSums::shared`]).
    pub fn raw_parts(&mut self) -> (*mut Vec3, *mut Vec3, usize) {
        (self.force, self.torque, self.len)
    }

    /// The same sums, borrowed for a shorter time.
    pub fn reborrow(&mut self) -> ForceSums<'_> {
        ForceSums { force: self.force, torque: self.torque, len: self.len, _arrays: std::marker::PhantomData }
    }

    /// Adds a pair's output to both particles' sums: its force and torque to `i`, minus its
    /// force and `torque_j` to `j`.
    #[inline(always)]
    pub fn add_pair(&mut self, pair: [u32; 2], output: &ContactOutput) {
        let (i, j) = (pair[0] as usize, pair[1] as usize);
        if i.max(j) >= self.len {
            pair_out_of_range(pair, self.len);
        }
        // SAFETY: in bounds (checked); the arrays are this value's to write for `'a` (`new`
        // borrows them, `shared` is promised them for the particles it is given).
        unsafe {
            *self.force.add(i) += output.force_i;
            *self.torque.add(i) += output.torque_i;
            *self.force.add(j) -= output.force_i;
            *self.torque.add(j) += output.torque_j;
        }
    }
}

#[cold]
#[inline(never)]
fn pair_out_of_range(pair: [u32; 2], len: usize) -> ! {
    panic!("pair {pair:?} of {len} particles")
}

/// The kinematics of one listed pair, or `None` when it is rejected on its distance (its
/// history then zeroed, unless `may_have_history` is false: then it is zero already).
#[inline(always)]
pub fn listed_pair_kinematics(batch: &PairBatch<'_>, pair: [u32; 2], history: &mut [f64], may_have_history: bool) -> Option<ContactKinematics> {
    let (pi, pj) = (&batch.points[pair[0] as usize], &batch.points[pair[1] as usize]);
    let d = batch.images.minimum_image(pi.position - pj.position);
    let dist2 = d.norm_squared();
    let reach = pi.radius + pj.radius + batch.gap_bound;
    if dist2 > reach * reach {
        if may_have_history && history.iter().any(|x| *x != 0.0) {
            history.iter_mut().for_each(|x| *x = 0.0);
        }
        return None;
    }
    Some(pair_kinematics(&batch.bodies[pair[0] as usize], &batch.bodies[pair[1] as usize], d, dist2, batch.dt))
}

/// One listed pair through `law`: rejected on its distance (see [`listed_pair_kinematics`]) or
/// evaluated.
#[inline(always)]
pub fn evaluate_listed_pair<L: ContactLaw + ?Sized>(
    law: &L,
    batch: &PairBatch<'_>,
    pair: [u32; 2],
    history: &mut [f64],
    may_have_history: bool,
) -> Option<ContactOutput> {
    let kin = listed_pair_kinematics(batch, pair, history, may_have_history)?;
    law.evaluate(&kin, batch.properties, history)
}

/// The loop [`ContactLaw::evaluate_pairs`] runs by default.
#[inline(always)]
pub fn evaluate_pairs_with<L: ContactLaw + ?Sized>(law: &L, batch: &PairBatch<'_>, results: &mut PairResults<'_>) {
    let stride = results.stride;
    for (n, pair) in batch.pairs.iter().enumerate() {
        if let Some(c) = results.clearances.as_mut().filter(|c| c.skips(n, *pair)) {
            c.skipped += 1;
            continue;
        }
        let h = &mut results.history[n * stride..(n + 1) * stride];
        let may_have_history = !results.inactive_history_is_zero || results.active[n];
        // `evaluate_listed_pair`, with the clearance of a pair out of reach kept.
        let (pi, pj) = (&batch.points[pair[0] as usize], &batch.points[pair[1] as usize]);
        let d = batch.images.minimum_image(pi.position - pj.position);
        let dist2 = d.norm_squared();
        let reach = pi.radius + pj.radius + batch.gap_bound;
        let out_of_reach = dist2 > reach * reach;
        if let Some(c) = &mut results.clearances {
            c.values[n] = if out_of_reach { PairClearances::bound(dist2, reach) } else { -1.0 };
        }
        let output = if out_of_reach {
            if may_have_history && h.iter().any(|x| *x != 0.0) {
                h.iter_mut().for_each(|x| *x = 0.0);
            }
            None
        } else {
            let kin = pair_kinematics(&batch.bodies[pair[0] as usize], &batch.bodies[pair[1] as usize], d, dist2, batch.dt);
            law.evaluate(&kin, batch.properties, h)
        };
        results.store(n, *pair, output);
    }
}
