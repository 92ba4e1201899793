//! Virtual test rigs of demcal, registered by name at link time.

/// Referenced by the facade so that this crate (and its registrations) is linked.
pub fn link() {}

pub mod common;
pub mod flodex;
pub mod ring_shear;
pub mod synthetic;
