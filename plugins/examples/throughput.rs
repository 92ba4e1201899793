//! Throughput of the reference problem of the benchmark issue: N spheres (d ~ N(2 mm, 0.2 mm)
//! truncated at 2 sigma, rho = 1000, E' = 1e7 Pa, e = 0.9, mu = 0.4) from a lattice settled
//! under gravity on a flat wall in a box periodic in x and y, then timed over a number of
//! steps at dt = 8e-6 s with a 0.4 mm skin.
//!
//! `cargo run --release -p demcal-plugins --example throughput -- [N] [steps] [threads] [contact]`

use demcal_core::domain::Domain;
use demcal_core::insertion::{seeded_rng, SizeDistribution};
use demcal_core::material::Material;
use demcal_core::math::Vec3;
use demcal_core::particles::SphereSpec;
use demcal_core::registry::Registry;
use demcal_core::scene::SceneBuilder;
use demcal_core::simulation::Settings;
use demcal_core::walls::{WallBody, WallMotion, WallShape};
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(10_000);
    let steps: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(2_000);
    let threads: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(1);
    let contact = args.get(4).cloned().unwrap_or_else(|| "type = \"hertz_mindlin\"".into());
    demcal_plugins::link();
    let reg = Registry::from_inventory().unwrap();
    // 20 x 20 x 25 lattice for 10,000; the box grows with N at the same height ratio.
    let side = ((n as f64 / 25.0).sqrt()).ceil() as usize;
    let layers = n.div_ceil(side * side);
    let spacing = 2.5e-3;
    let l = side as f64 * spacing;
    let domain = Domain::new(Vec3::zeros(), Vec3::new(l, l, layers as f64 * spacing + 0.01), [true, true, false]);
    let m = Material {
        name: "m".into(),
        density_kg_m3: 1000.0,
        youngs_modulus_pa: 1.82e7,
        poisson_ratio: 0.3,
        restitution: 0.9,
        sliding_friction: 0.4,
        rolling_friction: 0.1,
    };
    let spec = reg.resolve_contact(&contact.parse().unwrap()).unwrap();
    let settings = Settings { dt: 8e-6, skin: 4e-4, gravity: Vec3::new(0.0, 0.0, -9.81), max_overlap_fraction: 0.3, check_every: 1000, threads };
    let mut sim = SceneBuilder::new(domain)
        .material(m)
        .contact(spec)
        .settings(settings)
        .wall(WallBody::new("floor", WallMotion::Fixed), vec![(WallShape::infinite_plane(Vec3::z()), Vec3::zeros(), "m")])
        .build(&reg)
        .unwrap();
    let sizes = SizeDistribution::Normal { mean: 2e-3, std: 2e-4, truncate_sigmas: 2.0 };
    let mut rng = seeded_rng(1);
    let mut k = 0;
    'fill: for z in 0..layers {
        for y in 0..side {
            for x in 0..side {
                if k == n {
                    break 'fill;
                }
                let pos = Vec3::new((x as f64 + 0.5) * spacing, (y as f64 + 0.5) * spacing, (z as f64 + 0.5) * spacing + 1.2e-3);
                sim.particles_mut().push(SphereSpec {
                    position: pos,
                    velocity: Vec3::zeros(),
                    radius: 0.5 * sizes.sample(&mut rng),
                    material: 0,
                    density: 1000.0,
                    rotation_locked: false,
                });
                k += 1;
            }
        }
    }
    sim.after_particles_changed();
    let t = Instant::now();
    let mut settle_steps = 0;
    loop {
        sim.run_steps(2500).unwrap();
        settle_steps += 2500;
        let ke = sim.kinetic_energy() / n as f64;
        if ke < 1e-9 || settle_steps >= 100_000 {
            eprintln!("settled in {settle_steps} steps ({:.1} s), KE per particle {ke:.2e} J", t.elapsed().as_secs_f64());
            break;
        }
    }
    let rebuilds0 = sim.state.rebuilds;
    let t = Instant::now();
    sim.run_steps(steps).unwrap();
    let wall = t.elapsed().as_secs_f64();
    println!(
        "N = {n}, steps = {steps}, threads = {threads}, wall {wall:.3} s, {:.3} M particle-steps/s, coordination {:.2}, rebuilds {}",
        n as f64 * steps as f64 / wall / 1e6,
        sim.coordination_number(),
        sim.state.rebuilds - rebuilds0
    );
}
