//! Critical time steps of a scene.

use crate::material::Material;

/// Rayleigh time of a sphere: `pi r sqrt(rho / G) / (0.1631 nu + 0.8766)`, with
/// `G = E / (2 (1 + nu))` (the usual DEM bound; EDEM and LIGGGHTS quote it).
pub fn rayleigh_time(radius: f64, material: &Material) -> f64 {
    let g = material.youngs_modulus_pa / (2.0 * (1.0 + material.poisson_ratio));
    std::f64::consts::PI * radius * (material.density_kg_m3 / g).sqrt() / (0.1631 * material.poisson_ratio + 0.8766)
}

/// Hertz contact duration of a head-on impact at relative speed `v`:
/// `t_c = 2.868 (m*^2 / (R* E'^2 v))^(1/5)` (Johnson, Contact Mechanics, 11.2).
pub fn hertz_contact_time(m_star: f64, r_star: f64, e_star: f64, v: f64) -> f64 {
    // 2.868 = 2 * 1.4716 * (15/16)^(2/5) ... the exact constant is 2 * sqrt(pi) Gamma(2/5)/(Gamma(9/10)) (5/4)^(2/5) / 5^(...)
    hertz_time_constant() * (m_star * m_star / (r_star * e_star * e_star * v)).powf(0.2)
}

/// The exact constant of the Hertz contact time: `2 (15/16)^(2/5) * I`, with
/// `I = integral_0^1 dx / sqrt(1 - x^(5/2)) = sqrt(pi) Gamma(7/5) / Gamma(9/10)`.
pub fn hertz_time_constant() -> f64 {
    // Gamma(7/5) = 0.887263817503075, Gamma(9/10) = 1.068628702119319.
    let integral = std::f64::consts::PI.sqrt() * 0.887_263_817_503_075 / 1.068_628_702_119_319;
    2.0 * (15.0f64 / 16.0).powf(0.4) * integral
}

/// Peak overlap of a Hertz impact: `(15 m* v^2 / (16 E' sqrt(R*)))^(2/5)`.
pub fn hertz_peak_overlap(m_star: f64, r_star: f64, e_star: f64, v: f64) -> f64 {
    (15.0 * m_star * v * v / (16.0 * e_star * r_star.sqrt())).powf(0.4)
}

/// Above this fraction of the smallest sphere's Rayleigh time a run is warned: the top of the
/// 0.2 to 0.4 band DEM codes commonly recommend (`dt = "auto"` takes 0.2 of the mean sphere's).
pub const RAYLEIGH_FRACTION_LIMIT: f64 = 0.4;

/// Above this fraction of the shortest Hertz collision a run is warned: five steps per
/// collision. Velocity Verlet is unstable above `2 / omega_max`, and a Hertz impact's stiffest
/// instant has `omega_max = 1.369 v / delta_max` with `t_c = 2.94 delta_max / v`, so the limit
/// is `t_c / 2.0`; the warning keeps a factor 2.5 below it.
pub const HERTZ_FRACTION_LIMIT: f64 = 0.2;

/// The critical time steps of a scene against its time step, for the check before a run.
#[derive(Clone, Debug, PartialEq)]
pub struct CriticalTimeSteps {
    pub dt_s: f64,
    /// Rayleigh time of the mean sphere (what `dt = "auto"` scales).
    pub rayleigh_mean_s: f64,
    /// Rayleigh time of the smallest sphere (the critical one).
    pub rayleigh_min_s: f64,
    /// The shortest Hertz collision ([`hertz_contact_time`]) of a sphere with its twin or a wall
    /// at the expected impact speed.
    pub hertz_s: f64,
    /// The relative speed the Hertz estimate assumes.
    pub impact_speed_m_s: f64,
}

impl CriticalTimeSteps {
    pub fn rayleigh_fraction(&self) -> f64 {
        self.dt_s / self.rayleigh_min_s
    }
    pub fn hertz_fraction(&self) -> f64 {
        self.dt_s / self.hertz_s
    }

    /// One line: the time step and the fractions of the critical ones it is.
    pub fn summary(&self) -> String {
        format!(
            "time step {:.3e} s: {:.3} of the mean sphere's Rayleigh time {:.3e} s, {:.3} of the smallest's {:.3e} s, {:.3} of the shortest Hertz collision {:.3e} s at {:.3} m/s",
            self.dt_s,
            self.dt_s / self.rayleigh_mean_s,
            self.rayleigh_mean_s,
            self.rayleigh_fraction(),
            self.rayleigh_min_s,
            self.hertz_fraction(),
            self.hertz_s,
            self.impact_speed_m_s
        )
    }

    /// A warning where the time step exceeds [`RAYLEIGH_FRACTION_LIMIT`] of the smallest
    /// sphere's Rayleigh time or [`HERTZ_FRACTION_LIMIT`] of the shortest Hertz collision.
    pub fn warning(&self) -> Option<String> {
        let mut over = Vec::new();
        if self.rayleigh_fraction() > RAYLEIGH_FRACTION_LIMIT {
            over.push(format!("{:.3} of the smallest sphere's Rayleigh time (limit {RAYLEIGH_FRACTION_LIMIT})", self.rayleigh_fraction()));
        }
        if self.hertz_fraction() > HERTZ_FRACTION_LIMIT {
            over.push(format!(
                "{:.3} of the shortest Hertz collision at {:.3} m/s (limit {HERTZ_FRACTION_LIMIT}: five steps a collision; unstable from 0.5)",
                self.hertz_fraction(),
                self.impact_speed_m_s
            ));
        }
        if over.is_empty() {
            return None;
        }
        let safe = (RAYLEIGH_FRACTION_LIMIT * self.rayleigh_min_s).min(HERTZ_FRACTION_LIMIT * self.hertz_s);
        Some(format!(
            "the time step {:.3e} s is {}; the bed may blow up. Use dt <= {safe:.3e} s, or dt = \"auto\" with dt_fraction <= {:.3}",
            self.dt_s,
            over.join(" and "),
            safe / self.rayleigh_mean_s
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn steps(dt_s: f64) -> CriticalTimeSteps {
        CriticalTimeSteps { dt_s, rayleigh_mean_s: 1e-4, rayleigh_min_s: 8e-5, hertz_s: 2e-4, impact_speed_m_s: 1.0 }
    }

    /// The warning starts where the time step passes either limit, and names the safe step.
    #[test]
    fn warns_above_either_limit_only() {
        assert_eq!(steps(0.399 * 8e-5).warning(), None, "below the Rayleigh limit");
        let w = steps(0.41 * 8e-5).warning().expect("above the Rayleigh limit");
        assert!(w.contains("Rayleigh") && !w.contains("Hertz") && w.contains("3.200e-5"), "{w}");
        let w = CriticalTimeSteps { hertz_s: 1e-4, ..steps(2.1e-5) }.warning().expect("above the Hertz limit");
        assert!(w.contains("Hertz") && !w.contains("Rayleigh time (") && w.contains("2.000e-5"), "{w}");
    }

    #[test]
    fn hertz_constant_matches_literature() {
        // Johnson quotes 2.868 (and 2.94 for (m*^2/(R* E'^2 v)) with the 5/4 factor folded).
        assert!((super::hertz_time_constant() - 2.868).abs() < 2e-3, "{}", super::hertz_time_constant());
    }
}
