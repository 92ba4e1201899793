//! Nanoseconds per contact evaluation of every registered law, a benchmark group per law
//! driven from the registry: a new normal law (built in, or loaded with `DEMCAL_PLUGIN=PATH`)
//! is benchmarked without new bench code. Each normal law runs composed with `tsuji` and
//! `mindlin`; every preset runs as registered. Where a fused kernel exists the group has two
//! functions, `fused` (what the engine runs) and `composed` (the parts through their trait
//! objects).
//!
//! `cargo bench -p demcal-plugins --bench contact_laws`

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use demcal_core::contact::{ContactKinematics, ContactLaw};
use demcal_core::material::{Material, PairProperties};
use demcal_core::math::Vec3;
use demcal_core::params::{ParamKind, ParamSpec};
use demcal_core::registry::{PluginKind, Registry};
use rand::{Rng, SeedableRng};
use std::hint::black_box;
use std::sync::Arc;

const CONTACTS: usize = 1024;

/// A value for a parameter without a default: by unit, else the middle of its range.
fn guess(p: &ParamSpec) -> Option<toml::Value> {
    if p.default.is_some() {
        return None;
    }
    let by_unit = match p.unit.as_ref() {
        "J/m^2" => Some(0.05),
        "N/m" => Some(2e4),
        "N" => Some(0.0),
        "m" => Some(1e-5),
        _ => None,
    };
    match &p.kind {
        ParamKind::Number { min, max, .. } => {
            let mid = if min.is_finite() && max.is_finite() {
                0.5 * (min + max)
            } else if min.is_finite() {
                min + 1.0
            } else {
                1.0
            };
            Some(toml::Value::Float(by_unit.unwrap_or(mid)))
        }
        ParamKind::Bool => Some(toml::Value::Boolean(false)),
        ParamKind::Choice(c) => c.first().map(|w| toml::Value::String(w.to_string())),
        _ => None,
    }
}

fn part_table(reg: &Registry, kind: PluginKind, name: &str) -> toml::Table {
    let mut t = toml::Table::new();
    t.insert("type".into(), name.into());
    for p in &reg.get(kind, name).unwrap().info.params {
        if let Some(v) = guess(p) {
            t.insert(p.name.to_string(), v);
        }
    }
    t
}

/// Contacts of 1 mm spheres at overlaps of 1e-6 to 1e-5 m, sliding and rolling.
fn kinematics() -> Vec<ContactKinematics> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let r = 1e-3;
    let m = 1000.0 * 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    let mut v = |s: f64| Vec3::new(rng.gen_range(-s..s), rng.gen_range(-s..s), rng.gen_range(-s..s));
    (0..CONTACTS)
        .map(|_| {
            let n = v(1.0).normalize();
            let overlap = 1e-6 + 9e-6 * (v(1.0).x.abs());
            let vt = v(0.01);
            ContactKinematics {
                normal: n,
                overlap,
                r_star: 0.5 * r,
                m_star: 0.5 * m,
                radius_i: r,
                radius_j: r,
                lever_i: r - 0.5 * overlap,
                lever_j: r - 0.5 * overlap,
                v_n: v(0.01).x,
                v_t: vt - n * n.dot(&vt),
                omega_i: v(10.0),
                omega_j: v(10.0),
                mass_i: m,
                mass_j: m,
                dt: 8e-6,
            }
        })
        .collect()
}

fn pair() -> PairProperties {
    let m = Material::from_pair_modulus("m", 1000.0, 1e7, 0.3, 0.9, 0.4, 0.1);
    PairProperties::combine(&m, &m, None)
}

fn bench_law(c: &mut Criterion, reg: &Registry, composed: &Registry, label: &str, table: &toml::Table) {
    let Ok(spec) = reg.resolve_contact(table) else {
        eprintln!("skipping {label}: its parameters need values this bench cannot guess");
        return;
    };
    let kin = kinematics();
    let mut pair = pair();
    reg.build_contact(&spec).unwrap().derive_pair_constants(&mut pair);
    let mut group = c.benchmark_group(format!("contact/{label}"));
    group.throughput(Throughput::Elements(CONTACTS as u64));
    let mut laws: Vec<(&str, Arc<dyn ContactLaw>)> = vec![("composed", composed.build_law(&spec).unwrap())];
    let fused = reg.build_law(&spec).unwrap();
    if fused.is_fused() {
        laws.push(("fused", fused));
    }
    for (name, law) in laws {
        let stride = law.history_len().max(1);
        let mut history = vec![0.0; CONTACTS * stride];
        group.bench_function(BenchmarkId::from_parameter(name), |b| {
            b.iter(|| {
                let mut sum = 0.0;
                for (k, h) in kin.iter().zip(history.chunks_mut(stride)) {
                    if let Some(o) = law.evaluate(black_box(k), &pair, h) {
                        sum += o.force_i.x;
                    }
                }
                black_box(sum)
            })
        });
    }
    group.finish();
}

fn contact_laws(c: &mut Criterion) {
    demcal_plugins::link();
    let mut reg = Registry::from_inventory().unwrap();
    if let Ok(path) = std::env::var("DEMCAL_PLUGIN") {
        demcal_core::dynamic::load_library(&mut reg, std::path::Path::new(&path)).expect("loading DEMCAL_PLUGIN");
    }
    let mut composed = reg.clone();
    composed.set_fused_kernels(false);
    for name in reg.names(PluginKind::Normal) {
        let mut t = toml::Table::new();
        t.insert("normal".into(), part_table(&reg, PluginKind::Normal, &name).into());
        t.insert("damping".into(), "tsuji".into());
        t.insert("tangential".into(), "mindlin".into());
        bench_law(c, &reg, &composed, &format!("{name}+tsuji+mindlin"), &t);
    }
    for name in reg.names(PluginKind::ContactPreset) {
        let mut t = toml::Table::new();
        t.insert("type".into(), name.clone().into());
        if let demcal_core::registry::Builder::Preset(parts) = &reg.get(PluginKind::ContactPreset, &name).unwrap().builder {
            // Values for the normal part's parameters that have no default.
            t.insert("normal".into(), part_table(&reg, PluginKind::Normal, parts.normal).into());
        }
        bench_law(c, &reg, &composed, &format!("preset/{name}"), &t);
    }
    for name in reg.names(PluginKind::Rolling) {
        let mut t = toml::Table::new();
        t.insert("type".into(), "hertz_mindlin".into());
        t.insert("rolling".into(), part_table(&reg, PluginKind::Rolling, &name).into());
        bench_law(c, &reg, &composed, &format!("hertz_mindlin+{name}"), &t);
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).warm_up_time(std::time::Duration::from_millis(300)).measurement_time(std::time::Duration::from_secs(1));
    targets = contact_laws
}
criterion_main!(benches);
