//! `demcal run CONFIG`: a scene (has `[simulation]`) or a registered rig (has `type = "..."`).

use demcal_core::checkpoint::write_atomic;
use demcal_core::config::{build_scene, parse_scene};
use demcal_core::registry::Registry;
use demcal_core::rig::{RigContext, RigOutput};
use indicatif::{ProgressBar, ProgressStyle};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

pub fn progress_bar(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(ProgressStyle::with_template("{spinner} {msg:<24} [{bar:40}] {percent:>3}% {elapsed_precise} (eta {eta})").unwrap().progress_chars("=> "));
    bar.set_message(what.to_string());
    bar
}

/// The output folder: `--output`, or `out/<config stem>`.
pub fn output_dir(config: &Path, output: Option<PathBuf>) -> PathBuf {
    output.unwrap_or_else(|| PathBuf::from("out").join(config.file_stem().and_then(|s| s.to_str()).unwrap_or("run")))
}

pub fn run(config: &Path, output: Option<PathBuf>, threads: Option<usize>, registry: &Registry) -> Result<(), String> {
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
    let out = output_dir(config, output);
    std::fs::create_dir_all(&out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
    if table.contains_key("type") {
        run_rig(&table, &text, &origin, &out, threads.unwrap_or(2), registry)
    } else {
        run_scene(&text, &origin, &out, threads, registry)
    }
}

/// An error of a config, at the line of the key it is about where it names one.
pub fn located(text: &str, origin: &str, e: &demcal_core::error::CoreError) -> String {
    match e.key().and_then(|k| demcal_core::params::line_of_key(text, k)) {
        Some(line) => format!("{origin}: line {line}: {e}"),
        None => format!("{origin}: {e}"),
    }
}

fn run_rig(table: &toml::Table, text: &str, origin: &str, out: &Path, threads: usize, registry: &Registry) -> Result<(), String> {
    let rig = registry.build_rig(table).map_err(|e| located(text, origin, &e))?;
    let bar = progress_bar(1000, "rig");
    let report = |f: f64, stage: &str| {
        bar.set_position((f * 1000.0) as u64);
        bar.set_message(stage.to_string());
    };
    let ctx = RigContext { registry, output_dir: Some(out.to_path_buf()), threads, progress: Some(&report) };
    let result = rig.run(&ctx).map_err(|e| format!("{origin}: {e}"))?;
    bar.finish_and_clear();
    write_rig_output(&result, out)?;
    println!("{}", response_table(&result));
    println!("results written to {}", out.join("results.json").display());
    Ok(())
}

/// Writes `results.json` and one CSV per series, atomically.
pub fn write_rig_output(result: &RigOutput, out: &Path) -> Result<(), String> {
    let mut responses = serde_json::Map::new();
    for r in &result.responses {
        responses.insert(r.name.clone(), serde_json::json!(r.value));
    }
    let json = serde_json::json!({ "responses": responses, "units": result.responses.iter().map(|r| (r.name.clone(), serde_json::json!(r.unit))).collect::<serde_json::Map<_, _>>(), "details": result.details });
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
        let _ = writeln!(s, "{:<w$}  {:>14.6}  {}", r.name, r.value, r.unit);
    }
    s
}

fn run_scene(text: &str, origin: &str, out: &Path, threads: Option<usize>, registry: &Registry) -> Result<(), String> {
    let cfg = parse_scene(text, origin).map_err(|e| e.to_string())?;
    let (mut sim, plan) = build_scene(&cfg, text, registry).map_err(|e| format!("{origin}: {e}"))?;
    if let Some(t) = threads {
        sim.set_threads(t).map_err(|e| e.to_string())?;
    }
    let steps = (plan.duration / sim.dt()).round() as u64;
    let every = ((plan.every / sim.dt()).round() as u64).max(1);
    let ckpt_every = plan.checkpoint_every.map(|c| ((c / sim.dt()).round() as u64).max(1));
    let ckpt = out.join("checkpoint.bin");
    eprintln!(
        "{} particles, {} walls, contact {} ({}), dt = {:.3e} s, {} steps",
        sim.particles().len(),
        sim.state.bodies.len(),
        sim.contact_specs()[0].label(),
        if sim.model(0, 0).is_fused() { "fused kernel" } else { "parts composed" },
        sim.dt(),
        steps
    );
    let mut csv = String::from("time_s,kinetic_energy_j,coordination_number");
    for b in &sim.state.bodies {
        let _ = write!(csv, ",{0}_fx_n,{0}_fy_n,{0}_fz_n", b.name);
    }
    csv.push('\n');
    let bar = progress_bar(steps, "simulating");
    let mut frame = 0;
    let mut record = |sim: &demcal_core::Simulation, csv: &mut String| -> Result<(), String> {
        let _ = write!(csv, "{:.9e},{:.9e},{:.6}", sim.time(), sim.kinetic_energy(), sim.coordination_number());
        for b in &sim.state.bodies {
            let _ = write!(csv, ",{:.9e},{:.9e},{:.9e}", b.force.x, b.force.y, b.force.z);
        }
        csv.push('\n');
        if plan.vtk {
            sim.write_vtk(&out.join(format!("particles_{frame:05}.vtk"))).map_err(|e| e.to_string())?;
            frame += 1;
        }
        Ok(())
    };
    record(&sim, &mut csv)?;
    let mut done = 0;
    while done < steps {
        let chunk = every.min(steps - done);
        let result = sim.run_steps(chunk);
        if let Err(e) = result {
            bar.abandon();
            write_atomic(&out.join("observables.csv"), csv.as_bytes()).map_err(|e| e.to_string())?;
            return Err(e.to_string());
        }
        done += chunk;
        bar.set_position(done);
        record(&sim, &mut csv)?;
        if let Some(c) = ckpt_every {
            if done % c < chunk {
                sim.save_checkpoint(&ckpt).map_err(|e| e.to_string())?;
            }
        }
    }
    bar.finish_and_clear();
    write_atomic(&out.join("observables.csv"), csv.as_bytes()).map_err(|e| e.to_string())?;
    sim.save_checkpoint(&ckpt).map_err(|e| e.to_string())?;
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
