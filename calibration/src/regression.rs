//! Ordinary least squares by singular value decomposition (nalgebra), with standard errors,
//! t statistics and two-sided p-values from Student's t.

use crate::error::{CalibError, Result};
use crate::stats::t_two_sided_p;
use nalgebra::{DMatrix, DVector};
use serde::Serialize;

/// An OLS fit y = X b + e.
#[derive(Clone, Debug, Serialize)]
pub struct OlsFit {
    pub names: Vec<String>,
    pub coef: Vec<f64>,
    pub se: Vec<f64>,
    pub t: Vec<f64>,
    pub p: Vec<f64>,
    pub df_resid: usize,
    pub rss: f64,
    /// Residual variance rss / df_resid.
    pub sigma2: f64,
    pub r2: f64,
    pub adj_r2: f64,
    pub fitted: Vec<f64>,
    pub residuals: Vec<f64>,
}

impl OlsFit {
    pub fn coef_of(&self, name: &str) -> Option<f64> {
        self.names.iter().position(|n| n == name).map(|i| self.coef[i])
    }
}

/// Fits `y` on the columns of `x` (rows are observations); `has_intercept` tells how R^2 is
/// centred. A rank-deficient X is an error naming the aliased column.
pub fn ols(names: &[String], x: &DMatrix<f64>, y: &[f64], has_intercept: bool) -> Result<OlsFit> {
    let (n, k) = x.shape();
    if y.len() != n {
        return Err(CalibError::invalid(format!("regression: {n} rows of X but {} responses", y.len())));
    }
    if n <= k {
        return Err(CalibError::invalid(format!(
            "regression: {n} observations for {k} coefficients leave no residual degrees of freedom; use fewer terms or more runs"
        )));
    }
    let yv = DVector::from_column_slice(y);
    // Columns scaled to unit length first: natural-unit terms such as sigma_star*gamma_star
    // (about 1e-9) beside the constant would otherwise read as rank deficient.
    let norms: Vec<f64> = (0..k).map(|j| x.column(j).norm()).collect();
    let mut xs = x.clone();
    for (j, c) in norms.iter().enumerate() {
        if *c > 0.0 {
            xs.column_mut(j).scale_mut(1.0 / c);
        }
    }
    let x = &xs;
    let svd = x.clone().svd(true, true);
    let smax = svd.singular_values.max();
    let tol = smax * 1e-10 * (n.max(k) as f64);
    let rank = svd.singular_values.iter().filter(|s| **s > tol).count();
    if rank < k {
        // Find the first column that lies in the span of the earlier ones.
        let mut alias = String::from("?");
        for j in 1..=k {
            let sub = x.columns(0, j).into_owned();
            let s = sub.svd(false, false).singular_values;
            let r = s.iter().filter(|v| **v > s.max() * 1e-10 * (n as f64)).count();
            if r < j {
                alias = names[j - 1].clone();
                break;
            }
        }
        return Err(CalibError::RankDeficient {
            rank,
            cols: k,
            hint: format!("term `{alias}` is aliased with earlier terms (constant over the data, or a combination of others); drop it"),
        });
    }
    let u = svd.u.as_ref().unwrap();
    let vt = svd.v_t.as_ref().unwrap();
    let s = &svd.singular_values;
    let uty = u.transpose() * &yv;
    let mut w = DVector::zeros(k);
    for i in 0..k {
        w[i] = uty[i] / s[i];
    }
    let mut b = vt.transpose() * w;
    let fitted = x * &b;
    let resid = &yv - &fitted;
    let rss = resid.norm_squared();
    let df = n - k;
    let sigma2 = rss / df as f64;
    // (X'X)^-1 = V S^-2 V'
    let mut se = vec![0.0; k];
    for (j, s_j) in se.iter_mut().enumerate() {
        let mut v = 0.0;
        for i in 0..k {
            v += (vt[(i, j)] / s[i]).powi(2);
        }
        *s_j = (sigma2 * v).sqrt() / norms[j];
    }
    for j in 0..k {
        b[j] /= norms[j];
    }
    let coef: Vec<f64> = b.iter().copied().collect();
    let t: Vec<f64> = coef.iter().zip(&se).map(|(c, s)| c / s).collect();
    let p: Vec<f64> = t.iter().map(|t| t_two_sided_p(*t, df as f64)).collect();
    let ybar = if has_intercept { y.iter().sum::<f64>() / n as f64 } else { 0.0 };
    let tss: f64 = y.iter().map(|v| (v - ybar).powi(2)).sum();
    let r2 = if tss > 0.0 { 1.0 - rss / tss } else { 1.0 };
    let dfm = if has_intercept { k - 1 } else { k };
    let adj_r2 = 1.0 - (1.0 - r2) * ((n - usize::from(has_intercept)) as f64) / (df as f64).max(1.0);
    let _ = dfm;
    Ok(OlsFit {
        names: names.to_vec(),
        coef,
        se,
        t,
        p,
        df_resid: df,
        rss,
        sigma2,
        r2,
        adj_r2,
        fitted: fitted.iter().copied().collect(),
        residuals: resid.iter().copied().collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// statsmodels' documented OLS example (docs "Ordinary Least Squares", simple case):
    /// y = [1,3,4,5,2,3,4] on x = 1..7 with a constant.
    #[test]
    fn matches_statsmodels() {
        let x = DMatrix::from_fn(7, 2, |i, j| if j == 0 { 1.0 } else { (i + 1) as f64 });
        let fit = ols(&["const".into(), "x".into()], &x, &[1.0, 3.0, 4.0, 5.0, 2.0, 3.0, 4.0], true).unwrap();
        assert!((fit.coef[0] - 2.142857).abs() < 1e-6 && (fit.coef[1] - 0.25).abs() < 1e-12, "{:?}", fit.coef);
        assert!((fit.t[0] - 1.878673).abs() < 1e-6 && (fit.t[1] - 0.980196).abs() < 1e-6, "{:?}", fit.t);
        assert_eq!(fit.df_resid, 5);
        // R^2 = 0.161, p(x) = 0.372 (statsmodels summary).
        assert!((fit.r2 - 0.161).abs() < 1e-3 && (fit.p[1] - 0.372).abs() < 1e-3, "{} {}", fit.r2, fit.p[1]);
    }

    #[test]
    fn aliased_column_is_named() {
        let x = DMatrix::from_fn(5, 3, |i, j| match j {
            0 => 1.0,
            1 => i as f64,
            _ => 2.0 * i as f64,
        });
        let e = ols(&["const".into(), "a".into(), "b".into()], &x, &[1.0, 2.0, 3.0, 5.0, 4.0], true).unwrap_err().to_string();
        assert!(e.contains("`b` is aliased"), "{e}");
    }

    /// A natural-unit product term of order 1e-9 beside the constant (sigma_star*gamma_star)
    /// is fitted, not refused as aliased: y = 2 + 3e8 z exactly.
    #[test]
    fn tiny_columns_are_not_aliased() {
        let z = [1e-9, 3e-9, 2e-9, 5e-9, 4e-9];
        let x = DMatrix::from_fn(5, 2, |i, j| if j == 0 { 1.0 } else { z[i] });
        let y: Vec<f64> = z.iter().map(|v| 2.0 + 3e8 * v).collect();
        let fit = ols(&["const".into(), "z".into()], &x, &y, true).unwrap();
        assert!((fit.coef[0] - 2.0).abs() < 1e-9 && (fit.coef[1] / 3e8 - 1.0).abs() < 1e-9, "{:?}", fit.coef);
    }
}
