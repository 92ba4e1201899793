//! For plugin libraries written in Rust: a [`ContactLaw`] of the library's own (its parts
//! composed as a fused kernel, say) behind the pair-law functions of the C interface.
//!
//! Only the C types of [`abi`] cross the boundary. These functions turn them into the engine's
//! types inside the library, where the law runs the engine's pair loop
//! ([`ContactLaw::evaluate_pairs`]) as a built-in law does: the same code, so the same numbers
//! and the same speed, at the cost of one C call per run of pairs. The library wraps each in an
//! `extern "C"` function that catches panics (see `demcal-dmt-dynamic`).

use super::abi;
use crate::contact::batch::{ForceSums, PairBatch, PairBody, PairPoint, PairResults, PeriodicImages};
use crate::contact::{ContactKinematics, ContactLaw, ContactOutput};
use crate::domain::Domain;
use crate::material::PairProperties;
use crate::math::Vec3;

// The C structs the host's arrays are read as: the same sizes, alignments and field offsets as
// the engine's own, so the arrays cross as they are, without a copy.
const _: () = {
    use std::mem::{align_of, offset_of, size_of};
    assert!(size_of::<Vec3>() == 24 && align_of::<Vec3>() == 8);
    assert!(size_of::<PairPoint>() == size_of::<abi::PairPoint>() && align_of::<PairPoint>() == align_of::<abi::PairPoint>());
    assert!(offset_of!(PairPoint, position) == offset_of!(abi::PairPoint, position));
    assert!(offset_of!(PairPoint, radius) == offset_of!(abi::PairPoint, radius));
    assert!(size_of::<PairBody>() == size_of::<abi::PairBody>() && align_of::<PairBody>() == align_of::<abi::PairBody>());
    assert!(offset_of!(PairBody, velocity) == offset_of!(abi::PairBody, velocity));
    assert!(offset_of!(PairBody, radius) == offset_of!(abi::PairBody, radius));
    assert!(offset_of!(PairBody, angular_velocity) == offset_of!(abi::PairBody, angular_velocity));
    assert!(offset_of!(PairBody, mass) == offset_of!(abi::PairBody, mass));
    assert!(size_of::<ContactOutput>() == size_of::<abi::ContactOutput>() && align_of::<ContactOutput>() == align_of::<abi::ContactOutput>());
    assert!(offset_of!(ContactOutput, force_i) == offset_of!(abi::ContactOutput, force_i));
    assert!(offset_of!(ContactOutput, torque_i) == offset_of!(abi::ContactOutput, torque_i));
    assert!(offset_of!(ContactOutput, torque_j) == offset_of!(abi::ContactOutput, torque_j));
    assert!(offset_of!(ContactOutput, normal_force) == offset_of!(abi::ContactOutput, normal_force));
};

fn v(a: [f64; 3]) -> Vec3 {
    Vec3::new(a[0], a[1], a[2])
}
fn c(v: &Vec3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

pub fn properties_to_c(p: &PairProperties) -> abi::PairProperties {
    abi::PairProperties {
        e_star: p.e_star,
        g_star: p.g_star,
        restitution: p.restitution,
        sliding_friction: p.sliding_friction,
        rolling_friction: p.rolling_friction,
        derived: p.derived,
    }
}

pub fn properties_from_c(p: &abi::PairProperties) -> PairProperties {
    PairProperties {
        e_star: p.e_star,
        g_star: p.g_star,
        restitution: p.restitution,
        sliding_friction: p.sliding_friction,
        rolling_friction: p.rolling_friction,
        derived: p.derived,
    }
}

pub fn kinematics_to_c(k: &ContactKinematics) -> abi::Kinematics {
    abi::Kinematics {
        normal: c(&k.normal),
        overlap: k.overlap,
        r_star: k.r_star,
        m_star: k.m_star,
        radius_i: k.radius_i,
        radius_j: k.radius_j,
        lever_i: k.lever_i,
        lever_j: k.lever_j,
        v_n: k.v_n,
        v_t: c(&k.v_t),
        omega_i: c(&k.omega_i),
        omega_j: c(&k.omega_j),
        mass_i: k.mass_i,
        mass_j: k.mass_j,
        dt: k.dt,
    }
}

pub fn kinematics_from_c(k: &abi::Kinematics) -> ContactKinematics {
    ContactKinematics {
        normal: v(k.normal),
        overlap: k.overlap,
        r_star: k.r_star,
        m_star: k.m_star,
        radius_i: k.radius_i,
        radius_j: k.radius_j,
        lever_i: k.lever_i,
        lever_j: k.lever_j,
        v_n: k.v_n,
        v_t: v(k.v_t),
        omega_i: v(k.omega_i),
        omega_j: v(k.omega_j),
        mass_i: k.mass_i,
        mass_j: k.mass_j,
        dt: k.dt,
    }
}

pub fn output_to_c(o: &ContactOutput) -> abi::ContactOutput {
    abi::ContactOutput { force_i: c(&o.force_i), torque_i: c(&o.torque_i), torque_j: c(&o.torque_j), normal_force: o.normal_force }
}

pub fn output_from_c(o: &abi::ContactOutput) -> ContactOutput {
    ContactOutput { force_i: v(o.force_i), torque_i: v(o.torque_i), torque_j: v(o.torque_j), normal_force: o.normal_force }
}

fn aligned<T>(p: *const T, what: &str) -> Result<(), String> {
    if p.is_null() || !p.is_aligned() {
        return Err(format!("{what} is null or not aligned to {} bytes", std::mem::align_of::<T>()));
    }
    Ok(())
}

/// Runs `law` over the pairs of `run` (see [`abi::PairRun`]).
///
/// # Safety
/// `run` points to a [`abi::PairRun`] whose arrays are what it says (the host's contract); they
/// are checked for null and alignment, and the particle indices of the pairs for range as the
/// loop reads them (a panic then).
pub unsafe fn evaluate_run<L: ContactLaw + ?Sized>(law: &L, run: *const abi::PairRun) -> Result<(), String> {
    let run = unsafe { run.as_ref() }.ok_or("the run is a null pointer")?;
    let (np, n) = (run.n_particles, run.n_pairs);
    if n == 0 {
        return Ok(());
    }
    if run.stride < law.history_len() {
        return Err(format!("a history stride of {} for a law of {} slots", run.stride, law.history_len()));
    }
    aligned(run.points, "points")?;
    aligned(run.bodies, "bodies")?;
    aligned(run.pairs, "pairs")?;
    aligned(run.active, "active")?;
    if run.stride > 0 {
        aligned(run.history, "history")?;
    }
    // SAFETY: the host's contract, checked above for null and alignment.
    let (points, bodies, pairs) = unsafe {
        (
            std::slice::from_raw_parts(run.points as *const PairPoint, np),
            std::slice::from_raw_parts(run.bodies as *const PairBody, np),
            std::slice::from_raw_parts(run.pairs, n),
        )
    };
    // A pair's particle indices are checked where the loop reads them (an index out of range
    // panics, and the library's wrapper reports the panic).
    let history: &mut [f64] = if run.stride == 0 { &mut [] } else { unsafe { std::slice::from_raw_parts_mut(run.history, n * run.stride) } };
    // The host writes 0 or 1 only, and so does the engine's loop.
    let active = unsafe { std::slice::from_raw_parts_mut(run.active as *mut bool, n) };
    let outputs = if run.outputs.is_null() {
        None
    } else {
        aligned(run.outputs, "outputs")?;
        Some(unsafe { std::slice::from_raw_parts_mut(run.outputs as *mut ContactOutput, n) })
    };
    let sums = match (run.force.is_null(), run.torque.is_null()) {
        (true, true) => None,
        (false, false) => {
            aligned(run.force, "force sums")?;
            aligned(run.torque, "torque sums")?;
            // SAFETY: the host gives each run at a time particles of its own (abi::PairRun).
            Some(unsafe { ForceSums::shared(run.force as *mut Vec3, run.torque as *mut Vec3, np) })
        }
        _ => return Err("force and torque sums must both be given or both be null".into()),
    };
    let periodic = run.periodic.map(|p| p != 0);
    let images = PeriodicImages::new(&Domain::new(Vec3::zeros(), v(run.box_length), periodic));
    let properties = properties_from_c(&run.properties);
    let batch = PairBatch { points, bodies, pairs, images: &images, gap_bound: run.gap_bound, properties: &properties, dt: run.dt };
    let mut results =
        PairResults { history, stride: run.stride, outputs, active, inactive_history_is_zero: run.inactive_history_is_zero != 0, sums, clearances: None };
    law.evaluate_pairs(&batch, &mut results);
    Ok(())
}

/// One contact through `law` (see [`abi::ContactFn`]).
///
/// # Safety
/// The pointers are valid for what [`abi::ContactFn`] says.
pub unsafe fn evaluate_contact<L: ContactLaw + ?Sized>(
    law: &L,
    kin: *const abi::Kinematics,
    properties: *const abi::PairProperties,
    history: *mut f64,
    n_history: usize,
    out: *mut abi::ContactOutput,
    in_contact: *mut u32,
) -> Result<(), String> {
    let (Some(kin), Some(properties)) = (unsafe { kin.as_ref() }, unsafe { properties.as_ref() }) else {
        return Err("null kinematics or properties".into());
    };
    if out.is_null() || in_contact.is_null() || (n_history > 0 && history.is_null()) {
        return Err("null output, flag or history".into());
    }
    if n_history < law.history_len() {
        return Err(format!("{n_history} history slots for a law of {}", law.history_len()));
    }
    let h: &mut [f64] = if n_history == 0 { &mut [] } else { unsafe { std::slice::from_raw_parts_mut(history, n_history) } };
    let result = law.evaluate(&kinematics_from_c(kin), &properties_from_c(properties), h);
    unsafe {
        *in_contact = result.is_some() as u32;
        if let Some(o) = result {
            *out = output_to_c(&o);
        }
    }
    Ok(())
}

/// The elastic energy of one contact through `law` (see [`abi::EnergyFn`]).
///
/// # Safety
/// The pointers are valid for what [`abi::EnergyFn`] says.
pub unsafe fn elastic_energy<L: ContactLaw + ?Sized>(
    law: &L,
    kin: *const abi::Kinematics,
    properties: *const abi::PairProperties,
    history: *const f64,
    n_history: usize,
    energy: *mut f64,
) -> Result<(), String> {
    let (Some(kin), Some(properties)) = (unsafe { kin.as_ref() }, unsafe { properties.as_ref() }) else {
        return Err("null kinematics or properties".into());
    };
    if energy.is_null() || (n_history > 0 && history.is_null()) {
        return Err("null energy or history".into());
    }
    let h: &[f64] = if n_history == 0 { &[] } else { unsafe { std::slice::from_raw_parts(history, n_history) } };
    unsafe { *energy = law.elastic_energy(&kinematics_from_c(kin), &properties_from_c(properties), h) };
    Ok(())
}
