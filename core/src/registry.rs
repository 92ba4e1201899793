//! The one registry of names: contact-law parts, contact presets and rigs.
//!
//! Built-in plugins register at link time with [`inventory::submit!`] of a [`Registration`];
//! [`Registry::from_inventory`] collects them (sorted by name; a duplicate name is an error at
//! start-up). Libraries loaded at run time add entries with [`Registry::insert`]. Every lookup
//! goes through here, so compiled-in and loaded plugins are listed, chosen and reported alike.
//!
//! Note: inventory registers nothing from a crate that nothing links. The `demcal` facade crate
//! references every plugin crate, and a test checks the expected names are present.

use crate::contact::{ContactLaw, ContactModel, ContactSpec, DampingModel, FusedKernel, NormalModel, PartSpec, RollingModel, TangentialModel};
use crate::error::{CoreError, Result};
use crate::params::{ParamSpec, Params};
use crate::rig::Rig;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
pub enum PluginKind {
    Normal,
    Damping,
    Tangential,
    Rolling,
    /// A named composition of parts (`hertz_mindlin` = hertz + tsuji + mindlin).
    ContactPreset,
    Rig,
}

impl PluginKind {
    pub fn word(self) -> &'static str {
        match self {
            PluginKind::Normal => "normal law",
            PluginKind::Damping => "damping law",
            PluginKind::Tangential => "tangential law",
            PluginKind::Rolling => "rolling law",
            PluginKind::ContactPreset => "contact model",
            PluginKind::Rig => "rig",
        }
    }
    pub const ALL: [PluginKind; 6] =
        [PluginKind::ContactPreset, PluginKind::Normal, PluginKind::Damping, PluginKind::Tangential, PluginKind::Rolling, PluginKind::Rig];
}

impl fmt::Display for PluginKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.word())
    }
}

/// Where a plugin came from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub enum Origin {
    Builtin,
    Library(PathBuf),
}

/// What the registry knows of a plugin, for listing and errors.
#[derive(Clone, Debug, Serialize)]
pub struct PluginInfo {
    pub kind: PluginKind,
    pub name: String,
    pub description: String,
    pub params: Vec<ParamSpec>,
    pub origin: Origin,
}

pub type NormalBuilder = Arc<dyn Fn(&Params) -> Result<Arc<dyn NormalModel>> + Send + Sync>;
pub type DampingBuilder = Arc<dyn Fn(&Params) -> Result<Arc<dyn DampingModel>> + Send + Sync>;
pub type TangentialBuilder = Arc<dyn Fn(&Params) -> Result<Arc<dyn TangentialModel>> + Send + Sync>;
pub type RollingBuilder = Arc<dyn Fn(&Params) -> Result<Arc<dyn RollingModel>> + Send + Sync>;
pub type RigBuilder = Arc<dyn Fn(&toml::Table, &Registry) -> Result<Box<dyn Rig>> + Send + Sync>;

/// The parts of a preset by name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PresetParts {
    pub normal: &'static str,
    pub damping: &'static str,
    pub tangential: &'static str,
    pub rolling: Option<&'static str>,
}

#[derive(Clone)]
pub enum Builder {
    Normal(NormalBuilder),
    Damping(DampingBuilder),
    Tangential(TangentialBuilder),
    Rolling(RollingBuilder),
    Preset(PresetParts),
    Rig(RigBuilder),
}

/// A link-time registration, submitted with `inventory::submit!`.
pub struct Registration {
    pub name: &'static str,
    pub description: &'static str,
    pub params: &'static [ParamSpec],
    pub builder: StaticBuilder,
}

/// Builders as plain function pointers (what a `static` can hold).
pub enum StaticBuilder {
    Normal(fn(&Params) -> Result<Arc<dyn NormalModel>>),
    Damping(fn(&Params) -> Result<Arc<dyn DampingModel>>),
    Tangential(fn(&Params) -> Result<Arc<dyn TangentialModel>>),
    Rolling(fn(&Params) -> Result<Arc<dyn RollingModel>>),
    Preset(PresetParts),
    Rig(fn(&toml::Table, &Registry) -> Result<Box<dyn Rig>>),
}

impl StaticBuilder {
    fn kind(&self) -> PluginKind {
        match self {
            StaticBuilder::Normal(_) => PluginKind::Normal,
            StaticBuilder::Damping(_) => PluginKind::Damping,
            StaticBuilder::Tangential(_) => PluginKind::Tangential,
            StaticBuilder::Rolling(_) => PluginKind::Rolling,
            StaticBuilder::Preset(_) => PluginKind::ContactPreset,
            StaticBuilder::Rig(_) => PluginKind::Rig,
        }
    }
    fn to_builder(&self) -> Builder {
        match *self {
            StaticBuilder::Normal(f) => Builder::Normal(Arc::new(f)),
            StaticBuilder::Damping(f) => Builder::Damping(Arc::new(f)),
            StaticBuilder::Tangential(f) => Builder::Tangential(Arc::new(f)),
            StaticBuilder::Rolling(f) => Builder::Rolling(Arc::new(f)),
            StaticBuilder::Preset(p) => Builder::Preset(p),
            StaticBuilder::Rig(f) => Builder::Rig(Arc::new(f)),
        }
    }
}

inventory::collect!(Registration);

#[derive(Clone)]
pub struct Entry {
    pub info: PluginInfo,
    pub builder: Builder,
}

/// The registry. Cheap to clone (builders are shared).
#[derive(Clone, Default)]
pub struct Registry {
    entries: BTreeMap<(PluginKind, String), Entry>,
    /// Never pick a fused kernel (for tests and benchmarks of the composed path).
    composed_only: bool,
    /// The pair laws of loaded libraries (whole laws for one combination of parts each).
    pair_laws: Vec<Arc<dyn ExternalPairLaw>>,
}

/// A whole contact law for one combination of part names that comes from outside the binary
/// (a loaded library's pair law): the registry picks it for a spec that names exactly its
/// parts, as it picks a built-in fused kernel.
pub trait ExternalPairLaw: Send + Sync {
    /// `normal+damping+tangential[+rolling]`, as [`ContactSpec::label`] writes it.
    fn label(&self) -> String;
    fn description(&self) -> &str;
    /// Where it comes from (a library's path).
    fn origin(&self) -> &std::path::Path;
    /// Whether `spec` names exactly its parts.
    fn matches(&self, spec: &ContactSpec) -> bool;
    /// The law for `spec`, with its parts' parameter values ([`Registry::part_values`]) and
    /// its normal part (which gives the gap the law reaches).
    fn instantiate(&self, spec: &ContactSpec, values: &[f64], normal: Arc<dyn NormalModel>) -> Result<Arc<dyn ContactLaw>>;
}

/// The parts a contact table may name, in the fixed order.
const PART_KEYS: [(&str, PluginKind); 4] =
    [("normal", PluginKind::Normal), ("damping", PluginKind::Damping), ("tangential", PluginKind::Tangential), ("rolling", PluginKind::Rolling)];

impl Registry {
    /// An empty registry.
    pub fn empty() -> Self {
        Registry::default()
    }

    /// Every plugin registered at link time, sorted by name. Duplicate names are an error.
    pub fn from_inventory() -> Result<Self> {
        let mut r = Registry::empty();
        for reg in inventory::iter::<Registration> {
            let info = PluginInfo {
                kind: reg.builder.kind(),
                name: reg.name.to_string(),
                description: reg.description.to_string(),
                params: reg.params.to_vec(),
                origin: Origin::Builtin,
            };
            r.insert(Entry { info, builder: reg.builder.to_builder() })?;
        }
        for kernel in inventory::iter::<FusedKernel> {
            r.check_fused_kernel(kernel)?;
        }
        Ok(r)
    }

    /// A fused kernel stands for registered parts: one naming a part that is not built in
    /// (a misspelt name, say) would never be picked, and its contacts would run the composed
    /// parts instead, silently slower. An error naming the kernel and the missing parts.
    fn check_fused_kernel(&self, kernel: &FusedKernel) -> Result<()> {
        let parts = [
            (PluginKind::Normal, Some(kernel.normal)),
            (PluginKind::Damping, Some(kernel.damping)),
            (PluginKind::Tangential, Some(kernel.tangential)),
            (PluginKind::Rolling, kernel.rolling),
        ];
        let missing: Vec<String> = parts
            .iter()
            .filter_map(|(kind, name)| name.map(|n| (kind, n)))
            .filter(|(kind, name)| self.entries.get(&(**kind, name.to_string())).is_none_or(|e| e.info.origin != Origin::Builtin))
            .map(|(kind, name)| format!("{} `{name}`", kind.word()))
            .collect();
        if missing.is_empty() {
            return Ok(());
        }
        let label = parts.iter().filter_map(|(_, n)| *n).collect::<Vec<_>>().join("+");
        Err(CoreError::config(format!(
            "the fused kernel `{label}` names parts that are not registered: {}; register them, or fix the names in the kernel's `FusedKernel`",
            missing.join(", ")
        )))
    }

    /// Adds an entry (a dynamically loaded law, for instance); a taken name is an error.
    pub fn insert(&mut self, entry: Entry) -> Result<()> {
        let key = (entry.info.kind, entry.info.name.clone());
        if let Some(old) = self.entries.get(&key) {
            let show = |o: &Origin| match o {
                Origin::Builtin => "built in".to_string(),
                Origin::Library(p) => format!("library {}", p.display()),
            };
            return Err(CoreError::DuplicateName {
                kind: entry.info.kind.word().into(),
                name: entry.info.name.clone(),
                first: show(&old.info.origin),
                second: show(&entry.info.origin),
            });
        }
        self.entries.insert(key, entry);
        Ok(())
    }

    /// All entries, by kind then name.
    pub fn iter(&self) -> impl Iterator<Item = &Entry> {
        self.entries.values()
    }

    pub fn names(&self, kind: PluginKind) -> Vec<String> {
        self.entries.keys().filter(|(k, _)| *k == kind).map(|(_, n)| n.clone()).collect()
    }

    /// The entry of `kind` named `name`, or an error listing the registered names.
    pub fn get(&self, kind: PluginKind, name: &str) -> Result<&Entry> {
        self.entries.get(&(kind, name.to_string())).ok_or_else(|| CoreError::UnknownName {
            kind: kind.word().into(),
            name: name.into(),
            known: self.names(kind),
        })
    }

    pub fn build_normal(&self, spec: &PartSpec) -> Result<Arc<dyn NormalModel>> {
        match &self.get(PluginKind::Normal, &spec.name)?.builder {
            Builder::Normal(b) => b(&spec.params),
            _ => unreachable!(),
        }
    }
    pub fn build_damping(&self, spec: &PartSpec) -> Result<Arc<dyn DampingModel>> {
        match &self.get(PluginKind::Damping, &spec.name)?.builder {
            Builder::Damping(b) => b(&spec.params),
            _ => unreachable!(),
        }
    }
    pub fn build_tangential(&self, spec: &PartSpec) -> Result<Arc<dyn TangentialModel>> {
        match &self.get(PluginKind::Tangential, &spec.name)?.builder {
            Builder::Tangential(b) => b(&spec.params),
            _ => unreachable!(),
        }
    }
    pub fn build_rolling(&self, spec: &PartSpec) -> Result<Arc<dyn RollingModel>> {
        match &self.get(PluginKind::Rolling, &spec.name)?.builder {
            Builder::Rolling(b) => b(&spec.params),
            _ => unreachable!(),
        }
    }

    /// The law of a spec as the engine runs it (a run's start and a checkpoint's restore): the fused kernel registered for exactly these
    /// parts when there is one (same numbers, fewer virtual calls), else the parts composed
    /// through their trait objects.
    pub fn build_law(&self, spec: &ContactSpec) -> Result<Arc<dyn ContactLaw>> {
        let composed = self.build_contact(spec)?; // validates every part and its parameters
        if let Some(kernel) = self.fused_kernel(spec) {
            return (kernel.build)(spec);
        }
        if let Some(law) = self.pair_law(spec) {
            let values = self.part_values(spec)?;
            return law.instantiate(spec, &values, self.build_normal(&spec.normal)?);
        }
        Ok(Arc::new(composed))
    }

    /// Adds a loaded library's pair law (`demcal_core::dynamic::load_library` checks it first).
    pub fn insert_pair_law(&mut self, law: Arc<dyn ExternalPairLaw>) {
        self.pair_laws.push(law);
    }

    /// The pair laws of loaded libraries.
    pub fn pair_laws(&self) -> impl Iterator<Item = &dyn ExternalPairLaw> {
        self.pair_laws.iter().map(|l| l.as_ref())
    }

    /// The loaded pair law for exactly the parts of `spec`, where no built-in fused kernel is
    /// (and fused kernels are not turned off).
    pub fn pair_law(&self, spec: &ContactSpec) -> Option<&dyn ExternalPairLaw> {
        if self.composed_only || self.fused_kernel(spec).is_some() {
            return None;
        }
        self.pair_laws.iter().map(|l| l.as_ref()).find(|l| l.matches(spec))
    }

    /// The parameter values of a spec's parts as a pair law of the C interface takes them: the
    /// parts in the order normal, damping, tangential, rolling, each part's parameters in the
    /// order it declares them; a number as it is, a flag as 0 or 1, a word as its index among
    /// the choices.
    pub fn part_values(&self, spec: &ContactSpec) -> Result<Vec<f64>> {
        let mut values = Vec::new();
        let parts = [
            (PluginKind::Normal, Some(&spec.normal)),
            (PluginKind::Damping, Some(&spec.damping)),
            (PluginKind::Tangential, Some(&spec.tangential)),
            (PluginKind::Rolling, spec.rolling.as_ref()),
        ];
        for (kind, part) in parts {
            let Some(part) = part else { continue };
            for p in &self.get(kind, &part.name)?.info.params {
                values.push(match &p.kind {
                    crate::params::ParamKind::Number { .. } => part.params.number(&p.name),
                    crate::params::ParamKind::Bool => part.params.flag(&p.name) as u8 as f64,
                    crate::params::ParamKind::Choice(words) => {
                        let w = part.params.text(&p.name);
                        words.iter().position(|c| c == w).unwrap_or(usize::MAX) as f64
                    }
                    other => return Err(CoreError::config(format!("{kind} `{}`: parameter `{}` is {other:?}, not a number, flag or word", part.name, p.name))),
                });
            }
        }
        Ok(values)
    }

    /// With `false`, [`Registry::build_law`] composes the parts through their trait objects
    /// even where a fused kernel exists (to test and benchmark the two against each other).
    pub fn set_fused_kernels(&mut self, enabled: bool) {
        self.composed_only = !enabled;
    }

    /// Every fused kernel linked in.
    pub fn fused_kernels() -> impl Iterator<Item = &'static FusedKernel> {
        inventory::iter::<FusedKernel>.into_iter()
    }

    /// The fused kernel for the parts of `spec`, if one is registered and every part is the
    /// built-in one of that name.
    pub fn fused_kernel(&self, spec: &ContactSpec) -> Option<&'static FusedKernel> {
        if self.composed_only {
            return None;
        }
        let builtin = |kind: PluginKind, name: &str| self.get(kind, name).map(|e| e.info.origin == Origin::Builtin).unwrap_or(false);
        if !(builtin(PluginKind::Normal, &spec.normal.name)
            && builtin(PluginKind::Damping, &spec.damping.name)
            && builtin(PluginKind::Tangential, &spec.tangential.name))
        {
            return None;
        }
        if let Some(r) = &spec.rolling {
            if !builtin(PluginKind::Rolling, &r.name) {
                return None;
            }
        }
        inventory::iter::<FusedKernel>.into_iter().find(|k| {
            k.normal == spec.normal.name
                && k.damping == spec.damping.name
                && k.tangential == spec.tangential.name
                && k.rolling == spec.rolling.as_ref().map(|r| r.name.as_str())
        })
    }

    /// The parts of a spec composed through their trait objects (validates every part).
    pub fn build_contact(&self, spec: &ContactSpec) -> Result<ContactModel> {
        let missing = |e: CoreError| {
            match e {
            CoreError::UnknownName { kind, name, known } => CoreError::config(format!(
                "contact model `{}` needs the {kind} `{name}`, which is not registered (registered {kind}s: {}); if `{name}` comes from a plugin library, load that library first (`--plugin PATH`)",
                spec.label(),
                known.join(", ")
            )),
            e => e,
        }
        };
        let normal = self.build_normal(&spec.normal).map_err(missing)?;
        let damping = self.build_damping(&spec.damping).map_err(missing)?;
        let tangential = self.build_tangential(&spec.tangential).map_err(missing)?;
        let rolling = spec.rolling.as_ref().map(|r| self.build_rolling(r)).transpose().map_err(missing)?;
        ContactModel::new(spec.clone(), normal, damping, tangential, rolling)
    }

    /// Resolves a contact table of a config into a spec:
    ///
    /// ```toml
    /// [contact]
    /// type = "hertz_mindlin"                  # a preset (optional when all parts are named)
    /// normal = { type = "jkr", surface_energy_j_m2 = 0.05 }   # replace or configure a part
    /// rolling = { type = "epsd" }             # "none" for no rolling part
    /// surface_energy_j_m2 = 0.05              # a loose key goes to the one part declaring it
    /// ```
    pub fn resolve_contact(&self, table: &toml::Table) -> Result<ContactSpec> {
        let mut names: [Option<String>; 4] = [None, None, None, None];
        let mut tables: [toml::Table; 4] = Default::default();
        if let Some(preset) = table.get("type") {
            let preset = preset.as_str().ok_or_else(|| CoreError::config("contact `type` must be a string naming a contact model"))?;
            let Builder::Preset(parts) = &self.get(PluginKind::ContactPreset, preset)?.builder else { unreachable!() };
            names[0] = Some(parts.normal.into());
            names[1] = Some(parts.damping.into());
            names[2] = Some(parts.tangential.into());
            names[3] = parts.rolling.map(Into::into);
        }
        for (slot, (key, _)) in PART_KEYS.iter().enumerate() {
            match table.get(*key) {
                None => {}
                Some(toml::Value::String(s)) => names[slot] = Some(s.clone()),
                Some(toml::Value::Table(t)) => {
                    if let Some(ty) = t.get("type") {
                        names[slot] = Some(ty.as_str().ok_or_else(|| CoreError::config(format!("contact.{key}.type must be a string")))?.to_string());
                    }
                    tables[slot] = t.clone();
                }
                Some(other) => return Err(CoreError::config(format!("contact.{key} must be a law name or a table, not {other}"))),
            }
        }
        if names[3].as_deref() == Some("none") {
            names[3] = None;
        }
        // Route loose keys to the part that declares them.
        for (key, value) in table {
            if key == "type" || key == "pair" || key == "materials" || PART_KEYS.iter().any(|(k, _)| k == key) {
                continue;
            }
            let mut owners = Vec::new();
            for (slot, (_, kind)) in PART_KEYS.iter().enumerate() {
                if let Some(n) = &names[slot] {
                    if self.get(*kind, n)?.info.params.iter().any(|p| p.name == key.as_str()) {
                        owners.push(slot);
                    }
                }
            }
            match owners.as_slice() {
                [slot] => {
                    tables[*slot].insert(key.clone(), value.clone());
                }
                [] => {
                    let parts: Vec<String> = names.iter().flatten().cloned().collect();
                    return Err(CoreError::UnknownParameter {
                        owner: format!("contact model ({})", parts.join("+")),
                        param: key.clone(),
                        known: self.contact_param_names(&names)?,
                    });
                }
                _ => return Err(CoreError::config(format!("contact key `{key}` is declared by several parts; put it in the part's own table"))),
            }
        }
        let mut parts: Vec<Option<PartSpec>> = Vec::new();
        for (slot, (key, kind)) in PART_KEYS.iter().enumerate() {
            match &names[slot] {
                None if slot == 3 => parts.push(None),
                None => {
                    return Err(CoreError::config(format!(
                        "contact model has no {key} part; name a preset with `type = ...` (one of: {}) or set `{key} = {{ type = ... }}` (one of: {})",
                        self.names(PluginKind::ContactPreset).join(", "),
                        self.names(*kind).join(", ")
                    )))
                }
                Some(name) => {
                    let entry = self.get(*kind, name)?;
                    let params = Params::from_table(&format!("{} `{}`", kind.word(), name), &entry.info.params, &tables[slot])?;
                    parts.push(Some(PartSpec { name: name.clone(), params }));
                }
            }
        }
        let mut it = parts.into_iter();
        Ok(ContactSpec {
            normal: it.next().flatten().unwrap(),
            damping: it.next().flatten().unwrap(),
            tangential: it.next().flatten().unwrap(),
            rolling: it.next().flatten(),
        })
    }

    fn contact_param_names(&self, names: &[Option<String>; 4]) -> Result<Vec<String>> {
        let mut out = Vec::new();
        for (slot, (_, kind)) in PART_KEYS.iter().enumerate() {
            if let Some(n) = &names[slot] {
                out.extend(self.get(*kind, n)?.info.params.iter().map(|p| p.name.to_string()));
            }
        }
        if out.is_empty() {
            out.push("(none)".into());
        }
        Ok(out)
    }

    /// Builds the rig named by `table["type"]`.
    pub fn build_rig(&self, table: &toml::Table) -> Result<Box<dyn Rig>> {
        let name = table
            .get("type")
            .and_then(|v| v.as_str())
            .ok_or_else(|| CoreError::config(format!("a rig table needs `type = \"...\"`, one of: {}", self.names(PluginKind::Rig).join(", "))))?;
        match &self.get(PluginKind::Rig, name)?.builder {
            Builder::Rig(b) => b(table, self),
            _ => unreachable!(),
        }
    }
}
