//! `square_well`: a cohesion law for demcal, written against the C interface
//! `demcal-plugin-abi` only, built as a `cdylib` and loaded at run time.
//!
//! The law: Hertz repulsion `(4/3) E' sqrt(R*) delta^(3/2)` for overlaps `delta > 0`, plus a
//! constant attraction `-F_w` (`well_force_n`) whenever `delta > -w` (`well_width_m`): a square
//! well of depth `F_w w` in energy. Its pull-off force is `F_w`; the contact ends at the gap `w`.
//!
//! What a law provides: its math for one contact, its largest gap, and its parameters.
//! `export_normal_law!` at the end turns them into what demcal loads (the exported header and
//! entry point, the declaration, the C functions that catch panics and report errors).

use demcal_plugin_abi::{export_normal_law, NormalInput, NormalOutput, ParamDecl};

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

// ---- Its parameters, in the order the law receives them. ----

const PARAMS: [ParamDecl; 2] = [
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

/// One contact, with the parameter values `p` (as declared in `PARAMS`).
fn compute(p: &[f64], input: &NormalInput) -> NormalOutput {
    square_well(input.overlap, input.r_star, input.e_star, p[0], p[1])
}

/// The largest gap at which the law acts, so that demcal's neighbor search reaches it.
fn max_gap(p: &[f64], _e_star: f64, _r_star: f64) -> f64 {
    p[1]
}

// ---- What demcal loads. ----

export_normal_law! {
    plugin: "square-well-cohesion",
    version: "0.1.0",
    law: "square_well",
    description: "square-well cohesion: Hertz plus a constant attraction F_w out to the gap w (external plugin)",
    cohesive: true,
    params: PARAMS,
    max_gap: max_gap,
    compute: compute,
}
