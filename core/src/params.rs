//! Declared, validated parameters of plugins (contact-law parts and rigs).
//!
//! A plugin declares its parameters once as [`ParamSpec`]s (name with unit suffix, unit, range,
//! default). A config table is validated against them exactly once, at build time
//! ([`Params::from_table`]); the hot loop then reads plain numbers.

use crate::error::{CoreError, Result};
use serde::{Deserialize, Serialize};
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fmt;

pub type Name = Cow<'static, str>;

/// The type and valid values of one parameter.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum ParamKind {
    /// A real number in a range; the bounds may be open or closed, infinite for none.
    Number {
        min: f64,
        max: f64,
        min_inclusive: bool,
        max_inclusive: bool,
    },
    /// A whole number (a count, a seed) in a range.
    Integer {
        min: f64,
        max: f64,
        min_inclusive: bool,
        max_inclusive: bool,
    },
    Bool,
    /// One of a fixed list of words.
    Choice(Words),
    /// A list of at least `min_len` real numbers, each in the range.
    Numbers {
        min: f64,
        max: f64,
        min_inclusive: bool,
        max_inclusive: bool,
        min_len: usize,
    },
    /// Any word (a name).
    Text,
    /// A table checked against its own parameters where it is used (a contact model's table,
    /// checked against the laws' parameters).
    Table,
}

/// The words of a [`ParamKind::Choice`]: borrowed in a `const` spec, owned where they are read
/// from elsewhere.
#[derive(Clone, Debug)]
pub enum Words {
    Static(&'static [&'static str]),
    Owned(Vec<String>),
}

impl Words {
    pub fn iter(&self) -> impl Iterator<Item = &str> {
        let (a, b): (&[&str], &[String]) = match self {
            Words::Static(w) => (w, &[]),
            Words::Owned(w) => (&[], w),
        };
        a.iter().copied().chain(b.iter().map(String::as_str))
    }
    pub fn first(&self) -> Option<&str> {
        self.iter().next()
    }
    pub fn contains(&self, word: &str) -> bool {
        self.iter().any(|w| w == word)
    }
}

impl PartialEq for Words {
    fn eq(&self, other: &Self) -> bool {
        self.iter().eq(other.iter())
    }
}

impl Serialize for Words {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.collect_seq(self.iter())
    }
}

impl<'de> Deserialize<'de> for Words {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        Ok(Words::Owned(Vec::deserialize(d)?))
    }
}

/// A value: a given one, or a default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum ParamValue {
    Number(f64),
    Integer(i64),
    Bool(bool),
    Text(Name),
    Numbers(Cow<'static, [f64]>),
}

impl fmt::Display for ParamValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParamValue::Number(x) => write!(f, "{x}"),
            ParamValue::Integer(i) => write!(f, "{i}"),
            ParamValue::Bool(b) => write!(f, "{b}"),
            ParamValue::Text(s) => write!(f, "\"{s}\""),
            ParamValue::Numbers(v) => write!(f, "[{}]", v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(", ")),
        }
    }
}

impl ParamValue {
    /// As a TOML value (a number as a float, a whole number as an integer).
    pub fn to_toml(&self) -> toml::Value {
        match self {
            ParamValue::Number(x) => toml::Value::Float(*x),
            ParamValue::Integer(i) => toml::Value::Integer(*i),
            ParamValue::Bool(b) => toml::Value::Boolean(*b),
            ParamValue::Text(s) => toml::Value::String(s.to_string()),
            ParamValue::Numbers(v) => toml::Value::Array(v.iter().map(|x| toml::Value::Float(*x)).collect()),
        }
    }
}

/// One declared parameter of a plugin.
///
/// Built in `const` context with a builder; a parameter without a default is required unless
/// [`ParamSpec::derived`] says how it is worked out:
///
/// ```
/// use demcal_core::params::ParamSpec;
/// const SPECS: &[ParamSpec] = &[
///     ParamSpec::number("restitution", "-", "coefficient of restitution").above(0.0).at_most(1.0).default(0.5),
///     ParamSpec::number("stiffness_n_m", "N/m", "normal stiffness").above(0.0),
///     ParamSpec::integer("trials", "-", "trials per disk").at_least(1.0).default_int(10),
///     ParamSpec::choice("shape", "-", "particle shape", &["sphere", "capsule"]).default_word("sphere"),
///     ParamSpec::numbers("fractions", "-", "normal stresses as fractions").above(0.0).below(1.0).min_len(2).default_numbers(&[0.4, 0.6]),
///     ParamSpec::number("length_d", "d", "cell length").above(0.0).derived("the profile's"),
///     ParamSpec::flag("hysteretic", "bond at first touch only", false),
/// ];
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParamSpec {
    /// The key in the config, with its unit in the name (`surface_energy_j_m2`); a key of a
    /// nested table is dotted (`particles.mean_diameter_m`).
    pub name: Name,
    /// The unit in words (`J/m^2`), or `-` for a pure number.
    pub unit: Name,
    pub description: Name,
    pub kind: ParamKind,
    pub default: Option<ParamValue>,
    /// How an unset parameter without a default is worked out from other settings (`the
    /// profile's: quick 12, standard 20`); such a parameter is optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub derived: Option<Name>,
}

impl ParamSpec {
    const fn new(name: &'static str, unit: &'static str, description: &'static str, kind: ParamKind) -> Self {
        ParamSpec { name: Cow::Borrowed(name), unit: Cow::Borrowed(unit), description: Cow::Borrowed(description), kind, default: None, derived: None }
    }
    /// A real parameter, any finite number until bounded with [`above`](Self::above),
    /// [`at_least`](Self::at_least), [`below`](Self::below), [`at_most`](Self::at_most);
    /// required until given a [`default`](Self::default).
    pub const fn number(name: &'static str, unit: &'static str, description: &'static str) -> Self {
        Self::new(name, unit, description, ParamKind::Number { min: f64::NEG_INFINITY, max: f64::INFINITY, min_inclusive: false, max_inclusive: false })
    }
    /// A whole-number parameter (bounded like a number, defaulted with [`default_int`](Self::default_int)).
    pub const fn integer(name: &'static str, unit: &'static str, description: &'static str) -> Self {
        Self::new(name, unit, description, ParamKind::Integer { min: f64::NEG_INFINITY, max: f64::INFINITY, min_inclusive: false, max_inclusive: false })
    }
    /// A list of real numbers (bounded like a number, each element; [`min_len`](Self::min_len),
    /// [`default_numbers`](Self::default_numbers)).
    pub const fn numbers(name: &'static str, unit: &'static str, description: &'static str) -> Self {
        Self::new(
            name,
            unit,
            description,
            ParamKind::Numbers { min: f64::NEG_INFINITY, max: f64::INFINITY, min_inclusive: false, max_inclusive: false, min_len: 0 },
        )
    }
    /// One of `words` (defaulted with [`default_word`](Self::default_word)).
    pub const fn choice(name: &'static str, unit: &'static str, description: &'static str, words: &'static [&'static str]) -> Self {
        Self::new(name, unit, description, ParamKind::Choice(Words::Static(words)))
    }
    /// Any word (a name).
    pub const fn text(name: &'static str, description: &'static str) -> Self {
        Self::new(name, "-", description, ParamKind::Text)
    }
    /// A table checked where it is used (a contact model by name and its parameters).
    pub const fn table(name: &'static str, description: &'static str) -> Self {
        Self::new(name, "-", description, ParamKind::Table)
    }
    pub const fn flag(name: &'static str, description: &'static str, default: bool) -> Self {
        Self::new(name, "-", description, ParamKind::Bool).with_default(ParamValue::Bool(default))
    }

    /// Values must exceed `min`.
    pub const fn above(self, min: f64) -> Self {
        self.bound(Some((min, false)), None)
    }
    /// Values must be at least `min`.
    pub const fn at_least(self, min: f64) -> Self {
        self.bound(Some((min, true)), None)
    }
    /// Values must be less than `max`.
    pub const fn below(self, max: f64) -> Self {
        self.bound(None, Some((max, false)))
    }
    /// Values must be at most `max`.
    pub const fn at_most(self, max: f64) -> Self {
        self.bound(None, Some((max, true)))
    }
    /// A list must hold at least `n` numbers.
    pub const fn min_len(self, n: usize) -> Self {
        let kind = match &self.kind {
            ParamKind::Numbers { min, max, min_inclusive, max_inclusive, .. } => {
                ParamKind::Numbers { min: *min, max: *max, min_inclusive: *min_inclusive, max_inclusive: *max_inclusive, min_len: n }
            }
            _ => panic!("min_len applies to a list of numbers"),
        };
        self.set_kind(kind)
    }
    /// The default of a real parameter.
    pub const fn default(self, x: f64) -> Self {
        self.with_default(ParamValue::Number(x))
    }
    /// The default of a whole-number parameter.
    pub const fn default_int(self, i: i64) -> Self {
        self.with_default(ParamValue::Integer(i))
    }
    /// The default of a choice or a word.
    pub const fn default_word(self, word: &'static str) -> Self {
        self.with_default(ParamValue::Text(Cow::Borrowed(word)))
    }
    /// The default of a list of numbers.
    pub const fn default_numbers(self, list: &'static [f64]) -> Self {
        self.with_default(ParamValue::Numbers(Cow::Borrowed(list)))
    }
    /// An optional parameter whose unset value is worked out as `how` says.
    pub const fn derived(self, how: &'static str) -> Self {
        let mut this = std::mem::ManuallyDrop::new(self);
        let p = (&raw mut this).cast::<ParamSpec>();
        // SAFETY: `p` points at the live spec inside `this`, which is never dropped; the field
        // written over is left undropped (specs built in const context own nothing).
        unsafe { std::ptr::write(&raw mut (*p).derived, Some(Cow::Borrowed(how))) };
        std::mem::ManuallyDrop::into_inner(this)
    }

    // The builder replaces fields in place: a `const fn` may not drop the value it replaces.
    const fn with_default(self, value: ParamValue) -> Self {
        let mut this = std::mem::ManuallyDrop::new(self);
        let p = (&raw mut this).cast::<ParamSpec>();
        // SAFETY: as in `derived`.
        unsafe { std::ptr::write(&raw mut (*p).default, Some(value)) };
        std::mem::ManuallyDrop::into_inner(this)
    }
    const fn set_kind(self, kind: ParamKind) -> Self {
        let mut this = std::mem::ManuallyDrop::new(self);
        let p = (&raw mut this).cast::<ParamSpec>();
        // SAFETY: as in `derived`.
        unsafe { std::ptr::write(&raw mut (*p).kind, kind) };
        std::mem::ManuallyDrop::into_inner(this)
    }

    const fn bound(self, lower: Option<(f64, bool)>, upper: Option<(f64, bool)>) -> Self {
        let (mut lo, mut lo_in, mut hi, mut hi_in, len) = match &self.kind {
            ParamKind::Number { min, max, min_inclusive, max_inclusive } => (*min, *min_inclusive, *max, *max_inclusive, None),
            ParamKind::Integer { min, max, min_inclusive, max_inclusive } => (*min, *min_inclusive, *max, *max_inclusive, Some(usize::MAX)),
            ParamKind::Numbers { min, max, min_inclusive, max_inclusive, min_len } => (*min, *min_inclusive, *max, *max_inclusive, Some(*min_len)),
            _ => panic!("bounds apply to numbers, whole numbers and lists of numbers"),
        };
        if let Some((x, inclusive)) = lower {
            lo = x;
            lo_in = inclusive;
        }
        if let Some((x, inclusive)) = upper {
            hi = x;
            hi_in = inclusive;
        }
        let kind = match len {
            None => ParamKind::Number { min: lo, max: hi, min_inclusive: lo_in, max_inclusive: hi_in },
            Some(usize::MAX) => ParamKind::Integer { min: lo, max: hi, min_inclusive: lo_in, max_inclusive: hi_in },
            Some(min_len) => ParamKind::Numbers { min: lo, max: hi, min_inclusive: lo_in, max_inclusive: hi_in, min_len },
        };
        self.set_kind(kind)
    }

    /// A real parameter in `[min, max]` with a default.
    pub const fn number_or(name: &'static str, unit: &'static str, description: &'static str, min: f64, max: f64, default: f64) -> Self {
        Self::number(name, unit, description).at_least(min).at_most(max).default(default)
    }
    /// A real parameter in `(0, inf)`, required.
    pub const fn positive(name: &'static str, unit: &'static str, description: &'static str) -> Self {
        Self::number(name, unit, description).above(0.0)
    }
    /// A real parameter in `(0, inf)` with a default.
    pub const fn positive_or(name: &'static str, unit: &'static str, description: &'static str, default: f64) -> Self {
        Self::positive(name, unit, description).default(default)
    }

    /// Whether an unset parameter is an error (no default and not derived).
    pub fn required(&self) -> bool {
        self.default.is_none() && self.derived.is_none()
    }

    /// The range and unit in words, as used in error messages and `plugins list`.
    pub fn describe_range(&self) -> String {
        let interval = |min: f64, max: f64, min_inclusive: bool, max_inclusive: bool| {
            let lo = if min_inclusive { '[' } else { '(' };
            let hi = if max_inclusive { ']' } else { ')' };
            let bound = |x: f64| match x {
                f64::INFINITY => "inf".to_string(),
                f64::NEG_INFINITY => "-inf".to_string(),
                _ => format!("{x}"),
            };
            format!("{lo}{}, {}{hi}", bound(min), bound(max))
        };
        let unit = if self.unit == "-" { String::new() } else { format!(" {}", self.unit) };
        match &self.kind {
            ParamKind::Number { min, max, min_inclusive, max_inclusive } => {
                format!("a number in {} {}", interval(*min, *max, *min_inclusive, *max_inclusive), self.unit)
            }
            ParamKind::Integer { min, max, min_inclusive, max_inclusive } => {
                format!("a whole number in {}{unit}", interval(*min, *max, *min_inclusive, *max_inclusive))
            }
            ParamKind::Numbers { min, max, min_inclusive, max_inclusive, min_len } => {
                let len = if *min_len > 0 { format!("at least {min_len} ") } else { String::new() };
                format!("a list of {len}numbers in {}{unit}", interval(*min, *max, *min_inclusive, *max_inclusive))
            }
            ParamKind::Bool => "true or false".to_string(),
            ParamKind::Choice(words) => {
                format!("one of {}", words.iter().map(|w| format!("\"{w}\"")).collect::<Vec<_>>().join(", "))
            }
            ParamKind::Text => "a word in quotes".to_string(),
            ParamKind::Table => "a table".to_string(),
        }
    }

    /// The default in words: the value, how it is derived, or `required`.
    pub fn describe_default(&self) -> String {
        match (&self.default, &self.derived) {
            (Some(d), _) => d.to_string(),
            (None, Some(how)) => how.to_string(),
            (None, None) => "required".to_string(),
        }
    }

    /// Reads a TOML value as this parameter's type (an integer serves a real parameter).
    fn value_of(&self, owner: &str, raw: &toml::Value) -> Result<Option<ParamValue>> {
        let wrong = |got: &dyn fmt::Display| CoreError::WrongType {
            owner: owner.to_string(),
            param: self.name.to_string(),
            detail: format!("got {got}, expected {}", self.describe_range()),
        };
        Ok(Some(match (&self.kind, raw) {
            (ParamKind::Table, toml::Value::Table(_)) => return Ok(None),
            (ParamKind::Number { .. }, toml::Value::Float(x)) => ParamValue::Number(*x),
            (ParamKind::Number { .. }, toml::Value::Integer(i)) => ParamValue::Number(*i as f64),
            (ParamKind::Integer { .. }, toml::Value::Integer(i)) => ParamValue::Integer(*i),
            (ParamKind::Bool, toml::Value::Boolean(b)) => ParamValue::Bool(*b),
            (ParamKind::Choice(_) | ParamKind::Text, toml::Value::String(s)) => ParamValue::Text(Cow::Owned(s.clone())),
            (ParamKind::Numbers { .. }, toml::Value::Array(list)) => {
                let mut v = Vec::with_capacity(list.len());
                for x in list {
                    v.push(match x {
                        toml::Value::Float(x) => *x,
                        toml::Value::Integer(i) => *i as f64,
                        other => return Err(wrong(&format!("an array holding {other}"))),
                    });
                }
                ParamValue::Numbers(Cow::Owned(v))
            }
            // Laws have always taken any scalar and refused it by kind in `check`.
            (_, toml::Value::Float(x)) => ParamValue::Number(*x),
            (_, toml::Value::Integer(i)) => ParamValue::Integer(*i),
            (_, toml::Value::Boolean(b)) => ParamValue::Bool(*b),
            (_, toml::Value::String(s)) => ParamValue::Text(Cow::Owned(s.clone())),
            (_, other) => return Err(wrong(other)),
        }))
    }

    /// Checks a value against the kind and range.
    pub fn check(&self, owner: &str, value: &ParamValue) -> Result<()> {
        let out_of_range =
            || CoreError::OutOfRange { owner: owner.to_string(), param: self.name.to_string(), value: value.to_string(), spec: self.describe_range() };
        let wrong_type = || CoreError::WrongType {
            owner: owner.to_string(),
            param: self.name.to_string(),
            detail: format!("got {value}, expected {}", self.describe_range()),
        };
        let inside = |x: f64, min: f64, max: f64, min_inclusive: bool, max_inclusive: bool| {
            let above = if min_inclusive { x >= min } else { x > min };
            let below = if max_inclusive { x <= max } else { x < max };
            x.is_finite() && above && below
        };
        let ok = match (&self.kind, value) {
            (ParamKind::Number { min, max, min_inclusive, max_inclusive }, ParamValue::Number(x)) => inside(*x, *min, *max, *min_inclusive, *max_inclusive),
            (ParamKind::Integer { min, max, min_inclusive, max_inclusive }, ParamValue::Integer(i)) => {
                inside(*i as f64, *min, *max, *min_inclusive, *max_inclusive)
            }
            (ParamKind::Numbers { min, max, min_inclusive, max_inclusive, min_len }, ParamValue::Numbers(v)) => {
                v.len() >= *min_len && v.iter().all(|x| inside(*x, *min, *max, *min_inclusive, *max_inclusive))
            }
            (ParamKind::Bool, ParamValue::Bool(_)) => true,
            (ParamKind::Choice(words), ParamValue::Text(s)) => words.contains(s),
            (ParamKind::Text, ParamValue::Text(_)) => true,
            _ => return Err(wrong_type()),
        };
        if ok {
            Ok(())
        } else {
            Err(out_of_range())
        }
    }
}

/// The table part of a dotted name (`particles` of `particles.restitution`; empty at the top).
fn group_of(name: &str) -> &str {
    name.rfind('.').map(|i| &name[..i]).unwrap_or("")
}

/// Checks a nested config table against specs with dotted names (`particles.restitution` is
/// `restitution` in `[particles]`) and returns it with every unset default filled in; derived
/// parameters stay unset. A table that holds a required parameter is optional as a whole:
/// absent, none of its keys is filled; present, its required keys must be given. `type` at the
/// top is the plugin's name and passes unchecked. Every error is [`CoreError::at_key`] the
/// offending key's dotted name.
pub fn fill_nested(owner: &str, specs: &[ParamSpec], table: &toml::Table) -> Result<toml::Table> {
    check_nested(owner, specs, table, "")?;
    let mut out = table.clone();
    for spec in specs {
        let group = group_of(&spec.name);
        let group_required = specs.iter().any(|s| group_of(&s.name) == group && s.required());
        let mut at = &mut out;
        let mut present = true;
        for part in group.split('.').filter(|p| !p.is_empty()) {
            if !at.contains_key(part) {
                if group_required {
                    present = false;
                    break;
                }
                at.insert(part.to_string(), toml::Value::Table(toml::Table::new()));
            }
            at = match at.get_mut(part) {
                Some(toml::Value::Table(t)) => t,
                _ => unreachable!("checked as a table"),
            };
        }
        let key = &spec.name[spec.name.rfind('.').map(|i| i + 1).unwrap_or(0)..];
        if !present || at.contains_key(key) {
            continue;
        }
        match (&spec.default, spec.required()) {
            (Some(d), _) => {
                at.insert(key.to_string(), d.to_toml());
            }
            (None, true) => {
                let e = CoreError::MissingParameter {
                    owner: owner.to_string(),
                    param: spec.name.to_string(),
                    spec: format!("{}, {}", spec.description, spec.describe_range()),
                };
                return Err(e.at_key(if group.is_empty() { &spec.name } else { group }));
            }
            (None, false) => {}
        }
    }
    Ok(out)
}

fn check_nested(owner: &str, specs: &[ParamSpec], table: &toml::Table, prefix: &str) -> Result<()> {
    for (key, raw) in table {
        if prefix.is_empty() && key == "type" {
            continue;
        }
        let name = if prefix.is_empty() { key.clone() } else { format!("{prefix}.{key}") };
        if let Some(spec) = specs.iter().find(|s| s.name == name.as_str()) {
            if let Some(value) = spec.value_of(owner, raw).map_err(|e| e.at_key(&name))? {
                spec.check(owner, &value).map_err(|e| e.at_key(&name))?;
            }
            continue;
        }
        let inner = format!("{name}.");
        if specs.iter().any(|s| s.name.starts_with(&inner)) {
            match raw {
                toml::Value::Table(t) => check_nested(owner, specs, t, &name)?,
                other => {
                    let e = CoreError::WrongType { owner: owner.to_string(), param: name.clone(), detail: format!("got {other}, expected a table [{name}]") };
                    return Err(e.at_key(&name));
                }
            }
            continue;
        }
        let mut known: Vec<String> =
            specs.iter().filter(|s| group_of(&s.name) == prefix).map(|s| s.name[s.name.rfind('.').map(|i| i + 1).unwrap_or(0)..].to_string()).collect();
        let mut tables: Vec<String> = specs
            .iter()
            .filter_map(|s| s.name.strip_prefix(prefix).map(|r| r.trim_start_matches('.')).filter(|r| !prefix.is_empty() || !r.is_empty()))
            .filter_map(|r| r.split_once('.').map(|(t, _)| format!("[{}{t}]", if prefix.is_empty() { String::new() } else { format!("{prefix}.") })))
            .collect();
        tables.dedup();
        known.extend(tables);
        let where_ = if prefix.is_empty() { String::new() } else { format!(" in [{prefix}]") };
        let e = CoreError::UnknownParameter { owner: format!("{owner}{where_}"), param: key.clone(), known };
        return Err(e.at_key(&name));
    }
    Ok(())
}

/// The 1-based line of a dotted key (`particles.restitution`) in a TOML text, wherever the
/// text puts it (a `[particles]` table, a dotted key, an inline table); a key that is not in
/// the text gives the line of the nearest table above it that is, `None` if none is.
pub fn line_of_key(text: &str, dotted: &str) -> Option<usize> {
    let doc = toml_edit::ImDocument::parse(text).ok()?;
    let mut item: &dyn toml_edit::TableLike = doc.as_table();
    let mut line = None;
    for part in dotted.split('.') {
        let Some((key, value)) = item.get_key_value(part) else { break };
        let span = key.span().or_else(|| value.span());
        if let Some(span) = span {
            line = Some(crate::config::line_of(text, span.start));
        }
        match value.as_table_like() {
            Some(t) => item = t,
            None => break,
        }
    }
    line
}

/// Validated parameter values of one plugin instance: every declared parameter is present
/// (given or defaulted) and in range.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Params {
    values: BTreeMap<String, ParamValue>,
}

impl Params {
    /// Validates `table` (a config table without its `type` key) against `specs`.
    /// `owner` names the plugin in errors (`normal law "jkr"`).
    pub fn from_table(owner: &str, specs: &[ParamSpec], table: &toml::Table) -> Result<Self> {
        let mut values = BTreeMap::new();
        for (key, raw) in table {
            if key == "type" {
                continue;
            }
            let Some(spec) = specs.iter().find(|s| s.name == key.as_str()) else {
                return Err(CoreError::UnknownParameter {
                    owner: owner.to_string(),
                    param: key.clone(),
                    known: if specs.is_empty() { vec!["(none)".to_string()] } else { specs.iter().map(|s| s.name.to_string()).collect() },
                });
            };
            let Some(value) = spec.value_of(owner, raw)? else { continue };
            spec.check(owner, &value)?;
            values.insert(key.clone(), value);
        }
        for spec in specs {
            if !values.contains_key(spec.name.as_ref()) {
                match &spec.default {
                    Some(d) => {
                        values.insert(spec.name.to_string(), d.clone());
                    }
                    None if spec.derived.is_some() => {}
                    None => {
                        return Err(CoreError::MissingParameter {
                            owner: owner.to_string(),
                            param: spec.name.to_string(),
                            spec: format!("{}, {}", spec.description, spec.describe_range()),
                        })
                    }
                }
            }
        }
        Ok(Params { values })
    }

    /// Builds validated parameters from name-value pairs (for code that builds plugins directly).
    pub fn from_pairs(owner: &str, specs: &[ParamSpec], pairs: &[(&str, ParamValue)]) -> Result<Self> {
        let table: toml::Table = pairs.iter().map(|(k, v)| (k.to_string(), v.to_toml())).collect();
        Params::from_table(owner, specs, &table)
    }

    /// A declared real parameter. Panics only on a programming error (an undeclared name).
    pub fn number(&self, name: &str) -> f64 {
        match self.values.get(name) {
            Some(ParamValue::Number(x)) => *x,
            other => panic!("parameter `{name}` is not a declared number (found {other:?})"),
        }
    }
    pub fn flag(&self, name: &str) -> bool {
        match self.values.get(name) {
            Some(ParamValue::Bool(b)) => *b,
            other => panic!("parameter `{name}` is not a declared flag (found {other:?})"),
        }
    }
    pub fn text(&self, name: &str) -> &str {
        match self.values.get(name) {
            Some(ParamValue::Text(s)) => s,
            other => panic!("parameter `{name}` is not a declared word (found {other:?})"),
        }
    }
    pub fn iter(&self) -> impl Iterator<Item = (&String, &ParamValue)> {
        self.values.iter()
    }
    /// As a TOML table (for checkpoints and reports).
    pub fn to_table(&self) -> toml::Table {
        self.values.iter().map(|(k, v)| (k.clone(), v.to_toml())).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SPECS: &[ParamSpec] = &[
        ParamSpec::number("restitution", "-", "coefficient of restitution").above(0.0).at_most(1.0),
        ParamSpec::positive("stiffness_n_m", "N/m", "normal stiffness"),
        ParamSpec::flag("hysteretic", "bond at first touch only", false),
    ];

    fn table(s: &str) -> toml::Table {
        s.parse().unwrap()
    }

    #[test]
    fn validates_ranges_defaults_and_names() {
        let p = Params::from_table("law", SPECS, &table("restitution = 0.5\nstiffness_n_m = 10")).unwrap();
        assert_eq!(p.number("stiffness_n_m"), 10.0);
        assert!(!p.flag("hysteretic"));
        let e = Params::from_table("law", SPECS, &table("restitution = 0.0\nstiffness_n_m = 1")).unwrap_err();
        assert!(e.to_string().contains("restitution") && e.to_string().contains("(0, 1]"), "{e}");
        let e = Params::from_table("law", SPECS, &table("restitution = 0.5")).unwrap_err();
        assert!(e.to_string().contains("missing parameter `stiffness_n_m`"), "{e}");
        let e = Params::from_table("law", SPECS, &table("restitution = 0.5\nstiffness_n_m = 1\nfoo = 2")).unwrap_err();
        assert!(e.to_string().contains("unknown parameter `foo`"), "{e}");
    }

    /// The builder sets exactly the bounds and defaults it names; the shorthands are the builder.
    #[test]
    fn builder_bounds_and_defaults() {
        const S: ParamSpec = ParamSpec::number("e", "-", "e").above(0.0).at_most(1.0).default(0.5);
        assert_eq!(S.kind, ParamKind::Number { min: 0.0, max: 1.0, min_inclusive: false, max_inclusive: true });
        assert_eq!(S.default, Some(ParamValue::Number(0.5)));
        assert_eq!(ParamSpec::number_or("x", "-", "x", 0.0, 2.0, 1.0).kind, ParamKind::Number { min: 0.0, max: 2.0, min_inclusive: true, max_inclusive: true });
        let unbounded = ParamSpec::number("x", "m", "x");
        assert!(unbounded.required() && unbounded.check("o", &ParamValue::Number(-1e300)).is_ok());
        assert!(unbounded.check("o", &ParamValue::Number(f64::NAN)).is_err());
        const C: ParamSpec = ParamSpec::choice("shape", "-", "particle shape", &["sphere", "capsule"]).default_word("sphere");
        assert_eq!(C.describe_range(), "one of \"sphere\", \"capsule\"");
        assert_eq!(C.default, Some(ParamValue::Text("sphere".into())));
        assert!(C.check("o", &ParamValue::Text("cube".into())).unwrap_err().to_string().contains("\"sphere\", \"capsule\""));
        const N: ParamSpec = ParamSpec::integer("n", "-", "n").at_least(1.0).default_int(3);
        assert!(N.check("o", &ParamValue::Integer(0)).is_err() && N.check("o", &ParamValue::Integer(1)).is_ok());
        assert!(N.check("o", &ParamValue::Number(2.0)).unwrap_err().to_string().contains("wrong type"));
        const L: ParamSpec = ParamSpec::numbers("f", "-", "f").above(0.0).below(1.0).min_len(2).default_numbers(&[0.4, 0.6]);
        assert_eq!(L.describe_range(), "a list of at least 2 numbers in (0, 1)");
        assert!(L.check("o", &ParamValue::Numbers(vec![0.5].into())).is_err());
        assert!(L.check("o", &ParamValue::Numbers(vec![0.5, 1.0].into())).is_err());
        assert!(L.check("o", &ParamValue::Numbers(vec![0.5, 0.7].into())).is_ok());
        let d = ParamSpec::number("l", "d", "l").above(0.0).derived("the profile's");
        assert!(!d.required() && d.describe_default() == "the profile's");
    }

    const NESTED: &[ParamSpec] = &[
        ParamSpec::integer("seed", "-", "seed").at_least(0.0).default_int(1),
        ParamSpec::number("particles.restitution", "-", "e").above(0.0).at_most(1.0).default(0.9),
        ParamSpec::number("cell.length_d", "d", "l").above(0.0).derived("the profile's"),
        ParamSpec::table("contact", "the contact model"),
        ParamSpec::text("stress.name", "parameter name"),
        ParamSpec::choice("stress.policy", "-", "policy", &["clamp", "extrapolate"]).default_word("clamp"),
    ];

    /// Defaults are filled into absent tables, derived keys stay unset, a table with required
    /// keys stays absent unless given, and every error names its dotted key.
    #[test]
    fn nested_tables_fill_defaults_and_name_the_key() {
        let t = fill_nested("rig", NESTED, &table("type = \"r\"\n[contact]\ntype = \"x\"\nanything = 1")).unwrap();
        assert_eq!(t["seed"].as_integer(), Some(1));
        assert_eq!(t["particles"]["restitution"].as_float(), Some(0.9));
        assert!(t.get("cell").is_none_or(|c| c.as_table().unwrap().is_empty()) && !t.contains_key("stress"));
        assert_eq!(t["contact"]["anything"].as_integer(), Some(1));
        // A required table ([contact]) must be given.
        let e = fill_nested("rig", NESTED, &table("[stress]\nname = \"g\"")).unwrap_err();
        assert!(e.key() == Some("contact") && e.to_string().contains("missing parameter `contact`"), "{e}");
        let with_contact = |s: &str| table(&format!("{s}\n[contact]\ntype = \"x\""));
        let t = fill_nested("rig", NESTED, &with_contact("[stress]\nname = \"g\"")).unwrap();
        assert_eq!(t["stress"]["policy"].as_str(), Some("clamp"));
        let key = |s: &str| fill_nested("rig", NESTED, &with_contact(s)).unwrap_err();
        let e = key("[stress]\npolicy = \"clamp\"");
        assert!(e.key() == Some("stress") && e.to_string().contains("missing parameter `stress.name`"), "{e}");
        let e = key("[particles]\nrestitution = 1.5");
        assert!(e.key() == Some("particles.restitution") && e.to_string().contains("(0, 1]"), "{e}");
        let e = key("[particles]\nrestitutoin = 0.5");
        assert!(e.key() == Some("particles.restitutoin") && e.to_string().contains("unknown parameter `restitutoin`"), "{e}");
        assert!(e.to_string().contains("in [particles]") && e.to_string().contains("restitution"), "{e}");
        let e = key("seed = 1.5");
        assert!(e.key() == Some("seed") && e.to_string().contains("wrong type"), "{e}");
        let e = key("particles = 3");
        assert!(e.key() == Some("particles") && e.to_string().contains("expected a table"), "{e}");
        let e = key("[celll]\nlength_d = 3");
        assert!(e.key() == Some("celll") && e.to_string().contains("[cell]"), "{e}");
    }

    #[test]
    fn finds_the_line_of_a_key_however_the_text_writes_it() {
        let text = "type = \"r\"\n\n[particles]\n# e\nrestitution = 0.5\n[cell]\n\nlength_d = 3\n";
        assert_eq!(line_of_key(text, "particles.restitution"), Some(5));
        assert_eq!(line_of_key(text, "cell.length_d"), Some(8));
        assert_eq!(line_of_key(text, "cell.width_d"), Some(6), "an absent key: its table's line");
        assert_eq!(line_of_key(text, "seed"), None);
        assert_eq!(line_of_key("a = 1\nparticles.restitution = 2\n", "particles.restitution"), Some(2));
        assert_eq!(line_of_key("a = 1\n\nparticles = { restitution = 2 }\n", "particles.restitution"), Some(3));
    }
}
