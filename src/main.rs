use clap::{Parser, Subcommand};

mod calibration_cli;

/// demcal: a DEM engine with plugin contact laws, virtual test rigs and a calibration toolkit.
#[derive(Parser)]
#[command(name = "demcal", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    #[command(flatten)]
    Calibration(calibration_cli::CalibrationCommand),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Calibration(cmd) => calibration_cli::run(cmd),
    };
    if let Err(e) = result {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
