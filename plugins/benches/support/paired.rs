//! Statistics of paired, interleaved timings, shared by the dispatch bench and the throughput
//! example's linearity mode.

/// The values, sorted.
pub fn sorted(values: &[f64]) -> Vec<f64> {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    v
}

/// The ratios `a[k] / b[k]`, sorted.
pub fn sorted_ratios(a: &[f64], b: &[f64]) -> Vec<f64> {
    sorted(&a.iter().zip(b).map(|(x, y)| x / y).collect::<Vec<_>>())
}

/// The median of sorted values and its distribution-free 95% interval: the order statistics
/// at ranks n/2 -+ 1.96 sqrt(n)/2 (the binomial count of values below the median, in its
/// normal approximation; n >= 20, wider than 95% below that). The VMs this runs on have slow
/// spells that put a few samples at 1.5-2x; the median and its interval are not moved by them,
/// a mean is.
pub fn median_ci(r: &[f64]) -> (f64, f64, f64) {
    let n = r.len();
    let half = 0.98 * (n as f64).sqrt();
    let lo = ((n as f64 / 2.0 - half).floor().max(0.0)) as usize;
    let hi = ((n as f64 / 2.0 + half).ceil() as usize).min(n - 1);
    let median = if n % 2 == 1 { r[n / 2] } else { 0.5 * (r[n / 2 - 1] + r[n / 2]) };
    (median, r[lo], r[hi])
}
