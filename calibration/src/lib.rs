//! # demcal-calibration
//!
//! The calibration toolkit of demcal, generic over rigs: it talks to any registered rig only
//! through [`demcal_core::registry::Registry::build_rig`], [`demcal_core::rig::Rig::run`] and
//! named responses. Thesis references are to `ring-shear-calibration-thesis.txt`.
//!
//! - [`dimensional`]: Pi groups (Buckingham), their check, the scaling helper, Bond numbers.
//! - [`design`]: full, two-level, fractional factorial, Latin hypercube, centre points, replicates.
//! - [`space`]: the named parameter space mapping Pi values onto rig config paths.
//! - [`campaign`]: plan, run (parallel, restartable, atomic per-case results), status, collect.
//! - [`library`]: the response library: campaign families stored as data with a manifest.
//! - [`cputime`]: a case's own wall and CPU time.
//! - [`stats`]: Student t, F and beta distributions, quantiles, Holm, Pearson.
//! - [`region`]: the attainable region of two response models; a calibrated value's trend over stress.
//! - [`regression`]: OLS with standard errors, t statistics and p-values.
//! - [`factorial`]: contrasts, ANOVA, box plots, effects, Pareto, term selection (section 6.1).
//! - [`response`]: response models (Eq. 6.1 to 6.3), fixed-factor fits, correlation (6.2).
//! - [`optimize`]: problems, solvers (NSGA-II, Nelder-Mead) and observers, as argmin keeps them apart.
//! - [`diagnose`]: what the baseline model gets wrong, the candidate extension that explains it, the gain.
//! - [`calibrate`]: the calibration of section 6.3 (Eq. 6.5, 6.6) and interpolation over sigma_end.
//! - [`measured`]: the `measured-powders/1` schema.
//! - [`planted`]: a virtual tester that hides an effect in DEM-made measurements (for tests).
//! - [`plots`]: SVG charts of the analyses.
//! - [`workflow`]: the analysis and calibration workflows of the CLI.

// `!(x > 0.0)` is used on purpose: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

pub mod calibrate;
pub mod campaign;
pub mod cputime;
pub mod design;
pub mod diagnose;
pub mod dimensional;
pub mod error;
pub mod factorial;
pub mod library;
pub mod measured;
pub mod optimize;
pub mod planted;
pub mod plots;
pub mod region;
pub mod regression;
pub mod response;
pub mod space;
pub mod stats;
pub mod workflow;

pub use error::{CalibError, Result};
