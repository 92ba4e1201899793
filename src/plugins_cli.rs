//! `demcal plugins list`: as text, JSON, or the markdown tables of docs/contact-laws.md and
//! docs/rig-reference.md.

use demcal_core::params::{ParamKind, ParamSpec};
use demcal_core::registry::{Origin, PluginKind, Registry};
use std::fmt::Write as _;

/// What `--kind` picks for the markdown reference.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Section {
    /// Contact models, their parts and the fused kernels (docs/contact-laws.md).
    Laws,
    /// The rigs' config keys (docs/rig-reference.md).
    Rigs,
    All,
}

/// The command that writes a committed reference (named where a test finds it stale).
pub fn regeneration_command(section: Section) -> &'static str {
    match section {
        Section::Laws => "cargo run --release -- plugins list --format markdown --kind laws > docs/contact-laws.md",
        Section::Rigs => "cargo run --release -- plugins list --format markdown --kind rigs > docs/rig-reference.md",
        Section::All => "cargo run --release -- plugins list --format markdown",
    }
}

pub fn list(registry: &Registry, json: bool) -> String {
    if json {
        let all: Vec<_> = registry.iter().map(|e| &e.info).collect();
        return serde_json::to_string_pretty(&all).unwrap();
    }
    let mut s = String::new();
    for kind in PluginKind::ALL {
        let names = registry.names(kind);
        if names.is_empty() {
            continue;
        }
        let _ = writeln!(s, "{}s:", kind.word());
        for name in names {
            let e = registry.get(kind, &name).unwrap();
            let _ = writeln!(s, "  {:<24} {}{}", name, e.info.description, origin(&e.info.origin));
            for p in &e.info.params {
                let _ = writeln!(s, "      {}", describe(p));
            }
        }
        s.push('\n');
    }
    let fused = fused_kernels(registry);
    if !fused.is_empty() {
        let _ = writeln!(s, "fused kernels (chosen where a contact names exactly these parts):");
        for (label, origin) in fused {
            let _ = writeln!(s, "  {label}{origin}");
        }
    }
    s
}

fn origin(o: &Origin) -> String {
    match o {
        Origin::Builtin => String::new(),
        Origin::Library(p) => format!(" [loaded from {}]", p.display()),
    }
}

/// Whole laws for one combination of parts, chosen wherever a contact names exactly them.
fn fused_kernels(registry: &Registry) -> Vec<(String, String)> {
    let mut fused: Vec<(String, String)> = Registry::fused_kernels()
        .map(|k| {
            let parts = [Some(k.normal), Some(k.damping), Some(k.tangential), k.rolling];
            (parts.into_iter().flatten().collect::<Vec<_>>().join("+"), String::new())
        })
        .collect();
    fused.sort();
    fused.extend(registry.pair_laws().map(|l| (l.label(), format!(" [loaded from {}]", l.origin().display()))));
    fused
}

fn describe(p: &ParamSpec) -> String {
    let default = match (&p.default, &p.derived) {
        (Some(d), _) => format!(" (default {d})"),
        (None, Some(how)) => format!(" (unset: {how})"),
        (None, None) => " (required)".into(),
    };
    format!("{:<28} {}; {}{}", p.name, p.description, p.describe_range(), default)
}

/// The markdown reference: the laws, the rigs, or both.
pub fn markdown(registry: &Registry, section: Section) -> String {
    let mut s = String::new();
    if section != Section::Rigs {
        s += &laws_markdown(registry);
    }
    if section == Section::All {
        s.push('\n');
    }
    if section != Section::Laws {
        s += &rigs_markdown(registry);
    }
    s
}

fn cell(text: &str) -> String {
    text.replace('|', "\\|").replace('\n', " ")
}

/// A spec's range for a table cell (its unit has a column of its own).
fn range_cell(p: &ParamSpec) -> String {
    let interval = |min: f64, max: f64, lo_in: bool, hi_in: bool| {
        let b = |x: f64| {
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
        format!("{}{}, {}{}", if lo_in { '[' } else { '(' }, b(min), b(max), if hi_in { ']' } else { ')' })
    };
    match &p.kind {
        ParamKind::Number { min, max, min_inclusive, max_inclusive } => interval(*min, *max, *min_inclusive, *max_inclusive),
        ParamKind::Integer { min, max, min_inclusive, max_inclusive } => format!("whole, {}", interval(*min, *max, *min_inclusive, *max_inclusive)),
        ParamKind::Numbers { min, max, min_inclusive, max_inclusive, min_len } => {
            format!(
                "list of {}{}",
                if *min_len > 0 { format!("{min_len}+ in ") } else { "numbers in ".into() },
                interval(*min, *max, *min_inclusive, *max_inclusive)
            )
        }
        ParamKind::Bool => "true, false".into(),
        ParamKind::Choice(words) => words.iter().map(|w| format!("`\"{w}\"`")).collect::<Vec<_>>().join(", "),
        ParamKind::Text => "a word".into(),
        ParamKind::Table => "a table".into(),
    }
}

fn default_cell(p: &ParamSpec) -> String {
    match (&p.default, &p.derived) {
        (Some(d), _) => format!("`{d}`"),
        (None, Some(how)) => cell(how),
        (None, None) => "required".into(),
    }
}

fn param_table(s: &mut String, params: &[&ParamSpec], strip: &str) {
    let _ = writeln!(s, "| key | unit | range | default | description |");
    let _ = writeln!(s, "| --- | --- | --- | --- | --- |");
    for p in params {
        let key = p.name.strip_prefix(strip).unwrap_or(&p.name);
        let _ = writeln!(s, "| `{key}` | {} | {} | {} | {} |", cell(&p.unit), cell(&range_cell(p)), default_cell(p), cell(&p.description));
    }
}

fn header(s: &mut String, title: &str, section: Section, what: &str) {
    let _ = writeln!(s, "# {title}\n");
    let _ = writeln!(s, "{what} Generated from the registry by `{}`; a test fails when this copy is stale.\n", regeneration_command(section));
}

fn laws_markdown(registry: &Registry) -> String {
    let mut s = String::new();
    header(
        &mut s,
        "Contact laws",
        Section::Laws,
        "The contact models and the laws they are made of, with every parameter's unit, range and default. A `[contact]` table names a model by `type` and may replace any part by name (`normal = { type = \"jkr\", surface_energy_j_m2 = 0.05 }`).",
    );
    for kind in PluginKind::ALL.into_iter().filter(|k| *k != PluginKind::Rig) {
        let names = registry.names(kind);
        if names.is_empty() {
            continue;
        }
        let _ = writeln!(s, "## {}s\n", capitalized(kind.word()));
        for name in names {
            let e = registry.get(kind, &name).unwrap();
            let _ = writeln!(s, "### `{name}`\n\n{}{}\n", e.info.description, origin(&e.info.origin));
            if e.info.params.is_empty() {
                if kind != PluginKind::ContactPreset {
                    let _ = writeln!(s, "No parameters.\n");
                }
            } else {
                param_table(&mut s, &e.info.params.iter().collect::<Vec<_>>(), "");
                s.push('\n');
            }
        }
    }
    let fused = fused_kernels(registry);
    if !fused.is_empty() {
        let _ = writeln!(s, "## Fused kernels\n\nWhole laws for one combination of parts, chosen wherever a contact names exactly these parts:\n");
        for (label, origin) in fused {
            let _ = writeln!(s, "- `{label}`{origin}");
        }
    }
    s
}

fn rigs_markdown(registry: &Registry) -> String {
    let mut s = String::new();
    header(
        &mut s,
        "Rig reference",
        Section::Rigs,
        "Every key of each rig's config (`type = \"...\"` names the rig), by table: unit, range and default. A key given in the config always wins; a default that names a profile is the profile's value, taken only where the key is unset. An absent table and an empty one mean the same; a table with a required key may be left out as a whole.",
    );
    for name in registry.names(PluginKind::Rig) {
        let e = registry.get(PluginKind::Rig, &name).unwrap();
        let _ = writeln!(s, "## `{name}`\n\n{}{}\n", e.info.description, origin(&e.info.origin));
        let mut groups: Vec<&str> = Vec::new();
        for p in &e.info.params {
            let g = p.name.rfind('.').map(|i| &p.name[..i]).unwrap_or("");
            if !groups.contains(&g) {
                groups.push(g);
            }
        }
        for g in groups {
            let params: Vec<&ParamSpec> = e.info.params.iter().filter(|p| p.name.rfind('.').map(|i| &p.name[..i]).unwrap_or("") == g).collect();
            if g.is_empty() {
                let _ = writeln!(s, "Top level:\n");
                param_table(&mut s, &params, "");
            } else {
                let _ = writeln!(s, "`[{g}]`:\n");
                param_table(&mut s, &params, &format!("{g}."));
            }
            s.push('\n');
        }
    }
    s.truncate(s.trim_end().len());
    s.push('\n');
    s
}

fn capitalized(w: &str) -> String {
    let mut c = w.chars();
    c.next().map(|f| f.to_uppercase().collect::<String>() + c.as_str()).unwrap_or_default()
}
