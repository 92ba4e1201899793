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
    Settings { dt, skin, gravity, max_overlap_fraction: 0.5, check_every: 1000, threads: 1 }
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
