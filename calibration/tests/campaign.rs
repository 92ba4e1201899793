//! Campaigns on a rig defined here (the toolkit needs no concrete rig): failures and panics are
//! recorded without stopping the others, results are atomic and checked against the plan.

use demcal_calibration::campaign::{Campaign, CaseOutcome, CaseStatus, RunOptions};
use demcal_core::registry::{Builder, Entry, Origin, PluginInfo, PluginKind, Registry};
use demcal_core::rig::{ResponseSpec, Rig, RigContext, RigOutput};
use std::path::PathBuf;
use std::sync::Arc;

/// y = 2 x + z; fails when x > 0.75 (error) and panics when x < 0.05.
struct Line {
    x: f64,
    z: f64,
}

impl Rig for Line {
    fn response_specs(&self) -> Vec<ResponseSpec> {
        vec![ResponseSpec { name: "y".into(), unit: "-".into(), description: "2x + z".into() }]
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
        Ok(o)
    }
}

fn registry() -> Registry {
    let mut r = Registry::empty();
    let build = |t: &toml::Table, _: &Registry| -> demcal_core::Result<Box<dyn Rig>> {
        let num = |k: &str| t.get("model").and_then(|m| m.get(k)).and_then(|v| v.as_float()).unwrap_or(0.0);
        Ok(Box::new(Line { x: num("x"), z: num("z") }))
    };
    r.insert(Entry {
        info: PluginInfo { kind: PluginKind::Rig, name: "line".into(), description: "test".into(), params: vec![], origin: Origin::Builtin },
        builder: Builder::Rig(Arc::new(build)),
    })
    .unwrap();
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
    assert!((r.responses["y"].value - (2.0 * 0.5 + 1.0)).abs() < 1e-12 && (r.inputs["model.x"] - 0.5).abs() < 1e-12);
    // A second run has nothing to do; retry_failed reruns exactly the failed cases.
    assert_eq!(c.run(&reg, &RunOptions::default()).unwrap().ran, 0);
    assert_eq!(c.run(&reg, &RunOptions { retry_failed: true, ..Default::default() }).unwrap().ran, 4);
    assert_eq!(c.run_case(&reg, 5, false).unwrap(), CaseOutcome::Skipped);
    let data = c.dataset().unwrap();
    assert_eq!(data.rows.len(), 4);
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
