//! Dimensional analysis (thesis section 5.1): Buckingham Pi groups of parameters with (M, L, T)
//! dimensions, a check of user-given groups, the scaling helper, the pair modulus and the two
//! Bond numbers.

use crate::error::{CalibError, Result};
use serde::{Deserialize, Serialize};

/// The pair modulus that reproduces the dimensionless values of Tables 5.4 and 6.5 (Pa).
/// Table 5.3 prints 10 MPa; 2 kPa / 3.47e-4 and 0.05 J/m^2 / (4.34e-6 x 2 mm) give 5.76 MPa.
pub const THESIS_PAIR_MODULUS_PA: f64 = 5.76e6;

/// A parameter with its dimension exponents of mass, length and time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quantity {
    pub name: String,
    /// Exponents of (M, L, T).
    pub dims: [i32; 3],
}

impl Quantity {
    pub fn new(name: &str, m: i32, l: i32, t: i32) -> Self {
        Quantity { name: name.into(), dims: [m, l, t] }
    }
}

/// A product of powers of the parameters (one exponent per parameter).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PiGroup {
    pub name: String,
    pub exponents: Vec<i32>,
}

impl PiGroup {
    /// The group's value for parameter values `x` (same order as its exponents).
    pub fn value(&self, x: &[f64]) -> f64 {
        self.exponents.iter().zip(x).map(|(e, v)| v.powi(*e)).product()
    }
    /// `a b / (c d^2)` from the names.
    pub fn formula(&self, names: &[String]) -> String {
        let part = |pos: bool| {
            let v: Vec<String> = self
                .exponents
                .iter()
                .zip(names)
                .filter(|(e, _)| if pos { **e > 0 } else { **e < 0 })
                .map(|(e, n)| if e.abs() == 1 { n.clone() } else { format!("{n}^{}", e.abs()) })
                .collect();
            v
        };
        let (num, den) = (part(true), part(false));
        let num = if num.is_empty() { "1".to_string() } else { num.join(" ") };
        match den.len() {
            0 => num,
            1 => format!("{num} / {}", den[0]),
            _ => format!("{num} / ({})", den.join(" ")),
        }
    }
}

/// Table 5.1: the independent inputs of a DEM shear cell simulation.
pub fn thesis_table_5_1() -> Vec<Quantity> {
    vec![
        Quantity::new("d", 0, 1, 0),
        Quantity::new("sigma_d", 0, 1, 0),
        Quantity::new("rho", 1, -3, 0),
        Quantity::new("E'", 1, -1, -2),
        Quantity::new("mu", 0, 0, 0),
        Quantity::new("e", 0, 0, 0),
        Quantity::new("gamma", 1, 0, -2),
        Quantity::new("sigma_end", 1, -1, -2),
        Quantity::new("V", 0, 1, -1),
    ]
}

/// Table 5.2's groups over Table 5.1's parameters.
pub fn thesis_table_5_2() -> Vec<PiGroup> {
    let g = |name: &str, e: [i32; 9]| PiGroup { name: name.into(), exponents: e.to_vec() };
    vec![
        g("psd", [-1, 1, 0, 0, 0, 0, 0, 0, 0]),
        g("sigma_star", [0, 0, 0, -1, 0, 0, 0, 1, 0]),
        g("dynamic_pressure", [0, 0, -1, 1, 0, 0, 0, 0, -2]),
        g("mu", [0, 0, 0, 0, 1, 0, 0, 0, 0]),
        g("restitution", [0, 0, 0, 0, 0, 1, 0, 0, 0]),
        g("gamma_star", [-1, 0, 0, -1, 0, 0, 1, 0, 0]),
    ]
}

fn gcd(a: i64, b: i64) -> i64 {
    if b == 0 {
        a.abs()
    } else {
        gcd(b, a % b)
    }
}

/// Exact rank of an integer matrix (fraction-free Gaussian elimination, i128).
pub fn int_rank(rows: &[Vec<i64>]) -> usize {
    let mut m: Vec<Vec<i128>> = rows.iter().map(|r| r.iter().map(|&v| v as i128).collect()).collect();
    let ncols = m.first().map_or(0, |r| r.len());
    let mut rank = 0;
    for c in 0..ncols {
        let Some(p) = (rank..m.len()).find(|&r| m[r][c] != 0) else {
            continue;
        };
        m.swap(rank, p);
        for r in 0..m.len() {
            if r != rank && m[r][c] != 0 {
                let (a, b) = (m[rank][c], m[r][c]);
                for k in 0..ncols {
                    m[r][k] = m[r][k] * a - m[rank][k] * b;
                }
                let g = m[r].iter().fold(0i128, |g, &v| {
                    let (mut x, mut y) = (g.abs(), v.abs());
                    while y != 0 {
                        (x, y) = (y, x % y);
                    }
                    x
                });
                if g > 1 {
                    m[r].iter_mut().for_each(|v| *v /= g);
                }
            }
        }
        rank += 1;
    }
    rank
}

fn dim_rows(params: &[Quantity]) -> Vec<Vec<i64>> {
    (0..3).map(|d| params.iter().map(|p| p.dims[d] as i64).collect()).collect()
}

/// Eq. 5.2: the number of Pi groups, parameters minus the rank of the dimension matrix.
pub fn pi_count(params: &[Quantity]) -> usize {
    params.len() - int_rank(&dim_rows(params))
}

/// A basis of Pi groups: the integer null space of the dimension matrix with the smallest
/// integer exponents. The first independent parameters (in order) are the repeating ones;
/// each other parameter gives one group in which it appears to a positive power.
pub fn pi_basis(params: &[Quantity]) -> Vec<PiGroup> {
    let n = params.len();
    // Reduced row echelon form over the rationals, as (numerator, denominator) with i64.
    let mut m: Vec<Vec<(i64, i64)>> = dim_rows(params).into_iter().map(|r| r.into_iter().map(|v| (v, 1)).collect()).collect();
    let norm = |(a, b): (i64, i64)| {
        let g = gcd(a, b).max(1);
        let s = if b < 0 { -1 } else { 1 };
        (s * a / g, s * b / g)
    };
    let sub = |x: (i64, i64), y: (i64, i64)| norm((x.0 * y.1 - y.0 * x.1, x.1 * y.1));
    let mul = |x: (i64, i64), y: (i64, i64)| norm((x.0 * y.0, x.1 * y.1));
    let div = |x: (i64, i64), y: (i64, i64)| norm((x.0 * y.1, x.1 * y.0));
    let mut pivots = Vec::new();
    let mut row = 0;
    for c in 0..n {
        let Some(p) = (row..3).find(|&r| m[r][c].0 != 0) else {
            continue;
        };
        m.swap(row, p);
        let piv = m[row][c];
        for k in 0..n {
            m[row][k] = div(m[row][k], piv);
        }
        for r in 0..3 {
            if r != row && m[r][c].0 != 0 {
                let f = m[r][c];
                for k in 0..n {
                    m[r][k] = sub(m[r][k], mul(f, m[row][k]));
                }
            }
        }
        pivots.push(c);
        row += 1;
        if row == 3 {
            break;
        }
    }
    let mut out = Vec::new();
    for free in (0..n).filter(|c| !pivots.contains(c)) {
        let mut v: Vec<(i64, i64)> = vec![(0, 1); n];
        v[free] = (1, 1);
        for (r, &pc) in pivots.iter().enumerate() {
            v[pc] = norm((-m[r][free].0, m[r][free].1));
        }
        let l = v.iter().fold(1i64, |l, &(_, d)| l / gcd(l, d) * d);
        let mut e: Vec<i64> = v.iter().map(|&(a, d)| a * (l / d)).collect();
        let g = e.iter().fold(0, |g, &x| gcd(g, x)).max(1);
        e.iter_mut().for_each(|x| *x /= g);
        let names: Vec<String> = params.iter().map(|p| p.name.clone()).collect();
        let mut grp = PiGroup { name: String::new(), exponents: e.iter().map(|&x| x as i32).collect() };
        grp.name = grp.formula(&names);
        out.push(grp);
    }
    out
}

/// Checks that `groups` are dimensionless, independent and span the Pi space of `params`.
pub fn check_groups(params: &[Quantity], groups: &[PiGroup]) -> Result<()> {
    let names: Vec<String> = params.iter().map(|p| p.name.clone()).collect();
    for g in groups {
        if g.exponents.len() != params.len() {
            return Err(CalibError::invalid(format!(
                "group `{}` has {} exponents for {} parameters ({})",
                g.name,
                g.exponents.len(),
                params.len(),
                names.join(", ")
            )));
        }
        let d: Vec<i64> = (0..3).map(|k| params.iter().zip(&g.exponents).map(|(p, e)| (p.dims[k] * e) as i64).sum()).collect();
        if d.iter().any(|&v| v != 0) {
            return Err(CalibError::invalid(format!(
                "group `{}` = {} is not dimensionless: it has dimensions M^{} L^{} T^{}",
                g.name,
                g.formula(&names),
                d[0],
                d[1],
                d[2]
            )));
        }
    }
    let rows: Vec<Vec<i64>> = groups.iter().map(|g| g.exponents.iter().map(|&e| e as i64).collect()).collect();
    let r = int_rank(&rows);
    if r < groups.len() {
        return Err(CalibError::invalid(format!("the {} groups are not independent (rank {r}); one is a product of powers of the others", groups.len())));
    }
    let need = pi_count(params);
    if r != need {
        return Err(CalibError::invalid(format!(
            "{} independent groups given but the parameters need {need} (Eq. 5.2: {} parameters minus rank {}); add the missing groups",
            groups.len(),
            params.len(),
            params.len() - need
        )));
    }
    Ok(())
}

/// The outcome of [`scale`]: new values of every parameter, in order.
#[derive(Clone, Debug, PartialEq)]
pub struct Scaled {
    pub values: Vec<f64>,
}

/// The scaling helper: the parameters in `change` take their new values, those in `hold` keep
/// theirs, and every other parameter is solved for so that each group keeps its value
/// (in logs: G_u dlog x_u = -G_k dlog x_k). Under-determined (a free direction among the
/// solved parameters) and over-determined (the requested change alters a group) are errors
/// naming the parameters.
pub fn scale(params: &[Quantity], groups: &[PiGroup], values: &[f64], change: &[(&str, f64)], hold: &[&str]) -> Result<Scaled> {
    let names: Vec<String> = params.iter().map(|p| p.name.clone()).collect();
    let idx = |n: &str| names.iter().position(|m| m == n).ok_or_else(|| CalibError::unknown("parameter", n, names.clone()));
    if values.len() != params.len() || values.iter().any(|v| !(*v > 0.0)) {
        return Err(CalibError::invalid(format!("scaling needs one positive value per parameter ({})", names.join(", "))));
    }
    let mut known: Vec<Option<f64>> = vec![None; params.len()];
    for (n, v) in change {
        let i = idx(n)?;
        if !(*v > 0.0) {
            return Err(CalibError::invalid(format!("scaling: new value of `{n}` must be positive, got {v}")));
        }
        known[i] = Some((v / values[i]).ln());
    }
    for n in hold {
        let i = idx(n)?;
        if known[i].is_some() {
            return Err(CalibError::invalid(format!("scaling: `{n}` is both changed and held fixed; name it once")));
        }
        known[i] = Some(0.0);
    }
    let unknown: Vec<usize> = (0..params.len()).filter(|i| known[*i].is_none()).collect();
    let m = groups.len();
    // Zero rows pad A to at least square, so the SVD shows every null direction.
    let rows = m.max(unknown.len());
    let a = nalgebra::DMatrix::from_fn(rows, unknown.len(), |r, c| if r < m { groups[r].exponents[unknown[c]] as f64 } else { 0.0 });
    let rhs = nalgebra::DVector::from_fn(rows, |r, _| {
        if r < m {
            -(0..params.len()).filter_map(|i| known[i].map(|k| groups[r].exponents[i] as f64 * k)).sum::<f64>()
        } else {
            0.0
        }
    });
    let mut sol = nalgebra::DVector::zeros(unknown.len());
    if !unknown.is_empty() {
        let svd = a.clone().svd(true, true);
        let rank = svd.rank(1e-9);
        if rank < unknown.len() {
            // A null direction of A: the solved parameters that move together.
            let vt = svd.v_t.as_ref().unwrap();
            let sv = &svd.singular_values;
            let k = (0..unknown.len()).min_by(|&i, &j| sv[i].partial_cmp(&sv[j]).unwrap()).unwrap();
            let free: Vec<String> = (0..unknown.len()).filter(|&c| vt[(k, c)].abs() > 1e-9).map(|c| names[unknown[c]].clone()).collect();
            return Err(CalibError::UnderDetermined(format!(
                "{} can change together without changing any group; give one of them a new value or hold it fixed",
                free.join(", ")
            )));
        }
        sol = svd.solve(&rhs, 1e-12).map_err(CalibError::invalid)?;
    }
    let resid = &a * &sol - &rhs;
    for r in 0..m {
        if resid[r].abs() > 1e-9 {
            return Err(CalibError::OverDetermined(format!(
                "the requested values change group `{}` = {}; let one of its parameters be solved for (neither changed nor held)",
                groups[r].name,
                groups[r].formula(&names)
            )));
        }
    }
    let mut out = values.to_vec();
    for (i, k) in known.iter().enumerate() {
        if let Some(k) = k {
            out[i] = values[i] * k.exp();
        }
    }
    for (c, &i) in unknown.iter().enumerate() {
        out[i] = values[i] * sol[c].exp();
    }
    Ok(Scaled { values: out })
}

/// Eq. 4.3: the pair modulus 1/E' = (1 - nu1^2)/E1 + (1 - nu2^2)/E2 (Pa).
pub fn pair_modulus(e1_pa: f64, nu1: f64, e2_pa: f64, nu2: f64) -> f64 {
    1.0 / ((1.0 - nu1 * nu1) / e1_pa + (1.0 - nu2 * nu2) / e2_pa)
}

/// The JKR pull-off force 3 pi gamma R* (thesis convention, W = 2 gamma; contact-models.md).
pub fn pulloff_force_jkr(gamma_j_m2: f64, r_star_m: f64) -> f64 {
    3.0 * std::f64::consts::PI * gamma_j_m2 * r_star_m
}

/// Thesis section 6.5's Flodex group rho g d^2 / gamma (gravity against cohesion).
pub fn bond_number_flodex(rho_kg_m3: f64, g_m_s2: f64, d_m: f64, gamma_j_m2: f64) -> f64 {
    rho_kg_m3 * g_m_s2 * d_m * d_m / gamma_j_m2
}

/// The granular Bond number F_pulloff / (sigma d^2), with F_pulloff = 3 pi gamma R* and
/// R* = d/4 for equal spheres, i.e. (3 pi / 4) gamma / (sigma d).
pub fn bond_number_granular(gamma_j_m2: f64, d_m: f64, sigma_pa: f64) -> f64 {
    pulloff_force_jkr(gamma_j_m2, d_m / 4.0) / (sigma_pa * d_m * d_m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_5_1_gives_six_groups_spanning_table_5_2() {
        let p = thesis_table_5_1();
        assert_eq!(pi_count(&p), 6);
        let basis = pi_basis(&p);
        assert_eq!(basis.len(), 6);
        check_groups(&p, &basis).unwrap();
        check_groups(&p, &thesis_table_5_2()).unwrap();
        // Same span: stacking both keeps rank 6.
        let rows: Vec<Vec<i64>> = basis.iter().chain(thesis_table_5_2().iter()).map(|g| g.exponents.iter().map(|&e| e as i64).collect()).collect();
        assert_eq!(int_rank(&rows), 6);
        let names: Vec<String> = basis.iter().map(|g| g.name.clone()).collect();
        assert!(names.contains(&"gamma / (d E')".to_string()) && names.contains(&"sigma_d / d".to_string()), "{names:?}");
        assert!(basis.iter().all(|g| g.exponents.iter().all(|e| e.abs() <= 2)));
    }

    #[test]
    fn bad_groups_are_named() {
        let p = thesis_table_5_1();
        let mut g = thesis_table_5_2();
        g[0].exponents = vec![1, 0, 0, 0, 0, 0, 0, 0, 0];
        let e = check_groups(&p, &g).unwrap_err().to_string();
        assert!(e.contains("`psd`") && e.contains("not dimensionless"), "{e}");
        let mut g = thesis_table_5_2();
        g[1] = g[0].clone();
        assert!(check_groups(&p, &g).unwrap_err().to_string().contains("not independent"));
        let g = &thesis_table_5_2()[..5];
        assert!(check_groups(&p, g).unwrap_err().to_string().contains("need 6"));
    }

    #[test]
    fn scaling_keeps_every_group_and_rejects_bad_requests() {
        let p = thesis_table_5_1();
        let g = thesis_table_5_2();
        // Table 5.3 baseline with E' = 5.76 MPa.
        let x = [2e-3, 2e-4, 1000.0, 5.76e6, 0.4, 0.9, 0.1, 2000.0, 3e-3];
        // Halve d (the thesis's example), hold E', rho, mu, e, sigma_end fixed.
        let s = scale(&p, &g, &x, &[("d", 1e-3)], &["E'", "rho", "mu", "e", "sigma_end"]).unwrap();
        for grp in &g {
            let (a, b) = (grp.value(&x), grp.value(&s.values));
            assert!((a - b).abs() <= 1e-12 * a.abs(), "{} changed: {a} -> {b}", grp.name);
        }
        assert!((s.values[1] - 1e-4).abs() < 1e-16 && (s.values[6] - 0.05).abs() < 1e-14);
        // Nothing held: E', rho, V (and more) can move together.
        let e = scale(&p, &g, &x, &[("d", 1e-3)], &[]).unwrap_err();
        assert!(matches!(e, CalibError::UnderDetermined(_)), "{e}");
        // Everything held but d changed: sigma_d / d must change.
        let e = scale(&p, &g, &x, &[("d", 1e-3)], &["sigma_d", "rho", "E'", "mu", "e", "gamma", "sigma_end", "V"]).unwrap_err();
        assert!(matches!(e, CalibError::OverDetermined(_)), "{e}");
        assert!(e.to_string().contains("psd"), "{e}");
    }

    #[test]
    fn pair_modulus_and_bond_numbers() {
        // E = 10 MPa, nu = 0.25 on both sides: E' = E / (2 (1 - nu^2)).
        assert!((pair_modulus(1e7, 0.25, 1e7, 0.25) - 1e7 / (2.0 * 0.9375)).abs() < 1e-6);
        let (gamma, d, sigma) = (0.05, 2e-3, 2000.0);
        let bo = bond_number_granular(gamma, d, sigma);
        // = (3 pi / 8) (W / (E' d)) / (sigma / E') with W = 2 gamma (contact-models.md).
        let e = 5.76e6;
        assert!((bo - 3.0 * std::f64::consts::PI / 8.0 * (2.0 * gamma / (e * d)) / (sigma / e)).abs() < 1e-12 * bo);
        assert!((bond_number_flodex(1000.0, 9.81, 2e-3, 0.05) - 0.7848).abs() < 1e-12);
    }
}
