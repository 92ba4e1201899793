//! Campaigns: a directory holding a plan (`plan.toml`: the design in Pi space, the base rig
//! config, the parameter space) and one result file per case (`cases/case-NNNNN.json`),
//! each written atomically (temp file in the same folder, fsync, rename). Running skips every
//! case whose result exists, so a killed campaign restarts where it stopped and every case
//! completes exactly once; cases in flight at the kill left no result and rerun. A failed,
//! blown-up or panicking case gets its own result with status `failed` and the message, and
//! the others go on. Cases run in parallel (rayon) with `RigContext.threads = 1`.
//!
//! Cluster verbs: plan, run one case by index (idempotent), status, collect (one CSV).

use crate::design::{Design, DesignSpec};
use crate::error::{CalibError, Result};
use crate::factorial::Dataset;
use crate::space::{ParameterSpace, Reference, SpaceEntry};
use demcal_core::registry::Registry;
use demcal_core::rig::RigContext;
use rayon::prelude::*;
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
    /// Responses to collect; empty: all the rig declares.
    #[serde(default)]
    pub responses: Vec<String>,
    /// A rig config key that receives the case index (for rigs that log it).
    #[serde(default)]
    pub case_index_key: Option<String>,
    /// Settings of `demcal calibrate` (see `workflow::CalibrationSettings`).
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
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CaseStatus {
    Ok,
    Failed,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResponseValue {
    pub value: f64,
    pub unit: String,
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
    pub elapsed_s: f64,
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
    /// Cases run at once (default: rayon's, the number of cores).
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
    pub fingerprint: String,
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
        Ok(plan)
    }

    /// Writes `plan` into `dir`. An existing different plan is an error unless `force`
    /// (which also removes the old results).
    pub fn create(dir: &Path, plan: &Plan, force: bool) -> Result<Campaign> {
        let text = toml::to_string(plan).map_err(|e| CalibError::invalid(format!("cannot write the plan: {e}")))?;
        let path = Self::plan_path(dir);
        if path.exists() {
            let old = read(&path)?;
            if old != text {
                if !force {
                    return Err(CalibError::file(&path, "holds a different plan; use a new directory, or `--force` to replace it and delete its results"));
                }
                let _ = std::fs::remove_dir_all(dir.join("cases"));
            }
        }
        std::fs::create_dir_all(dir.join("cases")).map_err(|e| CalibError::io(format!("creating {}", dir.display()), e))?;
        write_atomic(&path, text.as_bytes())?;
        Self::open(dir)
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
        Ok(Campaign { dir: dir.to_path_buf(), plan, fingerprint: fingerprint(&text) })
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
        let r: CaseResult =
            serde_json::from_str(&text).map_err(|e| CalibError::file(&p, format!("not a valid case result ({e}); delete it to rerun the case")))?;
        if r.plan_fingerprint != self.fingerprint || r.index != index {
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

    /// Runs one case through the rig (never fails: errors and panics are recorded).
    fn execute(&self, registry: &Registry, index: usize) -> CaseResult {
        let start = std::time::Instant::now();
        let case = &self.plan.design.cases[index];
        let factors: BTreeMap<String, f64> = self.plan.design.factor_names().into_iter().zip(case.values.iter().copied()).collect();
        let mut inputs = BTreeMap::new();
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| -> Result<BTreeMap<String, ResponseValue>> {
            let (t, set) = Campaign::case_config(&self.plan, index)?;
            inputs = set;
            let rig = registry.build_rig(&t)?;
            let ctx = RigContext { registry, output_dir: None, threads: 1, progress: None };
            let out = rig.run(&ctx)?;
            let mut resp = BTreeMap::new();
            for name in &self.plan.responses {
                let r = out.responses.iter().find(|r| &r.name == name).ok_or_else(|| CalibError::invalid(format!("the rig returned no response `{name}`")))?;
                if !r.value.is_finite() {
                    return Err(CalibError::invalid(format!("response `{name}` is not finite ({}); the run blew up", r.value)));
                }
                resp.insert(name.clone(), ResponseValue { value: r.value, unit: r.unit.clone() });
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
        CaseResult {
            schema: RESULT_SCHEMA.into(),
            plan_fingerprint: self.fingerprint.clone(),
            index,
            status,
            factors,
            inputs,
            responses,
            error,
            elapsed_s: start.elapsed().as_secs_f64(),
        }
    }

    /// Runs case `index` unless its result exists (idempotent); `force` reruns it.
    pub fn run_case(&self, registry: &Registry, index: usize, force: bool) -> Result<CaseOutcome> {
        self.check_index(index)?;
        if !force && self.load_result(index)?.is_some() {
            return Ok(CaseOutcome::Skipped);
        }
        let r = self.execute(registry, index);
        let json = serde_json::to_string_pretty(&r).map_err(|e| CalibError::invalid(e.to_string()))?;
        write_atomic(&self.case_path(index), json.as_bytes())?;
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

    /// Runs every case without a result (and failed ones with `retry_failed`), in parallel.
    pub fn run(&self, registry: &Registry, opts: &RunOptions) -> Result<RunSummary> {
        self.remove_stale_temps();
        let st = self.status()?;
        let mut todo = st.pending.clone();
        if opts.retry_failed {
            todo.extend(st.failed.iter().map(|(i, _)| *i));
            todo.sort();
        }
        let skipped = st.total - todo.len();
        let pb = if opts.progress { indicatif::ProgressBar::new(todo.len() as u64) } else { indicatif::ProgressBar::hidden() };
        pb.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} cases  {elapsed_precise} (eta {eta})  {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        let mut builder = rayon::ThreadPoolBuilder::new();
        if let Some(j) = opts.jobs {
            builder = builder.num_threads(j.max(1));
        }
        let pool = builder.build().map_err(|e| CalibError::invalid(format!("cannot start the worker pool: {e}")))?;
        let failed = std::sync::atomic::AtomicUsize::new(0);
        let results: Vec<Result<()>> = pool.install(|| {
            todo.par_iter()
                .map(|&i| {
                    let r = self.execute(registry, i);
                    if r.status == CaseStatus::Failed {
                        failed.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        pb.set_message(format!("case {i} failed"));
                    }
                    let json = serde_json::to_string_pretty(&r).map_err(|e| CalibError::invalid(e.to_string()))?;
                    write_atomic(&self.case_path(i), json.as_bytes())?;
                    pb.inc(1);
                    Ok(())
                })
                .collect()
        });
        pb.finish_and_clear();
        results.into_iter().collect::<Result<Vec<()>>>()?;
        Ok(RunSummary { ran: todo.len(), skipped, failed: failed.into_inner() })
    }

    /// Removes temp files of processes that are gone (a kill between create and rename).
    fn remove_stale_temps(&self) {
        let Ok(rd) = std::fs::read_dir(self.dir.join("cases")) else {
            return;
        };
        for e in rd.flatten() {
            let n = e.file_name().to_string_lossy().into_owned();
            if let Some(rest) = n.strip_prefix('.').and_then(|r| r.split_once(".tmp-")).map(|(_, r)| r.to_string()) {
                let pid = rest.split('-').next().unwrap_or("");
                if !Path::new("/proc").join(pid).exists() || pid == std::process::id().to_string() {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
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
        s += ",elapsed_s,error\n";
        for r in &results {
            s += &format!("{},{}", r.index, if r.status == CaseStatus::Ok { "ok" } else { "failed" });
            for f in &factors {
                s += &format!(",{}", r.factors.get(f).map(|v| format!("{v:e}")).unwrap_or_default());
            }
            for p in &paths {
                s += &format!(",{}", r.inputs.get(p).map(|v| format!("{v:e}")).unwrap_or_default());
            }
            for n in &self.plan.responses {
                s += &format!(",{}", r.responses.get(n).map(|v| format!("{:e}", v.value)).unwrap_or_default());
            }
            s += &format!(",{:.6},\"{}\"\n", r.elapsed_s, r.error.clone().unwrap_or_default().replace('"', "\"\""));
        }
        let path = self.dir.join("results.csv");
        write_atomic(&path, s.as_bytes())?;
        Ok((path, results.len()))
    }

    /// The completed (ok) cases as a dataset of factors and responses.
    pub fn dataset(&self) -> Result<Dataset> {
        let factors = self.plan.design.factor_names();
        let mut d = Dataset { factors: factors.clone(), rows: vec![], responses: self.plan.responses.iter().map(|r| (r.clone(), vec![])).collect() };
        for r in self.results()?.into_iter().filter(|r| r.status == CaseStatus::Ok) {
            d.rows.push(self.plan.design.cases[r.index].values.clone());
            for n in &self.plan.responses {
                d.responses.get_mut(n).unwrap().push(r.responses[n].value);
            }
        }
        if d.rows.is_empty() {
            return Err(CalibError::invalid(format!(
                "campaign {} has no completed cases; run it with `demcal campaign run {}`",
                self.dir.display(),
                self.dir.display()
            )));
        }
        Ok(d)
    }
}
