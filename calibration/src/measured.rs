//! Measured powders, schema `measured-powders/1` (`data/README.md`): one
//! `[[material]]` per powder with its shear-cell rows per end consolidation stress. Optional
//! keys accepted: `aspect_ratio`, `yield_locus` (raw incipient yield points: rows of
//! `sigma_end_kpa`, `sigma_kpa`, `tau_kpa`, or `{ sigma_end_kpa, points = [{ sigma_kpa, tau_kpa }] }`).

use crate::error::{CalibError, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const MEASURED_SCHEMA: &str = "measured-powders/1";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShearCellRow {
    pub sigma_end_kpa: f64,
    pub phi_inc_deg: f64,
    pub cohesion_kpa: f64,
    #[serde(default)]
    pub phi_crit_deg: Option<f64>,
    /// Standard uncertainty of `phi_inc_deg` (default [`DEFAULT_PHI_UNCERTAINTY_DEG`]).
    #[serde(default)]
    pub phi_inc_uncertainty_deg: Option<f64>,
    /// Standard uncertainty of `cohesion_kpa` (default [`default_cohesion_uncertainty_kpa`]).
    #[serde(default)]
    pub cohesion_uncertainty_kpa: Option<f64>,
    /// Standard uncertainty of `phi_crit_deg` (default [`DEFAULT_PHI_UNCERTAINTY_DEG`]).
    #[serde(default)]
    pub phi_crit_uncertainty_deg: Option<f64>,
    /// Bulk density of the consolidated sample at `sigma_end_kpa` (the cell's sample mass over
    /// its volume after the pre-shear), which ring shear testers report beside the locus; held
    /// against the rig's solid fraction through the material's `apparent_density_g_cm3`.
    #[serde(default)]
    pub bulk_density_g_cm3: Option<f64>,
    /// Standard uncertainty of `bulk_density_g_cm3` (default [`DEFAULT_BULK_DENSITY_RELATIVE_UNCERTAINTY`]
    /// of the value).
    #[serde(default)]
    pub bulk_density_uncertainty_g_cm3: Option<f64>,
}

/// The default standard uncertainty of a measured internal friction angle: 1 degree. Schulze
/// (Powders and Bulk Solids, 2008, section 3.3) gives the ring shear tester's repeatability as
/// about 5% of the shear stresses of a yield locus; on a locus at a friction angle of 30 to 45
/// degrees a 5% change of the shear stress turns the angle by 1 to 1.4 degrees at the
/// pre-shear point, and repeated RST-XS tests of one powder scatter by about 1 degree.
pub const DEFAULT_PHI_UNCERTAINTY_DEG: f64 = 1.0;

/// The default standard uncertainty of a measured cohesion (kPa): Schulze's 5% repeatability of
/// the locus's shear stresses moves its intercept by 5% of the cohesion where the locus keeps
/// its slope, and by a share of the shear stresses themselves where it tilts; taken as 5% of the
/// cohesion plus 1% of sigma_end (0.004 kPa at 0.4 kPa, 0.04 kPa at 4 kPa).
pub fn default_cohesion_uncertainty_kpa(row: &ShearCellRow) -> f64 {
    0.05 * row.cohesion_kpa + 0.01 * row.sigma_end_kpa
}

/// The default standard uncertainty of a consolidated bulk density, relative to the value: 2%.
/// The sample's mass and the cell's volume are read to a fraction of a percent; what remains is
/// the spread from one fill of the cell to the next, which a tester sees in repeated tests and
/// states with the measurement (`bulk_density_uncertainty_g_cm3`) where it has its own figure.
pub const DEFAULT_BULK_DENSITY_RELATIVE_UNCERTAINTY: f64 = 0.02;

impl ShearCellRow {
    /// A row at `sigma_end_kpa` with the three locus values and no optional key.
    pub fn new(sigma_end_kpa: f64, phi_inc_deg: f64, cohesion_kpa: f64, phi_crit_deg: Option<f64>) -> Self {
        ShearCellRow {
            sigma_end_kpa,
            phi_inc_deg,
            cohesion_kpa,
            phi_crit_deg,
            phi_inc_uncertainty_deg: None,
            cohesion_uncertainty_kpa: None,
            phi_crit_uncertainty_deg: None,
            bulk_density_g_cm3: None,
            bulk_density_uncertainty_g_cm3: None,
        }
    }

    /// The measured bulk density's standard uncertainty (g/cm^3), the row's or the default.
    pub fn bulk_density_uncertainty(&self) -> Option<f64> {
        self.bulk_density_g_cm3.map(|rho| self.bulk_density_uncertainty_g_cm3.unwrap_or(DEFAULT_BULK_DENSITY_RELATIVE_UNCERTAINTY * rho))
    }

    /// The standard uncertainty of a measured quantity (the row's, else the documented
    /// default), in the quantity's own units; `cohesion_star` in units of c / E'.
    pub fn uncertainty(&self, quantity: &str, pair_modulus_pa: f64) -> Option<f64> {
        let c = self.cohesion_uncertainty_kpa.unwrap_or_else(|| default_cohesion_uncertainty_kpa(self));
        match quantity {
            "phi_inc_deg" => Some(self.phi_inc_uncertainty_deg.unwrap_or(DEFAULT_PHI_UNCERTAINTY_DEG)),
            "phi_crit_deg" => Some(self.phi_crit_uncertainty_deg.unwrap_or(DEFAULT_PHI_UNCERTAINTY_DEG)),
            "cohesion_kpa" => Some(c),
            "cohesion_pa" => Some(c * 1e3),
            "cohesion_star" => Some(c * 1e3 / pair_modulus_pa),
            _ => None,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocusPoint {
    pub sigma_kpa: f64,
    pub tau_kpa: f64,
}

/// Raw yield-locus points, flat rows or grouped by `sigma_end_kpa`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum YieldLocusRow {
    Grouped { sigma_end_kpa: f64, points: Vec<LocusPoint> },
    Flat { sigma_end_kpa: f64, sigma_kpa: f64, tau_kpa: f64 },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    pub name: String,
    #[serde(default)]
    pub mean_diameter_um: Option<f64>,
    #[serde(default)]
    pub apparent_density_g_cm3: Option<f64>,
    #[serde(default)]
    pub poured_bulk_density_g_cm3: Option<f64>,
    #[serde(default)]
    pub tapped_bulk_density_g_cm3: Option<f64>,
    #[serde(default)]
    pub flodex_index_mm: Option<f64>,
    #[serde(default)]
    pub aspect_ratio: Option<f64>,
    pub shear_cell: Vec<ShearCellRow>,
    #[serde(default)]
    pub yield_locus: Vec<YieldLocusRow>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeasuredFile {
    pub schema: String,
    #[serde(rename = "material")]
    pub materials: Vec<Material>,
}

impl MeasuredFile {
    pub fn parse(text: &str, origin: &Path) -> Result<Self> {
        let f: MeasuredFile = toml::from_str(text).map_err(|e| CalibError::file(origin, format!("not a valid `{MEASURED_SCHEMA}` file: {e}")))?;
        if f.schema != MEASURED_SCHEMA {
            return Err(CalibError::file(origin, format!("schema `{}` is not `{MEASURED_SCHEMA}`", f.schema)));
        }
        for m in &f.materials {
            for r in &m.shear_cell {
                for (k, u) in [
                    ("phi_inc_uncertainty_deg", r.phi_inc_uncertainty_deg),
                    ("cohesion_uncertainty_kpa", r.cohesion_uncertainty_kpa),
                    ("phi_crit_uncertainty_deg", r.phi_crit_uncertainty_deg),
                    ("bulk_density_uncertainty_g_cm3", r.bulk_density_uncertainty_g_cm3),
                ] {
                    if u.is_some_and(|u| !(u > 0.0)) {
                        return Err(CalibError::file(
                            origin,
                            format!("material `{}`: {k} at {} kPa must be positive (a standard uncertainty)", m.name, r.sigma_end_kpa),
                        ));
                    }
                }
                if let Some(rho) = r.bulk_density_g_cm3 {
                    let at = shear_cell_line(text, &m.name, r.sigma_end_kpa).map(|l| format!(" (line {l})")).unwrap_or_default();
                    let Some(apparent) = m.apparent_density_g_cm3 else {
                        return Err(CalibError::file(
                            origin,
                            format!(
                                "material `{}`: bulk_density_g_cm3 at {} kPa{at} needs the material's `apparent_density_g_cm3` (the particles' own density), since the rig's solid fraction is compared with bulk over apparent density; add it to the [[material]] table",
                                m.name, r.sigma_end_kpa
                            ),
                        ));
                    };
                    if !(rho > 0.0 && rho < apparent) {
                        return Err(CalibError::file(
                            origin,
                            format!(
                                "material `{}`: bulk_density_g_cm3 = {rho} at {} kPa{at} must lie between 0 and the apparent density {apparent} g/cm^3 (a solid fraction below 1); check its units (g/cm^3, not kg/m^3)",
                                m.name, r.sigma_end_kpa
                            ),
                        ));
                    }
                }
                if !(r.sigma_end_kpa > 0.0) || !(r.phi_inc_deg > 0.0 && r.phi_inc_deg < 90.0) || r.cohesion_kpa < 0.0 {
                    return Err(CalibError::file(
                        origin,
                        format!(
                            "material `{}`: shear-cell row at {} kPa is out of range (sigma_end > 0, 0 < phi < 90 deg, cohesion >= 0)",
                            m.name, r.sigma_end_kpa
                        ),
                    ));
                }
            }
        }
        Ok(f)
    }
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| CalibError::io(format!("reading measured powders {}", path.display()), e))?;
        Self::parse(&text, path)
    }
    /// The material named `name` (case-insensitive).
    pub fn material(&self, name: &str) -> Result<&Material> {
        self.materials
            .iter()
            .find(|m| m.name.eq_ignore_ascii_case(name))
            .ok_or_else(|| CalibError::unknown("material", name, self.materials.iter().map(|m| m.name.clone())))
    }
}

/// The 1-based line of the shear-cell row at `sigma_end_kpa` of material `name` in a TOML text:
/// the first line after the material's `name` that sets that `sigma_end_kpa`.
fn shear_cell_line(text: &str, name: &str, sigma_end_kpa: f64) -> Option<usize> {
    let mut in_material = false;
    for (n, line) in text.lines().enumerate() {
        let l = line.trim();
        if let Some(v) = l.strip_prefix("name").map(|r| r.trim_start()).and_then(|r| r.strip_prefix('=')) {
            in_material = v.trim().trim_matches('"') == name || v.split('#').next().unwrap_or("").trim().trim_matches('"') == name;
        }
        if in_material {
            if let Some(i) = l.find("sigma_end_kpa") {
                let v = l[i + "sigma_end_kpa".len()..].trim_start().trim_start_matches('=').trim_start();
                let num: String = v.chars().take_while(|c| c.is_ascii_digit() || *c == '.' || *c == 'e' || *c == '-' || *c == '+').collect();
                if num.parse::<f64>().is_ok_and(|x| x == sigma_end_kpa) {
                    return Some(n + 1);
                }
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_thesis_powders_the_repository_ships() {
        let p = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../data/thesis-powders.toml"));
        let f = MeasuredFile::load(p).unwrap();
        assert_eq!(f.materials.len(), 3);
        let l = f.material("lactose").unwrap();
        assert_eq!(l.shear_cell.len(), 3);
        assert_eq!(l.shear_cell[1].cohesion_kpa, 0.461);
        assert_eq!(f.material("ABT-089").unwrap().shear_cell[2].phi_crit_deg, Some(45.0));
    }

    #[test]
    fn reads_the_thesis_powders_and_optional_keys() {
        let text = "schema = \"measured-powders/1\"\n[[material]]\nname = \"lactose\"\nmean_diameter_um = 19.1\nshear_cell = [ { sigma_end_kpa = 2.0, phi_inc_deg = 34.7, cohesion_kpa = 0.461, phi_crit_deg = 40.8 } ]\n\n[[material]]\nname = \"x\"\naspect_ratio = 2\nshear_cell = [ { sigma_end_kpa = 2.0, phi_inc_deg = 30, cohesion_kpa = 0.1 } ]\nyield_locus = [ { sigma_end_kpa = 2.0, sigma_kpa = 1.0, tau_kpa = 0.8 }, { sigma_end_kpa = 4.0, points = [ { sigma_kpa = 1.0, tau_kpa = 0.9 } ] } ]\n";
        let f = MeasuredFile::parse(text, Path::new("t.toml")).unwrap();
        assert_eq!(f.material("LACTOSE").unwrap().shear_cell[0].phi_crit_deg, Some(40.8));
        assert_eq!(f.material("x").unwrap().yield_locus.len(), 2);
        let e = f.material("sugar").unwrap_err().to_string();
        assert!(e.contains("lactose"), "{e}");
        let e = MeasuredFile::parse(&text.replace("mean_diameter_um", "mean_diamter_um"), Path::new("t.toml")).unwrap_err().to_string();
        assert!(e.contains("mean_diamter_um"), "{e}");
        let e = MeasuredFile::parse(&text.replace("measured-powders/1", "other/2"), Path::new("t.toml")).unwrap_err().to_string();
        assert!(e.contains("schema"), "{e}");
    }

    #[test]
    fn a_consolidated_bulk_density_needs_the_apparent_density_and_a_solid_fraction_below_one() {
        let text = "schema = \"measured-powders/1\"\n[[material]]\nname = \"x\"\napparent_density_g_cm3 = 1.5\nshear_cell = [\n  { sigma_end_kpa = 0.4, phi_inc_deg = 30, cohesion_kpa = 0.1 },\n  { sigma_end_kpa = 2.0, phi_inc_deg = 30, cohesion_kpa = 0.2, bulk_density_g_cm3 = 0.6 },\n]\n";
        let f = MeasuredFile::parse(text, Path::new("t.toml")).unwrap();
        let row = &f.material("x").unwrap().shear_cell[1];
        assert_eq!(row.bulk_density_g_cm3, Some(0.6));
        assert!((row.bulk_density_uncertainty().unwrap() - 0.012).abs() < 1e-12, "2% of 0.6 by default");
        assert_eq!(f.material("x").unwrap().shear_cell[0].bulk_density_uncertainty(), None);
        let e = MeasuredFile::parse(&text.replace("apparent_density_g_cm3 = 1.5\n", ""), Path::new("t.toml")).unwrap_err().to_string();
        assert!(e.contains("apparent_density_g_cm3") && e.contains("line 6"), "{e}");
        let e = MeasuredFile::parse(&text.replace("0.6 }", "600 }"), Path::new("t.toml")).unwrap_err().to_string();
        assert!(e.contains("kg/m^3") && e.contains("line 7"), "{e}");
        let e = MeasuredFile::parse(&text.replace("0.6 }", "0.6, bulk_density_uncertainty_g_cm3 = 0 }"), Path::new("t.toml")).unwrap_err().to_string();
        assert!(e.contains("bulk_density_uncertainty_g_cm3"), "{e}");
    }
}
