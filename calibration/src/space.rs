//! The named parameter space: how a Pi value becomes a rig input. Each entry names a factor,
//! a dotted path into the rig config (`material.powder.sliding_friction`,
//! `contact.surface_energy_j_m2`), and the reference quantities the Pi value is multiplied or
//! divided by (gamma = gamma_star E' d: `multiply = ["E_pair", "d"]`), with bounds and an
//! optional log scale. References are numbers or paths into the base rig config.

use crate::design::Design;
use crate::error::{CalibError, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A reference quantity: a number (SI) or a dotted path into the base rig config.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Reference {
    Value(f64),
    Path(String),
}

/// One factor's mapping onto a rig input.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpaceEntry {
    pub factor: String,
    pub path: String,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub multiply: Vec<String>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub divide: Vec<String>,
    /// Allowed Pi values [low, high] (design levels and calibration searches stay inside).
    #[serde(default)]
    pub bounds: Option<[f64; 2]>,
    #[serde(default)]
    pub log: bool,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ParameterSpace {
    pub entries: Vec<SpaceEntry>,
    pub references: BTreeMap<String, Reference>,
}

/// The value at a dotted path of a TOML table.
pub fn get_path<'a>(table: &'a toml::Table, path: &str) -> Option<&'a toml::Value> {
    let mut parts = path.split('.');
    let mut cur = table.get(parts.next()?)?;
    for p in parts {
        cur = cur.as_table()?.get(p)?;
    }
    Some(cur)
}

/// Sets a number at a dotted path, creating missing tables; a non-table on the way or a
/// non-number at the end is an error.
pub fn set_path(table: &mut toml::Table, path: &str, value: f64) -> Result<()> {
    set_path_value(table, path, toml::Value::Float(value))
}

/// Sets a number (float or integer) at a dotted path, as [`set_path`].
pub fn set_path_value(table: &mut toml::Table, path: &str, value: toml::Value) -> Result<()> {
    set_path_checked(table, path, value, |old, _| {
        if old.is_float() || old.is_integer() {
            Ok(())
        } else {
            Err(CalibError::invalid(format!("path `{path}` holds {old} in the rig config, not a number")))
        }
    })
}

/// Sets any value at a dotted path, creating missing tables; `check(old, new)` decides whether a
/// value already there may be replaced. A non-table on the way is an error.
pub fn set_path_checked(table: &mut toml::Table, path: &str, value: toml::Value, check: impl FnOnce(&toml::Value, &toml::Value) -> Result<()>) -> Result<()> {
    let parts: Vec<&str> = path.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(CalibError::invalid(format!("path `{path}` has an empty part; write it like `material.powder.sliding_friction`")));
    }
    let mut cur = table;
    for (i, p) in parts[..parts.len() - 1].iter().enumerate() {
        let entry = cur.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur =
            entry.as_table_mut().ok_or_else(|| CalibError::invalid(format!("path `{path}`: `{}` is not a table in the rig config", parts[..=i].join("."))))?;
    }
    let last = parts[parts.len() - 1];
    if let Some(old) = cur.get(last) {
        check(old, &value)?;
    }
    cur.insert(last.to_string(), value);
    Ok(())
}

impl ParameterSpace {
    pub fn entry(&self, factor: &str) -> Result<&SpaceEntry> {
        self.entries.iter().find(|e| e.factor == factor).ok_or_else(|| {
            CalibError::invalid(format!(
                "factor `{factor}` has no parameter-space entry; add `[[space]]` with `factor = \"{factor}\"` and the rig config `path` it sets (known: {})",
                self.entries.iter().map(|e| e.factor.as_str()).collect::<Vec<_>>().join(", ")
            ))
        })
    }

    pub fn reference(&self, name: &str, base: &toml::Table) -> Result<f64> {
        match self.references.get(name) {
            None => Err(CalibError::unknown("reference quantity", name, self.references.keys().cloned())),
            Some(Reference::Value(v)) => Ok(*v),
            Some(Reference::Path(p)) => get_path(base, p).and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64))).ok_or_else(|| {
                CalibError::invalid(format!("reference `{name}` points at `{p}`, which is not a number in the rig config; set it there or give a number"))
            }),
        }
    }

    /// The factor of a Pi value times its reference quantities.
    fn factor_scale(&self, e: &SpaceEntry, base: &toml::Table) -> Result<f64> {
        let mut s = 1.0;
        for r in &e.multiply {
            s *= self.reference(r, base)?;
        }
        for r in &e.divide {
            s /= self.reference(r, base)?;
        }
        Ok(s)
    }

    /// The rig input of `factor` = `pi_value` (gamma = gamma_star E' d).
    pub fn to_input(&self, factor: &str, pi_value: f64, base: &toml::Table) -> Result<f64> {
        let e = self.entry(factor)?;
        Ok(pi_value * self.factor_scale(e, base)?)
    }

    /// The Pi value of a rig input (the inverse of [`Self::to_input`]).
    pub fn to_pi(&self, factor: &str, input: f64, base: &toml::Table) -> Result<f64> {
        let e = self.entry(factor)?;
        Ok(input / self.factor_scale(e, base)?)
    }

    /// Checks names, references, paths, and that every design level lies within its bounds.
    pub fn validate(&self, design: &Design, base: &toml::Table) -> Result<()> {
        for (i, e) in self.entries.iter().enumerate() {
            if self.entries[..i].iter().any(|f| f.factor == e.factor) {
                return Err(CalibError::invalid(format!("factor `{}` has two parameter-space entries; keep one", e.factor)));
            }
            if let Some([lo, hi]) = e.bounds {
                if !(lo < hi) || (e.log && lo <= 0.0) {
                    return Err(CalibError::invalid(format!("factor `{}`: bounds [{lo}, {hi}] must be increasing (and positive for a log scale)", e.factor)));
                }
            }
            self.factor_scale(e, base)?;
            let mut probe = base.clone();
            set_path(&mut probe, &e.path, 1.0)?;
        }
        for (k, f) in design.factors.iter().enumerate() {
            let e = self.entry(&f.name)?;
            if let Some([lo, hi]) = e.bounds {
                for c in &design.cases {
                    let v = c.values[k];
                    if v < lo || v > hi {
                        return Err(CalibError::invalid(format!(
                            "case {} sets `{}` = {v}, outside its bounds [{lo}, {hi}]; widen the bounds of `[[space]] factor = \"{}\"` or change the design",
                            c.index, f.name, f.name
                        )));
                    }
                }
            }
        }
        Ok(())
    }

    /// The rig config of one case and the inputs it set (path, value).
    pub fn apply(&self, base: &toml::Table, names: &[String], values: &[f64]) -> Result<(toml::Table, Vec<(String, f64)>)> {
        let mut t = base.clone();
        let mut set = Vec::new();
        for (n, v) in names.iter().zip(values) {
            let e = self.entry(n)?;
            let x = self.to_input(n, *v, base)?;
            set_path(&mut t, &e.path, x)?;
            set.push((e.path.clone(), x));
        }
        Ok((t, set))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_gamma_star_through_references_and_nested_paths() {
        let base: toml::Table = "type = \"x\"\n[material]\nmodulus_pa = 5.76e6\n[material.powder]\nd_m = 2e-3".parse().unwrap();
        let space: ParameterSpace = ParameterSpace {
            entries: vec![SpaceEntry {
                factor: "gamma_star".into(),
                path: "contact.surface_energy_j_m2".into(),
                multiply: vec!["E".into(), "d".into()],
                divide: vec![],
                bounds: Some([1e-7, 1e-4]),
                log: true,
            }],
            references: [("E".to_string(), Reference::Path("material.modulus_pa".into())), ("d".to_string(), Reference::Path("material.powder.d_m".into()))]
                .into(),
        };
        let (t, set) = space.apply(&base, &["gamma_star".into()], &[4.34e-6]).unwrap();
        let g = get_path(&t, "contact.surface_energy_j_m2").unwrap().as_float().unwrap();
        assert!((g - 0.05).abs() < 1e-3, "{g}");
        assert_eq!(set[0].0, "contact.surface_energy_j_m2");
        assert!((space.to_pi("gamma_star", g, &base).unwrap() - 4.34e-6).abs() < 1e-18);
        let e = space.apply(&base, &["mu".into()], &[0.3]).unwrap_err().to_string();
        assert!(e.contains("`mu` has no parameter-space entry"), "{e}");
        let mut bad = base.clone();
        assert!(set_path(&mut bad, "type.x", 1.0).unwrap_err().to_string().contains("not a table"));
    }
}
