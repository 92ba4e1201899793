//! `demcal locus evaluate FILE.csv [--json] [--with-preshear]`: the Schulze evaluation of measured
//! ring shear tester data (see `demcal_rigs::ring_shear::evaluation`).
//!
//! # CSV format
//!
//! Long format, one stress point per row, several pre-shear levels per file:
//!
//! ```text
//! # comment lines start with '#'; blank lines are skipped
//! level,kind,sigma_kpa,tau_kpa,bulk_density_kg_m3
//! 2kPa,preshear,2.000,1.716,598
//! 2kPa,shear,0.800,1.011,
//! 2kPa,preshear,2.000,1.732,602
//! 2kPa,shear,1.200,1.301,
//! ```
//!
//! - The header (the first line that is neither blank nor a comment) names the columns, in any
//!   order, case-insensitively; fields are separated by commas (no quoting) and trimmed.
//! - `level` (required): a label of the pre-shear level (any text without commas); the rows of a
//!   level need not be adjacent; levels are reported in the order they first appear.
//! - `kind` (required): `preshear` (also `pre-shear`, `pre_shear`) for a steady-state pre-shear
//!   point, `shear` for an incipient failure (shear) point.
//! - `sigma_kpa` or `sigma_pa`, and `tau_kpa` or `tau_pa` (required, one of each pair): the normal
//!   and the shear stress, positive.
//! - `bulk_density_kg_m3` or `bulk_density_g_cm3` (optional): the bulk density; an empty field
//!   means not measured.
//!
//! Each level needs at least one `preshear` row and at least two `shear` rows (Schulze: 3 to 5,
//! between 0.2 and 0.8 sigma_pre). Several `preshear` rows of a level (the tester pre-shears again
//! before each shear point) are averaged into the level's pre-shear point, and the bulk densities
//! given in a level's rows are averaged into its bulk density.

use demcal_rigs::ring_shear::evaluation::{evaluate_locus, LocusEvaluation, LocusFit, StressPoint};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    PreShear,
    Shear,
}

/// The rows of one pre-shear level.
#[derive(Clone, Debug)]
struct Level {
    name: String,
    first_line: usize,
    last_line: usize,
    pre_shear: Vec<StressPoint>,
    shear: Vec<StressPoint>,
    densities_kg_m3: Vec<f64>,
}

impl Level {
    fn lines(&self) -> String {
        if self.first_line == self.last_line {
            format!("line {}", self.first_line)
        } else {
            format!("lines {}-{}", self.first_line, self.last_line)
        }
    }
    fn pre_shear_point(&self) -> StressPoint {
        let n = self.pre_shear.len() as f64;
        StressPoint { sigma_pa: self.pre_shear.iter().map(|p| p.sigma_pa).sum::<f64>() / n, tau_pa: self.pre_shear.iter().map(|p| p.tau_pa).sum::<f64>() / n }
    }
    fn bulk_density(&self) -> Option<f64> {
        if self.densities_kg_m3.is_empty() {
            None
        } else {
            Some(self.densities_kg_m3.iter().sum::<f64>() / self.densities_kg_m3.len() as f64)
        }
    }
}

/// Column indices of the header.
struct Columns {
    count: usize,
    level: usize,
    kind: usize,
    sigma: (usize, f64),
    tau: (usize, f64),
    density: Option<(usize, f64)>,
}

const KNOWN: &str = "level, kind, sigma_kpa or sigma_pa, tau_kpa or tau_pa, and optionally \
                     bulk_density_kg_m3 or bulk_density_g_cm3";

fn parse_header(file: &str, line_no: usize, line: &str) -> Result<Columns, String> {
    if !line.contains(',') && line.contains(';') {
        return Err(format!(
            "{file}:{line_no}: the header is separated by ';': separate the fields by commas (and \
             write decimal points, not decimal commas)"
        ));
    }
    let names: Vec<String> = line.split(',').map(|f| f.trim().to_ascii_lowercase()).collect();
    let mut level = None;
    let mut kind = None;
    let mut sigma: Option<(usize, f64, &str)> = None;
    let mut tau: Option<(usize, f64, &str)> = None;
    let mut density: Option<(usize, f64, &str)> = None;
    for (i, name) in names.iter().enumerate() {
        let dup = |what: &str| format!("{file}:{line_no}: the header names {what} twice (column {}): keep one", i + 1);
        let set = |slot: &mut Option<(usize, f64, &str)>, scale: f64, label: &'static str, what: &str| -> Result<(), String> {
            if let Some((_, _, other)) = slot {
                return Err(if *other == label {
                    dup(&format!("`{label}`"))
                } else {
                    format!(
                        "{file}:{line_no}: the header names both `{other}` and `{label}`: give {what} \
                         in one unit only"
                    )
                });
            }
            *slot = Some((i, scale, label));
            Ok(())
        };
        match name.as_str() {
            "level" => {
                if level.replace(i).is_some() {
                    return Err(dup("`level`"));
                }
            }
            "kind" => {
                if kind.replace(i).is_some() {
                    return Err(dup("`kind`"));
                }
            }
            "sigma_pa" => set(&mut sigma, 1.0, "sigma_pa", "the normal stress")?,
            "sigma_kpa" => set(&mut sigma, 1000.0, "sigma_kpa", "the normal stress")?,
            "tau_pa" => set(&mut tau, 1.0, "tau_pa", "the shear stress")?,
            "tau_kpa" => set(&mut tau, 1000.0, "tau_kpa", "the shear stress")?,
            "bulk_density_kg_m3" => set(&mut density, 1.0, "bulk_density_kg_m3", "the bulk density")?,
            "bulk_density_g_cm3" => set(&mut density, 1000.0, "bulk_density_g_cm3", "the bulk density")?,
            other => return Err(format!("{file}:{line_no}: unknown column `{other}` (column {}): the columns are {KNOWN}", i + 1)),
        }
    }
    let missing = |what: &str| format!("{file}:{line_no}: the header has no {what} column: the columns are {KNOWN}");
    Ok(Columns {
        count: names.len(),
        level: level.ok_or_else(|| missing("`level`"))?,
        kind: kind.ok_or_else(|| missing("`kind`"))?,
        sigma: sigma.map(|(i, s, _)| (i, s)).ok_or_else(|| missing("`sigma_kpa` (or `sigma_pa`)"))?,
        tau: tau.map(|(i, s, _)| (i, s)).ok_or_else(|| missing("`tau_kpa` (or `tau_pa`)"))?,
        density: density.map(|(i, s, _)| (i, s)),
    })
}

fn parse(file: &str, text: &str) -> Result<(Vec<Level>, Vec<String>), String> {
    let mut columns: Option<Columns> = None;
    let mut header_names: Vec<String> = Vec::new();
    let mut levels: Vec<Level> = Vec::new();
    for (k, raw) in text.lines().enumerate() {
        let line_no = k + 1;
        let line = raw.trim_start_matches('\u{feff}').trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let Some(cols) = &columns else {
            columns = Some(parse_header(file, line_no, line)?);
            header_names = line.split(',').map(|f| f.trim().to_ascii_lowercase()).collect();
            continue;
        };
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() > cols.count {
            return Err(format!(
                "{file}:{line_no}: {} fields but the header has {} columns: remove the extra \
                 fields (commas inside a field are not supported)",
                fields.len(),
                cols.count
            ));
        }
        let field = |i: usize| fields.get(i).copied().unwrap_or("");
        let name_of = |i: usize| header_names[i].as_str();
        let number = |(i, scale): (usize, f64), required: bool| -> Result<Option<f64>, String> {
            let f = field(i);
            if f.is_empty() {
                return if required { Err(format!("{file}:{line_no}: column `{}` is empty: give a positive number", name_of(i))) } else { Ok(None) };
            }
            let v: f64 = f.parse().map_err(|_| {
                format!(
                    "{file}:{line_no}: column `{}`: `{f}` is not a number: write a decimal number \
                     with a decimal point, e.g. 1.25",
                    name_of(i)
                )
            })?;
            if !v.is_finite() || v <= 0.0 {
                return Err(format!("{file}:{line_no}: column `{}` is {f}: it must be a positive finite number", name_of(i)));
            }
            Ok(Some(v * scale))
        };
        let level = field(cols.level);
        if level.is_empty() {
            return Err(format!("{file}:{line_no}: column `level` is empty: name the pre-shear level of the row (e.g. 2kPa)"));
        }
        let kind = match field(cols.kind).to_ascii_lowercase().as_str() {
            "preshear" | "pre-shear" | "pre_shear" => Kind::PreShear,
            "shear" => Kind::Shear,
            other => {
                return Err(format!(
                    "{file}:{line_no}: column `kind` is `{other}`: write `preshear` (the steady-state \
                     point) or `shear` (a failure point)"
                ))
            }
        };
        let sigma = number(cols.sigma, true)?.unwrap();
        let tau = number(cols.tau, true)?.unwrap();
        let density = match cols.density {
            Some(c) => number(c, false)?,
            None => None,
        };
        let idx = match levels.iter().position(|l| l.name == level) {
            Some(i) => i,
            None => {
                levels.push(Level {
                    name: level.to_string(),
                    first_line: line_no,
                    last_line: line_no,
                    pre_shear: Vec::new(),
                    shear: Vec::new(),
                    densities_kg_m3: Vec::new(),
                });
                levels.len() - 1
            }
        };
        let l = &mut levels[idx];
        l.last_line = line_no;
        let p = StressPoint::new(sigma, tau);
        match kind {
            Kind::PreShear => l.pre_shear.push(p),
            Kind::Shear => l.shear.push(p),
        }
        if let Some(rho) = density {
            l.densities_kg_m3.push(rho);
        }
    }
    if columns.is_none() {
        return Err(format!(
            "{file}: no header line: the first line that is not a comment must name the columns \
             ({KNOWN})"
        ));
    }
    if levels.is_empty() {
        return Err(format!("{file}: no data rows after the header: add the measured points"));
    }
    for l in &levels {
        if l.pre_shear.is_empty() {
            return Err(format!(
                "{file}: level `{}` ({}) has no `preshear` row: add the steady-state point of its \
                 pre-shear (kind = preshear)",
                l.name,
                l.lines()
            ));
        }
        if l.shear.len() < 2 {
            return Err(format!(
                "{file}: level `{}` ({}) has {} `shear` row(s): a yield locus needs at least 2 \
                 (Schulze: 3 to 5 between 0.2 and 0.8 sigma_pre); add shear points",
                l.name,
                l.lines(),
                l.shear.len()
            ));
        }
    }
    Ok((levels, header_names))
}

#[derive(Serialize)]
struct LevelReport<'a> {
    level: &'a str,
    #[serde(flatten)]
    eval: &'a LocusEvaluation,
    n_preshear_rows: usize,
    shear_points: &'a [StressPoint],
    first_line: usize,
    last_line: usize,
}

fn kpa(v: f64, digits: usize) -> String {
    format!("{:.*}", digits, v / 1000.0)
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map(|x| format!("{x:.digits$}")).unwrap_or_else(|| "-".into())
}

/// Evaluates every pre-shear level of the tester file at `path` and returns the text to print: an
/// aligned table, or with `json` a JSON list of levels with unit-carrying keys. With
/// `fit_with_preshear` the locus is fitted through the pre-shear point too (the thesis's
/// convention) instead of the shear points only (Schulze's). Errors name the file, the line (or
/// the level and its lines) and the fix.
pub fn evaluate(path: &Path, json: bool, fit_with_preshear: bool) -> Result<String, String> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read {file}: {e} (give the path of a CSV file)"))?;
    let (levels, _) = parse(&file, &text)?;
    let fit = if fit_with_preshear { LocusFit::WithPreShear } else { LocusFit::ShearPointsOnly };
    let mut evals = Vec::with_capacity(levels.len());
    for l in &levels {
        let e = evaluate_locus(l.pre_shear_point(), &l.shear, fit, l.bulk_density()).map_err(|e| format!("{file}: level `{}` ({}): {e}", l.name, l.lines()))?;
        evals.push(e);
    }
    if json {
        let reports: Vec<LevelReport> = levels
            .iter()
            .zip(&evals)
            .map(|(l, e)| LevelReport {
                level: &l.name,
                eval: e,
                n_preshear_rows: l.pre_shear.len(),
                shear_points: &l.shear,
                first_line: l.first_line,
                last_line: l.last_line,
            })
            .collect();
        let mut s = serde_json::to_string_pretty(&reports).map_err(|e| e.to_string())?;
        s.push('\n');
        return Ok(s);
    }
    Ok(table(&file, fit, &levels, &evals))
}

fn table(file: &str, fit: LocusFit, levels: &[Level], evals: &[LocusEvaluation]) -> String {
    let head: [(&str, &str); 15] = [
        ("level", ""),
        ("sigma_pre", "kPa"),
        ("tau_pre", "kPa"),
        ("points", ""),
        ("phi_lin", "deg"),
        ("cohesion", "kPa"),
        ("f_c", "kPa"),
        ("sigma_1", "kPa"),
        ("ff_c", ""),
        ("flow class", ""),
        ("phi_e", "deg"),
        ("phi_sf", "deg"),
        ("rho_b", "kg/m^3"),
        ("ff_rho", ""),
        ("R^2", ""),
    ];
    let left = [0usize, 9];
    let rows: Vec<Vec<String>> = levels
        .iter()
        .zip(evals)
        .map(|(l, e)| {
            vec![
                l.name.clone(),
                kpa(e.sigma_pre_pa, 3),
                kpa(e.tau_pre_pa, 3),
                e.n_fit_points.to_string(),
                format!("{:.2}", e.phi_lin_deg),
                kpa(e.cohesion_pa, 3),
                kpa(e.f_c_pa, 3),
                kpa(e.sigma_1_pa, 3),
                if e.ff_c.is_finite() { format!("{:.2}", e.ff_c) } else { "inf".into() },
                e.flow_class.to_string(),
                format!("{:.2}", e.phi_e_deg),
                format!("{:.2}", e.phi_sf_deg),
                opt(e.bulk_density_kg_m3, 0),
                opt(e.ff_rho, 2),
                format!("{:.4}", e.r_squared),
            ]
        })
        .collect();
    let widths: Vec<usize> =
        (0..head.len()).map(|c| rows.iter().map(|r| r[c].chars().count()).chain([head[c].0.len(), head[c].1.len()]).max().unwrap()).collect();
    let line = |cells: Vec<&str>| {
        let mut s = String::new();
        for (c, cell) in cells.iter().enumerate() {
            if c > 0 {
                s.push_str("  ");
            }
            if left.contains(&c) {
                let _ = write!(s, "{cell:<w$}", w = widths[c]);
            } else {
                let _ = write!(s, "{cell:>w$}", w = widths[c]);
            }
        }
        s.trim_end().to_string()
    };
    let mut s = String::new();
    let _ = writeln!(s, "ring shear evaluation of {file}");
    let _ = writeln!(
        s,
        "yield locus: least-squares line through {} ({})",
        match fit {
            LocusFit::ShearPointsOnly => "the shear points only",
            LocusFit::WithPreShear => "the shear points and the pre-shear point",
        },
        match fit {
            LocusFit::ShearPointsOnly => "Schulze; ASTM D6773",
            LocusFit::WithPreShear => "the thesis's convention",
        }
    );
    s.push('\n');
    let _ = writeln!(s, "{}", line(head.iter().map(|h| h.0).collect()));
    let _ = writeln!(s, "{}", line(head.iter().map(|h| h.1).collect()));
    for r in &rows {
        let _ = writeln!(s, "{}", line(r.iter().map(String::as_str).collect()));
    }
    s.push('\n');
    for (l, e) in levels.iter().zip(evals) {
        if l.pre_shear.len() > 1 {
            let _ = writeln!(s, "level {}: {} pre-shear rows averaged", l.name, l.pre_shear.len());
        }
        if e.discriminant_clamped {
            let _ = writeln!(s, "level {}: the pre-shear point lies on the locus up to rounding (discriminant clamped to 0)", l.name);
        }
    }
    let _ = writeln!(
        s,
        "f_c: unconfined yield strength; sigma_1: major consolidation stress (Mohr circle through the \
         pre-shear point tangent to the locus); ff_c = sigma_1 / f_c, Jenike: < 1 not flowing, 1-2 very \
         cohesive, 2-4 cohesive, 4-10 easy-flowing, > 10 free-flowing; phi_e: effective angle of internal \
         friction; phi_sf = atan(tau_pre / sigma_pre); ff_rho = ff_c rho_b / (1000 kg/m^3)."
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_levels_units_and_averages() {
        let text = "# c\n\nLevel,Kind,sigma_pa,tau_pa,bulk_density_g_cm3\nA,preshear,2000,1700,0.6\nA,shear,800,1000,\nB,shear,1,1,\nA,pre-shear,2000,1710,0.62\nA,shear,1200,1300,\nB,preshear,3,3,\nB,shear,2,2,\n";
        let (levels, _) = parse("f.csv", text).unwrap();
        assert_eq!(levels.len(), 2);
        let a = &levels[0];
        assert_eq!((a.name.as_str(), a.first_line, a.last_line), ("A", 4, 8));
        assert_eq!(a.pre_shear_point(), StressPoint::new(2000.0, 1705.0));
        assert!((a.bulk_density().unwrap() - 610.0).abs() < 1e-9);
        assert_eq!(a.shear.len(), 2);
        assert_eq!(levels[1].bulk_density(), None);
    }

    #[test]
    fn errors_name_the_line_and_the_fix() {
        let head = "level,kind,sigma_kpa,tau_kpa\n";
        let cases = [
            (format!("{head}A,preshear,2,x\n"), "f.csv:2: column `tau_kpa`: `x` is not a number"),
            (format!("{head}A,preshear,-2,1\n"), "f.csv:2: column `sigma_kpa` is -2"),
            (format!("{head}A,flow,2,1\n"), "f.csv:2: column `kind` is `flow`"),
            (format!("{head}A,shear,2,1,3\n"), "f.csv:2: 5 fields"),
            (format!("{head},shear,2,1\n"), "f.csv:2: column `level` is empty"),
            ("level,kind,sigma_kpa,sigma_pa,tau_kpa\n".to_string(), "both `sigma_kpa` and `sigma_pa`"),
            ("level,kind,sigma,tau_kpa\n".to_string(), "f.csv:1: unknown column `sigma`"),
            ("level;kind;sigma_kpa;tau_kpa\n".to_string(), "separated by ';'"),
            ("level,kind,tau_kpa\nA,shear,1\n".to_string(), "no `sigma_kpa` (or `sigma_pa`) column"),
            (format!("{head}A,shear,1,1\nA,shear,1.5,1.2\n"), "level `A` (lines 2-3) has no `preshear` row"),
            (format!("{head}A,preshear,2,1\nA,shear,1,1\n"), "has 1 `shear` row(s)"),
            ("# only a comment\n".to_string(), "no header line"),
        ];
        for (text, want) in cases {
            let err = parse("f.csv", &text).unwrap_err();
            assert!(err.contains(want), "{text:?}: {err}");
        }
    }
}
