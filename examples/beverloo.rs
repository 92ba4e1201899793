//! Beverloo's law on the Flodex rig (issue 8's example; the result is also stated in
//! `rigs/src/flodex/mod.rs`):
//!
//! ```sh
//! cargo run --release --example beverloo            # the study (4 orifices, 22,649 spheres each)
//! cargo run --release --example beverloo -- --help  # the options
//! ```
//!
//! Cohesionless frictional spheres (hertz_mindlin: mu 0.5, e 0.5, free rotation, no rolling
//! resistance; d = 2 mm with a 10% size spread, 1000 kg/m^3; walls mu 0.3) fill a cylinder of
//! 30 d (2.5 times the largest orifice) and settle to a bed 28 d deep (2.3 to 4.6 D). The
//! orifice opens and every sphere that falls 3 d below the plate is put back at rest in a layer
//! just above the bed (`protocol.recycle`), so the head stays constant and the discharge becomes
//! steady. The rate W of each orifice (6, 8, 10 and 12 d; D is the hole's diameter in the
//! zero-thickness plate) is the least-squares slope of the discharged mass against time from
//! `--skip` (0.2 s, about 14 sqrt(d/g), past the start-up) to the end of the run, which lasts
//! long enough for about `--window-particles` spheres to pass in the window; its error is the
//! scatter of four block rates. C and k come from the weighted least-squares line through
//! W^(2/5) against D (W^(2/5) = (C rho_b sqrt(g))^(2/5) (D - k d)), with rho_b the mean bulk
//! density of the settled beds (mass over pi R^2 h). Each orifice is a separate fill; the runs
//! go in parallel (`--jobs`), each single-threaded. E' = 2e5 Pa (E' / (rho g d) = 1e4; static
//! overlaps at the bed's bottom estimated at about 2% of d) is soft for speed: the rate is set by
//! the flow near the orifice, where stresses are low. Softer is not advisable: the fill's first
//! batch lands on the plate from about 45 d with an estimated peak overlap near 0.25 r, and the
//! engine stops a run at 0.3 r. Writes `summary.json` (rates, fit, discharge series), side views
//! and `beverloo.svg` to `--out`.
//!
//! Result (seed 11): W = 7.67e-3, 1.957e-2, 3.84e-2 and 6.57e-2 kg/s at D = 6, 8, 10 and 12 d,
//! rho_b = 616 kg/m^3, C = 0.542 +- 0.013 and k = 1.58 +- 0.06. 1,984 s of CPU in all; 80 min
//! of wall time on a shared 2-core machine under a load of 6 to 12 (one 8 d run at E' = 5e5 Pa
//! took 415 s there when the load had dropped, so about 10 min is expected on two free cores).
//! Stiffness check, 8 d at E' = 5e5 Pa: W = 1.903e-2 kg/s and rho_b = 607 kg/m^3, so W / rho_b,
//! which sets C, moves by 1.2%, inside C's error.

use demcal::rigs::flodex::beverloo::{beverloo_rate, fit_beverloo, steady_rate, SteadyRate};
use demcal::rigs::flodex::config::FlodexConfig;
use demcal::rigs::flodex::procedure::Trial;
use demcal::rigs::flodex::FlodexRig;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

struct Opts {
    orifices_d: Vec<f64>,
    d: f64,
    cylinder_d: f64,
    height_d: f64,
    fill: f64,
    modulus: f64,
    mu: f64,
    mu_wall: f64,
    rolling: f64,
    restitution: f64,
    psd: f64,
    locked: bool,
    dt_fraction: f64,
    skip: f64,
    window_particles: f64,
    min_window: f64,
    settle: f64,
    jobs: usize,
    seed: u64,
    out: std::path::PathBuf,
}

const HELP: &str = "options (defaults in brackets):
  --orifices 6,8,10,12   orifice diameters in d
  --d 0.002              particle diameter (m)
  --cylinder-d 30        cylinder diameter in d
  --height-d 36          cylinder height in d (the bed fills --fill of it)
  --fill 0.8             fill fraction of the cylinder height
  --modulus 2e5          pair modulus E' (Pa)
  --mu 0.5               particle-particle sliding friction
  --mu-wall 0.3          particle-wall sliding friction (cylinder and plate)
  --rolling 0            rolling friction (adds the epsd rolling part when > 0)
  --restitution 0.5
  --psd 0.1              relative standard deviation of the diameter
  --locked               lock particle rotation
  --dt-fraction 0.2      time step over the Rayleigh time
  --skip 0.2             start-up skipped after opening (s)
  --window-particles 1500  spheres to pass in the window (sets each run's length)
  --min-window 0.25      shortest window (s)
  --settle 0.15          settling time after the fill (s)
  --jobs 2               orifices run in parallel
  --seed 11
  --out out/beverloo";

fn parse() -> Opts {
    let mut o = Opts {
        orifices_d: vec![6.0, 8.0, 10.0, 12.0],
        d: 2e-3,
        cylinder_d: 30.0,
        height_d: 36.0,
        fill: 0.8,
        modulus: 2e5,
        mu: 0.5,
        mu_wall: 0.3,
        rolling: 0.0,
        restitution: 0.5,
        psd: 0.1,
        locked: false,
        dt_fraction: 0.2,
        skip: 0.2,
        window_particles: 1500.0,
        min_window: 0.25,
        settle: 0.15,
        jobs: 2,
        seed: 11,
        out: "out/beverloo".into(),
    };
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    let num = |s: &str, k: &str| s.parse::<f64>().unwrap_or_else(|_| panic!("{k}: not a number: {s}"));
    while i < args.len() {
        let k = args[i].as_str();
        if k == "--help" || k == "-h" {
            println!("{HELP}");
            std::process::exit(0);
        }
        if k == "--locked" {
            o.locked = true;
            i += 1;
            continue;
        }
        let v = args.get(i + 1).unwrap_or_else(|| panic!("{k} needs a value\n{HELP}")).as_str();
        match k {
            "--orifices" => o.orifices_d = v.split(',').map(|x| num(x, k)).collect(),
            "--d" => o.d = num(v, k),
            "--cylinder-d" => o.cylinder_d = num(v, k),
            "--height-d" => o.height_d = num(v, k),
            "--fill" => o.fill = num(v, k),
            "--modulus" => o.modulus = num(v, k),
            "--mu" => o.mu = num(v, k),
            "--mu-wall" => o.mu_wall = num(v, k),
            "--rolling" => o.rolling = num(v, k),
            "--restitution" => o.restitution = num(v, k),
            "--psd" => o.psd = num(v, k),
            "--dt-fraction" => o.dt_fraction = num(v, k),
            "--skip" => o.skip = num(v, k),
            "--window-particles" => o.window_particles = num(v, k),
            "--min-window" => o.min_window = num(v, k),
            "--settle" => o.settle = num(v, k),
            "--jobs" => o.jobs = num(v, k) as usize,
            "--seed" => o.seed = num(v, k) as u64,
            "--out" => o.out = v.into(),
            _ => panic!("unknown option {k}\n{HELP}"),
        }
        i += 2;
    }
    o
}

fn config(o: &Opts, flow_time: f64) -> FlodexConfig {
    let rolling = if o.rolling > 0.0 { "[contact]\ntype = \"hertz_mindlin\"\nrolling = { type = \"epsd\" }\n" } else { "" };
    let text = format!(
        r#"type = "flodex"
seed = {seed}
{rolling}[particles]
mean_diameter_m = {d}
psd_relative_std = {psd}
density_kg_m3 = 1000.0
effective_modulus_pa = {modulus}
restitution = {e}
sliding_friction = {mu}
rolling_friction = {rolling_mu}
rotation_locked = {locked}
[wall]
sliding_friction = {mu_wall}
restitution = {e}
[geometry]
profile = "reduced"
cylinder_diameter_d = {cyl}
cylinder_height_d = {height}
factory_height_d = 10.0
[protocol]
fill_fraction = {fill}
settle_time_s = {settle}
flow_time_limit_s = {flow_time}
stall_time_s = 0.2
stress_window_s = 0.01
dt_fraction = {dt}
recycle = true
[output]
side_view = true
"#,
        seed = o.seed,
        d = o.d,
        psd = o.psd,
        modulus = o.modulus,
        e = o.restitution,
        mu = o.mu,
        rolling_mu = o.rolling,
        locked = o.locked,
        mu_wall = o.mu_wall,
        cyl = o.cylinder_d,
        height = o.height_d,
        fill = o.fill,
        settle = o.settle,
        flow_time = flow_time,
        dt = o.dt_fraction,
    );
    let t: toml::Table = toml::from_str(&text).unwrap();
    FlodexConfig::from_table(&t).unwrap_or_else(|e| panic!("config: {e}"))
}

fn main() {
    let o = parse();
    let reg = demcal::builtin_registry().unwrap();
    let g = 9.81;
    std::fs::create_dir_all(&o.out).unwrap();
    // Each run's length: the start-up, then a window in which about `window_particles` spheres
    // pass at the rate Beverloo predicts with C = 0.58, k = 1.5 and a solid fraction of 0.6 (this
    // sets only how long the run is; the fit below uses what was measured).
    let m_p = 1000.0 * std::f64::consts::PI / 6.0 * o.d.powi(3);
    let flow_time = |kd: f64| {
        let w = beverloo_rate(0.58, 1.5, 600.0, g, kd * o.d, o.d).max(1e-12);
        o.skip + (o.window_particles * m_p / w).max(o.min_window)
    };
    println!(
        "Beverloo study: orifices {:?} d, d = {} mm, cylinder {} d x {} d (fill {}), E' = {:.2e} Pa, mu {} (wall {}), rolling {}, e {}, psd {}, rotation {}, dt {} t_R, skip {} s, {} jobs",
        o.orifices_d,
        o.d * 1e3,
        o.cylinder_d,
        o.height_d,
        o.fill,
        o.modulus,
        o.mu,
        o.mu_wall,
        o.rolling,
        o.restitution,
        o.psd,
        if o.locked { "locked" } else { "free" },
        o.dt_fraction,
        o.skip,
        o.jobs
    );
    let clock = Instant::now();
    // Longest runs first, each worker taking the next when it is free (so the jobs finish about
    // together); each run is single-threaded.
    let mut order: Vec<usize> = (0..o.orifices_d.len()).collect();
    order.sort_by(|&a, &b| flow_time(o.orifices_d[b]).total_cmp(&flow_time(o.orifices_d[a])));
    let next = AtomicUsize::new(0);
    let done = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..o.jobs.max(1).min(order.len()) {
            scope.spawn(|| loop {
                let Some(&i) = order.get(next.fetch_add(1, Ordering::SeqCst)) else { break };
                let kd = o.orifices_d[i];
                let start = Instant::now();
                let rig = FlodexRig::new(config(&o, flow_time(kd)));
                let t = rig.trial(&reg, kd * o.d, o.seed.wrapping_add(i as u64), 1, true).unwrap_or_else(|e| panic!("orifice {kd} d: {e}"));
                let secs = start.elapsed().as_secs_f64();
                eprintln!("[beverloo] orifice {kd} d done in {secs:.0} s ({} spheres, fill {:.3} s simulated)", t.particle_count, t.fill_time_s);
                done.lock().unwrap().push((i, t, secs));
            });
        }
    });
    let mut runs: Vec<(usize, Trial, f64)> = done.into_inner().unwrap();
    runs.sort_by_key(|r| r.0);
    let wall = clock.elapsed().as_secs_f64();
    let mut rates: Vec<SteadyRate> = Vec::new();
    let mut rho_b = 0.0;
    println!("\n  D/d   n      rho_b    h0/D   h_end/D  recycled  window (s)     W (kg/s)            block rates (kg/s)             run (s)");
    for (i, t, secs) in &runs {
        let kd = o.orifices_d[*i];
        let r = steady_rate(&t.discharge, o.skip, t.flow_time_s, 4).unwrap_or_else(|| panic!("orifice {kd} d: the window is too short"));
        let dd = kd * o.d;
        println!(
            "  {kd:4.1} {:6} {:7.1} {:6.2} {:7.2} {:8}  {:.3}-{:.3}  {:.4e} +- {:.1e}  [{}]  {secs:6.0}",
            t.particle_count,
            t.stress.bulk_density_kg_m3,
            t.stress.bed_height_m / dd,
            t.end_bed_height_m / dd,
            t.recycled_count,
            r.t_start_s,
            r.t_end_s,
            r.rate_kg_s,
            r.std_err_kg_s,
            r.block_rates_kg_s.iter().map(|x| format!("{x:.4e}")).collect::<Vec<_>>().join(" ")
        );
        if !t.flow_stopped {
            // Expected: the run ends at its time limit while still flowing.
        } else {
            println!("  warning: the flow through {kd} d stopped after {:.3} s (a jam)", t.flow_time_s);
        }
        rho_b += t.stress.bulk_density_kg_m3 / runs.len() as f64;
        rates.push(r);
    }
    let dd: Vec<f64> = runs.iter().map(|r| o.orifices_d[r.0] * o.d).collect();
    let w: Vec<f64> = rates.iter().map(|r| r.rate_kg_s).collect();
    let we: Vec<f64> = rates.iter().map(|r| r.std_err_kg_s).collect();
    let fit = fit_beverloo(&dd, &w, &we, rho_b, g, o.d);
    let unweighted = fit_beverloo(&dd, &w, &vec![0.0; w.len()], rho_b, g, o.d);
    match (&fit, &unweighted) {
        (Some(f), Some(u)) => {
            println!(
                "\nBeverloo fit (weighted, W^(2/5) vs D): C = {:.3} +- {:.3}, k = {:.2} +- {:.2} (rho_b {:.1} kg/m^3, reduced chi2 {:.2})",
                f.c, f.c_std_err, f.k, f.k_std_err, rho_b, f.reduced_chi2
            );
            println!("                  (unweighted):         C = {:.3} +- {:.3}, k = {:.2} +- {:.2}", u.c, u.c_std_err, u.k, u.k_std_err);
            println!("expected for real grains: C 0.5-0.7 (about 0.58), k 1-3 (about 1.5)");
        }
        _ => println!("\nno fit: it needs three orifices or more with positive rates"),
    }
    println!("wall time {wall:.0} s on {} jobs", o.jobs);

    // Outputs: the summary, the series, the plot of W^(2/5) against D with the line.
    let summary = serde_json::json!({
        "orifices_d": o.orifices_d, "particle_diameter_m": o.d, "cylinder_diameter_d": o.cylinder_d, "cylinder_height_d": o.height_d,
        "fill_fraction": o.fill, "effective_modulus_pa": o.modulus, "sliding_friction": o.mu, "wall_friction": o.mu_wall,
        "rolling_friction": o.rolling, "restitution": o.restitution, "psd_relative_std": o.psd, "rotation_locked": o.locked,
        "dt_fraction": o.dt_fraction, "skip_s": o.skip, "rho_b_kg_m3": rho_b, "rates": rates, "fit": fit, "fit_unweighted": unweighted,
        "wall_time_s": wall,
        "runs": runs.iter().map(|(i, t, secs)| serde_json::json!({
            "orifice_d": o.orifices_d[*i], "particles": t.particle_count, "bulk_density_kg_m3": t.stress.bulk_density_kg_m3,
            "bed_height_m": t.stress.bed_height_m, "end_bed_height_m": t.end_bed_height_m, "recycled": t.recycled_count,
            "fill_time_s": t.fill_time_s, "flow_time_s": t.flow_time_s, "flow_stopped": t.flow_stopped, "run_time_s": secs,
            "discharge_t_s": t.discharge.iter().map(|s| s.t_s).collect::<Vec<_>>(),
            "discharge_kg": t.discharge.iter().map(|s| s.mass_kg).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
    });
    std::fs::write(o.out.join("summary.json"), serde_json::to_string_pretty(&summary).unwrap()).unwrap();
    for (i, t, _) in &runs {
        if let Some(svg) = &t.side_view_svg {
            svg.write(&o.out.join(format!("side_view_{}d.svg", o.orifices_d[*i]))).unwrap();
        }
    }
    let Some(fit) = fit else { return };
    use demcal::plot::{Plot, Style};
    let mut p = Plot::new(&format!("Beverloo: C = {:.3}, k = {:.2}", fit.c, fit.k), "D / d", "W^(2/5) ((kg/s)^(2/5))");
    let xd: Vec<f64> = dd.iter().map(|x| x / o.d).collect();
    let y: Vec<f64> = w.iter().map(|x| x.powf(0.4)).collect();
    p.scatter(&xd, &y, Style::color(0), Some("measured"));
    let x_line = [fit.k, xd.iter().cloned().fold(0.0, f64::max) + 1.0];
    let y_line: Vec<f64> = x_line.iter().map(|x| fit.slope * x * o.d + fit.intercept).collect();
    p.line(&x_line, &y_line, Style::color(1), Some("least squares"));
    p.x_range(0.0, x_line[1]);
    p.write(&o.out.join("beverloo.svg")).unwrap();
}
