//! `demcal run CONFIG`: a scene (has `[simulation]`) or a registered rig (has `type = "..."`).

use demcal_core::config::{build_scene, parse_scene, run_plan, validate_scene, TimeStep};
use demcal_core::io::write_atomic;
use demcal_core::registry::Registry;
use demcal_core::rig::{RigContext, RigOutput};
use demcal_core::Simulation;
use indicatif::{ProgressBar, ProgressStyle};
use std::fmt::Write as _;
use std::io::{IsTerminal, Seek, Write as _};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

pub fn progress_bar(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(ProgressStyle::with_template("{spinner} {msg:<24} [{bar:40}] {percent:>3}% {elapsed_precise} (eta {eta})").unwrap().progress_chars("=> "));
    bar.set_message(what.to_string());
    bar
}

/// Seconds between progress lines where stderr is not a terminal, unless `--progress-every-s`.
pub const DEFAULT_PROGRESS_EVERY_S: f64 = 10.0;

/// Progress on stderr: a bar on a terminal; elsewhere (nohup, a batch job's log) a line every
/// `every` seconds with the stage, the simulated time, the steps per second and the time left.
pub struct Progress {
    bar: Option<ProgressBar>,
    every: Duration,
    start: Instant,
    /// When the last line was printed, and the step count the rate starts from.
    last: Mutex<Instant>,
    first_step: u64,
}

impl Progress {
    pub fn new(len: u64, what: &str, every_s: f64, first_step: u64) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = progress_bar(len, what);
            bar.set_position(first_step);
            bar
        });
        let now = Instant::now();
        Progress { bar, every: Duration::from_secs_f64(every_s), start: now, last: Mutex::new(now), first_step }
    }

    /// Whether a line is due (and, if so, its time taken).
    fn due(&self) -> bool {
        let mut last = self.last.lock().unwrap();
        if last.elapsed() >= self.every {
            *last = Instant::now();
            true
        } else {
            false
        }
    }

    /// A scene at step `done` of `steps`, simulated time `time_s` of `duration_s`.
    pub fn scene(&self, done: u64, steps: u64, time_s: f64, duration_s: f64) {
        if let Some(bar) = &self.bar {
            bar.set_position(done);
        } else if self.due() {
            let elapsed = self.start.elapsed().as_secs_f64();
            let rate = (done - self.first_step) as f64 / elapsed.max(1e-9);
            let eta = if rate > 0.0 { format!("{:.0} s", (steps - done) as f64 / rate) } else { "unknown".into() };
            eprintln!(
                "simulating: t = {time_s:.6} of {duration_s} s, step {done} of {steps} ({:.0}%), {rate:.0} steps/s, eta {eta}",
                100.0 * done as f64 / steps.max(1) as f64
            );
        }
    }

    /// A rig's stage, `fraction` of its run done.
    pub fn rig(&self, fraction: f64, stage: &str) {
        if let Some(bar) = &self.bar {
            bar.set_position((fraction * 1000.0) as u64);
            bar.set_message(stage.to_string());
        } else if self.due() {
            let elapsed = self.start.elapsed().as_secs_f64();
            let eta = if fraction > 0.0 { format!("{:.0} s", elapsed * (1.0 - fraction) / fraction) } else { "unknown".into() };
            eprintln!("rig {stage}: {:.0}% done, {elapsed:.0} s elapsed, eta {eta}", 100.0 * fraction);
        }
    }

    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
    pub fn abandon(&self) {
        if let Some(bar) = &self.bar {
            bar.abandon();
        }
    }
}

/// The output folder: `--output`, or `out/<config stem>`.
pub fn output_dir(config: &Path, output: Option<PathBuf>) -> PathBuf {
    output.unwrap_or_else(|| PathBuf::from("out").join(config.file_stem().and_then(|s| s.to_str()).unwrap_or("run")))
}

/// How `demcal run` runs, from its command line.
pub struct RunOptions {
    pub output: Option<PathBuf>,
    pub threads: Option<usize>,
    /// A scene's earlier output folder, continued from its checkpoint.
    pub resume: Option<PathBuf>,
    pub max_frames: Option<u64>,
    pub progress_every_s: f64,
}

/// Worker threads: `--threads`, else RAYON_NUM_THREADS, else the config's, else `default`;
/// 0 means all cores. A count above the cores is warned about.
pub fn resolve_threads(cli: Option<usize>, config: Option<usize>, default: usize) -> Result<usize, String> {
    let env = std::env::var("RAYON_NUM_THREADS").ok().filter(|e| !e.trim().is_empty());
    let (n, from) = match (cli, env, config) {
        (Some(t), _, _) => (t, "--threads".to_string()),
        (None, Some(e), _) => {
            let t = e
                .trim()
                .parse()
                .map_err(|_| format!("RAYON_NUM_THREADS = {e:?} is not a thread count; give a non-negative integer (0: all cores) or unset it"))?;
            (t, "RAYON_NUM_THREADS".to_string())
        }
        (None, None, Some(t)) => (t, "[simulation] threads".to_string()),
        (None, None, None) => (default, "the default".to_string()),
    };
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let n = if n == 0 { cores } else { n };
    if n > cores {
        eprintln!("warning: {from} asks for {n} threads on {cores} cores: they share the cores and run slower than {cores} would; give {cores} or fewer (0: all cores)");
    }
    Ok(n)
}

pub fn run(config: &Path, options: RunOptions, registry: &Registry) -> Result<(), String> {
    let text = std::fs::read_to_string(config).map_err(|e| format!("cannot read {}: {e}", config.display()))?;
    let origin = config.display().to_string();
    let mut table: toml::Table = text.parse().map_err(|e: toml::de::Error| format!("{origin}: {}", e.to_string().trim_end()))?;
    // Plugin libraries the config names join the one registry before any name is resolved.
    let mut registry = registry.clone();
    let dir = config.parent().unwrap_or(Path::new("."));
    let paths = demcal_core::dynamic::plugin_paths(&table, dir).map_err(|e| format!("{origin}: {e}"))?;
    demcal_core::dynamic::load_libraries(&mut registry, &paths).map_err(|e| format!("{origin}: {e}"))?;
    table.remove("plugins");
    let registry = &registry;
    let resume = options.resume.clone();
    let out = match &resume {
        Some(dir) => dir.clone(),
        None => output_dir(config, options.output.clone()),
    };
    if table.contains_key("type") {
        if resume.is_some() {
            return Err(format!("{origin}: --resume continues a scene run from its checkpoint; a rig run starts over (drop --resume)"));
        }
        std::fs::create_dir_all(&out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
        let threads = resolve_threads(options.threads, None, 2)?;
        run_rig(&table, &text, &origin, &out, threads, options.progress_every_s, registry)
    } else {
        if resume.is_none() {
            std::fs::create_dir_all(&out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
        }
        run_scene(&text, &origin, &out, &options, registry)
    }
}

/// An error of a config, at the line of the key it is about where it names one.
pub fn located(text: &str, origin: &str, e: &demcal_core::error::CoreError) -> String {
    match e.key().and_then(|k| demcal_core::params::line_of_key(text, k)) {
        Some(line) => format!("{origin}: line {line}: {e}"),
        None => format!("{origin}: {e}"),
    }
}

fn run_rig(table: &toml::Table, text: &str, origin: &str, out: &Path, threads: usize, progress_every_s: f64, registry: &Registry) -> Result<(), String> {
    let rig = registry.build_rig(table).map_err(|e| located(text, origin, &e))?;
    let progress = Progress::new(1000, "rig", progress_every_s, 0);
    let report = |f: f64, stage: &str| progress.rig(f, stage);
    let ctx = RigContext { registry, output_dir: Some(out.to_path_buf()), threads, progress: Some(&report) };
    let result = rig.run(&ctx).map_err(|e| format!("{origin}: {e}"))?;
    progress.finish();
    write_rig_output(&result, out)?;
    println!("{}", response_table(&result));
    for w in &result.warnings {
        println!("warning: {w}");
    }
    println!("results written to {}", out.join("results.json").display());
    Ok(())
}

/// Writes `results.json` and one CSV per series, atomically.
pub fn write_rig_output(result: &RigOutput, out: &Path) -> Result<(), String> {
    let mut responses = serde_json::Map::new();
    for r in &result.responses {
        responses.insert(r.name.clone(), serde_json::json!(r.value));
    }
    let mut json = serde_json::json!({ "responses": responses, "units": result.responses.iter().map(|r| (r.name.clone(), serde_json::json!(r.unit))).collect::<serde_json::Map<_, _>>(), "details": result.details });
    // Undefined responses (null above) with their reasons, warnings and stage times, where the
    // rig gives them.
    if !result.undefined.is_empty() {
        json["undefined"] = serde_json::json!(result.undefined);
    }
    if !result.warnings.is_empty() {
        json["warnings"] = serde_json::json!(result.warnings);
    }
    if !result.stage_times.is_empty() {
        json["stage_times"] = serde_json::json!(result.stage_times);
    }
    write_atomic(&out.join("results.json"), serde_json::to_string_pretty(&json).unwrap().as_bytes()).map_err(|e| e.to_string())?;
    for s in &result.series {
        let mut csv = format!("{}_{},{}_{}\n", s.x_name, sanitize(&s.x_unit), s.name, sanitize(&s.unit));
        for (x, y) in s.x.iter().zip(&s.values) {
            let _ = writeln!(csv, "{x:.9e},{y:.9e}");
        }
        write_atomic(&out.join(format!("series_{}.csv", s.name)), csv.as_bytes()).map_err(|e| e.to_string())?;
    }
    Ok(())
}

fn sanitize(unit: &str) -> String {
    unit.replace('/', "_per_").replace('^', "").replace(' ', "")
}

pub fn response_table(result: &RigOutput) -> String {
    let w = result.responses.iter().map(|r| r.name.len()).max().unwrap_or(8).max(8);
    let mut s = format!("{:<w$}  {:>14}  unit\n", "response", "value");
    for r in &result.responses {
        if result.undefined.contains_key(&r.name) {
            let _ = writeln!(s, "{:<w$}  {:>14}  {}", r.name, "undefined", r.unit);
        } else {
            let _ = writeln!(s, "{:<w$}  {:>14}  {}", r.name, value_text(r.value), r.unit);
        }
    }
    for (name, why) in &result.undefined {
        let _ = writeln!(s, "{name} is undefined: {why}");
    }
    s
}

/// A response as the table shows it: a whole number (a count, a flag) as an integer, any other
/// with six decimals.
fn value_text(v: f64) -> String {
    if v.is_finite() && v.fract() == 0.0 && v.abs() < 1e15 {
        format!("{}", v as i64)
    } else {
        format!("{v:.6}")
    }
}

fn run_scene(text: &str, origin: &str, out: &Path, options: &RunOptions, registry: &Registry) -> Result<(), String> {
    let mut cfg = parse_scene(text, origin).map_err(|e| e.to_string())?;
    if let Some(m) = options.max_frames {
        cfg.output.max_frames = Some(m);
    }
    let ckpt = out.join("checkpoint.bin");
    let obs_path = out.join("observables.csv");
    let (mut sim, plan) = match &options.resume {
        None => build_scene(&cfg, text, registry).map_err(|e| format!("{origin}: {e}"))?,
        Some(dir) => {
            validate_scene(&cfg, text).map_err(|e| format!("{origin}: {e}"))?;
            let sim = Simulation::load_checkpoint(&ckpt, registry).map_err(|e| {
                format!("cannot resume from {}: {e} (a scene run writes checkpoint.bin there, every [output] checkpoint_every_s and at the end)", dir.display())
            })?;
            let plan = run_plan(&cfg, text, sim.dt()).map_err(|e| format!("{origin}: {e}"))?;
            (sim, plan)
        }
    };
    let threads = resolve_threads(options.threads, cfg.simulation.threads, 1)?;
    sim.set_threads(threads).map_err(|e| e.to_string())?;
    let steps = plan.steps;
    let every = plan.every_steps;
    let ckpt_every = plan.checkpoint_every_steps;
    let start = sim.step_count();
    if options.resume.is_some() && (start > steps || (start % every != 0 && start != steps)) {
        return Err(format!(
            "{}: the checkpoint is at step {start}, not at a frame of this config (a frame every {every} steps, {steps} in all): resume with the config that wrote it",
            ckpt.display()
        ));
    }
    if let (Some(dir), TimeStep::Fixed(dt)) = (&options.resume, &cfg.simulation.dt) {
        if *dt != sim.dt() {
            return Err(format!(
                "{}: the checkpoint's time step is {:e} s, the config's {dt:e} s: resume with the config that wrote it",
                dir.display(),
                sim.dt()
            ));
        }
    }
    eprintln!(
        "{} particles, {} walls, contact {} ({}), dt = {:.3e} s, {} steps, {} frames, {} thread{}",
        sim.particles().len(),
        sim.state.bodies.len(),
        sim.contact_specs()[0].label(),
        if sim.model(0, 0).is_fused() { "fused kernel" } else { "parts composed" },
        sim.dt(),
        steps,
        plan.frames,
        threads,
        if threads == 1 { "" } else { "s" }
    );
    if let Some(c) = &plan.critical {
        eprintln!("{}", c.summary());
        if let Some(w) = c.warning() {
            eprintln!("warning: {w}");
        }
    }
    // The observables table, appended and flushed a frame at a time; on resuming, cut back to
    // the checkpoint's frame (the initial one, one every `every` steps, the last).
    let frames_done = 1 + start.div_ceil(every);
    // A run killed while writing left its temporary files in its output folder, which this
    // run now owns (resumed, or started over).
    let stale = demcal_core::io::remove_temporaries(out, |_| true);
    if stale > 0 {
        eprintln!("removed {stale} temporary file{} a stopped run left in {}", if stale == 1 { "" } else { "s" }, out.display());
    }
    let mut obs = if options.resume.is_some() { Observables::resume(&obs_path, frames_done)? } else { Observables::create(&obs_path, &sim)? };
    // The ParaView series goes on from the checkpoint's frame, its collections listing the
    // frames kept (the snapshots after the checkpoint are written again).
    let mut vtk = match (&options.resume, plan.vtk) {
        (Some(_), true) => demcal_core::vtk::VtkSeries::resume(out, frames_done as usize).map_err(|e| e.to_string())?,
        _ => demcal_core::vtk::VtkSeries::new(out),
    };
    let mut record = |sim: &Simulation, obs: &mut Observables| -> Result<(), String> {
        obs.append(sim)?;
        if plan.vtk {
            vtk.write_frame(sim).map_err(|e| e.to_string())?;
        }
        Ok(())
    };
    let progress = Progress::new(steps, "simulating", options.progress_every_s, start);
    let mut checkpointed = options.resume.as_ref().map(|_| (sim.time(), start));
    let result = (|| -> Result<(), String> {
        if options.resume.is_none() {
            record(&sim, &mut obs)?;
        }
        let mut done = start;
        while done < steps {
            let chunk = every.min(steps - done);
            // Slices of a frame, so that progress is reported within long frames (the same
            // steps, so the same bits).
            let mut left = chunk;
            while left > 0 {
                let slice = left.min(PROGRESS_SLICE_STEPS);
                sim.run_steps(slice).map_err(|e| e.to_string())?;
                left -= slice;
                progress.scene(done + chunk - left, steps, sim.time(), plan.duration);
            }
            done += chunk;
            record(&sim, &mut obs)?;
            if let Some(c) = ckpt_every {
                if done % c < chunk {
                    sim.save_checkpoint(&ckpt).map_err(|e| e.to_string())?;
                    checkpointed = Some((sim.time(), done));
                }
            }
        }
        sim.save_checkpoint(&ckpt).map_err(|e| e.to_string())?;
        Ok(())
    })();
    if let Err(e) = result {
        progress.abandon();
        demcal_core::io::remove_temporaries(out, |pid| pid == std::process::id());
        let kept = match checkpointed {
            Some((t, step)) => format!("checkpoint.bin at t = {t:.6} s (step {step}): continue with `demcal run {origin} --resume {}`", out.display()),
            None => "no checkpoint (set [output] checkpoint_every_s to be able to resume)".to_string(),
        };
        return Err(format!("{e}\nkept in {}: observables.csv up to t = {:.6} s ({} frames), {kept}", out.display(), obs.last_time, obs.rows));
    }
    progress.finish();
    println!(
        "t = {:.4} s after {} steps: kinetic energy {:.4e} J, coordination number {:.3}",
        sim.time(),
        sim.step_count(),
        sim.kinetic_energy(),
        sim.coordination_number()
    );
    for b in &sim.state.bodies {
        println!("wall {:<12} force [{:+.4e}, {:+.4e}, {:+.4e}] N", b.name, b.force.x, b.force.y, b.force.z);
    }
    println!("observables, checkpoint{} written to {}", if plan.vtk { " and VTK snapshots" } else { "" }, out.display());
    Ok(())
}

/// Steps between progress reports within a frame.
const PROGRESS_SLICE_STEPS: u64 = 200;

/// `observables.csv`, a row a frame, each written through to the file as it is recorded.
struct Observables {
    file: std::fs::File,
    path: PathBuf,
    rows: u64,
    last_time: f64,
}

impl Observables {
    fn header(sim: &Simulation) -> String {
        let mut csv = String::from("time_s,kinetic_energy_j,coordination_number");
        for b in &sim.state.bodies {
            let _ = write!(csv, ",{0}_fx_n,{0}_fy_n,{0}_fz_n", b.name);
        }
        csv.push('\n');
        csv
    }

    fn create(path: &Path, sim: &Simulation) -> Result<Self, String> {
        let mut file = std::fs::File::create(path).map_err(|e| format!("cannot create {}: {e}", path.display()))?;
        file.write_all(Self::header(sim).as_bytes()).map_err(|e| format!("writing {}: {e}", path.display()))?;
        Ok(Observables { file, path: path.to_path_buf(), rows: 0, last_time: f64::NAN })
    }

    /// The table of an earlier run, cut back to its first `rows` rows (the frames up to the
    /// checkpoint) and opened to append.
    fn resume(path: &Path, rows: u64) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("cannot resume {}: {e}", path.display()))?;
        let mut end = text.find('\n').map(|i| i + 1).ok_or_else(|| format!("cannot resume {}: it has no header", path.display()))?;
        let mut last_time = f64::NAN;
        for k in 0..rows {
            let line_end = text[end..]
                .find('\n')
                .ok_or_else(|| format!("cannot resume {}: it has {k} complete rows, the checkpoint is at row {rows}; rerun from the start", path.display()))?;
            last_time = text[end..end + line_end].split(',').next().and_then(|t| t.parse().ok()).unwrap_or(f64::NAN);
            end += line_end + 1;
        }
        let mut file = std::fs::OpenOptions::new().write(true).open(path).map_err(|e| format!("cannot open {}: {e}", path.display()))?;
        file.set_len(end as u64).map_err(|e| format!("cannot cut {} back to the checkpoint: {e}", path.display()))?;
        file.seek(std::io::SeekFrom::End(0)).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(Observables { file, path: path.to_path_buf(), rows, last_time })
    }

    fn append(&mut self, sim: &Simulation) -> Result<(), String> {
        let mut row = format!("{:.9e},{:.9e},{:.6}", sim.time(), sim.kinetic_energy(), sim.coordination_number());
        for b in &sim.state.bodies {
            let _ = write!(row, ",{:.9e},{:.9e},{:.9e}", b.force.x, b.force.y, b.force.z);
        }
        row.push('\n');
        self.file.write_all(row.as_bytes()).and_then(|_| self.file.flush()).map_err(|e| format!("writing {}: {e}", self.path.display()))?;
        self.rows += 1;
        self.last_time = sim.time();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Counts and flags in the response table print as integers, measured values with six
    /// decimals.
    #[test]
    fn whole_responses_print_as_integers() {
        let mut out = RigOutput::default();
        out.push("particle_count", "-", 2400.0);
        out.push("flow_stopped", "-", 0.0);
        out.push("bulk_density_kg_m3", "kg/m^3", 1234.5);
        let table = response_table(&out);
        assert!(table.contains("  2400  -") && table.contains("  0  -") && table.contains("1234.500000  kg/m^3"), "{table}");
        assert!(!table.contains("2400.000000"), "{table}");
        assert_eq!(value_text(f64::NAN), "NaN");
    }
}
