//! `demcal run` as a long job: resumed from its checkpoint bit for bit, its observables
//! written as it goes, what it keeps on a write error, progress lines off a terminal, threads.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn example() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/settle.toml")).unwrap()
}

/// The example's bed for 0.05 s (some 3,900 steps), a frame every 0.0025 s, a checkpoint
/// every 0.01 s, no snapshots.
fn short_run() -> String {
    let text = example()
        .replace("duration_s = 0.15", "duration_s = 0.05")
        .replace("every_s = 0.01", "every_s = 0.0025\ncheckpoint_every_s = 0.01")
        .replace("vtk = true", "vtk = false");
    assert!(text.contains("checkpoint_every_s = 0.01") && text.contains("duration_s = 0.05"));
    text
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("demcal-run-control-{}", std::process::id())).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn write_config(dir: &Path, text: &str) -> PathBuf {
    let path = dir.join("scene.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn demcal() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_demcal"));
    c.env_remove("RAYON_NUM_THREADS");
    c
}

fn run(args: &[&std::ffi::OsStr]) -> (bool, String) {
    let out = demcal().args(args).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stderr).to_string())
}

/// Starts `demcal run CONFIG --output OUT` and kills it (SIGKILL) as soon as its first
/// checkpoint is there, before the run ends.
fn kill_after_first_checkpoint(config: &Path, out: &Path) {
    let mut child = demcal().arg("run").arg(config).arg("--output").arg(out).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let started = Instant::now();
    while !out.join("checkpoint.bin").exists() {
        assert!(child.try_wait().unwrap().is_none(), "the run ended before its first checkpoint");
        assert!(started.elapsed() < Duration::from_secs(60), "no checkpoint after a minute");
        std::thread::sleep(Duration::from_millis(1));
    }
    let finished_early = child.try_wait().unwrap().is_some();
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!finished_early, "the run ended before it could be stopped; lengthen it");
}

/// A run killed (SIGKILL) after its first checkpoint and resumed with `--resume` ends with
/// the same final checkpoint, byte for byte, and the same observables table as the run never
/// stopped; the killed run's table already held every frame up to its checkpoint.
#[test]
fn a_killed_run_resumed_from_its_checkpoint_is_bit_identical_to_one_never_stopped() {
    let dir = scratch("resume");
    let config = write_config(&dir, &short_run());
    let (whole, stopped) = (dir.join("whole"), dir.join("stopped"));
    let (ok, err) = run(&["run".as_ref(), config.as_os_str(), "--output".as_ref(), whole.as_os_str()]);
    assert!(ok, "{err}");

    kill_after_first_checkpoint(&config, &stopped);
    let rows = std::fs::read_to_string(stopped.join("observables.csv")).unwrap().lines().count();
    // A header, the initial frame and four of 0.0025 s up to the checkpoint at 0.01 s.
    assert!(rows >= 6, "the observables up to the checkpoint were written as the run went: {rows} lines");
    let whole_rows = std::fs::read_to_string(whole.join("observables.csv")).unwrap().lines().count();
    assert!(rows < whole_rows, "stopped before the end ({rows} of {whole_rows} lines)");

    let (ok, err) = run(&["run".as_ref(), config.as_os_str(), "--resume".as_ref(), stopped.as_os_str()]);
    assert!(ok, "{err}");
    let a = std::fs::read(whole.join("checkpoint.bin")).unwrap();
    let b = std::fs::read(stopped.join("checkpoint.bin")).unwrap();
    assert!(a == b, "final checkpoints differ ({} and {} bytes)", a.len(), b.len());
    assert_eq!(
        std::fs::read_to_string(whole.join("observables.csv")).unwrap(),
        std::fs::read_to_string(stopped.join("observables.csv")).unwrap(),
        "observables"
    );
    // Resuming a finished run changes nothing.
    let (ok, err) = run(&["run".as_ref(), config.as_os_str(), "--resume".as_ref(), stopped.as_os_str()]);
    assert!(ok, "{err}");
    assert!(std::fs::read(stopped.join("checkpoint.bin")).unwrap() == a);
    // A config whose frames do not fall on the checkpoint's step is refused, before anything
    // is written.
    std::fs::create_dir_all(dir.join("other")).unwrap();
    let other = write_config(&dir.join("other"), &short_run().replace("duration_s = 0.05", "duration_s = 0.1").replace("every_s = 0.0025", "every_s = 0.0031"));
    let (ok, err) = run(&["run".as_ref(), other.as_os_str(), "--resume".as_ref(), whole.as_os_str()]);
    assert!(!ok && err.contains("not at a frame of this config"), "{err}");
}

/// A write error (the file-size limit, as a full disk gives it: EFBIG with SIGXFSZ ignored)
/// while writing the checkpoint ends the run with a message saying what was kept; the
/// half-written temporary file is removed.
#[test]
fn a_write_error_says_what_was_kept_and_leaves_no_temporary_file() {
    if Command::new("sh").arg("-c").arg("ulimit -f 1").status().map(|s| !s.success()).unwrap_or(true) {
        println!("skipped: no sh with ulimit -f here");
        return;
    }
    let dir = scratch("full");
    let config = write_config(&dir, &short_run().replace("duration_s = 0.05", "duration_s = 0.02"));
    let reference = dir.join("reference");
    let (ok, err) = run(&["run".as_ref(), config.as_os_str(), "--output".as_ref(), reference.as_os_str()]);
    assert!(ok, "{err}");
    let checkpoint_bytes = std::fs::metadata(reference.join("checkpoint.bin")).unwrap().len();
    let table_bytes = std::fs::metadata(reference.join("observables.csv")).unwrap().len();
    // Blocks of 512 B (dash) or 1 KiB (bash): either way below the checkpoint, above the table.
    let blocks = checkpoint_bytes / 2 / 1024;
    assert!(blocks * 512 > 4 * table_bytes, "a checkpoint of {checkpoint_bytes} B against a table of {table_bytes} B");
    let limited = dir.join("limited");
    let out = Command::new("sh")
        .arg("-c")
        .arg(format!("trap '' XFSZ; ulimit -f {blocks}; exec \"$0\" \"$@\""))
        .arg(env!("CARGO_BIN_EXE_demcal"))
        .arg("run")
        .arg(&config)
        .arg("--output")
        .arg(&limited)
        .env_remove("RAYON_NUM_THREADS")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("checkpoint.bin") && err.contains("kept in") && err.contains("observables.csv up to t = 0.01") && err.contains("(5 frames)"), "{err}");
    let left: Vec<String> = std::fs::read_dir(&limited).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().to_string()).collect();
    assert!(left.iter().all(|n| !n.contains(".tmp")), "temporary files left: {left:?}");
    let rows = std::fs::read_to_string(limited.join("observables.csv")).unwrap().lines().count();
    assert_eq!(rows, 6, "the header and the frames up to the failed checkpoint");
}

/// Where stderr is not a terminal, progress comes as lines with the stage, the simulated time,
/// the steps per second and the time left.
#[test]
fn progress_off_a_terminal_is_printed_as_lines() {
    let dir = scratch("progress");
    let config = write_config(&dir, &short_run().replace("duration_s = 0.05", "duration_s = 0.01"));
    let out = dir.join("out");
    let (ok, err) = run(&["run".as_ref(), config.as_os_str(), "--output".as_ref(), out.as_os_str(), "--progress-every-s".as_ref(), "0.000001".as_ref()]);
    assert!(ok, "{err}");
    let line = err.lines().find(|l| l.starts_with("simulating: t = ")).unwrap_or_else(|| panic!("no progress line: {err}"));
    assert!(line.contains(" of 0.01 s, step ") && line.contains(" steps/s, eta ") && line.ends_with(" s"), "{line}");
    let (ok, err) = run(&["run".as_ref(), config.as_os_str(), "--output".as_ref(), out.as_os_str()]);
    assert!(ok && !err.contains("simulating: t = "), "none within the default 10 s: {err}");
}

/// `--threads` is documented with its defaults; 0 takes all cores, more than the cores is
/// warned about; RAYON_NUM_THREADS counts where `--threads` is not given; the observables are
/// the same bits whatever the count; `--max-frames` allows a run `max_frames` refuses.
#[test]
fn threads_and_frame_allowance_from_the_command_line() {
    let help = demcal().args(["run", "--help"]).output().unwrap();
    let help = String::from_utf8_lossy(&help.stdout).to_string();
    assert!(
        help.contains("--threads")
            && help.contains("0 means all cores")
            && help.contains("RAYON_NUM_THREADS")
            && help.contains("default 1")
            && help.contains("a rig's 2"),
        "{help}"
    );
    assert!(help.contains("--resume") && help.contains("--max-frames") && help.contains("--progress-every-s"), "{help}");

    let dir = scratch("threads");
    let config = write_config(&dir, &short_run().replace("duration_s = 0.05", "duration_s = 0.005"));
    let cores = std::thread::available_parallelism().unwrap().get();
    let table = |name: &str, args: &[&str], env: Option<&str>| {
        let out_dir = dir.join(name);
        let mut c = demcal();
        c.arg("run").arg(&config).arg("--output").arg(&out_dir).args(args);
        if let Some(e) = env {
            c.env("RAYON_NUM_THREADS", e);
        }
        let out = c.output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(out.status.success(), "{err}");
        (std::fs::read_to_string(out_dir.join("observables.csv")).unwrap(), err)
    };
    let (one, err) = table("one", &[], None);
    assert!(err.contains(", 1 thread\n") || err.contains(", 1 thread"), "{err}");
    let (all, err) = table("all", &["--threads", "0"], None);
    assert!(err.contains(&format!(", {cores} thread")) && !err.contains("warning"), "{err}");
    let (many, err) = table("many", &["--threads", &(cores + 1).to_string()], None);
    assert!(err.contains(&format!("warning: --threads asks for {} threads on {cores} cores", cores + 1)), "{err}");
    let (env, err) = table("env", &[], Some("2"));
    assert!(err.contains(", 2 threads"), "{err}");
    assert!(one == all && one == many && one == env, "the same bits whatever the thread count");

    let frames = short_run().replace("duration_s = 0.05", "duration_s = 0.0005").replace("every_s = 0.0025", "every_s = 1e-300");
    let config = write_config(&dir, &frames.replace("checkpoint_every_s = 0.01", "max_frames = 5"));
    let (ok, err) = run(&["run".as_ref(), config.as_os_str(), "--output".as_ref(), dir.join("frames").as_os_str()]);
    assert!(!ok && err.contains("max_frames = 5"), "{err}");
    let (ok, err) = run(&["run".as_ref(), config.as_os_str(), "--output".as_ref(), dir.join("frames").as_os_str(), "--max-frames".as_ref(), "100".as_ref()]);
    assert!(ok, "{err}");
}

/// A resumed run with snapshots ends with the ParaView collections and frames of the run never
/// stopped: `particles.pvd` lists every frame with its time, the frames after the checkpoint
/// written again.
#[test]
fn a_resumed_run_continues_its_paraview_series() {
    let dir = scratch("resume-vtk");
    let config = write_config(&dir, &short_run().replace("vtk = false", "vtk = true"));
    let (whole, stopped) = (dir.join("whole"), dir.join("stopped"));
    let (ok, err) = run(&["run".as_ref(), config.as_os_str(), "--output".as_ref(), whole.as_os_str()]);
    assert!(ok, "{err}");
    kill_after_first_checkpoint(&config, &stopped);
    let (ok, err) = run(&["run".as_ref(), config.as_os_str(), "--resume".as_ref(), stopped.as_os_str()]);
    assert!(ok, "{err}");
    for name in ["particles.pvd", "walls.pvd"] {
        let (a, b) = (std::fs::read_to_string(whole.join(name)).unwrap(), std::fs::read_to_string(stopped.join(name)).unwrap());
        assert_eq!(a, b, "{name}");
        assert_eq!(a.matches("<DataSet").count(), 21, "{name}: the initial frame and 20 of 0.0025 s");
    }
    let last = "particles_00020.vtp";
    assert!(std::fs::read(whole.join(last)).unwrap() == std::fs::read(stopped.join(last)).unwrap(), "{last} differs");
}
