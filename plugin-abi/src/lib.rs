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
//!    plugin's name and version, its normal laws (name, parameters, function pointers), its pair
//!    laws and a function that copies the last error message into a buffer of the host's.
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
//! Two kinds of law cross the interface:
//!
//! - A **normal law** ([`NormalLawDecl`]) is one part: the host composes it with its own damping,
//!   tangential and rolling parts, and calls it once per run of contacts in its staged pair loop
//!   ([`NormalInput`] in, [`NormalOutput`] out). Without per-contact history.
//! - A **pair law** ([`PairLawDecl`]) is a whole law for one combination of part names (say
//!   `dmt_dynamic` + `tsuji` + `mindlin`), as a built-in fused kernel is: the host hands it a
//!   run of listed pairs ([`PairRun`]: the particles packed as [`PairPoint`] and [`PairBody`],
//!   the pairs, their history and contact flags, the force sums) in one call, and the library
//!   does the distance test, the kinematics, the law and the sums. The host picks it wherever a
//!   contact spec names exactly its parts, as it picks a built-in fused kernel. Per-contact
//!   history is declared slot by slot ([`HISTORY_SCALAR`], [`HISTORY_TANGENT_VECTOR`]). A pair
//!   law's parameters are those of its parts, concatenated in the order normal, damping,
//!   tangential, rolling, each part's in the order it declares them (a number as it is, a flag
//!   as 0 or 1, a word as its index among the part's choices).
//!
//! A library written in Rust need not write the C functions around its law: the macro
//! [`export_normal_law!`] exports the header, the entry point and the declaration of one normal
//! law from two plain functions (its `max_gap` and its `compute` of one contact), with the
//! glue of [`glue`] (panics caught, errors kept for `last_error`).
//!
//! Interface version 2 added pair laws (version 1 had normal laws only); version 3 replaced
//! the pair properties' damping coefficient by the constants each part derives from them.

#![no_std]

// The types above are plain C data; the glue for libraries written in Rust ([`glue`],
// [`export_normal_law!`]) uses the standard library (a thread's last error, caught panics).
extern crate std;

use core::ffi::c_char;

/// Bumped on any change to the types or rules of this crate.
pub const INTERFACE_VERSION: u32 = 3;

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
    pub layout: Layout,
}

/// The sizes of every shared struct as compiled here.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    pub declaration_size: u32,
    pub law_size: u32,
    pub param_size: u32,
    pub input_size: u32,
    pub output_size: u32,
    pub pair_law_size: u32,
    pub point_size: u32,
    pub body_size: u32,
    pub properties_size: u32,
    pub kinematics_size: u32,
    pub contact_output_size: u32,
    pub run_size: u32,
}

/// The layout of this build of the interface.
pub const LAYOUT: Layout = Layout {
    declaration_size: core::mem::size_of::<PluginDeclaration>() as u32,
    law_size: core::mem::size_of::<NormalLawDecl>() as u32,
    param_size: core::mem::size_of::<ParamDecl>() as u32,
    input_size: core::mem::size_of::<NormalInput>() as u32,
    output_size: core::mem::size_of::<NormalOutput>() as u32,
    pair_law_size: core::mem::size_of::<PairLawDecl>() as u32,
    point_size: core::mem::size_of::<PairPoint>() as u32,
    body_size: core::mem::size_of::<PairBody>() as u32,
    properties_size: core::mem::size_of::<PairProperties>() as u32,
    kinematics_size: core::mem::size_of::<Kinematics>() as u32,
    contact_output_size: core::mem::size_of::<ContactOutput>() as u32,
    run_size: core::mem::size_of::<PairRun>() as u32,
};

/// Size of [`PluginHeader`] as compiled here.
pub const HEADER_SIZE: u32 = core::mem::size_of::<PluginHeader>() as u32;

impl PluginHeader {
    /// The header a plugin built against this crate exports.
    pub const fn current() -> Self {
        PluginHeader { magic: MAGIC, interface_version: INTERFACE_VERSION, header_size: HEADER_SIZE, layout: LAYOUT }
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

/// What a particle is for the distance test of a pair law: 32 bytes, 32-byte aligned.
#[repr(C, align(32))]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairPoint {
    /// Position (m), wrapped into the box on periodic axes.
    pub position: [f64; 3],
    pub radius: f64,
}

/// What a particle is for the law of a pair law: one 64-byte cache line, 64-byte aligned.
#[repr(C, align(64))]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairBody {
    pub velocity: [f64; 3],
    pub radius: f64,
    pub angular_velocity: [f64; 3],
    /// Infinite for a fixed particle (kg).
    pub mass: f64,
}

/// The properties of a material pair (SI units).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairProperties {
    /// Pair modulus E' (Eq. 4.3).
    pub e_star: f64,
    /// Pair shear modulus G*.
    pub g_star: f64,
    pub restitution: f64,
    pub sliding_friction: f64,
    pub rolling_friction: f64,
    /// The constants the host's parts derived from these properties, one per part in the order
    /// normal, damping, tangential, rolling (the host's `PairProperties::derived`): a library
    /// that composes the host's parts hands them on unchanged.
    pub derived: [f64; 4],
}

/// The geometry and relative motion of one contact (a particle and a wall, say), as the host
/// computed it: the unit normal points from body j to body i.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Kinematics {
    pub normal: [f64; 3],
    /// `r_i + r_j - distance`, positive in compression (m).
    pub overlap: f64,
    pub r_star: f64,
    pub m_star: f64,
    /// Infinite for a wall.
    pub radius_i: f64,
    pub radius_j: f64,
    /// Distances from the centres to the contact point (m).
    pub lever_i: f64,
    pub lever_j: f64,
    /// Normal relative velocity, negative while approaching (m/s).
    pub v_n: f64,
    /// Tangential relative velocity of the contact point, i relative to j (m/s).
    pub v_t: [f64; 3],
    pub omega_i: [f64; 3],
    pub omega_j: [f64; 3],
    pub mass_i: f64,
    pub mass_j: f64,
    pub dt: f64,
}

/// The forces and torques of one contact in contact.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContactOutput {
    /// Force on body i (N); j receives the opposite.
    pub force_i: [f64; 3],
    pub torque_i: [f64; 3],
    pub torque_j: [f64; 3],
    /// Net normal force, positive repulsive (N).
    pub normal_force: f64,
}

/// A run of listed pairs that share a material pair, for one call of a pair law. The host owns
/// every array; the law reads the particles and writes the pairs' history, flags, outputs and
/// the sums.
///
/// For pair `n` with particles `(i, j) = pairs[n]` (indices below `n_particles`) the law:
/// 1. takes the separation `d = points[i].position - points[j].position` to its minimum image on
///    each periodic axis `a` of box length `L = box_length[a]`: `d - L` where `d > L/2`, `d + L`
///    where `d < -L/2`, and where `|d| > 3L/2` on any axis the whole vector as
///    `d - L floor(d/L + 1/2)` (`d + L floor(-d/L + 1/2)` for negative `d`) on every periodic axis;
/// 2. rejects the pair where `|d| > r_i + r_j + gap_bound`: it is out of contact, and its history
///    is zeroed (it is zero already where `inactive_history_is_zero` is nonzero and
///    `active[n]` is 0);
/// 3. otherwise evaluates the law with history `history[n * stride ..][..len]` (the law's slots
///    first), and sets `active[n]` to 1 in contact (then adds the output to the sums of `i`,
///    `force_i` and `torque_i`, and of `j`, minus `force_i` and `torque_j`, and writes
///    `outputs[n]` where `outputs` is not null) or to 0 out of contact (history zeroed).
///
/// Pairs are evaluated in order and each sum is added to in pair order: a host that runs
/// several runs at once on several threads gives each run particles of its own.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct PairRun {
    pub points: *const PairPoint,
    pub bodies: *const PairBody,
    pub n_particles: usize,
    pub pairs: *const [u32; 2],
    pub n_pairs: usize,
    /// Nonzero for a periodic axis.
    pub periodic: [u32; 3],
    pub reserved: u32,
    pub box_length: [f64; 3],
    /// Surface gap beyond which the law does not act (m).
    pub gap_bound: f64,
    pub properties: PairProperties,
    pub dt: f64,
    /// `n_pairs * stride` values.
    pub history: *mut f64,
    pub stride: usize,
    /// `n_pairs` flags, 0 or 1 (read: the previous evaluation of the same pairs; written).
    pub active: *mut u8,
    /// Nonzero: every pair with `active[n] = 0` on entry has all-zero history.
    pub inactive_history_is_zero: u32,
    pub reserved2: u32,
    /// `n_particles` sums each (x, y, z), both null or both given.
    pub force: *mut [f64; 3],
    pub torque: *mut [f64; 3],
    /// Null, or `n_pairs` outputs (written for the pairs in contact only).
    pub outputs: *mut ContactOutput,
}

/// One history slot of a pair law: a number.
pub const HISTORY_SCALAR: u32 = 0;
/// Three history slots of a pair law: a vector in the tangent plane (negated by the host when
/// a pair's order flips).
pub const HISTORY_TANGENT_VECTOR: u32 = 1;

/// `create(params, n_params, instance)`: checks the parameters and writes an instance of the law
/// with them (the host keeps it, calls the law with it from several threads at once, and gives
/// it back to `destroy` once).
pub type CreateFn = unsafe extern "C" fn(*const f64, usize, *mut *mut core::ffi::c_void) -> i32;
/// `destroy(instance)`.
pub type DestroyFn = unsafe extern "C" fn(*mut core::ffi::c_void);
/// `evaluate_run(instance, run)`: the pairs of one [`PairRun`].
pub type PairRunFn = unsafe extern "C" fn(*const core::ffi::c_void, *const PairRun) -> i32;
/// `evaluate_contact(instance, kinematics, properties, history, n_history, output, in_contact)`:
/// one contact (a particle against a wall); writes `in_contact` 0 (history zeroed) or 1 and the
/// output.
pub type ContactFn =
    unsafe extern "C" fn(*const core::ffi::c_void, *const Kinematics, *const PairProperties, *mut f64, usize, *mut ContactOutput, *mut u32) -> i32;
/// `elastic_energy(instance, kinematics, properties, history, n_history, energy)`: the elastic
/// energy stored in one contact (J), the history left as it is.
pub type EnergyFn = unsafe extern "C" fn(*const core::ffi::c_void, *const Kinematics, *const PairProperties, *const f64, usize, *mut f64) -> i32;

/// A whole law for one combination of part names (see the crate docs).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct PairLawDecl {
    /// The part names this law stands for (`rolling` null: none). The normal part is a law of
    /// this plugin or a built-in; the others are registered parts (of demcal or this plugin).
    pub normal: *const c_char,
    pub damping: *const c_char,
    pub tangential: *const c_char,
    pub rolling: *const c_char,
    pub description: *const c_char,
    /// The history slots, [`HISTORY_SCALAR`] or [`HISTORY_TANGENT_VECTOR`] each.
    pub history: *const u32,
    pub n_history: usize,
    /// All required.
    pub create: Option<CreateFn>,
    pub destroy: Option<DestroyFn>,
    pub evaluate_run: Option<PairRunFn>,
    pub evaluate_contact: Option<ContactFn>,
    pub elastic_energy: Option<EnergyFn>,
}

/// What the entry point returns.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct PluginDeclaration {
    pub plugin_name: *const c_char,
    pub plugin_version: *const c_char,
    pub normal_laws: *const NormalLawDecl,
    pub n_normal_laws: usize,
    pub pair_laws: *const PairLawDecl,
    pub n_pair_laws: usize,
    pub last_error: Option<LastErrorFn>,
}

// The declarations hold pointers to 'static immutable data only (see the crate rules).
unsafe impl Sync for ParamDecl {}
unsafe impl Send for ParamDecl {}
unsafe impl Sync for NormalLawDecl {}
unsafe impl Send for NormalLawDecl {}
unsafe impl Sync for PairLawDecl {}
unsafe impl Send for PairLawDecl {}
unsafe impl Sync for PluginDeclaration {}
unsafe impl Send for PluginDeclaration {}

/// What every library needs around its laws, in plain Rust: the last error message of each
/// thread, panics caught at the boundary, the host's arrays read as slices. The macro
/// [`export_normal_law!`](crate::export_normal_law) calls these; a library that declares its
/// laws by hand (pair laws, say) calls them itself.
pub mod glue {
    use crate::{NormalInput, NormalOutput, STATUS_INVALID, STATUS_OK, STATUS_PANIC};
    use std::cell::RefCell;
    use std::string::{String, ToString};
    use std::{format, slice};

    std::thread_local! {
        static LAST_ERROR: RefCell<String> = const { RefCell::new(String::new()) };
    }

    /// Keeps `msg` as this thread's last error (what [`last_error`] copies out).
    pub fn set_last_error(msg: String) {
        LAST_ERROR.with(|e| *e.borrow_mut() = msg);
    }

    /// The declaration's `last_error`: copies this thread's last error message into the host's
    /// buffer of `capacity` bytes and returns its full length.
    ///
    /// # Safety
    /// `buf` is null or points to `capacity` writable bytes.
    pub unsafe extern "C" fn last_error(buf: *mut u8, capacity: usize) -> usize {
        LAST_ERROR.with(|e| {
            let e = e.borrow();
            let n = e.len().min(capacity);
            if !buf.is_null() && n > 0 {
                // SAFETY: the host passes a buffer of `capacity` bytes.
                unsafe { core::ptr::copy_nonoverlapping(e.as_ptr(), buf, n) };
            }
            e.len()
        })
    }

    /// Runs `f` for the law `law` without ever unwinding into the host: [`STATUS_OK`], or
    /// [`STATUS_INVALID`] with `f`'s error, or [`STATUS_PANIC`] with the panic's message, the
    /// message kept for [`last_error`].
    pub fn guarded(law: &str, f: impl FnOnce() -> Result<(), String>) -> i32 {
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
            Ok(Ok(())) => STATUS_OK,
            Ok(Err(msg)) => {
                set_last_error(format!("{law}: {msg}"));
                STATUS_INVALID
            }
            Err(payload) => {
                let msg = payload
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| payload.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "unknown panic".into());
                set_last_error(format!("{law} panicked: {msg}"));
                STATUS_PANIC
            }
        }
    }

    /// The `n` parameter values the host passed, checked against the `expected` number the law
    /// declares.
    ///
    /// # Safety
    /// `p` is null or points to `n` values that outlive the slice.
    pub unsafe fn params<'a>(law: &str, p: *const f64, n: usize, expected: usize) -> Result<&'a [f64], String> {
        if n != expected || (p.is_null() && n > 0) {
            return Err(format!("{law} takes {expected} parameters, got {n}"));
        }
        if n == 0 {
            return Ok(&[]);
        }
        // SAFETY: the host passes `n` values.
        Ok(unsafe { slice::from_raw_parts(p, n) })
    }

    /// A normal law's `max_gap`: `max_gap(params, e_star, r_star)` written to `out`.
    ///
    /// # Safety
    /// As [`crate::MaxGapFn`]: `p` holds `n` values, `out` is null or writable.
    pub unsafe fn max_gap(
        law: &str,
        expected: usize,
        p: *const f64,
        n: usize,
        e_star: f64,
        r_star: f64,
        out: *mut f64,
        max_gap: impl FnOnce(&[f64], f64, f64) -> f64,
    ) -> i32 {
        guarded(law, || {
            let values = unsafe { params(law, p, n, expected)? };
            if out.is_null() {
                return Err("null output".into());
            }
            unsafe { *out = max_gap(values, e_star, r_star) };
            Ok(())
        })
    }

    /// A normal law's `compute`: `compute(params, input)` for each of the `n` inputs.
    ///
    /// # Safety
    /// As [`crate::ComputeFn`]: `p` holds `n_params` values, `inputs` `n` inputs and
    /// `outputs` room for `n` outputs.
    pub unsafe fn compute(
        law: &str,
        expected: usize,
        p: *const f64,
        n_params: usize,
        inputs: *const NormalInput,
        outputs: *mut NormalOutput,
        n: usize,
        compute: impl Fn(&[f64], &NormalInput) -> NormalOutput,
    ) -> i32 {
        guarded(law, || {
            let values = unsafe { params(law, p, n_params, expected)? };
            if n == 0 {
                return Ok(());
            }
            if inputs.is_null() || outputs.is_null() {
                return Err("null input or output array".into());
            }
            // SAFETY: the host passes `n` inputs and room for `n` outputs.
            let (ins, outs) = unsafe { (slice::from_raw_parts(inputs, n), slice::from_raw_parts_mut(outputs, n)) };
            for (i, o) in ins.iter().zip(outs.iter_mut()) {
                *o = compute(values, i);
            }
            Ok(())
        })
    }
}

/// The first of `[value]` and `default` given (for the optional arguments of
/// [`export_normal_law!`]).
#[doc(hidden)]
#[macro_export]
macro_rules! __demcal_or {
    ([] $default:expr) => {
        $default
    };
    ([$value:expr] $default:expr) => {
        $value
    };
}

/// Exports one normal law: the header `demcal_plugin_header`, the entry point
/// `demcal_plugin_declare` and the declaration it returns, with the C functions around two
/// plain Rust functions of the law. Everything a library needs; the law is the two functions
/// and its parameters.
///
/// ```text
/// demcal_plugin_abi::export_normal_law! {
///     plugin: "square-well-cohesion",
///     version: "0.1.0",
///     law: "square_well",
///     description: "square-well cohesion: Hertz plus a constant attraction out to a gap",
///     cohesive: true,
///     params: PARAMS,          // a constant [ParamDecl; N], in the order the law reads them
///     max_gap: max_gap,        // fn(&[f64], e_star, r_star) -> f64: the largest gap it acts at
///     compute: square_well,    // fn(&[f64], &NormalInput) -> NormalOutput
/// }
/// ```
///
/// Optional, after these and in this order: `pair_laws: [..]` (a constant array of
/// [`PairLawDecl`](crate::PairLawDecl)s), `header: EXPR` (another [`PluginHeader`](crate::PluginHeader),
/// for the host's refusal tests) and `entry_point_if: CFG` (the entry point only where the
/// `cfg` holds). A panic in either function is caught and reported as `<law> panicked: ...`.
#[macro_export]
macro_rules! export_normal_law {
    (
        plugin: $plugin:literal,
        version: $version:literal,
        law: $law:literal,
        description: $description:literal,
        cohesive: $cohesive:expr,
        params: $params:expr,
        max_gap: $max_gap:expr,
        compute: $compute:expr
        $(, pair_laws: $pair_laws:expr)?
        $(, header: $header:expr)?
        $(, entry_point_if: $entry_cfg:meta)?
        $(,)?
    ) => {
        /// Read by the host before anything else.
        #[no_mangle]
        #[allow(non_upper_case_globals)]
        pub static demcal_plugin_header: $crate::PluginHeader = $crate::__demcal_or!([$($header)?] $crate::PluginHeader::current());

        const __DEMCAL_PARAMS: &[$crate::ParamDecl] = &$params;
        const __DEMCAL_PAIR_LAWS: &[$crate::PairLawDecl] = $crate::__demcal_or!([$(&$pair_laws)?] &[]);

        unsafe extern "C" fn __demcal_max_gap(p: *const f64, n: usize, e_star: f64, r_star: f64, out: *mut f64) -> i32 {
            // SAFETY: the host keeps the interface's rules for `max_gap`.
            unsafe { $crate::glue::max_gap($law, __DEMCAL_PARAMS.len(), p, n, e_star, r_star, out, $max_gap) }
        }

        unsafe extern "C" fn __demcal_compute(
            p: *const f64,
            n_params: usize,
            inputs: *const $crate::NormalInput,
            outputs: *mut $crate::NormalOutput,
            n: usize,
        ) -> i32 {
            // SAFETY: the host keeps the interface's rules for `compute`.
            unsafe { $crate::glue::compute($law, __DEMCAL_PARAMS.len(), p, n_params, inputs, outputs, n, $compute) }
        }

        static __DEMCAL_NORMAL_LAWS: [$crate::NormalLawDecl; 1] = [$crate::NormalLawDecl {
            name: ::core::concat!($law, "\0").as_ptr() as *const ::core::ffi::c_char,
            description: ::core::concat!($description, "\0").as_ptr() as *const ::core::ffi::c_char,
            params: __DEMCAL_PARAMS.as_ptr(),
            n_params: __DEMCAL_PARAMS.len(),
            cohesive: $cohesive as u32,
            reserved: 0,
            max_gap: Some(__demcal_max_gap),
            compute: Some(__demcal_compute),
        }];

        static __DEMCAL_DECLARATION: $crate::PluginDeclaration = $crate::PluginDeclaration {
            plugin_name: ::core::concat!($plugin, "\0").as_ptr() as *const ::core::ffi::c_char,
            plugin_version: ::core::concat!($version, "\0").as_ptr() as *const ::core::ffi::c_char,
            normal_laws: __DEMCAL_NORMAL_LAWS.as_ptr(),
            n_normal_laws: 1,
            pair_laws: __DEMCAL_PAIR_LAWS.as_ptr(),
            n_pair_laws: __DEMCAL_PAIR_LAWS.len(),
            last_error: Some($crate::glue::last_error),
        };

        /// The entry point: the declaration.
        $(#[cfg($entry_cfg)])?
        #[no_mangle]
        pub extern "C" fn demcal_plugin_declare() -> *const $crate::PluginDeclaration {
            &__DEMCAL_DECLARATION
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_is_stable_on_64_bit() {
        if core::mem::size_of::<usize>() == 8 {
            assert_eq!(HEADER_SIZE, 64);
            assert_eq!(LAYOUT.input_size, 56);
            assert_eq!(LAYOUT.output_size, 48);
            assert_eq!(LAYOUT.param_size, 64);
            assert_eq!(LAYOUT.law_size, 56);
            assert_eq!(LAYOUT.declaration_size, 56);
            assert_eq!(LAYOUT.pair_law_size, 96);
            assert_eq!(LAYOUT.point_size, 32);
            assert_eq!(LAYOUT.body_size, 64);
            assert_eq!(LAYOUT.properties_size, 72);
            assert_eq!(LAYOUT.kinematics_size, 184);
            assert_eq!(LAYOUT.contact_output_size, 80);
            assert_eq!(LAYOUT.run_size, 224);
        }
    }
}
