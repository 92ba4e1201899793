//! The rig interface: a virtual test built from a config, run on the engine, returning named
//! responses with units plus time series. Calibration talks to rigs only through this.

use crate::error::Result;
use crate::registry::Registry;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// One scalar result of a rig, with its unit (`phi_crit_deg`, `deg`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Response {
    pub name: String,
    pub unit: String,
    pub value: f64,
}

/// A named time series (x in `x_unit`, typically seconds or metres of wall travel).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TimeSeries {
    pub name: String,
    pub x_name: String,
    pub x_unit: String,
    pub unit: String,
    pub x: Vec<f64>,
    pub values: Vec<f64>,
}

/// Everything a rig run returns.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RigOutput {
    pub responses: Vec<Response>,
    pub series: Vec<TimeSeries>,
    /// Rig-specific details (locus points, per-stage figures), as JSON.
    #[serde(default)]
    pub details: serde_json::Value,
}

impl RigOutput {
    pub fn response(&self, name: &str) -> Option<f64> {
        self.responses.iter().find(|r| r.name == name).map(|r| r.value)
    }
    pub fn push(&mut self, name: &str, unit: &str, value: f64) {
        self.responses.push(Response { name: name.into(), unit: unit.into(), value });
    }
}

/// A progress callback: fraction done in [0, 1] and the current stage.
pub type Progress<'a> = &'a (dyn Fn(f64, &str) + Sync);

/// How a rig run is executed.
pub struct RigContext<'a> {
    pub registry: &'a Registry,
    /// Where the rig may write files (snapshots, series); `None` for none.
    pub output_dir: Option<PathBuf>,
    /// Worker threads for the simulations inside this run (1 when a campaign runs cases in
    /// parallel, to avoid oversubscription).
    pub threads: usize,
    pub progress: Option<Progress<'a>>,
}

impl<'a> RigContext<'a> {
    pub fn new(registry: &'a Registry) -> Self {
        RigContext { registry, output_dir: None, threads: 1, progress: None }
    }
    pub fn report(&self, fraction: f64, stage: &str) {
        if let Some(p) = self.progress {
            p(fraction.clamp(0.0, 1.0), stage);
        }
    }
}

/// A named response a rig promises, for listing and for calibration's checks.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResponseSpec {
    pub name: String,
    pub unit: String,
    pub description: String,
}

pub trait Rig: Send + Sync {
    /// The responses `run` returns.
    fn response_specs(&self) -> Vec<ResponseSpec>;
    fn run(&self, ctx: &RigContext<'_>) -> Result<RigOutput>;
}
