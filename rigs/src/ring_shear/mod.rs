//! The ring shear cell rig (`type = "ring_shear"`): a periodic section of a Schulze ring
//! shear cell between finned plates (thesis section 4.2), run through Schulze's procedure
//! (ASTM D6773; thesis Fig. 4.4):
//!
//! 1. fill until the settled bed reaches the plate separation, settle until the kinetic
//!    energy is below a threshold;
//! 2. lower the top plate under servo control to the end consolidation stress sigma_end;
//! 3. pre-shear by moving the bottom plate at the wall speed to steady state (the critical
//!    state point, phi_crit = atan(tau_ss / sigma_end), Eq. 2.1): after `preshear_travel_d`
//!    the pre-shear goes on 1 d at a time until the last `steady_travel_d` is within
//!    `steady_tolerance` (section 5.2's rule), at most `preshear_max_travel_d`;
//! 4. for each normal stress of the yield locus (default 40, 60 and 80% of sigma_end): restart
//!    from the saved pre-sheared state, reduce the normal stress and shear to failure (after
//!    `shear_travel_d`, 1 d at a time until the smoothed series peaks and drops, at most
//!    `shear_max_travel_d`). The locus points run in parallel from the one saved state.
//!    The `quick` profile keeps both travels fixed (its caps equal its first travels) and
//!    reports `preshear_converged` and `shear_points_failed` instead.
//!
//!    The wait matters: a loose fill compacts under shear, so a fixed short pre-shear
//!    measures phi_crit on a bed still compacting (docs/validation.md gives the figures).
//! 5. evaluate the linearized yield locus ([`evaluation`]).
//!
//! Stresses are measured on the top plate: tau = F_x / A and sigma = F_z / A, with A the plate
//! area (the fins included in the plate body). With gravity on, the shear plane inside the bed
//! carries the top-plate stress plus part of the bed weight: the rig reports
//! `bed_weight_ratio` = (bed weight / A) / sigma_end. Windows and limits are in wall travel,
//! so the wall speed can change.

pub mod cell;
pub mod config;
pub mod evaluation;

use cell::{Cell, Sample};
use config::RingShearConfig;
use demcal_core::error::{CoreError, Result};
use demcal_core::math::Vec3;
use demcal_core::registry::{Registration, Registry, StaticBuilder};
use demcal_core::rig::{ResponseSpec, Rig, RigContext, RigOutput, StageClock, StageTime, TimeSeries};
use demcal_core::simulation::Simulation;
use evaluation::{LineFit, LocusFit, PartialEvaluation, StressPoint};
use rayon::prelude::*;

/// Window of the servo's held value, in mean diameters of wall travel.
const SERVO_WINDOW_D: f64 = 1.5;

pub struct RingShearRig {
    cfg: RingShearConfig,
}

fn rig_error(e: impl std::fmt::Display) -> CoreError {
    CoreError::Rig { rig: "ring_shear".into(), message: e.to_string() }
}

/// What one ring shear run measured; [`RESPONSES`] reads the responses from it.
pub struct Measured {
    pub sigma_end_pa: f64,
    pub effective_modulus_pa: f64,
    /// The pre-shear (steady-state) point: sigma_end and the steady-state tau.
    pub pre_shear: StressPoint,
    pub bulk_density_kg_m3: f64,
    pub solid_fraction: f64,
    pub sigma_held_pa: f64,
    pub servo_error: f64,
    pub bed_weight_ratio: f64,
    pub inertial_number: f64,
    pub particle_count: usize,
    pub preshear_converged: bool,
    pub preshear_travel_d: f64,
    /// The largest pair overlap over the smaller radius at the shear samples.
    pub max_overlap_fraction: f64,
    /// The yield locus, in runs with `protocol.yield_locus = true`.
    pub locus: Option<Locus>,
}

/// The yield locus part of a run.
pub struct Locus {
    pub line: LineFit,
    /// The Mohr evaluation, or why there is none: a pre-shear point above the extended locus
    /// (a cohesionless bed with phi_crit > phi_lin) has no consolidation circle.
    pub mohr: std::result::Result<PartialEvaluation, String>,
    pub dilatancy_angle_deg: f64,
    pub shear_points_failed: usize,
}

/// A response's value in one run, or why the run does not define it.
pub enum Value {
    Defined(f64),
    Undefined(String),
}

/// How a response is read from a run.
#[derive(Clone, Copy)]
pub enum Read {
    /// Measured by every run.
    Always(fn(&Measured) -> f64),
    /// From the yield locus (runs with `protocol.yield_locus = true`).
    Locus(fn(&Measured, &Locus) -> Value),
}

/// One response of the rig: the one table that names it, describes it and reads it, for both
/// [`Rig::response_specs`] and the run's output.
#[derive(Clone, Copy)]
pub struct ResponseDef {
    pub name: &'static str,
    pub unit: &'static str,
    pub description: &'static str,
    pub read: Read,
}

/// A Mohr quantity: from the evaluation, undefined where the evaluation leaves it so (named in
/// `undefined`) or where there is no consolidation circle.
fn mohr(l: &Locus, field: &str, value: fn(&evaluation::LocusEvaluation) -> f64) -> Value {
    match &l.mohr {
        Ok(p) => match p.undefined.get(field) {
            Some(reason) => Value::Undefined(reason.clone()),
            None => Value::Defined(value(&p.evaluation)),
        },
        Err(reason) => Value::Undefined(reason.clone()),
    }
}

pub const RESPONSES: &[ResponseDef] = &[
    ResponseDef {
        name: "phi_inc_deg",
        unit: "deg",
        description: "incipient yield angle (slope of the linearized locus)",
        read: Read::Locus(|_, l| Value::Defined(l.line.phi_deg)),
    },
    ResponseDef {
        name: "cohesion_pa",
        unit: "Pa",
        description: "bulk cohesion (intercept of the locus)",
        read: Read::Locus(|_, l| Value::Defined(l.line.intercept_pa)),
    },
    ResponseDef {
        name: "cohesion_star",
        unit: "-",
        description: "c / E'",
        read: Read::Locus(|m, l| Value::Defined(l.line.intercept_pa / m.effective_modulus_pa)),
    },
    ResponseDef {
        name: "phi_crit_deg",
        unit: "deg",
        description: "critical state angle atan(tau_ss / sigma_end) (Eq. 2.1)",
        read: Read::Always(|m| evaluation::critical_state_angle_deg(m.pre_shear.tau_pa, m.sigma_end_pa)),
    },
    ResponseDef { name: "tau_preshear_pa", unit: "Pa", description: "steady-state shear stress of the pre-shear", read: Read::Always(|m| m.pre_shear.tau_pa) },
    ResponseDef {
        name: "sigma_1_pa",
        unit: "Pa",
        description: "major consolidation stress",
        read: Read::Locus(|_, l| mohr(l, "sigma_1_pa", |e| e.sigma_1_pa)),
    },
    ResponseDef {
        name: "f_c_pa",
        unit: "Pa",
        description: "unconfined yield strength",
        // The circle through the origin tangent to the locus: the line alone defines it.
        read: Read::Locus(|_, l| Value::Defined(evaluation::unconfined_yield_strength_of_line(&l.line))),
    },
    ResponseDef { name: "ff_c", unit: "-", description: "flow function sigma_1 / f_c", read: Read::Locus(|_, l| mohr(l, "ff_c", |e| e.ff_c)) },
    ResponseDef {
        name: "phi_e_deg",
        unit: "deg",
        description: "effective angle of internal friction",
        read: Read::Locus(|_, l| mohr(l, "phi_e_deg", |e| e.phi_e_deg)),
    },
    ResponseDef {
        name: "phi_sf_deg",
        unit: "deg",
        description: "angle at steady-state flow atan(tau_pre / sigma_pre) (Schulze), from the locus evaluation's pre-shear point",
        read: Read::Locus(|m, l| {
            Value::Defined(match &l.mohr {
                Ok(p) => p.evaluation.phi_sf_deg,
                Err(_) => evaluation::steady_state_flow_angle_deg(m.pre_shear),
            })
        }),
    },
    ResponseDef { name: "locus_r_squared", unit: "-", description: "R^2 of the locus fit", read: Read::Locus(|_, l| Value::Defined(l.line.r_squared)) },
    ResponseDef { name: "bulk_density_kg_m3", unit: "kg/m^3", description: "bulk density after consolidation", read: Read::Always(|m| m.bulk_density_kg_m3) },
    ResponseDef { name: "solid_fraction", unit: "-", description: "solid fraction after consolidation", read: Read::Always(|m| m.solid_fraction) },
    ResponseDef {
        name: "dilatancy_angle_deg",
        unit: "deg",
        description: "psi_max from the top plate's rise in the first shear (Bolton, Eq. 6.4)",
        read: Read::Locus(|_, l| Value::Defined(l.dilatancy_angle_deg)),
    },
    ResponseDef {
        name: "sigma_held_pa",
        unit: "Pa",
        description: "window mean of the normal stress the servo held over the pre-shear",
        read: Read::Always(|m| m.sigma_held_pa),
    },
    ResponseDef {
        name: "servo_error",
        unit: "-",
        description: "largest relative deviation of the window mean from sigma_end over the pre-shear",
        read: Read::Always(|m| m.servo_error),
    },
    ResponseDef {
        name: "bed_weight_ratio",
        unit: "-",
        description: "bed weight over the plate area relative to sigma_end",
        read: Read::Always(|m| m.bed_weight_ratio),
    },
    ResponseDef {
        name: "inertial_number",
        unit: "-",
        description: "(v / H) d / sqrt(sigma_min / rho) at the lowest locus stress",
        read: Read::Always(|m| m.inertial_number),
    },
    ResponseDef { name: "particle_count", unit: "-", description: "number of particles", read: Read::Always(|m| m.particle_count as f64) },
    ResponseDef {
        name: "max_overlap_fraction",
        unit: "-",
        description: "largest pair overlap over the smaller radius at the pre-shear samples, at sigma_end (the blow-up check stops a run at protocol.max_overlap_fraction)",
        read: Read::Always(|m| m.max_overlap_fraction),
    },
    ResponseDef {
        name: "preshear_converged",
        unit: "-",
        description: "1 if the pre-shear reached steady state within the tolerance",
        read: Read::Always(|m| if m.preshear_converged { 1.0 } else { 0.0 }),
    },
    ResponseDef {
        name: "preshear_travel_d",
        unit: "d",
        description: "wall travel of the pre-shear, in mean diameters",
        read: Read::Always(|m| m.preshear_travel_d),
    },
    ResponseDef {
        name: "shear_points_failed",
        unit: "-",
        description: "number of shear points whose smoothed series peaked and then dropped (failure)",
        read: Read::Locus(|_, l| Value::Defined(l.shear_points_failed as f64)),
    },
];

impl Measured {
    /// The responses of this run, in [`RESPONSES`] order: every response a run without the
    /// yield locus measures, all of them with it; an undefined one is NaN with its reason.
    pub fn output(&self) -> RigOutput {
        let mut out = RigOutput::default();
        for r in RESPONSES {
            let value = match (r.read, &self.locus) {
                (Read::Always(f), _) => Value::Defined(f(self)),
                (Read::Locus(f), Some(l)) => f(self, l),
                (Read::Locus(_), None) => continue,
            };
            match value {
                Value::Defined(v) => out.push(r.name, r.unit, v),
                Value::Undefined(reason) => out.push_undefined(r.name, r.unit, &reason),
            }
        }
        out
    }
}

impl Rig for RingShearRig {
    fn response_specs(&self) -> Vec<ResponseSpec> {
        RESPONSES.iter().map(|r| ResponseSpec { name: r.name.into(), unit: r.unit.into(), description: r.description.into() }).collect()
    }

    fn run(&self, ctx: &RigContext<'_>) -> Result<RigOutput> {
        let cfg = &self.cfg;
        let sigma_end = cfg.protocol.sigma_end_pa;
        ctx.report(0.0, "filling");
        let clock = std::time::Instant::now();
        let stage = |name: &str, sim: &Simulation| {
            if std::env::var_os("DEMCAL_RIG_TIMING").is_some() {
                eprintln!("[ring_shear] {name}: t = {:.3} s simulated, step {}, {:.1} s wall", sim.time(), sim.step_count(), clock.elapsed().as_secs_f64());
            }
        };
        let mut stage_times = Vec::new();
        let mut cell = Cell::fill_timed(cfg, ctx.registry, ctx.threads, &mut stage_times)?;
        stage("filled", &cell.sim);
        let mut lap = StageClock::start();
        let dims = cell.dims.clone();
        if !cfg.protocol.gravity_during_shear {
            cell.sim.state.settings.gravity = Vec3::zeros();
        }
        ctx.report(0.15, "consolidating");
        cell.consolidate(cfg, sigma_end)?;
        stage("consolidated", &cell.sim);
        stage_times.push(lap.lap("consolidation"));
        let bulk_density = cell.bulk_density();
        let solid_fraction = cell.solid_fraction();
        if let Some(dir) = &ctx.output_dir {
            if cfg.output.vtk {
                cell.sim.write_vtk(&dir.join("consolidated.vtk"))?;
            }
        }
        // Pre-shear to steady state.
        let steady_of = |samples: &[Sample]| {
            let (x, tau): (Vec<f64>, Vec<f64>) = samples.iter().map(|s| (s.travel_m, s.tau_pa)).unzip();
            evaluation::steady_state(&x, &tau, dims.window_travel, dims.steady_travel, cfg.protocol.steady_tolerance).map_err(rig_error)
        };
        let pre = shear_until(
            &mut cell,
            cfg,
            dims.preshear_travel,
            dims.preshear_max_travel,
            // A series still shorter than the steady span is not converged yet; the final
            // evaluation below reports any other problem.
            |s| steady_of(s).is_ok_and(|st| st.converged),
            |f| ctx.report(0.2 + 0.4 * f, "pre-shear"),
        )?;
        let x: Vec<f64> = pre.iter().map(|s| s.travel_m).collect();
        let preshear_travel_d = x.last().copied().unwrap_or(0.0) / dims.d;
        let steady = steady_of(&pre)?;
        // The servo's held value: the window mean over the thesis's window (1 s at 3 mm/s,
        // 1.5 d of travel) over the pre-shear, after the first window.
        let servo_window = SERVO_WINDOW_D * dims.d;
        let sigma_smooth = evaluation::window_mean(&x, &pre.iter().map(|s| s.sigma_pa).collect::<Vec<_>>(), servo_window);
        let start = x.iter().position(|&t| t >= servo_window).unwrap_or(0);
        let servo_error = sigma_smooth[start..].iter().map(|s| ((s - sigma_end) / sigma_end).abs()).fold(0.0, f64::max);
        let sigma_held = sigma_smooth[start..].iter().sum::<f64>() / (sigma_smooth.len() - start).max(1) as f64;
        let bed_weight_ratio = cell.bed_weight_ratio(sigma_end, cfg.protocol.gravity_m_s2);
        if let Some(dir) = &ctx.output_dir {
            if cfg.output.vtk {
                cell.sim.write_vtk(&dir.join("presheared.vtk"))?;
            }
        }
        stage("pre-sheared", &cell.sim);
        stage_times.push(lap.lap("pre-shear"));
        let e_star = cfg.particles.effective_modulus_pa;
        let lowest = cfg.protocol.locus_fractions.iter().cloned().fold(1.0, f64::min) * sigma_end;
        let inertial = dims.wall_speed / dims.separation * dims.d / (lowest / cfg.particles.density_kg_m3).sqrt();
        let mut series = vec![series_of("preshear_tau", &pre, |s| s.tau_pa), series_of("preshear_sigma", &pre, |s| s.sigma_pa)];
        let pre_point = StressPoint { sigma_pa: sigma_end, tau_pa: steady.mean };
        let mut measured = Measured {
            sigma_end_pa: sigma_end,
            effective_modulus_pa: e_star,
            pre_shear: pre_point,
            bulk_density_kg_m3: bulk_density,
            solid_fraction,
            sigma_held_pa: sigma_held,
            servo_error,
            bed_weight_ratio,
            inertial_number: inertial,
            particle_count: cell.sim.particles().len(),
            preshear_converged: steady.converged,
            preshear_travel_d,
            max_overlap_fraction: cell.max_overlap_fraction,
            locus: None,
        };
        let warnings: Vec<String> =
            preshear_warning(steady.converged, preshear_travel_d, dims.steady_travel / dims.d, cfg.protocol.steady_tolerance).into_iter().collect();
        if !cfg.protocol.yield_locus {
            measured.max_overlap_fraction = cell.max_overlap_fraction;
            let mut out = measured.output();
            out.series = series;
            out.details =
                serde_json::json!({ "profile": cfg.profile, "dimensions_m": dims, "stress_measured_on": "top plate", "effective_modulus_pa": e_star });
            out.warnings = warnings;
            out.stage_times = stage_times;
            ctx.report(1.0, "done");
            return Ok(out);
        }
        // Shear points from the one pre-sheared state, in parallel.
        let state = cell.sim.snapshot();
        let fractions = cfg.protocol.locus_fractions.clone();
        let registry = ctx.registry;
        let run_point = |f: f64| -> Result<(f64, Vec<Sample>, StageTime)> {
            let mut lap = StageClock::start();
            let mut sim = Simulation::from_state(state.clone(), registry)?;
            sim.set_threads(1)?;
            let mut c = Cell { sim, dims: dims.clone(), area: cell.area, max_overlap_fraction: 0.0 };
            c.consolidate(cfg, f * sigma_end)?;
            let failed = |s: &[Sample]| {
                let (x, tau): (Vec<f64>, Vec<f64>) = s.iter().map(|s| (s.travel_m, s.tau_pa)).unzip();
                evaluation::failure_peak(&x, &tau, dims.window_travel, cfg.protocol.peak_drop_fraction).is_ok_and(|p| p.dropped)
            };
            let samples = shear_until(&mut c, cfg, dims.shear_travel, dims.shear_max_travel, failed, |_| {})?;
            Ok((f, samples, lap.lap(&format!("shear point {:.0}%", f * 100.0))))
        };
        ctx.report(0.6, "shear points");
        let pool = rayon::ThreadPoolBuilder::new().num_threads(ctx.threads.max(1)).build().map_err(rig_error)?;
        let results: Vec<Result<(f64, Vec<Sample>, StageTime)>> = pool.install(|| fractions.par_iter().map(|&f| run_point(f)).collect());
        stage("shear points", &cell.sim);
        let mut points = Vec::new();
        let mut point_details = Vec::new();
        let mut dilatancy = f64::NAN;
        let mut failed_points = 0;
        for r in results {
            let (f, samples, time) = r?;
            stage_times.push(time);
            let (x, tau): (Vec<f64>, Vec<f64>) = samples.iter().map(|s| (s.travel_m, s.tau_pa)).unzip();
            let peak = evaluation::failure_peak(&x, &tau, dims.window_travel, cfg.protocol.peak_drop_fraction).map_err(rig_error)?;
            let sigma = samples.iter().map(|s| s.sigma_pa).sum::<f64>() / samples.len().max(1) as f64;
            points.push(StressPoint { sigma_pa: sigma, tau_pa: peak.tau_pa });
            failed_points += peak.dropped as usize;
            if dilatancy.is_nan() {
                let rise: Vec<f64> = samples.iter().map(|s| s.top_z_m).collect();
                dilatancy = evaluation::dilatancy_angle_deg(&x, &rise, dims.window_travel).unwrap_or(f64::NAN);
            }
            point_details.push(serde_json::json!({
                "fraction": f, "sigma_target_pa": f * sigma_end, "sigma_pa": sigma, "tau_peak_pa": peak.tau_pa,
                "peak_travel_m": peak.travel_m, "peak_followed_by_drop": peak.dropped,
                "travel_m": x.last().copied().unwrap_or(0.0),
            }));
            series.push(series_of(&format!("shear_{:.0}pct_tau", f * 100.0), &samples, |s| s.tau_pa));
        }
        let fit = if cfg.protocol.locus_fit == "with_preshear" { LocusFit::WithPreShear } else { LocusFit::ShearPointsOnly };
        // A cohesionless bed's pre-shear point may lie above the extended locus (no tangent
        // circle): then phi_inc, c and f_c come from the line alone and sigma_1, ff_c and
        // phi_e are undefined. A circle reaching into tension leaves phi_e alone undefined.
        let mohr = match evaluation::evaluate_locus_keeping_defined(pre_point, &points, fit, Some(bulk_density)) {
            Ok(e) => Ok(e),
            Err(evaluation::LocusError::PreShearAboveLocus { sigma_pre_pa, tau_pre_pa, tau_locus_pa, .. }) => {
                Err(no_circle(sigma_pre_pa, tau_pre_pa, tau_locus_pa))
            }
            Err(e) => return Err(rig_error(e)),
        };
        let line = evaluation::fit_locus(pre_point, &points, fit).map_err(rig_error)?;
        if let (Some(dir), true) = (&ctx.output_dir, cfg.output.plot) {
            match &mohr {
                Ok(p) => evaluation::write_locus_svg(&dir.join("yield_locus.svg"), pre_point, &points, &p.evaluation)?,
                Err(_) => evaluation::locus_line_svg(pre_point, &points, &line).write(&dir.join("yield_locus.svg"))?,
            }
        }
        let eval = mohr.as_ref().ok().map(|p| &p.evaluation);
        let mohr_note = mohr.as_ref().err().cloned();
        let details = serde_json::json!({
            "profile": cfg.profile, "dimensions_m": dims, "shear_points": point_details,
            "locus": eval, "effective_modulus_pa": e_star, "flow_class": eval.map(|e| e.flow_class.to_string()),
            "mohr_note": mohr_note,
            "stress_measured_on": "top plate",
        });
        measured.locus = Some(Locus { line, mohr, dilatancy_angle_deg: dilatancy, shear_points_failed: failed_points });
        measured.max_overlap_fraction = cell.max_overlap_fraction;
        let mut out = measured.output();
        out.series = series;
        out.details = details;
        out.warnings = warnings;
        out.stage_times = stage_times;
        ctx.report(1.0, "done");
        Ok(out)
    }
}

/// Why a run has no consolidation circle (sigma_1, ff_c and phi_e undefined).
fn no_circle(sigma_pre: f64, tau_pre: f64, tau_locus: f64) -> String {
    format!(
        "no Mohr circle through the pre-shear point is tangent to the yield locus: the pre-shear point (sigma = {sigma_pre:.1} Pa, tau = \
         {tau_pre:.1} Pa) lies above the extended yield locus (tau = {tau_locus:.1} Pa there), as in a bed of little cohesion whose \
         phi_crit exceeds phi_inc"
    )
}

/// The warning of a pre-shear that did not reach steady state (section 5.2's rule), naming the
/// fix; `None` when it did.
fn preshear_warning(converged: bool, travel_d: f64, steady_travel_d: f64, tolerance: f64) -> Option<String> {
    (!converged).then(|| {
        format!(
            "the pre-shear did not reach steady state (preshear_converged = 0): after {travel_d:.1} d of travel the smoothed tau over the \
             last {steady_travel_d:.1} d still strays more than {:.0}% from its mean, so phi_crit and the locus come from a bed still \
             compacting; raise protocol.preshear_max_travel_d or use profile \"standard\"",
            100.0 * tolerance
        )
    })
}

/// Shears `first` travel, then 1 d at a time until `done` holds for the whole series or the
/// travel reaches `max` (within d/2; the series' travel runs on across the pieces).
fn shear_until(
    cell: &mut Cell,
    cfg: &RingShearConfig,
    first: f64,
    max: f64,
    done: impl Fn(&[Sample]) -> bool,
    mut progress: impl FnMut(f64),
) -> Result<Vec<Sample>> {
    let mut samples = cell.shear(cfg, first, |f| progress(f * first / max))?;
    let step = cell.dims.d;
    loop {
        let travel = samples.last().map(|s| s.travel_m).unwrap_or(0.0);
        if max - travel < 0.5 * step || done(&samples) {
            return Ok(samples);
        }
        let more = cell.shear(cfg, step.min(max - travel), |_| {})?;
        samples.extend(more.into_iter().map(|mut s| {
            s.travel_m += travel;
            s
        }));
        progress(samples.last().map(|s| s.travel_m).unwrap_or(0.0) / max);
    }
}

fn series_of(name: &str, samples: &[Sample], f: impl Fn(&Sample) -> f64) -> TimeSeries {
    TimeSeries {
        name: name.into(),
        x_name: "travel".into(),
        x_unit: "m".into(),
        unit: "Pa".into(),
        x: samples.iter().map(|s| s.travel_m).collect(),
        values: samples.iter().map(f).collect(),
    }
}

fn build(table: &toml::Table, _registry: &Registry) -> Result<Box<dyn Rig>> {
    Ok(Box::new(RingShearRig { cfg: RingShearConfig::from_table(table)? }))
}

inventory::submit! {
    Registration {
        name: "ring_shear",
        description: "periodic finned-plate section of a Schulze ring shear cell: yield locus (phi_inc, c) and critical state (phi_crit)",
        params: &config::PARAMS,
        builder: StaticBuilder::Rig(build),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use evaluation::{evaluate_locus_keeping_defined, fit_locus};

    /// The responses as the rig listed them before they came from one table, in order.
    const NAMES: [&str; 23] = [
        "phi_inc_deg",
        "cohesion_pa",
        "cohesion_star",
        "phi_crit_deg",
        "tau_preshear_pa",
        "sigma_1_pa",
        "f_c_pa",
        "ff_c",
        "phi_e_deg",
        "phi_sf_deg",
        "locus_r_squared",
        "bulk_density_kg_m3",
        "solid_fraction",
        "dilatancy_angle_deg",
        "sigma_held_pa",
        "servo_error",
        "bed_weight_ratio",
        "inertial_number",
        "particle_count",
        "max_overlap_fraction",
        "preshear_converged",
        "preshear_travel_d",
        "shear_points_failed",
    ];

    fn measured(sigma_end: f64, tau_pre: f64) -> Measured {
        Measured {
            sigma_end_pa: sigma_end,
            effective_modulus_pa: 5.76e6,
            pre_shear: StressPoint::new(sigma_end, tau_pre),
            bulk_density_kg_m3: 600.0,
            solid_fraction: 0.6,
            sigma_held_pa: sigma_end,
            servo_error: 0.01,
            bed_weight_ratio: 0.02,
            inertial_number: 1.8e-3,
            particle_count: 1400,
            preshear_converged: false,
            preshear_travel_d: 2.5,
            max_overlap_fraction: 0.05,
            locus: None,
        }
    }

    fn with_locus(mut m: Measured, points: &[StressPoint]) -> Measured {
        let line = fit_locus(m.pre_shear, points, LocusFit::ShearPointsOnly).unwrap();
        let mohr = evaluate_locus_keeping_defined(m.pre_shear, points, LocusFit::ShearPointsOnly, Some(600.0)).map_err(|e| match e {
            evaluation::LocusError::PreShearAboveLocus { sigma_pre_pa, tau_pre_pa, tau_locus_pa, .. } => no_circle(sigma_pre_pa, tau_pre_pa, tau_locus_pa),
            other => panic!("{other}"),
        });
        m.locus = Some(Locus { line, mohr, dilatancy_angle_deg: 5.0, shear_points_failed: 3 });
        m
    }

    fn on_line(phi_deg: f64, c: f64, sigma_pre: f64) -> Vec<StressPoint> {
        [0.4, 0.6, 0.8].iter().map(|f| StressPoint::new(f * sigma_pre, c + f * sigma_pre * phi_deg.to_radians().tan())).collect()
    }

    #[test]
    fn one_table_names_the_specs_and_the_output_in_one_order() {
        let rig = RingShearRig { cfg: RingShearConfig::from_table(&toml::toml! { type = "ring_shear" }).unwrap() };
        let specs: Vec<String> = rig.response_specs().into_iter().map(|s| s.name).collect();
        assert_eq!(specs, NAMES);
        let full = with_locus(measured(2000.0, 1300.0), &on_line(30.0, 300.0, 2000.0)).output();
        let names: Vec<&str> = full.responses.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(names, NAMES);
        for (r, spec) in full.responses.iter().zip(rig.response_specs()) {
            assert_eq!(r.unit, spec.unit, "{}", r.name);
        }
        assert!(full.undefined.is_empty() && full.responses.iter().all(|r| r.value.is_finite()), "{full:?}");
        // Without the locus: the responses the critical-state run measures, in the same order.
        let short = measured(2000.0, 1500.0).output();
        let names: Vec<&str> = short.responses.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "phi_crit_deg",
                "tau_preshear_pa",
                "bulk_density_kg_m3",
                "solid_fraction",
                "sigma_held_pa",
                "servo_error",
                "bed_weight_ratio",
                "inertial_number",
                "particle_count",
                "max_overlap_fraction",
                "preshear_converged",
                "preshear_travel_d"
            ]
        );
        assert_eq!(short.response("phi_crit_deg"), Some(evaluation::critical_state_angle_deg(1500.0, 2000.0)));
        assert_eq!(short.response("particle_count"), Some(1400.0));
    }

    #[test]
    fn a_circle_in_tension_leaves_phi_e_undefined_and_keeps_the_rest() {
        // High cohesion at a low pre-shear stress (the thesis's gamma = 0.5 J/m^2 at 0.4 kPa).
        let m = with_locus(measured(400.0, 500.0), &on_line(35.0, 300.0, 400.0));
        let out = m.output();
        assert!(out.response("phi_e_deg").unwrap().is_nan());
        let reason = out.undefined_reason("phi_e_deg").unwrap();
        assert!(reason.contains("tension") && reason.contains("phi_e is undefined"), "{reason}");
        assert_eq!(out.undefined.len(), 1, "{:?}", out.undefined);
        for name in ["phi_inc_deg", "cohesion_pa", "phi_crit_deg", "sigma_1_pa", "f_c_pa", "ff_c", "phi_sf_deg"] {
            assert!(out.response(name).unwrap().is_finite(), "{name}");
        }
        assert!((out.response("phi_inc_deg").unwrap() - 35.0).abs() < 1e-9);
        assert!((out.response("cohesion_pa").unwrap() - 300.0).abs() < 1e-9);
        // results.json writes the undefined value as null beside its reason.
        let json = serde_json::to_value(&out).unwrap();
        let phi_e = json["responses"].as_array().unwrap().iter().find(|r| r["name"] == "phi_e_deg").unwrap();
        assert!(phi_e["value"].is_null());
        assert_eq!(json["undefined"]["phi_e_deg"], reason);
    }

    #[test]
    fn without_a_consolidation_circle_f_c_still_comes_from_the_line() {
        // A cohesionless bed whose pre-shear point lies above the extended locus.
        let m = with_locus(measured(2000.0, 1400.0), &on_line(30.0, 0.0, 2000.0));
        let out = m.output();
        let l = m.locus.as_ref().unwrap();
        assert!(l.mohr.is_err());
        assert_eq!(out.undefined.keys().map(String::as_str).collect::<Vec<_>>(), ["ff_c", "phi_e_deg", "sigma_1_pa"]);
        assert!(out.undefined_reason("sigma_1_pa").unwrap().contains("above the extended yield locus"));
        assert_eq!(out.response("f_c_pa"), Some(evaluation::unconfined_yield_strength_of_line(&l.line)));
        assert_eq!(out.response("phi_sf_deg"), Some(evaluation::steady_state_flow_angle_deg(m.pre_shear)));
    }

    #[test]
    fn phi_sf_comes_from_the_locus_evaluation() {
        let m = with_locus(measured(2000.0, 1400.0), &on_line(30.0, 500.0, 2000.0));
        let out = m.output();
        let e = &m.locus.as_ref().unwrap().mohr.as_ref().unwrap().evaluation;
        assert_eq!(out.response("phi_sf_deg"), Some(e.phi_sf_deg));
        // The pre-shear point's angle through the origin, which with the pre-shear at sigma_end is
        // Eq. 2.1's phi_crit, and neither the locus slope nor phi_e of a cohesive locus.
        assert!((e.phi_sf_deg - 0.7f64.atan().to_degrees()).abs() < 1e-12);
        assert_eq!(out.response("phi_crit_deg"), Some(evaluation::critical_state_angle_deg(1400.0, 2000.0)));
        assert!(e.phi_sf_deg - out.response("phi_inc_deg").unwrap() > 4.0);
        assert!(out.response("phi_e_deg").unwrap() - e.phi_sf_deg > 4.0);
    }

    #[test]
    fn an_unconverged_pre_shear_is_a_warning_naming_the_fix() {
        let w = preshear_warning(false, 2.5, 1.0, 0.05).unwrap();
        assert!(w.contains("preshear_converged = 0") && w.contains("2.5 d") && w.contains("5%") && w.contains("preshear_max_travel_d"), "{w}");
        assert_eq!(preshear_warning(true, 12.0, 3.0, 0.05), None);
        let mut m = measured(2000.0, 1500.0);
        m.preshear_converged = true;
        assert_eq!(m.output().response("preshear_converged"), Some(1.0));
    }
}
