//! # demcal-core
//!
//! The DEM engine of demcal: spheres in structure-of-arrays storage ([`particles`]), a
//! velocity-Verlet integrator with a fixed time step ([`simulation`]), linked-cell neighbor
//! search with a Verlet skin across periodic boundaries ([`neighbor`]), walls ([`walls`]),
//! contact laws as composable trait-object parts ([`contact`], see its docs for the order in
//! which parts are called), the one registry of plugin names ([`registry`]), the rig interface
//! ([`rig`]), insertion, observables, VTK output and checkpoints.
//!
//! Units are SI everywhere inside; config keys carry their unit in the name.

pub mod contact;
pub mod error;
pub mod material;
pub mod math;
pub mod params;
pub mod registry;
pub mod rig;

pub use error::{CoreError, Result};
pub use inventory;
