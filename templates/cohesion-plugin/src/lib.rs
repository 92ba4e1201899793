//! `square_well`: a cohesion law for demcal, written against the C interface
//! `demcal-plugin-abi` only, built as a `cdylib` and loaded at run time.
//!
//! The law: Hertz repulsion `(4/3) E' sqrt(R*) delta^(3/2)` for overlaps `delta > 0`, plus a
//! constant attraction `-F_w` (`well_force_n`) whenever `delta > -w` (`well_width_m`): a square
//! well of depth `F_w w` in energy. Its pull-off force is `F_w`; the contact ends at the gap `w`.
//!
//! What a law must provide (see the crate docs of `demcal-plugin-abi`):
//! 1. the exported `static` header `demcal_plugin_header` (magic, interface version, struct
//!    sizes), read by demcal before anything is called;
//! 2. the exported function `demcal_plugin_declare` returning a `static` declaration: the
//!    plugin's name and version, its laws (name, parameters, `max_gap` and `compute`), and
//!    `last_error`;
//! 3. law functions that are pure, thread-safe and never unwind (panics are caught here).

use demcal_plugin_abi::*;
use std::cell::RefCell;
use std::panic::{catch_unwind, AssertUnwindSafe};

/// Read by the host before anything else: must be exactly this.
#[no_mangle]
#[allow(non_upper_case_globals)]
pub static demcal_plugin_header: PluginHeader = PluginHeader::current();

// ---- The law itself: plain Rust, easy to test on its own. ----

/// The outputs of the law for one contact.
pub fn square_well(overlap: f64, r_star: f64, e_star: f64, well_force: f64, well_width: f64) -> NormalOutput {
    if overlap <= -well_width {
        return NormalOutput::default(); // in_contact = 0: not in contact
    }
    let (hertz, a, energy_hertz) = if overlap > 0.0 {
        let a = (r_star * overlap).sqrt();
        (4.0 / 3.0 * e_star * a * overlap, a, 8.0 / 15.0 * e_star * r_star.sqrt() * overlap.powf(2.5))
    } else {
        (0.0, 0.0, 0.0)
    };
    NormalOutput {
        force: hertz - well_force,
        contact_radius: a,
        stiffness: 2.0 * e_star * a,
        pull_off: well_force,
        // Measured from the separated state (zero at the edge of the well).
        energy: energy_hertz - well_force * (overlap + well_width),
        in_contact: 1,
        reserved: 0,
    }
}

// ---- Its declaration: parameters in the order `compute` receives them. ----

static PARAMS: [ParamDecl; 2] = [
    ParamDecl {
        name: c"well_force_n".as_ptr(),
        unit: c"N".as_ptr(),
        description: c"constant attraction F_w inside the well (the pull-off force)".as_ptr(),
        min: 0.0,
        max: f64::INFINITY,
        min_inclusive: 1,
        max_inclusive: 0,
        has_default: 0, // required
        reserved: 0,
        default_value: 0.0,
    },
    ParamDecl {
        name: c"well_width_m".as_ptr(),
        unit: c"m".as_ptr(),
        description: c"gap w out to which the attraction acts".as_ptr(),
        min: 0.0,
        max: f64::INFINITY,
        min_inclusive: 1,
        max_inclusive: 0,
        has_default: 1,
        reserved: 0,
        default_value: 1e-8,
    },
];

static LAWS: [NormalLawDecl; 1] = [NormalLawDecl {
    name: c"square_well".as_ptr(),
    description: c"square-well cohesion: Hertz plus a constant attraction F_w out to the gap w (external plugin)".as_ptr(),
    params: PARAMS.as_ptr(),
    n_params: 2,
    cohesive: 1,
    reserved: 0,
    max_gap: Some(max_gap),
    compute: Some(compute),
}];

static DECLARATION: PluginDeclaration = PluginDeclaration {
    plugin_name: c"square-well-cohesion".as_ptr(),
    plugin_version: c"0.1.0".as_ptr(),
    normal_laws: LAWS.as_ptr(),
    n_normal_laws: 1,
    // No pair law (a whole law for one combination of parts; see the guide's section on them).
    pair_laws: std::ptr::null(),
    n_pair_laws: 0,
    last_error: Some(last_error),
};

#[no_mangle]
pub extern "C" fn demcal_plugin_declare() -> *const PluginDeclaration {
    &DECLARATION
}

// ---- Plumbing: errors, panics, reading the arrays. Keep as is. ----

thread_local! {
    static LAST_ERROR: RefCell<String> = const { RefCell::new(String::new()) };
}

unsafe extern "C" fn last_error(buf: *mut u8, capacity: usize) -> usize {
    LAST_ERROR.with(|e| {
        let e = e.borrow();
        let n = e.len().min(capacity);
        if !buf.is_null() && n > 0 {
            // SAFETY: the host passes a buffer of `capacity` bytes.
            unsafe { std::ptr::copy_nonoverlapping(e.as_ptr(), buf, n) };
        }
        e.len()
    })
}

/// Runs `f` without ever unwinding into the host.
fn guarded(f: impl FnOnce() -> Result<(), String>) -> i32 {
    let (code, msg) = match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(())) => return STATUS_OK,
        Ok(Err(msg)) => (STATUS_INVALID, msg),
        Err(p) => (STATUS_PANIC, p.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| p.downcast_ref::<String>().cloned()).unwrap_or_default()),
    };
    LAST_ERROR.with(|e| *e.borrow_mut() = format!("square_well: {msg}"));
    code
}

unsafe fn params<'a>(p: *const f64, n: usize) -> Result<&'a [f64], String> {
    if p.is_null() || n != PARAMS.len() {
        return Err(format!("takes {} parameters, got {n}", PARAMS.len()));
    }
    // SAFETY: the host passes `n` values.
    Ok(unsafe { std::slice::from_raw_parts(p, n) })
}

unsafe extern "C" fn max_gap(p: *const f64, n: usize, _e_star: f64, _r_star: f64, out: *mut f64) -> i32 {
    guarded(|| {
        let v = unsafe { params(p, n)? };
        if out.is_null() {
            return Err("null output".into());
        }
        unsafe { *out = v[1] };
        Ok(())
    })
}

unsafe extern "C" fn compute(p: *const f64, n_params: usize, inputs: *const NormalInput, outputs: *mut NormalOutput, n: usize) -> i32 {
    guarded(|| {
        let v = unsafe { params(p, n_params)? };
        if n == 0 {
            return Ok(());
        }
        if inputs.is_null() || outputs.is_null() {
            return Err("null input or output array".into());
        }
        // SAFETY: the host passes `n` inputs and room for `n` outputs.
        let (ins, outs) = unsafe { (std::slice::from_raw_parts(inputs, n), std::slice::from_raw_parts_mut(outputs, n)) };
        for (i, o) in ins.iter().zip(outs.iter_mut()) {
            *o = square_well(i.overlap, i.r_star, i.e_star, v[0], v[1]);
        }
        Ok(())
    })
}
