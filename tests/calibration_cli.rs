//! The calibration CLI as real processes: a campaign on the synthetic rig killed with SIGKILL
//! and restarted completes every case exactly once; idempotent run-case; collect; analyze;
//! calibrate; failed cases stop analyses; `[calibration]` checked at plan time and kept out of
//! the fingerprint; `--plugin` reaches campaign cases; bad input named.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_demcal");

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("demcal-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Lines `start i`, `end i`, `fail i` of the rig's log, counted per case and kind.
fn log_counts(lines: &[&str]) -> BTreeMap<(String, usize), usize> {
    let mut m = BTreeMap::new();
    for l in lines {
        let mut it = l.split_whitespace();
        if let (Some(k), Some(i)) = (it.next(), it.next().and_then(|i| i.parse().ok())) {
            *m.entry((k.to_string(), i)).or_default() += 1;
        }
    }
    m
}

#[test]
fn killed_campaign_restarts_and_completes_every_case_exactly_once() {
    let dir = tmpdir("kill");
    let log = dir.join("runs.log");
    let cfg = common::synthetic_campaign(&dir, &format!("delay_ms = 100\nlog_file = \"{}\"\nfail_if = \"case_index == 5\"", log.display()));
    let camp = dir.join("camp");
    let (ok, out, err) = common::demcal(&["campaign", "plan", cfg.to_str().unwrap(), "--dir", camp.to_str().unwrap()]);
    assert!(ok, "{out}{err}");
    assert!(out.contains("planned 36 cases"), "{out}");
    let cases = camp.join("cases");

    // Start the real process, let a few cases finish, then SIGKILL it.
    let mut child = Command::new(BIN)
        .args(["campaign", "run", camp.to_str().unwrap(), "--jobs", "2", "--quiet"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while common::result_files(&cases).len() < 6 {
        assert!(t0.elapsed() < Duration::from_secs(60), "no progress");
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap();
    let done_at_kill = common::result_files(&cases);
    assert!(done_at_kill.len() >= 6 && done_at_kill.len() < 36, "killed too late: {} done", done_at_kill.len());
    let before = std::fs::read_to_string(&log).unwrap();
    let n_before = before.lines().count();

    let (ok, out, err) = common::demcal(&["campaign", "run", camp.to_str().unwrap(), "--jobs", "2", "--quiet"]);
    assert!(ok, "{out}{err}");
    assert!(out.contains(&format!("skipped {} already done", done_at_kill.len())), "{out}");
    assert!(out.contains("36 cases: 35 ok, 1 failed, 0 pending"), "{out}");

    // Every case has exactly one result file.
    assert_eq!(common::result_files(&cases), (0..36).collect());
    let all = std::fs::read_to_string(&log).unwrap();
    let lines: Vec<&str> = all.lines().collect();
    let (first, second) = lines.split_at(n_before);
    let (c1, c2) = (log_counts(first), log_counts(second));
    for i in 0..36 {
        let started_again = c2.get(&("start".to_string(), i)).copied().unwrap_or(0);
        let finished_again = c2.get(&("end".to_string(), i)).copied().unwrap_or(0) + c2.get(&("fail".to_string(), i)).copied().unwrap_or(0);
        if done_at_kill.contains(&i) {
            // Completed before the kill: never run again, and it ran exactly once before.
            assert_eq!(started_again, 0, "case {i} was rerun after its result existed");
            assert_eq!(c1.get(&("start".to_string(), i)), Some(&1), "case {i}");
        } else {
            // Pending or in flight at the kill: run exactly once by the restart.
            assert_eq!((started_again, finished_again), (1, 1), "case {i} after the restart");
        }
    }
    // No leftover temp files, and the failed case kept its message.
    assert!(std::fs::read_dir(&cases).unwrap().flatten().all(|e| !e.file_name().to_string_lossy().contains(".tmp-")));
    let failed = std::fs::read_to_string(cases.join("case-00005.json")).unwrap();
    assert!(failed.contains("\"status\": \"failed\"") && failed.contains("fail_if"), "{failed}");

    // run-case is idempotent: nothing runs for a finished case.
    let (ok, out, _) = common::demcal(&["campaign", "run-case", camp.to_str().unwrap(), "3"]);
    assert!(ok && out.contains("already done"), "{out}");
    assert_eq!(std::fs::read_to_string(&log).unwrap().lines().count(), lines.len());
    let (ok, _, err) = common::demcal(&["campaign", "run-case", camp.to_str().unwrap(), "99"]);
    assert!(!ok && err.contains("case 99 does not exist") && err.contains("0 to 35"), "{err}");

    // collect: one CSV row per case.
    let (ok, out, err) = common::demcal(&["campaign", "collect", camp.to_str().unwrap()]);
    assert!(ok, "{out}{err}");
    let csv = std::fs::read_to_string(camp.join("results.csv")).unwrap();
    assert_eq!(csv.lines().count(), 37);
    assert!(csv.lines().next().unwrap().starts_with("index,status,psd,sigma_star,gamma_star,mu,"));
    assert_eq!(csv.lines().filter(|l| l.contains(",failed,")).count(), 1);

    // The failed case stops analyze and calibrate, named with the command that reruns it.
    let (ok, out, _) = common::demcal(&["campaign", "status", camp.to_str().unwrap()]);
    assert!(ok && out.contains("case 5 failed") && out.contains("--retry-failed"), "{out}");
    let (ok, _, err) = common::demcal(&["campaign", "analyze", camp.to_str().unwrap()]);
    assert!(
        !ok && err.contains("1 of 36 cases failed (cases 5; case 5:") && err.contains(&format!("demcal campaign run {} --retry-failed", camp.display())),
        "{err}"
    );
    let measured = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/thesis-powders.toml");
    let (ok, _, err) = common::demcal(&["calibrate", "--campaign", camp.to_str().unwrap(), "--measured", measured.to_str().unwrap(), "--material", "lactose"]);
    assert!(!ok && err.contains("cases 5;") && err.contains("--retry-failed"), "{err}");
    let (ok, out, err) = common::demcal(&["campaign", "analyze", camp.to_str().unwrap(), "--skip-failed"]);
    assert!(ok && out.contains("35 runs"), "{out}{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The line of the first line of `text` that starts with `key`.
fn line_of(text: &str, key: &str) -> usize {
    text.lines().position(|l| l.starts_with(key)).unwrap() + 1
}

#[test]
fn calibration_settings_are_checked_at_plan_time_and_kept_out_of_the_fingerprint() {
    let dir = tmpdir("settings");
    let base = std::fs::read_to_string(common::synthetic_campaign(&dir, "")).unwrap();
    let camp = dir.join("camp");
    let c = camp.to_str().unwrap();
    let write = |name: &str, calibration: &str| {
        let p = dir.join(name);
        std::fs::write(&p, format!("{base}\n[calibration]\nvariables = [\"mu\", \"gamma_star\"]\n{calibration}")).unwrap();
        p
    };
    // A misspelt key: named with its line, before any case runs.
    let p = write("typo.toml", "tolerence = 0.1\n");
    let (ok, _, err) = common::demcal(&["campaign", "plan", p.to_str().unwrap(), "--dir", c]);
    let line = line_of(&std::fs::read_to_string(&p).unwrap(), "tolerence");
    assert!(!ok && err.contains("tolerence") && err.contains(&format!("line {line}")) && err.contains("typo.toml"), "{err}");
    assert!(!camp.join("plan.toml").exists());
    // A name that is no design factor, response or measured quantity.
    for (bad, needle) in [
        ("stress_factor = \"sigma\"\n", "`sigma` is no design factor"),
        ("targets = [{ response = \"phi_inc\", measured = \"phi_inc_deg\" }]\n", "`phi_inc` is no response"),
    ] {
        let p = write("bad.toml", bad);
        let (ok, _, err) = common::demcal(&["campaign", "plan", p.to_str().unwrap(), "--dir", c]);
        let key = bad.split(' ').next().unwrap();
        let line = line_of(&std::fs::read_to_string(&p).unwrap(), key);
        assert!(!ok && err.contains(needle) && err.contains(&format!("bad.toml:{line}: [calibration] {key}")), "{err}");
    }
    // Changing only [calibration] keeps every computed case.
    let p = write("good.toml", "tolerance = 0.05\n");
    assert!(common::demcal(&["campaign", "plan", p.to_str().unwrap(), "--dir", c]).0);
    let (ok, out, err) = common::demcal(&["campaign", "run", c, "--quiet"]);
    assert!(ok && out.contains("ran 36 cases"), "{out}{err}");
    // `campaign run` leaves results.csv whole: a header and one row per case.
    assert!(out.contains("results.csv (36 of 36 cases)"), "{out}");
    assert_eq!(std::fs::read_to_string(camp.join("results.csv")).unwrap().lines().count(), 37);
    let before = std::fs::read_to_string(camp.join("cases/case-00007.json")).unwrap();
    let p = write("good.toml", "tolerance = 0.1\n");
    let (ok, out, err) = common::demcal(&["campaign", "plan", p.to_str().unwrap(), "--dir", c]);
    assert!(ok && out.contains("kept 36 computed cases"), "{out}{err}");
    assert!(std::fs::read_to_string(camp.join("plan.toml")).unwrap().contains("tolerance = 0.1"));
    let (ok, out, _) = common::demcal(&["campaign", "run", c, "--quiet"]);
    assert!(ok && out.contains("ran 0 cases") && out.contains("skipped 36 already done"), "{out}");
    assert_eq!(std::fs::read_to_string(camp.join("cases/case-00007.json")).unwrap(), before);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn plugin_reaches_campaign_cases_and_unconverged_cases_are_refused() {
    let lib = common::dmt_plugin();
    let dir = tmpdir("plugin");
    // Two tiny ring shear cases (6 x 6 x 5 d, about 150 particles, half a d of pre-shear, no
    // yield locus) whose normal law is the runtime-loaded DMT.
    let cfg = dir.join("campaign.toml");
    std::fs::write(
        &cfg,
        r#"schema = "demcal-campaign/1"
responses = ["phi_crit_deg", "phi_inc_deg", "preshear_converged"]
[design]
kind = "full_factorial"
[[design.factor]]
name = "mu"
levels = [0.3, 0.5]
[rig]
type = "ring_shear"
profile = "quick"
seed = 1
[rig.particles]
mean_diameter_m = 0.002
effective_modulus_pa = 5.76e6
rotation_locked = true
[rig.contact]
type = "hertz_mindlin"
normal = { type = "dmt_dynamic", surface_energy_j_m2 = 0.01 }
[rig.cell]
length_d = 6
width_d = 6
separation_d = 5
fin_count = 1
[rig.protocol]
sigma_end_pa = 2000.0
yield_locus = false
preshear_travel_d = 0.5
preshear_max_travel_d = 0.5
window_travel_d = 0.2
steady_travel_d = 0.4
[[space]]
factor = "mu"
path = "particles.sliding_friction"
"#,
    )
    .unwrap();
    let camp = dir.join("camp");
    let c = camp.to_str().unwrap();
    let plugin = lib.to_str().unwrap();
    let (ok, out, err) = common::demcal(&["--plugin", plugin, "campaign", "plan", cfg.to_str().unwrap(), "--dir", c]);
    assert!(ok, "{out}{err}");
    // Without the library each case fails, says why, and the campaign goes on.
    let (ok, out, err) = common::demcal(&["campaign", "run", c, "--quiet"]);
    assert!(ok && out.contains("ran 2 cases (2 failed)") && out.contains("dmt_dynamic"), "{out}{err}");
    // With it, the failed cases rerun with the loaded law.
    let (ok, out, err) = common::demcal(&["--plugin", plugin, "campaign", "run", c, "--quiet", "--retry-failed"]);
    assert!(ok && out.contains("ran 2 cases (0 failed)") && out.contains("2 ok"), "{out}{err}");
    let r = std::fs::read_to_string(camp.join("cases/case-00000.json")).unwrap();
    // A response the rig does not report in this protocol is kept as null with the reason;
    // one it reports is kept.
    let v: serde_json::Value = serde_json::from_str(&r).unwrap();
    assert!(v["responses"]["phi_inc_deg"]["value"].is_null() && v["responses"]["phi_inc_deg"]["reason"].as_str().unwrap().contains("no such response"), "{r}");
    assert!(v["responses"]["phi_crit_deg"]["value"].as_f64().unwrap() > 0.0, "{r}");
    assert!(v["wall_s"].as_f64().unwrap() > 0.0 && v["cpu_s"].as_f64().unwrap() > 0.0, "{r}");
    // Half a d of pre-shear is no steady state: calibrate refuses the cases, named.
    let measured = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/thesis-powders.toml");
    let m = measured.to_str().unwrap();
    let (ok, _, err) = common::demcal(&["calibrate", "--campaign", c, "--measured", m, "--material", "lactose"]);
    assert!(!ok && err.contains("2 of 2 cases did not reach steady state") && err.contains("cases 0, 1") && err.contains("--allow-unconverged"), "{err}");
    // Told to use them, it stops at the response it needs and the cases lack.
    let (ok, _, err) = common::demcal(&["calibrate", "--campaign", c, "--measured", m, "--material", "lactose", "--allow-unconverged"]);
    assert!(!ok && err.contains("`phi_inc_deg` in cases 0, 1") && err.contains("no such response"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn analyze_and_calibrate_a_synthetic_campaign() {
    let dir = tmpdir("calib");
    let cfg = common::synthetic_campaign(&dir, "noise_std_deg = 0.2\nseed = 3");
    let camp = dir.join("camp");
    let c = camp.to_str().unwrap();
    assert!(common::demcal(&["campaign", "plan", cfg.to_str().unwrap(), "--dir", c]).0);
    let (ok, out, err) = common::demcal(&["campaign", "run", c, "--quiet"]);
    assert!(ok, "{out}{err}");
    let (ok, out, err) = common::demcal(&["campaign", "analyze", c]);
    assert!(ok, "{out}{err}");
    assert!(out.contains("16 residual dof") && out.contains("critical t 2.120"), "{out}");
    for f in ["pareto-phi_inc_deg.svg", "main-effects-cohesion_star.svg", "interactions-phi_crit_deg.svg", "analysis.json"] {
        assert!(camp.join("analysis").join(f).exists(), "{f}");
    }
    let measured = dir.join("powders.toml");
    std::fs::write(
        &measured,
        "schema = \"measured-powders/1\"\n[[material]]\nname = \"lactose\"\nmean_diameter_um = 19.1\nshear_cell = [\n { sigma_end_kpa = 0.4, phi_inc_deg = 31.7, cohesion_kpa = 0.164, phi_crit_deg = 43.7 },\n { sigma_end_kpa = 2.0, phi_inc_deg = 34.7, cohesion_kpa = 0.461, phi_crit_deg = 40.8 },\n]\n",
    )
    .unwrap();
    let (ok, out, err) = common::demcal(&[
        "calibrate",
        "--campaign",
        c,
        "--measured",
        measured.to_str().unwrap(),
        "--material",
        "lactose",
        "--verify",
        "--interpolate-kpa",
        "1,8",
    ]);
    assert!(ok, "{out}{err}");
    assert!(out.contains("err phi_inc_deg %") && out.contains("0.40 kPa") && out.contains("2.00 kPa"), "{out}");
    assert!(out.contains("verify (rig, seeds") && out.contains("partial validation"), "{out}");
    assert!(out.contains("EXTRAPOLATED"), "{out}");
    assert!(camp.join("calibration-lactose").join("report.json").exists());
    let (ok, _, err) = common::demcal(&["calibrate", "--campaign", c, "--measured", measured.to_str().unwrap(), "--material", "sugar"]);
    assert!(!ok && err.contains("unknown material `sugar`") && err.contains("lactose"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_input_is_named() {
    let dir = tmpdir("bad");
    let cfg = common::synthetic_campaign(&dir, "");
    let camp = dir.join("camp");
    let c = camp.to_str().unwrap();
    // A space entry for an unknown factor leaves a design factor unmapped.
    let text = std::fs::read_to_string(&cfg).unwrap().replace("factor = \"mu\"", "factor = \"muu\"");
    std::fs::write(dir.join("bad-factor.toml"), text).unwrap();
    let (ok, _, err) = common::demcal(&["campaign", "plan", dir.join("bad-factor.toml").to_str().unwrap(), "--dir", c]);
    assert!(!ok && err.contains("factor `mu` has no parameter-space entry"), "{err}");
    // A design level outside its bounds.
    let text = std::fs::read_to_string(&cfg).unwrap().replace("bounds = [0.0, 1.5]", "bounds = [0.0, 0.4]");
    std::fs::write(dir.join("bad-bounds.toml"), text).unwrap();
    let (ok, _, err) = common::demcal(&["campaign", "plan", dir.join("bad-bounds.toml").to_str().unwrap(), "--dir", c]);
    assert!(!ok && err.contains("outside its bounds") && err.contains("widen"), "{err}");
    // Malformed TOML names the file.
    std::fs::write(dir.join("broken.toml"), "[design\nkind = 1").unwrap();
    let (ok, _, err) = common::demcal(&["campaign", "plan", dir.join("broken.toml").to_str().unwrap(), "--dir", c]);
    assert!(!ok && err.contains("broken.toml") && err.contains("not a valid campaign config"), "{err}");
    // A plan that does not match the directory's plan.
    assert!(common::demcal(&["campaign", "plan", cfg.to_str().unwrap(), "--dir", c]).0);
    let text = std::fs::read_to_string(&cfg).unwrap().replace("levels = [0.3, 0.5]", "levels = [0.3, 0.6]");
    std::fs::write(dir.join("other.toml"), text).unwrap();
    let (ok, _, err) = common::demcal(&["campaign", "plan", dir.join("other.toml").to_str().unwrap(), "--dir", c]);
    assert!(!ok && err.contains("different plan") && err.contains("--force"), "{err}");
    // An unknown rig parameter is caught at plan time.
    let (ok, _, err) = common::demcal(&[
        "campaign",
        "plan",
        common::synthetic_campaign(&dir, "sliding_frictoin = 0.3").to_str().unwrap(),
        "--dir",
        dir.join("c2").to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("unknown parameter `sliding_frictoin`"), "{err}");
    // The bundled thesis design prints 36 cases.
    let (ok, out, _) = common::demcal(&["doe"]);
    assert!(ok && out.contains("36 cases"), "{out}");
    let _ = std::fs::remove_dir_all(&dir);
}
