//! Contact-law parts of demcal, each registered by name at link time.
//!
//! | kind | name | what |
//! | --- | --- | --- |
//! | normal | `hertz` | Hertz (Eq. 4.1 with gamma = 0; Eq. 4.8 stiffness) |
//! | normal | `linear_spring` | linear spring, for comparison with peers |
//! | normal | `jkr` | JKR cohesion, Eq. 4.1 and 4.2 (W = 2 gamma, pull-off 3 pi gamma R*), optional hysteretic bond |
//! | normal | `dmt` | DMT cohesion: Hertz minus 4 pi gamma R* out to a cut-off gap (same math as the loadable `dmt_dynamic`) |
//! | normal | `eepa` | EEPA elasto-plastic adhesion (Thakur et al. 2014): plastic overlap, adhesive branch from the surface energy at the plastic overlap, f0 |
//! | normal | `linear_hysteretic` | Walton-Braun linear hysteretic spring (eepa with n = 1, no adhesion) |
//! | damping | `tsuji` | Eq. 4.5 and its tangential counterpart |
//! | damping | `linear_viscous` | dashpot giving restitution e exactly for a linear spring |
//! | damping | `none` | no dashpot |
//! | tangential | `mindlin` | Eq. 4.9 to 4.11 (no-slip Mindlin with a Coulomb cap on spring plus dashpot) |
//! | tangential | `linear_history` | linear tangential spring, k_t = ratio k_n |
//! | tangential | `mindlin_scaled` | Mindlin times `stiffness_multiplier` (EEPA's tangential stiffness multiplier) |
//! | tangential | `none` | frictionless |
//! | rolling | `constant_torque` | type A, constant directional torque (Eq. 4.12, EDEM's form) |
//! | rolling | `epsd` | type C, elastic-plastic spring-dashpot (Ai et al. 2011) |
//! | preset | `hertz_mindlin` | hertz + tsuji + mindlin (EDEM's default) |
//! | preset | `linear_spring_dashpot` | linear_spring + linear_viscous + linear_history |
//! | preset | `hertz_mindlin_jkr` | jkr + tsuji + mindlin (the thesis's model) |
//! | preset | `hertz_mindlin_dmt` | dmt + tsuji + mindlin |
//! | preset | `hertz_mindlin_eepa` | eepa + tsuji + mindlin_scaled |
//! | preset | `walton_braun` | linear_hysteretic + linear_viscous + linear_history |
//!
//! The common combinations run as fused kernels (`fused`): hertz + tsuji + mindlin and jkr +
//! tsuji + mindlin in vector lanes (`lanes`, several contacts per instruction), the others as
//! their concrete parts inlined into one loop; all give the bits of the parts composed by name.
//!
//! Rotation lock per species (thesis section 4.1) is `rotation_locked` of an insert
//! (`InsertSpec::rotation_locked`, `[[insert]] rotation_locked = true`); glued-sphere shapes are
//! `demcal_core::clump`; laws loaded at run time are `demcal_core::dynamic`.

pub mod damping;
pub mod dmt;
pub mod eepa;
pub mod fused;
pub mod hertz;
pub mod jkr;
pub mod lanes;
pub mod linear;
pub mod presets;
pub mod rolling;
pub mod tangential;

/// Referenced by the facade so that this crate (and its registrations) is linked.
pub fn link() {}
