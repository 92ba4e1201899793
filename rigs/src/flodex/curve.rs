//! The percent-success curve (the thesis's future work): N trials per disk, the success fraction,
//! and a logistic fit by maximum likelihood, `P(pass | D) = 1 / (1 + exp(-(a + b D)))`, with
//! `d50 = -a / b` and its confidence interval by the delta method from the inverse Fisher
//! information. When the data are separated (every disk all-pass or all-fail with no overlap) the
//! maximum-likelihood slope is infinite: then d50 is the midpoint of the gap between the largest
//! all-fail and the smallest all-pass disk, the interval is that gap, and `separated` is true.

use demcal_plot::{Figure, Plot, Style};
use serde::Serialize;

/// Outcomes at one disk.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DiskTrials {
    pub diameter: f64,
    pub trials: usize,
    pub passes: usize,
}

impl DiskTrials {
    pub fn fraction(&self) -> f64 {
        if self.trials == 0 {
            f64::NAN
        } else {
            self.passes as f64 / self.trials as f64
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LogisticFit {
    /// Intercept and slope of the linear predictor a + b D (D in the units of the disks).
    pub a: f64,
    pub b: f64,
    pub d50: f64,
    /// Standard error of d50 (delta method); NaN when separated.
    pub d50_std_error: f64,
    pub ci_low: f64,
    pub ci_high: f64,
    pub confidence: f64,
    pub separated: bool,
    pub log_likelihood: f64,
    pub iterations: usize,
}

/// The two-sided standard normal quantile for `confidence` (Acklam's rational approximation,
/// relative error below 1.2e-9).
pub fn normal_quantile_two_sided(confidence: f64) -> f64 {
    inverse_normal_cdf(0.5 + 0.5 * confidence)
}

fn inverse_normal_cdf(p: f64) -> f64 {
    let a = [-3.969683028665376e1, 2.209460984245205e2, -2.759285104469687e2, 1.383577518672690e2, -3.066479806614716e1, 2.506628277459239e0];
    let b = [-5.447609879822406e1, 1.615858368580409e2, -1.556989798598866e2, 6.680131188771972e1, -1.328068155288572e1];
    let c = [-7.784894002430293e-3, -3.223964580411365e-1, -2.400758277161838e0, -2.549732539343734e0, 4.374664141464968e0, 2.938163982698783e0];
    let d = [7.784695709041462e-3, 3.224671290700398e-1, 2.445134137142996e0, 3.754408661907416e0];
    let pl = 0.02425;
    if p < pl {
        let q = (-2.0 * p.ln()).sqrt();
        (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) / ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0)
    } else if p <= 1.0 - pl {
        let q = p - 0.5;
        let r = q * q;
        (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q / (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1.0)
    } else {
        -inverse_normal_cdf(1.0 - p)
    }
}

fn log_likelihood(data: &[DiskTrials], a: f64, b: f64) -> f64 {
    data.iter()
        .map(|t| {
            let eta = a + b * t.diameter;
            // log p = -log(1 + e^-eta), log(1 - p) = -log(1 + e^eta), computed stably.
            let lp = -softplus(-eta);
            let lq = -softplus(eta);
            t.passes as f64 * lp + (t.trials - t.passes) as f64 * lq
        })
        .sum()
}

fn softplus(x: f64) -> f64 {
    if x > 30.0 {
        x
    } else {
        x.exp().ln_1p()
    }
}

/// Whether the outcomes are separated: some threshold puts every failure below every pass.
fn separation_gap(data: &[DiskTrials]) -> Option<(f64, f64)> {
    let mut fails: Vec<f64> = Vec::new();
    let mut passes: Vec<f64> = Vec::new();
    for t in data.iter().filter(|t| t.trials > 0) {
        if t.passes < t.trials {
            fails.push(t.diameter);
        }
        if t.passes > 0 {
            passes.push(t.diameter);
        }
    }
    let max_fail = fails.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let min_pass = passes.iter().cloned().fold(f64::INFINITY, f64::min);
    // Separated if no disk is mixed and all failures lie below all passes.
    let mixed = data.iter().any(|t| t.passes > 0 && t.passes < t.trials);
    (!mixed && max_fail < min_pass).then_some((max_fail, min_pass))
}

/// Maximum-likelihood logistic fit (Newton-Raphson with step halving). Needs at least two disks
/// with trials; returns `None` otherwise or when the data hold only passes or only failures.
pub fn fit_logistic(data: &[DiskTrials], confidence: f64) -> Option<LogisticFit> {
    let used: Vec<&DiskTrials> = data.iter().filter(|t| t.trials > 0).collect();
    if used.len() < 2 {
        return None;
    }
    let total_pass: usize = used.iter().map(|t| t.passes).sum();
    let total: usize = used.iter().map(|t| t.trials).sum();
    if total_pass == 0 || total_pass == total {
        return None;
    }
    if let Some((lo, hi)) = separation_gap(data) {
        let d50 = if lo.is_finite() && hi.is_finite() { 0.5 * (lo + hi) } else { f64::NAN };
        return Some(LogisticFit {
            a: f64::NAN,
            b: f64::INFINITY,
            d50,
            d50_std_error: f64::NAN,
            ci_low: lo,
            ci_high: hi,
            confidence,
            separated: true,
            log_likelihood: 0.0,
            iterations: 0,
        });
    }
    // Centre and scale the diameters for conditioning: x = (D - m) / s.
    let m = used.iter().map(|t| t.diameter * t.trials as f64).sum::<f64>() / total as f64;
    let s = (used.iter().map(|t| (t.diameter - m).powi(2) * t.trials as f64).sum::<f64>() / total as f64).sqrt().max(1e-300);
    let scaled: Vec<DiskTrials> = used.iter().map(|t| DiskTrials { diameter: (t.diameter - m) / s, ..(*t).clone() }).collect();
    let (mut a, mut b) = (0.0, 0.0);
    let mut ll = log_likelihood(&scaled, a, b);
    let mut iterations = 0;
    let mut info = [[0.0; 2]; 2];
    for it in 0..100 {
        iterations = it + 1;
        let (mut g0, mut g1, mut h00, mut h01, mut h11) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for t in &scaled {
            let p = 1.0 / (1.0 + (-(a + b * t.diameter)).exp());
            let n = t.trials as f64;
            let r = t.passes as f64 - n * p;
            let w = n * p * (1.0 - p);
            g0 += r;
            g1 += r * t.diameter;
            h00 += w;
            h01 += w * t.diameter;
            h11 += w * t.diameter * t.diameter;
        }
        info = [[h00, h01], [h01, h11]];
        let det = h00 * h11 - h01 * h01;
        if !(det > 0.0) {
            break;
        }
        let da = (h11 * g0 - h01 * g1) / det;
        let db = (h00 * g1 - h01 * g0) / det;
        let mut step = 1.0;
        loop {
            let (na, nb) = (a + step * da, b + step * db);
            let nll = log_likelihood(&scaled, na, nb);
            if nll >= ll - 1e-12 || step < 1e-6 {
                a = na;
                b = nb;
                ll = nll;
                break;
            }
            step *= 0.5;
        }
        if (da.abs() + db.abs()) * step < 1e-10 {
            break;
        }
    }
    // Back to the original units: a + b (D - m) / s = (a - b m / s) + (b / s) D.
    let (a_u, b_u) = (a - b * m / s, b / s);
    let d50 = -a_u / b_u;
    // Covariance of (a, b) in scaled units, then d50 = m - s a / b by the delta method.
    let det = info[0][0] * info[1][1] - info[0][1] * info[0][1];
    let (vaa, vab, vbb) = (info[1][1] / det, -info[0][1] / det, info[0][0] / det);
    let (ga, gb) = (-s / b, s * a / (b * b));
    let var = ga * ga * vaa + 2.0 * ga * gb * vab + gb * gb * vbb;
    let se = var.max(0.0).sqrt();
    let z = normal_quantile_two_sided(confidence);
    Some(LogisticFit {
        a: a_u,
        b: b_u,
        d50,
        d50_std_error: se,
        ci_low: d50 - z * se,
        ci_high: d50 + z * se,
        confidence,
        separated: false,
        log_likelihood: ll,
        iterations,
    })
}

/// The curve as an SVG chart: success fractions, the fitted logistic, d50 and its interval.
pub fn curve_svg(data: &[DiskTrials], fit: Option<&LogisticFit>, unit: &str) -> Figure {
    let mut plot = Plot::new("Flodex percent-success curve", &format!("orifice diameter ({unit})"), "success fraction");
    let x: Vec<f64> = data.iter().map(|t| t.diameter).collect();
    let y: Vec<f64> = data.iter().map(|t| t.fraction()).collect();
    plot.scatter(&x, &y, Style::color(0), Some("trials"));
    plot.y_range(-0.05, 1.05);
    if let Some(f) = fit {
        let (lo, hi) = (x.iter().cloned().fold(f64::INFINITY, f64::min), x.iter().cloned().fold(f64::NEG_INFINITY, f64::max));
        if !f.separated && lo < hi {
            let xs: Vec<f64> = (0..=100).map(|k| lo + (hi - lo) * k as f64 / 100.0).collect();
            let ys: Vec<f64> = xs.iter().map(|d| 1.0 / (1.0 + (-(f.a + f.b * d)).exp())).collect();
            plot.line(&xs, &ys, Style::color(1), Some("logistic fit"));
        }
        if f.d50.is_finite() {
            plot.vline(f.d50, Style::color(2), Some(&format!("d50 = {:.3}", f.d50)));
        }
        for v in [f.ci_low, f.ci_high] {
            if v.is_finite() {
                plot.vline(v, Style::color(2).dashed(), None);
            }
        }
    }
    plot.into()
}
