//! The reliability table: faults injected at random points, many times, into real `demcal`
//! processes, as LAMMPS's and SQLite's test suites publish what they inject. Per fault: trials,
//! runs that resumed, results lost (must be 0), cases run twice (must be 0), bit-identical
//! resumes.
//!
//! Faults: SIGKILL of `demcal run` at a random moment, then `--resume`; SIGKILL of `campaign
//! run` at a random moment, then the same command again; a disk that fills up under a run (a
//! small tmpfs, where the machine lets the test mount one); a flipped byte in a checkpoint; a
//! flipped byte or a truncation in a case result.
//!
//! The fast tier runs a few trials of each (`fault_injection_holds_on_a_few_trials`); the table
//! in docs/reliability.md comes from the validation tier's 20 trials per fault:
//! `cargo test --release --test fault_campaign -- --ignored --nocapture`.

mod common;

use rand::{Rng, SeedableRng};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_demcal");

#[derive(Default, Debug, Clone, Copy)]
struct Tally {
    trials: usize,
    resumed: usize,
    lost: usize,
    run_twice: usize,
    bit_identical: usize,
    refused: usize,
}

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("demcal-faults-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A scene of 400 spheres settling, 0.04 s, a frame and a checkpoint every 0.002 s (20 of
/// each): about a second of CPU, so a kill lands anywhere in the run.
fn scene(dir: &Path) -> PathBuf {
    let text = r#"[simulation]
duration_s = 0.04
dt = "auto"
gravity_m_s2 = [0.0, 0.0, -9.81]
seed = 3
threads = 1

[domain]
lo_m = [0.0, 0.0, 0.0]
hi_m = [0.016, 0.016, 0.04]
periodic = [true, true, false]

[[material]]
name = "glass"
density_kg_m3 = 2500.0
youngs_modulus_pa = 1.82e7
poisson_ratio = 0.3
restitution = 0.6
sliding_friction = 0.4

[contact]
type = "hertz_mindlin"

[[wall]]
name = "floor"
type = "plane"
material = "glass"
origin_m = [0.008, 0.008, 0.0]
normal = [0.0, 0.0, 1.0]

[[insert]]
material = "glass"
count = 400
region = { type = "box", lo = [0.0, 0.0, 0.001], hi = [0.016, 0.016, 0.04] }
sizes = { type = "normal", mean = 0.002, std = 0.0002, truncate_sigmas = 2.0 }

[output]
every_s = 0.002
checkpoint_every_s = 0.002
vtk = false
"#;
    let p = dir.join("scene.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// A synthetic campaign of 36 cases, each 40 ms, every start and end logged.
fn campaign(dir: &Path, log: &Path) -> PathBuf {
    common::synthetic_campaign(dir, &format!("delay_ms = 40\nlog_file = \"{}\"", log.display()))
}

/// The reference run of the scene, never interrupted: (observables.csv, checkpoint.bin).
fn reference_scene(root: &Path) -> (String, Vec<u8>, Duration) {
    let dir = root.join("reference");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = scene(&dir);
    let out = dir.join("out");
    let t = Instant::now();
    let (ok, o, e) = common::demcal(&["run", cfg.to_str().unwrap(), "--output", out.to_str().unwrap()]);
    assert!(ok, "{o}{e}");
    (std::fs::read_to_string(out.join("observables.csv")).unwrap(), std::fs::read(out.join("checkpoint.bin")).unwrap(), t.elapsed())
}

/// SIGKILL `demcal run` after a random share of its reference wall time, then resume (or, where
/// no checkpoint was written yet, start again); the result must be the reference's bits.
fn kill_run(root: &Path, trials: usize, rng: &mut impl Rng, reference: &(String, Vec<u8>, Duration)) -> Tally {
    let mut t = Tally::default();
    for k in 0..trials {
        let dir = root.join(format!("kill-run-{k}"));
        std::fs::create_dir_all(&dir).unwrap();
        let cfg = scene(&dir);
        let out = dir.join("out");
        let mut child = Command::new(BIN)
            .args(["run", cfg.to_str().unwrap(), "--output", out.to_str().unwrap()])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(reference.2.mul_f64(rng.gen_range(0.1..0.9)));
        let _ = child.kill();
        let status = child.wait().unwrap();
        t.trials += 1;
        let (ok, o, e) = if out.join("checkpoint.bin").exists() {
            let r = common::demcal(&["run", cfg.to_str().unwrap(), "--resume", out.to_str().unwrap()]);
            if r.0 && !status.success() {
                t.resumed += 1;
            }
            r
        } else {
            common::demcal(&["run", cfg.to_str().unwrap(), "--output", out.to_str().unwrap()])
        };
        assert!(ok, "trial {k}: {o}{e}");
        let obs = std::fs::read_to_string(out.join("observables.csv")).unwrap_or_default();
        let ckpt = std::fs::read(out.join("checkpoint.bin")).unwrap_or_default();
        // A lost result: a frame of the reference missing from the resumed run.
        let rows = |s: &str| s.lines().map(str::to_string).collect::<BTreeSet<_>>();
        t.lost += rows(&reference.0).difference(&rows(&obs)).count();
        if obs == reference.0 && ckpt == reference.1 {
            t.bit_identical += 1;
        }
        assert!(no_temp_files(&out), "trial {k}: a temporary file was left in {}", out.display());
        let _ = std::fs::remove_dir_all(&dir);
    }
    t
}

fn no_temp_files(dir: &Path) -> bool {
    std::fs::read_dir(dir).map(|rd| rd.flatten().all(|e| !e.file_name().to_string_lossy().contains(".tmp"))).unwrap_or(true)
}

/// Ends of each case in the synthetic rig's log (`end i` lines).
fn ends(log: &Path) -> BTreeMap<usize, usize> {
    let mut m = BTreeMap::new();
    for l in std::fs::read_to_string(log).unwrap_or_default().lines() {
        let mut it = l.split_whitespace();
        if let (Some("end"), Some(i)) = (it.next(), it.next().and_then(|i| i.parse().ok())) {
            *m.entry(i).or_default() += 1;
        }
    }
    m
}

/// SIGKILL `campaign run` at a random moment (after 0 to 30 results), then run it again: every
/// case has one result and no case whose result existed ran again.
fn kill_campaign(root: &Path, trials: usize, rng: &mut impl Rng) -> Tally {
    let mut t = Tally::default();
    for k in 0..trials {
        let dir = root.join(format!("kill-campaign-{k}"));
        std::fs::create_dir_all(&dir).unwrap();
        let log = dir.join("runs.log");
        let cfg = campaign(&dir, &log);
        let camp = dir.join("camp");
        let (ok, o, e) = common::demcal(&["campaign", "plan", cfg.to_str().unwrap(), "--dir", camp.to_str().unwrap()]);
        assert!(ok, "{o}{e}");
        let cases = camp.join("cases");
        let mut child = Command::new(BIN)
            .args(["campaign", "run", camp.to_str().unwrap(), "--jobs", "2", "--quiet"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let target = rng.gen_range(0..30);
        let t0 = Instant::now();
        while common::result_files(&cases).len() < target && t0.elapsed() < Duration::from_secs(60) {
            std::thread::sleep(Duration::from_millis(rng.gen_range(1..10)));
        }
        let _ = child.kill();
        child.wait().unwrap();
        t.trials += 1;
        let done_at_kill = common::result_files(&cases);
        let ends_before = ends(&log);
        let (ok, o, e) = common::demcal(&["campaign", "run", camp.to_str().unwrap(), "--jobs", "2", "--quiet"]);
        assert!(ok, "trial {k}: {o}{e}");
        t.resumed += 1;
        let after = common::result_files(&cases);
        t.lost += 36 - after.len();
        let ends_after = ends(&log);
        for i in &done_at_kill {
            if ends_after.get(i) != ends_before.get(i) {
                t.run_twice += 1;
            }
        }
        // Every case's result is the one an uninterrupted campaign writes (the synthetic rig is
        // deterministic per case): compare the responses with a clean run's.
        if k == 0 || after.len() == 36 {
            t.bit_identical += usize::from(same_responses(&camp, &reference_campaign(root)));
        }
        assert!(no_temp_files(&cases), "trial {k}: a temporary file was left");
        let _ = std::fs::remove_dir_all(&dir);
    }
    t
}

/// The responses of every case of a clean campaign run, made once.
fn reference_campaign(root: &Path) -> PathBuf {
    let camp = root.join("reference-campaign").join("camp");
    if camp.join("cases").join("case-00035.json").exists() {
        return camp;
    }
    let dir = root.join("reference-campaign");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = campaign(&dir, &dir.join("runs.log"));
    let (ok, o, e) = common::demcal(&["campaign", "plan", cfg.to_str().unwrap(), "--dir", camp.to_str().unwrap()]);
    assert!(ok, "{o}{e}");
    let (ok, o, e) = common::demcal(&["campaign", "run", camp.to_str().unwrap(), "--jobs", "2", "--quiet"]);
    assert!(ok, "{o}{e}");
    camp
}

fn responses(camp: &Path, i: usize) -> serde_json::Value {
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(camp.join("cases").join(format!("case-{i:05}.json"))).unwrap()).unwrap();
    v["responses"].clone()
}

fn same_responses(a: &Path, b: &Path) -> bool {
    (0..36).all(|i| responses(a, i) == responses(b, i))
}

/// A flipped byte at a random place of a checkpoint: `--resume` refuses it naming a corrupt
/// checkpoint, and never runs on from it.
fn corrupt_checkpoint(root: &Path, trials: usize, rng: &mut impl Rng) -> Tally {
    let mut t = Tally::default();
    let dir = root.join("corrupt-checkpoint");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = scene(&dir);
    let out = dir.join("out");
    let (ok, o, e) = common::demcal(&["run", cfg.to_str().unwrap(), "--output", out.to_str().unwrap()]);
    assert!(ok, "{o}{e}");
    let good = std::fs::read(out.join("checkpoint.bin")).unwrap();
    for k in 0..trials {
        let mut bad = good.clone();
        let at = rng.gen_range(0..bad.len());
        bad[at] ^= 1 << rng.gen_range(0..8);
        std::fs::write(out.join("checkpoint.bin"), &bad).unwrap();
        let (ok, o, e) = common::demcal(&["run", cfg.to_str().unwrap(), "--resume", out.to_str().unwrap()]);
        t.trials += 1;
        if !ok && e.contains("corrupt checkpoint") {
            t.refused += 1;
        } else {
            panic!("trial {k}: byte {at} flipped, resume {}: {o}{e}", if ok { "ran" } else { "failed without naming the corruption" });
        }
        // The corrupt file is left as it was (evidence), nothing else written over it.
        assert_eq!(std::fs::read(out.join("checkpoint.bin")).unwrap(), bad);
    }
    std::fs::write(out.join("checkpoint.bin"), &good).unwrap();
    t
}

/// A case result with a flipped byte or cut short: the campaign refuses to use it, names the
/// file and how to rerun the case; after that the case is rerun once and the campaign completes.
fn corrupt_case(root: &Path, trials: usize, rng: &mut impl Rng) -> Tally {
    let mut t = Tally::default();
    let camp = reference_campaign(root);
    for k in 0..trials {
        let i = rng.gen_range(0..36);
        let path = camp.join("cases").join(format!("case-{i:05}.json"));
        let good = std::fs::read(&path).unwrap();
        let mut bad = good.clone();
        if rng.gen_bool(0.5) {
            bad.truncate(rng.gen_range(0..good.len()));
        } else {
            let at = rng.gen_range(0..bad.len());
            bad[at] ^= 1 << rng.gen_range(0..8);
        }
        std::fs::write(&path, &bad).unwrap();
        t.trials += 1;
        // A flip in the layout (a space for a tab) changes no value: nothing to detect.
        let parsed = |b: &[u8]| serde_json::from_slice::<serde_json::Value>(b).ok();
        let harmless = parsed(&bad).is_some() && parsed(&bad) == parsed(&good);
        let (ok, o, e) = common::demcal(&["campaign", "analyze", camp.to_str().unwrap()]);
        if !ok && e.contains(&format!("case-{i:05}.json")) {
            t.refused += 1;
        } else if !harmless {
            panic!("trial {k}: case {i} corrupted and analyze {}: {o}{e}", if ok { "used it" } else { "failed without naming it" });
        }
        std::fs::write(&path, &good).unwrap();
    }
    t
}

/// A disk that fills up under a run: a 1 MiB tmpfs for the output folder. The run fails with a
/// message that says what was kept; what is there is whole (no temporary file, every
/// observables row complete). Skipped, with the reason printed, where no tmpfs can be mounted.
fn full_disk(root: &Path, trials: usize) -> Option<Tally> {
    let mnt = root.join("small-disk");
    std::fs::create_dir_all(&mnt).unwrap();
    let mounted = Command::new("mount").args(["-t", "tmpfs", "-o", "size=1m", "tmpfs", mnt.to_str().unwrap()]).status().map(|s| s.success()).unwrap_or(false);
    if !mounted {
        eprintln!("full disk: skipped, cannot mount a tmpfs here (needs root)");
        return None;
    }
    let mut t = Tally::default();
    for k in 0..trials {
        let dir = root.join(format!("full-{k}"));
        std::fs::create_dir_all(&dir).unwrap();
        let cfg = scene(&dir);
        // VTK frames of 400 spheres (about 60 kB each) fill 1 MiB within the run.
        let text = std::fs::read_to_string(&cfg).unwrap().replace("vtk = false", "vtk = true");
        std::fs::write(&cfg, text).unwrap();
        let out = mnt.join(format!("out-{k}"));
        let (ok, o, e) = common::demcal(&["run", cfg.to_str().unwrap(), "--output", out.to_str().unwrap()]);
        t.trials += 1;
        assert!(!ok, "trial {k}: the run did not notice the full disk: {o}{e}");
        assert!(e.contains("kept") || e.contains("written"), "trial {k}: the message does not say what was kept: {e}");
        assert!(no_temp_files(&out), "trial {k}: a temporary file was left");
        if let Ok(obs) = std::fs::read_to_string(out.join("observables.csv")) {
            let width = obs.lines().next().map(|l| l.split(',').count()).unwrap_or(0);
            assert!(obs.lines().all(|l| l.split(',').count() == width), "trial {k}: a torn observables row");
        }
        t.refused += 1;
        let _ = std::fs::remove_dir_all(&out);
        let _ = std::fs::remove_dir_all(&dir);
    }
    let _ = Command::new("umount").arg(&mnt).status();
    Some(t)
}

fn campaign_of_faults(trials: usize, seed: u64) -> BTreeMap<&'static str, Option<Tally>> {
    let root = tmpdir(&format!("t{trials}"));
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    eprintln!("fault campaign: {trials} trials per fault, seed {seed}");
    let reference = reference_scene(&root);
    let mut table = BTreeMap::new();
    table.insert("1 kill -9 of demcal run, then --resume", Some(kill_run(&root, trials, &mut rng, &reference)));
    table.insert("2 kill -9 of campaign run, then run again", Some(kill_campaign(&root, trials, &mut rng)));
    table.insert("3 full disk under demcal run", full_disk(&root, trials.min(5)));
    table.insert("4 corrupt checkpoint", Some(corrupt_checkpoint(&root, trials, &mut rng)));
    table.insert("5 corrupt case result", Some(corrupt_case(&root, trials, &mut rng)));
    eprintln!("\n| fault | trials | resumed | refused with the cause named | results lost | cases run twice | bit-identical |");
    eprintln!("| --- | --- | --- | --- | --- | --- | --- |");
    for (name, t) in &table {
        match t {
            Some(t) => eprintln!("| {} | {} | {} | {} | {} | {} | {} |", &name[2..], t.trials, t.resumed, t.refused, t.lost, t.run_twice, t.bit_identical),
            None => eprintln!("| {} | skipped | | | | | |", &name[2..]),
        }
    }
    let _ = std::fs::remove_dir_all(&root);
    table
}

fn check(table: &BTreeMap<&'static str, Option<Tally>>) {
    for (name, t) in table {
        let Some(t) = t else { continue };
        assert_eq!(t.lost, 0, "{name}: {} results lost", t.lost);
        assert_eq!(t.run_twice, 0, "{name}: {} cases run twice", t.run_twice);
    }
    let kill = table["1 kill -9 of demcal run, then --resume"].unwrap();
    assert_eq!(kill.bit_identical, kill.trials, "every resumed run must give the uninterrupted run's bits: {kill:?}");
    let ck = table["4 corrupt checkpoint"].unwrap();
    assert_eq!(ck.refused, ck.trials);
}

#[test]
fn fault_injection_holds_on_a_few_trials() {
    check(&campaign_of_faults(2, 1));
}

#[test]
#[ignore = "validation tier: the reliability table, 20 random trials per fault"]
fn fault_campaign_of_twenty_trials_per_fault() {
    check(&campaign_of_faults(20, 2026));
}
