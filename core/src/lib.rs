//! # demcal-core
//!
//! The DEM engine of demcal: spheres in structure-of-arrays storage ([`particles`]), a
//! velocity-Verlet integrator with a fixed time step ([`simulation`]), linked-cell neighbor
//! search with a Verlet skin across periodic boundaries ([`neighbor`]), walls ([`walls`]),
//! contact laws as composable trait-object parts ([`contact`], see its docs for the order in
//! which parts are called and how history is kept), the one registry of plugin names
//! ([`registry`]), the rig interface ([`rig`]), insertion ([`insertion`]), observables,
//! VTK snapshots and ParaView series ([`vtk`]), checkpoints ([`checkpoint`]), atomic result files ([`io`]), rigid clumps of spheres ([`clump`]) and
//! contact laws loaded from libraries at run time ([`dynamic`]).
//!
//! Units are SI everywhere inside; config keys carry their unit in the name.

pub mod checkpoint;
pub mod clump;
pub mod clump_insertion;
pub mod config;
pub mod contact;
pub mod cputime;
pub mod domain;
pub mod dynamic;
pub mod error;
pub mod insertion;
pub mod io;
pub mod material;
pub mod math;
pub mod neighbor;
pub mod observables;
pub mod params;
pub mod particles;
pub mod registry;
pub mod rig;
pub mod scene;
pub mod simulation;
pub mod timestep;
pub mod vtk;
pub mod walls;

pub use error::{CoreError, Result};
pub use inventory;
pub use simulation::Simulation;
