use clap::{Parser, Subcommand};
use std::path::PathBuf;

mod calibration_cli;
mod diagnose_cli;
mod flodex_validation;
mod locus_cli;
mod memory;
mod plugins_cli;
mod report_cli;
mod run;

/// demcal: a DEM engine with plugin contact laws, virtual test rigs and a calibration toolkit.
#[derive(Parser)]
#[command(name = "demcal", version, about)]
struct Cli {
    /// Load a contact-law plugin library (a cdylib built against demcal-plugin-abi); repeatable.
    #[arg(long = "plugin", global = true, value_name = "PATH")]
    plugins: Vec<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scene or a rig described in TOML (a rig config has a top-level `type = "..."`).
    Run {
        config: PathBuf,
        /// Output folder (default: out/<config stem>).
        #[arg(long, conflicts_with = "resume")]
        output: Option<PathBuf>,
        /// Worker threads for the simulation; 0 means all cores. Without it: RAYON_NUM_THREADS
        /// if set, else a scene's `[simulation] threads` (default 1), a rig's 2. The results
        /// are the same bits whatever the count.
        #[arg(long, value_name = "N")]
        threads: Option<usize>,
        /// Continue a scene run from the checkpoint in its output folder DIR (written every
        /// `[output] checkpoint_every_s` and at the end), bit for bit as if never stopped; the
        /// observables are cut back to the checkpoint's frame and continued.
        #[arg(long, value_name = "DIR")]
        resume: Option<PathBuf>,
        /// Allow a scene run to write more frames than `[output] max_frames` (default 10000).
        #[arg(long, value_name = "N")]
        max_frames: Option<u64>,
        /// Where stderr is not a terminal (nohup, a batch job), a progress line every this many
        /// seconds instead of the bar.
        #[arg(long, value_name = "S", default_value_t = run::DEFAULT_PROGRESS_EVERY_S)]
        progress_every_s: f64,
    },
    /// The registry of contact laws, presets and rigs.
    Plugins {
        #[command(subcommand)]
        command: PluginsCommand,
    },
    /// Ring shear yield loci from tester data.
    Locus {
        #[command(subcommand)]
        command: LocusCommand,
    },
    #[command(flatten)]
    Calibration(calibration_cli::CalibrationCommand),
}

#[derive(Subcommand)]
enum LocusCommand {
    /// Evaluate measured ring shear data (CSV, several pre-shear levels): phi_lin, cohesion,
    /// f_c, sigma_1, ff_c with Jenike's class, phi_e, phi_sf, ff_rho.
    Evaluate {
        file: PathBuf,
        /// Print a JSON list of levels with unit-carrying keys.
        #[arg(long)]
        json: bool,
        /// Fit the locus through the pre-shear point too (the thesis's convention).
        #[arg(long)]
        with_preshear: bool,
    },
}

#[derive(Subcommand)]
enum PluginsCommand {
    /// Print every registered plugin with its parameters, units and ranges.
    List {
        /// Machine-readable output (the same as `--format json`).
        #[arg(long)]
        json: bool,
        /// `text`, `json`, or `markdown` (the tables of docs/contact-laws.md and docs/rig-reference.md).
        #[arg(long, default_value = "text")]
        format: String,
        /// With `--format markdown`: `laws` or `rigs` only.
        #[arg(long)]
        kind: Option<String>,
    },
}

/// The built-in registry plus the libraries given with `--plugin`.
fn registry(plugins: &[PathBuf]) -> Result<demcal_core::registry::Registry, String> {
    let mut r = demcal::builtin_registry().map_err(|e| e.to_string())?;
    demcal_core::dynamic::load_libraries(&mut r, plugins).map_err(|e| e.to_string())?;
    Ok(r)
}

/// Output piped into a reader that stops early (`demcal doe ... | head`) ends the process
/// quietly, as a Unix filter does, instead of a panic on the broken pipe: SIGPIPE back to its
/// default action (Rust's runtime ignores it).
fn die_quietly_on_a_closed_pipe() {
    #[cfg(unix)]
    {
        extern "C" {
            fn signal(signum: i32, handler: usize) -> usize;
        }
        const SIGPIPE: i32 = 13;
        const SIG_DFL: usize = 0;
        // SAFETY: resets one signal's disposition before any thread starts.
        unsafe {
            signal(SIGPIPE, SIG_DFL);
        }
    }
}

fn main() {
    die_quietly_on_a_closed_pipe();
    memory::return_large_blocks_to_the_system();
    // A run's stage CPU times count the simulation pools this thread starts from here on.
    let _ = demcal_core::cputime::run_cpu_seconds();
    let cli = Cli::parse();
    let plugins = cli.plugins;
    let result = match cli.command {
        Command::Run { config, output, threads, resume, max_frames, progress_every_s } => {
            if !(progress_every_s > 0.0 && progress_every_s.is_finite()) {
                eprintln!("error: --progress-every-s {progress_every_s}: give a positive number of seconds");
                std::process::exit(2);
            }
            let options = run::RunOptions { output, threads, resume, max_frames, progress_every_s };
            registry(&plugins).and_then(|r| run::run(&config, options, &r))
        }
        Command::Plugins { command: PluginsCommand::List { json, format, kind } } => {
            let section = match kind.as_deref() {
                None => Ok(plugins_cli::Section::All),
                Some("laws") => Ok(plugins_cli::Section::Laws),
                Some("rigs") => Ok(plugins_cli::Section::Rigs),
                Some(other) => Err(format!("--kind {other}: use `laws` or `rigs`")),
            };
            section.and_then(|section| {
                let r = registry(&plugins)?;
                match (json, format.as_str()) {
                    (true, _) | (false, "json") => Ok(print!("{}", plugins_cli::list(&r, true))),
                    (false, "text") => Ok(print!("{}", plugins_cli::list(&r, false))),
                    (false, "markdown") => Ok(print!("{}", plugins_cli::markdown(&r, section))),
                    (false, other) => Err(format!("--format {other}: use `text`, `json` or `markdown`")),
                }
            })
        }
        Command::Locus { command: LocusCommand::Evaluate { file, json, with_preshear } } => {
            locus_cli::evaluate(&file, json, with_preshear).map(|s| print!("{s}"))
        }
        Command::Calibration(cmd) => calibration_cli::run(cmd, &plugins),
    };
    if let Err(e) = result {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
