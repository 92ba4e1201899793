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
//!    Why the wait matters (measured, `standard`, JKR gamma 0.1 J/m^2, mu 0.4, 2 kPa, seeds 1
//!    and 3, 24 d of pre-shear, `examples/ring_shear_long_preshear.toml`): the loose fill (solid fraction 0.47) compacts under shear and
//!    tau rises from 1,850 Pa at 6 d to a plateau of 2,100-2,240 Pa, where section 5.2's rule
//!    first holds at 11 and 10 d; phi_crit is 47.1 and 47.3 deg at 24 d against 42.7 and
//!    43.3 deg after the fixed 6 d, and shear points started from the 6 d state had not
//!    failed within their 2 d (no drop after the maximum).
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
use demcal_core::rig::{ResponseSpec, Rig, RigContext, RigOutput, TimeSeries};
use demcal_core::simulation::Simulation;
use evaluation::{LocusFit, StressPoint};
use rayon::prelude::*;

/// Window of the servo's held value, in mean diameters of wall travel.
const SERVO_WINDOW_D: f64 = 1.5;

pub struct RingShearRig {
    cfg: RingShearConfig,
}

fn rig_error(e: impl std::fmt::Display) -> CoreError {
    CoreError::Rig { rig: "ring_shear".into(), message: e.to_string() }
}

const RESPONSES: &[(&str, &str, &str)] = &[
    ("phi_inc_deg", "deg", "incipient yield angle (slope of the linearized locus)"),
    ("cohesion_pa", "Pa", "bulk cohesion (intercept of the locus)"),
    ("cohesion_star", "-", "c / E'"),
    ("phi_crit_deg", "deg", "critical state angle atan(tau_ss / sigma_end) (Eq. 2.1)"),
    ("tau_preshear_pa", "Pa", "steady-state shear stress of the pre-shear"),
    ("sigma_1_pa", "Pa", "major consolidation stress"),
    ("f_c_pa", "Pa", "unconfined yield strength"),
    ("ff_c", "-", "flow function sigma_1 / f_c"),
    ("phi_e_deg", "deg", "effective angle of internal friction"),
    ("phi_sf_deg", "deg", "angle at steady-state flow"),
    ("locus_r_squared", "-", "R^2 of the locus fit"),
    ("bulk_density_kg_m3", "kg/m^3", "bulk density after consolidation"),
    ("solid_fraction", "-", "solid fraction after consolidation"),
    ("dilatancy_angle_deg", "deg", "psi_max from the top plate's rise in the first shear (Bolton, Eq. 6.4)"),
    ("sigma_held_pa", "Pa", "window mean of the normal stress the servo held over the pre-shear"),
    ("servo_error", "-", "largest relative deviation of the window mean from sigma_end over the pre-shear"),
    ("bed_weight_ratio", "-", "bed weight over the plate area relative to sigma_end"),
    ("inertial_number", "-", "(v / H) d / sqrt(sigma_min / rho) at the lowest locus stress"),
    ("particle_count", "-", "number of particles"),
    ("preshear_converged", "-", "1 if the pre-shear reached steady state within the tolerance"),
    ("preshear_travel_d", "d", "wall travel of the pre-shear, in mean diameters"),
    ("shear_points_failed", "-", "number of shear points whose smoothed series peaked and then dropped (failure)"),
];

impl Rig for RingShearRig {
    fn response_specs(&self) -> Vec<ResponseSpec> {
        RESPONSES.iter().map(|(n, u, d)| ResponseSpec { name: n.to_string(), unit: u.to_string(), description: d.to_string() }).collect()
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
        let mut cell = Cell::fill(cfg, ctx.registry, ctx.threads)?;
        stage("filled", &cell.sim);
        let dims = cell.dims.clone();
        if !cfg.protocol.gravity_during_shear {
            cell.sim.state.settings.gravity = Vec3::zeros();
        }
        ctx.report(0.15, "consolidating");
        cell.consolidate(cfg, sigma_end)?;
        stage("consolidated", &cell.sim);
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
        let phi_crit = evaluation::critical_state_angle_deg(steady.mean, sigma_end);
        let e_star = cfg.particles.effective_modulus_pa;
        let lowest = cfg.protocol.locus_fractions.iter().cloned().fold(1.0, f64::min) * sigma_end;
        let inertial = dims.wall_speed / dims.separation * dims.d / (lowest / cfg.particles.density_kg_m3).sqrt();
        let mut series = vec![series_of("preshear_tau", &pre, |s| s.tau_pa), series_of("preshear_sigma", &pre, |s| s.sigma_pa)];
        if !cfg.protocol.yield_locus {
            let mut out = RigOutput::default();
            out.push("phi_crit_deg", "deg", phi_crit);
            out.push("tau_preshear_pa", "Pa", steady.mean);
            out.push("bulk_density_kg_m3", "kg/m^3", bulk_density);
            out.push("solid_fraction", "-", solid_fraction);
            out.push("sigma_held_pa", "Pa", sigma_held);
            out.push("servo_error", "-", servo_error);
            out.push("bed_weight_ratio", "-", bed_weight_ratio);
            out.push("inertial_number", "-", inertial);
            out.push("particle_count", "-", cell.sim.particles().len() as f64);
            out.push("preshear_converged", "-", if steady.converged { 1.0 } else { 0.0 });
            out.push("preshear_travel_d", "d", preshear_travel_d);
            out.series = series;
            out.details =
                serde_json::json!({ "profile": cfg.profile, "dimensions_m": dims, "stress_measured_on": "top plate", "effective_modulus_pa": e_star });
            ctx.report(1.0, "done");
            return Ok(out);
        }
        // Shear points from the one pre-sheared state, in parallel.
        let state = cell.sim.snapshot();
        let fractions = cfg.protocol.locus_fractions.clone();
        let registry = ctx.registry;
        let run_point = |f: f64| -> Result<(f64, Vec<Sample>)> {
            let mut sim = Simulation::from_state(state.clone(), registry)?;
            sim.set_threads(1)?;
            let mut c = Cell { sim, dims: dims.clone(), area: cell.area };
            c.consolidate(cfg, f * sigma_end)?;
            let failed = |s: &[Sample]| {
                let (x, tau): (Vec<f64>, Vec<f64>) = s.iter().map(|s| (s.travel_m, s.tau_pa)).unzip();
                evaluation::failure_peak(&x, &tau, dims.window_travel, cfg.protocol.peak_drop_fraction).is_ok_and(|p| p.dropped)
            };
            let samples = shear_until(&mut c, cfg, dims.shear_travel, dims.shear_max_travel, failed, |_| {})?;
            Ok((f, samples))
        };
        ctx.report(0.6, "shear points");
        let pool = rayon::ThreadPoolBuilder::new().num_threads(ctx.threads.max(1)).build().map_err(rig_error)?;
        let results: Vec<Result<(f64, Vec<Sample>)>> = pool.install(|| fractions.par_iter().map(|&f| run_point(f)).collect());
        stage("shear points", &cell.sim);
        let mut points = Vec::new();
        let mut point_details = Vec::new();
        let mut dilatancy = f64::NAN;
        let mut failed_points = 0;
        for r in results {
            let (f, samples) = r?;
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
        let pre_point = StressPoint { sigma_pa: sigma_end, tau_pa: steady.mean };
        let fit = if cfg.protocol.locus_fit == "with_preshear" { LocusFit::WithPreShear } else { LocusFit::ShearPointsOnly };
        // A cohesionless bed's pre-shear point may lie above the extended locus (no tangent
        // circle): then phi_inc and c come from the line alone and the Mohr quantities are NaN.
        let (eval, mohr_note) = match evaluation::evaluate_locus(pre_point, &points, fit, Some(bulk_density)) {
            Ok(e) => (Some(e), None),
            Err(e @ evaluation::LocusError::PreShearAboveLocus { .. }) => (None, Some(e.to_string())),
            Err(e) => return Err(rig_error(e)),
        };
        let line = evaluation::fit_locus(pre_point, &points, fit).map_err(rig_error)?;
        if let Some(dir) = &ctx.output_dir {
            if let (true, Some(eval)) = (cfg.output.plot, &eval) {
                evaluation::write_locus_svg(&dir.join("yield_locus.svg"), pre_point, &points, eval)?;
            }
        }
        let mut out = RigOutput::default();
        let mohr = |f: fn(&evaluation::LocusEvaluation) -> f64| eval.as_ref().map(f).unwrap_or(f64::NAN);
        let values = [
            line.phi_deg,
            line.intercept_pa,
            line.intercept_pa / e_star,
            phi_crit,
            steady.mean,
            mohr(|e| e.sigma_1_pa),
            mohr(|e| e.f_c_pa),
            mohr(|e| e.ff_c),
            mohr(|e| e.phi_e_deg),
            evaluation::critical_state_angle_deg(steady.mean, sigma_end),
            line.r_squared,
            bulk_density,
            solid_fraction,
            dilatancy,
            sigma_held,
            servo_error,
            bed_weight_ratio,
            inertial,
            cell.sim.particles().len() as f64,
            if steady.converged { 1.0 } else { 0.0 },
            preshear_travel_d,
            failed_points as f64,
        ];
        for ((name, unit, _), v) in RESPONSES.iter().zip(values) {
            out.push(name, unit, v);
        }
        out.series = series;
        out.details = serde_json::json!({
            "profile": cfg.profile, "dimensions_m": dims, "shear_points": point_details,
            "locus": eval, "effective_modulus_pa": e_star, "flow_class": eval.as_ref().map(|e| e.flow_class.to_string()),
            "mohr_note": mohr_note,
            "stress_measured_on": "top plate",
        });
        ctx.report(1.0, "done");
        Ok(out)
    }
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
        params: &[],
        builder: StaticBuilder::Rig(build),
    }
}
