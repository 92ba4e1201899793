//! `dmt_dynamic`: the DMT cohesive normal law as a library demcal loads at run time
//! (`--plugin PATH`, or `demcal_core::dynamic::load_library`). The math is the built-in `dmt`'s
//! ([`demcal_plugins::dmt::compute`]), compiled into this library, so both give bit-identical
//! results; the C glue is `demcal_plugin_abi::export_normal_law!`.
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

#[cfg(feature = "pair-law")]
pub mod pair_law;

use demcal_plugin_abi::*;

#[cfg(not(any(feature = "wrong-abi-version", feature = "wrong-layout")))]
const HEADER: PluginHeader = PluginHeader::current();
#[cfg(feature = "wrong-abi-version")]
const HEADER: PluginHeader = PluginHeader { interface_version: INTERFACE_VERSION + 1, ..PluginHeader::current() };
#[cfg(all(feature = "wrong-layout", not(feature = "wrong-abi-version")))]
const HEADER: PluginHeader = PluginHeader { layout: Layout { input_size: LAYOUT.input_size + 8, ..LAYOUT }, ..PluginHeader::current() };

/// The law's name, as error messages give it.
pub(crate) const NAME: &str = "dmt_dynamic";

/// The same parameters, in the same order, as the built-in `dmt`.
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

#[cfg(feature = "pair-law")]
const PAIR_LAWS: [PairLawDecl; 1] = [pair_law::DECLARATION];
#[cfg(not(feature = "pair-law"))]
const PAIR_LAWS: [PairLawDecl; 0] = [];

/// `(gamma, cutoff)` of the two parameter values.
pub(crate) fn gamma_and_cutoff(p: &[f64]) -> (f64, f64) {
    (p[0], p[1])
}

fn max_gap(p: &[f64], _e_star: f64, _r_star: f64) -> f64 {
    gamma_and_cutoff(p).1
}

fn compute(p: &[f64], i: &NormalInput) -> NormalOutput {
    let (gamma, cutoff) = gamma_and_cutoff(p);
    // A programming error on the host side; caught by the glue and reported, not unwound.
    assert!(i.r_star > 0.0 && i.e_star > 0.0, "r_star = {} and e_star = {} must be positive", i.r_star, i.e_star);
    let s = demcal_plugins::dmt::compute(i.overlap, i.r_star, i.e_star, gamma, cutoff);
    NormalOutput {
        force: s.force,
        contact_radius: s.contact_radius,
        stiffness: s.stiffness,
        pull_off: s.pull_off,
        energy: s.energy,
        in_contact: s.in_contact as u32,
        reserved: 0,
    }
}

export_normal_law! {
    plugin: "demcal-dmt-dynamic",
    version: "0.2.0",
    law: "dmt_dynamic",
    description: "DMT: Hertz minus the constant pull-off 4 pi gamma R* out to a cut-off gap (loaded at run time)",
    cohesive: true,
    params: PARAMS,
    max_gap: max_gap,
    compute: compute,
    pair_laws: PAIR_LAWS,
    header: HEADER,
    entry_point_if: not(feature = "no-entry-point"),
}
