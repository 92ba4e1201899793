//! Bad input gets an error that names the problem (and the line of the config); a scene's
//! options reach the run.

use std::path::PathBuf;
use std::process::Command;

fn example() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/settle.toml")).unwrap()
}

fn run_config(name: &str, text: &str) -> (bool, String) {
    let dir = std::env::temp_dir().join(format!("demcal-cli-errors-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path: PathBuf = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_demcal")).arg("run").arg(&path).arg("--output").arg(dir.join(name)).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stderr).to_string())
}

#[test]
fn unknown_law_name_lists_the_registered_ones_and_the_line() {
    let (ok, err) = run_config("unknown", &example().replace("type = \"hertz_mindlin\"", "type = \"hertz_mindlin\"\nnormal = \"hertzz\""));
    assert!(!ok);
    assert!(err.contains("unknown normal law `hertzz`") && err.contains("hertz") && err.contains("linear_spring") && err.contains("line "), "{err}");
    let (ok, err) = run_config("unknown-preset", &example().replace("type = \"hertz_mindlin\"", "type = \"hertz_mindlinn\""));
    assert!(!ok && err.contains("unknown contact model `hertz_mindlinn`") && err.contains("hertz_mindlin"), "{err}");
}

/// The 1-based line of the first line of `text` that starts with `start`.
fn line_starting(text: &str, start: &str) -> usize {
    text.lines().position(|l| l.starts_with(start)).unwrap_or_else(|| panic!("no line starts with {start:?}")) + 1
}

#[test]
fn negative_modulus_is_refused_naming_the_parameter_and_its_line() {
    let text = example().replace("youngs_modulus_pa = 1.82e7", "youngs_modulus_pa = -1.82e7");
    let (ok, err) = run_config("modulus", &text);
    let line = format!("line {}:", line_starting(&text, "youngs_modulus_pa = -1.82e7"));
    assert_eq!(line, "line 19:", "the key's line, not its [[material]] header's (16)");
    assert!(!ok && err.contains("material `glass`") && err.contains("youngs_modulus_pa") && err.contains(&line), "{err}");
}

/// Every number of a scene config is finite and in its range, else refused before the run
/// with the key, its line and what is expected; NaN gravity is named as gravity, not as a
/// time step.
#[test]
fn non_finite_and_out_of_range_numbers_are_refused_with_their_key_and_line() {
    // (replaced, replacement, the key as the error names it, what it expects, the line's start)
    let cases = [
        ("duration_s = 0.15", "duration_s = inf", "simulation.duration_s = inf", "positive, finite", "duration_s"),
        ("duration_s = 0.15", "duration_s = -1.0", "simulation.duration_s = -1", "positive, finite", "duration_s"),
        ("every_s = 0.01", "every_s = nan", "output.every_s = NaN", "positive, finite", "every_s"),
        ("every_s = 0.01", "every_s = -0.01", "output.every_s = -0.01", "positive, finite", "every_s"),
        ("every_s = 0.01", "every_s = 0.01\ncheckpoint_every_s = -1.0", "output.checkpoint_every_s = -1", "positive, finite", "checkpoint_every_s"),
        ("every_s = 0.01", "every_s = 0.01\ncheckpoint_every_s = inf", "output.checkpoint_every_s = inf", "positive, finite", "checkpoint_every_s"),
        ("gravity_m_s2 = [0.0, 0.0, -9.81]", "gravity_m_s2 = [0.0, 0.0, nan]", "simulation.gravity_m_s2 = [0, 0, NaN]", "finite", "gravity_m_s2"),
        ("dt_fraction = 0.2", "dt_fraction = 1.5", "simulation.dt_fraction = 1.5", "(0, 1]", "dt_fraction"),
        ("dt = \"auto\"", "dt = -1e-5", "simulation.dt = -1e-5", "positive, finite", "dt = "),
        ("hi_m = [0.02, 0.02, 0.06]", "hi_m = [0.02, 0.02, -0.06]", "domain.hi_m", "hi_m[2] > lo_m[2]", "hi_m"),
        ("mean = 0.002, std", "mean = nan, std", "sizes.mean = NaN", "positive, finite", "sizes = "),
        ("normal = [0.0, 0.0, 1.0]", "normal = [0.0, 0.0, 0.0]", "wall `floor` normal", "non-zero", "normal = "),
    ];
    for (k, (from, to, key, expected, start)) in cases.iter().enumerate() {
        let text = example().replacen(from, to, 1);
        assert_ne!(text, example(), "{from}");
        let (ok, err) = run_config(&format!("range-{k}"), &text);
        let line = format!("line {}:", line_starting(&text, start));
        assert!(!ok, "{to}: accepted");
        assert!(err.contains(key) && err.contains(expected) && err.contains(&line) && !err.contains("time step"), "{to}: {err}");
    }
}

/// A count written as a float is refused as "not an integer", not in serde's Rust terms; a
/// count whose spheres would not fit in the machine's memory is refused before anything is
/// allocated, naming the estimate.
#[test]
fn counts_must_be_integers_and_fit_in_memory() {
    let (ok, err) = run_config("count-float", &example().replace("count = 600", "count = 1e9"));
    assert!(!ok && err.contains("non-negative integer") && !err.contains("usize"), "{err}");
    let text = example().replace("count = 600", "count = 1000000000");
    let available_kib: f64 = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|m| m.lines().find(|l| l.starts_with("MemAvailable:")).and_then(|l| l.split_whitespace().nth(1)?.parse().ok()))
        .unwrap_or(0.0);
    if !(available_kib > 0.0 && available_kib * 1024.0 < 870e9) {
        println!("skipped: this machine reports {available_kib} KiB available, enough for 1e9 spheres (or no /proc/meminfo)");
        return;
    }
    let started = std::time::Instant::now();
    let (ok, err) = run_config("count-memory", &text);
    let line = format!("line {}:", line_starting(&text, "count = 1000000000"));
    assert!(!ok && err.contains("870.0 GB") && err.contains("MemAvailable") && err.contains(&line), "{err}");
    assert!(started.elapsed().as_secs() < 60, "refused before inserting");
}

/// A run that would write more frames than `max_frames` (default 10,000) is refused before it
/// starts, naming the estimate, and runs once they are allowed.
#[test]
fn too_many_frames_need_an_explicit_allowance() {
    let (ok, err) = run_config("frames-default", &example().replace("every_s = 0.01", "every_s = 1e-300"));
    let frames: u64 = err.split(" frames (").next().and_then(|h| h.rsplit(' ').next()).and_then(|n| n.parse().ok()).unwrap_or(0);
    assert!(!ok && frames > 10_000 && err.contains("max_frames = 10000") && err.contains("--max-frames"), "{err}");
    // Some 39 steps of about 1.28e-5 s, a frame each.
    let short = example()
        .replace("duration_s = 0.15", "duration_s = 0.0005")
        .replace("every_s = 0.01", "every_s = 1e-300\nmax_frames = 10")
        .replace("vtk = true", "vtk = false");
    let (ok, err) = run_config("frames-limit", &short);
    let frames: u64 = err.split(" frames (").next().and_then(|h| h.rsplit(' ').next()).and_then(|n| n.parse().ok()).unwrap_or(0);
    assert!(
        !ok && (30..50).contains(&frames) && err.contains("a frame every 1 step of") && err.contains(&format!("line {}:", line_starting(&short, "every_s"))),
        "{err}"
    );
    let (ok, err) = run_config("frames-allowed", &short.replace("max_frames = 10", &format!("max_frames = {frames}")));
    assert!(ok, "{err}");
}

/// The time step is checked against the critical ones before the run: the example's
/// `dt = "auto"` passes with the figures printed; four times the Rayleigh time is warned.
#[test]
fn a_time_step_above_the_critical_one_is_warned_before_the_run() {
    let short =
        example().replace("duration_s = 0.15", "duration_s = 0.0002").replace("every_s = 0.01", "every_s = 0.0001").replace("vtk = true", "vtk = false");
    let (ok, err) = run_config("dt-auto", &short);
    assert!(ok && err.contains("of the mean sphere's Rayleigh time") && err.contains("Hertz collision") && !err.contains("warning"), "{err}");
    let (_, err) = run_config("dt-large", &short.replace("dt = \"auto\"", "dt = 2.5e-4"));
    assert!(err.contains("warning: the time step 2.500e-4 s is") && err.contains("Rayleigh time (limit 0.4)") && err.contains("dt_fraction <="), "{err}");
}

#[test]
fn restitution_outside_the_unit_interval_is_refused() {
    for bad in ["0.0", "1.2"] {
        let (ok, err) = run_config("restitution", &example().replacen("restitution = 0.6", &format!("restitution = {bad}"), 1));
        assert!(!ok && err.contains("restitution") && err.contains("(0, 1]"), "{bad}: {err}");
    }
}

#[test]
fn missing_parameter_is_named_with_its_range() {
    let text = example().replace("type = \"hertz_mindlin\"", "type = \"linear_spring_dashpot\"");
    let (ok, err) = run_config("missing", &text);
    assert!(!ok && err.contains("missing parameter `stiffness_n_m`") && err.contains("N/m"), "{err}");
    let (ok, err) = run_config("missing-material-key", &example().replacen("poisson_ratio = 0.3\n", "", 1));
    assert!(!ok && err.contains("poisson_ratio") && err.contains("line"), "{err}");
}

#[test]
fn malformed_toml_points_at_the_line() {
    let text = example().replace("duration_s = 0.15", "duration_s = = 0.15");
    let (ok, err) = run_config("malformed", &text);
    assert!(!ok && err.contains("line 4"), "{err}");
}

#[test]
fn registry_has_every_builtin_name() {
    let out = Command::new(env!("CARGO_BIN_EXE_demcal")).args(["plugins", "list", "--json"]).output().unwrap();
    assert!(out.status.success());
    let list: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let names: Vec<&str> = list.as_array().unwrap().iter().map(|e| e["name"].as_str().unwrap()).collect();
    for n in ["hertz", "linear_spring", "tsuji", "linear_viscous", "mindlin", "linear_history", "hertz_mindlin", "linear_spring_dashpot"] {
        assert!(names.contains(&n), "{n} missing from {names:?}");
    }
}

/// The ids of the particles in a VTK XML snapshot, in point order.
fn vtk_ids(path: &std::path::Path) -> Vec<u64> {
    let text = std::fs::read_to_string(path).unwrap();
    let open = "<DataArray type=\"Int64\" Name=\"id\" NumberOfComponents=\"1\" format=\"ascii\">\n";
    let start = text.find(open).expect("an id array") + open.len();
    text[start..].lines().take_while(|l| !l.starts_with("</DataArray>")).map(|l| l.parse().unwrap()).collect()
}

/// `demcal run` sorts the particles spatially (every 1000 steps, at a rebuild whose list would
/// otherwise run in column slots) unless `sort_every_steps` says otherwise (0: never), and its
/// snapshots carry each particle's id, so a particle is followed across sorts; a negative
/// period is refused naming the line. The scene: the example's bed, 6,000 spheres inserted at
/// random over a box three times as wide, so that their storage order serves the list badly.
#[test]
fn run_sorts_the_particles_by_default_and_its_snapshots_carry_their_ids() {
    let wide = example()
        .replace("duration_s = 0.15", "duration_s = 0.002")
        .replace("every_s = 0.01", "every_s = 0.002")
        .replace("count = 600", "count = 6000")
        .replace("hi_m = [0.02, 0.02, 0.06]", "hi_m = [0.06, 0.06, 0.06]")
        .replace("hi = [0.02, 0.02, 0.06]", "hi = [0.06, 0.06, 0.06]");
    assert!(wide.contains("sort_every_steps = 1000") && wide.contains("count = 6000") && wide.contains("hi = [0.06, 0.06, 0.06]"), "the example's settings");
    let (ok, err) = run_config("sorted", &wide);
    assert!(ok, "{err}");
    let dir = std::env::temp_dir().join(format!("demcal-cli-errors-{}", std::process::id()));
    let ids = vtk_ids(&dir.join("sorted").join("particles_00001.vtp"));
    let n = ids.len() as u64;
    assert_eq!(n, 6000);
    let mut seen = ids.clone();
    seen.sort_unstable();
    assert_eq!(seen, (0..n).collect::<Vec<_>>(), "every id once");
    assert!(ids.windows(2).filter(|w| w[1] != w[0] + 1).count() > 1000, "renumbered by the sort");
    let (ok, err) = run_config("unsorted", &wide.replace("sort_every_steps = 1000", "sort_every_steps = 0"));
    assert!(ok, "{err}");
    assert_eq!(vtk_ids(&dir.join("unsorted").join("particles_00001.vtp")), (0..n).collect::<Vec<_>>(), "in the order they were added");
    let (ok, err) = run_config("negative-sort", &wide.replace("sort_every_steps = 1000", "sort_every_steps = -5"));
    assert!(!ok && err.contains("sort_every_steps") && err.contains("line "), "{err}");
}

/// A rig config's errors name the line of the offending key in the user's file: a wrong type,
/// a value out of range, an unknown key (with the table's known keys), a missing key of an
/// optional table, and a check across keys; each written on a known line, some after comments
/// and blank lines that a re-serialized copy would lose.
#[test]
fn rig_config_errors_name_the_line_of_the_key() {
    let cases = [
        ("rs-type", "type = \"ring_shear\"\nprofile = \"quick\"\n[particles]\nmean_diameter_m = \"big\"\n", 4, "wrong type"),
        ("rs-range", "type = \"ring_shear\"\n# the baseline\n\n[particles]\nsliding_friction = 0.4\nrestitution = 1.5\n", 6, "(0, 1]"),
        (
            "rs-unknown",
            "type = \"ring_shear\"\nseed = 1\n[particles]\nrestitution = 0.9\n\n[protocol]\nsigma_end_pa = 2000.0\n# the locus\nlocus_fractions = [0.4, 0.6]\n\n\n\n\nsigma_edn_pa = 3.0\n[output]\nplot = true\n",
            14,
            "unknown parameter `sigma_edn_pa`",
        ),
        ("rs-list", "type = \"ring_shear\"\nprotocol.locus_fractions = [0.4]\n", 2, "at least 2"),
        ("fx-stress", "type = \"flodex\"\n\n[stress]\nname = \"gamma_star\"\nsigma_end_pa = [400.0, 2000.0]\nvalues = [1e-3]\n", 6, "one value per sigma_end"),
        ("fx-missing", "type = \"flodex\"\nseed = 2\n[stress]\nname = \"gamma_star\"\n", 3, "missing parameter `stress.sigma_end_pa`"),
    ];
    for (name, text, line, what) in cases {
        let (ok, err) = run_config(name, text);
        assert!(!ok && err.contains(&format!(".toml: line {line}: ")) && err.contains(what), "{name}: expected line {line} and `{what}`: {err}");
    }
}

/// Output into a pipe whose reader has gone (`demcal doe ... | head`) ends the process
/// quietly, without a panic.
#[test]
fn a_closed_pipe_ends_the_output_without_a_panic() {
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_demcal"))
        .args(["doe", concat!(env!("CARGO_MANIFEST_DIR"), "/examples/calibration/thesis-table-5.4.toml")])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
}
