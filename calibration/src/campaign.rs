//! Campaigns: a directory holding a plan (`plan.toml`: the design in Pi space, the base rig
//! config, the parameter space) and one result file per case (`cases/case-NNNNN.json`),
//! each written atomically (temp file in the same folder, fsync, rename). Running skips every
//! case whose result exists, so a killed campaign restarts where it stopped and every case
//! completes exactly once; cases in flight at the kill left no result and rerun. A failed,
//! blown-up or panicking case gets its own result with status `failed` and the message, and
//! the others go on; `run` with `retry_failed` reruns them.
//!
//! Cases run on `jobs` worker threads, one case at a time each, with `RigContext.threads = 1`.
//! The workers are plain threads, not a rayon pool: a rig that installs work into a pool of
//! its own (the engine does at every step) would otherwise let its waiting worker start
//! another case on the same stack, and the first case's time would include the second's.
//! Each case records its own wall time and CPU time ([`crate::cputime`]).
//!
//! A case stores every response the rig returns; a response the rig reports as undefined (not
//! finite, e.g. an angle of a Mohr circle that does not exist) or does not report is stored as
//! `null` with the reason (the rig's `details.undefined.<name>` string where it gives one),
//! and the case stays `ok`. Analyses require only the responses they use ([`Campaign::dataset`]).
//!
//! The plan's `[calibration]` settings are checked at plan time and are no part of the plan's
//! fingerprint: changing them keeps every computed case.
//!
//! Cluster verbs: plan, run one case by index (idempotent), status, collect (one CSV).

use crate::design::{Design, DesignSpec};
use crate::error::{CalibError, Result};
use crate::factorial::Dataset;
use crate::space::{ParameterSpace, Reference, SpaceEntry};
use demcal_core::registry::Registry;
use demcal_core::rig::RigContext;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub const CONFIG_SCHEMA: &str = "demcal-campaign/1";
pub const PLAN_SCHEMA: &str = "demcal-campaign-plan/1";
pub const RESULT_SCHEMA: &str = "demcal-case-result/1";

/// A campaign config (`schema = "demcal-campaign/1"`), the input of `campaign plan`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CampaignConfig {
    #[serde(default)]
    pub schema: Option<String>,
    #[serde(default)]
    pub name: Option<String>,
    /// `{ file = "design.toml" }` (relative to the config) or an inline design.
    pub design: toml::Table,
    pub rig: toml::Table,
    #[serde(default)]
    pub references: BTreeMap<String, Reference>,
    pub space: Vec<SpaceEntry>,
    /// Responses the campaign collects (results.csv) and analyzes by default; empty: all the
    /// rig declares. Every case stores all the rig returns.
    #[serde(default)]
    pub responses: Vec<String>,
    /// A rig config key that receives the case index (for rigs that log it).
    #[serde(default)]
    pub case_index_key: Option<String>,
    /// The rig config key of the random seed: replicate `r` of a design case runs with the
    /// base config's seed plus `r`, so replicates measure the seed scatter.
    #[serde(default)]
    pub seed_key: Option<String>,
    /// Settings of `demcal calibrate` (see `workflow::CalibrationSettings`), checked at plan
    /// time; no part of the fingerprint.
    #[serde(default)]
    pub calibration: Option<toml::Table>,
}

/// The plan file of a campaign directory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub schema: String,
    pub name: String,
    pub responses: Vec<String>,
    #[serde(default)]
    pub case_index_key: Option<String>,
    #[serde(default)]
    pub seed_key: Option<String>,
    pub rig: toml::Table,
    pub references: BTreeMap<String, Reference>,
    pub space: Vec<SpaceEntry>,
    #[serde(default)]
    pub calibration: Option<toml::Table>,
    pub design: Design,
}

impl Plan {
    pub fn parameter_space(&self) -> ParameterSpace {
        ParameterSpace { entries: self.space.clone(), references: self.references.clone() }
    }

    /// The plan file's text.
    pub fn to_text(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| CalibError::invalid(format!("cannot write the plan: {e}")))
    }

    /// The fingerprint case results carry: of the plan without its `[calibration]` settings,
    /// which change no case.
    pub fn fingerprint(&self) -> Result<String> {
        Ok(fingerprint(&Plan { calibration: None, ..self.clone() }.to_text()?))
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CaseStatus {
    Ok,
    Failed,
}

/// A stored response: `value` is `null` where the rig reported it undefined or not at all.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResponseValue {
    pub value: Option<f64>,
    pub unit: String,
    /// Why `value` is undefined.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// One case's result file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CaseResult {
    pub schema: String,
    pub plan_fingerprint: String,
    pub index: usize,
    pub status: CaseStatus,
    pub factors: BTreeMap<String, f64>,
    /// Rig config paths and the values the case set.
    pub inputs: BTreeMap<String, f64>,
    pub responses: BTreeMap<String, ResponseValue>,
    #[serde(default)]
    pub error: Option<String>,
    /// The case's own wall time (rig build and run) on its worker (s).
    #[serde(alias = "elapsed_s")]
    pub wall_s: f64,
    /// The case's CPU time (s), counted as `cpu_measure` says.
    #[serde(default)]
    pub cpu_s: Option<f64>,
    #[serde(default)]
    pub cpu_measure: Option<crate::cputime::CpuMeasure>,
    /// The fingerprint of the case's own rig config ([`Campaign::case_config_hash`]): a replan
    /// keeps a result whose case config is unchanged.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub config_hash: Option<String>,
}

/// The key of a case result's checksum.
pub const CHECKSUM_KEY: &str = "checksum";

/// The checksum of a case result: the [`fingerprint`] of its compact JSON without the checksum
/// (the same bytes whatever the layout of the file, since a value parses back to the same
/// shortest form), so that a flipped byte in a value or a key is refused, never read.
pub fn result_checksum(value_without_checksum: &serde_json::Value) -> String {
    fingerprint(&value_without_checksum.to_string())
}

/// FNV-1a, 64 bit: a stable fingerprint of the plan text.
pub fn fingerprint(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Writes a result file atomically (the engine's [`demcal_core::io::write_atomic`]).
pub use demcal_core::io::write_atomic;

/// What happened to one case in a run.
#[derive(Clone, Debug, PartialEq)]
pub enum CaseOutcome {
    /// Its result file already existed.
    Skipped,
    Ran(CaseResult),
}

#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Status {
    pub total: usize,
    pub ok: usize,
    pub failed: Vec<(usize, String)>,
    pub pending: Vec<usize>,
}

#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Cases run at once (default: rayon's thread count, the number of cores unless
    /// RAYON_NUM_THREADS says otherwise).
    pub jobs: Option<usize>,
    /// Rerun cases recorded as failed.
    pub retry_failed: bool,
    pub progress: bool,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RunSummary {
    pub ran: usize,
    pub skipped: usize,
    pub failed: usize,
}

/// An open campaign directory.
pub struct Campaign {
    pub dir: PathBuf,
    pub plan: Plan,
    /// The plan's fingerprint ([`Plan::fingerprint`]), written into every new result.
    pub fingerprint: String,
    /// The fingerprint of the whole plan file, which results written before `[calibration]`
    /// was left out of the fingerprint carry; they stay valid.
    legacy_fingerprint: String,
}

/// The result `name` as it is stored: a finite value, or `null` with the reason.
fn stored_response(name: &str, unit: &str, value: Option<f64>, details: &serde_json::Value) -> ResponseValue {
    match value {
        Some(v) if v.is_finite() => ResponseValue { value: Some(v), unit: unit.into(), reason: None },
        _ => {
            let given = details.get("undefined").and_then(|u| u.get(name)).and_then(|r| r.as_str());
            let reason = match (given, value) {
                (Some(r), _) => r.to_string(),
                (None, Some(v)) => format!("the rig reported {v}"),
                (None, None) => "the rig returned no such response".to_string(),
            };
            ResponseValue { value: None, unit: unit.into(), reason: Some(reason) }
        }
    }
}

/// Case numbers as `3, 8, 11` (at most 20, then a count).
pub fn case_list(cases: &[usize]) -> String {
    let mut s: Vec<String> = cases.iter().take(20).map(|i| i.to_string()).collect();
    if cases.len() > 20 {
        s.push(format!("and {} more", cases.len() - 20));
    }
    s.join(", ")
}

fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| CalibError::io(format!("reading {}", path.display()), e))
}

impl Campaign {
    pub fn plan_path(dir: &Path) -> PathBuf {
        dir.join("plan.toml")
    }

    /// Builds a plan from a config file: loads the design, checks the parameter space and that
    /// the rig builds for the base config and for the first case.
    pub fn plan_from_config(config_path: &Path, registry: &Registry) -> Result<Plan> {
        let text = read(config_path)?;
        let cfg: CampaignConfig = toml::from_str(&text).map_err(|e| CalibError::file(config_path, format!("not a valid campaign config: {e}")))?;
        if let Some(s) = &cfg.schema {
            if s != CONFIG_SCHEMA {
                return Err(CalibError::file(config_path, format!("schema `{s}` is not `{CONFIG_SCHEMA}`")));
            }
        }
        let spec = if let Some(f) = cfg.design.get("file") {
            let f = f.as_str().ok_or_else(|| CalibError::file(config_path, "design.file must be a path string"))?;
            let p = config_path.parent().unwrap_or(Path::new(".")).join(f);
            DesignSpec::parse(&read(&p)?, &p.display().to_string())?
        } else {
            cfg.design.clone().try_into::<DesignSpec>().map_err(|e| CalibError::file(config_path, format!("[design]: {e}")))?
        };
        let design = spec.build()?;
        let space = ParameterSpace { entries: cfg.space.clone(), references: cfg.references.clone() };
        space.validate(&design, &cfg.rig)?;
        let rig = registry.build_rig(&cfg.rig)?;
        let specs: Vec<String> = rig.response_specs().into_iter().map(|s| s.name).collect();
        let responses = if cfg.responses.is_empty() { specs.clone() } else { cfg.responses.clone() };
        for r in &responses {
            if !specs.contains(r) {
                return Err(CalibError::unknown(
                    &format!("response of rig `{}`", cfg.rig.get("type").and_then(|t| t.as_str()).unwrap_or("?")),
                    r,
                    specs.clone(),
                ));
            }
        }
        let plan = Plan {
            schema: PLAN_SCHEMA.into(),
            name: cfg.name.clone().unwrap_or_else(|| config_path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()),
            responses,
            case_index_key: cfg.case_index_key.clone(),
            seed_key: cfg.seed_key.clone(),
            rig: cfg.rig.clone(),
            references: cfg.references.clone(),
            space: cfg.space.clone(),
            calibration: cfg.calibration.clone(),
            design,
        };
        if let Some(c) = plan.design.cases.first() {
            let (t, _) = Campaign::case_config(&plan, c.index)?;
            registry.build_rig(&t)?;
        }
        // `[calibration]` now, not after every case has run.
        crate::workflow::CalibrationSettings::check_config(&text, config_path, &plan, &specs)?;
        Ok(plan)
    }

    /// Writes `plan` into `dir`. An existing different plan is an error unless `force`
    /// (which also removes the old results).
    /// A plan that differs only in `[calibration]` replaces the old one and keeps its results.
    pub fn create(dir: &Path, plan: &Plan, force: bool) -> Result<Campaign> {
        let text = plan.to_text()?;
        let path = Self::plan_path(dir);
        let mut keep = None;
        let mut moved: BTreeMap<String, CaseResult> = BTreeMap::new();
        if path.exists() {
            let old = read(&path)?;
            if old != text {
                let same_cases = toml::from_str::<Plan>(&old).ok().and_then(|p| p.fingerprint().ok()) == Some(plan.fingerprint()?);
                if same_cases {
                    keep = Some(Self::open(dir)?);
                } else if !force {
                    return Err(CalibError::file(
                        &path,
                        "holds a different plan; use a new directory, or `--force` to replace it (results whose case config is unchanged are kept, the others deleted)",
                    ));
                } else {
                    moved = Self::results_by_case_config(dir).unwrap_or_default();
                    let _ = std::fs::remove_dir_all(dir.join("cases"));
                }
            }
        }
        std::fs::create_dir_all(dir.join("cases")).map_err(|e| CalibError::io(format!("creating {}", dir.display()), e))?;
        // Results that carry the old file's fingerprint get the one that outlives it.
        if let Some(old) = &keep {
            for i in 0..plan.design.cases.len() {
                if let Some(mut r) = old.load_result(i)? {
                    if r.plan_fingerprint != old.fingerprint {
                        r.plan_fingerprint = old.fingerprint.clone();
                        old.write_result(&r)?;
                    }
                }
            }
        }
        write_atomic(&path, text.as_bytes())?;
        let c = Self::open(dir)?;
        // Results of the replaced plan whose case config is one of the new plan's cases.
        for i in 0..plan.design.cases.len() {
            if let Some(mut r) = moved.remove(&Self::case_config_hash(plan, i)?) {
                r.index = i;
                r.plan_fingerprint = c.fingerprint.clone();
                r.config_hash = Some(Self::case_config_hash(plan, i)?);
                c.write_result(&r)?;
            }
        }
        Ok(c)
    }

    /// The fingerprint of case `index`'s rig config (the table the rig is built from).
    pub fn case_config_hash(plan: &Plan, index: usize) -> Result<String> {
        let (t, _) = Self::case_config(plan, index)?;
        Ok(fingerprint(&toml::to_string(&t).map_err(|e| CalibError::invalid(format!("cannot write a case config: {e}")))?))
    }

    /// The valid results of the campaign in `dir`, by their case config's fingerprint.
    fn results_by_case_config(dir: &Path) -> Result<BTreeMap<String, CaseResult>> {
        let old = Self::open(dir)?;
        let mut m = BTreeMap::new();
        for i in 0..old.plan.design.cases.len() {
            if let Ok(Some(r)) = old.load_result(i) {
                m.insert(Self::case_config_hash(&old.plan, i)?, r);
            }
        }
        Ok(m)
    }

    pub fn open(dir: &Path) -> Result<Campaign> {
        let path = Self::plan_path(dir);
        if !path.exists() {
            return Err(CalibError::file(&path, "no plan here; create one with `demcal campaign plan CONFIG --dir DIR`"));
        }
        let text = read(&path)?;
        let plan: Plan = toml::from_str(&text).map_err(|e| CalibError::file(&path, format!("not a valid plan: {e}")))?;
        if plan.schema != PLAN_SCHEMA {
            return Err(CalibError::file(&path, format!("schema `{}` is not `{PLAN_SCHEMA}`", plan.schema)));
        }
        std::fs::create_dir_all(dir.join("cases")).map_err(|e| CalibError::io(format!("creating {}", dir.display()), e))?;
        let fp = plan.fingerprint()?;
        Ok(Campaign { dir: dir.to_path_buf(), plan, fingerprint: fp, legacy_fingerprint: fingerprint(&text) })
    }

    /// Writes a case result with its checksum ([`result_checksum`]), atomically.
    fn write_result(&self, r: &CaseResult) -> Result<()> {
        let mut value = serde_json::to_value(r).map_err(|e| CalibError::invalid(e.to_string()))?;
        let sum = result_checksum(&value);
        value.as_object_mut().expect("a case result is an object").insert(CHECKSUM_KEY.into(), sum.into());
        let json = serde_json::to_string_pretty(&value).map_err(|e| CalibError::invalid(e.to_string()))?;
        Ok(write_atomic(&self.case_path(r.index), json.as_bytes())?)
    }

    pub fn case_path(&self, index: usize) -> PathBuf {
        self.dir.join("cases").join(format!("case-{index:05}.json"))
    }

    fn check_index(&self, index: usize) -> Result<()> {
        if index >= self.plan.design.cases.len() {
            return Err(CalibError::invalid(format!(
                "case {index} does not exist; the plan has cases 0 to {}",
                self.plan.design.cases.len().saturating_sub(1)
            )));
        }
        Ok(())
    }

    /// The rig config of a case and the inputs it sets.
    pub fn case_config(plan: &Plan, index: usize) -> Result<(toml::Table, BTreeMap<String, f64>)> {
        let case = &plan.design.cases[index];
        let (mut t, set) = plan.parameter_space().apply(&plan.rig, &plan.design.factor_names(), &case.values)?;
        if let Some(k) = &plan.case_index_key {
            crate::space::set_path(&mut t, k, index as f64)?;
        }
        if let Some(k) = &plan.seed_key {
            let base = crate::space::get_path(&plan.rig, k)
                .and_then(|v| v.as_integer())
                .ok_or_else(|| CalibError::invalid(format!("seed_key = \"{k}\": the base [rig] config has no integer `{k}`; set one (e.g. `{k} = 1`)")))?;
            crate::space::set_path_value(&mut t, k, toml::Value::Integer(base + case.replicate as i64))?;
            let mut set: BTreeMap<String, f64> = set.into_iter().collect();
            set.insert(k.clone(), (base + case.replicate as i64) as f64);
            return Ok((t, set));
        }
        Ok((t, set.into_iter().collect()))
    }

    /// The stored result of a case, checked against the plan.
    pub fn load_result(&self, index: usize) -> Result<Option<CaseResult>> {
        let p = self.case_path(index);
        let text = match std::fs::read_to_string(&p) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(CalibError::io(format!("reading {}", p.display()), e)),
        };
        let corrupt = |why: String| CalibError::file(&p, format!("corrupt case result ({why}); delete it to rerun the case"));
        let mut value: serde_json::Value = serde_json::from_str(&text).map_err(|e| corrupt(format!("not valid JSON: {e}")))?;
        let stored = value.as_object_mut().and_then(|o| o.remove(CHECKSUM_KEY));
        match stored.as_ref().and_then(|s| s.as_str()) {
            Some(sum) if sum == result_checksum(&value) => {}
            Some(sum) => return Err(corrupt(format!("its checksum {sum} does not match its content, {}", result_checksum(&value)))),
            None => return Err(corrupt(format!("it has no `{CHECKSUM_KEY}`"))),
        }
        let r: CaseResult = serde_json::from_value(value).map_err(|e| corrupt(format!("not a case result: {e}")))?;
        if (r.plan_fingerprint != self.fingerprint && r.plan_fingerprint != self.legacy_fingerprint) || r.index != index {
            return Err(CalibError::file(
                &p,
                format!(
                    "was written for another plan (fingerprint {} vs {}) or case; delete the stale results or plan into a new directory",
                    r.plan_fingerprint, self.fingerprint
                ),
            ));
        }
        Ok(Some(r))
    }

    /// Runs one case through the rig (never fails: errors and panics are recorded), on the
    /// calling thread, timing it there.
    fn execute(&self, registry: &Registry, index: usize) -> CaseResult {
        let clock = crate::cputime::CaseClock::start();
        let case = &self.plan.design.cases[index];
        let factors: BTreeMap<String, f64> = self.plan.design.factor_names().into_iter().zip(case.values.iter().copied()).collect();
        let mut inputs = BTreeMap::new();
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| -> Result<BTreeMap<String, ResponseValue>> {
            let (t, set) = Campaign::case_config(&self.plan, index)?;
            inputs = set;
            let rig = registry.build_rig(&t)?;
            let ctx = RigContext { registry, output_dir: None, threads: 1, progress: None };
            let out = rig.run(&ctx)?;
            // Everything the rig returns, then what the plan collects and the rig left out.
            let mut resp = BTreeMap::new();
            for r in &out.responses {
                resp.insert(r.name.clone(), stored_response(&r.name, &r.unit, Some(r.value), &out.details));
            }
            for name in &self.plan.responses {
                if !resp.contains_key(name) {
                    let unit = rig.response_specs().into_iter().find(|s| &s.name == name).map(|s| s.unit).unwrap_or_default();
                    resp.insert(name.clone(), stored_response(name, &unit, None, &out.details));
                }
            }
            Ok(resp)
        }));
        let (status, responses, error) = match outcome {
            Ok(Ok(r)) => (CaseStatus::Ok, r, None),
            Ok(Err(e)) => (CaseStatus::Failed, BTreeMap::new(), Some(e.to_string())),
            Err(p) => {
                let msg =
                    p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string())).unwrap_or_else(|| "unknown panic".into());
                (CaseStatus::Failed, BTreeMap::new(), Some(format!("panicked: {msg}")))
            }
        };
        let times = clock.stop();
        CaseResult {
            schema: RESULT_SCHEMA.into(),
            plan_fingerprint: self.fingerprint.clone(),
            index,
            status,
            factors,
            inputs,
            responses,
            error,
            wall_s: times.wall_s,
            cpu_s: times.cpu_s.is_finite().then_some(times.cpu_s),
            cpu_measure: Some(times.cpu_measure),
            config_hash: Self::case_config_hash(&self.plan, index).ok(),
        }
    }

    /// Runs case `index` unless its result exists (idempotent); `force` reruns it.
    pub fn run_case(&self, registry: &Registry, index: usize, force: bool) -> Result<CaseOutcome> {
        self.check_index(index)?;
        if !force && self.load_result(index)?.is_some() {
            return Ok(CaseOutcome::Skipped);
        }
        let r = self.execute(registry, index);
        self.write_result(&r)?;
        Ok(CaseOutcome::Ran(r))
    }

    pub fn status(&self) -> Result<Status> {
        let mut s = Status { total: self.plan.design.cases.len(), ..Default::default() };
        for i in 0..s.total {
            match self.load_result(i)? {
                None => s.pending.push(i),
                Some(r) if r.status == CaseStatus::Ok => s.ok += 1,
                Some(r) => s.failed.push((i, r.error.unwrap_or_default())),
            }
        }
        Ok(s)
    }

    /// Runs every case without a result (and failed ones with `retry_failed`) on `jobs` worker
    /// threads. The base rig config must build first: a registry without a library the rig
    /// needs fails here, before any case is recorded as failed.
    pub fn run(&self, registry: &Registry, opts: &RunOptions) -> Result<RunSummary> {
        self.remove_stale_temps();
        let st = self.status()?;
        let mut todo = st.pending.clone();
        if opts.retry_failed {
            todo.extend(st.failed.iter().map(|(i, _)| *i));
            todo.sort();
        }
        let skipped = st.total - todo.len();
        if !todo.is_empty() {
            registry.build_rig(&self.plan.rig).map_err(|e| {
                CalibError::invalid(format!(
                    "the campaign's rig does not build, so no case ran: {e} (a contact law or rig loaded at run time needs `--plugin LIBRARY`)"
                ))
            })?;
        }
        let pb = if opts.progress { indicatif::ProgressBar::new(todo.len() as u64) } else { indicatif::ProgressBar::hidden() };
        pb.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} cases  {elapsed_precise} (eta {eta})  {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        let jobs = opts.jobs.unwrap_or_else(rayon::current_num_threads).max(1).min(todo.len().max(1));
        let failed = std::sync::atomic::AtomicUsize::new(0);
        let next = std::sync::atomic::AtomicUsize::new(0);
        let errors = std::sync::Mutex::new(Vec::new());
        std::thread::scope(|scope| {
            for w in 0..jobs {
                let (todo, pb, failed, next, errors) = (&todo, &pb, &failed, &next, &errors);
                let worker = std::thread::Builder::new().name(format!("demcal-case-{w}")).spawn_scoped(scope, move || loop {
                    let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(&i) = todo.get(k) else { break };
                    let r = self.execute(registry, i);
                    if r.status == CaseStatus::Failed {
                        failed.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        pb.set_message(format!("case {i} failed"));
                    }
                    if let Err(e) = self.write_result(&r) {
                        errors.lock().unwrap_or_else(|p| p.into_inner()).push(e);
                    }
                    pb.inc(1);
                });
                if let Err(e) = worker {
                    errors.lock().unwrap_or_else(|p| p.into_inner()).push(CalibError::io("starting a case worker thread", e));
                }
            }
        });
        pb.finish_and_clear();
        if let Some(e) = errors.into_inner().unwrap_or_else(|p| p.into_inner()).into_iter().next() {
            return Err(e);
        }
        Ok(RunSummary { ran: todo.len(), skipped, failed: failed.into_inner() })
    }

    /// Removes temp files of processes that are gone (a kill between create and rename).
    fn remove_stale_temps(&self) {
        let own = std::process::id();
        demcal_core::io::remove_temporaries(&self.dir.join("cases"), |pid| pid == own || !Path::new("/proc").join(pid.to_string()).exists());
    }

    /// Every stored result, in case order (pending cases are absent).
    pub fn results(&self) -> Result<Vec<CaseResult>> {
        let mut v = Vec::new();
        for i in 0..self.plan.design.cases.len() {
            if let Some(r) = self.load_result(i)? {
                v.push(r);
            }
        }
        Ok(v)
    }

    /// Writes `results.csv` (one row per completed case) and returns its path and row count.
    pub fn collect(&self) -> Result<(PathBuf, usize)> {
        let results = self.results()?;
        let factors = self.plan.design.factor_names();
        let paths: Vec<String> = self.plan.space.iter().filter(|e| factors.contains(&e.factor)).map(|e| e.path.clone()).collect();
        let mut s = String::from("index,status");
        for f in &factors {
            s += &format!(",{f}");
        }
        for p in &paths {
            s += &format!(",{p}");
        }
        for r in &self.plan.responses {
            s += &format!(",{r}");
        }
        s += ",wall_s,cpu_s,error\n";
        for r in &results {
            s += &format!("{},{}", r.index, if r.status == CaseStatus::Ok { "ok" } else { "failed" });
            for f in &factors {
                s += &format!(",{}", r.factors.get(f).map(|v| format!("{v:e}")).unwrap_or_default());
            }
            for p in &paths {
                s += &format!(",{}", r.inputs.get(p).map(|v| format!("{v:e}")).unwrap_or_default());
            }
            for n in &self.plan.responses {
                s += &format!(",{}", r.responses.get(n).and_then(|v| v.value).map(|v| format!("{v:e}")).unwrap_or_default());
            }
            let cpu = r.cpu_s.map(|c| format!("{c:.6}")).unwrap_or_default();
            s += &format!(",{:.6},{cpu},\"{}\"\n", r.wall_s, r.error.clone().unwrap_or_default().replace('"', "\"\""));
        }
        let path = self.dir.join("results.csv");
        write_atomic(&path, s.as_bytes())?;
        Ok((path, results.len()))
    }

    /// The cases an analysis may use: every case must have a result, and every result must be
    /// `ok` unless `skip_failed` (then failed cases are left out). Errors name the cases and
    /// the command that (re)runs them.
    pub fn usable_results(&self, skip_failed: bool) -> Result<Vec<CaseResult>> {
        let d = self.dir.display();
        let mut pending = Vec::new();
        let mut failed = Vec::new();
        let mut ok = Vec::new();
        for i in 0..self.plan.design.cases.len() {
            match self.load_result(i)? {
                None => pending.push(i),
                Some(r) if r.status == CaseStatus::Ok => ok.push(r),
                Some(r) => failed.push((i, r.error.unwrap_or_default())),
            }
        }
        let total = self.plan.design.cases.len();
        if !pending.is_empty() {
            return Err(CalibError::invalid(format!(
                "campaign {d}: {} of {total} cases have no result yet (cases {}); run them with `demcal campaign run {d}`",
                pending.len(),
                case_list(&pending)
            )));
        }
        if !failed.is_empty() && !skip_failed {
            let why: Vec<String> = failed.iter().take(5).map(|(i, e)| format!("case {i}: {e}")).collect();
            return Err(CalibError::invalid(format!(
                "campaign {d}: {} of {total} cases failed (cases {}; {}{}); rerun them with `demcal campaign run {d} --retry-failed`, or leave them out with `--skip-failed`",
                failed.len(),
                case_list(&failed.iter().map(|(i, _)| *i).collect::<Vec<_>>()),
                why.join("; "),
                if failed.len() > 5 { "; ..." } else { "" }
            )));
        }
        if ok.is_empty() {
            return Err(CalibError::invalid(format!("campaign {d} has no completed cases; rerun them with `demcal campaign run {d} --retry-failed`")));
        }
        Ok(ok)
    }

    /// For each of `responses`, the usable cases where it is undefined, with the reason.
    pub fn undefined(&self, responses: &[String], skip_failed: bool) -> Result<BTreeMap<String, Vec<(usize, String)>>> {
        let mut m: BTreeMap<String, Vec<(usize, String)>> = BTreeMap::new();
        for r in self.usable_results(skip_failed)? {
            for n in responses {
                let why = match r.responses.get(n) {
                    Some(ResponseValue { value: Some(_), .. }) => continue,
                    Some(v) => v.reason.clone().unwrap_or_else(|| "undefined".into()),
                    None => "not stored (the campaign did not collect it)".into(),
                };
                m.entry(n.clone()).or_default().push((r.index, why));
            }
        }
        Ok(m)
    }

    /// The usable cases ([`Campaign::usable_results`]) as a dataset of the factors and
    /// `responses`; a response undefined in any of them is an error naming case and response.
    pub fn dataset(&self, responses: &[String], skip_failed: bool) -> Result<Dataset> {
        let factors = self.plan.design.factor_names();
        let results = self.usable_results(skip_failed)?;
        let undefined = self.undefined(responses, skip_failed)?;
        if !undefined.is_empty() {
            let list: Vec<String> = undefined
                .iter()
                .map(|(n, cases)| {
                    let first: Vec<String> = cases.iter().take(3).map(|(i, why)| format!("case {i}: {why}")).collect();
                    format!(
                        "`{n}` in cases {} ({}{})",
                        case_list(&cases.iter().map(|c| c.0).collect::<Vec<_>>()),
                        first.join("; "),
                        if cases.len() > 3 { "; ..." } else { "" }
                    )
                })
                .collect();
            return Err(CalibError::invalid(format!(
                "campaign {}: a response this needs is undefined: {}; choose responses every case defines",
                self.dir.display(),
                list.join("; ")
            )));
        }
        let mut d = Dataset { factors, rows: vec![], responses: responses.iter().map(|r| (r.clone(), vec![])).collect() };
        for r in results {
            d.rows.push(self.plan.design.cases[r.index].values.clone());
            for n in responses {
                d.responses.get_mut(n).unwrap().push(r.responses[n].value.unwrap());
            }
        }
        Ok(d)
    }

    /// Usable cases whose `response` is 0 (a rig's flag such as `preshear_converged`); cases
    /// that do not store it are not counted.
    pub fn flagged(&self, response: &str, skip_failed: bool) -> Result<Vec<usize>> {
        Ok(self.usable_results(skip_failed)?.iter().filter(|r| r.responses.get(response).and_then(|v| v.value) == Some(0.0)).map(|r| r.index).collect())
    }
}
