//! The pair law `dmt_dynamic+tsuji+mindlin`: demcal's DMT, Tsuji and Mindlin parts, composed
//! here as a fused kernel ([`Kernel`]) and exported through the pair-law functions of the C
//! interface (`demcal_core::dynamic::export`). Only C types cross the boundary: demcal's crates
//! are compiled into this library, and the host's arrays are read as the interface's structs.

use crate::{gamma_and_cutoff, NAME};
use demcal_core::contact::{Composed, ContactSpec, NoRolling, PartSpec};
use demcal_core::dynamic::export;
use demcal_plugin_abi::glue::{guarded, params};
use demcal_plugin_abi::*;
use demcal_plugins::{damping::Tsuji, dmt::Dmt, tangential::Mindlin};
use std::ffi::c_void;
use std::sync::Arc;

/// The whole law, its parts inlined into one pair loop.
pub type Kernel = Composed<Dmt, Tsuji, Mindlin, NoRolling>;

fn kernel(gamma: f64, cutoff: f64) -> Result<Kernel, String> {
    let part = |name: &str| PartSpec { name: name.into(), params: Default::default() };
    let spec = ContactSpec { normal: part("dmt_dynamic"), damping: part("tsuji"), tangential: part("mindlin"), rolling: None };
    Composed::fused(spec, Arc::new(Dmt { gamma, cutoff }), Arc::new(Tsuji), Arc::new(Mindlin), None).map_err(|e| e.to_string())
}

/// Mindlin's tangential spring.
static HISTORY: [u32; 1] = [HISTORY_TANGENT_VECTOR];

pub(crate) const DECLARATION: PairLawDecl = PairLawDecl {
    normal: c"dmt_dynamic".as_ptr(),
    damping: c"tsuji".as_ptr(),
    tangential: c"mindlin".as_ptr(),
    rolling: std::ptr::null(),
    description: c"DMT (loaded) with Tsuji damping and Mindlin friction, fused in the library: one call per run of pairs".as_ptr(),
    history: HISTORY.as_ptr(),
    n_history: 1,
    create: Some(create),
    destroy: Some(destroy),
    evaluate_run: Some(evaluate_run),
    evaluate_contact: Some(evaluate_contact),
    elastic_energy: Some(elastic_energy),
};

unsafe extern "C" fn create(p: *const f64, n: usize, out: *mut *mut c_void) -> i32 {
    guarded(NAME, || {
        let (gamma, cutoff) = gamma_and_cutoff(unsafe { params(NAME, p, n, 2)? });
        if out.is_null() {
            return Err("null instance pointer".into());
        }
        let law = kernel(gamma, cutoff)?;
        debug_assert_eq!(demcal_core::contact::ContactLaw::history_len(&law), 3);
        unsafe { *out = Box::into_raw(Box::new(law)) as *mut c_void };
        Ok(())
    })
}

unsafe extern "C" fn destroy(instance: *mut c_void) {
    if !instance.is_null() {
        // SAFETY: made by `create`, given back once.
        drop(unsafe { Box::from_raw(instance as *mut Kernel) });
    }
}

/// # Safety
/// `instance` is null or made by `create` and not destroyed.
unsafe fn instance<'a>(instance: *const c_void) -> Result<&'a Kernel, String> {
    unsafe { (instance as *const Kernel).as_ref() }.ok_or_else(|| "null instance".to_string())
}

unsafe extern "C" fn evaluate_run(law: *const c_void, run: *const PairRun) -> i32 {
    guarded(NAME, || unsafe { export::evaluate_run(instance(law)?, run) })
}

unsafe extern "C" fn evaluate_contact(
    law: *const c_void,
    kin: *const Kinematics,
    props: *const PairProperties,
    history: *mut f64,
    n_history: usize,
    out: *mut ContactOutput,
    in_contact: *mut u32,
) -> i32 {
    guarded(NAME, || unsafe { export::evaluate_contact(instance(law)?, kin, props, history, n_history, out, in_contact) })
}

unsafe extern "C" fn elastic_energy(
    law: *const c_void,
    kin: *const Kinematics,
    props: *const PairProperties,
    history: *const f64,
    n_history: usize,
    energy: *mut f64,
) -> i32 {
    guarded(NAME, || unsafe { export::elastic_energy(instance(law)?, kin, props, history, n_history, energy) })
}
