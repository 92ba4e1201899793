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
/// Format 3, before the pair list's slots (its pairs hold particles' indices), is read as well.
pub const CHECKPOINT_VERSION: u32 = 4;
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

/// The state as checkpoint bytes of format 3, the last before the pair list's slots, for tests
/// of reading older formats. An error where the list runs in a spatial order (its pairs hold
/// slots, which format 3 cannot say).
#[doc(hidden)]
pub fn to_bytes_of_format_3(state: &State) -> Result<Vec<u8>> {
    if state.pairs.slots().is_some() {
        return Err(CoreError::Checkpoint("format 3 has no pair slots; this list runs in a spatial order".into()));
    }
    let mut out = MAGIC.to_vec();
    out.extend_from_slice(&3u32.to_le_bytes());
    crate::neighbor::in_format_without_slots(|| bincode::serialize_into(&mut out, state)).map_err(|e| CoreError::Checkpoint(e.to_string()))?;
    Ok(out)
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
    let read = || bincode::deserialize::<State>(&bytes[12..]);
    let state = if version == CHECKPOINT_VERSION { read() } else { crate::neighbor::in_format_without_slots(read) };
    let mut state = state.map_err(|e| CoreError::Checkpoint(format!("corrupt checkpoint: {e}")))?;
    if version == CHECKPOINT_VERSION_UNSCHEDULED {
        state.pairs.forget_schedule();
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
