//! Checkpoints: the complete state (particles, contact history, walls with servo state, time,
//! contact models by name with their parameters), written atomically; a restored run
//! continues bit-identically to one never interrupted.

use crate::error::{CoreError, Result};
use crate::registry::Registry;
use crate::simulation::{Simulation, State};
use std::io::Write;
use std::path::Path;

const MAGIC: &[u8; 8] = b"DEMCALCK";
/// Bumped whenever [`State`]'s layout changes.
/// Formats 3 (before the pair list's slots: its pairs hold particles' indices) and 4 (before
/// the particles' ids and the spatial sort's settings) are read as well.
pub const CHECKPOINT_VERSION: u32 = 5;
/// The format before the pair list's schedule, read as well: its per-particle pair index has
/// the schedule's layout (two `Vec<u32>`) and is dropped, so the list is rebuilt, its history
/// carried over, at the first step.
const CHECKPOINT_VERSION_UNSCHEDULED: u32 = 2;

/// Writes `bytes` to `path` atomically (temporary file in the same folder, fsync, rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| CoreError::io(format!("creating {}", dir.display()), e))?;
    let tmp = dir.join(format!(".{}.tmp{}", path.file_name().and_then(|n| n.to_str()).unwrap_or("out"), std::process::id()));
    let mut f = std::fs::File::create(&tmp).map_err(|e| CoreError::io(format!("creating {}", tmp.display()), e))?;
    f.write_all(bytes).map_err(|e| CoreError::io(format!("writing {}", tmp.display()), e))?;
    f.sync_all().map_err(|e| CoreError::io(format!("syncing {}", tmp.display()), e))?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(|e| CoreError::io(format!("renaming {} to {}", tmp.display(), path.display()), e))
}

/// The state as checkpoint bytes.
pub fn to_bytes(state: &State) -> Result<Vec<u8>> {
    let mut out = MAGIC.to_vec();
    out.extend_from_slice(&CHECKPOINT_VERSION.to_le_bytes());
    bincode::serialize_into(&mut out, state).map_err(|e| CoreError::Checkpoint(e.to_string()))?;
    Ok(out)
}

/// The state as checkpoint bytes of an older format (3: before the pair list's slots; 4:
/// before the particles' ids), for tests of reading older formats. An error for another
/// format, or for format 3 where the list runs in a spatial order (its pairs hold slots, which
/// format 3 cannot say).
#[doc(hidden)]
pub fn to_bytes_of_format(state: &State, version: u32) -> Result<Vec<u8>> {
    if !(3..CHECKPOINT_VERSION).contains(&version) {
        return Err(CoreError::Checkpoint(format!("format {version} is not an older format this demcal writes (3 to {})", CHECKPOINT_VERSION - 1)));
    }
    if version < 4 && state.pairs.slots().is_some() {
        return Err(CoreError::Checkpoint("format 3 has no pair slots; this list runs in a spatial order".into()));
    }
    let mut out = MAGIC.to_vec();
    out.extend_from_slice(&version.to_le_bytes());
    in_format(version, || bincode::serialize_into(&mut out, state)).map_err(|e| CoreError::Checkpoint(e.to_string()))?;
    Ok(out)
}

thread_local! {
    /// The format of the checkpoint being read or written on this thread.
    static FORMAT: std::cell::Cell<u32> = const { std::cell::Cell::new(CHECKPOINT_VERSION) };
}

/// Runs `io` (a checkpoint's serialization) in format `version`: the fields added after it
/// are neither written nor read (read as their defaults).
pub(crate) fn in_format<T>(version: u32, io: impl FnOnce() -> T) -> T {
    FORMAT.with(|f| f.set(version));
    let out = io();
    FORMAT.with(|f| f.set(CHECKPOINT_VERSION));
    out
}

/// Whether the checkpoint being read or written has the fields added in format `version`.
pub(crate) fn format_has(version: u32) -> bool {
    FORMAT.with(|f| f.get()) >= version
}

/// `#[serde(with = ...)]` for a field added in format 5: nothing is written or read in an older
/// format (bincode writes a unit as no bytes), and it reads as its default.
pub(crate) mod since_format_5 {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<T: Serialize, S: Serializer>(value: &T, s: S) -> Result<S::Ok, S::Error> {
        if super::format_has(5) {
            value.serialize(s)
        } else {
            s.serialize_unit()
        }
    }

    pub fn deserialize<'de, T: Deserialize<'de> + Default, D: Deserializer<'de>>(d: D) -> Result<T, D::Error> {
        if super::format_has(5) {
            T::deserialize(d)
        } else {
            Ok(T::default())
        }
    }
}

/// A state from checkpoint bytes.
pub fn from_bytes(bytes: &[u8]) -> Result<State> {
    if bytes.len() < 12 || &bytes[..8] != MAGIC {
        return Err(CoreError::Checkpoint("not a demcal checkpoint (bad magic)".into()));
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().unwrap());
    if !(CHECKPOINT_VERSION_UNSCHEDULED..=CHECKPOINT_VERSION).contains(&version) {
        return Err(CoreError::Checkpoint(format!(
            "checkpoint format {version}, this demcal reads {CHECKPOINT_VERSION_UNSCHEDULED} to {CHECKPOINT_VERSION}; rerun with the demcal that wrote it"
        )));
    }
    // Format 2 has format 3's layout.
    let layout = version.max(3);
    let state = in_format(layout, || bincode::deserialize::<State>(&bytes[12..]));
    let mut state = state.map_err(|e| CoreError::Checkpoint(format!("corrupt checkpoint: {e}")))?;
    if version == CHECKPOINT_VERSION_UNSCHEDULED {
        state.pairs.forget_schedule();
    }
    if version < 5 {
        // Before the ids, a particle's index was its identity.
        state.particles.number_in_order();
    }
    Ok(state)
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

    /// Restores a simulation from a checkpoint; contact models are rebuilt by name.
    pub fn load_checkpoint(path: &Path, registry: &Registry) -> Result<Simulation> {
        let bytes = std::fs::read(path).map_err(|e| CoreError::io(format!("reading checkpoint {}", path.display()), e))?;
        Simulation::from_state(from_bytes(&bytes)?, registry)
    }

    /// An in-memory snapshot of the state (restart several runs from one state).
    pub fn snapshot(&self) -> State {
        self.state.clone()
    }
}
