//! Building a simulation programmatically: domain, materials, contact models by material
//! pair, walls, settings. Rigs and the config loader both use it.

use crate::contact::ContactSpec;
use crate::domain::Domain;
use crate::error::{CoreError, Result};
use crate::material::{InteractionOverride, Material, MaterialTable};
use crate::math::Vec3;
use crate::neighbor::PairList;
use crate::registry::Registry;
use crate::simulation::{Settings, Simulation, State, WallContactList};
use crate::walls::{WallBody, WallPrimitive, WallShape};

pub struct SceneBuilder {
    domain: Domain,
    materials: Vec<Material>,
    overrides: Vec<InteractionOverride>,
    default_contact: Option<ContactSpec>,
    pair_contacts: Vec<([String; 2], ContactSpec)>,
    bodies: Vec<WallBody>,
    primitives: Vec<(WallShape, Vec3, String, usize)>,
    settings: Settings,
}

impl SceneBuilder {
    pub fn new(domain: Domain) -> Self {
        SceneBuilder {
            domain,
            materials: Vec::new(),
            overrides: Vec::new(),
            default_contact: None,
            pair_contacts: Vec::new(),
            bodies: Vec::new(),
            primitives: Vec::new(),
            settings: Settings::default(),
        }
    }
    pub fn material(mut self, m: Material) -> Self {
        self.materials.push(m);
        self
    }
    pub fn interaction(mut self, o: InteractionOverride) -> Self {
        self.overrides.push(o);
        self
    }
    /// The contact model of every pair not named by [`SceneBuilder::pair_contact`].
    pub fn contact(mut self, spec: ContactSpec) -> Self {
        self.default_contact = Some(spec);
        self
    }
    pub fn pair_contact(mut self, a: &str, b: &str, spec: ContactSpec) -> Self {
        self.pair_contacts.push(([a.into(), b.into()], spec));
        self
    }
    pub fn settings(mut self, settings: Settings) -> Self {
        self.settings = settings;
        self
    }
    /// A wall body made of primitives `(shape, origin, material name)`.
    pub fn wall(mut self, body: WallBody, primitives: Vec<(WallShape, Vec3, &str)>) -> Self {
        let b = self.bodies.len();
        self.bodies.push(body);
        for (shape, origin, material) in primitives {
            self.primitives.push((shape, origin, material.to_string(), b));
        }
        self
    }

    pub fn build(self, registry: &Registry) -> Result<Simulation> {
        let materials = MaterialTable::new(self.materials, self.overrides)?;
        if materials.is_empty() {
            return Err(CoreError::config("a scene needs at least one [[material]]"));
        }
        if let Some(i) = self.bodies.iter().enumerate().position(|(i, b)| self.bodies[..i].iter().any(|o| o.name == b.name)) {
            return Err(CoreError::config(format!("wall `{}` is defined twice; give each wall its own name", self.bodies[i].name)));
        }
        let default = self.default_contact.ok_or_else(|| CoreError::config("a scene needs a [contact] model"))?;
        let n = materials.len();
        let mut specs = vec![default; n * n];
        for (names, spec) in self.pair_contacts {
            let (a, b) = (materials.index_of(&names[0])?, materials.index_of(&names[1])?);
            specs[a * n + b] = spec.clone();
            specs[b * n + a] = spec;
        }
        let mut primitives = Vec::new();
        for (shape, origin, material, body) in self.primitives {
            primitives.push(WallPrimitive { shape, origin, material: materials.index_of(&material)? as u16, body });
        }
        for a in 0..3 {
            if self.domain.hi[a] <= self.domain.lo[a] {
                return Err(CoreError::config(format!("domain: hi[{a}] must exceed lo[{a}]")));
            }
        }
        if !(self.settings.dt > 0.0 && self.settings.dt.is_finite()) {
            return Err(CoreError::config(format!("time step {} must be positive", self.settings.dt)));
        }
        let state = State {
            domain: self.domain,
            particles: Default::default(),
            materials,
            contact_specs: specs,
            bodies: self.bodies,
            primitives,
            settings: self.settings,
            time: 0.0,
            step: 0,
            pairs: PairList::default(),
            wall_contacts: WallContactList::default(),
            reference_positions: Vec::new(),
            reference_wall_displacements: Vec::new(),
            rebuilds: 0,
            pair_outputs: Vec::new(),
            pair_active: Vec::new(),
            wall_outputs: Vec::new(),
            clumps: Default::default(),
            sorted_at_step: None,
        };
        Simulation::from_state(state, registry)
    }
}

impl Simulation {
    /// Sets the time step.
    pub fn set_dt(&mut self, dt: f64) -> Result<()> {
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(CoreError::config(format!("time step {dt} must be positive")));
        }
        self.state.settings.dt = dt;
        Ok(())
    }

    /// Rayleigh time of the mean particle (its radius and the most common material).
    pub fn rayleigh_time_of_mean_particle(&self) -> Option<f64> {
        let p = self.particles();
        if p.is_empty() {
            return None;
        }
        let mut counts = vec![0usize; self.state.materials.len()];
        for &m in &p.material {
            counts[m as usize] += 1;
        }
        let m = (0..counts.len()).max_by_key(|&k| counts[k]).unwrap();
        Some(crate::timestep::rayleigh_time(p.mean_radius(), self.state.materials.get(m)))
    }

    /// The critical time steps against the current one: the Rayleigh time of the mean and of
    /// the smallest sphere, and the shortest Hertz collision (Johnson 11.2, [`crate::timestep::hertz_contact_time`])
    /// of each material's smallest sphere with its twin (`m* = m/2`, `R* = r/2`, at
    /// `particle_speed_m_s`) and with each wall material (`m* = m`, `R* = r`, at
    /// `wall_speed_m_s`). `None` without particles.
    pub fn critical_time_steps(&self, particle_speed_m_s: f64, wall_speed_m_s: f64) -> Option<crate::timestep::CriticalTimeSteps> {
        use crate::timestep::{hertz_contact_time, rayleigh_time, CriticalTimeSteps};
        let p = self.particles();
        let rayleigh_mean_s = self.rayleigh_time_of_mean_particle()?;
        let materials = &self.state.materials;
        let mut rayleigh_min_s = f64::INFINITY;
        // The smallest sphere of each material: (radius, mass).
        let mut smallest: Vec<Option<(f64, f64)>> = vec![None; materials.len()];
        for i in 0..p.len() {
            let m = p.material[i] as usize;
            rayleigh_min_s = rayleigh_min_s.min(rayleigh_time(p.radius[i], materials.get(m)));
            if smallest[m].map_or(true, |(r, _)| p.radius[i] < r) {
                smallest[m] = Some((p.radius[i], p.mass[i]));
            }
        }
        let mut hertz_s = f64::INFINITY;
        let mut impact_speed_m_s = particle_speed_m_s;
        for (m, s) in smallest.iter().enumerate() {
            let Some((r, mass)) = *s else { continue };
            let t = hertz_contact_time(0.5 * mass, 0.5 * r, materials.pair(m, m).e_star, particle_speed_m_s);
            if t < hertz_s {
                (hertz_s, impact_speed_m_s) = (t, particle_speed_m_s);
            }
            for w in &self.state.primitives {
                let t = hertz_contact_time(mass, r, materials.pair(m, w.material as usize).e_star, wall_speed_m_s);
                if t < hertz_s {
                    (hertz_s, impact_speed_m_s) = (t, wall_speed_m_s);
                }
            }
        }
        Some(CriticalTimeSteps { dt_s: self.dt(), rayleigh_mean_s, rayleigh_min_s, hertz_s, impact_speed_m_s })
    }

    /// `dt = "auto"`: a fraction of the Rayleigh time of the mean particle.
    pub fn set_auto_dt(&mut self, fraction: f64) -> Result<f64> {
        let t = self.rayleigh_time_of_mean_particle().ok_or_else(|| CoreError::config("dt = \"auto\" needs particles to size the step"))?;
        let dt = fraction * t;
        self.set_dt(dt)?;
        Ok(dt)
    }

    /// Sets the Verlet skin. Nothing is defaulted here: a zero skin rebuilds the neighbor list
    /// at every step in which anything moved (a scene config defaults it to 10% of the mean
    /// diameter, `simulation.skin_m`).
    pub fn set_skin(&mut self, skin: f64) {
        self.state.settings.skin = skin;
        self.invalidate_neighbors();
    }
}
