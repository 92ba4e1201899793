//! `demcal doe`, `demcal campaign ...`, `demcal calibrate`.

#[derive(clap::Subcommand)]
pub enum CalibrationCommand {
    /// Print a design of experiments.
    Doe,
}

pub fn run(cmd: CalibrationCommand) -> Result<(), String> {
    match cmd {
        CalibrationCommand::Doe => Err("not yet".into()),
    }
}
