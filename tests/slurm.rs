//! A campaign through Slurm for real: a throw-away single-node cluster (tools/slurm-local.sh:
//! munge, slurmctld and slurmd as root) runs the planned campaign as one job array, a task per
//! case (`demcal campaign run-case`, its index from SLURM_ARRAY_TASK_ID), and
//! `campaign collect` gathers exactly one result per case. The array is then submitted again,
//! as after a pre-emption: every task finds its result and skips, nothing runs twice.
//!
//! Skipped, saying so, where Slurm is not installed, the test does not run as root, or the
//! local daemons cannot start (`.ci/run` installs Slurm with `tools/slurm-local.sh install`).

mod common;

use common::{demcal, result_files, synthetic_campaign};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_demcal");

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/slurm-local.sh")
}

fn installed(cmd: &str) -> bool {
    ["/usr/bin", "/usr/sbin", "/bin", "/sbin", "/usr/local/bin"].iter().any(|d| Path::new(d).join(cmd).exists())
}

/// The local cluster, stopped (its own daemons only) when dropped.
struct Cluster {
    dir: PathBuf,
    env: Vec<(String, String)>,
}

impl Cluster {
    fn start(dir: &Path) -> Result<Cluster, String> {
        let base = 20000 + (std::process::id() % 20000) as u16;
        let env = vec![
            ("SLURM_LOCAL_DIR".to_string(), dir.display().to_string()),
            ("SLURM_LOCAL_CTLD_PORT".to_string(), base.to_string()),
            ("SLURM_LOCAL_D_PORT".to_string(), (base + 1).to_string()),
            ("SLURM_CONF".to_string(), dir.join("slurm.conf").display().to_string()),
        ];
        let c = Cluster { dir: dir.to_path_buf(), env };
        for step in ["setup", "start"] {
            let out = c.command("bash").arg(script()).arg(step).output().map_err(|e| e.to_string())?;
            if !out.status.success() {
                return Err(format!("slurm-local.sh {step}: {}", String::from_utf8_lossy(&out.stderr)));
            }
        }
        Ok(c)
    }
    fn command(&self, program: &str) -> Command {
        let mut c = Command::new(program);
        c.envs(self.env.iter().map(|(k, v)| (k.as_str(), v.as_str())));
        c.env("PATH", format!("{}:/usr/sbin:/sbin", std::env::var("PATH").unwrap_or_default()));
        c
    }
    /// Submits `demcal campaign run-case DIR` as an array of `n` tasks and waits for it.
    fn run_array(&self, campaign: &Path, n: usize) -> String {
        let logs = self.dir.join("jobs");
        let out = self
            .command("sbatch")
            .args(["--parsable", &format!("--array=0-{}", n - 1), "--job-name=demcal-case", "--cpus-per-task=1"])
            .arg(format!("--output={}/slurm-%A_%a.out", logs.display()))
            .arg("--wrap")
            .arg(format!("{BIN} campaign run-case {}", campaign.display()))
            .output()
            .unwrap();
        assert!(out.status.success(), "sbatch: {}", String::from_utf8_lossy(&out.stderr));
        let job = String::from_utf8_lossy(&out.stdout).trim().to_string();
        let t0 = Instant::now();
        loop {
            let q = self.command("squeue").args(["-h", "-j", &job]).output().unwrap();
            if String::from_utf8_lossy(&q.stdout).trim().is_empty() {
                break;
            }
            assert!(t0.elapsed() < Duration::from_secs(180), "array job {job} did not finish in 180 s");
            std::thread::sleep(Duration::from_millis(300));
        }
        job
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = self.command("bash").arg(script()).arg("stop").output();
    }
}

#[test]
fn a_campaign_runs_as_a_slurm_job_array_and_collects_one_result_per_case() {
    let root = unsafe { libc_geteuid() } == 0;
    let missing: Vec<&str> = ["sbatch", "squeue", "slurmctld", "slurmd", "munged"].into_iter().filter(|c| !installed(c)).collect();
    if !root || !missing.is_empty() {
        eprintln!(
            "SKIPPED: the Slurm test needs root and Slurm ({}); install it with `sudo tools/slurm-local.sh install`",
            if root { format!("missing: {}", missing.join(", ")) } else { "not root".to_string() }
        );
        return;
    }
    let dir = std::env::temp_dir().join(format!("demcal-slurm-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = synthetic_campaign(&dir, "noise_std_deg = 0.3\nseed = 1");
    let camp = dir.join("camp");
    let (ok, _, err) = demcal(&["campaign", "plan", cfg.to_str().unwrap(), "--dir", camp.to_str().unwrap()]);
    assert!(ok, "{err}");
    let n = 36;
    // A machine whose Slurm is installed but cannot run daemons here (no munge key rights, ports
    // taken) is no machine to test on: said, not failed.
    let cluster = match Cluster::start(&dir.join("cluster")) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("SKIPPED: Slurm is installed but the local cluster did not start: {e}");
            let _ = std::fs::remove_dir_all(&dir);
            return;
        }
    };
    let job = cluster.run_array(&camp, n);
    assert_eq!(result_files(&camp.join("cases")), (0..n).collect(), "one result per case after array job {job}");
    let logs: Vec<String> = std::fs::read_dir(dir.join("cluster/jobs"))
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&format!("slurm-{job}_")))
        .map(|e| std::fs::read_to_string(e.path()).unwrap())
        .collect();
    assert_eq!(logs.len(), n, "one log per array task");
    assert_eq!(logs.iter().filter(|l| l.contains(": ok in ")).count(), n, "every task ran its case: {logs:?}");
    // Resubmitted (a pre-empted array): every task skips its finished case.
    let again = cluster.run_array(&camp, n);
    let skipped = std::fs::read_dir(dir.join("cluster/jobs"))
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&format!("slurm-{again}_")))
        .filter(|e| std::fs::read_to_string(e.path()).unwrap().contains("already done"))
        .count();
    assert_eq!(skipped, n, "the resubmitted array reran a case");
    let (ok, out, err) = demcal(&["campaign", "collect", camp.to_str().unwrap()]);
    assert!(ok && out.contains(&format!("({n} of {n} cases)")), "{out}{err}");
    let csv = std::fs::read_to_string(camp.join("results.csv")).unwrap();
    assert_eq!(csv.lines().count(), n + 1, "exactly one row per case");
    let (ok, out, _) = demcal(&["campaign", "status", camp.to_str().unwrap()]);
    assert!(ok && out.contains(&format!("{n} ok, 0 failed, 0 pending")), "{out}");
    drop(cluster);
    let _ = std::fs::remove_dir_all(&dir);
}

extern "C" {
    #[link_name = "geteuid"]
    fn libc_geteuid() -> u32;
}
