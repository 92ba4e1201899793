//! A cheap analytic rig (`type = "synthetic"`) for tests of the calibration toolkit.
//!
//! Its responses are fixed linear-plus-interaction functions of the thesis's Pi groups
//! (mu, gamma* = gamma / (E' d), sigma* = sigma_end / E', psd = sigma_d / d), shaped like the
//! models of thesis Eq. 6.1 to 6.3, with optional seeded Gaussian noise:
//!
//! - `phi_inc_deg  = 18 + 35 mu + 8 mu g`                       (g = gamma* / 1e-5)
//! - `phi_crit_deg = 22 + 38 mu - 3000 sigma* + 0.8 g + 6 mu g`
//! - `cohesion_star = 2e-6 + 1.2 gamma* + 0.02 sigma* + 1e-6 mu + 1.0 mu gamma* + 600 sigma* gamma*`
//! - `cohesion_pa = cohesion_star E'`
//!
//! `stress_cohesion_gain` (default 0) adds `600 k sigma* gamma*` to the cohesion: a
//! stress-dependent cohesion the model without it cannot reproduce with one gamma* (the
//! diagnosis's tests plant it).
//!
//! Test options: `delay_ms` sleeps before answering (kill and restart tests); `fail_if` makes
//! chosen cases fail (`"mu > 0.45"`, `"case_index == 3"`, or a list of such conditions, any of
//! which fails), as an error, a blow-up or a panic (`fail_kind`); `log_file` appends
//! `start <case_index>` and `end <case_index>` lines (counting runs).

use demcal_core::error::{CoreError, Result};
use demcal_core::params::{ParamSpec, Params};
use demcal_core::registry::{Registration, Registry, StaticBuilder};
use demcal_core::rig::{ResponseSpec, Rig, RigContext, RigOutput};
use std::io::Write;

const PARAMS: &[ParamSpec] = &[
    ParamSpec::number_or("sliding_friction", "-", "particle-particle sliding friction mu", 0.0, 10.0, 0.4),
    ParamSpec::number("surface_energy_j_m2", "J/m^2", "surface energy gamma").at_least(0.0).default(0.05),
    ParamSpec::positive_or("effective_modulus_pa", "Pa", "pair modulus E' (Eq. 4.3)", 5.76e6),
    ParamSpec::positive_or("mean_diameter_m", "m", "mean particle diameter d", 2e-3),
    ParamSpec::number_or("psd_relative_std", "-", "relative standard deviation of the size distribution", 0.0, 1.0, 0.1),
    ParamSpec::positive_or("sigma_end_pa", "Pa", "end consolidation stress", 2000.0),
    ParamSpec::number_or("stress_cohesion_gain", "-", "gain k of the stress-dependent cohesion term 600 k sigma* gamma*", 0.0, 100.0, 0.0),
    ParamSpec::number_or("noise_std_deg", "deg", "standard deviation of the noise on the angles", 0.0, 90.0, 0.0),
    ParamSpec::number_or("noise_rel_cohesion", "-", "relative standard deviation of the noise on the cohesion", 0.0, 10.0, 0.0),
    ParamSpec::number_or("seed", "-", "noise seed", 0.0, 1e15, 0.0),
    ParamSpec::number_or("delay_ms", "ms", "sleep before answering", 0.0, 3.6e6, 0.0),
    ParamSpec::number_or("case_index", "-", "case index for log lines and fail_if (set by a campaign)", -1.0, 1e12, -1.0),
];

/// A condition `name op value` of `fail_if`.
#[derive(Clone, Debug, PartialEq)]
struct Condition {
    name: String,
    op: String,
    value: f64,
}

impl Condition {
    fn parse(s: &str) -> Result<Self> {
        let bad = || {
            CoreError::config(format!("synthetic rig: fail_if `{s}` must read `NAME OP NUMBER` with OP one of < <= > >= == != and NAME one of mu, gamma_star, sigma_star, psd, case_index"))
        };
        let ops = ["<=", ">=", "==", "!=", "<", ">"];
        let (pos, op) = ops.iter().filter_map(|op| s.find(op).map(|p| (p, *op))).min_by_key(|(p, op)| (*p, usize::MAX - op.len())).ok_or_else(bad)?;
        let name = s[..pos].trim().to_string();
        let value: f64 = s[pos + op.len()..].trim().parse().map_err(|_| bad())?;
        if !["mu", "gamma_star", "sigma_star", "psd", "case_index"].contains(&name.as_str()) {
            return Err(bad());
        }
        Ok(Condition { name, op: op.to_string(), value })
    }
    fn holds(&self, x: f64) -> bool {
        match self.op.as_str() {
            "<" => x < self.value,
            "<=" => x <= self.value,
            ">" => x > self.value,
            ">=" => x >= self.value,
            "==" => x == self.value,
            _ => x != self.value,
        }
    }
}

/// The synthetic rig, validated.
pub struct SyntheticRig {
    params: Params,
    fail_if: Vec<Condition>,
    fail_kind: String,
    log_file: Option<std::path::PathBuf>,
}

/// The Pi groups of a synthetic rig config.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SyntheticInputs {
    pub mu: f64,
    pub gamma_star: f64,
    pub sigma_star: f64,
    pub psd: f64,
    /// `stress_cohesion_gain`.
    pub stress_cohesion_gain: f64,
}

/// The noise-free responses (phi_inc_deg, phi_crit_deg, cohesion_star).
pub fn synthetic_responses(x: &SyntheticInputs) -> (f64, f64, f64) {
    let g = x.gamma_star / 1e-5;
    let phi_inc = 18.0 + 35.0 * x.mu + 8.0 * x.mu * g;
    let phi_crit = 22.0 + 38.0 * x.mu - 3000.0 * x.sigma_star + 0.8 * g + 6.0 * x.mu * g;
    let c_star = 2e-6
        + 1.2 * x.gamma_star
        + 0.02 * x.sigma_star
        + 1e-6 * x.mu
        + 1.0 * x.mu * x.gamma_star
        + 600.0 * (1.0 + x.stress_cohesion_gain) * x.sigma_star * x.gamma_star;
    (phi_inc, phi_crit, c_star)
}

impl SyntheticRig {
    pub fn from_table(table: &toml::Table) -> Result<Self> {
        let mut t = table.clone();
        let fail_if = match t.remove("fail_if") {
            None => vec![],
            Some(toml::Value::String(s)) => vec![Condition::parse(&s)?],
            Some(toml::Value::Array(a)) => a
                .iter()
                .map(|v| v.as_str().ok_or_else(|| CoreError::config("synthetic rig: fail_if must be a string or a list of strings")).and_then(Condition::parse))
                .collect::<Result<_>>()?,
            Some(_) => return Err(CoreError::config("synthetic rig: fail_if must be a string or a list of strings")),
        };
        let log_file = match t.remove("log_file") {
            None => None,
            Some(toml::Value::String(s)) => Some(s.into()),
            Some(_) => return Err(CoreError::config("synthetic rig: log_file must be a path string")),
        };
        let fail_kind = match t.remove("fail_kind") {
            None => "error".to_string(),
            Some(toml::Value::String(s)) if ["error", "blowup", "panic"].contains(&s.as_str()) => s,
            Some(other) => return Err(CoreError::config(format!("synthetic rig: fail_kind = {other}; expected one of \"error\", \"blowup\", \"panic\""))),
        };
        let params = Params::from_table("rig `synthetic`", PARAMS, &t)?;
        Ok(SyntheticRig { params, fail_if, fail_kind, log_file })
    }

    pub fn inputs(&self) -> SyntheticInputs {
        let p = &self.params;
        let e = p.number("effective_modulus_pa");
        let d = p.number("mean_diameter_m");
        SyntheticInputs {
            mu: p.number("sliding_friction"),
            gamma_star: p.number("surface_energy_j_m2") / (e * d),
            sigma_star: p.number("sigma_end_pa") / e,
            psd: p.number("psd_relative_std"),
            stress_cohesion_gain: p.number("stress_cohesion_gain"),
        }
    }

    fn log(&self, what: &str) -> Result<()> {
        if let Some(path) = &self.log_file {
            let mut f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)
                .map_err(|e| CoreError::io(format!("synthetic rig log {}", path.display()), e))?;
            // One write call per line: appends of short lines do not interleave.
            f.write_all(format!("{what} {}\n", self.params.number("case_index") as i64).as_bytes())
                .map_err(|e| CoreError::io(format!("synthetic rig log {}", path.display()), e))?;
        }
        Ok(())
    }
}

/// SplitMix64: a small seeded generator (the rigs crate depends only on demcal-core).
fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A standard normal draw (Box-Muller).
fn gauss(state: &mut u64) -> f64 {
    let u1 = ((splitmix(state) >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let u2 = ((splitmix(state) >> 11) as f64) / (1u64 << 53) as f64;
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

impl Rig for SyntheticRig {
    fn response_specs(&self) -> Vec<ResponseSpec> {
        let r = |n: &str, u: &str, d: &str| ResponseSpec { name: n.into(), unit: u.into(), description: d.into() };
        vec![
            r("phi_inc_deg", "deg", "incipient yield internal friction angle"),
            r("phi_crit_deg", "deg", "critical state internal friction angle"),
            r("cohesion_pa", "Pa", "bulk cohesion"),
            r("cohesion_star", "-", "dimensionless bulk cohesion c / E'"),
        ]
    }

    fn run(&self, ctx: &RigContext<'_>) -> Result<RigOutput> {
        self.log("start")?;
        ctx.report(0.0, "synthetic");
        let delay = self.params.number("delay_ms");
        if delay > 0.0 {
            std::thread::sleep(std::time::Duration::from_secs_f64(delay / 1000.0));
        }
        let x = self.inputs();
        let case_index = self.params.number("case_index");
        for c in &self.fail_if {
            let v = match c.name.as_str() {
                "mu" => x.mu,
                "gamma_star" => x.gamma_star,
                "sigma_star" => x.sigma_star,
                "psd" => x.psd,
                _ => case_index,
            };
            if c.holds(v) {
                let msg = format!("fail_if `{} {} {}` holds ({} = {v})", c.name, c.op, c.value, c.name);
                self.log("fail")?;
                return match self.fail_kind.as_str() {
                    "panic" => panic!("synthetic rig: {msg}"),
                    "blowup" => {
                        Err(CoreError::BlowUp { step: 42, time: 4.2e-5, particle: 7, reason: format!("non-finite velocity ({msg})"), checkpoint: None })
                    }
                    _ => Err(CoreError::Rig { rig: "synthetic".into(), message: msg }),
                };
            }
        }
        let (mut phi_inc, mut phi_crit, mut c_star) = synthetic_responses(&x);
        let (sd, rel) = (self.params.number("noise_std_deg"), self.params.number("noise_rel_cohesion"));
        if sd > 0.0 || rel > 0.0 {
            // Seeded by the seed and the inputs: the same case gives the same noise.
            let mut state = self.params.number("seed") as u64
                ^ x.mu.to_bits().rotate_left(7)
                ^ x.gamma_star.to_bits().rotate_left(19)
                ^ x.sigma_star.to_bits().rotate_left(31)
                ^ x.psd.to_bits().rotate_left(43);
            phi_inc += sd * gauss(&mut state);
            phi_crit += sd * gauss(&mut state);
            c_star *= 1.0 + rel * gauss(&mut state);
        }
        let mut out = RigOutput::default();
        out.push("phi_inc_deg", "deg", phi_inc);
        out.push("phi_crit_deg", "deg", phi_crit);
        out.push("cohesion_pa", "Pa", c_star * self.params.number("effective_modulus_pa"));
        out.push("cohesion_star", "-", c_star);
        out.details = serde_json::json!({ "mu": x.mu, "gamma_star": x.gamma_star, "sigma_star": x.sigma_star, "psd": x.psd });
        ctx.report(1.0, "synthetic");
        self.log("end")?;
        Ok(out)
    }
}

fn build(table: &toml::Table, _registry: &Registry) -> Result<Box<dyn Rig>> {
    Ok(Box::new(SyntheticRig::from_table(table)?))
}

inventory::submit! {
    Registration {
        name: "synthetic",
        description: "cheap analytic rig: responses are fixed functions of mu, gamma*, sigma*, psd (tests of the calibration toolkit)",
        params: PARAMS,
        builder: StaticBuilder::Rig(build),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(src: &str) -> Result<RigOutput> {
        let reg = Registry::empty();
        let t: toml::Table = src.parse().unwrap();
        SyntheticRig::from_table(&t)?.run(&RigContext::new(&reg))
    }

    #[test]
    fn responses_follow_the_formulas() {
        let out = run("sliding_friction = 0.5\nsurface_energy_j_m2 = 0.0576\neffective_modulus_pa = 5.76e6\nmean_diameter_m = 1e-3").unwrap();
        // gamma* = 1e-5, g = 1: phi_inc = 18 + 17.5 + 4
        assert!((out.response("phi_inc_deg").unwrap() - 39.5).abs() < 1e-12);
        let c = out.response("cohesion_star").unwrap();
        assert!((out.response("cohesion_pa").unwrap() - c * 5.76e6).abs() < 1e-9);
    }

    #[test]
    fn fail_if_and_bad_options_are_reported() {
        let e = run("sliding_friction = 0.5\nfail_if = \"mu > 0.45\"").unwrap_err().to_string();
        assert!(e.contains("fail_if") && e.contains("mu"), "{e}");
        let e = run("sliding_friction = 0.5\nfail_if = \"mu > 0.45\"\nfail_kind = \"blowup\"").unwrap_err();
        assert!(matches!(e, CoreError::BlowUp { .. }));
        assert!(run("sliding_friction = 0.3\nfail_if = [\"mu > 0.45\", \"case_index == 2\"]").is_ok());
        assert!(run("case_index = 2\nfail_if = [\"mu > 0.45\", \"case_index == 2\"]").is_err());
        let e = run("fail_if = \"banana ~ 3\"").unwrap_err().to_string();
        assert!(e.contains("NAME OP NUMBER"), "{e}");
        let e = run("sliding_frictoin = 0.3").unwrap_err().to_string();
        assert!(e.contains("unknown parameter `sliding_frictoin`"), "{e}");
    }

    #[test]
    fn noise_is_seeded() {
        let a = run("noise_std_deg = 1.0\nseed = 3").unwrap();
        let b = run("noise_std_deg = 1.0\nseed = 3").unwrap();
        let c = run("noise_std_deg = 1.0\nseed = 4").unwrap();
        assert_eq!(a.response("phi_inc_deg"), b.response("phi_inc_deg"));
        assert_ne!(a.response("phi_inc_deg"), c.response("phi_inc_deg"));
    }
}
