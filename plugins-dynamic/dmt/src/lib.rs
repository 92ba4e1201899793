//! `dmt_dynamic`: the DMT cohesive normal law as a library demcal loads at run time
//! (`--plugin PATH`, or `demcal_core::dynamic::load_library`). The math is [`law`], the same
//! source file the built-in `dmt` compiles, so both give bit-identical results.
//!
//! Parameters, in this order: `surface_energy_j_m2` (gamma of Eq. 4.1; W = 2 gamma, pull-off
//! 4 pi gamma R*) and `cutoff_gap_m` (gap out to which the attraction acts).
//!
//! Two laws cross the interface:
//! - the normal law `dmt_dynamic`, which demcal composes with any of its damping, tangential
//!   and rolling parts (one C call per run of contacts in the staged pair loop);
//! - with the default feature `pair-law`, the pair law `dmt_dynamic+tsuji+mindlin`
//!   ([`pair_law`]): this DMT with demcal's Tsuji and Mindlin parts composed inside the library
//!   as a fused kernel, which demcal picks for a contact naming exactly those parts and calls
//!   once per run of listed pairs. Its parameters are the normal law's (Tsuji and Mindlin have
//!   none).
//!
//! Features for the host's tests, each a build a correct host must refuse: `wrong-abi-version`
//! (declares interface version + 1), `wrong-layout` (declares a larger input struct),
//! `no-entry-point` (exports the header but not the entry point).

pub mod law;
#[cfg(feature = "pair-law")]
pub mod pair_law;

use demcal_plugin_abi::*;
use std::cell::RefCell;
use std::panic::{catch_unwind, AssertUnwindSafe};

#[cfg(not(any(feature = "wrong-abi-version", feature = "wrong-layout")))]
const HEADER: PluginHeader = PluginHeader::current();
#[cfg(feature = "wrong-abi-version")]
const HEADER: PluginHeader = PluginHeader { interface_version: INTERFACE_VERSION + 1, ..PluginHeader::current() };
#[cfg(all(feature = "wrong-layout", not(feature = "wrong-abi-version")))]
const HEADER: PluginHeader = PluginHeader { layout: Layout { input_size: LAYOUT.input_size + 8, ..LAYOUT }, ..PluginHeader::current() };

/// Read by the host before anything is called.
#[no_mangle]
#[allow(non_upper_case_globals)]
pub static demcal_plugin_header: PluginHeader = HEADER;

const PARAMS: [ParamDecl; 2] = [
    ParamDecl {
        name: c"surface_energy_j_m2".as_ptr(),
        unit: c"J/m^2".as_ptr(),
        description: c"surface energy gamma of Eq. 4.1 (work of adhesion W = 2 gamma; pull-off 4 pi gamma R*)".as_ptr(),
        min: 0.0,
        max: f64::INFINITY,
        min_inclusive: 1,
        max_inclusive: 0,
        has_default: 0,
        reserved: 0,
        default_value: 0.0,
    },
    ParamDecl {
        name: c"cutoff_gap_m".as_ptr(),
        unit: c"m".as_ptr(),
        description: c"gap out to which the constant DMT attraction acts".as_ptr(),
        min: 0.0,
        max: f64::INFINITY,
        min_inclusive: 1,
        max_inclusive: 0,
        has_default: 1,
        reserved: 0,
        default_value: 1e-9,
    },
];

static PARAM_DECLS: [ParamDecl; 2] = PARAMS;

static LAWS: [NormalLawDecl; 1] = [NormalLawDecl {
    name: c"dmt_dynamic".as_ptr(),
    description: c"DMT: Hertz minus the constant pull-off 4 pi gamma R* out to a cut-off gap (loaded at run time)".as_ptr(),
    params: PARAM_DECLS.as_ptr(),
    n_params: 2,
    cohesive: 1,
    reserved: 0,
    max_gap: Some(dmt_max_gap),
    compute: Some(dmt_compute),
}];

#[cfg(feature = "pair-law")]
static PAIR_LAWS: [PairLawDecl; 1] = [pair_law::DECLARATION];
#[cfg(feature = "pair-law")]
const N_PAIR_LAWS: usize = 1;
#[cfg(not(feature = "pair-law"))]
static PAIR_LAWS: [PairLawDecl; 0] = [];
#[cfg(not(feature = "pair-law"))]
const N_PAIR_LAWS: usize = 0;

static DECLARATION: PluginDeclaration = PluginDeclaration {
    plugin_name: c"demcal-dmt-dynamic".as_ptr(),
    plugin_version: c"0.2.0".as_ptr(),
    normal_laws: LAWS.as_ptr(),
    n_normal_laws: 1,
    pair_laws: PAIR_LAWS.as_ptr(),
    n_pair_laws: N_PAIR_LAWS,
    last_error: Some(last_error),
};

/// The entry point (absent in the `no-entry-point` test build).
#[cfg(not(feature = "no-entry-point"))]
#[no_mangle]
pub extern "C" fn demcal_plugin_declare() -> *const PluginDeclaration {
    &DECLARATION
}

thread_local! {
    static LAST_ERROR: RefCell<String> = const { RefCell::new(String::new()) };
}

fn set_error(msg: String) {
    LAST_ERROR.with(|e| *e.borrow_mut() = msg);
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

/// Runs `f`, turning a panic into [`STATUS_PANIC`] with its message (never unwinds into the host).
pub(crate) fn guarded(f: impl FnOnce() -> Result<(), String>) -> i32 {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(())) => STATUS_OK,
        Ok(Err(msg)) => {
            set_error(msg);
            STATUS_INVALID
        }
        Err(payload) => {
            let msg = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            set_error(format!("dmt_dynamic panicked: {msg}"));
            STATUS_PANIC
        }
    }
}

/// Reads the two parameters.
pub(crate) unsafe fn params(p: *const f64, n: usize) -> Result<(f64, f64), String> {
    if p.is_null() || n != 2 {
        return Err(format!("dmt_dynamic takes 2 parameters, got {n}"));
    }
    // SAFETY: the host passes `n` values.
    let s = unsafe { std::slice::from_raw_parts(p, n) };
    Ok((s[0], s[1]))
}

unsafe extern "C" fn dmt_max_gap(p: *const f64, n: usize, _e_star: f64, _r_star: f64, out: *mut f64) -> i32 {
    guarded(|| {
        let (_, cutoff) = unsafe { params(p, n)? };
        if out.is_null() {
            return Err("null output".into());
        }
        unsafe { *out = cutoff };
        Ok(())
    })
}

unsafe extern "C" fn dmt_compute(p: *const f64, n_params: usize, inputs: *const NormalInput, outputs: *mut NormalOutput, n: usize) -> i32 {
    guarded(|| {
        let (gamma, cutoff) = unsafe { params(p, n_params)? };
        if n == 0 {
            return Ok(());
        }
        if inputs.is_null() || outputs.is_null() {
            return Err("null input or output array".into());
        }
        // SAFETY: the host passes `n` inputs and room for `n` outputs.
        let (ins, outs) = unsafe { (std::slice::from_raw_parts(inputs, n), std::slice::from_raw_parts_mut(outputs, n)) };
        for (i, o) in ins.iter().zip(outs.iter_mut()) {
            // A programming error on the host side; caught above and reported, not unwound.
            assert!(i.r_star > 0.0 && i.e_star > 0.0, "r_star = {} and e_star = {} must be positive", i.r_star, i.e_star);
            let s = law::compute(i.overlap, i.r_star, i.e_star, gamma, cutoff);
            *o = NormalOutput {
                force: s.force,
                contact_radius: s.contact_radius,
                stiffness: s.stiffness,
                pull_off: s.pull_off,
                energy: s.energy,
                in_contact: s.in_contact as u32,
                reserved: 0,
            };
        }
        Ok(())
    })
}
