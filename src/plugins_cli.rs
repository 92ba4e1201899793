//! `demcal plugins list`.

use demcal_core::params::ParamSpec;
use demcal_core::registry::{Origin, PluginKind, Registry};
use std::fmt::Write as _;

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
            let origin = match &e.info.origin {
                Origin::Builtin => String::new(),
                Origin::Library(p) => format!(" [loaded from {}]", p.display()),
            };
            let _ = writeln!(s, "  {:<24} {}{}", name, e.info.description, origin);
            for p in &e.info.params {
                let _ = writeln!(s, "      {}", describe(p));
            }
        }
        s.push('\n');
    }
    // Whole laws for one combination of parts, chosen wherever a contact names exactly them.
    let mut fused: Vec<(String, String)> = Registry::fused_kernels()
        .map(|k| {
            let parts = [Some(k.normal), Some(k.damping), Some(k.tangential), k.rolling];
            (parts.into_iter().flatten().collect::<Vec<_>>().join("+"), String::new())
        })
        .collect();
    fused.sort();
    fused.extend(registry.pair_laws().map(|l| (l.label(), format!(" [loaded from {}]", l.path().display()))));
    if !fused.is_empty() {
        let _ = writeln!(s, "fused kernels (chosen where a contact names exactly these parts):");
        for (label, origin) in fused {
            let _ = writeln!(s, "  {label}{origin}");
        }
    }
    s
}

fn describe(p: &ParamSpec) -> String {
    let default = p.default.as_ref().map(|d| format!(" (default {d})")).unwrap_or_else(|| " (required)".into());
    format!("{:<28} {}; {}{}", p.name, p.description, p.describe_range(), default)
}
