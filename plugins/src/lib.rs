//! Contact-law parts of demcal, each registered by name at link time.
//!
//! | kind | name | what |
//! | --- | --- | --- |
//! | normal | `hertz` | Hertz (Eq. 4.1 with gamma = 0; Eq. 4.8 stiffness) |
//! | normal | `linear_spring` | linear spring, for comparison with peers |
//! | damping | `tsuji` | Eq. 4.5 and its tangential counterpart |
//! | damping | `linear_viscous` | dashpot giving restitution e exactly for a linear spring |
//! | damping | `none` | no dashpot |
//! | tangential | `mindlin` | Eq. 4.9 to 4.11 (no-slip Mindlin with a Coulomb cap on spring plus dashpot) |
//! | tangential | `linear_history` | linear tangential spring, k_t = ratio k_n |
//! | tangential | `none` | frictionless |
//! | preset | `hertz_mindlin` | hertz + tsuji + mindlin (EDEM's default) |
//! | preset | `linear_spring_dashpot` | linear_spring + linear_viscous + linear_history |

pub mod damping;
pub mod hertz;
pub mod linear;
pub mod presets;
pub mod tangential;

/// Referenced by the facade so that this crate (and its registrations) is linked.
pub fn link() {}
