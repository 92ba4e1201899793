//! Writing result files so that a crash or a concurrent writer never leaves a partial file.

use crate::error::{CoreError, Result};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Writes `bytes` to `path` atomically: a temporary file in the same folder (named for this
/// process, thread and call, so concurrent writers of one path never share one), fsync, rename
/// over `path`, fsync of the folder. A reader sees the old file or the new one, never a part;
/// of concurrent writers of one path, the last rename wins and the file holds that writer's
/// bytes whole. The folder is created where missing. On any error the temporary file is
/// removed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| CoreError::io(format!("creating {}", dir.display()), e))?;
    let tmp = temporary_path(dir, path);
    let written = write_and_sync(&tmp, bytes)
        .and_then(|()| std::fs::rename(&tmp, path).map_err(|e| CoreError::io(format!("renaming {} to {}", tmp.display(), path.display()), e)));
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
        return written;
    }
    // The rename itself is durable once the folder is synced (where the platform allows it).
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// Removes the temporary files [`write_atomic`] left in `dir` by the processes `remove` picks
/// (given each file's process id): after a write error a process removes its own; a run that
/// owns a folder removes all (a killed process leaves its own behind); a campaign, whose cases
/// several processes may write at once, those of processes that are gone. Returns how many it
/// removed.
pub fn remove_temporaries(dir: &Path, remove: impl Fn(u32) -> bool) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else { return 0 };
    entries
        .flatten()
        .filter(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let pid = name.strip_prefix('.').and_then(|r| r.split_once(".tmp-")).and_then(|(_, r)| r.split('-').next()?.parse().ok());
            pid.is_some_and(&remove)
        })
        .filter(|e| std::fs::remove_file(e.path()).is_ok())
        .count()
}

/// A temporary file's name in `dir` for `path`, unique per process, thread and call.
fn temporary_path(dir: &Path, path: &Path) -> PathBuf {
    static CALLS: AtomicU64 = AtomicU64::new(0);
    let call = CALLS.fetch_add(1, Ordering::Relaxed);
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "out".into());
    let thread = format!("{:?}", std::thread::current().id());
    let thread: String = thread.chars().filter(char::is_ascii_digit).collect();
    dir.join(format!(".{name}.tmp-{}-{thread}-{call}", std::process::id()))
}

fn write_and_sync(tmp: &Path, bytes: &[u8]) -> Result<()> {
    let mut f = std::fs::File::create(tmp).map_err(|e| CoreError::io(format!("creating {}", tmp.display()), e))?;
    f.write_all(bytes).map_err(|e| CoreError::io(format!("writing {}", tmp.display()), e))?;
    f.sync_all().map_err(|e| CoreError::io(format!("syncing {}", tmp.display()), e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("demcal-io-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn leftovers(dir: &Path) -> Vec<String> {
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).filter(|n| n.contains(".tmp-")).collect()
    }

    #[test]
    fn concurrent_writers_of_one_path_all_succeed_and_leave_one_whole_file() {
        let dir = scratch("concurrent");
        let path = dir.join("out.txt");
        // Each writer's content is long and its own, so a mix of two would show.
        let content = |w: usize| format!("writer {w}\n").repeat(20_000 + w);
        std::thread::scope(|s| {
            let handles: Vec<_> = (0..16)
                .map(|w| {
                    let (path, content) = (&path, &content);
                    s.spawn(move || (0..8).map(|_| write_atomic(path, content(w).as_bytes())).collect::<Result<Vec<()>>>())
                })
                .collect();
            for h in handles {
                h.join().unwrap().expect("every concurrent write succeeds");
            }
        });
        let text = std::fs::read_to_string(&path).unwrap();
        assert!((0..16).any(|w| text == content(w)), "the file is one writer's content, whole");
        assert!(leftovers(&dir).is_empty(), "no temporary file is left: {:?}", leftovers(&dir));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_error_leaves_no_temporary_file() {
        let dir = scratch("error");
        // The target is a folder: the rename fails after the temporary file was written.
        let target = dir.join("taken");
        std::fs::create_dir_all(target.join("inside")).unwrap();
        let err = write_atomic(&target, b"bytes").unwrap_err().to_string();
        assert!(err.contains("renaming") && err.contains("taken"), "{err}");
        assert!(leftovers(&dir).is_empty(), "no temporary file is left: {:?}", leftovers(&dir));
        // A folder that cannot be created (a file stands in its way) is named.
        std::fs::write(dir.join("file"), b"x").unwrap();
        let err = write_atomic(&dir.join("file").join("out.txt"), b"bytes").unwrap_err().to_string();
        assert!(err.contains("creating") && err.contains("file"), "{err}");
        assert!(leftovers(&dir).is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
