//! Fused kernels against the parts composed through their trait objects: for every registered
//! fused kernel, a cohesive, rolling, sliding bed gives bit-identical trajectories both ways.

mod common;
use common::*;
use demcal_core::registry::Registry;
use demcal_core::simulation::Simulation;

/// The contact table naming exactly the parts of a kernel, with parameters that make every
/// branch work (cohesion, plasticity, a linear spring stiff enough for the time step).
fn contact_table(k: &demcal_core::contact::FusedKernel) -> String {
    let part = |name: &str| -> String {
        match name {
            "jkr" | "dmt" => format!("{{ type = \"{name}\", surface_energy_j_m2 = 0.05 }}"),
            "eepa" => format!("{{ type = \"{name}\", surface_energy_j_m2 = 0.05, plasticity_ratio = 0.5 }}"),
            "linear_hysteretic" => format!("{{ type = \"{name}\", plasticity_ratio = 0.5 }}"),
            "linear_spring" => format!("{{ type = \"{name}\", stiffness_n_m = 2e4 }}"),
            _ => format!("\"{name}\""),
        }
    };
    let mut t = format!("normal = {}\ndamping = {}\ntangential = {}\n", part(k.normal), part(k.damping), part(k.tangential));
    t.push_str(&format!("rolling = {}\n", k.rolling.map(part).unwrap_or_else(|| "\"none\"".into())));
    t
}

fn bits(sim: &Simulation) -> Vec<u64> {
    let p = sim.particles();
    let mut v: Vec<u64> = Vec::new();
    for i in 0..p.len() {
        for x in p.position[i].iter().chain(p.velocity[i].iter()).chain(p.angular_velocity[i].iter()) {
            v.push(x.to_bits());
        }
    }
    v.extend(sim.state.pairs.history.iter().map(|x| x.to_bits()));
    v
}

#[test]
fn every_fused_kernel_matches_its_composed_parts_bit_for_bit() {
    let fused_reg = registry();
    let mut composed_reg = registry();
    composed_reg.set_fused_kernels(false);
    let kernels: Vec<_> = Registry::fused_kernels().collect();
    assert!(kernels.len() >= 10, "the plugin crate registers its fused kernels ({} found)", kernels.len());
    for k in kernels {
        let table = contact_table(k);
        let mut a = falling_bed(&fused_reg, &table, 120);
        let mut b = falling_bed(&composed_reg, &table, 120);
        assert!(a.model(0, 0).is_fused(), "{table}: the registry picks the fused kernel");
        assert!(!b.model(0, 0).is_fused(), "{table}: composed on request");
        let mut contacts = 0;
        for step in 0..4000 {
            a.step().unwrap();
            b.step().unwrap();
            if step % 100 == 99 {
                assert_eq!(bits(&a), bits(&b), "{table}: fused and composed differ at step {step}");
                contacts = contacts.max(a.contact_counts().0);
            }
        }
        assert!(contacts > 10, "{table}: the bed must be in contact ({contacts} contacts)");
    }
}

/// The engine's laws sit behind `Arc<dyn ContactLaw>`; the dispatch benchmark compares them
/// with the same steps calling the concrete type (`run_steps_static`). Both give the same bits,
/// and a type that is not the law's is refused with the law named.
#[test]
fn a_law_called_as_its_concrete_type_gives_the_bits_of_its_trait_object() {
    use demcal_core::contact::{Composed, NoRolling};
    use demcal_plugins::{damping::Tsuji, dmt::Dmt, fused::HertzMindlinLanes, tangential::Mindlin};
    type FusedDmt = Composed<Dmt, Tsuji, Mindlin, NoRolling>;
    let reg = registry();
    let hertz = "normal = \"hertz\"\ndamping = \"tsuji\"\ntangential = \"mindlin\"\n";
    let dmt = "normal = { type = \"dmt\", surface_energy_j_m2 = 0.05 }\ndamping = \"tsuji\"\ntangential = \"mindlin\"\n";
    for (table, statically) in [
        (hertz, (|s: &mut Simulation| s.run_steps_static::<HertzMindlinLanes>(500)) as fn(&mut Simulation) -> demcal_core::Result<()>),
        (dmt, |s: &mut Simulation| s.run_steps_static::<FusedDmt>(500)),
    ] {
        let mut a = falling_bed(&reg, table, 120);
        let mut b = falling_bed(&reg, table, 120);
        for round in 0..8 {
            a.run_steps(500).unwrap();
            statically(&mut b).unwrap();
            assert_eq!(bits(&a), bits(&b), "{table}: static and dynamic dispatch differ after round {round}");
        }
        assert!(a.contact_counts().0 > 10, "{table}: the bed must be in contact");
    }
    let mut c = falling_bed(&reg, hertz, 20);
    let e = c.run_steps_static::<FusedDmt>(1).unwrap_err().to_string();
    assert!(e.contains("hertz+tsuji+mindlin") && e.contains("Dmt"), "{e}");
    assert_eq!(c.step_count(), 0, "a refused type runs no step");
}
