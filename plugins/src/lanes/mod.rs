//! The pair loop that evaluates a law several contacts at a time, so the compiler turns its
//! arithmetic into vector instructions (8 contacts per instruction with AVX-512, 4 with AVX2;
//! [`simd_path`] says which this CPU runs). The laws' lane forms live beside their scalar forms
//! (`impl LaneNormal for Jkr` in `jkr.rs`, [`LaneDamping`] for Tsuji in `damping.rs`,
//! [`LaneTangential`] for Mindlin in `tangential.rs`); this module is the machinery: the lane
//! types, [`select`], the cube root the JKR lanes take, the queue and the AVX2 and AVX-512 pair
//! loop drivers. A combination of parts with lane forms is registered as a fused kernel by one
//! line in `fused.rs`.
//!
//! The pair loop tests the listed pairs' distances block by block and queues the pairs in
//! reach without a branch on the distance (the touching pairs of a bed follow no pattern a
//! branch predictor could learn). Each [`LANES`] queued contacts are gathered (with AVX2, four
//! bodies' cache lines loaded whole and transposed in registers), computed lane by lane in one
//! branch-free loop (each `if` a select) and written back in pair order. Every lane does the
//! operations [`Composed::evaluate`] does for that contact, in the same order: IEEE
//! arithmetic, the square root included, is correctly rounded whatever the vector width, and
//! Rust never fuses a multiply and an add, so the numbers are those of the scalar kernel bit
//! for bit (`tests/fused.rs` compares whole trajectories). The contacts left in the queue at
//! the end of a run of pairs go through the scalar kernel. Contacts the engine gives by their
//! kinematics (the wall contacts, `ContactLaw::evaluate_many`) take the same law stage,
//! [`LANES`] at a time.

// Lane loops index several arrays by the lane (the form the vectorizer turns into one vector
// instruction per line), and the comparisons are written as the scalar kernel writes them, NaN
// included.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

mod cbrt;

pub(crate) use cbrt::cube_roots;
use demcal_core::contact::batch::{evaluate_pairs_with, pair_kinematics, PairBatch, PairBody, PairClearances, PairPoint, PairResults};
use demcal_core::contact::{
    evaluate_each, Composed, ContactKinematics, ContactLaw, ContactOutput, ContactSpec, DampingModel, NoRolling, NormalModel, TangentialModel,
};
use demcal_core::material::PairProperties;
use demcal_core::math::Vec3;
use demcal_core::Result;
use std::sync::Arc;

/// Contacts computed together.
pub const LANES: usize = 8;

type Scalar<N, D, T> = Composed<N, D, T, NoRolling>;

/// The normal part of a law the lanes kernel computes, [`LANES`] contacts at a time, with the
/// operations of its [`NormalModel::compute`] in the same order.
pub trait LaneNormal: NormalModel + Sized + 'static {
    /// Its history slots (before the tangential spring's): 0 or 1.
    fn history_slots(&self) -> usize;
    /// Whether the lanes kernel computes this instance (otherwise the scalar pair loop runs).
    fn in_lanes(&self) -> bool {
        true
    }
    fn normal_lanes(&self, p: &PairProperties, input: &NormalIn, out: &mut NormalOut);
}

/// The dashpot of a law the lanes kernel computes, one lane at a time inside the kernel's
/// vectorized loop, with the operations of its [`DampingModel`] methods in the same order.
pub trait LaneDamping: DampingModel + Sized + 'static {
    /// [`DampingModel::normal_force`] from the normal stiffness `S_n`, `m*` and `v_n`.
    fn normal_force_lane(&self, p: &PairProperties, stiffness: f64, m_star: f64, v_n: f64) -> f64;
    /// [`DampingModel::tangential_coefficient`] from the tangential stiffness and `m*`.
    fn tangential_coefficient_lane(&self, p: &PairProperties, stiffness_t: f64, m_star: f64) -> f64;
}

/// What the tangential part reads in one lane.
pub struct TangentialLane {
    /// The stored spring turned into the tangent plane.
    pub spring: [f64; 3],
    /// Tangential relative velocity at the contact point.
    pub v_t: [f64; 3],
    pub dt: f64,
    pub m_star: f64,
    /// The normal part's contact radius and stiffness.
    pub contact_radius: f64,
    pub normal_stiffness: f64,
    /// `mu |F_n + 2 F_po|`.
    pub coulomb_limit: f64,
}

/// The tangential part of a law the lanes kernel computes, one lane at a time and branch-free,
/// with the operations of its [`TangentialModel::compute`] in the same order. Its history is
/// one tangent vector (3 slots).
pub trait LaneTangential: TangentialModel + Sized + 'static {
    /// The force on body i and the spring to store (kept where the pair stays in contact).
    fn tangential_lane<D: LaneDamping>(&self, p: &PairProperties, damping: &D, input: &TangentialLane) -> ([f64; 3], [f64; 3]);
}

/// What the normal part reads, lane by lane.
pub struct NormalIn {
    pub overlap: Lanes,
    pub r_star: Lanes,
    /// The normal part's history slot (0 without one).
    pub history: Lanes,
}

/// What the normal part computed, lane by lane ([`demcal_core::contact::NormalState`] and
/// whether the pair is in contact).
#[derive(Default)]
#[repr(C)]
pub struct NormalOut {
    pub force: Lanes,
    pub contact_radius: Lanes,
    pub stiffness: Lanes,
    pub pull_off: Lanes,
    /// The normal history slot after the step (where in contact).
    pub history: Lanes,
    pub contact: [bool; LANES],
}

/// `normal` + `damping` + `tangential` (no rolling) with the vectorized pair loop; everything
/// else is the fused scalar kernel's.
pub struct LanesLaw<N: LaneNormal, D: LaneDamping, T: LaneTangential> {
    scalar: Scalar<N, D, T>,
}

impl<N: LaneNormal, D: LaneDamping, T: LaneTangential> LanesLaw<N, D, T> {
    pub fn new(spec: &ContactSpec, normal: N, damping: D, tangential: T) -> Result<Self> {
        Ok(LanesLaw { scalar: Composed::fused(spec.clone(), Arc::new(normal), Arc::new(damping), Arc::new(tangential), None)? })
    }
}

impl<N: LaneNormal, D: LaneDamping, T: LaneTangential> ContactLaw for LanesLaw<N, D, T> {
    fn spec(&self) -> &ContactSpec {
        self.scalar.spec()
    }
    fn history_len(&self) -> usize {
        self.scalar.history_len()
    }
    fn max_gap(&self, pair: &PairProperties, r_star: f64) -> f64 {
        self.scalar.max_gap(pair, r_star)
    }
    fn evaluate(&self, kin: &ContactKinematics, pair: &PairProperties, history: &mut [f64]) -> Option<ContactOutput> {
        self.scalar.evaluate(kin, pair, history)
    }
    fn elastic_energy(&self, kin: &ContactKinematics, pair: &PairProperties, history: &[f64]) -> f64 {
        self.scalar.elastic_energy(kin, pair, history)
    }
    fn flip_history(&self, history: &mut [f64]) {
        self.scalar.flip_history(history)
    }
    fn is_fused(&self) -> bool {
        true
    }
    fn evaluate_pairs(&self, batch: &PairBatch<'_>, results: &mut PairResults<'_>) {
        if !self.scalar.normal().in_lanes() {
            return evaluate_pairs_with(&self.scalar, batch, results);
        }
        #[cfg(target_arch = "x86_64")]
        match simd_path() {
            // SAFETY: the CPU has the features each function is compiled for.
            SimdPath::Avx512 => return unsafe { pair_loop_avx512(&self.scalar, batch, results) },
            SimdPath::Avx2 => return unsafe { pair_loop_avx2(&self.scalar, batch, results) },
            SimdPath::Portable => {}
        }
        pair_loop::<false, false, N, D, T>(&self.scalar, batch, results)
    }
    fn evaluate_many(&self, kins: &[ContactKinematics], pair: &PairProperties, history: &mut [f64], stride: usize, out: &mut [Option<ContactOutput>]) {
        if !self.scalar.normal().in_lanes() {
            return evaluate_each(&self.scalar, kins, pair, history, stride, out);
        }
        #[cfg(target_arch = "x86_64")]
        match simd_path() {
            // SAFETY: the CPU has the features each function is compiled for.
            SimdPath::Avx512 => return unsafe { kinematics_loop_avx512(&self.scalar, kins, pair, history, stride, out) },
            SimdPath::Avx2 => return unsafe { kinematics_loop_avx2(&self.scalar, kins, pair, history, stride, out) },
            SimdPath::Portable => {}
        }
        kinematics_loop(&self.scalar, kins, pair, history, stride, out)
    }
}

/// The instruction set the lanes kernel runs with on this CPU; every path gives the same bits
/// (the unit tests compare each against the scalar kernel).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SimdPath {
    /// AVX-512F and VL: the [`LANES`] contacts in one 512-bit register per quantity, the
    /// distance test eight pairs at a time.
    Avx512,
    /// AVX2 and FMA: two 256-bit registers per quantity.
    Avx2,
    /// Whatever the compiler's baseline target gives.
    Portable,
}

impl SimdPath {
    pub fn name(self) -> &'static str {
        match self {
            SimdPath::Avx512 => "avx512",
            SimdPath::Avx2 => "avx2",
            SimdPath::Portable => "portable",
        }
    }
}

/// The path [`LanesLaw`] takes here: the widest the CPU has, capped by the environment variable
/// `DEMCAL_LANES` (`avx2` or `portable`; for comparisons, as MKL_ENABLE_INSTRUCTIONS caps MKL).
/// Read once per process.
pub fn simd_path() -> SimdPath {
    static PATH: std::sync::OnceLock<SimdPath> = std::sync::OnceLock::new();
    *PATH.get_or_init(|| {
        let widest = widest_simd_path();
        match std::env::var("DEMCAL_LANES").as_deref() {
            Ok("portable") => SimdPath::Portable,
            Ok("avx2") if widest == SimdPath::Avx512 => SimdPath::Avx2,
            _ => widest,
        }
    })
}

/// The widest path this CPU runs.
fn widest_simd_path() -> SimdPath {
    #[cfg(target_arch = "x86_64")]
    {
        let avx2 = std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma");
        if avx2 && std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("avx512vl") {
            return SimdPath::Avx512;
        }
        if avx2 {
            return SimdPath::Avx2;
        }
    }
    SimdPath::Portable
}

/// The pair loop with the 8-pair distance test, compiled with AVX-512 so that the lane loops use
/// 512-bit registers.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
unsafe fn pair_loop_avx512<N: LaneNormal, D: LaneDamping, T: LaneTangential>(law: &Scalar<N, D, T>, batch: &PairBatch<'_>, results: &mut PairResults<'_>) {
    pair_loop::<true, true, N, D, T>(law, batch, results)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn pair_loop_avx2<N: LaneNormal, D: LaneDamping, T: LaneTangential>(law: &Scalar<N, D, T>, batch: &PairBatch<'_>, results: &mut PairResults<'_>) {
    pair_loop::<true, false, N, D, T>(law, batch, results)
}

/// Listed pairs tested per block; the queue holds a block and the contacts left from the last.
const BLOCK: usize = 64;
const QUEUE: usize = BLOCK + LANES;

/// The queue of pairs in reach: index in the run, the two particles and the separation
/// `d = x_i - x_j`.
struct Queue {
    n: [u32; QUEUE],
    i: [u32; QUEUE],
    j: [u32; QUEUE],
    d: [[f64; QUEUE]; 3],
    dist2: [f64; QUEUE],
    len: usize,
}

impl Queue {
    /// Writes listed pair `n` at the end of the queue, keeping it only if it is in reach: a
    /// store either way rather than a branch on the distance.
    #[inline(always)]
    fn offer(&mut self, n: usize, pair: [u32; 2], d: [f64; 3], dist2: f64, out_of_reach: bool) {
        let q = self.len;
        self.n[q] = n as u32;
        self.i[q] = pair[0];
        self.j[q] = pair[1];
        for a in 0..3 {
            self.d[a][q] = d[a];
        }
        self.dist2[q] = dist2;
        self.len += !out_of_reach as usize;
    }

    /// Moves the entries from `start` on to the front.
    fn drop_front(&mut self, start: usize) {
        let len = self.len;
        self.n.copy_within(start..len, 0);
        self.i.copy_within(start..len, 0);
        self.j.copy_within(start..len, 0);
        for a in 0..3 {
            self.d[a].copy_within(start..len, 0);
        }
        self.dist2.copy_within(start..len, 0);
        self.len = len - start;
    }
}

/// The pair loop; `AVX2` chooses the gather and the 4-pair distance test (true only inside
/// [`pair_loop_avx2`] and [`pair_loop_avx512`]), `AVX512` the 8-pair distance test that queues
/// with compressing stores (true only inside [`pair_loop_avx512`]).
#[inline(always)]
fn pair_loop<const AVX2: bool, const AVX512: bool, N: LaneNormal, D: LaneDamping, T: LaneTangential>(
    law: &Scalar<N, D, T>,
    batch: &PairBatch<'_>,
    results: &mut PairResults<'_>,
) {
    let stride = results.stride;
    assert!(stride >= law.normal().history_slots() + 3 && results.history.len() >= batch.pairs.len() * stride, "the law's history slots for every pair");
    assert!(results.outputs.as_ref().is_none_or(|o| o.len() >= batch.pairs.len()) && results.active.len() >= batch.pairs.len());
    let mut queue = Queue { n: [0; QUEUE], i: [0; QUEUE], j: [0; QUEUE], d: [[0.0; QUEUE]; 3], dist2: [0.0; QUEUE], len: 0 };
    let mut rejected = [0u32; BLOCK];
    // The pairs of a block to test where clearances skip some (`pairs_to_test_avx512`, or
    // filtered one by one on the AVX2 path).
    #[cfg(target_arch = "x86_64")]
    let (mut numbers, mut tested) = ([0u32; BLOCK + 8], [[0u32; 2]; BLOCK + 8]);
    for (b, block) in batch.pairs.chunks(BLOCK).enumerate() {
        let mut n_rejected = 0;
        let mut k0 = 0;
        #[cfg(target_arch = "x86_64")]
        if AVX512 {
            let axes = batch.images.periodic_axes();
            let skipping = results.clearances.as_ref().is_some_and(|c| c.skipping);
            if skipping {
                // The pairs not known to be out of reach, by number and particles, in pair order.
                let c = results.clearances.as_mut().expect("clearances where skipping");
                // SAFETY: AVX512 is true only inside `pair_loop_avx512`; `pairs_to_test_avx512`
                // checks the indices.
                let kept = unsafe { pairs_to_test_avx512(c, block, b * BLOCK, &mut numbers, &mut tested) };
                c.skipped += block.len() - kept;
                let mut t = 0;
                while t + 8 <= kept {
                    let group: &[[u32; 2]; 8] = tested[t..t + 8].try_into().expect("eight pairs");
                    let ns: &[u32; 8] = numbers[t..t + 8].try_into().expect("eight pair numbers");
                    // SAFETY: as above; `enqueue_avx512` checks the indices.
                    let queued = unsafe { enqueue_avx512::<true>(batch, &axes, group, 0, ns, &mut queue, &mut rejected, &mut n_rejected, results) };
                    if !queued {
                        for l in 0..8 {
                            enqueue_scalar(batch, group[l], ns[l] as usize, &mut queue, &mut rejected, &mut n_rejected, results);
                        }
                    }
                    t += 8;
                }
                for l in t..kept {
                    enqueue_scalar(batch, tested[l], numbers[l] as usize, &mut queue, &mut rejected, &mut n_rejected, results);
                }
                k0 = block.len();
            }
            while k0 + 8 <= block.len() {
                let group: &[[u32; 2]; 8] = block[k0..k0 + 8].try_into().expect("eight pairs");
                let n0 = b * BLOCK + k0;
                // SAFETY: AVX512 is true only inside `pair_loop_avx512`; `enqueue_avx512` checks
                // the indices.
                let queued = unsafe { enqueue_avx512::<false>(batch, &axes, group, n0, &[0; 8], &mut queue, &mut rejected, &mut n_rejected, results) };
                if !queued {
                    for (l, pair) in group.iter().enumerate() {
                        enqueue_scalar(batch, *pair, n0 + l, &mut queue, &mut rejected, &mut n_rejected, results);
                    }
                }
                k0 += 8;
            }
        }
        #[cfg(target_arch = "x86_64")]
        if AVX2 && !AVX512 {
            let axes = batch.images.periodic_axes();
            if results.clearances.as_ref().is_some_and(|c| c.skipping) {
                // The pairs not known to be out of reach, by number and particles, in pair
                // order, then tested four at a time.
                let c = results.clearances.as_mut().expect("clearances where skipping");
                let mut kept = 0;
                for (l, pair) in block.iter().enumerate() {
                    let n = b * BLOCK + l;
                    numbers[kept] = n as u32;
                    tested[kept] = *pair;
                    kept += !c.skips(n, *pair) as usize;
                }
                c.skipped += block.len() - kept;
                let mut t = 0;
                while t + 4 <= kept {
                    let group: &[[u32; 2]; 4] = tested[t..t + 4].try_into().expect("four pairs");
                    let ns = std::array::from_fn(|l| numbers[t + l] as usize);
                    // SAFETY: AVX2 is true only inside `pair_loop_avx2`.
                    unsafe { enqueue_four_avx2(batch, &axes, group, ns, &mut queue, &mut rejected, &mut n_rejected, results) };
                    t += 4;
                }
                for l in t..kept {
                    enqueue_scalar(batch, tested[l], numbers[l] as usize, &mut queue, &mut rejected, &mut n_rejected, results);
                }
                k0 = block.len();
            }
            while k0 + 4 <= block.len() {
                let group: &[[u32; 2]; 4] = block[k0..k0 + 4].try_into().expect("four pairs");
                let n0 = b * BLOCK + k0;
                // SAFETY: AVX2 is true only inside `pair_loop_avx2`.
                unsafe { enqueue_four_avx2(batch, &axes, group, std::array::from_fn(|l| n0 + l), &mut queue, &mut rejected, &mut n_rejected, results) };
                k0 += 4;
            }
        }
        for (k, pair) in block.iter().enumerate().skip(k0) {
            enqueue_scalar(batch, *pair, b * BLOCK + k, &mut queue, &mut rejected, &mut n_rejected, results);
        }
        for &n in &rejected[..n_rejected] {
            let n = n as usize;
            let h = &mut results.history[n * stride..(n + 1) * stride];
            if h.iter().any(|x| *x != 0.0) {
                h.iter_mut().for_each(|x| *x = 0.0);
            }
        }
        let mut start = 0;
        while queue.len - start >= LANES {
            evaluate_queue::<AVX2, N, D, T>(law, batch, results, &queue, start);
            start += LANES;
        }
        queue.drop_front(start);
    }
    // The rest through the scalar kernel, in pair order.
    for q in 0..queue.len {
        let n = queue.n[q] as usize;
        let pair = batch.pairs[n];
        let (bi, bj) = (&batch.bodies[pair[0] as usize], &batch.bodies[pair[1] as usize]);
        let d = Vec3::new(queue.d[0][q], queue.d[1][q], queue.d[2][q]);
        let kin = pair_kinematics(bi, bj, d, queue.dist2[q], batch.dt);
        let output = law.evaluate(&kin, batch.properties, &mut results.history[n * stride..(n + 1) * stride]);
        results.store(n, pair, output);
    }
}

/// The distance test of listed pair `n` as [`demcal_core::contact::batch::evaluate_listed_pair`]
/// does it: queued when in reach, and listed in `rejected` when out of reach with a history to
/// check. Every pair is written to both lists; only one of the two grows.
#[inline(always)]
fn enqueue_scalar(
    batch: &PairBatch<'_>,
    pair: [u32; 2],
    n: usize,
    queue: &mut Queue,
    rejected: &mut [u32; BLOCK],
    n_rejected: &mut usize,
    results: &mut PairResults<'_>,
) {
    if let Some(c) = results.clearances.as_mut().filter(|c| c.skips(n, pair)) {
        c.skipped += 1;
        return;
    }
    let (pi, pj) = (&batch.points[pair[0] as usize], &batch.points[pair[1] as usize]);
    // Checked here, so the gather may index the bodies unchecked.
    assert!((pair[0].max(pair[1]) as usize) < batch.bodies.len());
    let d = batch.images.minimum_image(pi.position - pj.position);
    let dist2 = d.norm_squared();
    let reach = pi.radius + pj.radius + batch.gap_bound;
    let out_of_reach = dist2 > reach * reach;
    if let Some(c) = &mut results.clearances {
        c.values[n] = PairClearances::bound(dist2, reach);
    }
    queue.offer(n, pair, [d.x, d.y, d.z], dist2, out_of_reach);
    rejected[*n_rejected] = n as u32;
    *n_rejected += needs_clearing(results, n, out_of_reach) as usize;
}

/// The distance test of the four listed pairs `group`, numbered `ns`, in 256-bit registers,
/// each lane as [`enqueue_scalar`] does it, their clearances renewed.
///
/// # Safety
/// The CPU has AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn enqueue_four_avx2(
    batch: &PairBatch<'_>,
    axes: &[Option<(f64, f64)>; 3],
    group: &[[u32; 2]; 4],
    ns: [usize; 4],
    queue: &mut Queue,
    rejected: &mut [u32; BLOCK],
    n_rejected: &mut usize,
    results: &mut PairResults<'_>,
) {
    // SAFETY: the caller's; `distances_avx2` checks the indices.
    let (d, dist2, out_of_reach) = unsafe { distances_avx2(batch, axes, group) };
    for l in 0..4 {
        let n = ns[l];
        let out = (out_of_reach >> l) & 1 != 0;
        if let Some(c) = &mut results.clearances {
            let (pi, pj) = (&batch.points[group[l][0] as usize], &batch.points[group[l][1] as usize]);
            c.values[n] = PairClearances::bound(dist2[l], pi.radius + pj.radius + batch.gap_bound);
        }
        queue.offer(n, group[l], [d[0][l], d[1][l], d[2][l]], dist2[l], out);
        rejected[*n_rejected] = n as u32;
        *n_rejected += needs_clearing(results, n, out) as usize;
    }
}

/// Writes to `numbers` and `tested` the pairs of `block` (numbered from `n0`) that the
/// clearances do not know to be out of reach ([`PairClearances::skips`]), in pair order, and
/// returns how many: eight pairs per step, their particles' displacements gathered and compared
/// in 256-bit registers, the kept ones compressed in registers and stored whole (each array
/// has room for eight past the block).
///
/// # Safety
/// The CPU has AVX2, AVX-512F and AVX-512VL.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
#[inline]
unsafe fn pairs_to_test_avx512(
    c: &PairClearances<'_>,
    block: &[[u32; 2]],
    n0: usize,
    numbers: &mut [u32; BLOCK + 8],
    tested: &mut [[u32; 2]; BLOCK + 8],
) -> usize {
    use std::arch::x86_64::*;
    assert!(block.len() <= BLOCK && c.values.len() >= n0 + block.len());
    let limit = _mm256_set1_epi32(c.moved.len().min(i32::MAX as usize) as i32);
    let mut kept = 0;
    let mut k = 0;
    while k + 8 <= block.len() {
        let pairs = _mm512_loadu_si512(block.as_ptr().add(k) as *const _);
        let (i, j) = (_mm512_cvtepi64_epi32(pairs), _mm512_cvtepi64_epi32(_mm512_srli_epi64::<32>(pairs)));
        let outside = _mm256_cmpge_epu32_mask(i, limit) | _mm256_cmpge_epu32_mask(j, limit);
        assert!(outside == 0, "a listed pair indexes a particle beyond the {} displacements", c.moved.len());
        let (mi, mj) = (_mm256_i32gather_ps::<4>(c.moved.as_ptr(), i), _mm256_i32gather_ps::<4>(c.moved.as_ptr(), j));
        let value = _mm256_loadu_ps(c.values.as_ptr().add(n0 + k));
        // `skips_at`: above both (false where either is NaN).
        let skip = _mm256_cmp_ps_mask::<_CMP_GT_OQ>(value, mi) & _mm256_cmp_ps_mask::<_CMP_GT_OQ>(value, mj);
        let keep = !skip;
        let n = _mm256_add_epi32(_mm256_set1_epi32((n0 + k) as i32), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
        _mm256_storeu_si256(numbers.as_mut_ptr().add(kept) as *mut _, _mm256_maskz_compress_epi32(keep, n));
        _mm512_storeu_si512(tested.as_mut_ptr().add(kept) as *mut _, _mm512_maskz_compress_epi64(keep, pairs));
        kept += keep.count_ones() as usize;
        k += 8;
    }
    for (l, pair) in block.iter().enumerate().skip(k) {
        if !c.skips(n0 + l, *pair) {
            numbers[kept] = (n0 + l) as u32;
            tested[kept] = *pair;
            kept += 1;
        }
    }
    kept
}

/// The distance test of the eight listed pairs `group`, numbered `ns` in the run where
/// `NUMBERED` (else `n0` to `n0 + 7`), in 512-bit registers, each lane as [`enqueue_scalar`] does it: the pairs in reach appended to the
/// queue and those out of reach with a history to check to `rejected`, in pair order, each
/// compressed in a register and stored whole; their clearances renewed where kept. Returns
/// false, having changed nothing, when a separation lies beyond 3 L/2 on a periodic axis
/// (positions not wrapped): the caller then takes the scalar minimum image.
///
/// # Safety
/// The CPU has AVX2, FMA, AVX-512F and AVX-512VL.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
#[inline]
#[allow(clippy::too_many_arguments)]
unsafe fn enqueue_avx512<const NUMBERED: bool>(
    batch: &PairBatch<'_>,
    axes: &[Option<(f64, f64)>; 3],
    group: &[[u32; 2]; 8],
    n0: usize,
    ns: &[u32; 8],
    queue: &mut Queue,
    rejected: &mut [u32; BLOCK],
    n_rejected: &mut usize,
    results: &mut PairResults<'_>,
) -> bool {
    use std::arch::x86_64::*;
    const _: () = assert!(std::mem::size_of::<PairPoint>() == 32 && std::mem::align_of::<PairPoint>() == 32);
    let n_bodies = batch.bodies.len().min(batch.points.len());
    // Point k's component c is f64 number 4 k + c: the offsets fit an i32 below 2^29 points.
    assert!(n_bodies < 1 << 29, "the 8-pair distance test indexes fewer than 2^29 particles");
    let pairs = _mm512_loadu_si512(group.as_ptr() as *const _);
    let (i, j) = (_mm512_cvtepi64_epi32(pairs), _mm512_cvtepi64_epi32(_mm512_srli_epi64::<32>(pairs)));
    let limit = _mm256_set1_epi32(n_bodies as i32);
    let outside = _mm256_cmpge_epu32_mask(i, limit) | _mm256_cmpge_epu32_mask(j, limit);
    assert!(outside == 0, "a listed pair indexes a particle beyond the {n_bodies} there are");
    let base = batch.points.as_ptr() as *const f64;
    let (oi, oj) = (_mm256_slli_epi32::<2>(i), _mm256_slli_epi32::<2>(j));
    let xi: [__m512d; 4] = std::array::from_fn(|c| _mm512_i32gather_pd::<8>(oi, base.add(c) as *const _));
    let xj: [__m512d; 4] = std::array::from_fn(|c| _mm512_i32gather_pd::<8>(oj, base.add(c) as *const _));
    let mut d = [_mm512_sub_pd(xi[0], xj[0]), _mm512_sub_pd(xi[1], xj[1]), _mm512_sub_pd(xi[2], xj[2])];
    let mut far: __mmask8 = 0;
    for a in 0..3 {
        if let Some((half, length)) = axes[a] {
            let (h, l) = (_mm512_set1_pd(half), _mm512_set1_pd(length));
            let (h3, minus_h, minus_h3) = (_mm512_set1_pd(3.0 * half), _mm512_set1_pd(-half), _mm512_set1_pd(-(3.0 * half)));
            let above = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(d[a], h);
            let below = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(d[a], minus_h);
            far |= _mm512_cmp_pd_mask::<_CMP_GT_OQ>(d[a], h3) | _mm512_cmp_pd_mask::<_CMP_LT_OQ>(d[a], minus_h3);
            d[a] = _mm512_mask_sub_pd(d[a], above, d[a], l);
            d[a] = _mm512_mask_add_pd(d[a], below, d[a], l);
        }
    }
    if far != 0 {
        return false;
    }
    // nalgebra's norm_squared: (x x + y y) + z z.
    let dist2 = _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(d[0], d[0]), _mm512_mul_pd(d[1], d[1])), _mm512_mul_pd(d[2], d[2]));
    let reach = _mm512_add_pd(_mm512_add_pd(xi[3], xj[3]), _mm512_set1_pd(batch.gap_bound));
    let out_of_reach = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(dist2, _mm512_mul_pd(reach, reach));
    let in_reach = !out_of_reach;
    if let Some(c) = &mut results.clearances {
        // PairClearances::bound, eight lanes at once: (c / 4)^2 rounded down where c > 0, -1
        // elsewhere.
        let dist = _mm512_sqrt_pd(dist2);
        let margin = _mm512_mul_pd(_mm512_set1_pd(PairClearances::MARGIN), _mm512_add_pd(dist, reach));
        let clearance = _mm512_sub_pd(_mm512_sub_pd(dist, reach), margin);
        let quarter = _mm512_mul_pd(_mm512_set1_pd(0.25), clearance);
        let q = _mm512_mul_pd(_mm512_mul_pd(quarter, quarter), _mm512_set1_pd(1.0 - PairClearances::MARGIN));
        let positive = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(clearance, _mm512_setzero_pd());
        let bound = _mm512_mask_blend_pd(positive, _mm512_set1_pd(-1.0), q);
        let bound = _mm512_cvt_roundpd_ps::<{ _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC }>(bound);
        if NUMBERED {
            let bound: [f32; 8] = std::mem::transmute(bound);
            for l in 0..8 {
                c.values[ns[l] as usize] = bound[l];
            }
        } else {
            _mm256_storeu_ps(c.values[n0..n0 + 8].as_mut_ptr(), bound);
        }
    }
    let n = if NUMBERED {
        _mm256_loadu_si256(ns.as_ptr() as *const _)
    } else {
        _mm256_add_epi32(_mm256_set1_epi32(n0 as i32), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7))
    };
    let q = queue.len;
    _mm256_mask_compressstoreu_epi32(queue.n.as_mut_ptr().add(q) as *mut _, in_reach, n);
    _mm256_mask_compressstoreu_epi32(queue.i.as_mut_ptr().add(q) as *mut _, in_reach, i);
    _mm256_mask_compressstoreu_epi32(queue.j.as_mut_ptr().add(q) as *mut _, in_reach, j);
    for a in 0..3 {
        _mm512_mask_compressstoreu_pd(queue.d[a].as_mut_ptr().add(q) as *mut _, in_reach, d[a]);
    }
    _mm512_mask_compressstoreu_pd(queue.dist2.as_mut_ptr().add(q) as *mut _, in_reach, dist2);
    queue.len += in_reach.count_ones() as usize;
    // needs_clearing, eight lanes at once.
    let mut was_active: __mmask8 = 0;
    if NUMBERED {
        for (l, &k) in ns.iter().enumerate() {
            was_active |= (std::mem::replace(&mut results.active[k as usize], false) as u8) << l;
        }
    } else {
        for (l, a) in results.active[n0..n0 + 8].iter_mut().enumerate() {
            was_active |= (std::mem::replace(a, false) as u8) << l;
        }
    }
    let clear = out_of_reach & (was_active | if results.inactive_history_is_zero { 0 } else { 0xff });
    _mm256_mask_compressstoreu_epi32(rejected.as_mut_ptr().add(*n_rejected) as *mut _, clear, n);
    *n_rejected += clear.count_ones() as usize;
    true
}

/// The distance test of four pairs as [`demcal_core::contact::batch::evaluate_listed_pair`]
/// does it, in vector registers: the separations `d = x_i - x_j` (minimum image), `|d|^2` and a
/// bit per pair out of reach.
///
/// # Safety
/// The CPU has AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn distances_avx2(batch: &PairBatch<'_>, axes: &[Option<(f64, f64)>; 3], group: &[[u32; 2]; 4]) -> ([[f64; 4]; 3], [f64; 4], u32) {
    use std::arch::x86_64::*;
    const _: () = assert!(std::mem::size_of::<PairPoint>() == 32 && std::mem::align_of::<PairPoint>() == 32);
    let (points, n_bodies) = (batch.points, batch.bodies.len());
    let rows = |side: usize| {
        std::array::from_fn::<__m256d, 4, _>(|k| {
            let p = &points[group[k][side] as usize];
            assert!((group[k][side] as usize) < n_bodies);
            // PairPoint is repr(C): position (3), radius; 32-byte aligned.
            _mm256_load_pd(p as *const PairPoint as *const f64)
        })
    };
    let (ci, cj) = (transpose4(rows(0)), transpose4(rows(1)));
    let mut d = [_mm256_sub_pd(ci[0], cj[0]), _mm256_sub_pd(ci[1], cj[1]), _mm256_sub_pd(ci[2], cj[2])];
    let mut far = _mm256_setzero_pd();
    for a in 0..3 {
        if let Some((half, length)) = axes[a] {
            let (h, l) = (_mm256_set1_pd(half), _mm256_set1_pd(length));
            let (h3, minus_h, minus_h3) = (_mm256_set1_pd(3.0 * half), _mm256_set1_pd(-half), _mm256_set1_pd(-(3.0 * half)));
            let above = _mm256_cmp_pd(d[a], h, _CMP_GT_OQ);
            let below = _mm256_cmp_pd(d[a], minus_h, _CMP_LT_OQ);
            far = _mm256_or_pd(far, _mm256_or_pd(_mm256_cmp_pd(d[a], h3, _CMP_GT_OQ), _mm256_cmp_pd(d[a], minus_h3, _CMP_LT_OQ)));
            d[a] = _mm256_blendv_pd(d[a], _mm256_sub_pd(d[a], l), above);
            d[a] = _mm256_blendv_pd(d[a], _mm256_add_pd(d[a], l), below);
        }
    }
    let mut out = [[0.0; 4]; 3];
    for a in 0..3 {
        _mm256_storeu_pd(out[a].as_mut_ptr(), d[a]);
    }
    if _mm256_movemask_pd(far) != 0 {
        // A separation beyond 3 L/2 (positions not wrapped): the scalar minimum image.
        for k in 0..4 {
            let (pi, pj) = (&points[group[k][0] as usize], &points[group[k][1] as usize]);
            let dk = batch.images.minimum_image(pi.position - pj.position);
            for a in 0..3 {
                out[a][k] = dk[a];
            }
        }
        for a in 0..3 {
            d[a] = _mm256_loadu_pd(out[a].as_ptr());
        }
    }
    // nalgebra's norm_squared: (x x + y y) + z z.
    let dist2 = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(d[0], d[0]), _mm256_mul_pd(d[1], d[1])), _mm256_mul_pd(d[2], d[2]));
    let reach = _mm256_add_pd(_mm256_add_pd(ci[3], cj[3]), _mm256_set1_pd(batch.gap_bound));
    let out_of_reach = _mm256_movemask_pd(_mm256_cmp_pd(dist2, _mm256_mul_pd(reach, reach), _CMP_GT_OQ)) as u32;
    let mut dist2_out = [0.0; 4];
    _mm256_storeu_pd(dist2_out.as_mut_ptr(), dist2);
    (out, dist2_out, out_of_reach)
}

/// Columns of the 4 x 4 matrix whose rows are `r`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn transpose4(r: [std::arch::x86_64::__m256d; 4]) -> [std::arch::x86_64::__m256d; 4] {
    use std::arch::x86_64::*;
    let t0 = _mm256_unpacklo_pd(r[0], r[1]);
    let t1 = _mm256_unpackhi_pd(r[0], r[1]);
    let t2 = _mm256_unpacklo_pd(r[2], r[3]);
    let t3 = _mm256_unpackhi_pd(r[2], r[3]);
    [_mm256_permute2f128_pd(t0, t2, 0x20), _mm256_permute2f128_pd(t1, t3, 0x20), _mm256_permute2f128_pd(t0, t2, 0x31), _mm256_permute2f128_pd(t1, t3, 0x31)]
}

/// Marks pair `n` not in contact (a pair in reach is marked again when it is computed) and
/// says whether, out of reach, it needs its history checked: always where the engine does not
/// vouch that inactive pairs have zero history, and otherwise only where the pair was active
/// (its spring just broke).
#[inline(always)]
fn needs_clearing(results: &mut PairResults<'_>, n: usize, out_of_reach: bool) -> bool {
    let was_active = std::mem::replace(&mut results.active[n], false);
    out_of_reach & (was_active | !results.inactive_history_is_zero)
}

/// One number per lane, on a cache line of its own: a 512-bit load or store of it never spans
/// two lines, wherever the stack frame falls (a frame moved by 16 bytes had cost the kernel a
/// tenth of its time).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C, align(64))]
pub struct Lanes(pub [f64; LANES]);

impl Lanes {
    pub const ZERO: Lanes = Lanes([0.0; LANES]);
}

impl std::ops::Deref for Lanes {
    type Target = [f64; LANES];
    #[inline(always)]
    fn deref(&self) -> &[f64; LANES] {
        &self.0
    }
}

impl std::ops::DerefMut for Lanes {
    #[inline(always)]
    fn deref_mut(&mut self) -> &mut [f64; LANES] {
        &mut self.0
    }
}

pub type Lanes3 = [Lanes; 3];

/// `a` where `c`, else `b`: the bits of one or the other, blended without a branch. Written
/// as a branch, LLVM turned some of the lane loops' selects back into control flow and then
/// if-converted it with masked stores of whole rows of lanes, which AMD's Zen cores run
/// microcoded (18% of the AVX2 pair loop on a Zen 3).
#[inline(always)]
pub fn select(c: bool, a: f64, b: f64) -> f64 {
    let m = (c as u64).wrapping_neg();
    f64::from_bits((a.to_bits() & m) | (b.to_bits() & !m))
}

/// One side (i or j) of the queued contacts, lane by lane: [`PairBody`]'s two groups of four.
#[derive(Default)]
struct Side {
    v: Lanes3,
    r: Lanes,
    w: Lanes3,
    m: Lanes,
}

/// Reads the bodies `idx` into `side`, one field at a time.
#[inline(always)]
fn gather_scalar(bodies: &[PairBody], idx: &[u32], side: &mut Side) {
    for l in 0..LANES {
        // SAFETY: the indices were checked against `bodies.len()` when they were queued.
        let b = unsafe { bodies.get_unchecked(idx[l] as usize) };
        side.r[l] = b.radius;
        side.m[l] = b.mass;
        for a in 0..3 {
            side.v[a][l] = b.velocity[a];
            side.w[a][l] = b.angular_velocity[a];
        }
    }
}

/// Reads the bodies `idx` into `side`: each body's cache line as two vectors (velocity and
/// radius, angular velocity and mass), four bodies transposed in registers.
///
/// # Safety
/// The CPU has AVX2 and every index is below `bodies.len()`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn gather_avx2(bodies: &[PairBody], idx: &[u32], side: &mut Side) {
    use std::arch::x86_64::*;
    const _: () = assert!(std::mem::size_of::<PairBody>() == 64 && std::mem::align_of::<PairBody>() == 64 && LANES.is_multiple_of(4));
    let base = bodies.as_ptr() as *const f64;
    for g in (0..LANES).step_by(4) {
        // PairBody is repr(C): velocity (3), radius, angular velocity (3), mass; 64-byte aligned.
        let rows = |half: usize| std::array::from_fn::<__m256d, 4, _>(|k| _mm256_load_pd(base.add(idx[g + k] as usize * 8 + half * 4)));
        let lo = transpose4(rows(0));
        let hi = transpose4(rows(1));
        for a in 0..3 {
            _mm256_storeu_pd(side.v[a].as_mut_ptr().add(g), lo[a]);
            _mm256_storeu_pd(side.w[a].as_mut_ptr().add(g), hi[a]);
        }
        _mm256_storeu_pd(side.r.as_mut_ptr().add(g), lo[3]);
        _mm256_storeu_pd(side.m.as_mut_ptr().add(g), hi[3]);
    }
}

/// The `LANES` queued contacts from `start`: gathered, the law lane by lane (kinematics and the
/// rotation of the spring, the normal part, damping, spring and output), then the results in
/// pair order.
#[inline(always)]
fn evaluate_queue<const AVX2: bool, N: LaneNormal, D: LaneDamping, T: LaneTangential>(
    law: &Scalar<N, D, T>,
    batch: &PairBatch<'_>,
    results: &mut PairResults<'_>,
    queue: &Queue,
    start: usize,
) {
    let stride = results.stride;
    let slots = law.normal().history_slots();
    let p: &PairProperties = batch.properties;
    let dt = batch.dt;
    let (mut side_i, mut side_j) = (Side::default(), Side::default());
    let (idx_i, idx_j) = (&queue.i[start..start + LANES], &queue.j[start..start + LANES]);
    #[cfg(target_arch = "x86_64")]
    if AVX2 {
        // SAFETY: AVX2 is true only inside `pair_loop_avx2`, called where the CPU has it; the
        // indices were checked when they were queued.
        unsafe {
            gather_avx2(batch.bodies, idx_i, &mut side_i);
            gather_avx2(batch.bodies, idx_j, &mut side_j);
        }
    }
    if !AVX2 || cfg!(not(target_arch = "x86_64")) {
        gather_scalar(batch.bodies, idx_i, &mut side_i);
        gather_scalar(batch.bodies, idx_j, &mut side_j);
    }
    let mut h: Lanes3 = [Lanes::ZERO; 3];
    let mut h_normal = Lanes::ZERO;
    let (mut dd, mut dist2): (Lanes3, Lanes) = ([Lanes::ZERO; 3], Lanes::ZERO);
    for l in 0..LANES {
        let h0 = queue.n[start + l] as usize * stride;
        dist2[l] = queue.dist2[start + l];
        // SAFETY: `pair_loop` asserted `stride` (at least the normal slots and 3) slots for
        // every pair of the run.
        unsafe {
            if slots > 0 {
                h_normal[l] = *results.history.get_unchecked(h0);
            }
            for a in 0..3 {
                h[a][l] = *results.history.get_unchecked(h0 + slots + a);
                dd[a][l] = queue.d[a][start + l];
            }
        }
    }
    // Kinematics (pair_kinematics) and the spring turned into the tangent plane
    // (Composed::rotate_history).
    let mut k = LaneKinematics { h_normal, ..LaneKinematics::default() };
    for l in 0..LANES {
        let (ri, rj, mi, mj) = (side_i.r[l], side_j.r[l], side_i.m[l], side_j.m[l]);
        let (vi, vj) = ([side_i.v[0][l], side_i.v[1][l], side_i.v[2][l]], [side_j.v[0][l], side_j.v[1][l], side_j.v[2][l]]);
        let (wi, wj) = ([side_i.w[0][l], side_i.w[1][l], side_i.w[2][l]], [side_j.w[0][l], side_j.w[1][l], side_j.w[2][l]]);
        let d = [dd[0][l], dd[1][l], dd[2][l]];
        let dist = dist2[l].sqrt();
        let positive = dist > 0.0;
        let n = [select(positive, d[0] / dist, 0.0), select(positive, d[1] / dist, 0.0), select(positive, d[2] / dist, 1.0)];
        let delta = ri + rj - dist;
        k.m_star[l] = select(mj.is_infinite(), mi, select(mi.is_infinite(), mj, mi * mj / (mi + mj)));
        let (li, lj) = (ri - 0.5 * delta, rj - 0.5 * delta);
        let v_rel = [vi[0] - vj[0], vi[1] - vj[1], vi[2] - vj[2]];
        let vn = v_rel[0] * n[0] + v_rel[1] * n[1] + v_rel[2] * n[2];
        let spin = [wi[0] * li + wj[0] * lj, wi[1] * li + wj[1] * lj, wi[2] * li + wj[2] * lj];
        let spin_x_n = cross(spin, n);
        k.r_star[l] = ri * rj / (ri + rj);
        let rotated = rotate_spring(n, [h[0][l], h[1][l], h[2][l]]);
        for a in 0..3 {
            k.normal[a][l] = n[a];
            k.v_t[a][l] = v_rel[a] - n[a] * vn - spin_x_n[a];
            k.rotated[a][l] = rotated[a];
        }
        k.overlap[l] = delta;
        k.lever_i[l] = li;
        k.lever_j[l] = lj;
        k.v_n[l] = vn;
    }
    let r = law_lanes(law, p, dt, &k);
    // Scatter, in pair order.
    for l in 0..LANES {
        let n = queue.n[start + l] as usize;
        let pair = [queue.i[start + l], queue.j[start + l]];
        // SAFETY: as for the gather above.
        unsafe {
            if slots > 0 {
                *results.history.get_unchecked_mut(n * stride) = r.h_normal[l];
            }
            for a in 0..3 {
                *results.history.get_unchecked_mut(n * stride + slots + a) = r.h[a][l];
            }
        }
        results.store(n, pair, r.output(l));
    }
}

/// What a lane law reads of each contact's kinematics ([`ContactKinematics`]' fields the
/// normal part, the dashpot and the spring use), the stored spring already turned into the
/// tangent plane, and the normal part's history slot.
#[derive(Default)]
struct LaneKinematics {
    normal: Lanes3,
    v_t: Lanes3,
    rotated: Lanes3,
    overlap: Lanes,
    r_star: Lanes,
    m_star: Lanes,
    lever_i: Lanes,
    lever_j: Lanes,
    v_n: Lanes,
    h_normal: Lanes,
}

/// What a lane law gives each contact: its output (where in contact) and the history to store.
struct LaneResult {
    force: Lanes3,
    torque_i: Lanes3,
    torque_j: Lanes3,
    normal_force: Lanes,
    contact: [bool; LANES],
    h: Lanes3,
    h_normal: Lanes,
}

impl LaneResult {
    #[inline(always)]
    fn output(&self, l: usize) -> Option<ContactOutput> {
        self.contact[l].then(|| ContactOutput {
            force_i: Vec3::new(self.force[0][l], self.force[1][l], self.force[2][l]),
            torque_i: Vec3::new(self.torque_i[0][l], self.torque_i[1][l], self.torque_i[2][l]),
            torque_j: Vec3::new(self.torque_j[0][l], self.torque_j[1][l], self.torque_j[2][l]),
            normal_force: self.normal_force[l],
        })
    }
}

/// `Composed::rotate_history` of one stored spring `v` for the normal `n`, without a branch.
#[inline(always)]
fn rotate_spring(n: [f64; 3], v: [f64; 3]) -> [f64; 3] {
    let mag2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    let n_dot_v = n[0] * v[0] + n[1] * v[1] + n[2] * v[2];
    let proj = [v[0] - n[0] * n_dot_v, v[1] - n[1] * n_dot_v, v[2] - n[2] * n_dot_v];
    let pm2 = proj[0] * proj[0] + proj[1] * proj[1] + proj[2] * proj[2];
    let scale = (mag2 / pm2).sqrt();
    std::array::from_fn(|a| select(mag2 == 0.0, v[a], select(pm2 > 0.0, proj[a] * scale, 0.0)))
}

/// The law on [`LANES`] contacts from their kinematics, each lane as [`Composed::evaluate`]
/// computes it after turning the spring: the normal part, the dashpot, the tangential spring
/// and the output.
#[inline(always)]
fn law_lanes<N: LaneNormal, D: LaneDamping, T: LaneTangential>(law: &Scalar<N, D, T>, p: &PairProperties, dt: f64, k: &LaneKinematics) -> LaneResult {
    let mut ns = NormalOut::default();
    law.normal().normal_lanes(p, &NormalIn { overlap: k.overlap, r_star: k.r_star, history: k.h_normal }, &mut ns);
    let (damping, tangential) = (law.damping(), law.tangential());
    let mut r = LaneResult {
        force: [Lanes::ZERO; 3],
        torque_i: [Lanes::ZERO; 3],
        torque_j: [Lanes::ZERO; 3],
        normal_force: Lanes::ZERO,
        contact: ns.contact,
        h: [Lanes::ZERO; 3],
        h_normal: Lanes::ZERO,
    };
    for l in 0..LANES {
        let in_contact = ns.contact[l];
        let n = [k.normal[0][l], k.normal[1][l], k.normal[2][l]];
        let nf = ns.force[l] + damping.normal_force_lane(p, ns.stiffness[l], k.m_star[l], k.v_n[l]);
        let limit_normal_force = (nf + 2.0 * ns.pull_off[l]).abs();
        let input = TangentialLane {
            spring: [k.rotated[0][l], k.rotated[1][l], k.rotated[2][l]],
            v_t: [k.v_t[0][l], k.v_t[1][l], k.v_t[2][l]],
            dt,
            m_star: k.m_star[l],
            contact_radius: ns.contact_radius[l],
            normal_stiffness: ns.stiffness[l],
            coulomb_limit: p.sliding_friction * limit_normal_force,
        };
        let (f_t, spring) = tangential.tangential_lane(p, damping, &input);
        for a in 0..3 {
            r.h[a][l] = select(in_contact, spring[a], 0.0);
        }
        r.h_normal[l] = select(in_contact, ns.history[l], 0.0);
        let n_cross_ft = cross(n, f_t);
        for a in 0..3 {
            r.force[a][l] = n[a] * nf + f_t[a];
            r.torque_i[a][l] = -k.lever_i[l] * n_cross_ft[a];
            r.torque_j[a][l] = -k.lever_j[l] * n_cross_ft[a];
        }
        r.normal_force[l] = nf;
    }
    r
}

/// Contacts given by their kinematics (the wall contacts), [`LANES`] at a time through
/// [`law_lanes`], the rest through the scalar kernel: each as [`Composed::evaluate`] computes
/// it, contact `c` with the history `history[c * stride..]`.
#[inline(always)]
fn kinematics_loop<N: LaneNormal, D: LaneDamping, T: LaneTangential>(
    law: &Scalar<N, D, T>,
    kins: &[ContactKinematics],
    p: &PairProperties,
    history: &mut [f64],
    stride: usize,
    out: &mut [Option<ContactOutput>],
) {
    let slots = law.normal().history_slots();
    assert!(stride >= law.history_len() && law.history_len() == slots + 3, "the law's history slots for every contact");
    assert!(history.len() >= kins.len() * stride && out.len() >= kins.len());
    let mut c = 0;
    while c + LANES <= kins.len() {
        let group = &kins[c..c + LANES];
        let dt = group[0].dt;
        if group.iter().any(|kin| kin.dt.to_bits() != dt.to_bits()) {
            break;
        }
        let mut k = LaneKinematics::default();
        for l in 0..LANES {
            let (kin, h0) = (&group[l], (c + l) * stride);
            let n = [kin.normal.x, kin.normal.y, kin.normal.z];
            let rotated = rotate_spring(n, [history[h0 + slots], history[h0 + slots + 1], history[h0 + slots + 2]]);
            for a in 0..3 {
                k.normal[a][l] = n[a];
                k.v_t[a][l] = kin.v_t[a];
                k.rotated[a][l] = rotated[a];
            }
            k.overlap[l] = kin.overlap;
            k.r_star[l] = kin.r_star;
            k.m_star[l] = kin.m_star;
            k.lever_i[l] = kin.lever_i;
            k.lever_j[l] = kin.lever_j;
            k.v_n[l] = kin.v_n;
            k.h_normal[l] = if slots > 0 { history[h0] } else { 0.0 };
        }
        let r = law_lanes(law, p, dt, &k);
        for l in 0..LANES {
            let h0 = (c + l) * stride;
            if slots > 0 {
                history[h0] = r.h_normal[l];
            }
            for a in 0..3 {
                history[h0 + slots + a] = r.h[a][l];
            }
            out[c + l] = r.output(l);
        }
        c += LANES;
    }
    for (e, kin) in kins.iter().enumerate().skip(c) {
        out[e] = law.evaluate(kin, p, &mut history[e * stride..(e + 1) * stride]);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
unsafe fn kinematics_loop_avx512<N: LaneNormal, D: LaneDamping, T: LaneTangential>(
    law: &Scalar<N, D, T>,
    kins: &[ContactKinematics],
    p: &PairProperties,
    history: &mut [f64],
    stride: usize,
    out: &mut [Option<ContactOutput>],
) {
    kinematics_loop(law, kins, p, history, stride, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn kinematics_loop_avx2<N: LaneNormal, D: LaneDamping, T: LaneTangential>(
    law: &Scalar<N, D, T>,
    kins: &[ContactKinematics],
    p: &PairProperties,
    history: &mut [f64],
    stride: usize,
    out: &mut [Option<ContactOutput>],
) {
    kinematics_loop(law, kins, p, history, stride, out)
}

/// nalgebra's cross product, component by component.
#[inline(always)]
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

#[cfg(test)]
mod tests;
