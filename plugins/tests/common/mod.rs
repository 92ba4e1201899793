#![allow(dead_code)]
use demcal_core::contact::ContactSpec;
use demcal_core::domain::Domain;
use demcal_core::material::Material;
use demcal_core::math::Vec3;
use demcal_core::particles::SphereSpec;
use demcal_core::registry::Registry;
use demcal_core::scene::SceneBuilder;
use demcal_core::simulation::{Settings, Simulation};
use demcal_core::walls::{WallBody, WallMotion, WallShape};

pub fn registry() -> Registry {
    demcal_plugins::link();
    Registry::from_inventory().expect("registry")
}

pub fn contact(reg: &Registry, toml_text: &str) -> ContactSpec {
    reg.resolve_contact(&toml_text.parse().unwrap()).unwrap()
}

/// A material whose pair modulus with itself is `e_star`.
pub fn material(name: &str, e_star: f64, restitution: f64, friction: f64) -> Material {
    Material {
        name: name.into(),
        density_kg_m3: 1000.0,
        youngs_modulus_pa: Material::youngs_modulus_for_pair_modulus(e_star, 0.3),
        poisson_ratio: 0.3,
        restitution,
        sliding_friction: friction,
        rolling_friction: 0.0,
    }
}

pub fn settings(dt: f64, skin: f64, gravity: Vec3) -> Settings {
    Settings { dt, skin, gravity, max_overlap_fraction: 0.5, check_every: 1000, threads: 1, sort_every: 0 }
}

pub fn sphere(sim: &mut Simulation, x: Vec3, v: Vec3, r: f64, locked: bool) -> usize {
    let density = sim.state.materials.get(0).density_kg_m3;
    let i = sim.particles_mut().push(SphereSpec { position: x, velocity: v, radius: r, material: 0, density, rotation_locked: locked });
    sim.after_particles_changed();
    i
}

pub fn open_box(l: f64) -> Domain {
    Domain::new(Vec3::new(-l, -l, -l), Vec3::new(l, l, l), [false; 3])
}

pub fn with_floor(b: SceneBuilder, normal: Vec3, material: &str) -> SceneBuilder {
    b.wall(WallBody::new("floor", WallMotion::Fixed), vec![(WallShape::infinite_plane(normal), Vec3::zeros(), material)])
}

/// `n` spheres (d ~ N(2 mm, 0.2 mm)) thrown down and sideways onto a floor in a 10 mm box
/// periodic in x and y, with the contact law of `table` (E' = 1e7 Pa, e = 0.5, mu = 0.5,
/// mu_r = 0.2): a bed that collides, slides, rolls and settles.
pub fn falling_bed(reg: &Registry, table: &str, n: usize) -> Simulation {
    use demcal_core::insertion::{insert_random, seeded_rng, InsertSpec, Region, SizeDistribution};
    let l = 0.01;
    let domain = Domain::new(Vec3::zeros(), Vec3::new(l, l, 0.03), [true, true, false]);
    let spec = contact(reg, table);
    let m = Material { rolling_friction: 0.2, ..material("m", 1e7, 0.5, 0.5) };
    let mut sim = SceneBuilder::new(domain)
        .material(m)
        .contact(spec)
        .settings(settings(4e-6, 2e-4, Vec3::new(0.0, 0.0, -9.81)))
        .wall(WallBody::new("floor", WallMotion::Fixed), vec![(WallShape::infinite_plane(Vec3::z()), Vec3::zeros(), "m")])
        .build(reg)
        .unwrap();
    let insert = InsertSpec {
        region: Region::Box { lo: [0.0, 0.0, 0.0], hi: [l, l, 0.024] },
        sizes: SizeDistribution::Normal { mean: 2e-3, std: 2e-4, truncate_sigmas: 2.0 },
        material: 0,
        rotation_locked: false,
        velocity: Vec3::new(0.3, 0.1, -0.5),
    };
    insert_random(&mut sim, &insert, n, &mut seeded_rng(5), 1000).unwrap();
    sim
}
