//! Contact laws loaded at run time from a library (`--plugin PATH`), through the C interface of
//! `demcal-plugin-abi` (no Rust type crosses the boundary).
//!
//! [`load_library`] opens the library and, before calling anything in it, reads its exported
//! header and refuses a foreign library (no header or a wrong magic), a different interface
//! version or different struct sizes. Only then is the entry point called; its laws are checked
//! (names, parameters) and inserted into the [`Registry`] with [`Origin::Library`], so they are
//! listed, chosen and checkpointed by name exactly like built-in ones. A name that is already
//! registered refuses the whole library. A loaded library is never unloaded (the handle is
//! leaked), so the function pointers kept stay valid for the life of the process.
//!
//! A library may also declare pair laws ([`abi::PairLawDecl`]): whole laws for one combination
//! of part names, which [`Registry::build_law`] picks for a contact spec naming exactly those
//! parts, as it picks a built-in fused kernel, and which run a whole run of pairs in one C call
//! ([`LoadedPairLaw`]). A library written in Rust builds them on [`export`].
//!
//! A checkpoint stores the law's name and parameters only: restoring it needs the same library
//! loaded again first (the registry's error then says so).

pub mod export;
mod pair_law;

pub use pair_law::{LibraryPairLaw, LoadedPairLaw};

use crate::contact::{ContactKinematics, HistoryKind, HistoryRun, NormalModel, NormalState};
use crate::error::{CoreError, Result};
use crate::material::PairProperties;
use crate::params::{ParamSpec, ParamValue, Params};
use crate::registry::{Builder, Entry, Origin, PluginInfo, PluginKind, Registry};
/// The C interface (re-exported for hosts and tests).
pub use demcal_plugin_abi as abi;
use std::borrow::Cow;
use std::ffi::{c_char, CStr};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// One normal law of a loaded library.
#[derive(Clone)]
pub struct LoadedLaw {
    inner: Arc<LawFns>,
}

struct LawFns {
    name: String,
    description: String,
    path: PathBuf,
    params: Vec<ParamSpec>,
    cohesive: bool,
    compute: abi::ComputeFn,
    max_gap: abi::MaxGapFn,
    last_error: abi::LastErrorFn,
}

/// What [`load_library`] loaded.
#[derive(Clone)]
pub struct LoadedPlugin {
    pub path: PathBuf,
    /// The plugin's own name and version, as it declares them.
    pub name: String,
    pub version: String,
    pub laws: Vec<LoadedLaw>,
    /// Its pair laws (whole laws for one combination of parts each).
    pub pair_laws: Vec<LibraryPairLaw>,
}

impl std::fmt::Debug for LoadedPlugin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoadedPlugin")
            .field("path", &self.path)
            .field("name", &self.name)
            .field("version", &self.version)
            .field("laws", &self.laws.iter().map(|l| l.name()).collect::<Vec<_>>())
            .field("pair_laws", &self.pair_laws.iter().map(|l| l.label()).collect::<Vec<_>>())
            .finish()
    }
}

fn plugin_err(path: &Path, reason: impl Into<String>) -> CoreError {
    CoreError::Plugin { path: path.to_path_buf(), reason: reason.into() }
}

/// A NUL-terminated string of the plugin, copied; `what` names it in errors.
///
/// # Safety
/// `p` is null or points to a NUL-terminated string that lives as long as the library.
unsafe fn owned_str(path: &Path, p: *const c_char, what: &str) -> Result<String> {
    if p.is_null() {
        return Err(plugin_err(path, format!("{what} is a null pointer; fix the plugin's declaration")));
    }
    unsafe { CStr::from_ptr(p) }.to_str().map(|s| s.to_string()).map_err(|_| plugin_err(path, format!("{what} is not UTF-8; fix the plugin's declaration")))
}

fn is_identifier(s: &str) -> bool {
    !s.is_empty() && s.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_') && !s.as_bytes()[0].is_ascii_digit()
}

/// Loads the contact laws of the library at `path` into `registry`.
///
/// Refuses, with a [`CoreError::Plugin`] naming the path, the problem and the fix: a missing
/// file, a file that is not a shared library, a library that is not a demcal plugin, a different
/// interface version or struct layout (checked before anything in the library is called), a
/// missing entry point, a bad declaration, and a law name already registered (nothing of the
/// library is registered then).
pub fn load_library(registry: &mut Registry, path: &Path) -> Result<LoadedPlugin> {
    if !path.exists() {
        return Err(plugin_err(
            path,
            "no such file; check the path, or build the plugin first (for the DMT example: `cargo build --release -p demcal-dmt-dynamic`)",
        ));
    }
    // SAFETY: loading runs the library's initializers; that is the contract of a plugin.
    let lib = unsafe { libloading::Library::new(path) }
        .map_err(|e| plugin_err(path, format!("cannot be loaded as a shared library ({e}); give the path of a demcal plugin built for this platform")))?;

    // 1. The header, as data: nothing in the library has been called yet.
    let header: abi::PluginHeader = {
        // SAFETY: a data symbol; we only take its address.
        let sym = unsafe { lib.get::<*const u8>(abi::HEADER_SYMBOL) }.map_err(|_| {
            plugin_err(path, "not a demcal plugin: it exports no `demcal_plugin_header`; a demcal plugin is a cdylib built against the demcal-plugin-abi crate")
        })?;
        // The value of a data symbol is its address.
        let base: *const u8 = *sym;
        if base.is_null() {
            return Err(plugin_err(path, "not a demcal plugin: its `demcal_plugin_header` symbol is null"));
        }
        // The magic first (8 bytes), then version and header size (the 16 bytes every
        // interface version keeps), and only for a matching version and size the rest.
        let mut first = [0u8; 16];
        unsafe { std::ptr::copy_nonoverlapping(base, first.as_mut_ptr(), 8) };
        if first[..8] != abi::MAGIC {
            return Err(plugin_err(
                path,
                "not a demcal plugin: its `demcal_plugin_header` does not start with the demcal magic; rebuild it against demcal-plugin-abi",
            ));
        }
        unsafe { std::ptr::copy_nonoverlapping(base.add(8), first.as_mut_ptr().add(8), 8) };
        let version = u32::from_ne_bytes(first[8..12].try_into().unwrap());
        let header_size = u32::from_ne_bytes(first[12..16].try_into().unwrap());
        if version != abi::INTERFACE_VERSION {
            return Err(plugin_err(
                path,
                format!(
                    "plugin interface version {version} but this demcal speaks version {}; rebuild the plugin against the demcal-plugin-abi of this demcal (or use the demcal it was built for)",
                    abi::INTERFACE_VERSION
                ),
            ));
        }
        if header_size != abi::HEADER_SIZE {
            return Err(plugin_err(path, format!("interface version {version} but a header of {header_size} bytes (demcal: {}); rebuild the plugin against the demcal-plugin-abi of this demcal", abi::HEADER_SIZE)));
        }
        unsafe { std::ptr::read_unaligned(base as *const abi::PluginHeader) }
    };
    if header.layout != abi::LAYOUT {
        return Err(plugin_err(
            path,
            format!(
                "interface version {} but different struct sizes (plugin {:?}, demcal {:?}); rebuild the plugin against the demcal-plugin-abi of this demcal",
                header.interface_version,
                header.layout,
                abi::LAYOUT
            ),
        ));
    }

    // 2. The entry point.
    let entry: abi::EntryPoint = unsafe { lib.get::<abi::EntryPoint>(abi::ENTRY_POINT) }.map(|s| *s).map_err(|_| {
        plugin_err(path, "it has a demcal header but no entry point `demcal_plugin_declare`; export `#[no_mangle] pub extern \"C\" fn demcal_plugin_declare() -> *const PluginDeclaration`")
    })?;
    // SAFETY: version and layout match, so the declaration has the layout we read.
    let decl_ptr = unsafe { entry() };
    if decl_ptr.is_null() {
        return Err(plugin_err(path, "`demcal_plugin_declare` returned a null declaration; fix the plugin"));
    }
    let decl = unsafe { *decl_ptr };
    let name = unsafe { owned_str(path, decl.plugin_name, "the plugin name")? };
    let last_error = decl.last_error.ok_or_else(|| plugin_err(path, "the declaration's `last_error` function is null; fix the plugin"))?;
    let version = unsafe { owned_str(path, decl.plugin_version, "the plugin version")? };
    if decl.n_normal_laws > 0 && decl.normal_laws.is_null() {
        return Err(plugin_err(path, "declares normal laws but their array is null; fix the plugin"));
    }
    let law_decls: &[abi::NormalLawDecl] =
        if decl.n_normal_laws == 0 { &[] } else { unsafe { std::slice::from_raw_parts(decl.normal_laws, decl.n_normal_laws) } };
    if decl.n_pair_laws > 0 && decl.pair_laws.is_null() {
        return Err(plugin_err(path, "declares pair laws but their array is null; fix the plugin"));
    }
    let pair_decls: &[abi::PairLawDecl] = if decl.n_pair_laws == 0 { &[] } else { unsafe { std::slice::from_raw_parts(decl.pair_laws, decl.n_pair_laws) } };
    if law_decls.is_empty() && pair_decls.is_empty() {
        return Err(plugin_err(path, format!("plugin `{name}` declares no contact laws; nothing to load")));
    }

    let mut laws = Vec::new();
    for (k, d) in law_decls.iter().enumerate() {
        let law_name = unsafe { owned_str(path, d.name, &format!("the name of law {k}"))? };
        if !is_identifier(&law_name) {
            return Err(plugin_err(path, format!("law name `{law_name}` must be lowercase letters, digits and `_`; rename it in the plugin")));
        }
        let description = unsafe { owned_str(path, d.description, &format!("the description of `{law_name}`"))? };
        if d.n_params > 0 && d.params.is_null() {
            return Err(plugin_err(path, format!("`{law_name}` declares parameters but their array is null; fix the plugin")));
        }
        let pdecls: &[abi::ParamDecl] = if d.n_params == 0 { &[] } else { unsafe { std::slice::from_raw_parts(d.params, d.n_params) } };
        let mut params = Vec::new();
        for p in pdecls {
            let pname = unsafe { owned_str(path, p.name, &format!("a parameter name of `{law_name}`"))? };
            let unit = unsafe { owned_str(path, p.unit, &format!("the unit of `{law_name}.{pname}`"))? };
            let pdesc = unsafe { owned_str(path, p.description, &format!("the description of `{law_name}.{pname}`"))? };
            if !is_identifier(&pname) || params.iter().any(|q: &ParamSpec| q.name == pname.as_str()) {
                return Err(plugin_err(path, format!("`{law_name}` declares the parameter `{pname}` twice or with a bad name; fix the plugin")));
            }
            if p.min.is_nan() || p.max.is_nan() || p.min > p.max {
                return Err(plugin_err(path, format!("`{law_name}.{pname}` has the empty range [{}, {}]; fix the plugin", p.min, p.max)));
            }
            let above = if p.min_inclusive != 0 { p.default_value >= p.min } else { p.default_value > p.min };
            let below = if p.max_inclusive != 0 { p.default_value <= p.max } else { p.default_value < p.max };
            if p.has_default != 0 && !(p.default_value.is_finite() && above && below) {
                return Err(plugin_err(path, format!("`{law_name}.{pname}` has the default {} outside its own range; fix the plugin", p.default_value)));
            }
            params.push(ParamSpec {
                name: Cow::Owned(pname),
                unit: Cow::Owned(unit),
                description: Cow::Owned(pdesc),
                kind: crate::params::ParamKind::Number { min: p.min, max: p.max, min_inclusive: p.min_inclusive != 0, max_inclusive: p.max_inclusive != 0 },
                default: (p.has_default != 0).then_some(ParamValue::Number(p.default_value)),
                derived: None,
            });
        }
        if laws.iter().any(|l: &LoadedLaw| l.inner.name == law_name) {
            return Err(plugin_err(path, format!("declares the law `{law_name}` twice; rename one in the plugin")));
        }
        let compute = d.compute.ok_or_else(|| plugin_err(path, format!("`{law_name}` has a null `compute` function; fix the plugin")))?;
        let max_gap = d.max_gap.ok_or_else(|| plugin_err(path, format!("`{law_name}` has a null `max_gap` function; fix the plugin")))?;
        laws.push(LoadedLaw {
            inner: Arc::new(LawFns { name: law_name, description, path: path.to_path_buf(), params, cohesive: d.cohesive != 0, compute, max_gap, last_error }),
        });
    }

    // 3. Names: refuse the whole library if any is taken.
    for l in &laws {
        if let Ok(old) = registry.get(PluginKind::Normal, &l.inner.name) {
            let first = match &old.info.origin {
                Origin::Builtin => "built into demcal".to_string(),
                Origin::Library(p) => format!("already loaded from {}", p.display()),
            };
            return Err(plugin_err(
                path,
                format!(
                    "normal law `{}` is {first}; a name can be registered once: rename the law in the plugin, or do not load the library twice",
                    l.inner.name
                ),
            ));
        }
    }
    // 4. Pair laws: their parts must be registered once this library's normal laws are.
    let mut pair_laws: Vec<LibraryPairLaw> = Vec::new();
    for (k, d) in pair_decls.iter().enumerate() {
        let part = |p: *const c_char, what: &str| unsafe { owned_str(path, p, &format!("the {what} part of pair law {k}")) };
        let normal = part(d.normal, "normal")?;
        let damping = part(d.damping, "damping")?;
        let tangential = part(d.tangential, "tangential")?;
        let rolling = if d.rolling.is_null() { None } else { Some(part(d.rolling, "rolling")?) };
        let label = [Some(&normal), Some(&damping), Some(&tangential), rolling.as_ref()].into_iter().flatten().cloned().collect::<Vec<_>>().join("+");
        let known =
            |kind: PluginKind, name: &str| (kind == PluginKind::Normal && laws.iter().any(|l| l.inner.name == name)) || registry.get(kind, name).is_ok();
        for (kind, name) in [
            (PluginKind::Normal, Some(&normal)),
            (PluginKind::Damping, Some(&damping)),
            (PluginKind::Tangential, Some(&tangential)),
            (PluginKind::Rolling, rolling.as_ref()),
        ] {
            if let Some(name) = name {
                if !known(kind, name) {
                    return Err(plugin_err(
                        path,
                        format!("pair law `{label}` names the {} `{name}`, which is neither built in nor a law of this plugin; declare it in the plugin, or load the library that has it first", kind.word()),
                    ));
                }
            }
        }
        let description = unsafe { owned_str(path, d.description, &format!("the description of pair law `{label}`"))? };
        if d.n_history > 0 && d.history.is_null() {
            return Err(plugin_err(path, format!("pair law `{label}` declares history slots but their array is null; fix the plugin")));
        }
        let kinds: &[u32] = if d.n_history == 0 { &[] } else { unsafe { std::slice::from_raw_parts(d.history, d.n_history) } };
        let history = kinds
            .iter()
            .map(|k| match *k {
                abi::HISTORY_SCALAR => Ok(HistoryKind::Scalar),
                abi::HISTORY_TANGENT_VECTOR => Ok(HistoryKind::TangentVector),
                other => {
                    Err(plugin_err(path, format!("pair law `{label}` declares the history kind {other}; use HISTORY_SCALAR (0) or HISTORY_TANGENT_VECTOR (1)")))
                }
            })
            .collect::<Result<Vec<_>>>()?;
        let missing = |what: &str| plugin_err(path, format!("pair law `{label}` has a null `{what}` function; fix the plugin"));
        let fns = pair_law::PairLawFns {
            normal,
            damping,
            tangential,
            rolling,
            description,
            path: path.to_path_buf(),
            history,
            create: d.create.ok_or_else(|| missing("create"))?,
            destroy: d.destroy.ok_or_else(|| missing("destroy"))?,
            evaluate_run: d.evaluate_run.ok_or_else(|| missing("evaluate_run"))?,
            evaluate_contact: d.evaluate_contact.ok_or_else(|| missing("evaluate_contact"))?,
            elastic_energy: d.elastic_energy.ok_or_else(|| missing("elastic_energy"))?,
            last_error,
        };
        let law = LibraryPairLaw { inner: Arc::new(fns) };
        let taken = pair_laws.iter().map(|o| (o.label(), o.path().to_path_buf())).chain(registry.pair_laws().map(|o| (o.label(), o.origin().to_path_buf())));
        if let Some((_, by)) = taken.into_iter().find(|(l, _)| *l == law.label()) {
            return Err(plugin_err(
                path,
                format!("a pair law for `{label}` is already declared (by {}); a combination of parts can have one pair law: drop one", by.display()),
            ));
        }
        pair_laws.push(law);
    }
    for l in &laws {
        let description = l.inner.description.clone();
        let law = l.clone();
        let builder: crate::registry::NormalBuilder = Arc::new(move |p: &Params| Ok(Arc::new(law.instance(p)) as Arc<dyn NormalModel>));
        registry.insert(Entry {
            info: PluginInfo {
                kind: PluginKind::Normal,
                name: l.inner.name.clone(),
                description,
                params: l.inner.params.clone(),
                origin: Origin::Library(path.to_path_buf()),
            },
            builder: Builder::Normal(builder),
        })?;
    }
    for l in &pair_laws {
        registry.insert_pair_law(Arc::new(l.clone()));
    }
    // Never unloaded: the function pointers above live as long as the process.
    std::mem::forget(lib);
    Ok(LoadedPlugin { path: path.to_path_buf(), name, version, laws, pair_laws })
}

impl LoadedLaw {
    pub fn name(&self) -> &str {
        &self.inner.name
    }
    pub fn params(&self) -> &[ParamSpec] {
        &self.inner.params
    }
    /// The law with validated parameters (what the registry's builder returns).
    pub fn instance(&self, params: &Params) -> DynamicNormal {
        let values = self.inner.params.iter().map(|s| params.number(&s.name)).collect();
        DynamicNormal { law: self.clone(), values }
    }

    fn last_error(&self) -> String {
        let mut buf = vec![0u8; 1024];
        let n = unsafe { (self.inner.last_error)(buf.as_mut_ptr(), buf.len()) };
        buf.truncate(n.min(1024));
        String::from_utf8_lossy(&buf).into_owned()
    }

    fn status(&self, code: i32) -> Result<()> {
        match code {
            abi::STATUS_OK => Ok(()),
            abi::STATUS_PANIC => {
                Err(plugin_err(&self.inner.path, format!("law `{}` panicked (caught inside the library): {}", self.inner.name, self.last_error())))
            }
            c => Err(plugin_err(&self.inner.path, format!("law `{}` failed with status {c}: {}", self.inner.name, self.last_error()))),
        }
    }
}

/// A loaded normal law with its parameter values: a [`NormalModel`] like any other.
#[derive(Clone)]
pub struct DynamicNormal {
    law: LoadedLaw,
    values: Vec<f64>,
}

impl std::fmt::Debug for DynamicNormal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DynamicNormal").field("law", &self.law.inner.name).field("params", &self.values).finish()
    }
}

thread_local! {
    /// The C inputs and outputs of a run of contacts (reused: a run allocates nothing).
    static CALL_BUFFERS: std::cell::RefCell<(Vec<abi::NormalInput>, Vec<abi::NormalOutput>)> = const { std::cell::RefCell::new((Vec::new(), Vec::new())) };
}

/// The normal state a C output says, `None` out of contact.
#[inline]
fn normal_state(o: &abi::NormalOutput) -> Option<NormalState> {
    (o.in_contact != 0).then_some(NormalState { force: o.force, contact_radius: o.contact_radius, stiffness: o.stiffness, pull_off: o.pull_off })
}

/// The C input of one contact.
#[inline]
pub fn normal_input(kin: &ContactKinematics, pair: &PairProperties) -> abi::NormalInput {
    abi::NormalInput { overlap: kin.overlap, r_star: kin.r_star, m_star: kin.m_star, v_n: kin.v_n, e_star: pair.e_star, g_star: pair.g_star, dt: kin.dt }
}

impl DynamicNormal {
    /// Evaluates many contacts in one call (the batched interface); an error if the library
    /// reports one (a panic inside it included).
    pub fn compute_batch(&self, inputs: &[abi::NormalInput], outputs: &mut [abi::NormalOutput]) -> Result<()> {
        assert_eq!(inputs.len(), outputs.len(), "one output per input");
        let code = unsafe { (self.law.inner.compute)(self.values.as_ptr(), self.values.len(), inputs.as_ptr(), outputs.as_mut_ptr(), inputs.len()) };
        self.law.status(code)
    }

    fn one(&self, kin: &ContactKinematics, pair: &PairProperties) -> abi::NormalOutput {
        let mut out = [abi::NormalOutput::default()];
        if let Err(e) = self.compute_batch(&[normal_input(kin, pair)], &mut out) {
            // The engine has no error path inside a step: stop with the library's message.
            panic!("{e}");
        }
        out[0]
    }
}

impl NormalModel for DynamicNormal {
    fn max_gap(&self, pair: &PairProperties, r_star: f64) -> f64 {
        let mut gap = 0.0;
        let code = unsafe { (self.law.inner.max_gap)(self.values.as_ptr(), self.values.len(), pair.e_star, r_star, &mut gap) };
        if let Err(e) = self.law.status(code) {
            panic!("{e}");
        }
        gap
    }
    #[inline]
    fn compute(&self, kin: &ContactKinematics, pair: &PairProperties, _history: &mut [f64]) -> Option<NormalState> {
        normal_state(&self.one(kin, pair))
    }
    /// The batched interface: one C call for the run (inputs and outputs in buffers kept per
    /// thread).
    fn compute_run(&self, kins: &[ContactKinematics], pair: &PairProperties, _history: &mut HistoryRun<'_>, out: &mut [Option<NormalState>]) {
        CALL_BUFFERS.with(|buffers| {
            let mut buffers = buffers.borrow_mut();
            let (inputs, outputs) = &mut *buffers;
            inputs.clear();
            inputs.extend(kins.iter().map(|kin| normal_input(kin, pair)));
            if outputs.len() < kins.len() {
                outputs.resize(kins.len(), abi::NormalOutput::default());
            }
            if let Err(e) = self.compute_batch(inputs, &mut outputs[..kins.len()]) {
                // The engine has no error path inside a step: stop with the library's message.
                panic!("{e}");
            }
            for (o, c) in out.iter_mut().zip(&outputs[..kins.len()]) {
                *o = normal_state(c);
            }
        })
    }
    fn elastic_energy(&self, kin: &ContactKinematics, pair: &PairProperties, _history: &[f64]) -> f64 {
        let o = self.one(kin, pair);
        if o.in_contact != 0 {
            o.energy
        } else {
            0.0
        }
    }
    fn is_cohesive(&self) -> bool {
        self.law.inner.cohesive
    }
}

/// Loads every library of `paths` in order (config `plugins = [...]`, repeated `--plugin`).
pub fn load_libraries(registry: &mut Registry, paths: &[PathBuf]) -> Result<Vec<LoadedPlugin>> {
    paths.iter().map(|p| load_library(registry, p)).collect()
}

/// The plugin libraries a scene config names in a top-level `plugins = ["libfoo.so", ...]`,
/// relative paths taken from the config's folder; load them with [`load_libraries`] before the
/// `[contact]` table is resolved.
pub fn plugin_paths(config: &toml::Table, config_dir: &Path) -> Result<Vec<PathBuf>> {
    let Some(v) = config.get("plugins") else { return Ok(Vec::new()) };
    let list = v
        .as_array()
        .ok_or_else(|| CoreError::config("`plugins` must be a list of library paths, e.g. plugins = [\"target/release/libdemcal_dmt_dynamic.so\"]"))?;
    list.iter()
        .map(|p| {
            let s = p.as_str().ok_or_else(|| CoreError::config(format!("`plugins` entries must be paths (strings), not {p}")))?;
            let p = Path::new(s);
            Ok(if p.is_absolute() { p.to_path_buf() } else { config_dir.join(p) })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plugin_paths_are_relative_to_the_config() {
        let t: toml::Table = "plugins = [\"lib/a.so\", \"/abs/b.so\"]".parse().unwrap();
        assert_eq!(plugin_paths(&t, Path::new("/cfg")).unwrap(), vec![PathBuf::from("/cfg/lib/a.so"), PathBuf::from("/abs/b.so")]);
        assert!(plugin_paths(&toml::Table::new(), Path::new(".")).unwrap().is_empty());
        assert!(plugin_paths(&"plugins = \"x.so\"".parse().unwrap(), Path::new(".")).is_err());
    }

    #[test]
    fn a_missing_library_is_a_clear_error() {
        let e = load_library(&mut Registry::empty(), Path::new("/no/such/plugin.so")).unwrap_err().to_string();
        assert!(e.contains("/no/such/plugin.so") && e.contains("no such file"), "{e}");
    }
}
