//! What a model family can reach, and how a calibrated value moves with stress.
//!
//! - [`attainable`]: the image of the calibrated variables' design box under two response
//!   models (e.g. phi_inc and phi_crit at one sigma_end), sampled on a grid; whether a measured
//!   point lies inside it, and its distance from it (thesis section 6.4: HPMC as spheres
//!   cannot reach its measured phi_inc and phi_crit together).
//! - [`linear_trend`]: the least-squares slope of a calibrated value over sigma_end, with its
//!   95% interval and p-value (the calibrated surface energy's rise with stress, Table 6.3).

use crate::calibrate::Variable;
use crate::error::{CalibError, Result};
use crate::response::ResponseModel;
use crate::stats::{t_critical, t_two_sided_p};
use serde::Serialize;
use std::collections::BTreeMap;

/// The sampled region and a measured point against it.
#[derive(Clone, Debug, Serialize)]
pub struct Attainable {
    pub x_response: String,
    pub y_response: String,
    /// Grid of `n x n` model values (row-major over the first variable), with the variables'
    /// values at each node.
    pub nodes: Vec<(f64, f64)>,
    pub values: Vec<BTreeMap<String, f64>>,
    pub n: usize,
    pub measured: (f64, f64),
    /// Whether the measured point lies in the image of a grid cell.
    pub inside: bool,
    /// Distance from the measured point to the nearest grid node (response units); 0 inside.
    pub distance: f64,
    /// The variables at the nearest node.
    pub nearest: BTreeMap<String, f64>,
    pub nearest_point: (f64, f64),
}

fn grid_value(v: &Variable, k: usize, n: usize) -> f64 {
    let f = k as f64 / (n - 1) as f64;
    if v.log {
        10f64.powf(v.low.log10() + f * (v.high.log10() - v.low.log10()))
    } else {
        v.low + f * (v.high - v.low)
    }
}

/// Twice the signed area of triangle (a, b, c).
fn cross(a: (f64, f64), b: (f64, f64), c: (f64, f64)) -> f64 {
    (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0)
}

fn in_triangle(p: (f64, f64), a: (f64, f64), b: (f64, f64), c: (f64, f64)) -> bool {
    let (d1, d2, d3) = (cross(a, b, p), cross(b, c, p), cross(c, a, p));
    let neg = d1 < 0.0 || d2 < 0.0 || d3 < 0.0;
    let pos = d1 > 0.0 || d2 > 0.0 || d3 > 0.0;
    !(neg && pos)
}

/// The image of the two variables' box (`vars`, in their design ranges) under models `x` and
/// `y` with `fixed` factors, on an `n x n` grid, against `measured` = (x, y).
pub fn attainable(
    x: &ResponseModel,
    y: &ResponseModel,
    vars: &[Variable],
    fixed: &BTreeMap<String, f64>,
    measured: (f64, f64),
    n: usize,
) -> Result<Attainable> {
    if vars.len() != 2 || n < 2 {
        return Err(CalibError::invalid(format!("the attainable region needs two variables and a grid of 2 or more ({} variables, n = {n})", vars.len())));
    }
    let mut nodes = Vec::with_capacity(n * n);
    let mut values = Vec::with_capacity(n * n);
    for i in 0..n {
        for j in 0..n {
            let mut p = fixed.clone();
            p.insert(vars[0].name.clone(), grid_value(&vars[0], i, n));
            p.insert(vars[1].name.clone(), grid_value(&vars[1], j, n));
            nodes.push((x.predict(&p)?, y.predict(&p)?));
            values.push(p);
        }
    }
    let mut inside = false;
    for i in 0..n - 1 {
        for j in 0..n - 1 {
            let (a, b, c, d) = (nodes[i * n + j], nodes[(i + 1) * n + j], nodes[(i + 1) * n + j + 1], nodes[i * n + j + 1]);
            if in_triangle(measured, a, b, c) || in_triangle(measured, a, c, d) {
                inside = true;
            }
        }
    }
    let (k, dist) = nodes
        .iter()
        .enumerate()
        .map(|(k, p)| (k, ((p.0 - measured.0).powi(2) + (p.1 - measured.1).powi(2)).sqrt()))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .expect("a grid of 2 x 2 or more");
    Ok(Attainable {
        x_response: x.response.clone(),
        y_response: y.response.clone(),
        nearest: values[k].clone(),
        nearest_point: nodes[k],
        nodes,
        values,
        n,
        measured,
        inside,
        distance: if inside { 0.0 } else { dist },
    })
}

/// A least-squares line y = a + b x with the slope's standard error, 95% interval and
/// two-sided p-value (Student t with n - 2 degrees of freedom).
#[derive(Clone, Debug, Serialize)]
pub struct Trend {
    pub intercept: f64,
    pub slope: f64,
    pub slope_se: f64,
    pub slope_ci95: (f64, f64),
    pub p_value: f64,
    pub dof: usize,
}

pub fn linear_trend(x: &[f64], y: &[f64]) -> Result<Trend> {
    let n = x.len();
    if n != y.len() || n < 3 {
        return Err(CalibError::invalid(format!("a trend with an interval needs 3 or more points ({n} given)")));
    }
    let (mx, my) = (crate::stats::mean(x), crate::stats::mean(y));
    let sxx: f64 = x.iter().map(|v| (v - mx).powi(2)).sum();
    if !(sxx > 0.0) {
        return Err(CalibError::invalid("a trend needs at least two distinct x values"));
    }
    let slope = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum::<f64>() / sxx;
    let intercept = my - slope * mx;
    let sse: f64 = x.iter().zip(y).map(|(a, b)| (b - intercept - slope * a).powi(2)).sum();
    let dof = n - 2;
    let se = (sse / dof as f64 / sxx).sqrt();
    let t = t_critical(0.05, dof as f64);
    let p_value = if se > 0.0 { t_two_sided_p(slope / se, dof as f64) } else { 0.0 };
    Ok(Trend { intercept, slope, slope_se: se, slope_ci95: (slope - t * se, slope + t * se), p_value, dof })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(response: &str, terms: &[&str], coefficients: &[f64]) -> ResponseModel {
        ResponseModel {
            response: response.into(),
            terms: terms.iter().map(|s| s.to_string()).collect(),
            coefficients: coefficients.to_vec(),
            log10: vec![],
            fixed: BTreeMap::new(),
            r2: 1.0,
            adj_r2: 1.0,
            n: 0,
            residuals: vec![],
            replication: None,
            notes: vec![],
            warnings: vec![],
        }
    }

    #[test]
    fn the_region_of_a_linear_map_is_its_parallelogram() {
        // x = mu + g, y = mu - g over [0, 1]^2: a square rotated by 45 degrees with corners
        // (0,0), (1,1), (2,0), (1,-1).
        let x = model("x", &["mu", "g"], &[0.0, 1.0, 1.0]);
        let y = model("y", &["mu", "g"], &[0.0, 1.0, -1.0]);
        let vars = vec![Variable { name: "mu".into(), low: 0.0, high: 1.0, log: false }, Variable { name: "g".into(), low: 0.0, high: 1.0, log: false }];
        let a = attainable(&x, &y, &vars, &BTreeMap::new(), (1.0, 0.5), 11).unwrap();
        assert!(a.inside && a.distance == 0.0);
        // (1, 2) lies 1 above the top corner (1, 1).
        let b = attainable(&x, &y, &vars, &BTreeMap::new(), (1.0, 2.0), 11).unwrap();
        assert!(!b.inside);
        assert!((b.distance - 1.0).abs() < 1e-12, "{}", b.distance);
        assert!((b.nearest["mu"] - 1.0).abs() < 1e-12 && b.nearest["g"].abs() < 1e-12);
    }

    #[test]
    fn the_trend_of_a_line_with_noise_has_the_textbook_interval() {
        // y = 1 + 2x + e with e = (+0.1, -0.2, +0.1) at x = 0, 1, 2: slope 2 exactly,
        // SSE = 0.06, Sxx = 2, se = sqrt(0.06 / 1 / 2) = 0.1732; t(0.975, 1) = 12.706.
        let t = linear_trend(&[0.0, 1.0, 2.0], &[1.1, 2.8, 5.1]).unwrap();
        assert!((t.slope - 2.0).abs() < 1e-12, "{}", t.slope);
        assert!((t.slope_se - 0.03f64.sqrt()).abs() < 1e-12, "{}", t.slope_se);
        assert!((t.slope_ci95.1 - (2.0 + 12.7062 * 0.03f64.sqrt())).abs() < 1e-3, "{:?}", t.slope_ci95);
        assert_eq!(t.dof, 1);
        assert!(linear_trend(&[1.0, 2.0], &[1.0, 2.0]).is_err());
    }
}
