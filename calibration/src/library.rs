//! The response library: DEM campaigns stored as data, one folder per model family
//! (`library/<family>/`). A family folder is a campaign directory (its `campaign.toml` and
//! design, the `plan.toml` planned from them, one result file per case in `cases/`) plus a
//! `manifest.json` of provenance: the demcal version and commit that wrote it, the config hash
//! (the plan's fingerprint, which every case result carries), the fidelity profile, the seeds,
//! and each case's CPU and wall seconds.
//!
//! Adding a family is adding a folder with a campaign config:
//! `demcal campaign plan library/<family>/campaign.toml --dir library/<family>`, then
//! `demcal campaign run library/<family>` (a case whose result exists with the same config
//! hash is not rerun).

use crate::campaign::{Campaign, CaseStatus};
use crate::error::{CalibError, Result};
use crate::factorial::Dataset;
use demcal_core::registry::Registry;
use demcal_core::rig::{RigContext, RigOutput};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub const MANIFEST_SCHEMA: &str = "demcal-library-manifest/1";
/// A family's campaign config inside its folder.
pub const FAMILY_CONFIG: &str = "campaign.toml";
pub const MANIFEST: &str = "manifest.json";

/// Who wrote a manifest: the demcal binary's version and git commit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    pub demcal_version: String,
    pub commit: String,
}

/// One case's entry in a manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CaseTime {
    pub index: usize,
    pub replicate: usize,
    pub seed: Option<i64>,
    pub ok: bool,
    pub cpu_s: Option<f64>,
    pub wall_s: f64,
}

/// `manifest.json` of a library family.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub schema: String,
    pub family: String,
    #[serde(flatten)]
    pub provenance: Provenance,
    /// The plan's fingerprint: the hash of the rig config, the parameter space and the design.
    pub config_hash: String,
    pub rig: String,
    /// The rig's fidelity profile (`quick`, `standard`, `thesis`), where it has one.
    pub fidelity: Option<String>,
    pub seeds: Vec<i64>,
    pub factors: Vec<String>,
    pub responses: Vec<String>,
    pub cases: usize,
    pub ok: usize,
    pub failed: usize,
    pub pending: usize,
    pub cpu_s_total: f64,
    pub cpu_s_median: Option<f64>,
    /// Sum of the cases' own wall times (s); the campaign's elapsed time is shorter when cases
    /// ran in parallel.
    pub wall_s_sum: f64,
    pub case_times: Vec<CaseTime>,
}

/// The seed a case runs with: the base config's seed plus its replicate (`seed_key`).
pub fn case_seed(campaign: &Campaign, index: usize) -> Option<i64> {
    let k = campaign.plan.seed_key.as_ref()?;
    let base = crate::space::get_path(&campaign.plan.rig, k)?.as_integer()?;
    Some(base + campaign.plan.design.cases[index].replicate as i64)
}

impl Manifest {
    /// The manifest of a campaign's current results.
    pub fn of(campaign: &Campaign, provenance: Provenance) -> Result<Manifest> {
        let plan = &campaign.plan;
        let mut case_times = Vec::new();
        let (mut ok, mut failed, mut pending) = (0, 0, 0);
        for i in 0..plan.design.cases.len() {
            match campaign.load_result(i)? {
                None => pending += 1,
                Some(r) => {
                    let good = r.status == CaseStatus::Ok;
                    if good {
                        ok += 1
                    } else {
                        failed += 1
                    }
                    case_times.push(CaseTime {
                        index: i,
                        replicate: plan.design.cases[i].replicate,
                        seed: case_seed(campaign, i),
                        ok: good,
                        cpu_s: r.cpu_s,
                        wall_s: r.wall_s,
                    });
                }
            }
        }
        let mut cpu: Vec<f64> = case_times.iter().filter_map(|c| c.cpu_s).collect();
        cpu.sort_by(f64::total_cmp);
        let mut seeds: Vec<i64> = (0..plan.design.cases.len()).filter_map(|i| case_seed(campaign, i)).collect();
        seeds.sort();
        seeds.dedup();
        if seeds.is_empty() {
            seeds.extend(plan.rig.get("seed").and_then(|s| s.as_integer()));
        }
        Ok(Manifest {
            schema: MANIFEST_SCHEMA.into(),
            family: plan.name.clone(),
            provenance,
            config_hash: campaign.fingerprint.clone(),
            rig: plan.rig.get("type").and_then(|t| t.as_str()).unwrap_or("?").to_string(),
            fidelity: plan.rig.get("profile").and_then(|t| t.as_str()).map(str::to_string),
            seeds,
            factors: plan.design.factor_names(),
            responses: plan.responses.clone(),
            cases: plan.design.cases.len(),
            ok,
            failed,
            pending,
            cpu_s_total: cpu.iter().sum(),
            cpu_s_median: (!cpu.is_empty()).then(|| crate::stats::quantile_sorted(&cpu, 0.5)),
            wall_s_sum: case_times.iter().map(|c| c.wall_s).sum(),
            case_times,
        })
    }

    /// Writes `DIR/manifest.json` atomically.
    pub fn write(&self, dir: &Path) -> Result<PathBuf> {
        let p = dir.join(MANIFEST);
        let json = serde_json::to_string_pretty(self).map_err(|e| CalibError::invalid(e.to_string()))?;
        crate::campaign::write_atomic(&p, json.as_bytes())?;
        Ok(p)
    }

    pub fn load(dir: &Path) -> Result<Manifest> {
        let p = dir.join(MANIFEST);
        let text = std::fs::read_to_string(&p).map_err(|e| CalibError::io(format!("reading {}", p.display()), e))?;
        let m: Manifest = serde_json::from_str(&text).map_err(|e| CalibError::file(&p, format!("not a library manifest: {e}")))?;
        if m.schema != MANIFEST_SCHEMA {
            return Err(CalibError::file(&p, format!("schema `{}` is not `{MANIFEST_SCHEMA}`", m.schema)));
        }
        Ok(m)
    }
}

/// The commands that (re)build a family.
pub fn build_commands(root: &Path, family: &str) -> String {
    let d = root.join(family);
    format!("`demcal campaign plan {} --dir {}` then `demcal campaign run {}`", d.join(FAMILY_CONFIG).display(), d.display(), d.display())
}

/// The family folders of a library root (those holding a plan), sorted.
pub fn families(root: &Path) -> Result<Vec<String>> {
    let rd = std::fs::read_dir(root).map_err(|e| CalibError::io(format!("reading the library {}", root.display()), e))?;
    let mut v: Vec<String> =
        rd.filter_map(|e| e.ok()).filter(|e| Campaign::plan_path(&e.path()).exists()).map(|e| e.file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    Ok(v)
}

/// Opens family `family` of the library at `root`, complete: its plan is the one its
/// `campaign.toml` gives today (same config hash), and every case has an `ok` result. Each
/// failure names what is missing and the command that makes it.
pub fn open_family(root: &Path, family: &str, registry: &Registry) -> Result<Campaign> {
    let dir = root.join(family);
    if !Campaign::plan_path(&dir).exists() {
        let known = families(root).unwrap_or_default();
        return Err(CalibError::invalid(format!(
            "the library {} has no family `{family}` (families there: {}); build it with {}",
            root.display(),
            if known.is_empty() { "none".to_string() } else { known.join(", ") },
            build_commands(root, family)
        )));
    }
    let campaign = Campaign::open(&dir)?;
    let config = dir.join(FAMILY_CONFIG);
    if config.exists() {
        let planned = Campaign::plan_from_config(&config, registry)?;
        let hash = planned.fingerprint()?;
        if hash != campaign.fingerprint {
            return Err(CalibError::invalid(format!(
                "family `{family}` was built with another config (config hash {} in {}, {hash} from {}); rebuild it with {}",
                campaign.fingerprint,
                Campaign::plan_path(&dir).display(),
                config.display(),
                build_commands(root, family)
            )));
        }
    }
    let st = campaign.status()?;
    if !st.pending.is_empty() || !st.failed.is_empty() {
        return Err(CalibError::invalid(format!(
            "family `{family}` is incomplete: {} of {} cases pending, {} failed; finish it with `demcal campaign run {}{}`",
            st.pending.len(),
            st.total,
            st.failed.len(),
            dir.display(),
            if st.failed.is_empty() { "" } else { " --retry-failed" }
        )));
    }
    if let Ok(m) = Manifest::load(&dir) {
        if m.config_hash != campaign.fingerprint {
            return Err(CalibError::invalid(format!(
                "{}: the manifest's config hash {} is not the plan's {}; rewrite it with `demcal campaign collect {}`",
                dir.join(MANIFEST).display(),
                m.config_hash,
                campaign.fingerprint,
                dir.display()
            )));
        }
    }
    Ok(campaign)
}

/// A rig run kept in a folder (see [`run_kept`]).
pub struct KeptRun {
    pub output: RigOutput,
    /// CPU seconds of the run (every thread it started); `None` for a result kept without them.
    pub cpu_s: Option<f64>,
    /// Run now, not read back.
    pub fresh: bool,
}

/// Runs `cfg` on one thread with its files in `dir`, and keeps `config.toml` (the config run) and
/// `results.json` (the output without its time series, and the CPU seconds), each written
/// atomically. A folder that holds the result of the same config is read instead of run again,
/// so a stopped diagnosis or report resumes where it stopped. A folder that holds another
/// config's run is emptied first, so none of its files (a longer search's side views) outlive it.
pub fn run_kept(registry: &Registry, cfg: &toml::Table, dir: &Path) -> Result<KeptRun> {
    let text = toml::to_string(cfg).map_err(|e| CalibError::invalid(format!("the rig config cannot be written as TOML: {e}")))?;
    match std::fs::read_to_string(dir.join("config.toml")) {
        Ok(old) if old == text => {
            if let Some(k) = read_kept(&dir.join("results.json")) {
                return Ok(k);
            }
        }
        Ok(_) => std::fs::remove_dir_all(dir).map_err(|e| CalibError::io(format!("emptying {} of another config's run", dir.display()), e))?,
        Err(_) => {}
    }
    std::fs::create_dir_all(dir).map_err(|e| CalibError::io(format!("creating {}", dir.display()), e))?;
    let clock = crate::cputime::CaseClock::start();
    let rig = registry.build_rig(cfg)?;
    let output = rig.run(&RigContext { registry, output_dir: Some(dir.to_path_buf()), threads: 1, progress: None })?;
    let cpu_s = clock.stop().cpu_s;
    let kept = serde_json::json!({ "cpu_s": cpu_s, "output": RigOutput { series: Vec::new(), ..output.clone() } });
    let json = serde_json::to_string_pretty(&kept).map_err(|e| CalibError::invalid(e.to_string()))?;
    crate::campaign::write_atomic(&dir.join("results.json"), json.as_bytes())?;
    crate::campaign::write_atomic(&dir.join("config.toml"), text.as_bytes())?;
    Ok(KeptRun { output, cpu_s: Some(cpu_s), fresh: true })
}

/// A kept result: `{cpu_s, output}`, or a bare rig output (kept without its CPU time).
fn read_kept(path: &Path) -> Option<KeptRun> {
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()?;
    match v.get("output") {
        Some(o) => Some(KeptRun { output: serde_json::from_value(o.clone()).ok()?, cpu_s: v.get("cpu_s").and_then(|c| c.as_f64()), fresh: false }),
        None => Some(KeptRun { output: serde_json::from_value(v).ok()?, cpu_s: None, fresh: false }),
    }
}

/// The rig config of `campaign` at the named factor values, the others at the centre of their
/// design levels.
pub fn config_at(campaign: &Campaign, values: &BTreeMap<String, f64>, responses: &[String]) -> Result<toml::Table> {
    let names = campaign.plan.design.factor_names();
    let data = campaign.dataset(responses, false)?;
    let v = factor_values(&names, &data, values);
    Ok(campaign.plan.parameter_space().apply(&campaign.plan.rig, &names, &v)?.0)
}

/// The value of each design factor in `names` (the dataset's factor order): from `values` where
/// named, else the centre of its design levels.
pub fn factor_values(names: &[String], data: &Dataset, values: &BTreeMap<String, f64>) -> Vec<f64> {
    names
        .iter()
        .enumerate()
        .map(|(k, n)| {
            values.get(n).copied().unwrap_or_else(|| {
                let l = data.levels(k);
                0.5 * (l[0] + l[l.len() - 1])
            })
        })
        .collect()
}

/// The seed scatter of a response: the pooled standard deviation of runs that share every
/// factor value (replicates differing only in their seed), with its degrees of freedom;
/// `None` where no design point was replicated.
pub fn seed_scatter(data: &Dataset, response: &str) -> Result<Option<(f64, usize)>> {
    let y = data.response(response)?;
    let (mut ss, mut dof) = (0.0, 0usize);
    for g in crate::response::replicate_groups(&data.rows).values().filter(|g| g.len() > 1) {
        let m = g.iter().map(|&i| y[i]).sum::<f64>() / g.len() as f64;
        ss += g.iter().map(|&i| (y[i] - m).powi(2)).sum::<f64>();
        dof += g.len() - 1;
    }
    Ok((dof > 0).then(|| ((ss / dof as f64).sqrt(), dof)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A kept result reads back in both forms, `{cpu_s, output}` and a bare rig output, with an
    /// undefined response as NaN; a malformed one is not a result (the run is done again).
    #[test]
    fn kept_results_read_back_in_either_form() {
        let dir = std::env::temp_dir().join(format!("demcal-kept-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("results.json");
        let mut o = RigOutput::default();
        o.push("flowability_index_mm", "mm", f64::NAN);
        o.push("index_runs", "-", 7.0);
        std::fs::write(&p, serde_json::json!({ "cpu_s": 12.5, "output": o }).to_string()).unwrap();
        let k = read_kept(&p).unwrap();
        assert_eq!((k.cpu_s, k.fresh, k.output.response("index_runs")), (Some(12.5), false, Some(7.0)));
        assert!(k.output.response("flowability_index_mm").unwrap().is_nan());
        std::fs::write(&p, serde_json::to_string(&o).unwrap()).unwrap();
        let k = read_kept(&p).unwrap();
        assert_eq!((k.cpu_s, k.output.response("index_runs")), (None, Some(7.0)));
        std::fs::write(&p, "{\"output\": 3}").unwrap();
        assert!(read_kept(&p).is_none());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn seed_scatter_pools_the_replicates_only() {
        // Two design points, each run twice: deviations +-1 and +-2 from their means give a
        // pooled variance (2 * 1 + 2 * 4) / 2 = 5; the single run at a third point adds nothing.
        let data = Dataset {
            factors: vec!["mu".into()],
            rows: vec![vec![0.1], vec![0.1], vec![0.3], vec![0.3], vec![0.5]],
            responses: [("phi".to_string(), vec![9.0, 11.0, 18.0, 22.0, 40.0])].into(),
        };
        let (s, dof) = seed_scatter(&data, "phi").unwrap().unwrap();
        assert_eq!(dof, 2);
        assert!((s - 5f64.sqrt()).abs() < 1e-12, "{s}");
        let single = Dataset { rows: vec![vec![0.1], vec![0.3]], responses: [("phi".to_string(), vec![1.0, 2.0])].into(), ..data };
        assert_eq!(seed_scatter(&single, "phi").unwrap(), None);
    }
}
