//! The independent validation of thesis section 6.5: Hanson's Flodex index search run with a
//! calibrated parameter set, against the measured `flodex_index_mm`.
//!
//! The Flodex config is the library's template (`library/flodex.toml`: geometry, protocol, the
//! disks) with the calibrated ring shear config's `[particles]` (the keys the Flodex rig
//! takes: size, modulus, friction, rotation, shape) and `[contact]` (the law and its parameters)
//! put in, and three rules of section 6.5:
//! - the particle density is the poured bulk density over a random packing's solid fraction,
//!   0.6 (ABT-089: 0.330 g/cm^3 gives 550 kg/m^3), scaled to the disk scale ([`particle_density`]);
//! - a surface energy calibrated per sigma_end is evaluated at the Flodex bed's bottom stress
//!   (`[stress]` with `apply = true`: the rig measures it on a probe fill and sets the law's
//!   surface energy to gamma* E' d there; below the lowest calibrated sigma_end, 0.4 kPa, it takes
//!   the lowest one's value, since the end segment of the thesis's gamma*(sigma_end) extrapolated
//!   in ln sigma turns negative for lactose);
//! - the particle factory is the thesis's factory 1, 2 or 3 (Fig. 6.17).

use demcal::calibration as cal;
use demcal::core::registry::Registry;
use serde::Serialize;
use std::path::Path;

/// The repository's Flodex template, relative to the library root.
pub const TEMPLATE: &str = "flodex.toml";

/// A random packing's solid fraction, for the particle density from the poured bulk density.
pub const POURED_SOLID_FRACTION: f64 = 0.6;

/// What the Flodex run takes from the calibration besides the ring shear config.
pub struct FlodexInputs {
    /// Poured bulk density of the powder, kg/m^3 (None: the ring shear config's density stays).
    pub poured_bulk_density_kg_m3: Option<f64>,
    /// gamma* = gamma / (E' d) calibrated at each sigma_end (Pa, ascending), applied at the
    /// bottom stress; None where the contact law's own surface energy stands (a global fit).
    pub gamma_star_over_sigma_end: Option<(Vec<f64>, Vec<f64>)>,
    /// The thesis's particle factory, 1 to 3.
    pub factory: u8,
    pub seed: u64,
}

/// The length of one "mm" of Hanson's disk scale in the Flodex config's geometry (the device
/// profile: 1 mm; the reduced one: d / 4).
pub fn disk_unit_m(geometry: &toml::Table, d: f64) -> f64 {
    if let Some(u) = geometry.get("disk_unit_m").and_then(|v| v.as_float()) {
        return u;
    }
    if geometry.get("profile").and_then(|v| v.as_str()) == Some("device") {
        1e-3
    } else {
        0.25 * d
    }
}

/// The Flodex particle density, section 6.5's rule carried to the disk scale. The thesis's
/// density is the poured bulk density over a random packing's 0.6 at the calibration's d
/// (`d_cal`, 2 mm), and it held the Bond number rho g d / (gamma* E') when it ran 1 mm particles
/// in the device, whose disks are then Hanson's mm in d. A cohesive arch spans
/// D_c / d ~ 1 / Bo, so a geometry whose "mm" is `unit` (the reduced profile's d / 4) asks for the
/// Bond number d / unit times the thesis's to give the same index: rho = rho_poured / 0.6 x
/// d_cal / unit (the device with 1 mm particles: 2 rho_poured / 0.6, the thesis's doubling).
/// What it does not carry is the index's constant: cohesionless spheres clog below about 5 d
/// whatever the disk scale, which is 20 mm at d / 4 per mm and 5 mm at the thesis's d per mm
/// (`examples/flodex_bond_scan.rs`), so a coarser disk scale raises every cohesive index.
pub fn particle_density(rho_poured: f64, d_cal: f64, unit: f64) -> f64 {
    rho_poured / POURED_SOLID_FRACTION * d_cal / unit
}

/// One index search's outcome.
#[derive(Clone, Debug, Serialize)]
pub struct FlodexOutcome {
    /// The flowability index on Hanson's scale (None: above the largest disk or undecided).
    pub index_mm: Option<f64>,
    pub label: String,
    pub runs: usize,
    pub bottom_pressure_pa: f64,
    pub gamma_star_applied: Option<f64>,
    pub surface_energy_j_m2: f64,
    pub particle_density_kg_m3: f64,
    /// The settled bed's bulk density (the poured bulk density of the simulation), kg/m^3.
    pub bulk_density_kg_m3: f64,
    pub cpu_s: f64,
}

/// Loads the Flodex template of a library root.
pub fn template(library: &Path) -> Result<toml::Table, String> {
    let p = library.join(TEMPLATE);
    let text =
        std::fs::read_to_string(&p).map_err(|e| format!("reading the Flodex template {}: {e} (the repository's is library/flodex.toml)", p.display()))?;
    text.parse().map_err(|e| format!("{}: {e}", p.display()))
}

/// The Flodex config from the template, a calibrated ring shear config and the inputs.
pub fn config(template: &toml::Table, ring: &toml::Table, inputs: &FlodexInputs) -> Result<toml::Table, String> {
    let mut cfg = template.clone();
    cfg.insert("type".into(), "flodex".into());
    cfg.insert("seed".into(), toml::Value::Integer(inputs.seed as i64));
    let params = &demcal::rigs::flodex::config::PARAMS;
    let flodex_keys: Vec<&str> = params.iter().filter_map(|p| p.name.strip_prefix("particles.")).collect();
    let mut particles = cfg.get("particles").and_then(|v| v.as_table()).cloned().unwrap_or_default();
    if let Some(rp) = ring.get("particles").and_then(|v| v.as_table()) {
        for (k, v) in rp {
            if flodex_keys.contains(&k.as_str()) {
                particles.insert(k.clone(), v.clone());
            }
        }
    }
    let d_cal = ring.get("particles").and_then(|p| p.get("mean_diameter_m")).and_then(|v| v.as_float());
    let d = particles.get("mean_diameter_m").and_then(|v| v.as_float()).unwrap_or(2e-3);
    let geometry_in = cfg.get("geometry").and_then(|v| v.as_table()).cloned().unwrap_or_default();
    let unit = disk_unit_m(&geometry_in, d);
    if let Some(rho) = inputs.poured_bulk_density_kg_m3 {
        particles.insert("density_kg_m3".into(), toml::Value::Float(particle_density(rho, d_cal.unwrap_or(d), unit)));
    }
    cfg.insert("particles".into(), toml::Value::Table(particles));
    match ring.get("contact") {
        Some(c) => cfg.insert("contact".into(), c.clone()),
        None => cfg.remove("contact"),
    };
    let mut geometry = cfg.get("geometry").and_then(|v| v.as_table()).cloned().unwrap_or_default();
    let (fraction, raise_hanson_mm) = match inputs.factory {
        1 => (1.0, 0.0),
        2 => (0.5, 0.0),
        3 => (0.5, 20.0),
        f => return Err(format!("factory {f} is not one of the thesis's 1, 2, 3 (Fig. 6.17)")),
    };
    geometry.insert("factory_diameter_fraction".into(), toml::Value::Float(fraction));
    // Factory 3 is raised 2 cm, the funnel's height in the experiment: 20 "mm" of the disk scale.
    geometry.insert("factory_raise_m".into(), toml::Value::Float(raise_hanson_mm * unit));
    cfg.insert("geometry".into(), toml::Value::Table(geometry));
    match &inputs.gamma_star_over_sigma_end {
        Some((sigma, values)) => {
            let mut st = toml::Table::new();
            st.insert("name".into(), "gamma_star".into());
            st.insert("sigma_end_pa".into(), toml::Value::Array(sigma.iter().map(|v| toml::Value::Float(*v)).collect()));
            st.insert("values".into(), toml::Value::Array(values.iter().map(|v| toml::Value::Float(*v)).collect()));
            st.insert("policy".into(), "clamp".into());
            st.insert("apply".into(), true.into());
            cfg.insert("stress".into(), toml::Value::Table(st));
        }
        None => {
            cfg.remove("stress");
        }
    }
    Ok(cfg)
}

/// Runs the index search in `dir` (its side views, `results.json` and `config.toml`); a folder
/// that holds the result of the same config is not run again.
pub fn run(registry: &Registry, cfg: &toml::Table, dir: &Path) -> Result<FlodexOutcome, String> {
    let kept = cal::library::run_kept(registry, cfg, dir).map_err(|e| format!("the Flodex run in {}: {e}", dir.display()))?;
    let (out, cpu_s) = (kept.output, kept.cpu_s.unwrap_or(f64::NAN));
    let r = |n: &str| out.response(n).unwrap_or(f64::NAN);
    let index = r("flowability_index_mm");
    let label = out.details.get("index").and_then(|v| v.as_str()).unwrap_or("undecided").to_string();
    let particle_density = cfg.get("particles").and_then(|p| p.get("density_kg_m3")).and_then(|v| v.as_float()).unwrap_or(f64::NAN);
    Ok(FlodexOutcome {
        index_mm: index.is_finite().then_some(index),
        label,
        runs: r("index_runs") as usize,
        bottom_pressure_pa: r("bottom_pressure_pa"),
        gamma_star_applied: out.response("gamma_star_applied"),
        surface_energy_j_m2: out.details.get("surface_energy_j_m2").and_then(|v| v.as_f64()).unwrap_or(f64::NAN),
        particle_density_kg_m3: particle_density,
        bulk_density_kg_m3: r("bulk_density_kg_m3"),
        cpu_s,
    })
}

/// Within one disk of Hanson's scale (the thesis's criterion, Table 6.6): the measured disk and
/// the simulated one are at most one step apart in the template's disks.
pub fn within_one_disk(disks_mm: &[f64], measured: f64, simulated: Option<f64>) -> bool {
    let Some(s) = simulated else { return false };
    let pos = |x: f64| disks_mm.iter().position(|d| (d - x).abs() < 1e-9);
    match (pos(measured), pos(s)) {
        (Some(a), Some(b)) => a.abs_diff(b) <= 1,
        _ => (measured - s).abs() <= 2.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_disk_on_hansons_scale() {
        let d = [20.0, 22.0, 24.0, 26.0, 28.0, 30.0, 32.0, 34.0];
        assert!(within_one_disk(&d, 28.0, Some(30.0)));
        assert!(within_one_disk(&d, 28.0, Some(28.0)));
        assert!(!within_one_disk(&d, 28.0, Some(32.0)));
        assert!(!within_one_disk(&d, 28.0, None));
    }

    #[test]
    fn the_config_takes_the_calibrated_particles_and_law_and_section_6_5s_rules() {
        let template: toml::Table =
            "type = \"flodex\"\nmode = \"index\"\n[particles]\nmean_diameter_m = 0.002\n[geometry]\nprofile = \"reduced\"".parse().unwrap();
        let ring: toml::Table = "type = \"ring_shear\"\n[particles]\nsliding_friction = 0.27\ndistribution = \"normal\"\nshape = \"capsule\"\naspect_ratio = 2.0\n[contact]\ntype = \"hertz_mindlin_jkr\"\nsurface_energy_j_m2 = 0.26\n[protocol]\nsigma_end_pa = 400.0".parse().unwrap();
        let inputs = FlodexInputs {
            poured_bulk_density_kg_m3: Some(330.0),
            gamma_star_over_sigma_end: Some((vec![400.0, 2000.0], vec![1e-5, 2e-5])),
            factory: 3,
            seed: 7,
        };
        let c = config(&template, &ring, &inputs).unwrap();
        let p = c["particles"].as_table().unwrap();
        assert_eq!(p["sliding_friction"].as_float(), Some(0.27));
        assert_eq!(p["shape"].as_str(), Some("capsule"));
        assert!(p.get("distribution").is_none(), "a ring shear key the Flodex rig lacks is not copied");
        // 330 / 0.6 = 550 kg/m^3 at d = 2 mm, times d / unit = 4 on the reduced profile.
        assert!((p["density_kg_m3"].as_float().unwrap() - 2200.0).abs() < 1e-9);
        // The device with 1 mm particles: the thesis's doubling of 550.
        let dev: toml::Table = "profile = \"device\"".parse().unwrap();
        assert!((particle_density(330.0, 2e-3, disk_unit_m(&dev, 1e-3)) - 1100.0).abs() < 1e-9);
        assert_eq!(c["contact"]["surface_energy_j_m2"].as_float(), Some(0.26));
        assert_eq!(c["stress"]["apply"].as_bool(), Some(true));
        assert_eq!(c["geometry"]["factory_diameter_fraction"].as_float(), Some(0.5));
        assert!((c["geometry"]["factory_raise_m"].as_float().unwrap() - 0.01).abs() < 1e-12);
        assert!(c.get("protocol").is_none());
        // The rig accepts it.
        demcal::rigs::flodex::config::FlodexConfig::from_table(&c).unwrap();
        assert!(config(&template, &ring, &FlodexInputs { factory: 4, ..inputs }).unwrap_err().contains("factory 4"));
    }
}
