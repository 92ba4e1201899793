//! The composed contact model.

use super::batch::{evaluate_pairs_with, listed_pair_kinematics, PairBatch, PairResults};
use super::*;
use crate::params::Params;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// A part by registered name with its validated parameters: what a checkpoint stores.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PartSpec {
    pub name: String,
    pub params: Params,
}

/// The names and parameters of a composed model, enough to rebuild it from the registry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContactSpec {
    pub normal: PartSpec,
    pub damping: PartSpec,
    pub tangential: PartSpec,
    pub rolling: Option<PartSpec>,
}

impl ContactSpec {
    /// `normal+damping+tangential[+rolling]`, as reported to users.
    pub fn label(&self) -> String {
        let mut s = format!("{}+{}+{}", self.normal.name, self.damping.name, self.tangential.name);
        if let Some(r) = &self.rolling {
            s.push('+');
            s.push_str(&r.name);
        }
        s
    }
}

/// Forces and torques of one evaluated contact (laid out as the C interface's
/// `ContactOutput`, so a library's pair law writes the engine's array).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[repr(C)]
pub struct ContactOutput {
    /// Force on body i (j receives the opposite).
    pub force_i: Vec3,
    pub torque_i: Vec3,
    pub torque_j: Vec3,
    /// Net normal force, positive repulsive. (The contact radius is not kept: one output is
    /// stored per listed pair, and 8 bytes a pair are 4% of the engine's memory.)
    pub normal_force: f64,
}

/// A complete pair law as the engine calls it, once per listed contact.
///
/// The engine holds `Arc<dyn ContactLaw>`: either [`ContactModel`] (parts chosen by name,
/// each called through its trait object once per run of contacts, in the staged pair loop) or
/// a [`Composed`] of concrete part types that a plugin crate registers as a [`FusedKernel`]
/// for a common combination, where the parts are inlined into one function per contact. Both
/// compute the same numbers in the same order, bit for bit.
pub trait ContactLaw: Send + Sync + std::any::Any {
    fn spec(&self) -> &ContactSpec;
    /// History slots per contact.
    fn history_len(&self) -> usize;
    /// The largest gap at which the law may act (see [`NormalModel::max_gap`]).
    fn max_gap(&self, pair: &PairProperties, r_star: f64) -> f64;
    /// Evaluates the contact. Returns `None` (and zeroes the history) when not in contact.
    fn evaluate(&self, kin: &ContactKinematics, pair: &PairProperties, history: &mut [f64]) -> Option<ContactOutput>;
    /// Elastic energy stored in the contact (normal plus tangential spring).
    fn elastic_energy(&self, kin: &ContactKinematics, pair: &PairProperties, history: &[f64]) -> f64;
    /// Transforms the history for the same contact seen with i and j exchanged.
    fn flip_history(&self, history: &mut [f64]);
    /// Whether this is a fused kernel (for reports and benchmarks).
    fn is_fused(&self) -> bool {
        false
    }
    /// Evaluates a run of listed pairs (see [`super::batch`]): the engine's pair loop, one
    /// virtual call per run. A law rarely overrides it: the default is monomorphized per law
    /// type, so the kinematics and [`ContactLaw::evaluate`] inline into it.
    fn evaluate_pairs(&self, batch: &PairBatch<'_>, results: &mut PairResults<'_>) {
        evaluate_pairs_with(self, batch, results)
    }
    /// Evaluates contacts given by their kinematics (the engine's wall contacts), each as
    /// [`ContactLaw::evaluate`] does: contact `c` reads and writes the history
    /// `history[c * stride..(c + 1) * stride]` and gives `out[c]`. A law with a vectorized kernel
    /// overrides it with the same numbers.
    fn evaluate_many(&self, kins: &[ContactKinematics], pair: &PairProperties, history: &mut [f64], stride: usize, out: &mut [Option<ContactOutput>]) {
        evaluate_each(self, kins, pair, history, stride, out)
    }
}

/// [`ContactLaw::evaluate_many`] one contact at a time.
#[inline]
pub fn evaluate_each<L: ContactLaw + ?Sized>(
    law: &L,
    kins: &[ContactKinematics],
    pair: &PairProperties,
    history: &mut [f64],
    stride: usize,
    out: &mut [Option<ContactOutput>],
) {
    for ((kin, h), o) in kins.iter().zip(history.chunks_mut(stride.max(1))).zip(out.iter_mut()) {
        *o = law.evaluate(kin, pair, h);
    }
}

/// A rolling part that never runs: the rolling type of a [`Composed`] without rolling.
#[derive(Debug, Default)]
pub struct NoRolling;

impl RollingModel for NoRolling {
    fn compute(&self, _: &RollingInput<'_>, _: &mut [f64]) -> (Vec3, Vec3) {
        (Vec3::zeros(), Vec3::zeros())
    }
}

/// Parts composed in the fixed order normal, damping, tangential, rolling. The part types are
/// trait objects ([`ContactModel`]) or concrete types (a fused kernel).
pub struct Composed<N: ?Sized, D: ?Sized, T: ?Sized, R: ?Sized> {
    spec: ContactSpec,
    normal: Arc<N>,
    damping: Arc<D>,
    tangential: Arc<T>,
    rolling: Option<Arc<R>>,
    /// Offsets of the tangent-vector history slots, across parts.
    tangent_vectors: Vec<usize>,
    /// (offset, kind) of every history slot group, across parts.
    layout: Vec<(usize, HistoryKind)>,
    tangential_offset: usize,
    rolling_offset: usize,
    history_len: usize,
    fused: bool,
}

/// Parts chosen by name, each called through its trait object.
pub type ContactModel = Composed<dyn NormalModel, dyn DampingModel, dyn TangentialModel, dyn RollingModel>;

impl<N: ?Sized, D: ?Sized, T: ?Sized, R: ?Sized> Clone for Composed<N, D, T, R> {
    fn clone(&self) -> Self {
        Composed {
            spec: self.spec.clone(),
            normal: self.normal.clone(),
            damping: self.damping.clone(),
            tangential: self.tangential.clone(),
            rolling: self.rolling.clone(),
            tangent_vectors: self.tangent_vectors.clone(),
            layout: self.layout.clone(),
            tangential_offset: self.tangential_offset,
            rolling_offset: self.rolling_offset,
            history_len: self.history_len,
            fused: self.fused,
        }
    }
}

impl<N: ?Sized, D: ?Sized, T: ?Sized, R: ?Sized> std::fmt::Debug for Composed<N, D, T, R> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ContactModel").field("spec", &self.spec.label()).field("history_len", &self.history_len).field("fused", &self.fused).finish()
    }
}

impl ContactModel {
    /// Composes the parts; checks their compatibility once.
    pub fn new(
        spec: ContactSpec,
        normal: Arc<dyn NormalModel>,
        damping: Arc<dyn DampingModel>,
        tangential: Arc<dyn TangentialModel>,
        rolling: Option<Arc<dyn RollingModel>>,
    ) -> Result<Self> {
        Composed::compose(spec, normal, damping, tangential, rolling, false)
    }
}

impl<N, D, T, R> Composed<N, D, T, R>
where
    N: NormalModel + AsNormal + ?Sized,
    D: DampingModel + AsDamping + ?Sized,
    T: TangentialModel + ?Sized,
    R: RollingModel + ?Sized,
{
    /// A fused kernel of concrete parts (see [`FusedKernel`]).
    pub fn fused(spec: ContactSpec, normal: Arc<N>, damping: Arc<D>, tangential: Arc<T>, rolling: Option<Arc<R>>) -> Result<Self>
    where
        N: Sized,
    {
        Composed::compose(spec, normal, damping, tangential, rolling, true)
    }

    fn compose(spec: ContactSpec, normal: Arc<N>, damping: Arc<D>, tangential: Arc<T>, rolling: Option<Arc<R>>, fused: bool) -> Result<Self> {
        damping.check_compatible(AsNormal::as_dyn(normal.as_ref()))?;
        let mut layout = Vec::new();
        let mut offset = 0;
        let mut push = |kinds: &[HistoryKind], layout: &mut Vec<(usize, HistoryKind)>| {
            let start = offset;
            for k in kinds {
                layout.push((offset, *k));
                offset += k.len();
            }
            start
        };
        push(normal.history_layout(), &mut layout);
        let tangential_offset = push(tangential.history_layout(), &mut layout);
        let rolling_offset = match &rolling {
            Some(r) => push(r.history_layout(), &mut layout),
            None => offset,
        };
        let tangent_vectors = layout.iter().filter(|(_, k)| *k == HistoryKind::TangentVector).map(|(o, _)| *o).collect();
        Ok(Composed { spec, normal, damping, tangential, rolling, tangent_vectors, layout, tangential_offset, rolling_offset, history_len: offset, fused })
    }
}

impl<N: ?Sized, D: ?Sized, T: ?Sized, R: ?Sized> Composed<N, D, T, R> {
    pub fn normal(&self) -> &N {
        self.normal.as_ref()
    }
    pub fn damping(&self) -> &D {
        self.damping.as_ref()
    }
    pub fn tangential(&self) -> &T {
        self.tangential.as_ref()
    }

    /// Projects every tangent-vector history slot into the plane normal to `n`, keeping its
    /// magnitude (the contact has rotated since the last step).
    #[inline(always)]
    fn rotate_history(&self, n: &Vec3, history: &mut [f64]) {
        for &off in &self.tangent_vectors {
            let v = Vec3::new(history[off], history[off + 1], history[off + 2]);
            let mag2 = v.norm_squared();
            if mag2 == 0.0 {
                continue;
            }
            let p = v - n * n.dot(&v);
            let pm2 = p.norm_squared();
            let w = if pm2 > 0.0 { p * (mag2 / pm2).sqrt() } else { Vec3::zeros() };
            history[off] = w.x;
            history[off + 1] = w.y;
            history[off + 2] = w.z;
        }
    }
}

impl<N, D, T, R> Composed<N, D, T, R>
where
    N: NormalModel + ?Sized,
    D: DampingModel + ?Sized,
    T: TangentialModel + ?Sized,
    R: RollingModel + ?Sized,
{
    /// Fills `pair.derived` with each part's constant of the pair (zero without a rolling
    /// part): what [`crate::simulation::Simulation`] does once per material pair.
    pub fn derive_pair_constants(&self, pair: &mut PairProperties) {
        let constants = [
            self.normal.derive_pair_constant(pair),
            self.damping.derive_pair_constant(pair),
            self.tangential.derive_pair_constant(pair),
            self.rolling.as_ref().map_or(0.0, |r| r.derive_pair_constant(pair)),
        ];
        pair.derived = constants;
    }
}

impl<N, D, T, R> ContactLaw for Composed<N, D, T, R>
where
    N: NormalModel + ?Sized + 'static,
    D: DampingModel + AsDamping + ?Sized + 'static,
    T: TangentialModel + ?Sized + 'static,
    R: RollingModel + ?Sized + 'static,
{
    fn spec(&self) -> &ContactSpec {
        &self.spec
    }
    fn history_len(&self) -> usize {
        self.history_len
    }
    fn max_gap(&self, pair: &PairProperties, r_star: f64) -> f64 {
        self.normal.max_gap(pair, r_star).max(0.0)
    }
    fn is_fused(&self) -> bool {
        self.fused
    }

    /// A fused kernel runs the default loop, the parts inlined per contact; parts behind trait
    /// objects run staged, one virtual call per part and run of contacts.
    fn evaluate_pairs(&self, batch: &PairBatch<'_>, results: &mut PairResults<'_>) {
        if self.fused {
            evaluate_pairs_with(self, batch, results)
        } else {
            self.evaluate_pairs_staged(batch, results)
        }
    }

    fn flip_history(&self, history: &mut [f64]) {
        flip_tangent_vectors(&self.tangent_vectors, history)
    }

    #[inline(always)]
    fn evaluate(&self, kin: &ContactKinematics, pair: &PairProperties, history: &mut [f64]) -> Option<ContactOutput> {
        debug_assert!(history.len() >= self.history_len);
        self.rotate_history(&kin.normal, history);
        let (h_normal, rest) = history.split_at_mut(self.tangential_offset);
        let Some(normal) = self.normal.compute(kin, pair, h_normal) else {
            history[..self.history_len].iter_mut().for_each(|h| *h = 0.0);
            return None;
        };
        let normal_force = normal.force + self.damping.normal_force(kin, pair, &normal);
        let limit_normal_force = (normal_force + 2.0 * normal.pull_off).abs();
        let (h_tan, h_roll) = rest.split_at_mut(self.rolling_offset - self.tangential_offset);
        let input = TangentialInput {
            kin,
            pair,
            normal: &normal,
            normal_force,
            coulomb_limit: pair.sliding_friction * limit_normal_force,
            damping: damping_object(&self.damping),
        };
        let f_t = self.tangential.compute(&input, h_tan);
        let n_cross_ft = kin.normal.cross(&f_t);
        let mut out =
            ContactOutput { force_i: kin.normal * normal_force + f_t, torque_i: -kin.lever_i * n_cross_ft, torque_j: -kin.lever_j * n_cross_ft, normal_force };
        if let Some(rolling) = &self.rolling {
            let input = RollingInput { kin, pair, normal: &normal, normal_force, limit_normal_force };
            let (ti, tj) = rolling.compute(&input, h_roll);
            out.torque_i += ti;
            out.torque_j += tj;
        }
        Some(out)
    }

    fn elastic_energy(&self, kin: &ContactKinematics, pair: &PairProperties, history: &[f64]) -> f64 {
        let (h_normal, rest) = history.split_at(self.tangential_offset);
        let mut h_copy = h_normal.to_vec();
        let Some(normal) = self.normal.compute(kin, pair, &mut h_copy) else { return 0.0 };
        let normal_force = normal.force + self.damping.normal_force(kin, pair, &normal);
        let input = TangentialInput {
            kin,
            pair,
            normal: &normal,
            normal_force,
            coulomb_limit: pair.sliding_friction * (normal_force + 2.0 * normal.pull_off).abs(),
            damping: damping_object(&self.damping),
        };
        self.normal.elastic_energy(kin, pair, h_normal) + self.tangential.elastic_energy(&input, &rest[..self.rolling_offset - self.tangential_offset])
    }
}

/// Contacts per run of the staged pair loop: their kinematics (168 bytes each) and the parts'
/// results stay in the first-level cache between the stages.
const RUN: usize = 64;

/// What the staged pair loop keeps of one run between its stages (kept per thread, so a call
/// allocates nothing).
struct RunScratch {
    kins: [ContactKinematics; RUN],
    index: [u32; RUN],
    states: [Option<NormalState>; RUN],
    normal: [NormalState; RUN],
    damping_force: [f64; RUN],
    normal_force: [f64; RUN],
    limit: [f64; RUN],
    coulomb: [f64; RUN],
    tangential: [Vec3; RUN],
    rolling: [(Vec3, Vec3); RUN],
}

impl RunScratch {
    fn new() -> Box<Self> {
        Box::new(RunScratch {
            kins: [ContactKinematics::default(); RUN],
            index: [0; RUN],
            states: [None; RUN],
            normal: [NormalState::default(); RUN],
            damping_force: [0.0; RUN],
            normal_force: [0.0; RUN],
            limit: [0.0; RUN],
            coulomb: [0.0; RUN],
            tangential: [Vec3::zeros(); RUN],
            rolling: [(Vec3::zeros(), Vec3::zeros()); RUN],
        })
    }
}

thread_local! {
    static RUN_SCRATCH: std::cell::RefCell<Box<RunScratch>> = std::cell::RefCell::new(RunScratch::new());
}

impl<N, D, T, R> Composed<N, D, T, R>
where
    N: NormalModel + ?Sized,
    D: DampingModel + AsDamping + ?Sized,
    T: TangentialModel + ?Sized,
    R: RollingModel + ?Sized,
{
    /// The pair loop in stages over runs of [`RUN`] listed pairs: the distance test and the
    /// kinematics of every pair of the run, then each part once for the whole run (its `_run`
    /// method), then the outputs. Each contact computes what [`ContactLaw::evaluate`] computes,
    /// in the same order, and the outputs are stored (and summed) in pair order: the bits are
    /// those of the default loop.
    fn evaluate_pairs_staged(&self, batch: &PairBatch<'_>, results: &mut PairResults<'_>) {
        RUN_SCRATCH.with(|scratch| match scratch.try_borrow_mut() {
            Ok(mut scratch) => self.staged_runs(batch, results, &mut scratch),
            // A part that runs a pair loop of its own inside this one: a scratch of its own.
            Err(_) => self.staged_runs(batch, results, &mut RunScratch::new()),
        })
    }

    fn staged_runs(&self, batch: &PairBatch<'_>, results: &mut PairResults<'_>, scratch: &mut RunScratch) {
        let stride = results.stride;
        let props = batch.properties;
        let RunScratch { kins, index, states, normal, damping_force, normal_force, limit, coulomb, tangential, rolling } = scratch;
        for (run, run_pairs) in batch.pairs.chunks(RUN).enumerate() {
            let mut m = 0;
            for (q, pair) in run_pairs.iter().enumerate() {
                let n = run * RUN + q;
                let h = &mut results.history[n * stride..(n + 1) * stride];
                let may_have_history = !results.inactive_history_is_zero || results.active[n];
                match listed_pair_kinematics(batch, *pair, h, may_have_history) {
                    None => results.store(n, *pair, None),
                    Some(kin) => {
                        self.rotate_history(&kin.normal, h);
                        kins[m] = kin;
                        index[m] = n as u32;
                        m += 1;
                    }
                }
            }
            if m == 0 {
                continue;
            }
            self.normal.compute_run(&kins[..m], props, &mut HistoryRun::new(results.history, stride, 0, self.tangential_offset, &index[..m]), &mut states[..m]);
            // The contacts out of contact leave the run (history zeroed); the rest keep their order.
            let mut live = 0;
            for k in 0..m {
                let n = index[k] as usize;
                match states[k] {
                    None => {
                        results.history[n * stride..n * stride + self.history_len].iter_mut().for_each(|h| *h = 0.0);
                        results.store(n, batch.pairs[n], None);
                    }
                    Some(state) => {
                        if live != k {
                            kins[live] = kins[k];
                            index[live] = index[k];
                        }
                        normal[live] = state;
                        live += 1;
                    }
                }
            }
            let (kins, index, normal) = (&kins[..live], &index[..live], &normal[..live]);
            self.damping.normal_force_run(kins, props, normal, &mut damping_force[..live]);
            for k in 0..live {
                normal_force[k] = normal[k].force + damping_force[k];
                limit[k] = (normal_force[k] + 2.0 * normal[k].pull_off).abs();
                coulomb[k] = props.sliding_friction * limit[k];
            }
            let tangential_run = TangentialRun {
                kins,
                pair: props,
                normal,
                normal_force: &normal_force[..live],
                coulomb_limit: &coulomb[..live],
                damping: damping_object(&self.damping),
            };
            let tangential_slots = self.rolling_offset - self.tangential_offset;
            self.tangential.compute_run(
                &tangential_run,
                &mut HistoryRun::new(results.history, stride, self.tangential_offset, tangential_slots, index),
                &mut tangential[..live],
            );
            if let Some(rolling_part) = &self.rolling {
                let rolling_run = RollingRun { kins, pair: props, normal, normal_force: &normal_force[..live], limit_normal_force: &limit[..live] };
                let rolling_slots = self.history_len - self.rolling_offset;
                rolling_part.compute_run(
                    &rolling_run,
                    &mut HistoryRun::new(results.history, stride, self.rolling_offset, rolling_slots, index),
                    &mut rolling[..live],
                );
            }
            for k in 0..live {
                let kin = &kins[k];
                let f_t = tangential[k];
                let n_cross_ft = kin.normal.cross(&f_t);
                let mut out = ContactOutput {
                    force_i: kin.normal * normal_force[k] + f_t,
                    torque_i: -kin.lever_i * n_cross_ft,
                    torque_j: -kin.lever_j * n_cross_ft,
                    normal_force: normal_force[k],
                };
                if self.rolling.is_some() {
                    let (ti, tj) = rolling[k];
                    out.torque_i += ti;
                    out.torque_j += tj;
                }
                let n = index[k] as usize;
                results.store(n, batch.pairs[n], Some(out));
            }
        }
    }
}

/// The damping part as the `&dyn DampingModel` the tangential part reads (for a concrete
/// part the vtable is a constant the compiler sees through).
#[inline(always)]
fn damping_object<D: DampingModel + AsDamping + ?Sized>(d: &Arc<D>) -> &dyn DampingModel {
    AsDamping::as_dyn(d.as_ref())
}

pub trait AsDamping {
    fn as_dyn(&self) -> &dyn DampingModel;
}
impl<D: DampingModel> AsDamping for D {
    #[inline(always)]
    fn as_dyn(&self) -> &dyn DampingModel {
        self
    }
}
impl AsDamping for dyn DampingModel {
    #[inline(always)]
    fn as_dyn(&self) -> &dyn DampingModel {
        self
    }
}

pub trait AsNormal {
    fn as_dyn(&self) -> &dyn NormalModel;
}
impl<N: NormalModel> AsNormal for N {
    fn as_dyn(&self) -> &dyn NormalModel {
        self
    }
}
impl AsNormal for dyn NormalModel {
    fn as_dyn(&self) -> &dyn NormalModel {
        self
    }
}

/// A fused kernel for one combination of parts, registered by the plugin crate that owns the
/// concrete types with `inventory::submit!`. [`crate::registry::Registry::build_contact`] uses
/// it whenever a contact spec names exactly these parts.
pub struct FusedKernel {
    pub normal: &'static str,
    pub damping: &'static str,
    pub tangential: &'static str,
    pub rolling: Option<&'static str>,
    pub build: fn(&ContactSpec) -> Result<Arc<dyn ContactLaw>>,
}

inventory::collect!(FusedKernel);
