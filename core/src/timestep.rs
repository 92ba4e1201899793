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

#[cfg(test)]
mod tests {
    #[test]
    fn hertz_constant_matches_literature() {
        // Johnson quotes 2.868 (and 2.94 for (m*^2/(R* E'^2 v)) with the 5/4 factor folded).
        assert!((super::hertz_time_constant() - 2.868).abs() < 2e-3, "{}", super::hertz_time_constant());
    }
}
