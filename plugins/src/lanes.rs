//! The Hertz-Mindlin kernel (hertz + tsuji + mindlin, no rolling) evaluated several contacts at
//! a time, so the compiler turns its arithmetic into vector instructions (8 contacts per
//! instruction with AVX-512, 4 with AVX2; [`simd_path`] says which this CPU runs).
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
//! the end of a run of pairs go through the scalar kernel.

// Lane loops index several arrays by the lane (the form the vectorizer turns into one vector
// instruction per line), and the comparisons are written as the scalar kernel writes them, NaN
// included.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

use crate::damping::{Tsuji, TSUJI_FACTOR};
use crate::hertz::Hertz;
use crate::jkr::{self, Jkr};
use crate::tangential::Mindlin;
use demcal_core::contact::batch::{evaluate_pairs_with, pair_kinematics, PairBatch, PairBody, PairPoint, PairResults};
use demcal_core::contact::{Composed, ContactKinematics, ContactLaw, ContactOutput, ContactSpec, NoRolling, NormalModel};
use demcal_core::material::PairProperties;
use demcal_core::math::Vec3;
use demcal_core::Result;
use std::f64::consts::PI;
use std::sync::Arc;

/// Contacts computed together.
pub const LANES: usize = 8;

type Scalar<N> = Composed<N, Tsuji, Mindlin, NoRolling>;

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

/// `normal` + tsuji + mindlin with the vectorized pair loop; everything else is the fused scalar
/// kernel's.
pub struct LanesLaw<N: LaneNormal> {
    scalar: Scalar<N>,
}

/// hertz + tsuji + mindlin in lanes.
pub type HertzMindlinLanes = LanesLaw<Hertz>;

impl<N: LaneNormal> LanesLaw<N> {
    pub fn new(spec: &ContactSpec, normal: N) -> Result<Self> {
        Ok(LanesLaw { scalar: Composed::fused(spec.clone(), Arc::new(normal), Arc::new(Tsuji), Arc::new(Mindlin), None)? })
    }
}

impl<N: LaneNormal> ContactLaw for LanesLaw<N> {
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
        pair_loop::<false, false, N>(&self.scalar, batch, results)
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
unsafe fn pair_loop_avx512<N: LaneNormal>(law: &Scalar<N>, batch: &PairBatch<'_>, results: &mut PairResults<'_>) {
    pair_loop::<true, true, N>(law, batch, results)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn pair_loop_avx2<N: LaneNormal>(law: &Scalar<N>, batch: &PairBatch<'_>, results: &mut PairResults<'_>) {
    pair_loop::<true, false, N>(law, batch, results)
}

impl LaneNormal for Hertz {
    fn history_slots(&self) -> usize {
        0
    }
    /// As [`Hertz`]'s `compute`.
    #[inline(always)]
    fn normal_lanes(&self, p: &PairProperties, input: &NormalIn, out: &mut NormalOut) {
        for l in 0..LANES {
            let overlap = input.overlap[l];
            let a = (input.r_star[l] * overlap).sqrt();
            out.contact[l] = overlap > 0.0;
            out.force[l] = 4.0 / 3.0 * p.e_star * a * overlap;
            out.contact_radius[l] = a;
            out.stiffness[l] = 2.0 * p.e_star * a;
            out.pull_off[l] = 0.0;
            out.history[l] = 0.0;
        }
    }
}

impl LaneNormal for Jkr {
    fn history_slots(&self) -> usize {
        self.hysteretic as usize
    }
    /// With `gamma = 0` JKR is Hertz through the scalar loop.
    fn in_lanes(&self) -> bool {
        self.gamma > 0.0
    }
    /// As [`Jkr`]'s `compute`: the bond of a hysteretic law, the cut-off at `-delta_c`, and
    /// [`jkr::solve_u`]'s Newton iteration run lane by lane until every lane has stopped where
    /// the scalar iteration stops. One cube root per lane: `cbrt(2 c R*) = 2 cbrt(c R* / 4)`
    /// exactly, the cube root being correctly rounded and the factors powers of two (tested).
    #[inline(always)]
    fn normal_lanes(&self, p: &PairProperties, input: &NormalIn, out: &mut NormalOut) {
        let c = jkr::coefficient(self.gamma, p.e_star);
        let adhesion = (PI * self.gamma * p.e_star).sqrt();
        let mut scaled = Lanes::ZERO;
        for l in 0..LANES {
            scaled[l] = 0.25 * c * input.r_star[l];
        }
        let u_critical = cube_roots(&scaled);
        let mut u = Lanes::ZERO;
        let mut done = [false; LANES];
        for l in 0..LANES {
            let (delta, r_star) = (input.overlap[l], input.r_star[l]);
            let bonded = !self.hysteretic | (delta > 0.0) | (input.history[l] != 0.0);
            let within = !(delta < -(0.75 * c * u_critical[l]));
            out.contact[l] = bonded & within;
            done[l] = !out.contact[l];
            u[l] = (2.0 * u_critical[l]).max((2.0 * r_star * delta.abs()).sqrt().sqrt());
        }
        for _ in 0..200 {
            for l in 0..LANES {
                let (delta, r_star) = (input.overlap[l], input.r_star[l]);
                let cr = c * r_star;
                let u2 = u[l] * u[l];
                let f = u2 * u2 - cr * u[l] - r_star * delta;
                let df = 4.0 * u2 * u[l] - cr;
                let next = u[l] - f / df;
                let stop = !(df > 0.0) | (f <= 0.0) | !(next < u[l]);
                u[l] = select(done[l] | stop, u[l], next);
                done[l] |= stop;
            }
            if done.iter().all(|d| *d) {
                break;
            }
        }
        for l in 0..LANES {
            let (delta, r_star) = (input.overlap[l], input.r_star[l]);
            let a = u[l] * u[l];
            out.force[l] = 4.0 * p.e_star * a * a * a / (3.0 * r_star) - 4.0 * adhesion * a * a.sqrt();
            out.contact_radius[l] = a;
            out.stiffness[l] = 2.0 * p.e_star * a;
            out.pull_off[l] = 3.0 * PI * self.gamma * r_star;
            out.history[l] = select(self.hysteretic, select(delta > 0.0, 1.0, input.history[l]), 0.0);
        }
    }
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
fn pair_loop<const AVX2: bool, const AVX512: bool, N: LaneNormal>(law: &Scalar<N>, batch: &PairBatch<'_>, results: &mut PairResults<'_>) {
    let stride = results.stride;
    assert!(stride >= law.normal().history_slots() + 3 && results.history.len() >= batch.pairs.len() * stride, "the law's history slots for every pair");
    assert!(results.outputs.as_ref().is_none_or(|o| o.len() >= batch.pairs.len()) && results.active.len() >= batch.pairs.len());
    let mut queue = Queue { n: [0; QUEUE], i: [0; QUEUE], j: [0; QUEUE], d: [[0.0; QUEUE]; 3], dist2: [0.0; QUEUE], len: 0 };
    let mut rejected = [0u32; BLOCK];
    for (b, block) in batch.pairs.chunks(BLOCK).enumerate() {
        let mut n_rejected = 0;
        let mut k0 = 0;
        #[cfg(target_arch = "x86_64")]
        if AVX512 {
            let axes = batch.images.periodic_axes();
            while k0 + 8 <= block.len() {
                let group: &[[u32; 2]; 8] = block[k0..k0 + 8].try_into().expect("eight pairs");
                let n0 = b * BLOCK + k0;
                // SAFETY: AVX512 is true only inside `pair_loop_avx512`; `enqueue_avx512` checks
                // the indices.
                let queued = unsafe { enqueue_avx512(batch, &axes, group, n0, &mut queue, &mut rejected, &mut n_rejected, results) };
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
            while k0 + 4 <= block.len() {
                let group: &[[u32; 2]; 4] = block[k0..k0 + 4].try_into().expect("four pairs");
                // SAFETY: AVX2 is true only inside `pair_loop_avx2`; `distances_avx2` checks the
                // indices.
                let (d, dist2, out_of_reach) = unsafe { distances_avx2(batch, &axes, group) };
                for l in 0..4 {
                    let n = b * BLOCK + k0 + l;
                    let out = (out_of_reach >> l) & 1 != 0;
                    queue.offer(n, group[l], [d[0][l], d[1][l], d[2][l]], dist2[l], out);
                    rejected[n_rejected] = n as u32;
                    n_rejected += needs_clearing(results, n, out) as usize;
                }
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
            evaluate_queue::<AVX2, N>(law, batch, results, &queue, start);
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
    let (pi, pj) = (&batch.points[pair[0] as usize], &batch.points[pair[1] as usize]);
    // Checked here, so the gather may index the bodies unchecked.
    assert!((pair[0].max(pair[1]) as usize) < batch.bodies.len());
    let d = batch.images.minimum_image(pi.position - pj.position);
    let dist2 = d.norm_squared();
    let reach = pi.radius + pj.radius + batch.gap_bound;
    let out_of_reach = dist2 > reach * reach;
    queue.offer(n, pair, [d.x, d.y, d.z], dist2, out_of_reach);
    rejected[*n_rejected] = n as u32;
    *n_rejected += needs_clearing(results, n, out_of_reach) as usize;
}

/// The distance test of the eight listed pairs `group` from pair `n0` in 512-bit registers,
/// each lane as [`enqueue_scalar`] does it: the pairs in reach appended to the queue and those
/// out of reach with a history to check to `rejected`, in pair order, by compressing stores.
/// Returns false, having changed nothing, when a separation lies beyond 3 L/2 on a periodic
/// axis (positions not wrapped): the caller then takes the scalar minimum image.
///
/// # Safety
/// The CPU has AVX2, FMA, AVX-512F and AVX-512VL.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
#[inline]
#[allow(clippy::too_many_arguments)]
unsafe fn enqueue_avx512(
    batch: &PairBatch<'_>,
    axes: &[Option<(f64, f64)>; 3],
    group: &[[u32; 2]; 8],
    n0: usize,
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
    let n = _mm256_add_epi32(_mm256_set1_epi32(n0 as i32), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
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
    let active = &mut results.active[n0..n0 + 8];
    let mut was_active: __mmask8 = 0;
    for (l, a) in active.iter_mut().enumerate() {
        was_active |= (std::mem::replace(a, false) as u8) << l;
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

type Lanes3 = [Lanes; 3];

/// `a` where `c`, else `b`: the bits of one or the other, blended without a branch. Written
/// as a branch, LLVM turned some of the lane loops' selects back into control flow and then
/// if-converted it with masked stores of whole rows of lanes, which AMD's Zen cores run
/// microcoded (18% of the AVX2 pair loop on a Zen 3).
#[inline(always)]
fn select(c: bool, a: f64, b: f64) -> f64 {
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
fn evaluate_queue<const AVX2: bool, N: LaneNormal>(law: &Scalar<N>, batch: &PairBatch<'_>, results: &mut PairResults<'_>, queue: &Queue, start: usize) {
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
    let (mut normal, mut v_t, mut rotated): (Lanes3, Lanes3, Lanes3) = ([Lanes::ZERO; 3], [Lanes::ZERO; 3], [Lanes::ZERO; 3]);
    let (mut overlap, mut r_star, mut m_star, mut lever_i, mut lever_j, mut v_n): (Lanes, Lanes, Lanes, Lanes, Lanes, Lanes) =
        (Lanes::ZERO, Lanes::ZERO, Lanes::ZERO, Lanes::ZERO, Lanes::ZERO, Lanes::ZERO);
    for l in 0..LANES {
        let (ri, rj, mi, mj) = (side_i.r[l], side_j.r[l], side_i.m[l], side_j.m[l]);
        let (vi, vj) = ([side_i.v[0][l], side_i.v[1][l], side_i.v[2][l]], [side_j.v[0][l], side_j.v[1][l], side_j.v[2][l]]);
        let (wi, wj) = ([side_i.w[0][l], side_i.w[1][l], side_i.w[2][l]], [side_j.w[0][l], side_j.w[1][l], side_j.w[2][l]]);
        let v = [h[0][l], h[1][l], h[2][l]];
        let d = [dd[0][l], dd[1][l], dd[2][l]];
        let dist = dist2[l].sqrt();
        let positive = dist > 0.0;
        let n = [select(positive, d[0] / dist, 0.0), select(positive, d[1] / dist, 0.0), select(positive, d[2] / dist, 1.0)];
        let delta = ri + rj - dist;
        m_star[l] = select(mj.is_infinite(), mi, select(mi.is_infinite(), mj, mi * mj / (mi + mj)));
        let (li, lj) = (ri - 0.5 * delta, rj - 0.5 * delta);
        let v_rel = [vi[0] - vj[0], vi[1] - vj[1], vi[2] - vj[2]];
        let vn = v_rel[0] * n[0] + v_rel[1] * n[1] + v_rel[2] * n[2];
        let spin = [wi[0] * li + wj[0] * lj, wi[1] * li + wj[1] * lj, wi[2] * li + wj[2] * lj];
        let spin_x_n = cross(spin, n);
        r_star[l] = ri * rj / (ri + rj);
        let mag2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
        let n_dot_v = n[0] * v[0] + n[1] * v[1] + n[2] * v[2];
        let proj = [v[0] - n[0] * n_dot_v, v[1] - n[1] * n_dot_v, v[2] - n[2] * n_dot_v];
        let pm2 = proj[0] * proj[0] + proj[1] * proj[1] + proj[2] * proj[2];
        let scale = (mag2 / pm2).sqrt();
        for a in 0..3 {
            normal[a][l] = n[a];
            v_t[a][l] = v_rel[a] - n[a] * vn - spin_x_n[a];
            rotated[a][l] = select(mag2 == 0.0, v[a], select(pm2 > 0.0, proj[a] * scale, 0.0));
        }
        overlap[l] = delta;
        lever_i[l] = li;
        lever_j[l] = lj;
        v_n[l] = vn;
    }
    // The normal part.
    let mut ns = NormalOut::default();
    law.normal().normal_lanes(p, &NormalIn { overlap, r_star, history: h_normal }, &mut ns);
    // Tsuji damping, the Mindlin spring (spring_dashpot) and the output (Composed::evaluate).
    let (mut force, mut torque_i, mut torque_j): (Lanes3, Lanes3, Lanes3) = ([Lanes::ZERO; 3], [Lanes::ZERO; 3], [Lanes::ZERO; 3]);
    let mut normal_force = Lanes::ZERO;
    for l in 0..LANES {
        let in_contact = ns.contact[l];
        let n = [normal[0][l], normal[1][l], normal[2][l]];
        let vt = [v_t[0][l], v_t[1][l], v_t[2][l]];
        let nf = ns.force[l] + -TSUJI_FACTOR * p.beta * (ns.stiffness[l].max(0.0) * m_star[l]).sqrt() * v_n[l];
        let limit_normal_force = (nf + 2.0 * ns.pull_off[l]).abs();
        let coulomb_limit = p.sliding_friction * limit_normal_force;
        let st = 8.0 * p.g_star * ns.contact_radius[l];
        let delta = [rotated[0][l] + vt[0] * dt, rotated[1][l] + vt[1] * dt, rotated[2][l] + vt[2] * dt];
        let eta = TSUJI_FACTOR * p.beta * (st.max(0.0) * m_star[l]).sqrt();
        let trial = [-st * delta[0] - eta * vt[0], -st * delta[1] - eta * vt[1], -st * delta[2] - eta * vt[2]];
        let magnitude = (trial[0] * trial[0] + trial[1] * trial[1] + trial[2] * trial[2]).sqrt();
        let slipping = magnitude > coulomb_limit;
        let ratio = select(magnitude > 0.0, coulomb_limit / magnitude, 0.0);
        let springy = st > 0.0;
        let mut f_t = [0.0; 3];
        for a in 0..3 {
            let capped = trial[a] * ratio;
            let slipped_delta = -(capped + eta * vt[a]) / st;
            f_t[a] = select(springy, select(slipping, capped, trial[a]), 0.0);
            h[a][l] = select(in_contact && springy, select(slipping, slipped_delta, delta[a]), 0.0);
        }
        h_normal[l] = select(in_contact, ns.history[l], 0.0);
        let n_cross_ft = cross(n, f_t);
        for a in 0..3 {
            force[a][l] = n[a] * nf + f_t[a];
            torque_i[a][l] = -lever_i[l] * n_cross_ft[a];
            torque_j[a][l] = -lever_j[l] * n_cross_ft[a];
        }
        normal_force[l] = nf;
    }
    // Scatter, in pair order.
    for l in 0..LANES {
        let n = queue.n[start + l] as usize;
        let pair = [queue.i[start + l], queue.j[start + l]];
        // SAFETY: as for the gather above.
        unsafe {
            if slots > 0 {
                *results.history.get_unchecked_mut(n * stride) = h_normal[l];
            }
            for a in 0..3 {
                *results.history.get_unchecked_mut(n * stride + slots + a) = h[a][l];
            }
        }
        let output = ns.contact[l].then(|| ContactOutput {
            force_i: Vec3::new(force[0][l], force[1][l], force[2][l]),
            torque_i: Vec3::new(torque_i[0][l], torque_i[1][l], torque_i[2][l]),
            torque_j: Vec3::new(torque_j[0][l], torque_j[1][l], torque_j[2][l]),
            normal_force: normal_force[l],
        });
        results.store(n, pair, output);
    }
}

/// Cube roots of `x`, lane by lane: the fast path of the correctly rounded cube root that
/// `f64::cbrt` is here (CORE-MATH's, as Rust's libm ports it, round to nearest) in branch-free
/// form, and `f64::cbrt` itself for the lanes that leave it (zero, subnormal, infinite or NaN
/// input, and the rare results near a rounding boundary). The same bits as `f64::cbrt` (tested).
#[inline(always)]
fn cube_roots(x: &Lanes) -> Lanes {
    let (mut root, slow) = cube_roots_fast(x);
    for l in 0..LANES {
        if slow[l] {
            root[l] = x[l].cbrt();
        }
    }
    root
}

/// The fast path of [`cube_roots`] and the lanes it does not decide.
#[inline(always)]
fn cube_roots_fast(x: &Lanes) -> (Lanes, [bool; LANES]) {
    const SIG_MASK: u64 = (1 << 52) - 1;
    const ESCALE_1: u64 = 0x3ff428a2f98d728b; // 2^(1/3)
    const ESCALE_2: u64 = 0x3ff965fea53d6e3d; // 2^(2/3)
    let c = [f64::from_bits(0x3fe1b0babccfef9c), f64::from_bits(0x3fe2c9a3e94d1da5), f64::from_bits(0xbfc4dc30b1a1ddba), f64::from_bits(0x3f97a8d3e4ec9b07)];
    let (u0, u1) = (f64::from_bits(0x3fd5555555555555), f64::from_bits(0x3fcc71c71c71c71c));
    let (tiny_75, ulp_52, half_ulp) = (f64::from_bits((1023 - 75) << 52), f64::from_bits((1023 - 52) << 52), f64::from_bits((1023 - 53) << 52));
    let mut root = Lanes::ZERO;
    let mut slow = [false; LANES];
    for l in 0..LANES {
        let hx = x[l].to_bits();
        let mant = hx & SIG_MASK;
        let sign = hx >> 63;
        let e0 = (hx >> 52) as u32 & 0x7ff;
        let special = ((e0 + 1) & 0x7ff) < 2;
        let e = e0.wrapping_add(3072);
        let cvt1 = mant | (0x3ff << 52);
        let (et, it) = (e / 3, e % 3);
        let zz = f64::from_bits((cvt1 + ((it as u64) << 52)) | (sign << 63));
        let escale = if it == 0 {
            1.0f64.to_bits()
        } else if it == 1 {
            ESCALE_1
        } else {
            ESCALE_2
        };
        let isc = f64::from_bits(escale | (sign << 63));
        let z = f64::from_bits(cvt1);
        let r = 1.0 / z;
        let scale = if it == 0 {
            1.0
        } else if it == 1 {
            0.5
        } else {
            0.25
        };
        let rr = r * if sign == 1 { -scale } else { scale };
        let z2 = z * z;
        let c0 = c[0] + z * c[1];
        let c2 = c[2] + z * c[3];
        let mut y = c0 + z2 * c2;
        let y2 = y * y;
        let h = y2 * (y * r) - 1.0;
        y -= (h * y) * (u0 - u1 * h);
        y *= isc;
        let y2 = y * y;
        let y2l = y.mul_add(y, -y2);
        let y3 = y2 * y;
        let y3l = y.mul_add(y2, -y3) + y * y2l;
        let h = ((y3 - zz) + y3l) * rr;
        let mut dy = h * (y * u0);
        let y1 = y - dy;
        dy = (y - y1) - dy;
        let ady = dy.abs();
        let near_half = (ady - half_ulp).abs() < tiny_75 || (ady - (ulp_52 + half_ulp)).abs() < tiny_75;
        let cvt3 = y1.to_bits().wrapping_add((et.wrapping_sub(342).wrapping_sub(1023) as u64) << 52);
        let m0 = cvt3 << 30;
        let near_boundary = (m0 ^ (m0 >> 63)) <= (1u64 << 30);
        root[l] = f64::from_bits(cvt3);
        slow[l] = special | near_half | near_boundary;
    }
    (root, slow)
}

/// nalgebra's cross product, component by component.
#[inline(always)]
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use demcal_core::contact::batch::{ForceSums, PeriodicImages};
    use demcal_core::contact::PartSpec;
    use demcal_core::domain::Domain;
    use demcal_core::material::tsuji_beta;
    use demcal_core::params::Params;
    use rand::{Rng, SeedableRng};

    const STRIDE: usize = 5;

    /// A random bed: overlapping, sliding and separated pairs, fixed particles, pairs across the
    /// periodic boundary, one pair with an unwrapped position, pairs spread over the tensile
    /// range of JKR (down to beyond its cut-off), bonded and unbonded, stale history on pairs out
    /// of reach and history slots the law does not own.
    struct Case {
        points: Vec<PairPoint>,
        bodies: Vec<PairBody>,
        pairs: Vec<[u32; 2]>,
        history: Vec<f64>,
        images: PeriodicImages,
        properties: PairProperties,
    }

    fn case(seed: u64, tensile_range: f64) -> Case {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let l = 0.006;
        let domain = Domain::new(Vec3::zeros(), Vec3::new(l, l, l), [true, true, false]);
        let n = 120;
        let mut points: Vec<PairPoint> = (0..n)
            .map(|_| PairPoint {
                position: Vec3::new(rng.gen::<f64>() * l, rng.gen::<f64>() * l, rng.gen::<f64>() * l),
                radius: 5e-4 + 2e-4 * rng.gen::<f64>(),
            })
            .collect();
        // Two coincident centres, and one position outside the box (the scalar minimum image's
        // fallback).
        points[1].position = points[0].position;
        points[2].position.x += 2.0 * l;
        // Pairs (k, k + 1) at gaps from touching to twice the tensile range.
        for k in (20..60).step_by(2) {
            let gap = tensile_range * 2.0 * rng.gen::<f64>() - 0.2 * tensile_range;
            let dir = Vec3::new(rng.gen::<f64>() - 0.5, rng.gen::<f64>() - 0.5, rng.gen::<f64>() - 0.5).normalize();
            points[k + 1].position = points[k].position + dir * (points[k].radius + points[k + 1].radius + gap);
        }
        let v = |rng: &mut rand_chacha::ChaCha8Rng, s: f64| Vec3::new(rng.gen::<f64>() - 0.5, rng.gen::<f64>() - 0.5, rng.gen::<f64>() - 0.5) * s;
        let bodies: Vec<PairBody> = (0..n)
            .map(|k| PairBody {
                velocity: v(&mut rng, 1.0),
                radius: points[k].radius,
                angular_velocity: v(&mut rng, 100.0),
                mass: if k % 17 == 3 { f64::INFINITY } else { 1000.0 * 4.0 / 3.0 * std::f64::consts::PI * points[k].radius.powi(3) },
            })
            .collect();
        let images = PeriodicImages::new(&domain);
        let mut pairs = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                let d = images.minimum_image(points[i].position - points[j].position);
                if d.norm() < points[i].radius + points[j].radius + 4e-4 || (i == 2 && j < 12) {
                    pairs.push(if rng.gen::<bool>() { [i as u32, j as u32] } else { [j as u32, i as u32] });
                }
            }
        }
        let history: Vec<f64> = (0..pairs.len() * STRIDE)
            .map(|k| match (k % STRIDE == 0, rng.gen::<f64>() < 0.6) {
                (true, bonded) => bonded as u8 as f64,
                (false, true) => (rng.gen::<f64>() - 0.5) * 2e-5,
                (false, false) => 0.0,
            })
            .collect();
        let restitution = 0.5;
        let properties = PairProperties { e_star: 1e7, g_star: 4e6, restitution, beta: tsuji_beta(restitution), sliding_friction: 0.3, rolling_friction: 0.0 };
        Case { points, bodies, pairs, history, images, properties }
    }

    struct Outcome {
        history: Vec<u64>,
        outputs: Vec<ContactOutput>,
        active: Vec<bool>,
        sums: Vec<Vec3>,
    }

    /// With `hint`, the engine vouches that the pairs flagged inactive have zero history (the
    /// flags are set so: every pair with history, and a third of the others).
    /// Without `record`, no outputs are passed (they keep their initial values).
    fn run(c: &Case, gap_bound: f64, (summing, hint, record): (bool, bool, bool), evaluate: impl Fn(&PairBatch<'_>, &mut PairResults<'_>)) -> Outcome {
        let n = c.pairs.len();
        let mut history = c.history.clone();
        let mut outputs = vec![ContactOutput { normal_force: 7.0, ..Default::default() }; n];
        let mut active: Vec<bool> = (0..n).map(|k| k % 3 == 0 || history[k * STRIDE..(k + 1) * STRIDE].iter().any(|x| *x != 0.0)).collect();
        let (mut force, mut torque) = (vec![Vec3::new(0.0, 0.0, -1e-5); c.bodies.len()], vec![Vec3::zeros(); c.bodies.len()]);
        let batch = PairBatch { points: &c.points, bodies: &c.bodies, pairs: &c.pairs, images: &c.images, gap_bound, properties: &c.properties, dt: 1e-6 };
        let mut results = PairResults {
            history: &mut history,
            stride: STRIDE,
            outputs: record.then_some(&mut outputs[..]),
            active: &mut active,
            inactive_history_is_zero: hint,
            sums: summing.then(|| ForceSums::new(&mut force, &mut torque)),
        };
        evaluate(&batch, &mut results);
        force.extend(torque);
        Outcome { history: history.iter().map(|x| x.to_bits()).collect(), outputs, active, sums: force }
    }

    fn spec(normal: &str) -> ContactSpec {
        let spec = |name: &str| PartSpec { name: name.into(), params: Params::default() };
        ContactSpec { normal: spec(normal), damping: spec("tsuji"), tangential: spec("mindlin"), rolling: None }
    }

    /// Every path of the lanes kernel against the scalar pair loop, bit for bit.
    fn check<N: LaneNormal>(law: &LanesLaw<N>, label: &str) {
        let r_max = 7e-4;
        let gap_bound = law.max_gap(&case(0, 0.0).properties, 0.5 * r_max);
        for seed in 0..4 {
            let c = case(seed, if gap_bound > 0.0 { gap_bound } else { 2e-6 });
            for (summing, hint, record) in [(true, true, true), (true, false, true), (true, true, false), (false, true, true), (false, false, true)] {
                let flags = (summing, hint, record);
                let reference = run(&c, gap_bound, flags, |b, r| evaluate_pairs_with(&law.scalar, b, r));
                let contacts = reference.active.iter().filter(|a| **a).count();
                assert!(contacts > 4 * LANES && contacts < c.pairs.len() - 20, "{label}, seed {seed}: {contacts} of {} pairs in contact", c.pairs.len());
                // Both branches of the Coulomb limit are taken: |F_t| at mu |F_n + 2 F_po| and below it.
                let (mut sliding, mut sticking, mut tensile) = (0, 0, 0);
                for (k, pair) in c.pairs.iter().enumerate().filter(|(k, _)| reference.active[*k] && record) {
                    let (pi, pj) = (&c.points[pair[0] as usize], &c.points[pair[1] as usize]);
                    let d = c.images.minimum_image(pi.position - pj.position);
                    tensile += (d.norm() > pi.radius + pj.radius) as usize;
                    let o = &reference.outputs[k];
                    let f_t = o.force_i - d.normalize() * o.normal_force;
                    let pull_off = if gap_bound > 0.0 { 3.0 * PI * 0.05 * pi.radius * pj.radius / (pi.radius + pj.radius) } else { 0.0 };
                    if f_t.norm() > 0.999 * c.properties.sliding_friction * (o.normal_force + 2.0 * pull_off).abs() {
                        sliding += 1;
                    } else {
                        sticking += 1;
                    }
                }
                assert!(!record || (sliding > LANES && sticking > LANES), "{label}, seed {seed}: {sliding} sliding, {sticking} sticking");
                if gap_bound > 0.0 && record {
                    assert!(tensile > 2, "{label}, seed {seed}: {tensile} pairs in contact at a gap");
                }
                let mut paths: Vec<(&str, Box<dyn Fn(&PairBatch<'_>, &mut PairResults<'_>)>)> =
                    vec![("portable", Box::new(|b: &PairBatch<'_>, r: &mut PairResults<'_>| pair_loop::<false, false, N>(&law.scalar, b, r)))];
                #[cfg(target_arch = "x86_64")]
                if widest_simd_path() != SimdPath::Portable {
                    paths.push(("avx2", Box::new(|b: &PairBatch<'_>, r: &mut PairResults<'_>| unsafe { pair_loop_avx2(&law.scalar, b, r) })));
                }
                #[cfg(target_arch = "x86_64")]
                if widest_simd_path() == SimdPath::Avx512 {
                    paths.push(("avx512", Box::new(|b: &PairBatch<'_>, r: &mut PairResults<'_>| unsafe { pair_loop_avx512(&law.scalar, b, r) })));
                }
                for (name, path) in paths {
                    let got = run(&c, gap_bound, flags, path);
                    let at = format!("{label}, seed {seed}, {name}, summing {summing}, hint {hint}, record {record}");
                    let first = got.history.iter().zip(&reference.history).position(|(a, b)| a != b);
                    assert_eq!(first, None, "{at}: history slot {first:?} differs");
                    assert_eq!(got.active, reference.active, "{at}: contacts");
                    if summing {
                        let bits = |v: &[Vec3]| v.iter().flat_map(|x| x.iter().map(|y| y.to_bits()).collect::<Vec<_>>()).collect::<Vec<_>>();
                        let first = bits(&got.sums).iter().zip(&bits(&reference.sums)).position(|(a, b)| a != b);
                        assert_eq!(first, None, "{at}: force and torque sums differ at component {first:?}");
                    }
                    // Bits, as a pair of two fixed spheres has infinite and NaN components.
                    let bits = |o: &ContactOutput| [o.force_i, o.torque_i, o.torque_j, Vec3::new(o.normal_force, 0.0, 0.0)].map(|v| v.map(f64::to_bits));
                    for k in 0..c.pairs.len() {
                        if !record {
                            assert_eq!(got.outputs[k].normal_force, 7.0, "{at}: output of pair {k} written");
                        } else if reference.active[k] {
                            assert_eq!(bits(&got.outputs[k]), bits(&reference.outputs[k]), "{at}: output of pair {k}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn hertz_lanes_give_the_scalar_kernel_bit_for_bit() {
        check(&LanesLaw::new(&spec("hertz"), Hertz).unwrap(), "hertz");
    }

    #[test]
    fn jkr_lanes_give_the_scalar_kernel_bit_for_bit() {
        for hysteretic in [true, false] {
            check(&LanesLaw::new(&spec("jkr"), Jkr { gamma: 0.05, hysteretic }).unwrap(), &format!("jkr, hysteretic {hysteretic}"));
        }
    }

    /// The identity the JKR lanes use for the Newton start: `cbrt(2 x) = 2 cbrt(x / 4)` with
    /// `x = c R*` (a correctly rounded cube root commutes with scaling by 8).
    #[test]
    fn one_cube_root_gives_both() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for _ in 0..200_000 {
            let c = 10f64.powf(-6.0 + 4.0 * rng.gen::<f64>());
            let r_star = 10f64.powf(-7.0 + 6.0 * rng.gen::<f64>());
            let cr = c * r_star;
            assert_eq!((2.0 * cr).cbrt().to_bits(), (2.0 * (0.25 * c * r_star).cbrt()).to_bits(), "c {c:e}, R* {r_star:e}");
        }
    }
    /// The lanes' cube root against `f64::cbrt`, bit for bit, over the whole range (and the
    /// special values that take the scalar path).
    #[test]
    fn lane_cube_roots_are_those_of_f64_cbrt() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let specials =
            [0.0, -0.0, f64::MIN_POSITIVE, 1e-310, -1e-320, 1.0, -1.0, 8.0, 27.0, f64::MAX, f64::INFINITY, f64::NEG_INFINITY, f64::NAN, 1e-200, -3.5];
        let mut x = Lanes::ZERO;
        let mut fast = 0;
        for k in 0..400_000 {
            for l in 0..LANES {
                x[l] = if k < 2 { specials[(k * LANES + l) % specials.len()] } else { f64::from_bits(rng.gen::<u64>()) };
                if k % 2 == 0 && k >= 2 {
                    // Mostly the magnitudes the JKR law meets.
                    x[l] = 10f64.powf(-12.0 + 6.0 * rng.gen::<f64>());
                }
            }
            let got = cube_roots(&x);
            fast += cube_roots_fast(&x).1.iter().filter(|s| !**s).count();
            for l in 0..LANES {
                let want = x[l].cbrt();
                assert!(got[l].to_bits() == want.to_bits() || (got[l].is_nan() && want.is_nan()), "cbrt({:e}) = {:e}, lanes {:e}", x[l], want, got[l]);
            }
        }
        // The fast path decides nearly every lane (the test would hold trivially otherwise).
        assert!(fast as f64 > 0.99 * (400_000 * LANES) as f64, "{fast} lanes on the fast path");
    }
}
