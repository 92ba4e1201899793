//! The `demcal` facade: links every plugin crate (so their link-time registrations are
//! present) and wires the engine, the rigs and the calibration toolkit to the CLI.

pub use demcal_calibration as calibration;
pub use demcal_core as core;
pub use demcal_plot as plot;
pub use demcal_plugins as plugins;
pub use demcal_rigs as rigs;

use demcal_core::registry::Registry;

/// The registry of every built-in plugin: contact-law parts, presets and rigs.
///
/// inventory registers nothing from a crate nothing links; the `link` calls below keep every
/// plugin crate linked.
pub fn builtin_registry() -> demcal_core::Result<Registry> {
    demcal_plugins::link();
    demcal_rigs::link();
    Registry::from_inventory()
}

/// The version and git commit of this binary, for a library manifest's provenance.
pub fn provenance() -> demcal_calibration::library::Provenance {
    demcal_calibration::library::Provenance { demcal_version: env!("CARGO_PKG_VERSION").into(), commit: env!("DEMCAL_COMMIT").into() }
}
