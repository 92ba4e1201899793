//! The DMT cohesive normal law: pure `f64` arithmetic with no dependency, compiled both into
//! `demcal-plugins` (the built-in `dmt`) and into this library (the loaded `dmt_dynamic`), so
//! the two give bit-identical results. Only `+ - * /` and `sqrt` (correctly rounded by IEEE 754)
//! are used: no `powf`, whose result could depend on the math library.
//!
//! Derjaguin-Muller-Toporov with the convention of the thesis's Eq. 4.1: `gamma` is the surface
//! energy, the work of adhesion is `W = 2 gamma`, and the constant attraction is the DMT pull-off
//! `F_po = 2 pi W R* = 4 pi gamma R*`:
//!
//! - `delta > 0`: `F = (4/3) E' a delta - F_po` with Hertz's `a = sqrt(R* delta)`, `S_n = 2 E' a`;
//! - `-cutoff <= delta <= 0`: `F = -F_po`, `a = 0`, `S_n = 0` (the attraction acts from contact
//!   out to the declared cut-off gap, then drops to zero);
//! - beyond the cut-off, or `gamma = 0` and `delta <= 0`: no contact.
//!
//! With `gamma = 0` the force is Hertz's bit for bit.

/// What the law computed for one contact.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DmtState {
    pub in_contact: bool,
    pub force: f64,
    pub contact_radius: f64,
    pub stiffness: f64,
    pub pull_off: f64,
    pub energy: f64,
}

/// DMT pull-off `2 pi W R* = 4 pi gamma R*` (N).
#[inline]
pub fn pull_off(gamma: f64, r_star: f64) -> f64 {
    4.0 * std::f64::consts::PI * gamma * r_star
}

/// The normal state at `overlap` (see the module docs).
#[inline]
pub fn compute(overlap: f64, r_star: f64, e_star: f64, gamma: f64, cutoff: f64) -> DmtState {
    let po = pull_off(gamma, r_star);
    if overlap < -cutoff || (po == 0.0 && overlap <= 0.0) {
        return DmtState::default();
    }
    if overlap > 0.0 {
        let a = (r_star * overlap).sqrt();
        let hertz = 4.0 / 3.0 * e_star * a * overlap;
        DmtState {
            in_contact: true,
            force: hertz - po,
            contact_radius: a,
            stiffness: 2.0 * e_star * a,
            pull_off: po,
            // (8/15) E' sqrt(R*) delta^(5/2) plus the work of the attraction from the cut-off.
            energy: 8.0 / 15.0 * e_star * a * overlap * overlap - po * (overlap + cutoff),
        }
    } else {
        DmtState { in_contact: true, force: -po, contact_radius: 0.0, stiffness: 0.0, pull_off: po, energy: -po * (overlap + cutoff) }
    }
}
