//! The Flodex rig (`type = "flodex"`): flow through an orifice (Hanson's Flodex, USP <1174>;
//! thesis sections 4.3 and 6.5, Fig. 4.5 and 4.6).
//!
//! Geometry: a cylinder (inner surface) standing on a plate with a circular orifice, closed by a
//! stopper (a square plate a small gap below the orifice) that is disabled to open it; a particle
//! factory (a cylindrical insertion region) of configurable diameter and height above the
//! cylinder's top (factories 1 to 3 of Fig. 6.17). Defaults and profiles: [`config`].
//!
//! Protocol of one run ([`procedure::run_trial`]): fill from the factory (random positions, zero
//! velocity) to about two thirds of the height; settle (`settle_time_s`, 1 s in the thesis's DEM);
//! measure the bottom stress; disable the stopper; discharge until the flow stops (less than one
//! particle mass in `stall_time_s`, nothing still falling) or `flow_time_limit_s`. Particles that
//! fall `remove_below_d` below the plate are removed (their mass stays in the discharged mass),
//! or, with `protocol.recycle`, put back at rest on top of the bed so the head stays constant.
//! A skirt (the cylinder's surface continued below the plate) keeps particles that stick to the
//! plate's underside inside the cylinder's radius. A PASS is a clear hole: the vertical
//! projection of the spheres left above the plate covers less than `coverage_threshold` (10%) of
//! the orifice disk inset by `coverage_inset_d` (d/2).
//!
//! Modes: `single` (one run), `index` (Hanson's search, [`hanson`]; each run a new fill with seed
//! `seed + run`), `curve` (N trials per disk in parallel, each simulation single-threaded, and a
//! logistic fit with d50 and its interval, [`curve`]).
//!
//! Bottom stress (section 6.5): the plate's and stopper's vertical force over pi R^2 beside
//! rho_bulk g h and Janssen's estimate with K and the wall friction measured in the simulation
//! ([`procedure::BottomStress`]); [`interpolate_at_stress`] evaluates a stress-dependent
//! calibrated parameter there. Scaling: `bond_number_flodex` = rho g d^2 / gamma, and
//! [`density_for_bond_scaling`] gives the thesis's density scaling.
//!
//! Beverloo's law (orifice discharge of cohesionless spheres) is the example
//! `cargo run --release --example beverloo` ([`beverloo`] fits C and k); its figures are in
//! docs/validation.md.
//!
//! The skirt matters for cohesive, freely rotating spheres: without it a sphere stuck to the
//! plate's underside can roll out past the cylinder's radius, around the plate's rim and up
//! outside the cylinder, whose inner surface then sees an overlap of about 4 r and expels it.

pub mod beverloo;
pub mod config;
pub mod curve;
pub mod hanson;
pub mod procedure;

use config::{rig_err, FlodexConfig, Mode};
use curve::DiskTrials;
use demcal_core::error::Result;
use demcal_core::registry::{Registration, Registry, StaticBuilder};
use demcal_core::rig::{ResponseSpec, Rig, RigContext, RigOutput, StageTime, TimeSeries};
use procedure::{RunOptions, Trial};
use rayon::prelude::*;
use serde::Serialize;

pub struct FlodexRig {
    pub cfg: FlodexConfig,
}

impl FlodexRig {
    pub fn new(cfg: FlodexConfig) -> Self {
        FlodexRig { cfg }
    }
}

const RESPONSES: &[(&str, &str, &str)] = &[
    ("pass", "-", "single: 1 if the hole was clear (coverage below the threshold)"),
    ("coverage_fraction", "-", "single: fraction of the (inset) orifice covered seen from above at the end"),
    ("discharged_fraction", "-", "single: discharged mass over the fill mass"),
    ("discharged_mass_kg", "kg", "single: mass below the orifice plane at the end"),
    ("mass_flow_rate_kg_s", "kg/s", "single: mean rate between 20% and 80% of the discharged mass"),
    ("flow_stopped", "-", "single: 1 if the flow stopped before the time limit"),
    ("flow_time_s", "s", "single: time from opening to the end of the run"),
    ("flowability_index_mm", "mm", "index: the Hanson flowability index on the disk scale (NaN above the largest disk)"),
    ("flowability_index_m", "m", "index: the index as an orifice diameter"),
    ("index_above_largest", "-", "index: 1 if the largest disk failed"),
    ("index_runs", "-", "index: number of runs of the search"),
    ("d50_mm", "mm", "curve: diameter of 50% success (logistic fit) on the disk scale"),
    ("d50_ci_low_mm", "mm", "curve: lower end of the d50 confidence interval"),
    ("d50_ci_high_mm", "mm", "curve: upper end of the d50 confidence interval"),
    ("bottom_pressure_pa", "Pa", "vertical force on the plate and stopper over pi R^2 after settling"),
    ("hydrostatic_pressure_pa", "Pa", "rho_bulk g h of the settled bed"),
    ("janssen_pressure_pa", "Pa", "Janssen's estimate with K and the wall friction from the simulation"),
    ("janssen_k", "-", "lateral stress ratio K measured on the wall"),
    ("wall_friction_mobilized", "-", "wall vertical support over its radial load"),
    ("bulk_density_kg_m3", "kg/m^3", "bulk density of the settled bed"),
    ("bed_height_m", "m", "settled bed height"),
    ("fill_height_ratio", "-", "settled bed height over the cylinder height"),
    ("bond_number_flodex", "-", "rho g d^2 / gamma (inf without cohesion)"),
    ("particle_count", "-", "particles in the fill"),
];

/// How a stress-dependent parameter was evaluated at a stress.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Interpolated {
    pub sigma_pa: f64,
    pub value: f64,
    /// `interpolated`, `clamped_low`, `clamped_high`, `extrapolated_low` or `extrapolated_high`.
    pub how: String,
    pub warning: Option<String>,
}

/// Evaluates a parameter calibrated at `sigma_end` (ascending) at `sigma`: linear in ln sigma
/// between calibrated points (the calibration points are spread over a decade, 0.4 to 4 kPa).
/// Outside the range the policy `clamp` takes the nearest end value and `extrapolate` continues
/// the end segment linearly in ln sigma; both warn. The thesis's Flodex beds lie below the lowest
/// calibrated sigma_end (0.4 kPa), so expect the low-side warning there.
pub fn interpolate_at_stress(sigma_end: &[f64], values: &[f64], sigma: f64, policy: &str) -> std::result::Result<Interpolated, String> {
    if sigma_end.is_empty() || sigma_end.len() != values.len() || sigma_end.windows(2).any(|w| !(w[0] < w[1])) || sigma_end[0] <= 0.0 {
        return Err("sigma_end must be positive and ascending, one value each".into());
    }
    if !(sigma > 0.0) {
        return Err(format!("the stress {sigma} Pa must be positive"));
    }
    let n = sigma_end.len();
    let seg = |i: usize| {
        let (x0, x1) = (sigma_end[i].ln(), sigma_end[i + 1].ln());
        values[i] + (values[i + 1] - values[i]) * (sigma.ln() - x0) / (x1 - x0)
    };
    let extrapolate = policy == "extrapolate";
    if sigma < sigma_end[0] || sigma > sigma_end[n - 1] {
        let low = sigma < sigma_end[0];
        let (value, how) = match (extrapolate && n >= 2, low) {
            (true, true) => (seg(0), "extrapolated_low"),
            (true, false) => (seg(n - 2), "extrapolated_high"),
            (false, true) => (values[0], "clamped_low"),
            (false, false) => (values[n - 1], "clamped_high"),
        };
        let side = if low { "below the lowest" } else { "above the highest" };
        let edge = if low { sigma_end[0] } else { sigma_end[n - 1] };
        let warning = format!("the bottom stress {sigma:.1} Pa is {side} calibrated sigma_end ({edge:.1} Pa); the value is {how}");
        return Ok(Interpolated { sigma_pa: sigma, value, how: how.into(), warning: Some(warning) });
    }
    let i = (0..n - 1).find(|&i| sigma <= sigma_end[i + 1]).unwrap_or(0);
    let value = if n == 1 { values[0] } else { seg(i) };
    Ok(Interpolated { sigma_pa: sigma, value, how: "interpolated".into(), warning: None })
}

/// The Bond number rho g d^2 / gamma (gamma of Eq. 4.1); infinite without cohesion.
pub fn bond_number(density: f64, g: f64, d: f64, gamma: f64) -> f64 {
    if gamma > 0.0 {
        density * g * d * d / gamma
    } else {
        f64::INFINITY
    }
}

/// The thesis's density scaling (section 6.5): when d goes from `d_from` to `d_to` with
/// gamma / (E' d) held (so gamma scales with d at fixed E'), the Bond number rho g d^2 / gamma is
/// held by rho_to = rho_from d_from / d_to (halving d doubles rho).
pub fn density_for_bond_scaling(rho_from: f64, d_from: f64, d_to: f64) -> f64 {
    rho_from * d_from / d_to
}

/// The DEM particle density from a poured bulk density: rho_bulk / solid fraction (0.6 for random
/// packing of spheres; ABT-089: 0.330 g/cm^3 -> 0.550 g/cm^3).
pub fn particle_density_from_poured(rho_poured: f64, solid_fraction: f64) -> f64 {
    rho_poured / solid_fraction
}

/// The surface energy of the configured contact model (0 when it has none).
pub fn surface_energy(cfg: &FlodexConfig, registry: &Registry) -> Result<f64> {
    let contact = match &cfg.contact {
        Some(t) => registry.resolve_contact(t)?,
        None => return Ok(0.0),
    };
    let gamma = contact.normal.params.iter().find(|(k, _)| k.as_str() == "surface_energy_j_m2").and_then(|(_, v)| v_number(v)).unwrap_or(0.0);
    Ok(gamma)
}

fn v_number(v: &demcal_core::params::ParamValue) -> Option<f64> {
    match v {
        demcal_core::params::ParamValue::Number(x) => Some(*x),
        _ => None,
    }
}

fn trial_seed(base: u64, disk: usize, trial: usize) -> u64 {
    base.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add((disk as u64) << 32).wrapping_add(trial as u64 + 1)
}

fn discharge_series(t: &Trial, name: &str) -> TimeSeries {
    TimeSeries {
        name: name.into(),
        x_name: "time since opening".into(),
        x_unit: "s".into(),
        unit: "kg".into(),
        x: t.discharge.iter().map(|s| s.t_s).collect(),
        values: t.discharge.iter().map(|s| s.mass_kg).collect(),
    }
}

impl FlodexRig {
    fn push_stress(&self, out: &mut RigOutput, t: &Trial, gamma: f64) -> Option<Interpolated> {
        let s = &t.stress;
        let cfg = &self.cfg;
        out.push("bottom_pressure_pa", "Pa", s.wall_pressure_pa);
        out.push("hydrostatic_pressure_pa", "Pa", s.hydrostatic_pa);
        out.push("janssen_pressure_pa", "Pa", s.janssen_pa);
        out.push("janssen_k", "-", s.janssen_k);
        out.push("wall_friction_mobilized", "-", s.wall_friction_mobilized);
        out.push("bulk_density_kg_m3", "kg/m^3", s.bulk_density_kg_m3);
        out.push("bed_height_m", "m", s.bed_height_m);
        out.push("fill_height_ratio", "-", t.fill_height_ratio);
        out.push("bond_number_flodex", "-", bond_number(cfg.particles.density_kg_m3, cfg.protocol.gravity_m_s2, cfg.particles.mean_diameter_m, gamma));
        out.push("particle_count", "-", t.particle_count as f64);
        let st = cfg.stress.as_ref()?;
        let r = interpolate_at_stress(&st.sigma_end_pa, &st.values, s.wall_pressure_pa, &st.policy).ok()?;
        out.push(&format!("{}_at_bottom_stress", st.name), "-", r.value);
        if let Some(w) = &r.warning {
            eprintln!("[flodex] warning: {} ({})", w, st.name);
        }
        Some(r)
    }

    /// With `stress.apply`: the config whose contact surface energy is gamma_star E' d, gamma_star
    /// evaluated at the bottom stress of a probe fill (fill and settle at the configured surface
    /// energy, seed `seed`, not opened), the thesis's rule of section 6.5; `None` otherwise. The
    /// search's runs then start from new fills with that surface energy.
    fn applied(&self, ctx: &RigContext<'_>, times: &mut Vec<StageTime>) -> Result<Option<(FlodexConfig, Interpolated)>> {
        let Some(st) = self.cfg.stress.as_ref().filter(|s| s.apply) else {
            return Ok(None);
        };
        ctx.report(0.0, "probe fill for the bottom stress");
        let dims = self.cfg.resolve();
        let probe = procedure::run_trial(
            &self.cfg,
            dims.orifice_diameter,
            self.cfg.seed,
            &RunOptions { registry: ctx.registry, threads: ctx.threads, vtk: None, open: false },
        )?;
        times.extend(probe.stage_times.iter().map(|t| StageTime { stage: format!("stress probe {}", t.stage), ..t.clone() }));
        let r = interpolate_at_stress(&st.sigma_end_pa, &st.values, probe.stress.wall_pressure_pa, &st.policy).map_err(rig_err)?;
        if let Some(w) = &r.warning {
            eprintln!("[flodex] warning: {w} (gamma_star applied)");
        }
        let gamma = r.value * self.cfg.particles.effective_modulus_pa * dims.d;
        let mut cfg = self.cfg.clone();
        let contact = cfg.contact.as_mut().ok_or_else(|| {
            rig_err("stress.apply needs a cohesive contact law: add [contact] with type = \"hertz_mindlin_jkr\" (or another with surface_energy_j_m2)")
                .at_key("stress.apply")
        })?;
        contact.insert("surface_energy_j_m2".into(), toml::Value::Float(gamma));
        // The law must take the key (a law without a surface energy refuses it by name).
        ctx.registry.resolve_contact(contact)?;
        Ok(Some((cfg, r)))
    }

    /// Runs one trial (exposed for examples and tests).
    pub fn trial(&self, registry: &Registry, orifice: f64, seed: u64, threads: usize, open: bool) -> Result<Trial> {
        procedure::run_trial(&self.cfg, orifice, seed, &RunOptions { registry, threads, vtk: None, open })
    }
}

impl Rig for FlodexRig {
    fn response_specs(&self) -> Vec<ResponseSpec> {
        RESPONSES.iter().map(|(n, u, d)| ResponseSpec { name: n.to_string(), unit: u.to_string(), description: d.to_string() }).collect()
    }

    fn run(&self, ctx: &RigContext<'_>) -> Result<RigOutput> {
        match self.run_mode(ctx) {
            // An index search whose factory clogs has no index: the powder does not pour
            // through that factory (thesis Fig. 6.20). Kept as a result, with the reason.
            Err(e) if self.cfg.mode == Mode::Index && procedure::is_clogged(&e) => {
                let reason = e.to_string();
                let mut out = RigOutput::default();
                out.push_undefined("flowability_index_mm", "mm", &reason);
                out.push_undefined("flowability_index_m", "m", &reason);
                out.push("index_above_largest", "-", 0.0);
                out.warnings.push(reason.clone());
                out.details = serde_json::json!({ "mode": "index", "index": "factory clogged", "clogged": reason });
                Ok(out)
            }
            r => r,
        }
    }
}

impl FlodexRig {
    fn run_mode(&self, ctx: &RigContext<'_>) -> Result<RigOutput> {
        let mut times = Vec::new();
        let applied = self.applied(ctx, &mut times)?;
        let cfg = applied.as_ref().map(|a| &a.0).unwrap_or(&self.cfg);
        let dims = cfg.resolve();
        let gamma = surface_energy(cfg, ctx.registry)?;
        let unit = dims.disk_unit;
        let mut out = RigOutput::default();
        if let Some((_, probe)) = &applied {
            out.push("probe_bottom_pressure_pa", "Pa", probe.sigma_pa);
            out.push("gamma_star_applied", "-", probe.value);
            out.push("surface_energy_applied_j_m2", "J/m^2", gamma);
        }
        let opts = |stem: String, threads: usize| RunOptions { registry: ctx.registry, threads, vtk: ctx.output_dir.clone().map(|d| (d, stem)), open: true };
        let save_view = |t: &Trial, stem: &str| -> Result<()> {
            if let (Some(dir), Some(svg)) = (&ctx.output_dir, &t.side_view_svg) {
                svg.write(&dir.join(format!("{stem}_side_view.svg")))?;
            }
            Ok(())
        };
        match cfg.mode {
            Mode::Single => {
                ctx.report(0.0, "single run");
                let t = procedure::run_trial(cfg, dims.orifice_diameter, cfg.seed, &opts("single".into(), ctx.threads))?;
                add_stage_times(&mut times, &t.stage_times);
                save_view(&t, "single")?;
                out.push("pass", "-", t.pass as u8 as f64);
                out.push("coverage_fraction", "-", t.coverage_fraction);
                out.push("discharged_fraction", "-", t.discharged_fraction);
                out.push("discharged_mass_kg", "kg", t.discharged_mass_kg);
                out.push("mass_flow_rate_kg_s", "kg/s", t.mass_flow_rate_kg_s);
                out.push("flow_stopped", "-", t.flow_stopped as u8 as f64);
                out.push("flow_time_s", "s", t.flow_time_s);
                let interp = self.push_stress(&mut out, &t, gamma);
                out.series.push(discharge_series(&t, "discharged_mass"));
                out.details =
                    serde_json::json!({ "mode": "single", "dimensions_m": dims, "trial": t, "stress_parameter": interp, "surface_energy_j_m2": gamma });
            }
            Mode::Index => {
                let disks = cfg.disks(Mode::Index);
                let start = hanson::nearest_disk(&disks, cfg.index.start_mm);
                let rule = hanson::SearchRule { confirmations: cfg.index.confirmations, max_runs: cfg.index.max_runs };
                let mut trials: Vec<Trial> = Vec::new();
                let search = hanson::hanson_search(&disks, start, &rule, |i, k| -> Result<bool> {
                    ctx.report(k as f64 / rule.max_runs as f64, &format!("index run {} at disk {}", k + 1, disks[i]));
                    let t = procedure::run_trial(cfg, disks[i] * unit, cfg.seed.wrapping_add(k as u64), &opts(format!("index_run{:02}", k + 1), ctx.threads))?;
                    save_view(&t, &format!("index_run{:02}", k + 1))?;
                    add_stage_times(&mut times, &t.stage_times);
                    let pass = t.pass;
                    trials.push(t);
                    Ok(pass)
                })?;
                let (mm, above) = match search.outcome {
                    hanson::IndexOutcome::Index { diameter, .. } => (diameter, 0.0),
                    hanson::IndexOutcome::AboveLargest { .. } => (f64::NAN, 1.0),
                    hanson::IndexOutcome::Undecided => (f64::NAN, 0.0),
                };
                out.push("flowability_index_mm", "mm", mm);
                out.push("flowability_index_m", "m", mm * unit);
                out.push("index_above_largest", "-", above);
                out.push("index_runs", "-", search.attempts.len() as f64);
                if let Some(first) = trials.first() {
                    self.push_stress(&mut out, first, gamma);
                }
                for (k, t) in trials.iter().enumerate() {
                    out.series.push(discharge_series(t, &format!("discharged_mass_run{:02}_disk{}", k + 1, disks[search.attempts[k].disk])));
                }
                let per_disk: Vec<_> = trials
                    .iter()
                    .zip(&search.attempts)
                    .map(|(t, a)| serde_json::json!({ "disk_mm": a.diameter, "orifice_m": t.orifice_diameter_m, "pass": t.pass, "coverage": t.coverage_fraction, "discharged_fraction": t.discharged_fraction, "seed": t.seed }))
                    .collect();
                let label = match search.outcome {
                    hanson::IndexOutcome::Index { diameter, .. } => format!("{diameter} mm"),
                    hanson::IndexOutcome::AboveLargest { largest } => format!("above {largest} mm"),
                    hanson::IndexOutcome::Undecided => "undecided".into(),
                };
                out.details = serde_json::json!({ "mode": "index", "dimensions_m": dims, "index": label, "search": search, "runs": per_disk, "surface_energy_j_m2": gamma });
            }
            Mode::Curve => {
                let disks = cfg.disks(Mode::Curve);
                let n = cfg.curve.trials;
                let jobs: Vec<(usize, usize)> = (0..disks.len()).flat_map(|i| (0..n).map(move |k| (i, k))).collect();
                let pool = rayon::ThreadPoolBuilder::new().num_threads(ctx.threads.max(1)).build().map_err(rig_err)?;
                ctx.report(0.0, &format!("{} curve trials", jobs.len()));
                let results: Vec<Result<Trial>> = pool.install(|| {
                    jobs.par_iter()
                        .map(|&(i, k)| {
                            let stem = format!("curve_disk{}_trial{:02}", disks[i], k + 1);
                            let mut o = opts(stem, 1);
                            if !cfg.output.vtk {
                                o.vtk = None;
                            }
                            procedure::run_trial(cfg, disks[i] * unit, trial_seed(cfg.seed, i, k), &o)
                        })
                        .collect()
                });
                let mut trials = Vec::new();
                for r in results {
                    let t = r?;
                    add_stage_times(&mut times, &t.stage_times);
                    trials.push(t);
                }
                let mut data: Vec<DiskTrials> = disks.iter().map(|&d| DiskTrials { diameter: d, trials: 0, passes: 0 }).collect();
                for (&(i, _), t) in jobs.iter().zip(&trials) {
                    data[i].trials += 1;
                    data[i].passes += t.pass as usize;
                }
                let fit = curve::fit_logistic(&data, cfg.curve.confidence);
                out.push("d50_mm", "mm", fit.as_ref().map(|f| f.d50).unwrap_or(f64::NAN));
                out.push("d50_ci_low_mm", "mm", fit.as_ref().map(|f| f.ci_low).unwrap_or(f64::NAN));
                out.push("d50_ci_high_mm", "mm", fit.as_ref().map(|f| f.ci_high).unwrap_or(f64::NAN));
                if let Some(first) = trials.first() {
                    self.push_stress(&mut out, first, gamma);
                }
                if let Some(dir) = &ctx.output_dir {
                    if cfg.output.plot {
                        curve::curve_svg(&data, fit.as_ref(), "Hanson mm").write(&dir.join("percent_success.svg"))?;
                    }
                    for (&(i, k), t) in jobs.iter().zip(&trials) {
                        if k == 0 {
                            save_view(t, &format!("curve_disk{}", disks[i]))?;
                        }
                    }
                }
                out.series.push(TimeSeries {
                    name: "success_fraction".into(),
                    x_name: "disk".into(),
                    x_unit: "mm".into(),
                    unit: "-".into(),
                    x: data.iter().map(|t| t.diameter).collect(),
                    values: data.iter().map(|t| t.fraction()).collect(),
                });
                out.details = serde_json::json!({ "mode": "curve", "dimensions_m": dims, "disks": data, "fit": fit, "surface_energy_j_m2": gamma });
            }
        }
        out.stage_times = times;
        ctx.report(1.0, "done");
        Ok(out)
    }
}

/// Adds a trial's stage times to the run's, stage by stage (the runs of a search summed).
fn add_stage_times(total: &mut Vec<StageTime>, trial: &[StageTime]) {
    for t in trial {
        match total.iter_mut().find(|x| x.stage == t.stage) {
            Some(x) => {
                x.cpu_s += t.cpu_s;
                x.wall_s += t.wall_s;
            }
            None => total.push(t.clone()),
        }
    }
}

fn build(table: &toml::Table, _registry: &Registry) -> Result<Box<dyn Rig>> {
    Ok(Box::new(FlodexRig { cfg: FlodexConfig::from_table(table)? }))
}

inventory::submit! {
    Registration {
        name: "flodex",
        description: "Flodex flow through an orifice: clear-hole pass/fail, Hanson flowability index, percent-success curve with d50, bottom stress",
        params: &config::PARAMS,
        builder: StaticBuilder::Rig(build),
    }
}
