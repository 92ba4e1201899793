//! Checkpoints: the complete state (particles, contact history, walls with servo state, time,
//! contact models by name with their parameters), written atomically; a restored run
//! continues bit-identically to one never interrupted.
//!
//! Format 6 on: the magic `DEMCKSUM`, the format (`u32`, little endian), the state (bincode),
//! and a 64-bit FNV-1a checksum (little endian) of everything before it. A checkpoint whose
//! checksum does not match is refused ("corrupt checkpoint"), never loaded. The magic differs
//! from the unchecked formats' `DEMCALCK` in four bytes, so no flipped byte turns a checksummed
//! checkpoint into one read without its checksum. Formats 2 to 5 (`DEMCALCK`, no checksum) are
//! read through their own layouts ([`older`]). Whatever the format, the state read is checked
//! ([`validate`]) before it is used: a non-finite position, a radius that is not positive or a
//! contact that names a particle past the last is refused, naming it.

use crate::error::{CoreError, Result};
use crate::registry::Registry;
use crate::simulation::{Simulation, State};
use bincode::Options as _;
use std::path::Path;

use crate::io::write_atomic;

/// The magic of the checksummed formats.
const MAGIC: &[u8; 8] = b"DEMCKSUM";
/// The magic of the formats before the checksum (2 to 5).
const MAGIC_UNCHECKED: &[u8; 8] = b"DEMCALCK";
/// Bumped whenever [`State`]'s layout or the file's framing changes. Format 6 is format 5's
/// state with a checksum.
pub const CHECKPOINT_VERSION: u32 = 6;
/// The last format without a checksum; formats 3 (before the pair list's slots: its pairs hold
/// particles' indices), 4 (before the particles' ids and the spatial sort's settings) and 5 are
/// read as well.
const LAST_UNCHECKED_VERSION: u32 = 5;
/// The format before the pair list's schedule, read as well: its per-particle pair index has
/// the schedule's layout (two `Vec<u32>`) and is dropped, so the list is rebuilt, its history
/// carried over, at the first step.
const CHECKPOINT_VERSION_UNSCHEDULED: u32 = 2;
/// Magic and format.
const HEADER_BYTES: usize = 12;
const CHECKSUM_BYTES: usize = 8;

/// 64-bit FNV-1a of `bytes`. Every step (xor a byte, multiply by an odd prime modulo 2^64) is a
/// bijection of the running hash, so any change of one byte changes the checksum.
pub fn fnv1a_64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// bincode as the checkpoints have always used it (fixed-width integers, little endian), with
/// bytes left over after the state an error: a checkpoint is exactly one state.
fn bincode_options() -> impl bincode::Options {
    bincode::DefaultOptions::new().with_fixint_encoding().reject_trailing_bytes()
}

/// The state as checkpoint bytes (format [`CHECKPOINT_VERSION`], checksummed).
pub fn to_bytes(state: &State) -> Result<Vec<u8>> {
    let mut out = MAGIC.to_vec();
    out.extend_from_slice(&CHECKPOINT_VERSION.to_le_bytes());
    bincode_options().serialize_into(&mut out, state).map_err(|e| CoreError::Checkpoint(e.to_string()))?;
    let checksum = fnv1a_64(&out);
    out.extend_from_slice(&checksum.to_le_bytes());
    Ok(out)
}

/// The state as checkpoint bytes of an older format (3: before the pair list's slots; 4:
/// before the particles' ids; 5: before the checksum), for tests of reading older formats. An
/// error for another format, or for format 3 where the list runs in a spatial order (its pairs
/// hold slots, which format 3 cannot say).
#[doc(hidden)]
pub fn to_bytes_of_format(state: &State, version: u32) -> Result<Vec<u8>> {
    if !(3..CHECKPOINT_VERSION).contains(&version) {
        return Err(CoreError::Checkpoint(format!("format {version} is not an older format this demcal writes (3 to {})", CHECKPOINT_VERSION - 1)));
    }
    if version < 4 && state.pairs.slots().is_some() {
        return Err(CoreError::Checkpoint("format 3 has no pair slots; this list runs in a spatial order".into()));
    }
    let mut out = MAGIC_UNCHECKED.to_vec();
    out.extend_from_slice(&version.to_le_bytes());
    let o = bincode_options();
    match version {
        3 => o.serialize_into(&mut out, &older::StateV4::<older::PairListV3>::from(state)),
        4 => o.serialize_into(&mut out, &older::StateV4::<older::PairListV4>::from(state)),
        _ => o.serialize_into(&mut out, state),
    }
    .map_err(|e| CoreError::Checkpoint(e.to_string()))?;
    Ok(out)
}

/// Why checkpoint bytes were refused.
enum Refusal {
    /// The bytes are not those written (a flipped byte, a file cut short).
    Corrupt(String),
    /// A format this demcal does not read.
    Format(String),
    /// The bytes decode, to a state that cannot be run.
    Invalid(String),
}

impl Refusal {
    /// The error, naming the checkpoint where it has a path.
    fn into_error(self, path: Option<&Path>) -> CoreError {
        let at = path.map(|p| format!(" {}", p.display())).unwrap_or_default();
        CoreError::Checkpoint(match self {
            Refusal::Corrupt(why) => format!("corrupt checkpoint{at}: {why}; it is not loaded: resume from another checkpoint or rerun the scene"),
            Refusal::Format(why) => format!("checkpoint{at}: {why}"),
            Refusal::Invalid(what) => {
                format!("checkpoint{at} holds an invalid state: {what}; it is not loaded: resume from another checkpoint or rerun the scene")
            }
        })
    }
}

/// A state from checkpoint bytes of any format this demcal reads, checked ([`validate`]).
pub fn from_bytes(bytes: &[u8]) -> Result<State> {
    decode(bytes).map_err(|r| r.into_error(None))
}

fn decode(bytes: &[u8]) -> std::result::Result<State, Refusal> {
    if bytes.len() < HEADER_BYTES {
        return Err(Refusal::Corrupt(format!("{} bytes, shorter than a checkpoint's header", bytes.len())));
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().unwrap());
    let mut state = if &bytes[..8] == MAGIC {
        if bytes.len() < HEADER_BYTES + CHECKSUM_BYTES {
            return Err(Refusal::Corrupt(format!("{} bytes, too short to hold its checksum", bytes.len())));
        }
        let (body, stored) = bytes.split_at(bytes.len() - CHECKSUM_BYTES);
        let stored = u64::from_le_bytes(stored.try_into().unwrap());
        let computed = fnv1a_64(body);
        if stored != computed {
            return Err(Refusal::Corrupt(format!(
                "the checksum of its {} bytes is {computed:016x}, the one stored {stored:016x} (the file changed after it was written)",
                body.len()
            )));
        }
        if version != CHECKPOINT_VERSION {
            return Err(Refusal::Format(format!(
                "checkpoint format {version}, this demcal reads {CHECKPOINT_VERSION_UNSCHEDULED} to {CHECKPOINT_VERSION}; rerun with the demcal that wrote it"
            )));
        }
        bincode_options().deserialize::<State>(&body[HEADER_BYTES..]).map_err(|e| Refusal::Corrupt(e.to_string()))?
    } else if &bytes[..8] == MAGIC_UNCHECKED {
        if !(CHECKPOINT_VERSION_UNSCHEDULED..=LAST_UNCHECKED_VERSION).contains(&version) {
            return Err(Refusal::Format(format!(
                "checkpoint format {version}, this demcal reads {CHECKPOINT_VERSION_UNSCHEDULED} to {CHECKPOINT_VERSION}; rerun with the demcal that wrote it"
            )));
        }
        let payload = &bytes[HEADER_BYTES..];
        let o = bincode_options();
        let corrupt = |e: bincode::Error| Refusal::Corrupt(e.to_string());
        match version {
            // Format 2 has format 3's layout, its schedule of another meaning.
            2 | 3 => {
                let mut state: State = o.deserialize::<older::StateV4<older::PairListV3>>(payload).map_err(corrupt)?.into();
                if version == CHECKPOINT_VERSION_UNSCHEDULED {
                    state.pairs.forget_schedule();
                }
                state
            }
            4 => o.deserialize::<older::StateV4<older::PairListV4>>(payload).map_err(corrupt)?.into(),
            _ => o.deserialize::<State>(payload).map_err(corrupt)?,
        }
    } else {
        return Err(Refusal::Corrupt("not a demcal checkpoint (bad magic)".into()));
    };
    if version < 5 {
        // Before the ids, a particle's index was its identity.
        state.particles.number_in_order();
    }
    validate(&state).map_err(Refusal::Invalid)?;
    Ok(state)
}

/// The layouts of the formats before 5, each field as it was written, and their conversions
/// from and to [`State`].
mod older {
    use crate::clump::Clumps;
    use crate::contact::{ContactOutput, ContactSpec};
    use crate::domain::Domain;
    use crate::material::MaterialTable;
    use crate::math::Vec3;
    use crate::neighbor::{PairList, PairSchedule};
    use crate::particles::Particles;
    use crate::simulation::{Settings, State, WallContactList};
    use crate::walls::{WallBody, WallPrimitive};
    use serde::{Deserialize, Serialize};

    /// The particles before their ids (formats 3 and 4).
    #[derive(Serialize, Deserialize)]
    pub struct ParticlesV4 {
        position: Vec<Vec3>,
        velocity: Vec<Vec3>,
        angular_velocity: Vec<Vec3>,
        force: Vec<Vec3>,
        torque: Vec<Vec3>,
        radius: Vec<f64>,
        mass: Vec<f64>,
        inertia: Vec<f64>,
        material: Vec<u16>,
        rotation_locked: Vec<bool>,
        fixed: Vec<bool>,
        clump: Vec<u32>,
    }

    /// The settings before the spatial sort (formats 3 and 4).
    #[derive(Serialize, Deserialize)]
    pub struct SettingsV4 {
        dt: f64,
        skin: f64,
        gravity: Vec3,
        max_overlap_fraction: f64,
        check_every: u64,
        threads: usize,
    }

    /// The pair list before its slots (formats 2 and 3).
    #[derive(Serialize, Deserialize)]
    pub struct PairListV3 {
        pairs: Vec<[u32; 2]>,
        stride: usize,
        history: Vec<f64>,
        schedule: PairSchedule,
    }

    /// The pair list with its slots (format 4, and the current layout).
    #[derive(Serialize, Deserialize)]
    pub struct PairListV4 {
        pairs: Vec<[u32; 2]>,
        stride: usize,
        history: Vec<f64>,
        schedule: PairSchedule,
        slots: Vec<u32>,
    }

    /// The state of formats 3 and 4 (`L`: their pair list).
    #[derive(Serialize, Deserialize)]
    pub struct StateV4<L> {
        domain: Domain,
        particles: ParticlesV4,
        materials: MaterialTable,
        contact_specs: Vec<ContactSpec>,
        bodies: Vec<WallBody>,
        primitives: Vec<WallPrimitive>,
        settings: SettingsV4,
        time: f64,
        step: u64,
        pairs: L,
        wall_contacts: WallContactList,
        reference_positions: Vec<Vec3>,
        reference_wall_displacements: Vec<Vec3>,
        rebuilds: u64,
        pair_outputs: Vec<ContactOutput>,
        pair_active: Vec<bool>,
        wall_outputs: Vec<Option<ContactOutput>>,
        clumps: Clumps,
    }

    impl From<&Particles> for ParticlesV4 {
        fn from(p: &Particles) -> Self {
            let p = p.clone();
            ParticlesV4 {
                position: p.position,
                velocity: p.velocity,
                angular_velocity: p.angular_velocity,
                force: p.force,
                torque: p.torque,
                radius: p.radius,
                mass: p.mass,
                inertia: p.inertia,
                material: p.material,
                rotation_locked: p.rotation_locked,
                fixed: p.fixed,
                clump: p.clump,
            }
        }
    }

    impl From<ParticlesV4> for Particles {
        /// Without ids (the reader numbers them in order).
        fn from(p: ParticlesV4) -> Self {
            Particles {
                position: p.position,
                velocity: p.velocity,
                angular_velocity: p.angular_velocity,
                force: p.force,
                torque: p.torque,
                radius: p.radius,
                mass: p.mass,
                inertia: p.inertia,
                material: p.material,
                rotation_locked: p.rotation_locked,
                fixed: p.fixed,
                clump: p.clump,
                id: Vec::new(),
                next_id: 0,
            }
        }
    }

    impl From<&Settings> for SettingsV4 {
        fn from(s: &Settings) -> Self {
            SettingsV4 {
                dt: s.dt,
                skin: s.skin,
                gravity: s.gravity,
                max_overlap_fraction: s.max_overlap_fraction,
                check_every: s.check_every,
                threads: s.threads,
            }
        }
    }

    impl From<SettingsV4> for Settings {
        /// Never sorted: the sort came after.
        fn from(s: SettingsV4) -> Self {
            Settings {
                dt: s.dt,
                skin: s.skin,
                gravity: s.gravity,
                max_overlap_fraction: s.max_overlap_fraction,
                check_every: s.check_every,
                threads: s.threads,
                sort_every: 0,
            }
        }
    }

    impl From<&PairList> for PairListV3 {
        fn from(l: &PairList) -> Self {
            let (pairs, stride, history, schedule, _) = l.clone().into_stored_parts();
            PairListV3 { pairs, stride, history, schedule }
        }
    }

    impl From<PairListV3> for PairList {
        fn from(l: PairListV3) -> Self {
            PairList::from_stored_parts(l.pairs, l.stride, l.history, l.schedule, Vec::new())
        }
    }

    impl From<&PairList> for PairListV4 {
        fn from(l: &PairList) -> Self {
            let (pairs, stride, history, schedule, slots) = l.clone().into_stored_parts();
            PairListV4 { pairs, stride, history, schedule, slots }
        }
    }

    impl From<PairListV4> for PairList {
        fn from(l: PairListV4) -> Self {
            PairList::from_stored_parts(l.pairs, l.stride, l.history, l.schedule, l.slots)
        }
    }

    impl<L: for<'a> From<&'a PairList>> From<&State> for StateV4<L> {
        fn from(s: &State) -> Self {
            let s = s.clone();
            StateV4 {
                domain: s.domain,
                particles: (&s.particles).into(),
                materials: s.materials,
                contact_specs: s.contact_specs,
                bodies: s.bodies,
                primitives: s.primitives,
                settings: (&s.settings).into(),
                time: s.time,
                step: s.step,
                pairs: (&s.pairs).into(),
                wall_contacts: s.wall_contacts,
                reference_positions: s.reference_positions,
                reference_wall_displacements: s.reference_wall_displacements,
                rebuilds: s.rebuilds,
                pair_outputs: s.pair_outputs,
                pair_active: s.pair_active,
                wall_outputs: s.wall_outputs,
                clumps: s.clumps,
            }
        }
    }

    impl<L: Into<PairList>> From<StateV4<L>> for State {
        fn from(s: StateV4<L>) -> Self {
            State {
                domain: s.domain,
                particles: s.particles.into(),
                materials: s.materials,
                contact_specs: s.contact_specs,
                bodies: s.bodies,
                primitives: s.primitives,
                settings: s.settings.into(),
                time: s.time,
                step: s.step,
                pairs: s.pairs.into(),
                wall_contacts: s.wall_contacts,
                reference_positions: s.reference_positions,
                reference_wall_displacements: s.reference_wall_displacements,
                rebuilds: s.rebuilds,
                pair_outputs: s.pair_outputs,
                pair_active: s.pair_active,
                wall_outputs: s.wall_outputs,
                clumps: s.clumps,
                sorted_at_step: None,
            }
        }
    }
}

/// Checks that a state can be run: every array of the particles as long as the others; finite
/// positions, velocities, angular velocities, forces and torques; positive finite radii, masses
/// and moments of inertia; materials, clumps, contacts and wall primitives that name what
/// exists; finite domain bounds with `lo < hi`; finite walls and servos; a positive finite time
/// step. Returns what is wrong, naming the particle, wall or contact and the value with its
/// unit (`particle 12: radius -1e-3 m`).
pub fn validate(s: &State) -> std::result::Result<(), String> {
    let finite = |v: &crate::math::Vec3| v.iter().all(|x| x.is_finite());
    let positive = |x: f64| x > 0.0 && x.is_finite();
    let axes = ["x", "y", "z"];
    for a in 0..3 {
        let (lo, hi) = (s.domain.lo[a], s.domain.hi[a]);
        if !lo.is_finite() || !hi.is_finite() {
            return Err(format!("domain: {} bounds {lo:e} m to {hi:e} m are not finite", axes[a]));
        }
        if lo >= hi {
            return Err(format!("domain: {} bounds {lo:e} m to {hi:e} m: lo must be below hi", axes[a]));
        }
    }
    let st = &s.settings;
    if !positive(st.dt) {
        return Err(format!("settings: time step dt = {:e} s is not a positive finite number", st.dt));
    }
    if !(st.skin >= 0.0 && st.skin.is_finite()) {
        return Err(format!("settings: skin = {:e} m is not a finite length >= 0", st.skin));
    }
    if !finite(&st.gravity) {
        return Err(format!("settings: gravity {:?} m/s^2 is not finite", st.gravity.as_slice()));
    }
    if !(st.max_overlap_fraction > 0.0) {
        return Err(format!("settings: max_overlap_fraction = {:e} is not positive", st.max_overlap_fraction));
    }
    if !s.time.is_finite() {
        return Err(format!("time {:e} s is not finite", s.time));
    }
    let nmat = s.materials.len();
    for m in s.materials.materials() {
        m.validate().map_err(|e| e.to_string())?;
    }
    if s.contact_specs.len() != nmat * nmat {
        return Err(format!("{} contact models for {nmat} materials; expected {}", s.contact_specs.len(), nmat * nmat));
    }

    let p = &s.particles;
    let n = p.len();
    let lengths = [
        ("velocity", p.velocity.len()),
        ("angular_velocity", p.angular_velocity.len()),
        ("force", p.force.len()),
        ("torque", p.torque.len()),
        ("radius", p.radius.len()),
        ("mass", p.mass.len()),
        ("inertia", p.inertia.len()),
        ("material", p.material.len()),
        ("rotation_locked", p.rotation_locked.len()),
        ("fixed", p.fixed.len()),
        ("clump", p.clump.len()),
    ];
    for (name, len) in lengths {
        if len != n {
            return Err(format!("particles: {len} values of {name} for {n} positions"));
        }
    }
    if p.id.len() > n {
        return Err(format!("particles: {} ids for {n} positions", p.id.len()));
    }
    for i in 0..n {
        let vectors = [
            ("position", p.position[i], "m"),
            ("velocity", p.velocity[i], "m/s"),
            ("angular velocity", p.angular_velocity[i], "rad/s"),
            ("force", p.force[i], "N"),
            ("torque", p.torque[i], "N m"),
        ];
        for (name, v, unit) in vectors {
            if !finite(&v) {
                return Err(format!("particle {i}: {name} ({:e}, {:e}, {:e}) {unit} is not finite", v.x, v.y, v.z));
            }
        }
        for (name, x, unit) in [("radius", p.radius[i], "m"), ("mass", p.mass[i], "kg"), ("moment of inertia", p.inertia[i], "kg m^2")] {
            if !positive(x) {
                return Err(format!("particle {i}: {name} {x:e} {unit}"));
            }
        }
        if p.material[i] as usize >= nmat {
            return Err(format!("particle {i}: material {} of {nmat}", p.material[i]));
        }
        let c = p.clump[i];
        if c != crate::particles::NO_CLUMP && c as usize >= s.clumps.len() {
            return Err(format!("particle {i}: clump {c} of {}", s.clumps.len()));
        }
    }

    for (k, b) in s.clumps.bodies.iter().enumerate() {
        if b.offsets.len() != b.members.len() {
            return Err(format!("clump {k}: {} offsets for {} members", b.offsets.len(), b.members.len()));
        }
        if let Some(&m) = b.members.iter().find(|&&m| m as usize >= n || p.clump[m as usize] as usize != k) {
            return Err(format!("clump {k}: member {m} is not a particle of the clump ({n} particles)"));
        }
        if !positive(b.mass) || !b.inertia.iter().all(|&x| positive(x)) {
            return Err(format!("clump {k}: mass {:e} kg, principal moments {:?} kg m^2 must be positive", b.mass, b.inertia.as_slice()));
        }
        let q = b.orientation.coords;
        if ![b.position, b.velocity, b.angular_momentum, b.force, b.torque].iter().all(finite)
            || !q.iter().all(|x| x.is_finite())
            || b.offsets.iter().any(|o| !finite(o))
        {
            return Err(format!("clump {k}: position, velocity, orientation, angular momentum, force or torque is not finite"));
        }
    }

    for (k, b) in s.bodies.iter().enumerate() {
        if ![b.velocity, b.displacement, b.force, b.torque].iter().all(finite) {
            return Err(format!("wall `{}` (body {k}): velocity, displacement, force or torque is not finite", b.name));
        }
        let motion_ok = match &b.motion {
            crate::walls::WallMotion::Fixed => true,
            crate::walls::WallMotion::Velocity(v) => finite(v),
            crate::walls::WallMotion::Servo(sv) => {
                finite(&sv.direction) && [sv.target_force, sv.kp, sv.ki, sv.max_speed].iter().all(|x| x.is_finite()) && sv.window_mean().is_finite()
            }
        };
        if !motion_ok {
            return Err(format!("wall `{}` (body {k}): its motion or servo has a value that is not finite", b.name));
        }
    }
    for (k, w) in s.primitives.iter().enumerate() {
        if w.body >= s.bodies.len() {
            return Err(format!("wall primitive {k}: body {} of {}", w.body, s.bodies.len()));
        }
        if w.material as usize >= nmat {
            return Err(format!("wall primitive {k} of `{}`: material {} of {nmat}", s.bodies[w.body].name, w.material));
        }
        if !finite(&w.origin) {
            return Err(format!("wall primitive {k} of `{}`: origin is not finite", s.bodies[w.body].name));
        }
        shape_ok(&w.shape).map_err(|what| format!("wall primitive {k} of `{}`: {what}", s.bodies[w.body].name))?;
    }

    let pairs = &s.pairs;
    for (c, pair) in pairs.pairs().iter().enumerate() {
        if pair[0] as usize >= n || pair[1] as usize >= n || pair[0] == pair[1] {
            return Err(format!("pair contact {c}: particles {} and {} ({n} particles)", pair[0], pair[1]));
        }
    }
    if pairs.history.len() != pairs.len() * pairs.stride {
        return Err(format!("pair contacts: {} history values for {} pairs of {} each", pairs.history.len(), pairs.len(), pairs.stride));
    }
    if let Some(x) = pairs.history.iter().find(|x| !x.is_finite()) {
        return Err(format!("pair contacts: a history value {x:e} is not finite"));
    }
    let w = &s.wall_contacts;
    for (c, pair) in w.pairs.iter().enumerate() {
        if pair[0] as usize >= n || pair[1] as usize >= s.primitives.len() {
            return Err(format!("wall contact {c}: particle {} ({n} particles), primitive {} ({} primitives)", pair[0], pair[1], s.primitives.len()));
        }
    }
    if w.history.len() != w.pairs.len() * w.stride {
        return Err(format!("wall contacts: {} history values for {} contacts of {} each", w.history.len(), w.pairs.len(), w.stride));
    }
    if let Some(x) = w.history.iter().find(|x| !x.is_finite()) {
        return Err(format!("wall contacts: a history value {x:e} is not finite"));
    }
    if !w.offsets.is_empty() && (w.offsets.len() != n + 1 || w.offsets.last().map(|&e| e as usize) != Some(w.pairs.len())) {
        return Err(format!("wall contacts: {} offsets for {n} particles and {} contacts", w.offsets.len(), w.pairs.len()));
    }
    // The positions of the last neighbor build decide the next one: a non-finite one would
    // never call for it.
    if s.reference_positions.iter().chain(&s.reference_wall_displacements).any(|x| !finite(x)) {
        return Err("the positions at the last neighbor build are not finite".into());
    }
    Ok(())
}

/// Whether a wall shape's dimensions make a surface: finite unit directions, positive sizes
/// (a plane's half extents may be infinite).
fn shape_ok(shape: &crate::walls::WallShape) -> std::result::Result<(), String> {
    use crate::walls::WallShape;
    let unit = |v: &crate::math::Vec3| v.iter().all(|x| x.is_finite()) && (v.norm() - 1.0).abs() < 1e-6;
    let size = |x: f64| x > 0.0;
    let ok = match shape {
        WallShape::Plane { normal, u, half_u, half_v } => unit(normal) && unit(u) && size(*half_u) && size(*half_v),
        WallShape::Box { half } => half.iter().all(|&x| size(x)),
        WallShape::CylinderInner { axis, radius, half_length } => unit(axis) && size(*radius) && radius.is_finite() && size(*half_length),
        WallShape::OrificePlate { normal, hole_radius, outer_radius } => {
            unit(normal) && *hole_radius >= 0.0 && hole_radius.is_finite() && outer_radius > hole_radius
        }
    };
    if ok {
        Ok(())
    } else {
        Err(format!("shape {shape:?} has a direction that is not a finite unit vector or a size that is not positive"))
    }
}

impl Simulation {
    /// Writes a checkpoint of the current state (atomically) and remembers it as the last
    /// good one, which a later blow-up error names.
    pub fn save_checkpoint(&mut self, path: &Path) -> Result<()> {
        self.check_health()?;
        write_atomic(path, &to_bytes(&self.state)?)?;
        self.last_checkpoint = Some(path.to_path_buf());
        Ok(())
    }

    /// Restores a simulation from a checkpoint; contact models are rebuilt by name. A
    /// checkpoint whose checksum fails, or whose state does not hold ([`validate`]), is refused
    /// with its path.
    pub fn load_checkpoint(path: &Path, registry: &Registry) -> Result<Simulation> {
        let bytes = std::fs::read(path).map_err(|e| CoreError::io(format!("reading checkpoint {}", path.display()), e))?;
        let state = decode(&bytes).map_err(|r| r.into_error(Some(path)))?;
        Simulation::from_state(state, registry)
    }

    /// An in-memory snapshot of the state (restart several runs from one state).
    pub fn snapshot(&self) -> State {
        self.state.clone()
    }
}
