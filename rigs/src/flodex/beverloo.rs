//! Beverloo's law W = C rho_b sqrt(g) (D - k d)^(5/2) from Flodex discharges (the example
//! `examples/beverloo.rs`): the steady rate of a discharge series over a window, with an
//! uncertainty from block rates, and the least-squares fit of C and k on W^(2/5) against D, which
//! is a straight line: W^(2/5) = (C rho_b sqrt(g))^(2/5) (D - k d).

use super::procedure::DischargeSample;
use serde::Serialize;

/// A steady mass flow rate over a window.
#[derive(Clone, Debug, Serialize)]
pub struct SteadyRate {
    /// Least-squares slope of the discharged mass against time over the window (kg/s).
    pub rate_kg_s: f64,
    /// Standard error of the rate: the scatter of the block rates over sqrt(blocks) (the residuals
    /// of one line through a discharge series are correlated, so the slope's own error would be
    /// too small).
    pub std_err_kg_s: f64,
    /// The rate in each of the equal blocks of the window, in order (a trend shows an unsteady
    /// window).
    pub block_rates_kg_s: Vec<f64>,
    pub t_start_s: f64,
    pub t_end_s: f64,
    /// Mass discharged over the window (kg).
    pub window_mass_kg: f64,
}

fn line_fit(s: &[&DischargeSample]) -> f64 {
    let n = s.len() as f64;
    let (mt, mm) = (s.iter().map(|x| x.t_s).sum::<f64>() / n, s.iter().map(|x| x.mass_kg).sum::<f64>() / n);
    let sxx: f64 = s.iter().map(|x| (x.t_s - mt).powi(2)).sum();
    let sxy: f64 = s.iter().map(|x| (x.t_s - mt) * (x.mass_kg - mm)).sum();
    sxy / sxx
}

/// The steady rate of `series` over `t_start..=t_end`: the least-squares slope, and the rates
/// (also least-squares slopes) of `blocks` equal parts. None when the window holds fewer than
/// three samples per block.
pub fn steady_rate(series: &[DischargeSample], t_start: f64, t_end: f64, blocks: usize) -> Option<SteadyRate> {
    let w: Vec<&DischargeSample> = series.iter().filter(|s| s.t_s >= t_start - 1e-12 && s.t_s <= t_end + 1e-12).collect();
    let blocks = blocks.max(1);
    if w.len() < 3 * blocks {
        return None;
    }
    let rate = line_fit(&w);
    let per = w.len() / blocks;
    let block_rates: Vec<f64> = (0..blocks).map(|b| line_fit(&w[b * per..((b + 1) * per + 1).min(w.len())])).collect();
    let std_err = if blocks > 1 {
        let m = block_rates.iter().sum::<f64>() / blocks as f64;
        (block_rates.iter().map(|r| (r - m).powi(2)).sum::<f64>() / (blocks - 1) as f64 / blocks as f64).sqrt()
    } else {
        f64::NAN
    };
    let (a, b) = (w[0], w[w.len() - 1]);
    Some(SteadyRate {
        rate_kg_s: rate,
        std_err_kg_s: std_err,
        block_rates_kg_s: block_rates,
        t_start_s: a.t_s,
        t_end_s: b.t_s,
        window_mass_kg: b.mass_kg - a.mass_kg,
    })
}

/// The fit of Beverloo's law.
#[derive(Clone, Debug, Serialize)]
pub struct BeverlooFit {
    pub c: f64,
    pub c_std_err: f64,
    pub k: f64,
    pub k_std_err: f64,
    /// The line W^(2/5) = slope D + intercept (SI units).
    pub slope: f64,
    pub intercept: f64,
    /// Reduced chi-square of the weighted fit (the covariance is scaled by it when above 1).
    pub reduced_chi2: f64,
    /// Residuals of W^(2/5) (kg/s)^(2/5), one per orifice.
    pub residuals: Vec<f64>,
}

/// Fits Beverloo's law to rates `w` (kg/s, with standard errors `w_err`; zero or NaN errors give
/// equal weights) at orifice diameters `orifice` (m): weighted least squares of W^(2/5) against D
/// (a straight line, so C and k come from its slope and its root), C = slope^(5/2) / (rho_b
/// sqrt(g)), k = -intercept / (slope d). The standard errors propagate the line's covariance
/// (scaled by the reduced chi-square when above 1); rho_b is taken as exact.
pub fn fit_beverloo(orifice: &[f64], w: &[f64], w_err: &[f64], rho_b: f64, g: f64, d: f64) -> Option<BeverlooFit> {
    let n = orifice.len();
    if n < 3 || w.len() != n || w_err.len() != n || w.iter().any(|&x| !(x > 0.0)) {
        return None;
    }
    let y: Vec<f64> = w.iter().map(|x| x.powf(0.4)).collect();
    let sy: Vec<f64> = w.iter().zip(w_err).map(|(x, e)| 0.4 * x.powf(-0.6) * e).collect();
    let weighted = sy.iter().all(|s| s.is_finite() && *s > 0.0);
    let wt: Vec<f64> = if weighted { sy.iter().map(|s| 1.0 / (s * s)).collect() } else { vec![1.0; n] };
    let (s0, sx, sxx) = (wt.iter().sum::<f64>(), (0..n).map(|i| wt[i] * orifice[i]).sum::<f64>(), (0..n).map(|i| wt[i] * orifice[i].powi(2)).sum::<f64>());
    let (sy1, sxy) = ((0..n).map(|i| wt[i] * y[i]).sum::<f64>(), (0..n).map(|i| wt[i] * orifice[i] * y[i]).sum::<f64>());
    let det = s0 * sxx - sx * sx;
    let slope = (s0 * sxy - sx * sy1) / det;
    let intercept = (sxx * sy1 - sx * sxy) / det;
    let residuals: Vec<f64> = (0..n).map(|i| y[i] - slope * orifice[i] - intercept).collect();
    let chi2: f64 = (0..n).map(|i| wt[i] * residuals[i].powi(2)).sum();
    let reduced = chi2 / (n - 2) as f64;
    // Covariance of (slope, intercept): (X^T W X)^-1, times the residual variance when unweighted,
    // times max(1, reduced chi-square) when weighted.
    let scale = if weighted { reduced.max(1.0) } else { reduced };
    let (var_a, var_b, cov_ab) = (s0 / det * scale, sxx / det * scale, -sx / det * scale);
    let c = slope.powf(2.5) / (rho_b * g.sqrt());
    let k = -intercept / (slope * d);
    let (dk_da, dk_db) = (intercept / (slope * slope * d), -1.0 / (slope * d));
    let k_var = dk_da * dk_da * var_a + dk_db * dk_db * var_b + 2.0 * dk_da * dk_db * cov_ab;
    Some(BeverlooFit { c, c_std_err: c * 2.5 * var_a.sqrt() / slope, k, k_std_err: k_var.max(0.0).sqrt(), slope, intercept, reduced_chi2: reduced, residuals })
}

/// Beverloo's rate W = C rho_b sqrt(g) (D - k d)^(5/2) (0 when D <= k d).
pub fn beverloo_rate(c: f64, k: f64, rho_b: f64, g: f64, orifice: f64, d: f64) -> f64 {
    c * rho_b * g.sqrt() * (orifice - k * d).max(0.0).powf(2.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_recovers_c_and_k_from_exact_rates() {
        let (d, rho, g) = (2e-3, 600.0, 9.81);
        let dd: Vec<f64> = [6.0, 8.0, 10.0, 12.0].iter().map(|k| k * d).collect();
        let w: Vec<f64> = dd.iter().map(|&o| beverloo_rate(0.58, 1.5, rho, g, o, d)).collect();
        let f = fit_beverloo(&dd, &w, &[0.0; 4], rho, g, d).unwrap();
        assert!((f.c - 0.58).abs() < 1e-9 && (f.k - 1.5).abs() < 1e-9, "{f:?}");
        // 1% noise on the rates: C and k close, with errors that cover the truth.
        let noisy: Vec<f64> = w.iter().zip([1.01, 0.99, 1.0, 1.005]).map(|(a, b)| a * b).collect();
        let errs: Vec<f64> = noisy.iter().map(|x| 0.01 * x).collect();
        let f = fit_beverloo(&dd, &noisy, &errs, rho, g, d).unwrap();
        assert!((f.c - 0.58).abs() < 3.0 * f.c_std_err && (f.k - 1.5).abs() < 3.0 * f.k_std_err, "{f:?}");
        assert!(f.c_std_err > 0.0 && f.k_std_err > 0.0);
    }

    #[test]
    fn steady_rate_of_a_line_with_a_start_up() {
        // A start-up over 0.1 s, then 0.02 kg/s.
        let s: Vec<DischargeSample> = (0..=100)
            .map(|i| {
                let t = i as f64 * 0.005;
                DischargeSample { t_s: t, mass_kg: if t < 0.1 { 0.1 * t * t } else { 0.001 + 0.02 * (t - 0.1) } }
            })
            .collect();
        let r = steady_rate(&s, 0.1, 0.5, 4).unwrap();
        assert!((r.rate_kg_s - 0.02).abs() < 1e-12 && r.std_err_kg_s < 1e-12 && r.block_rates_kg_s.len() == 4, "{r:?}");
        assert!(steady_rate(&s, 0.1, 0.11, 4).is_none());
    }
}
