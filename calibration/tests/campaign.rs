//! Campaigns on rigs defined here (the toolkit needs no concrete rig): failures and panics are
//! recorded without stopping the others, results are atomic and checked against the plan,
//! undefined responses are kept as null, each case is timed on its own.

use demcal_calibration::campaign::{Campaign, CaseOutcome, CaseStatus, RunOptions};
use demcal_calibration::cputime::{thread_cpu_s, CpuMeasure};
use demcal_calibration::measured::MeasuredFile;
use demcal_calibration::optimize::NoObserver;
use demcal_calibration::workflow::{calibrate_material, CalibrateOptions, CalibrationSettings};
use demcal_core::registry::{Builder, Entry, Origin, PluginInfo, PluginKind, Registry};
use demcal_core::rig::{ResponseSpec, Rig, RigContext, RigOutput};
use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

/// y = 2 x + z; fails when x > 0.75 (error) and panics when x < 0.05. Also `w` = x, undefined
/// (NaN, with a reason) where z > 0.5, and `preshear_converged`, 0 where x = 0.1.
struct Line {
    x: f64,
    z: f64,
}

impl Rig for Line {
    fn response_specs(&self) -> Vec<ResponseSpec> {
        let spec = |n: &str| ResponseSpec { name: n.into(), unit: "-".into(), description: n.into() };
        vec![spec("y"), spec("w"), spec("preshear_converged")]
    }
    fn run(&self, ctx: &RigContext<'_>) -> demcal_core::Result<RigOutput> {
        assert_eq!(ctx.threads, 1, "campaign cases run single-threaded");
        if self.x > 0.75 {
            return Err(demcal_core::CoreError::Rig { rig: "line".into(), message: format!("x = {} is too large", self.x) });
        }
        if self.x < 0.05 {
            panic!("x = {} is too small", self.x);
        }
        let mut o = RigOutput::default();
        o.push("y", "-", 2.0 * self.x + self.z);
        o.push("w", "-", if self.z > 0.5 { f64::NAN } else { self.x });
        o.push("preshear_converged", "-", if (self.x - 0.1).abs() < 1e-12 { 0.0 } else { 1.0 });
        if self.z > 0.5 {
            o.details = serde_json::json!({ "undefined": { "w": "w has no value where z > 0.5" } });
        }
        Ok(o)
    }
}

thread_local! {
    /// Cases in progress on this thread.
    static DEPTH: Cell<usize> = const { Cell::new(0) };
}
/// The most cases ever in progress on one thread at once.
static MAX_DEPTH: AtomicUsize = AtomicUsize::new(0);

/// Burns at least `s` seconds of CPU on the calling thread.
fn burn(s: f64) {
    let t0 = thread_cpu_s();
    let mut x = 0u64;
    while thread_cpu_s() - t0 < s {
        for i in 0..10_000u64 {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(i);
        }
        std::hint::black_box(x);
    }
}

/// Works as the engine does: in a one-thread pool of its own, one `install` per step, here
/// 10 steps of 3 ms CPU each.
struct Pooled;

impl Rig for Pooled {
    fn response_specs(&self) -> Vec<ResponseSpec> {
        vec![ResponseSpec { name: "y".into(), unit: "-".into(), description: "1".into() }]
    }
    fn run(&self, _: &RigContext<'_>) -> demcal_core::Result<RigOutput> {
        let depth = DEPTH.with(|d| {
            d.set(d.get() + 1);
            d.get()
        });
        MAX_DEPTH.fetch_max(depth, Ordering::SeqCst);
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        for _ in 0..10 {
            pool.install(|| burn(0.003));
        }
        DEPTH.with(|d| d.set(d.get() - 1));
        let mut o = RigOutput::default();
        o.push("y", "-", 1.0);
        Ok(o)
    }
}

fn registry() -> Registry {
    let mut r = Registry::empty();
    let build = |t: &toml::Table, _: &Registry| -> demcal_core::Result<Box<dyn Rig>> {
        let num = |k: &str| t.get("model").and_then(|m| m.get(k)).and_then(|v| v.as_float()).unwrap_or(0.0);
        Ok(Box::new(Line { x: num("x"), z: num("z") }))
    };
    let pooled = |_: &toml::Table, _: &Registry| -> demcal_core::Result<Box<dyn Rig>> { Ok(Box::new(Pooled)) };
    for (name, b) in [("line", Builder::Rig(Arc::new(build))), ("pooled", Builder::Rig(Arc::new(pooled)))] {
        r.insert(Entry {
            info: PluginInfo { kind: PluginKind::Rig, name: name.into(), description: "test".into(), params: vec![], origin: Origin::Builtin },
            builder: b,
        })
        .unwrap();
    }
    r
}

fn setup(name: &str, levels: &str) -> (PathBuf, PathBuf) {
    let d = std::env::temp_dir().join(format!("demcal-campaign-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    let cfg = format!(
        "schema = \"demcal-campaign/1\"\n[design]\nkind = \"full_factorial\"\n[[design.factor]]\nname = \"x_star\"\nlevels = {levels}\n[[design.factor]]\nname = \"z\"\nlevels = [0.0, 1.0]\n\n[rig]\ntype = \"line\"\nscale = 10.0\n[rig.model]\nx = 0.0\n\n[references]\nL = \"scale\"\n\n[[space]]\nfactor = \"x_star\"\npath = \"model.x\"\ndivide = [\"L\"]\n[[space]]\nfactor = \"z\"\npath = \"model.z\"\n"
    );
    let p = d.join("c.toml");
    std::fs::write(&p, cfg).unwrap();
    (d, p)
}

#[test]
fn failures_are_recorded_and_the_rest_complete() {
    let reg = registry();
    let (d, cfg) = setup("fail", "[0.1, 1.0, 5.0, 9.0]");
    let plan = Campaign::plan_from_config(&cfg, &reg).unwrap();
    let c = Campaign::create(&d.join("camp"), &plan, false).unwrap();
    // x = x_star / L: 0.01 panics, 0.9 fails, 0.1 and 0.5 run.
    let s = c.run(&reg, &RunOptions { jobs: Some(2), ..Default::default() }).unwrap();
    assert_eq!((s.ran, s.failed, s.skipped), (8, 4, 0));
    let st = c.status().unwrap();
    assert_eq!((st.ok, st.failed.len(), st.pending.len()), (4, 4, 0));
    assert!(st.failed.iter().any(|(_, e)| e.contains("panicked") && e.contains("too small")), "{:?}", st.failed);
    assert!(st.failed.iter().any(|(_, e)| e.contains("too large")), "{:?}", st.failed);
    let r = c.load_result(5).unwrap().unwrap();
    assert_eq!(r.status, CaseStatus::Ok);
    assert!((r.responses["y"].value.unwrap() - (2.0 * 0.5 + 1.0)).abs() < 1e-12 && (r.inputs["model.x"] - 0.5).abs() < 1e-12);
    // An undefined response is kept as null with the rig's reason, and the case stays ok.
    assert_eq!(r.responses["w"].value, None);
    assert_eq!(r.responses["w"].reason.as_deref(), Some("w has no value where z > 0.5"));
    assert!(r.wall_s > 0.0 && r.cpu_s.is_some());
    // Analyses stop at failed cases, naming them and the command that reruns them.
    let e = c.dataset(&["y".to_string()], false).unwrap_err().to_string();
    assert!(e.contains("4 of 8 cases failed") && e.contains("too large") && e.contains("--retry-failed") && e.contains("--skip-failed"), "{e}");
    // Without them, a response every usable case defines is enough; `w` is not.
    assert_eq!(c.dataset(&["y".to_string()], true).unwrap().rows.len(), 4);
    let e = c.dataset(&["y".to_string(), "w".to_string()], true).unwrap_err().to_string();
    assert!(e.contains("`w` in cases 3, 5") && e.contains("case 3: w has no value where z > 0.5"), "{e}");
    // A second run has nothing to do; retry_failed reruns exactly the failed cases.
    assert_eq!(c.run(&reg, &RunOptions::default()).unwrap().ran, 0);
    assert_eq!(c.run(&reg, &RunOptions { retry_failed: true, ..Default::default() }).unwrap().ran, 4);
    assert_eq!(c.run_case(&reg, 5, false).unwrap(), CaseOutcome::Skipped);
    let e = c.dataset(&["y".to_string()], false).unwrap_err().to_string();
    assert!(e.contains("4 of 8 cases failed"), "{e}");
    let (csv, n) = c.collect().unwrap();
    assert_eq!(n, 8);
    assert_eq!(std::fs::read_to_string(csv).unwrap().lines().count(), 9);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn results_of_another_plan_are_rejected() {
    let reg = registry();
    let (d, cfg) = setup("stale", "[1.0, 5.0]");
    let plan = Campaign::plan_from_config(&cfg, &reg).unwrap();
    let dir = d.join("camp");
    let c = Campaign::create(&dir, &plan, false).unwrap();
    c.run_case(&reg, 0, false).unwrap();
    // Re-planning the same plan is idempotent and keeps the results.
    let c = Campaign::create(&dir, &plan, false).unwrap();
    assert!(c.load_result(0).unwrap().is_some());
    // A changed plan needs --force, which removes the old results.
    let mut other = plan.clone();
    other.design.cases[0].values[0] = 2.0;
    let e = Campaign::create(&dir, &other, false).err().unwrap().to_string();
    assert!(e.contains("different plan") && e.contains("--force"), "{e}");
    // A result copied in from another plan is named, with the fix.
    let c2 = Campaign::create(&d.join("camp2"), &other, false).unwrap();
    std::fs::copy(c.case_path(0), c2.case_path(0)).unwrap();
    let e = c2.load_result(0).unwrap_err().to_string();
    assert!(e.contains("another plan") && e.contains("delete"), "{e}");
    // Atomic writes leave no temp files behind.
    assert!(std::fs::read_dir(dir.join("cases")).unwrap().flatten().all(|e| !e.file_name().to_string_lossy().contains(".tmp-")));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn each_worker_runs_one_case_at_a_time_and_times_it_with_its_pools() {
    let reg = registry();
    let (d, cfg) = setup("pooled", "[1.0, 2.0, 3.0]");
    std::fs::write(&cfg, std::fs::read_to_string(&cfg).unwrap().replace("type = \"line\"", "type = \"pooled\"")).unwrap();
    let plan = Campaign::plan_from_config(&cfg, &reg).unwrap();
    let c = Campaign::create(&d.join("camp"), &plan, false).unwrap();
    let s = c.run(&reg, &RunOptions { jobs: Some(2), ..Default::default() }).unwrap();
    assert_eq!((s.ran, s.failed), (6, 0));
    // A worker waiting for a case's own pool never starts another case meanwhile.
    assert_eq!(MAX_DEPTH.load(Ordering::SeqCst), 1);
    for r in c.results().unwrap() {
        let cpu = r.cpu_s.unwrap();
        // 30 ms of CPU on the case's pool: counted where the clock follows the case's threads.
        match r.cpu_measure.unwrap() {
            CpuMeasure::CaseThreads => assert!(cpu >= 0.03, "case {}: {cpu} s", r.index),
            CpuMeasure::WorkerThread => eprintln!("the task clock is not available here; case {} counted {cpu} s on its worker", r.index),
        }
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn calibration_refuses_cases_whose_preshear_did_not_converge() {
    let reg = registry();
    let (d, cfg) = setup("unconverged", "[1.0, 5.0]");
    let plan = Campaign::plan_from_config(&cfg, &reg).unwrap();
    let c = Campaign::create(&d.join("camp"), &plan, false).unwrap();
    c.run(&reg, &RunOptions::default()).unwrap();
    let measured = MeasuredFile::parse(
        "schema = \"measured-powders/1\"\n[[material]]\nname = \"m\"\nshear_cell = [ { sigma_end_kpa = 2.0, phi_inc_deg = 30, cohesion_kpa = 0.1 } ]\n",
        Path::new("m.toml"),
    )
    .unwrap();
    let m = measured.material("m").unwrap();
    let settings = CalibrationSettings::default();
    let e = calibrate_material(&c, m, &settings, &CalibrateOptions::default(), &mut NoObserver).unwrap_err().to_string();
    // x_star = 1.0 gives x = 0.1: cases 0 and 1.
    assert!(e.contains("2 of 4 cases did not reach steady state") && e.contains("cases 0, 1") && e.contains("--allow-unconverged"), "{e}");
    // Told to use them, it goes on (and stops at what this campaign lacks for a calibration).
    let opts = CalibrateOptions { allow_unconverged: true, ..Default::default() };
    let e = calibrate_material(&c, m, &settings, &opts, &mut NoObserver).unwrap_err().to_string();
    assert!(!e.contains("steady state"), "{e}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_replan_keeps_the_cases_whose_config_is_unchanged_and_replicates_get_their_seeds() {
    let reg = registry();
    let (d, cfg) = setup("replan", "[1.0, 5.0]");
    // Two seeds per design point (`seed_key`): replicate r runs at the base seed + r.
    let text = std::fs::read_to_string(&cfg).unwrap().replace("kind = \"full_factorial\"", "kind = \"full_factorial\"\nreplicates = 2");
    let text = text.replace("scale = 10.0", "scale = 10.0\nseed = 7").replacen(
        "schema = \"demcal-campaign/1\"",
        "schema = \"demcal-campaign/1\"\nseed_key = \"seed\"",
        1,
    );
    std::fs::write(&cfg, &text).unwrap();
    let plan = Campaign::plan_from_config(&cfg, &reg).unwrap();
    assert_eq!(plan.design.cases.len(), 8);
    let dir = d.join("camp");
    let c = Campaign::create(&dir, &plan, false).unwrap();
    c.run(&reg, &RunOptions { jobs: Some(2), ..Default::default() }).unwrap();
    let seeds: Vec<f64> = c.results().unwrap().iter().map(|r| r.inputs["seed"]).collect();
    assert_eq!(seeds, [7.0, 7.0, 7.0, 7.0, 8.0, 8.0, 8.0, 8.0]);
    let m = demcal_calibration::library::Manifest::of(&c, demcal_calibration::library::Provenance { demcal_version: "t".into(), commit: "c".into() }).unwrap();
    assert_eq!((m.cases, m.ok, m.seeds.clone()), (8, 8, vec![7, 8]));
    assert_eq!(m.config_hash, c.fingerprint);
    // A third x level: the 8 computed cases keep their results under their new indices, the
    // 4 new ones are pending.
    std::fs::write(&cfg, text.replace("levels = [1.0, 5.0]", "levels = [1.0, 3.0, 5.0]")).unwrap();
    let wider = Campaign::plan_from_config(&cfg, &reg).unwrap();
    assert!(Campaign::create(&dir, &wider, false).is_err(), "a different plan needs --force");
    let c2 = Campaign::create(&dir, &wider, true).unwrap();
    let st = c2.status().unwrap();
    assert_eq!((st.total, st.ok, st.pending.len()), (12, 8, 4));
    for i in 0..12 {
        if let Some(r) = c2.load_result(i).unwrap() {
            assert_eq!(r.factors["x_star"], wider.design.cases[i].values[0]);
            assert_eq!(r.config_hash.as_deref(), Some(Campaign::case_config_hash(&wider, i).unwrap().as_str()));
        }
    }
    assert_eq!(c2.run(&reg, &RunOptions::default()).unwrap().ran, 4);
    let _ = std::fs::remove_dir_all(&d);
}

/// A kept run is read back for the same config and redone for another, whose folder starts
/// empty: no file of the old run outlives it.
#[test]
fn a_kept_run_is_reused_for_its_config_and_replaced_whole_for_another() {
    let reg = registry();
    let dir = std::env::temp_dir().join(format!("demcal-kept-run-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let cfg = |x: f64| -> toml::Table { toml::from_str(&format!("type = \"line\"\n[model]\nx = {x}\nz = 0.0\n")).unwrap() };
    let first = demcal_calibration::library::run_kept(&reg, &cfg(0.2), &dir).unwrap();
    assert!(first.fresh && (first.output.response("y").unwrap() - 0.4).abs() < 1e-12);
    std::fs::write(dir.join("index_run09_side_view.svg"), "<svg/>").unwrap();
    let again = demcal_calibration::library::run_kept(&reg, &cfg(0.2), &dir).unwrap();
    assert!(!again.fresh && dir.join("index_run09_side_view.svg").exists());
    let other = demcal_calibration::library::run_kept(&reg, &cfg(0.3), &dir).unwrap();
    assert!(other.fresh && (other.output.response("y").unwrap() - 0.6).abs() < 1e-12);
    assert!(!dir.join("index_run09_side_view.svg").exists(), "a file of the replaced run is left");
    assert!(dir.join("config.toml").exists() && dir.join("results.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
