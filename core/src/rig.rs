//! The rig interface: a virtual test built from a config, run on the engine, returning named
//! responses with units plus time series. Calibration talks to rigs only through this.

use crate::error::Result;
use crate::registry::Registry;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// One scalar result of a rig, with its unit (`phi_crit_deg`, `deg`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Response {
    pub name: String,
    pub unit: String,
    /// NaN where undefined: written as JSON `null`, and read back from it.
    #[serde(deserialize_with = "null_as_nan")]
    pub value: f64,
}

/// JSON has no NaN: serde_json writes it as `null`; read `null` back as NaN.
fn null_as_nan<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<f64, D::Error> {
    Ok(<Option<f64> as serde::Deserialize>::deserialize(d)?.unwrap_or(f64::NAN))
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

/// The CPU time of one stage of a rig run (fill, consolidation, a shear point, ...).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageTime {
    pub stage: String,
    /// CPU seconds of the stage: the thread that ran it and the pools its simulations ran on
    /// ([`crate::cputime::run_cpu_seconds`]).
    pub cpu_s: f64,
    pub wall_s: f64,
}

/// Everything a rig run returns.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RigOutput {
    pub responses: Vec<Response>,
    pub series: Vec<TimeSeries>,
    /// Rig-specific details (locus points, per-stage figures), as JSON.
    #[serde(default)]
    pub details: serde_json::Value,
    /// Responses this run leaves undefined, by name, with the reason: their value is NaN
    /// (`null` in JSON) and the run is otherwise complete (a derived quantity such as phi_e
    /// that the measured locus does not define).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub undefined: BTreeMap<String, String>,
    /// What the user must know to trust the responses (a pre-shear that did not reach steady
    /// state), one sentence each.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    /// The CPU time of each stage, in the order they ran.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub stage_times: Vec<StageTime>,
}

impl RigOutput {
    pub fn response(&self, name: &str) -> Option<f64> {
        self.responses.iter().find(|r| r.name == name).map(|r| r.value)
    }
    pub fn push(&mut self, name: &str, unit: &str, value: f64) {
        self.responses.push(Response { name: name.into(), unit: unit.into(), value });
    }
    /// Adds a response the run does not define: NaN, with `reason` in [`RigOutput::undefined`].
    pub fn push_undefined(&mut self, name: &str, unit: &str, reason: &str) {
        self.push(name, unit, f64::NAN);
        self.undefined.insert(name.into(), reason.into());
    }
    /// Why `name` is undefined, where the run says so.
    pub fn undefined_reason(&self, name: &str) -> Option<&str> {
        self.undefined.get(name).map(String::as_str)
    }
}

/// CPU seconds the calling thread has used (POSIX `CLOCK_THREAD_CPUTIME_ID` on 64-bit Linux and
/// macOS; elsewhere, or where the clock fails, wall seconds since the first call).
pub fn thread_cpu_seconds() -> f64 {
    thread_clock::seconds()
}

#[cfg(all(any(target_os = "linux", target_os = "macos"), target_pointer_width = "64"))]
mod thread_clock {
    #[repr(C)]
    struct Timespec {
        tv_sec: i64,
        tv_nsec: i64,
    }
    extern "C" {
        fn clock_gettime(clock: i32, tp: *mut Timespec) -> i32;
    }
    #[cfg(target_os = "linux")]
    const CLOCK_THREAD_CPUTIME_ID: i32 = 3;
    #[cfg(target_os = "macos")]
    const CLOCK_THREAD_CPUTIME_ID: i32 = 16;
    pub fn seconds() -> f64 {
        let mut t = Timespec { tv_sec: 0, tv_nsec: 0 };
        // SAFETY: clock_gettime writes one timespec through a valid pointer.
        let rc = unsafe { clock_gettime(CLOCK_THREAD_CPUTIME_ID, &mut t) };
        if rc == 0 {
            t.tv_sec as f64 + 1e-9 * t.tv_nsec as f64
        } else {
            super::wall_clock::seconds()
        }
    }
}

#[cfg(not(all(any(target_os = "linux", target_os = "macos"), target_pointer_width = "64")))]
mod thread_clock {
    pub fn seconds() -> f64 {
        super::wall_clock::seconds()
    }
}

mod wall_clock {
    pub fn seconds() -> f64 {
        static START: std::sync::OnceLock<std::time::Instant> = std::sync::OnceLock::new();
        START.get_or_init(std::time::Instant::now).elapsed().as_secs_f64()
    }
}

/// Measures the stages of a rig run: [`StageClock::lap`] closes the stage that ran since the
/// last lap (or the start), counting the CPU time of the calling thread and of the pools its
/// simulations run on ([`crate::cputime::run_cpu_seconds`]).
pub struct StageClock {
    cpu: f64,
    wall: std::time::Instant,
}

impl Default for StageClock {
    fn default() -> Self {
        Self::start()
    }
}

impl StageClock {
    pub fn start() -> Self {
        StageClock { cpu: crate::cputime::run_cpu_seconds().0, wall: std::time::Instant::now() }
    }
    /// The stage that ran since the last lap, named `stage`; the clock restarts.
    pub fn lap(&mut self, stage: &str) -> StageTime {
        let (cpu, wall) = (crate::cputime::run_cpu_seconds().0, std::time::Instant::now());
        let t = StageTime { stage: stage.into(), cpu_s: (cpu - self.cpu).max(0.0), wall_s: (wall - self.wall).as_secs_f64() };
        self.cpu = cpu;
        self.wall = wall;
        t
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

#[cfg(test)]
mod tests {
    use super::*;

    /// An undefined response (NaN, `null` in JSON) reads back as NaN, so a stored run can be
    /// reused (a Flodex index above the largest disk, an undefined phi_e).
    #[test]
    fn an_output_with_an_undefined_response_round_trips_through_json() {
        let mut o = RigOutput::default();
        o.push("flowability_index_mm", "mm", f64::NAN);
        o.push("index_runs", "-", 10.0);
        let json = serde_json::to_string(&o).unwrap();
        assert!(json.contains("null"), "{json}");
        let back: RigOutput = serde_json::from_str(&json).unwrap();
        assert!(back.response("flowability_index_mm").unwrap().is_nan());
        assert_eq!(back.response("index_runs"), Some(10.0));
    }

    #[test]
    fn thread_cpu_time_counts_work_on_this_thread_only() {
        let t0 = thread_cpu_seconds();
        let mut x = 0u64;
        for i in 0..20_000_000u64 {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(i);
        }
        std::hint::black_box(x);
        let busy = thread_cpu_seconds() - t0;
        assert!(busy > 0.0, "{busy}");
        let t1 = thread_cpu_seconds();
        std::thread::sleep(std::time::Duration::from_millis(200));
        let asleep = thread_cpu_seconds() - t1;
        assert!(asleep < 0.1, "a sleeping thread used {asleep} s of CPU");
    }

    #[test]
    fn undefined_responses_are_nan_with_a_reason_and_round_trip() {
        let mut out = RigOutput::default();
        out.push("a", "-", 1.0);
        out.push_undefined("phi_e_deg", "deg", "the circle reaches into tension");
        assert!(out.response("phi_e_deg").unwrap().is_nan());
        assert_eq!(out.undefined_reason("phi_e_deg"), Some("the circle reaches into tension"));
        assert_eq!(out.undefined_reason("a"), None);
        let json = serde_json::to_value(&out).unwrap();
        assert!(json["responses"][1]["value"].is_null());
        assert_eq!(json["undefined"]["phi_e_deg"], "the circle reaches into tension");
        // An output without the new fields reads as before.
        let old: RigOutput = serde_json::from_str(r#"{"responses": [], "series": []}"#).unwrap();
        assert!(old.undefined.is_empty() && old.warnings.is_empty() && old.stage_times.is_empty());
        assert!(serde_json::to_value(&old).unwrap().get("warnings").is_none());
    }
}
