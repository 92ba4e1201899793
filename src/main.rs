use clap::{Parser, Subcommand};
use std::path::PathBuf;

mod calibration_cli;
mod locus_cli;
mod plugins_cli;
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
        #[arg(long)]
        output: Option<PathBuf>,
        /// Worker threads for the simulation.
        #[arg(long)]
        threads: Option<usize>,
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
        /// Machine-readable output.
        #[arg(long)]
        json: bool,
    },
}

/// The built-in registry plus the libraries given with `--plugin`.
fn registry(plugins: &[PathBuf]) -> Result<demcal_core::registry::Registry, String> {
    let mut r = demcal::builtin_registry().map_err(|e| e.to_string())?;
    demcal_core::dynamic::load_libraries(&mut r, plugins).map_err(|e| e.to_string())?;
    Ok(r)
}

fn main() {
    demcal_core::memory::return_large_blocks_to_the_system();
    let cli = Cli::parse();
    let plugins = cli.plugins;
    let result = match cli.command {
        Command::Run { config, output, threads } => registry(&plugins).and_then(|r| run::run(&config, output, threads, &r)),
        Command::Plugins { command: PluginsCommand::List { json } } => registry(&plugins).map(|r| print!("{}", plugins_cli::list(&r, json))),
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
