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
    s
}

fn describe(p: &ParamSpec) -> String {
    let default = p.default.as_ref().map(|d| format!(" (default {d})")).unwrap_or_else(|| " (required)".into());
    format!("{:<28} {}; {}{}", p.name, p.description, p.describe_range(), default)
}
