//! Response models (thesis Eq. 6.1 to 6.3): a constant plus named terms (`"mu"`,
//! `"mu*gamma_star"`), fitted in natural units by OLS (SVD), or with chosen factors entering as
//! log10 (stated in the model). Fits at a fixed value of a factor (sigma_end, section 6.3)
//! substitute it: a term made only of fixed factors folds into the intercept, a term with one
//! fixed factor merges into the term without it. R^2 < 0.95 gives a warning (section 6.3).
//! Where design points are replicated (runs differing only in their seed), the fit also
//! reports the R^2 of the point means, the pure-error scatter and the lack-of-fit F test
//! (Montgomery, Design and Analysis of Experiments, section 11.2); the 0.95 check then applies
//! to the point means: the thesis's R^2 is that of one run of a cell large enough to average
//! its own scatter, which replicated seeds of a small cell average instead.
//! Pearson correlation between responses (section 6.2).

use crate::error::{CalibError, Result};
use crate::factorial::Dataset;
use crate::regression::ols;
use crate::stats::{f_sf, pearson};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A fitted response model: y = c0 + sum c_i prod(factors of term i).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResponseModel {
    pub response: String,
    /// Terms as written (`mu*gamma_star`), after folding; the constant is `coefficients[0]`.
    pub terms: Vec<String>,
    pub coefficients: Vec<f64>,
    /// Factors entering as log10 of their value.
    pub log10: Vec<String>,
    /// Factors substituted by a fixed value before the fit.
    pub fixed: BTreeMap<String, f64>,
    pub r2: f64,
    pub adj_r2: f64,
    pub n: usize,
    pub residuals: Vec<f64>,
    /// Present where some design point was run more than once.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub replication: Option<Replication>,
    pub notes: Vec<String>,
    pub warnings: Vec<String>,
}

/// What replicated design points say about a fit: runs that share every factor value differ
/// only in their seed, so their spread is the pure error, and the residual beyond it is the
/// model's lack of fit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Replication {
    /// Distinct design points.
    pub points: usize,
    /// Runs per point, on average.
    pub runs_per_point: f64,
    /// R^2 of the model against the point means (1 - SS(mean - model) / SS(mean - grand mean)).
    pub r2_means: f64,
    /// Pooled standard deviation of the runs about their point's mean, and its degrees of freedom.
    pub pure_error_sd: f64,
    pub pure_error_dof: usize,
    /// The largest R^2 any model of the runs can reach: 1 - SS(pure error) / SS(total).
    pub r2_ceiling: f64,
    /// Lack-of-fit F = (SS_lof / (points - p)) / (SS_pe / (n - points)) and its p-value;
    /// `None` where the model has as many coefficients as there are points.
    pub lack_of_fit_f: Option<f64>,
    pub lack_of_fit_p: Option<f64>,
}

/// The runs (row indices) of each design point: rows that share every factor value, bit for bit.
pub fn replicate_groups(rows: &[Vec<f64>]) -> BTreeMap<Vec<u64>, Vec<usize>> {
    let mut groups: BTreeMap<Vec<u64>, Vec<usize>> = BTreeMap::new();
    for (i, row) in rows.iter().enumerate() {
        groups.entry(row.iter().map(|x| x.to_bits()).collect()).or_default().push(i);
    }
    groups
}

/// Groups the runs by their factor values and splits the residual sum of squares into pure
/// error and lack of fit (Montgomery section 11.2); `None` where no point is replicated.
fn replication(rows: &[Vec<f64>], y: &[f64], fitted: &[f64], coefficients: usize) -> Option<Replication> {
    let groups = replicate_groups(rows);
    let (n, points) = (y.len(), groups.len());
    if points == n {
        return None;
    }
    let mut ss_pe = 0.0;
    let mut means = Vec::with_capacity(points);
    let mut model_at = Vec::with_capacity(points);
    for g in groups.values() {
        let m = g.iter().map(|&i| y[i]).sum::<f64>() / g.len() as f64;
        ss_pe += g.iter().map(|&i| (y[i] - m).powi(2)).sum::<f64>();
        means.push(m);
        model_at.push(fitted[g[0]]);
    }
    let grand = means.iter().sum::<f64>() / points as f64;
    let ss_means = means.iter().map(|m| (m - grand).powi(2)).sum::<f64>();
    let ss_model = means.iter().zip(&model_at).map(|(m, f)| (m - f).powi(2)).sum::<f64>();
    let y_mean = y.iter().sum::<f64>() / n as f64;
    let ss_total = y.iter().map(|v| (v - y_mean).powi(2)).sum::<f64>();
    let ss_res = y.iter().zip(fitted).map(|(v, f)| (v - f).powi(2)).sum::<f64>();
    let dof_pe = n - points;
    let (f, p) = if points > coefficients && ss_pe > 0.0 {
        let dof_lof = (points - coefficients) as f64;
        let f = ((ss_res - ss_pe).max(0.0) / dof_lof) / (ss_pe / dof_pe as f64);
        (Some(f), Some(f_sf(f, dof_lof, dof_pe as f64)))
    } else {
        (None, None)
    };
    Some(Replication {
        points,
        runs_per_point: n as f64 / points as f64,
        r2_means: if ss_means > 0.0 { 1.0 - ss_model / ss_means } else { 1.0 },
        pure_error_sd: (ss_pe / dof_pe as f64).sqrt(),
        pure_error_dof: dof_pe,
        r2_ceiling: if ss_total > 0.0 { 1.0 - ss_pe / ss_total } else { 1.0 },
        lack_of_fit_f: f,
        lack_of_fit_p: p,
    })
}

/// The factors of a term (`"mu*gamma_star"` -> mu, gamma_star), checked against `known`.
pub fn parse_term(term: &str, known: &[String]) -> Result<Vec<String>> {
    let f: Vec<String> = term.split('*').map(|s| s.trim().to_string()).collect();
    for x in &f {
        if !known.contains(x) {
            return Err(CalibError::Unknown { what: format!("factor in term `{term}`"), name: x.clone(), known: known.to_vec() });
        }
    }
    Ok(f)
}

fn term_value(factors: &[String], point: &BTreeMap<String, f64>, log10: &[String]) -> Result<f64> {
    let mut v = 1.0;
    for f in factors {
        let x = *point.get(f).ok_or_else(|| {
            CalibError::invalid(format!("the model needs a value of `{f}`; known here: {}", point.keys().cloned().collect::<Vec<_>>().join(", ")))
        })?;
        v *= if log10.contains(f) { x.log10() } else { x };
    }
    Ok(v)
}

impl ResponseModel {
    /// The model's value at `point` (values of every factor the terms use; fixed ones optional).
    pub fn predict(&self, point: &BTreeMap<String, f64>) -> Result<f64> {
        let mut p = self.fixed.clone();
        p.extend(point.iter().map(|(k, v)| (k.clone(), *v)));
        let mut y = self.coefficients[0];
        for (t, c) in self.terms.iter().zip(&self.coefficients[1..]) {
            let f: Vec<String> = t.split('*').map(str::to_string).collect();
            y += c * term_value(&f, &p, &self.log10)?;
        }
        Ok(y)
    }
    /// The model as an equation.
    pub fn equation(&self) -> String {
        let mut s = format!("{} = {:.6e}", self.response, self.coefficients[0]);
        for (t, c) in self.terms.iter().zip(&self.coefficients[1..]) {
            let t = t.split('*').map(|f| if self.log10.iter().any(|l| l == f) { format!("log10({f})") } else { f.to_string() }).collect::<Vec<_>>().join("*");
            s += &format!(" {} {:.6e}*{t}", if *c < 0.0 { "-" } else { "+" }, c.abs());
        }
        s
    }
}

/// Fits `response` of `data` on a constant plus `terms`; factors in `fixed` are taken at that
/// value (only runs at it are used) and folded; factors in `log10` enter as log10.
pub fn fit_model(data: &Dataset, response: &str, terms: &[String], log10: &[String], fixed: &BTreeMap<String, f64>) -> Result<ResponseModel> {
    let mut sub = data.clone();
    let mut notes = Vec::new();
    for (f, v) in fixed {
        let k = data.factor_index(f)?;
        sub = sub.subset(k, *v);
        if sub.rows.is_empty() {
            let levels = data.levels(k);
            return Err(CalibError::invalid(format!("no runs have `{f}` = {v}; its values in the data are {levels:?}")));
        }
    }
    for l in log10 {
        data.factor_index(l)?;
    }
    let y = sub.response(response)?.to_vec();
    // Reduce terms: drop fixed factors (their value multiplies the column), merge duplicates.
    let mut reduced: Vec<(Vec<String>, String)> = Vec::new();
    let mut folded_into_const = Vec::new();
    for t in terms {
        let f = parse_term(t, &data.factors)?;
        let free: Vec<String> = f.iter().filter(|x| !fixed.contains_key(*x)).cloned().collect();
        if free.is_empty() {
            folded_into_const.push(t.clone());
            continue;
        }
        let name = free.join("*");
        if free.len() < f.len() {
            notes.push(format!("`{t}` at fixed {} folds into `{name}`", f.iter().filter(|x| fixed.contains_key(*x)).cloned().collect::<Vec<_>>().join(", ")));
        }
        if !reduced.iter().any(|(_, n)| *n == name) {
            reduced.push((free, name));
        }
    }
    if !folded_into_const.is_empty() {
        notes.push(format!("{} at fixed values fold into the intercept", folded_into_const.join(", ")));
    }
    if !log10.is_empty() {
        notes.push(format!("fitted in log10 of {}", log10.join(", ")));
    }
    let n = y.len();
    let mut x = DMatrix::from_element(n, reduced.len() + 1, 1.0);
    for (i, row) in sub.rows.iter().enumerate() {
        let point: BTreeMap<String, f64> = sub.factors.iter().cloned().zip(row.iter().copied()).collect();
        for (j, (f, _)) in reduced.iter().enumerate() {
            x[(i, j + 1)] = term_value(f, &point, log10)?;
        }
    }
    let mut names = vec!["const".to_string()];
    names.extend(reduced.iter().map(|(_, n)| n.clone()));
    let fit = ols(&names, &x, &y, true)?;
    let replication = replication(&sub.rows, &y, &fit.fitted, reduced.len() + 1);
    let mut warnings = Vec::new();
    match &replication {
        Some(r) if r.r2_means < 0.95 => warnings.push(format!(
            "R^2 of the point means = {:.3} < 0.95 for `{response}` (section 6.3 asks for 0.95; {:.1} runs per point, R^2 of the runs {:.3}, at most {:.3} with this seed scatter); add terms, seeds or a larger cell",
            r.r2_means, r.runs_per_point, fit.r2, r.r2_ceiling
        )),
        None if fit.r2 < 0.95 => {
            warnings.push(format!("R^2 = {:.3} < 0.95 for `{response}` (section 6.3 asks for 0.95); add terms or check the data", fit.r2))
        }
        _ => {}
    }
    if let Some(Replication { lack_of_fit_p: Some(p), .. }) = &replication {
        if *p < 0.01 {
            warnings.push(format!("`{response}`: lack of fit beyond the seed scatter (F test p = {p:.2e}); the model's terms miss a trend the data resolve"));
        }
    }
    Ok(ResponseModel {
        response: response.into(),
        terms: reduced.into_iter().map(|(_, n)| n).collect(),
        coefficients: fit.coef,
        log10: log10.to_vec(),
        fixed: fixed.clone(),
        r2: fit.r2,
        adj_r2: fit.adj_r2,
        n,
        residuals: fit.residuals,
        replication,
        notes,
        warnings,
    })
}

/// Pearson's r between two responses and its p-value (section 6.2).
#[derive(Clone, Debug, Serialize)]
pub struct Correlation {
    pub a: String,
    pub b: String,
    pub r: f64,
    pub p: f64,
}

pub fn correlations(data: &Dataset) -> Vec<Correlation> {
    let names: Vec<&String> = data.responses.keys().collect();
    let mut out = Vec::new();
    for i in 0..names.len() {
        for j in i + 1..names.len() {
            let (r, p) = pearson(&data.responses[names[i]], &data.responses[names[j]]);
            out.push(Correlation { a: names[i].clone(), b: names[j].clone(), r, p });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data() -> Dataset {
        let mut rows = Vec::new();
        let mut y = Vec::new();
        for s in [1e-4, 3e-4, 7e-4] {
            for g in [1e-6, 5e-6, 4e-5] {
                for mu in [0.3, 0.4, 0.5] {
                    rows.push(vec![s, g, mu]);
                    y.push(1.0 + 2.0 * mu + 3e4 * g + 5e3 * s * g + 7e2 * s);
                }
            }
        }
        Dataset { factors: vec!["sigma_star".into(), "gamma_star".into(), "mu".into()], rows, responses: [("c".to_string(), y)].into() }
    }

    #[test]
    fn recovers_coefficients_and_folds_fixed_terms() {
        let d = data();
        let terms: Vec<String> = ["mu", "gamma_star", "sigma_star", "sigma_star*gamma_star"].iter().map(|s| s.to_string()).collect();
        let m = fit_model(&d, "c", &terms, &[], &BTreeMap::new()).unwrap();
        assert!((m.r2 - 1.0).abs() < 1e-12 && (m.coefficients[1] - 2.0).abs() < 1e-9);
        let fixed: BTreeMap<String, f64> = [("sigma_star".to_string(), 3e-4)].into();
        let m = fit_model(&d, "c", &terms, &[], &fixed).unwrap();
        assert_eq!(m.terms, vec!["mu", "gamma_star"]);
        assert_eq!(m.n, 9);
        // Intercept 1 + 700 * 3e-4; gamma_star coefficient 3e4 + 5e3 * 3e-4.
        assert!((m.coefficients[0] - 1.21).abs() < 1e-9 && (m.coefficients[2] - 30001.5).abs() < 1e-5, "{:?}", m.coefficients);
        assert!(m.notes.iter().any(|n| n.contains("intercept")));
        let p: BTreeMap<String, f64> = [("mu".to_string(), 0.4), ("gamma_star".into(), 2e-5)].into();
        assert!((m.predict(&p).unwrap() - (1.0 + 0.8 + 0.6 + 5e3 * 3e-4 * 2e-5 + 0.21)).abs() < 1e-9);
        let e = fit_model(&d, "c", &["mu*gama".to_string()], &[], &BTreeMap::new()).unwrap_err().to_string();
        assert!(e.contains("`gama`") && e.contains("gamma_star"), "{e}");
        let m = fit_model(&d, "c", &["mu".to_string()], &[], &BTreeMap::new()).unwrap();
        assert!(m.warnings.iter().any(|w| w.contains("R^2")));
    }

    /// Two seeds of y = mu^2 +- 0.5 at mu = 0..3, fitted by a line: the point means 0, 1, 4, 9
    /// leave residuals 1, -1, -1, 1 (R^2 of the means 1 - 4/49), the pure error is 0.5 per run
    /// (sd sqrt(0.5) on 4 dof), and F = (8 / 2) / (2 / 4) = 8 on (2, 4) dof, whose survival
    /// function is (1 + 2F/4)^-2 = 1/25.
    #[test]
    fn replicated_points_split_the_residual_into_pure_error_and_lack_of_fit() {
        let mut rows = Vec::new();
        let (mut curved, mut straight) = (Vec::new(), Vec::new());
        for seed in [-0.5, 0.5] {
            for mu in [0.0, 1.0, 2.0, 3.0] {
                rows.push(vec![mu]);
                curved.push(mu * mu + seed);
                straight.push(1.0 + 2.0 * mu + seed);
            }
        }
        let d = Dataset { factors: vec!["mu".into()], rows, responses: [("curved".to_string(), curved), ("straight".to_string(), straight)].into() };
        let m = fit_model(&d, "curved", &["mu".to_string()], &[], &BTreeMap::new()).unwrap();
        let r = m.replication.as_ref().unwrap();
        assert_eq!((r.points, r.pure_error_dof), (4, 4));
        assert!((r.runs_per_point - 2.0).abs() < 1e-12);
        assert!((r.r2_means - 45.0 / 49.0).abs() < 1e-12, "{}", r.r2_means);
        assert!((r.pure_error_sd - 0.5f64.sqrt()).abs() < 1e-12);
        assert!((r.lack_of_fit_f.unwrap() - 8.0).abs() < 1e-9 && (r.lack_of_fit_p.unwrap() - 0.04).abs() < 1e-9, "{r:?}");
        // SS total of the runs: 2 * 49 about the grand mean plus the pure error 2.
        assert!((r.r2_ceiling - (1.0 - 2.0 / 100.0)).abs() < 1e-12);
        assert!(m.warnings.iter().any(|w| w.contains("point means") && w.contains("0.918")), "{:?}", m.warnings);
        let m = fit_model(&d, "straight", &["mu".to_string()], &[], &BTreeMap::new()).unwrap();
        let r = m.replication.unwrap();
        assert!((r.r2_means - 1.0).abs() < 1e-12 && r.lack_of_fit_f.unwrap() < 1e-9 && m.warnings.is_empty(), "{:?}", m.warnings);
        // Unreplicated data carry no replication and keep the runs' R^2 check.
        let one = Dataset { rows: d.rows[..4].to_vec(), responses: [("curved".to_string(), vec![0.0, 1.0, 4.0, 9.0])].into(), ..d.clone() };
        let m = fit_model(&one, "curved", &["mu".to_string()], &[], &BTreeMap::new()).unwrap();
        assert!(m.replication.is_none() && m.warnings.iter().any(|w| w.starts_with("R^2 = 0.918")), "{:?}", m.warnings);
    }
}
