//! # demcal-plugin-abi
//!
//! The C interface between demcal and a contact-law library loaded at run time. Rust has no
//! stable ABI, so no Rust type of demcal crosses the boundary: only the `#[repr(C)]` types of this
//! crate, plain `f64`s and NUL-terminated strings.
//!
//! A plugin is a `cdylib` that exports two symbols:
//!
//! 1. [`HEADER_SYMBOL`], a `static` [`PluginHeader`]: a magic tag, the [`INTERFACE_VERSION`] and the
//!    sizes of every shared struct as the plugin was compiled. The host reads it as data and refuses
//!    a mismatch **before calling anything** in the library.
//! 2. [`ENTRY_POINT`], an [`EntryPoint`] returning a pointer to a `static` [`PluginDeclaration`]: the
//!    plugin's name and version, its normal laws (name, parameters, function pointers) and a
//!    function that copies the last error message into a buffer of the host's.
//!
//! Rules both sides keep:
//! - Every pointer in a declaration points to `'static`, immutable data of the plugin (the host
//!   never unloads a library it loaded, and copies what it keeps).
//! - Whoever allocates frees: the host passes its own input and output arrays; error messages are
//!   copied into a host buffer.
//! - Law functions are pure and thread-safe (the host calls them from several threads at once).
//! - A law function never unwinds: it catches its own panics and returns [`STATUS_PANIC`].
//! - Parameters reach a law as an array of `f64` in the order the law declares them.
//!
//! Interface version 1 carries normal laws without per-contact history (DMT-like laws).

#![no_std]

use core::ffi::c_char;

/// Bumped on any change to the types or rules of this crate.
pub const INTERFACE_VERSION: u32 = 1;

/// The first eight bytes of a [`PluginHeader`].
pub const MAGIC: [u8; 8] = *b"DEMCALPL";

/// Name of the exported `static` [`PluginHeader`] (NUL-terminated).
pub const HEADER_SYMBOL: &[u8] = b"demcal_plugin_header\0";
/// Name of the exported [`EntryPoint`] function (NUL-terminated).
pub const ENTRY_POINT: &[u8] = b"demcal_plugin_declare\0";

/// `extern "C" fn demcal_plugin_declare() -> *const PluginDeclaration`.
pub type EntryPoint = unsafe extern "C" fn() -> *const PluginDeclaration;

/// The call succeeded.
pub const STATUS_OK: i32 = 0;
/// The law panicked; the panic was caught inside the library (message via `last_error`).
pub const STATUS_PANIC: i32 = 1;
/// The inputs or parameters were invalid (message via `last_error`).
pub const STATUS_INVALID: i32 = 2;

/// What the host reads first, as data: identity, interface version and struct layouts. The
/// first 16 bytes (magic, version, header size) keep their place in every interface version.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PluginHeader {
    pub magic: [u8; 8],
    pub interface_version: u32,
    pub header_size: u32,
    pub declaration_size: u32,
    pub law_size: u32,
    pub param_size: u32,
    pub input_size: u32,
    pub output_size: u32,
    pub reserved: u32,
}

/// The sizes of every shared struct as compiled here.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    pub header_size: u32,
    pub declaration_size: u32,
    pub law_size: u32,
    pub param_size: u32,
    pub input_size: u32,
    pub output_size: u32,
}

/// The layout of this build of the interface.
pub const LAYOUT: Layout = Layout {
    header_size: core::mem::size_of::<PluginHeader>() as u32,
    declaration_size: core::mem::size_of::<PluginDeclaration>() as u32,
    law_size: core::mem::size_of::<NormalLawDecl>() as u32,
    param_size: core::mem::size_of::<ParamDecl>() as u32,
    input_size: core::mem::size_of::<NormalInput>() as u32,
    output_size: core::mem::size_of::<NormalOutput>() as u32,
};

impl PluginHeader {
    /// The header a plugin built against this crate exports.
    pub const fn current() -> Self {
        PluginHeader {
            magic: MAGIC,
            interface_version: INTERFACE_VERSION,
            header_size: LAYOUT.header_size,
            declaration_size: LAYOUT.declaration_size,
            law_size: LAYOUT.law_size,
            param_size: LAYOUT.param_size,
            input_size: LAYOUT.input_size,
            output_size: LAYOUT.output_size,
            reserved: 0,
        }
    }
    pub const fn layout(&self) -> Layout {
        Layout {
            header_size: self.header_size,
            declaration_size: self.declaration_size,
            law_size: self.law_size,
            param_size: self.param_size,
            input_size: self.input_size,
            output_size: self.output_size,
        }
    }
}

/// One real parameter of a law (the host validates config values against it).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ParamDecl {
    /// Config key with its unit in the name (`surface_energy_j_m2`).
    pub name: *const c_char,
    /// Unit in words (`J/m^2`), `-` for a pure number.
    pub unit: *const c_char,
    pub description: *const c_char,
    pub min: f64,
    pub max: f64,
    /// Nonzero: the bound is included.
    pub min_inclusive: u32,
    pub max_inclusive: u32,
    /// Nonzero: `default_value` is used when the config omits the parameter.
    pub has_default: u32,
    pub reserved: u32,
    pub default_value: f64,
}

/// The kinematics and pair properties of one contact, as the host computed them.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NormalInput {
    /// Overlap `r_i + r_j - distance`, positive in compression (m).
    pub overlap: f64,
    /// Equivalent radius R* (m).
    pub r_star: f64,
    /// Equivalent mass m* (kg; infinite against a fixed body).
    pub m_star: f64,
    /// Normal relative velocity, negative while approaching (m/s).
    pub v_n: f64,
    /// Pair modulus E' (Pa) and shear modulus G* (Pa).
    pub e_star: f64,
    pub g_star: f64,
    pub dt: f64,
}

/// What a normal law returns for one contact.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NormalOutput {
    /// Elastic normal force, positive repulsive (N).
    pub force: f64,
    /// Contact radius `a` (m), read by the tangential stiffness.
    pub contact_radius: f64,
    /// Normal stiffness S_n (N/m), read by the dashpot.
    pub stiffness: f64,
    /// Magnitude of the pull-off force (N), read by the Coulomb and rolling limits.
    pub pull_off: f64,
    /// Elastic energy stored, measured from the separated state (J).
    pub energy: f64,
    /// Nonzero when the pair is in contact (otherwise the other fields are ignored).
    pub in_contact: u32,
    pub reserved: u32,
}

/// `compute(params, n_params, inputs, outputs, n)`: evaluates `n` contacts.
pub type ComputeFn = unsafe extern "C" fn(*const f64, usize, *const NormalInput, *mut NormalOutput, usize) -> i32;
/// `max_gap(params, n_params, e_star, r_star, out)`: the largest gap (m) at which the law acts.
pub type MaxGapFn = unsafe extern "C" fn(*const f64, usize, f64, f64, *mut f64) -> i32;
/// `last_error(buf, capacity)`: copies this thread's last error message (UTF-8, not
/// NUL-terminated) into `buf`, returns its full length.
pub type LastErrorFn = unsafe extern "C" fn(*mut u8, usize) -> usize;

/// One normal law of a plugin.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct NormalLawDecl {
    /// The registered name; must not clash with a built-in or another loaded law.
    pub name: *const c_char,
    pub description: *const c_char,
    pub params: *const ParamDecl,
    pub n_params: usize,
    /// Nonzero when the law is cohesive.
    pub cohesive: u32,
    pub reserved: u32,
    /// Required (`None`, a null pointer in C, is refused by the host).
    pub max_gap: Option<MaxGapFn>,
    pub compute: Option<ComputeFn>,
}

/// What the entry point returns.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct PluginDeclaration {
    pub plugin_name: *const c_char,
    pub plugin_version: *const c_char,
    pub normal_laws: *const NormalLawDecl,
    pub n_normal_laws: usize,
    pub last_error: Option<LastErrorFn>,
}

// The declarations hold pointers to 'static immutable data only (see the crate rules).
unsafe impl Sync for ParamDecl {}
unsafe impl Send for ParamDecl {}
unsafe impl Sync for NormalLawDecl {}
unsafe impl Send for NormalLawDecl {}
unsafe impl Sync for PluginDeclaration {}
unsafe impl Send for PluginDeclaration {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_is_stable_on_64_bit() {
        if core::mem::size_of::<usize>() == 8 {
            assert_eq!(LAYOUT.header_size, 40);
            assert_eq!(LAYOUT.input_size, 56);
            assert_eq!(LAYOUT.output_size, 48);
            assert_eq!(LAYOUT.param_size, 64);
            assert_eq!(LAYOUT.law_size, 56);
            assert_eq!(LAYOUT.declaration_size, 40);
        }
    }
}
