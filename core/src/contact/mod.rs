//! Contact laws as composable, swappable parts.
//!
//! A contact is evaluated by a [`ContactModel`]: parts called in a fixed order, as LAMMPS's
//! granular sub-models are:
//!
//! 1. **normal** ([`NormalModel`]): the elastic normal force, including cohesion (JKR and EEPA
//!    change the elastic force itself), the contact radius `a`, the stiffness `S_n` that damping
//!    reads, and the pull-off force `F_po` that the friction and rolling limits read. It decides
//!    whether the pair is in contact at all (a cohesive law acts at negative overlap, up to the
//!    gap it declares through [`NormalModel::max_gap`]).
//! 2. **damping** ([`DampingModel`]): the normal dashpot force and the tangential damping
//!    coefficient, from what the normal part computed.
//! 3. **tangential** ([`TangentialModel`]): the tangential force, limited by the Coulomb limit
//!    `mu |F_n + 2 F_po|` (with `F_n` the net normal force, elastic plus damping).
//! 4. **rolling** ([`RollingModel`], optional): torques resisting relative rolling.
//!
//! Each part declares its per-contact history ([`HistoryKind`] slots). The model concatenates
//! them; the engine keeps the history of a pair across neighbor-list rebuilds and resets it when
//! the contact ends. Before the parts run, every [`HistoryKind::TangentVector`] is projected
//! into the current tangent plane with its magnitude kept (so a tangential spring follows the
//! contact as it rotates); when a pair's order flips, tangent vectors change sign
//! ([`ContactModel::flip_history`]).
//!
//! Where the parts are trait objects ([`ContactModel`]), the engine calls each part once per run
//! of contacts, not once per contact: [`NormalModel::compute_run`], [`DampingModel::normal_force_run`],
//! [`TangentialModel::compute_run`] and [`RollingModel::compute_run`] have default bodies that loop
//! over the per-contact method, monomorphized for every part type, so the part's own code
//! inlines into its loop and only one virtual call is made per part and run (see
//! `Composed::evaluate_pairs`). A law loaded from a library overrides the normal run with one
//! call across the C interface. The numbers are those of the per-contact methods, bit for bit.
//!
//! The net normal force of a damped contact may turn tensile near its end (the dashpot pulls
//! while the spring has relaxed). This is EDEM's convention, and the one under which the
//! restitution of Eq. 4.7 is reproduced; the contact ends when the normal part says it does
//! (zero overlap for Hertz).

pub mod batch;
mod model;

pub use model::{evaluate_each, AsDamping, AsNormal, Composed, ContactLaw, ContactModel, ContactOutput, ContactSpec, FusedKernel, NoRolling, PartSpec};

use crate::error::Result;
use crate::material::PairProperties;
use crate::math::Vec3;

/// What a slot of per-contact history is, so the engine can transform it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HistoryKind {
    /// One number, unchanged when the pair order flips or the contact rotates.
    Scalar,
    /// Three numbers: a vector in the tangent plane. Negated when the pair order flips,
    /// projected into the current tangent plane (magnitude kept) as the contact rotates.
    TangentVector,
}

impl HistoryKind {
    pub fn len(self) -> usize {
        match self {
            HistoryKind::Scalar => 1,
            HistoryKind::TangentVector => 3,
        }
    }
}

/// Negates the tangent vectors at `offsets` of a contact's history: the same contact seen with
/// i and j exchanged (see [`ContactLaw::flip_history`]).
pub fn flip_tangent_vectors(offsets: &[usize], history: &mut [f64]) {
    for &off in offsets {
        for h in &mut history[off..off + 3] {
            *h = -*h;
        }
    }
}

/// Total number of history slots of a layout.
pub fn history_len(layout: &[HistoryKind]) -> usize {
    layout.iter().map(|k| k.len()).sum()
}

/// The geometry and relative motion of one contact, computed by the engine.
#[derive(Clone, Copy, Debug, Default)]
pub struct ContactKinematics {
    /// Unit normal from body j to body i (a wall is always j).
    pub normal: Vec3,
    /// Overlap `delta = r_i + r_j - distance` (positive in compression, negative in a gap).
    pub overlap: f64,
    /// Eq. 4.4: 1/R* = 1/R_i + 1/R_j (R* = R_i for a wall).
    pub r_star: f64,
    /// Eq. 4.6: 1/m* = 1/m_i + 1/m_j (m* = m_i for a wall).
    pub m_star: f64,
    /// Radii of the two spheres (`f64::INFINITY` for a wall).
    pub radius_i: f64,
    pub radius_j: f64,
    /// Distances from the centres to the contact point (lever arms of the tangential force).
    pub lever_i: f64,
    pub lever_j: f64,
    /// Normal relative velocity `(v_i - v_j) . n`; negative while approaching.
    pub v_n: f64,
    /// Tangential relative velocity of the contact point (i relative to j).
    pub v_t: Vec3,
    pub omega_i: Vec3,
    pub omega_j: Vec3,
    /// Masses and moments of inertia of the two bodies (infinite for a wall).
    pub mass_i: f64,
    pub mass_j: f64,
    pub dt: f64,
}

/// What the normal part computed, read by the parts after it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NormalState {
    /// Elastic normal force, positive repulsive (cohesive laws make it negative near the end).
    pub force: f64,
    /// Contact radius `a` (sqrt(R* delta) for Hertz).
    pub contact_radius: f64,
    /// Normal stiffness `S_n` for the dashpot (Eq. 4.8 for Hertz: 2 E' a).
    pub stiffness: f64,
    /// Magnitude of the pull-off force (0 without cohesion); the Coulomb and rolling limits use
    /// the repulsive part `|F_n + 2 F_po|`.
    pub pull_off: f64,
}

/// The elastic normal part, owner of cohesion.
pub trait NormalModel: Send + Sync {
    fn history_layout(&self) -> &[HistoryKind] {
        &[]
    }
    /// The largest gap (positive, beyond touching) at which this law may still act for a pair
    /// with these properties and an equivalent radius up to `r_star`. Neighbor search reaches it.
    fn max_gap(&self, _pair: &PairProperties, _r_star: f64) -> f64 {
        0.0
    }
    /// The normal state, or `None` when the pair is not in contact (history is then reset).
    fn compute(&self, kin: &ContactKinematics, pair: &PairProperties, history: &mut [f64]) -> Option<NormalState>;
    /// [`NormalModel::compute`] of each contact of a run: `out[k]` for `kins[k]`, whose history
    /// is `history.get(k)`. One virtual call per run through a trait object; override only to
    /// batch across a boundary (a library law makes one C call), keeping the numbers of
    /// `compute`.
    fn compute_run(&self, kins: &[ContactKinematics], pair: &PairProperties, history: &mut HistoryRun<'_>, out: &mut [Option<NormalState>]) {
        for (k, (kin, o)) in kins.iter().zip(out.iter_mut()).enumerate() {
            *o = self.compute(kin, pair, history.get(k));
        }
    }
    /// The elastic energy stored in the contact (for energy bookkeeping), measured from the
    /// separated state.
    fn elastic_energy(&self, _kin: &ContactKinematics, _pair: &PairProperties, _history: &[f64]) -> f64 {
        0.0
    }
    /// Whether the law is cohesive (acts at negative overlap or has a pull-off force).
    fn is_cohesive(&self) -> bool {
        false
    }
    /// The constant of a material pair this part reads back as `pair.derived[PairProperties::NORMAL]`:
    /// derived once per pair when a simulation is built, not per contact. Zero unless overridden.
    fn derive_pair_constant(&self, _pair: &PairProperties) -> f64 {
        0.0
    }
}

/// The dashpot part.
pub trait DampingModel: Send + Sync {
    /// Normal damping force, positive repulsive (opposes the normal relative velocity).
    fn normal_force(&self, kin: &ContactKinematics, pair: &PairProperties, normal: &NormalState) -> f64;
    /// Tangential damping coefficient (N s/m) for a tangential stiffness `stiffness_t`.
    fn tangential_coefficient(&self, kin: &ContactKinematics, pair: &PairProperties, normal: &NormalState, stiffness_t: f64) -> f64;
    /// [`DampingModel::normal_force`] of each contact of a run (one virtual call per run).
    fn normal_force_run(&self, kins: &[ContactKinematics], pair: &PairProperties, normal: &[NormalState], out: &mut [f64]) {
        for ((kin, state), o) in kins.iter().zip(normal).zip(out.iter_mut()) {
            *o = self.normal_force(kin, pair, state);
        }
    }
    /// Refuses combinations that make no sense (checked once when the model is built).
    fn check_compatible(&self, _normal: &dyn NormalModel) -> Result<()> {
        Ok(())
    }
    /// The constant of a material pair this part reads back as `pair.derived[PairProperties::DAMPING]`:
    /// derived once per pair when a simulation is built, not per contact. Zero unless overridden.
    fn derive_pair_constant(&self, _pair: &PairProperties) -> f64 {
        0.0
    }
}

/// What the tangential part reads.
pub struct TangentialInput<'a> {
    pub kin: &'a ContactKinematics,
    pub pair: &'a PairProperties,
    pub normal: &'a NormalState,
    /// Net normal force (elastic plus damping), positive repulsive.
    pub normal_force: f64,
    /// The Coulomb limit `mu |F_n + 2 F_po|`.
    pub coulomb_limit: f64,
    pub damping: &'a dyn DampingModel,
}

pub trait TangentialModel: Send + Sync {
    fn history_layout(&self) -> &[HistoryKind] {
        &[]
    }
    /// Tangential force on body i (j receives the opposite).
    fn compute(&self, input: &TangentialInput<'_>, history: &mut [f64]) -> Vec3;
    /// [`TangentialModel::compute`] of each contact of a run (one virtual call per run).
    fn compute_run(&self, run: &TangentialRun<'_>, history: &mut HistoryRun<'_>, out: &mut [Vec3]) {
        for (k, o) in out.iter_mut().enumerate().take(run.len()) {
            *o = self.compute(&run.input(k), history.get(k));
        }
    }
    /// Energy stored in the tangential spring.
    fn elastic_energy(&self, _input: &TangentialInput<'_>, _history: &[f64]) -> f64 {
        0.0
    }
    /// The constant of a material pair this part reads back as `pair.derived[PairProperties::TANGENTIAL]`:
    /// derived once per pair when a simulation is built, not per contact. Zero unless overridden.
    fn derive_pair_constant(&self, _pair: &PairProperties) -> f64 {
        0.0
    }
}

/// What the rolling part reads.
pub struct RollingInput<'a> {
    pub kin: &'a ContactKinematics,
    pub pair: &'a PairProperties,
    pub normal: &'a NormalState,
    pub normal_force: f64,
    /// `|F_n + 2 F_po|`, the repulsive normal force that limits rolling torques.
    pub limit_normal_force: f64,
}

pub trait RollingModel: Send + Sync {
    fn history_layout(&self) -> &[HistoryKind] {
        &[]
    }
    /// Torques on bodies i and j.
    fn compute(&self, input: &RollingInput<'_>, history: &mut [f64]) -> (Vec3, Vec3);
    /// [`RollingModel::compute`] of each contact of a run (one virtual call per run).
    fn compute_run(&self, run: &RollingRun<'_>, history: &mut HistoryRun<'_>, out: &mut [(Vec3, Vec3)]) {
        for (k, o) in out.iter_mut().enumerate().take(run.len()) {
            *o = self.compute(&run.input(k), history.get(k));
        }
    }
    /// The constant of a material pair this part reads back as `pair.derived[PairProperties::ROLLING]`:
    /// derived once per pair when a simulation is built, not per contact. Zero unless overridden.
    fn derive_pair_constant(&self, _pair: &PairProperties) -> f64 {
        0.0
    }
}

/// The history of a run of contacts: contact `k` owns the `len` slots from `offset` of record
/// `index[k]` (records of `stride` slots).
pub struct HistoryRun<'a> {
    data: &'a mut [f64],
    stride: usize,
    offset: usize,
    len: usize,
    index: &'a [u32],
}

impl<'a> HistoryRun<'a> {
    /// Panics unless every record named by `index` lies in `data`, and the slots in a record.
    pub fn new(data: &'a mut [f64], stride: usize, offset: usize, len: usize, index: &'a [u32]) -> Self {
        assert!(offset + len <= stride || len == 0, "history slots {offset}..{} beyond a record of {stride}", offset + len);
        assert!(index.iter().all(|&i| (i as usize + 1) * stride <= data.len()), "a history record beyond the history array");
        HistoryRun { data, stride, offset, len, index }
    }
    pub fn len(&self) -> usize {
        self.index.len()
    }
    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }
    /// The history of contact `k`.
    #[inline(always)]
    pub fn get(&mut self, k: usize) -> &mut [f64] {
        let start = self.index[k] as usize * self.stride + self.offset;
        &mut self.data[start..start + self.len]
    }
}

/// What the tangential part reads, for a run of contacts (contact `k` is [`TangentialRun::input`]).
pub struct TangentialRun<'a> {
    pub kins: &'a [ContactKinematics],
    pub pair: &'a PairProperties,
    pub normal: &'a [NormalState],
    pub normal_force: &'a [f64],
    pub coulomb_limit: &'a [f64],
    pub damping: &'a dyn DampingModel,
}

impl TangentialRun<'_> {
    pub fn len(&self) -> usize {
        self.kins.len()
    }
    pub fn is_empty(&self) -> bool {
        self.kins.is_empty()
    }
    #[inline(always)]
    pub fn input(&self, k: usize) -> TangentialInput<'_> {
        TangentialInput {
            kin: &self.kins[k],
            pair: self.pair,
            normal: &self.normal[k],
            normal_force: self.normal_force[k],
            coulomb_limit: self.coulomb_limit[k],
            damping: self.damping,
        }
    }
}

/// What the rolling part reads, for a run of contacts.
pub struct RollingRun<'a> {
    pub kins: &'a [ContactKinematics],
    pub pair: &'a PairProperties,
    pub normal: &'a [NormalState],
    pub normal_force: &'a [f64],
    pub limit_normal_force: &'a [f64],
}

impl RollingRun<'_> {
    pub fn len(&self) -> usize {
        self.kins.len()
    }
    pub fn is_empty(&self) -> bool {
        self.kins.is_empty()
    }
    #[inline(always)]
    pub fn input(&self, k: usize) -> RollingInput<'_> {
        RollingInput {
            kin: &self.kins[k],
            pair: self.pair,
            normal: &self.normal[k],
            normal_force: self.normal_force[k],
            limit_normal_force: self.limit_normal_force[k],
        }
    }
}
