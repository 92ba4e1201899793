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
    Bool,
    /// One of a fixed list of words.
    Choice(Vec<Name>),
}

/// A default value, or none (the parameter is then required).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum ParamValue {
    Number(f64),
    Bool(bool),
    Text(String),
}

impl fmt::Display for ParamValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParamValue::Number(x) => write!(f, "{x}"),
            ParamValue::Bool(b) => write!(f, "{b}"),
            ParamValue::Text(s) => write!(f, "\"{s}\""),
        }
    }
}

/// One declared parameter of a plugin.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParamSpec {
    /// The key in the config, with its unit in the name (`surface_energy_j_m2`).
    pub name: Name,
    /// The unit in words (`J/m^2`), or `-` for a pure number.
    pub unit: Name,
    pub description: Name,
    pub kind: ParamKind,
    pub default: Option<ParamValue>,
}

impl ParamSpec {
    /// A real parameter in a range with open or closed ends and an optional default.
    #[allow(clippy::too_many_arguments)]
    pub const fn range(
        name: &'static str,
        unit: &'static str,
        description: &'static str,
        min: f64,
        max: f64,
        min_inclusive: bool,
        max_inclusive: bool,
        default: Option<f64>,
    ) -> Self {
        ParamSpec {
            name: Cow::Borrowed(name),
            unit: Cow::Borrowed(unit),
            description: Cow::Borrowed(description),
            kind: ParamKind::Number { min, max, min_inclusive, max_inclusive },
            default: match default {
                Some(x) => Some(ParamValue::Number(x)),
                None => None,
            },
        }
    }
    /// A real parameter in `[min, max]`, required.
    pub const fn number(name: &'static str, unit: &'static str, description: &'static str, min: f64, max: f64) -> Self {
        Self::range(name, unit, description, min, max, true, true, None)
    }
    /// A real parameter in `[min, max]` with a default.
    pub const fn number_or(name: &'static str, unit: &'static str, description: &'static str, min: f64, max: f64, default: f64) -> Self {
        Self::range(name, unit, description, min, max, true, true, Some(default))
    }
    /// A real parameter in `(0, inf)`, required.
    pub const fn positive(name: &'static str, unit: &'static str, description: &'static str) -> Self {
        Self::range(name, unit, description, 0.0, f64::INFINITY, false, false, None)
    }
    /// A real parameter in `(0, inf)` with a default.
    pub const fn positive_or(name: &'static str, unit: &'static str, description: &'static str, default: f64) -> Self {
        Self::range(name, unit, description, 0.0, f64::INFINITY, false, false, Some(default))
    }
    pub const fn flag(name: &'static str, description: &'static str, default: bool) -> Self {
        ParamSpec {
            name: Cow::Borrowed(name),
            unit: Cow::Borrowed("-"),
            description: Cow::Borrowed(description),
            kind: ParamKind::Bool,
            default: Some(ParamValue::Bool(default)),
        }
    }

    /// The range and unit in words, as used in error messages and `plugins list`.
    pub fn describe_range(&self) -> String {
        match &self.kind {
            ParamKind::Number { min, max, min_inclusive, max_inclusive } => {
                let lo = if *min_inclusive { '[' } else { '(' };
                let hi = if *max_inclusive { ']' } else { ')' };
                let fmt_bound = |x: f64| {
                    if x.is_infinite() {
                        if x > 0.0 {
                            "inf".to_string()
                        } else {
                            "-inf".to_string()
                        }
                    } else {
                        format!("{x}")
                    }
                };
                format!("a number in {lo}{}, {}{hi} {}", fmt_bound(*min), fmt_bound(*max), self.unit)
            }
            ParamKind::Bool => "true or false".to_string(),
            ParamKind::Choice(words) => {
                format!("one of {}", words.iter().map(|w| format!("\"{w}\"")).collect::<Vec<_>>().join(", "))
            }
        }
    }

    fn check(&self, owner: &str, value: &ParamValue) -> Result<()> {
        let out_of_range =
            || CoreError::OutOfRange { owner: owner.to_string(), param: self.name.to_string(), value: value.to_string(), spec: self.describe_range() };
        let wrong_type = || CoreError::WrongType {
            owner: owner.to_string(),
            param: self.name.to_string(),
            detail: format!("got {value}, expected {}", self.describe_range()),
        };
        match (&self.kind, value) {
            (ParamKind::Number { min, max, min_inclusive, max_inclusive }, ParamValue::Number(x)) => {
                let above = if *min_inclusive { *x >= *min } else { *x > *min };
                let below = if *max_inclusive { *x <= *max } else { *x < *max };
                if x.is_finite() && above && below {
                    Ok(())
                } else {
                    Err(out_of_range())
                }
            }
            (ParamKind::Bool, ParamValue::Bool(_)) => Ok(()),
            (ParamKind::Choice(words), ParamValue::Text(s)) => {
                if words.iter().any(|w| w == s) {
                    Ok(())
                } else {
                    Err(out_of_range())
                }
            }
            _ => Err(wrong_type()),
        }
    }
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
            let value = match raw {
                toml::Value::Float(x) => ParamValue::Number(*x),
                toml::Value::Integer(i) => ParamValue::Number(*i as f64),
                toml::Value::Boolean(b) => ParamValue::Bool(*b),
                toml::Value::String(s) => ParamValue::Text(s.clone()),
                other => {
                    return Err(CoreError::WrongType {
                        owner: owner.to_string(),
                        param: key.clone(),
                        detail: format!("got {other}, expected {}", spec.describe_range()),
                    })
                }
            };
            spec.check(owner, &value)?;
            values.insert(key.clone(), value);
        }
        for spec in specs {
            if !values.contains_key(spec.name.as_ref()) {
                match &spec.default {
                    Some(d) => {
                        values.insert(spec.name.to_string(), d.clone());
                    }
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
        let mut table = toml::Table::new();
        for (k, v) in pairs {
            let tv = match v {
                ParamValue::Number(x) => toml::Value::Float(*x),
                ParamValue::Bool(b) => toml::Value::Boolean(*b),
                ParamValue::Text(s) => toml::Value::String(s.clone()),
            };
            table.insert(k.to_string(), tv);
        }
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
        self.values
            .iter()
            .map(|(k, v)| {
                let tv = match v {
                    ParamValue::Number(x) => toml::Value::Float(*x),
                    ParamValue::Bool(b) => toml::Value::Boolean(*b),
                    ParamValue::Text(s) => toml::Value::String(s.clone()),
                };
                (k.clone(), tv)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SPECS: &[ParamSpec] = &[
        ParamSpec::range("restitution", "-", "coefficient of restitution", 0.0, 1.0, false, true, None),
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
}
