//! `demcal doe`, `demcal campaign plan|run|run-case|status|collect|analyze`, `demcal calibrate`.

use clap::{Args, Subcommand};
use demcal::calibration as cal;
use std::path::{Path, PathBuf};

/// The bundled design of the thesis, Table 5.4.
const THESIS_DESIGN: &str = include_str!("../examples/calibration/thesis-table-5.4.toml");

#[derive(Subcommand)]
pub enum CalibrationCommand {
    /// Print (and optionally write as CSV) a design of experiments.
    Doe(DoeArgs),
    /// Plan, run, inspect, collect and analyze a campaign of rig runs.
    Campaign {
        #[command(subcommand)]
        cmd: CampaignCommand,
    },
    /// Calibrate a measured material against a campaign's response models (thesis 6.3).
    Calibrate(CalibrateArgs),
    /// Calibrate measured powders on the response library, verify by DEM, and write one report.
    Report(crate::report_cli::ReportArgs),
    /// Diagnose a material: what the baseline model gets wrong, the candidate extension that
    /// explains it, and the gain, verified by DEM.
    Diagnose(crate::diagnose_cli::DiagnoseArgs),
}

#[derive(Args)]
pub struct DoeArgs {
    /// A design file (`schema = "demcal-design/1"`); without it, the thesis's Table 5.4.
    pub design: Option<PathBuf>,
    /// Also write the cases as CSV here.
    #[arg(long)]
    pub csv: Option<PathBuf>,
}

#[derive(Subcommand)]
pub enum CampaignCommand {
    /// Write a campaign directory's plan from a campaign config.
    Plan {
        /// The campaign config (`schema = "demcal-campaign/1"`).
        config: PathBuf,
        /// The campaign directory.
        #[arg(long)]
        dir: PathBuf,
        /// Replace a different existing plan (deletes its results).
        #[arg(long)]
        force: bool,
    },
    /// Run every case without a result, in parallel; restartable.
    Run {
        dir: PathBuf,
        /// Cases run at once (default: the number of cores).
        #[arg(long)]
        jobs: Option<usize>,
        /// Rerun cases recorded as failed too.
        #[arg(long)]
        retry_failed: bool,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Run one case by index (idempotent: skipped when its result exists), e.g. as a Slurm array task.
    RunCase {
        dir: PathBuf,
        /// The case index; defaults to $SLURM_ARRAY_TASK_ID.
        index: Option<usize>,
        /// Rerun even when a result exists.
        #[arg(long)]
        force: bool,
    },
    /// Count completed, failed and pending cases.
    Status { dir: PathBuf },
    /// Gather every result into DIR/results.csv.
    Collect { dir: PathBuf },
    /// Factorial analysis of the responses: ANOVA, Pareto, selected terms, models, plots.
    Analyze {
        dir: PathBuf,
        /// Responses to analyze (default: all the plan collects).
        #[arg(long)]
        response: Vec<String>,
        #[arg(long, default_value_t = 0.05)]
        alpha: f64,
        /// Holm-correct the term p-values.
        #[arg(long)]
        holm: bool,
        /// Where plots go (default DIR/analysis).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Leave failed cases out instead of stopping.
        #[arg(long)]
        skip_failed: bool,
    },
}

#[derive(Args)]
pub struct CalibrateArgs {
    /// The campaign directory whose results give the response models.
    #[arg(long)]
    pub campaign: PathBuf,
    /// Measured powders (`schema = "measured-powders/1"`).
    #[arg(long)]
    pub measured: PathBuf,
    /// The material to calibrate.
    #[arg(long)]
    pub material: String,
    /// Run the rig at the calibrated values and compare with the measurements.
    #[arg(long)]
    pub verify: bool,
    /// Seeds of each verification (the campaign's base seed and the next ones).
    #[arg(long, default_value_t = 2)]
    pub verify_seeds: usize,
    /// Verification runs at once (default: the number of cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Interpolate the calibrated values at these sigma_end (kPa), comma separated.
    #[arg(long, value_delimiter = ',')]
    pub interpolate_kpa: Vec<f64>,
    /// Where the report and plots go (default CAMPAIGN/calibration-MATERIAL).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Leave failed cases out instead of stopping.
    #[arg(long)]
    pub skip_failed: bool,
    /// Use cases whose pre-shear did not reach steady state (`preshear_converged` = 0).
    #[arg(long)]
    pub allow_unconverged: bool,
}

fn e2s<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Runs a calibration command; `plugins` (`--plugin`) join the registry of every rig it builds.
pub fn run(cmd: CalibrationCommand, plugins: &[PathBuf]) -> Result<(), String> {
    let builds_no_rig = |what: &str| {
        if !plugins.is_empty() {
            eprintln!("note: `{what}` builds no rig, so --plugin has no effect on it");
        }
    };
    match cmd {
        CalibrationCommand::Doe(a) => {
            builds_no_rig("doe");
            doe(a)
        }
        CalibrationCommand::Campaign { cmd } => {
            match &cmd {
                CampaignCommand::Status { .. } => builds_no_rig("campaign status"),
                CampaignCommand::Collect { .. } => builds_no_rig("campaign collect"),
                CampaignCommand::Analyze { .. } => builds_no_rig("campaign analyze"),
                _ => {}
            }
            campaign(cmd, plugins)
        }
        CalibrationCommand::Report(a) => crate::report_cli::run(a, plugins),
        CalibrationCommand::Diagnose(a) => crate::diagnose_cli::run(a, plugins),
        CalibrationCommand::Calibrate(a) => {
            if !a.verify {
                builds_no_rig("calibrate` without `--verify");
            }
            calibrate(a, plugins)
        }
    }
}

fn doe(a: DoeArgs) -> Result<(), String> {
    let (text, origin) = match &a.design {
        Some(p) => (std::fs::read_to_string(p).map_err(|e| format!("reading {}: {e}", p.display()))?, p.display().to_string()),
        None => (THESIS_DESIGN.to_string(), "thesis Table 5.4 (bundled)".to_string()),
    };
    let spec = cal::design::DesignSpec::parse(&text, &origin).map_err(e2s)?;
    let d = spec.build().map_err(e2s)?;
    println!("design: {origin} ({}, {} cases)", spec.kind, d.cases.len());
    let mut csv = String::from("index,kind,replicate");
    print!("{:>5} {:>9}", "case", "kind");
    for f in &d.factors {
        print!(" {:>12}", f.name);
        csv += &format!(",{}", f.name);
    }
    println!();
    csv.push('\n');
    for c in &d.cases {
        let kind = format!("{:?}", c.kind).to_lowercase();
        print!("{:>5} {:>9}", c.index, kind);
        csv += &format!("{},{kind},{}", c.index, c.replicate);
        for v in &c.values {
            print!(" {:>12.4e}", v);
            csv += &format!(",{v:e}");
        }
        println!();
        csv.push('\n');
    }
    if let Some(p) = a.csv {
        cal::campaign::write_atomic(&p, csv.as_bytes()).map_err(e2s)?;
        println!("wrote {}", p.display());
    }
    Ok(())
}

/// The built-in registry and the libraries of `--plugin`.
fn registry(plugins: &[PathBuf]) -> Result<demcal::core::registry::Registry, String> {
    let mut r = demcal::builtin_registry().map_err(e2s)?;
    demcal::core::dynamic::load_libraries(&mut r, plugins).map_err(e2s)?;
    Ok(r)
}

fn open(dir: &Path) -> Result<cal::campaign::Campaign, String> {
    cal::campaign::Campaign::open(dir).map_err(e2s)
}

fn campaign(cmd: CampaignCommand, plugins: &[PathBuf]) -> Result<(), String> {
    match cmd {
        CampaignCommand::Plan { config, dir, force } => {
            let reg = registry(plugins)?;
            let plan = cal::campaign::Campaign::plan_from_config(&config, &reg).map_err(e2s)?;
            let existed = cal::campaign::Campaign::plan_path(&dir).exists();
            let c = cal::campaign::Campaign::create(&dir, &plan, force).map_err(e2s)?;
            println!(
                "planned {} cases of `{}` in {} (factors: {}; responses: {})",
                c.plan.design.cases.len(),
                c.plan.name,
                dir.display(),
                c.plan.design.factor_names().join(", "),
                c.plan.responses.join(", ")
            );
            let done = c.status().map_err(e2s)?;
            if existed && done.ok + done.failed.len() > 0 {
                println!("kept {} computed cases", done.ok + done.failed.len());
            }
            Ok(())
        }
        CampaignCommand::Run { dir, jobs, retry_failed, quiet } => {
            let reg = registry(plugins)?;
            let c = open(&dir)?;
            let s = c.run(&reg, &cal::campaign::RunOptions { jobs, retry_failed, progress: !quiet }).map_err(e2s)?;
            println!("ran {} cases ({} failed), skipped {} already done", s.ran, s.failed, s.skipped);
            // The campaign's plain-file results stay whole with its cases (a library family
            // regenerated by `campaign run` needs no separate `collect`).
            let (p, n) = c.collect().map_err(e2s)?;
            println!("wrote {} ({n} of {} cases)", p.display(), c.plan.design.cases.len());
            let m = cal::library::Manifest::of(&c, demcal::provenance()).map_err(e2s)?;
            let p = m.write(&dir).map_err(e2s)?;
            println!("{}: {:.0} CPU-s over {} cases (median {:.1} CPU-s)", p.display(), m.cpu_s_total, m.ok + m.failed, m.cpu_s_median.unwrap_or(f64::NAN));
            print_status(&c)
        }
        CampaignCommand::RunCase { dir, index, force } => {
            let index = match index {
                Some(i) => i,
                None => std::env::var("SLURM_ARRAY_TASK_ID")
                    .ok()
                    .and_then(|v| v.parse().ok())
                    .ok_or("give the case index, or run inside a Slurm array task (SLURM_ARRAY_TASK_ID)")?,
            };
            let reg = registry(plugins)?;
            let c = open(&dir)?;
            match c.run_case(&reg, index, force).map_err(e2s)? {
                cal::campaign::CaseOutcome::Skipped => println!("case {index}: already done ({})", c.case_path(index).display()),
                cal::campaign::CaseOutcome::Ran(r) => match &r.error {
                    None => println!("case {index}: ok in {:.3} s ({} CPU-s)", r.wall_s, r.cpu_s.map(|c| format!("{c:.3}")).unwrap_or_else(|| "?".into())),
                    Some(e) => println!("case {index}: failed: {e}"),
                },
            }
            Ok(())
        }
        CampaignCommand::Status { dir } => print_status(&open(&dir)?),
        CampaignCommand::Collect { dir } => {
            let c = open(&dir)?;
            let (p, n) = c.collect().map_err(e2s)?;
            let total = c.plan.design.cases.len();
            println!("wrote {} ({n} of {total} cases)", p.display());
            let m = cal::library::Manifest::of(&c, demcal::provenance()).map_err(e2s)?;
            println!("wrote {}", m.write(&dir).map_err(e2s)?.display());
            if n < total {
                eprintln!("warning: {} cases are still pending; run `demcal campaign run {}`", total - n, dir.display());
            }
            Ok(())
        }
        CampaignCommand::Analyze { dir, response, alpha, holm, out, skip_failed } => {
            let c = open(&dir)?;
            // Asked-for responses must be defined in every case; by default, those that are not
            // are left out (named).
            let responses = if response.is_empty() {
                let undefined = c.undefined(&c.plan.responses, skip_failed).map_err(e2s)?;
                for (r, cases) in &undefined {
                    let first = &cases[0];
                    eprintln!(
                        "warning: `{r}` is undefined in {} cases ({}; case {}: {}) and is not analyzed",
                        cases.len(),
                        cal::campaign::case_list(&cases.iter().map(|c| c.0).collect::<Vec<_>>()),
                        first.0,
                        first.1
                    );
                }
                let defined: Vec<String> = c.plan.responses.iter().filter(|r| !undefined.contains_key(*r)).cloned().collect();
                if defined.is_empty() {
                    return Err(format!("no response of campaign {} is defined in every case; see the warnings", dir.display()));
                }
                defined
            } else {
                response
            };
            let data = c.dataset(&responses, skip_failed).map_err(e2s)?;
            let out = out.unwrap_or_else(|| dir.join("analysis"));
            let opts = cal::factorial::AnovaOptions { alpha, holm, interactions: true };
            let a = cal::workflow::analyze(&data, &responses, &opts, Some(&out)).map_err(e2s)?;
            for r in &a.responses {
                let an = &r.anova;
                println!(
                    "\n== {} ({} runs, {} residual dof, MSE {:.4e}, R^2 {:.4}, critical t {:.3} at alpha {}) ==",
                    an.response, an.n, an.df_resid, an.mse, an.r2, an.t_critical, an.alpha
                );
                println!("{:<28} {:>3} {:>12} {:>10} {:>10} {:>10}  sel", "term", "df", "SS", "F", "p", if an.holm { "p (Holm)" } else { "" });
                for t in &an.terms {
                    println!(
                        "{:<28} {:>3} {:>12.4e} {:>10.3} {:>10.4} {:>10}  {}",
                        t.name,
                        t.df,
                        t.ss,
                        t.f,
                        t.p,
                        t.p_holm.map(|p| format!("{p:.4}")).unwrap_or_default(),
                        if t.significant { "*" } else { "" }
                    );
                }
                println!("Pareto of standardized effects (|t| > {:.3} significant):", an.t_critical);
                for e in an.pareto.iter().take(8) {
                    println!("  {:<34} |t| = {:>8.3}{}", e.name, e.t.abs(), if e.t.abs() > an.t_critical { " *" } else { "" });
                }
                println!("model: {}   (R^2 {:.4}, adjusted {:.4}{})", r.model.equation(), r.model.r2, r.model.adj_r2, replication_summary(&r.model));
                for w in &r.model.warnings {
                    println!("warning: {w}");
                }
            }
            println!("\ncorrelations (Pearson r, p):");
            for k in &a.correlations {
                println!("  {} ~ {}: r = {:.3}, p = {:.3e}", k.a, k.b, k.r, k.p);
            }
            let json = serde_json::to_string_pretty(&a).map_err(e2s)?;
            cal::campaign::write_atomic(&out.join("analysis.json"), json.as_bytes()).map_err(e2s)?;
            println!("plots and analysis.json in {}", out.display());
            Ok(())
        }
    }
}

fn print_status(c: &cal::campaign::Campaign) -> Result<(), String> {
    let s = c.status().map_err(e2s)?;
    println!("{}: {} cases: {} ok, {} failed, {} pending", c.dir.display(), s.total, s.ok, s.failed.len(), s.pending.len());
    for (i, e) in &s.failed {
        println!("  case {i} failed: {e}");
    }
    if !s.failed.is_empty() {
        println!("rerun the failed cases with `demcal campaign run {} --retry-failed`", c.dir.display());
    }
    Ok(())
}

fn calibrate(a: CalibrateArgs, plugins: &[PathBuf]) -> Result<(), String> {
    let c = open(&a.campaign)?;
    let measured = cal::measured::MeasuredFile::load(&a.measured).map_err(e2s)?;
    let material = measured.material(&a.material).map_err(e2s)?;
    let settings = cal::workflow::CalibrationSettings::from_plan(&c.plan).map_err(e2s)?;
    let reg = if a.verify { Some(registry(plugins)?) } else { None };
    let out = a.out.clone().unwrap_or_else(|| a.campaign.join(format!("calibration-{}", material.name)));
    let options = cal::workflow::CalibrateOptions {
        verify: reg.as_ref(),
        verify_seeds: verify_seeds(&c, a.verify_seeds),
        jobs: a.jobs.unwrap_or_else(rayon::current_num_threads),
        verify_out: a.verify.then(|| out.join("verify")),
        verify_set: Vec::new(),
        interpolate_kpa: a.interpolate_kpa.clone(),
        skip_failed: a.skip_failed,
        allow_unconverged: a.allow_unconverged,
    };
    // Progress on stderr (drawn only on a terminal): the solver's iteration, best value, front
    // size and evaluations.
    let bar = indicatif::ProgressBar::new_spinner();
    let mut observer = cal::optimize::FnObserver(|p: &cal::optimize::Progress| {
        if p.iteration % 10 == 0 {
            let of = p.max_iterations.map(|m| format!("/{m}")).unwrap_or_default();
            bar.set_message(format!("{} iteration {}{of}: best {:.4e}, front {}, {} evaluations", p.solver, p.iteration, p.best, p.front_size, p.evaluations));
            bar.tick();
        }
    });
    let report = cal::workflow::calibrate_material(&c, material, &settings, &options, &mut observer).map_err(e2s)?;
    bar.finish_and_clear();
    for w in report.rows.first().map(|r| r.warnings.iter().filter(|w| w.contains("--allow-unconverged"))).into_iter().flatten() {
        eprintln!("warning: {w}");
    }
    std::fs::create_dir_all(&out).map_err(|e| format!("creating {}: {e}", out.display()))?;
    let target_names: Vec<String> = settings.targets.iter().map(|t| t.response.clone()).collect();
    println!(
        "Calibration of {} against campaign `{}` (E' = {:.3} MPa; tolerance {:.1}%; thesis Table 6.3 layout)",
        material.name,
        c.plan.name,
        settings.pair_modulus_pa / 1e6,
        100.0 * settings.tolerance
    );
    print!("{:>10}", "sigma_end");
    for v in &settings.variables {
        print!(" {:>12}", v);
    }
    for t in &target_names {
        print!(" {:>18}", format!("err {t} %"));
    }
    print!(" {:>20}", "partial valid. %");
    println!(" {:>9}  rig inputs", "solutions");
    for r in &report.rows {
        let b = r.calibration.best();
        print!("{:>6.2} kPa", r.sigma_end_kpa);
        for v in &settings.variables {
            print!(" {:>12.4e}", b.values[v]);
        }
        for e in &b.errors {
            print!(" {:>18.3}", 100.0 * e);
        }
        match &r.validation {
            Some((_, _, _, e)) => print!(" {:>20.2}", 100.0 * e),
            None => print!(" {:>20}", "-"),
        }
        let inputs: Vec<String> = r
            .inputs
            .iter()
            .filter(|(p, _)| settings.variables.iter().any(|v| c.plan.space.iter().any(|e| &e.factor == v && &e.path == *p)))
            .map(|(p, v)| format!("{p} = {v:.4e}"))
            .collect();
        println!(" {:>9}  {}", r.calibration.solutions.len(), inputs.join(", "));
    }
    for r in &report.rows {
        println!(
            "\nsigma_end = {} kPa ({} = {:.4e}{}):",
            r.sigma_end_kpa,
            settings.stress_factor,
            r.stress_value,
            if r.at_design_level { ", a design level: fixed-stress fit" } else { "" }
        );
        for m in &r.models {
            println!("  model {}   R^2 {:.4}{}", m.equation(), m.r2, replication_summary(m));
            for n in &m.notes {
                println!("    note: {n}");
            }
        }
        println!(
            "  NSGA-II Pareto front: {} members, {} evaluations; {} solution(s){}",
            r.calibration.pareto.len(),
            r.calibration.evaluations,
            r.calibration.solutions.len(),
            if r.calibration.unique { ", unique" } else { ", NOT unique" }
        );
        for (i, s) in r.calibration.solutions.iter().enumerate() {
            println!(
                "  solution {}: {}  errors {:?} %{}",
                i + 1,
                cal::calibrate::fmt_values(&s.values),
                s.errors.iter().map(|e| (1e4 * e).round() / 1e2).collect::<Vec<_>>(),
                if s.converged { "" } else { " (not converged)" }
            );
        }
        if let Some((name, pred, meas, e)) = &r.validation {
            println!("  partial validation: model {name} = {pred:.3} vs measured {meas:.3} ({:.2}%)", 100.0 * e);
        }
        for v in &r.verify {
            println!(
                "  verify (rig, seeds {:?}): {} = {:.4e}{} vs measured {:.4e} ({:.2}%)",
                v.seeds,
                v.response,
                v.mean,
                v.std.map(|s| format!(" +- {s:.2e}")).unwrap_or_default(),
                v.measured,
                100.0 * v.rel_error
            );
        }
        for w in &r.warnings {
            println!("  warning: {w}");
        }
        let svg = cal::plots::calibration_front_svg(&r.calibration, &format!("{} at {} kPa", material.name, r.sigma_end_kpa), &target_names);
        svg.write(&out.join(format!("front-{}kPa.svg", r.sigma_end_kpa))).map_err(e2s)?;
    }
    for v in &settings.variables {
        let pts: Vec<(f64, f64)> = report.rows.iter().map(|r| (r.sigma_end_kpa, r.calibration.best().values[v])).collect();
        cal::plots::over_sigma_svg(v, &pts).write(&out.join(format!("{v}-over-sigma_end.svg"))).map_err(e2s)?;
    }
    for (v, i) in &report.interpolations {
        println!(
            "interpolated {v} at {} kPa: linear {:.4e}, log-log {:.4e}{}",
            i.at,
            i.linear,
            i.log_log,
            if i.extrapolated { " (EXTRAPOLATED beyond the calibrated sigma_end)" } else { "" }
        );
    }
    let json = serde_json::to_string_pretty(&report).map_err(e2s)?;
    cal::campaign::write_atomic(&out.join("report.json"), json.as_bytes()).map_err(e2s)?;
    println!("report and plots in {}", out.display());
    Ok(())
}

/// `n` verification seeds: the campaign's base seed and the ones after it.
pub fn verify_seeds(c: &cal::campaign::Campaign, n: usize) -> Vec<i64> {
    let Some(key) = &c.plan.seed_key else {
        if n > 1 {
            eprintln!("note: campaign {} names no `seed_key`, so each verification runs once, at its config's seed", c.dir.display());
        }
        return Vec::new();
    };
    let base = cal::space::get_path(&c.plan.rig, key).and_then(|v| v.as_integer()).unwrap_or(1);
    (0..n.max(1) as i64).map(|k| base + k).collect()
}

/// `, point means R^2 ..., lack of fit p ...` where the model's design points are replicated.
fn replication_summary(m: &cal::response::ResponseModel) -> String {
    m.replication
        .as_ref()
        .map(|r| {
            format!(
                ", point means {:.4} over {} points of {:.0} runs{}",
                r.r2_means,
                r.points,
                r.runs_per_point,
                r.lack_of_fit_p.map(|p| format!(", lack of fit p {p:.3}")).unwrap_or_default()
            )
        })
        .unwrap_or_default()
}

/// A `KEY=VALUE` rig config setting (`--verify-set`): the value read as TOML (`0.3`, `true`,
/// `"standard"`), or as a bare name where it is not TOML (`profile=standard`).
pub fn parse_config_setting(text: &str) -> Result<(String, toml::Value), String> {
    let (key, value) = text.split_once('=').ok_or_else(|| format!("`{text}` is not KEY=VALUE; write it like `profile=standard`"))?;
    let (key, value) = (key.trim(), value.trim());
    if key.is_empty() || value.is_empty() {
        return Err(format!("`{text}` needs a key and a value, like `profile=standard`"));
    }
    let parsed = toml::from_str::<toml::Table>(&format!("v = {value}")).ok().and_then(|mut t| t.remove("v"));
    Ok((key.to_string(), parsed.unwrap_or_else(|| toml::Value::String(value.to_string()))))
}
