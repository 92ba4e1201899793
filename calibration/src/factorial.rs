//! Factorial analysis (thesis section 6.1): box-plot statistics per factor level, main effects
//! and two-factor interaction means, the ANOVA of the categorical model, the Pareto of
//! standardized effects and the selection of significant terms.
//!
//! The categorical model codes a factor with k levels by k - 1 orthogonal polynomial contrasts
//! on the level ranks (two levels: -1, +1; three: linear -1, 0, 1 and quadratic 1, -2, 1
//! scaled to max 1), as R's `contr.poly` does: a three-level factor carries two degrees of
//! freedom. The model is main effects plus all two-factor interactions; on Table 5.4's
//! 2 x 3 x 3 x 2 design it has 20 coefficients and 16 residual degrees of freedom.
//! Each term is tested by its partial F (extra sum of squares); each contrast column has its
//! own t, shown in the Pareto chart against the critical t of the residual degrees of freedom.
//!
//! Quartiles are by linear interpolation between order statistics (Hyndman-Fan type 7, R's and
//! NumPy's default). Fences: inner at 1.5 IQR and outer at 3 IQR beyond the quartiles; points
//! between an inner and an outer fence are mild outliers, beyond an outer fence extreme.

use crate::error::{CalibError, Result};
use crate::regression::{ols, OlsFit};
use crate::stats::{holm, mean, quantile_sorted, t_critical};
use nalgebra::DMatrix;
use serde::Serialize;
use std::collections::BTreeMap;

/// Runs with factor values and named responses.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Dataset {
    pub factors: Vec<String>,
    /// One row of factor values per run.
    pub rows: Vec<Vec<f64>>,
    pub responses: BTreeMap<String, Vec<f64>>,
}

impl Dataset {
    pub fn factor_index(&self, name: &str) -> Result<usize> {
        self.factors.iter().position(|f| f == name).ok_or_else(|| CalibError::unknown("factor", name, self.factors.clone()))
    }
    pub fn response(&self, name: &str) -> Result<&[f64]> {
        self.responses.get(name).map(|v| v.as_slice()).ok_or_else(|| CalibError::unknown("response", name, self.responses.keys().cloned()))
    }
    /// The dataset without the factors that take a single value (held, so nothing to
    /// analyze), and their names.
    pub fn varying(&self) -> (Dataset, Vec<String>) {
        let keep: Vec<usize> = (0..self.factors.len()).filter(|&k| self.levels(k).len() > 1).collect();
        let held = (0..self.factors.len()).filter(|k| !keep.contains(k)).map(|k| self.factors[k].clone()).collect();
        let d = Dataset {
            factors: keep.iter().map(|&k| self.factors[k].clone()).collect(),
            rows: self.rows.iter().map(|r| keep.iter().map(|&k| r[k]).collect()).collect(),
            responses: self.responses.clone(),
        };
        (d, held)
    }
    /// The distinct values of a factor, sorted.
    pub fn levels(&self, k: usize) -> Vec<f64> {
        let mut l: Vec<f64> = self.rows.iter().map(|r| r[k]).collect();
        l.sort_by(|a, b| a.partial_cmp(b).unwrap());
        l.dedup_by(|a, b| (*a - *b).abs() <= 1e-12 * b.abs().max(1e-300));
        l
    }
    fn level_of(&self, k: usize, v: f64, levels: &[f64]) -> usize {
        levels.iter().position(|l| (v - l).abs() <= 1e-12 * l.abs().max(1e-300)).unwrap_or_else(|| {
            // Nearest, for values equal up to rounding.
            (0..levels.len()).min_by(|&a, &b| (levels[a] - v).abs().partial_cmp(&(levels[b] - v).abs()).unwrap()).unwrap_or(k * 0)
        })
    }
    /// The rows whose factor `k` equals `value` (relative tolerance 1e-6).
    pub fn subset(&self, k: usize, value: f64) -> Dataset {
        let keep: Vec<usize> = (0..self.rows.len()).filter(|&i| (self.rows[i][k] - value).abs() <= 1e-6 * value.abs().max(1e-300)).collect();
        Dataset {
            factors: self.factors.clone(),
            rows: keep.iter().map(|&i| self.rows[i].clone()).collect(),
            responses: self.responses.iter().map(|(n, v)| (n.clone(), keep.iter().map(|&i| v[i]).collect())).collect(),
        }
    }
}

/// Orthogonal polynomial contrasts for k levels: k - 1 columns, each scaled to max |c| = 1.
pub fn poly_contrasts(k: usize) -> Vec<Vec<f64>> {
    let mut basis: Vec<Vec<f64>> = vec![vec![1.0; k]];
    let x: Vec<f64> = (0..k).map(|i| i as f64 - (k as f64 - 1.0) / 2.0).collect();
    for p in 1..k {
        let mut v: Vec<f64> = x.iter().map(|xi| xi.powi(p as i32)).collect();
        for b in &basis {
            let dot: f64 = v.iter().zip(b).map(|(a, c)| a * c).sum::<f64>() / b.iter().map(|c| c * c).sum::<f64>();
            v.iter_mut().zip(b).for_each(|(a, c)| *a -= dot * c);
        }
        let m = v.iter().fold(0.0f64, |m, a| m.max(a.abs()));
        v.iter_mut().for_each(|a| {
            *a = (*a / m * 1e12).round() / 1e12;
        });
        basis.push(v);
    }
    basis.remove(0);
    basis
}

fn contrast_suffix(k: usize, p: usize) -> String {
    if k == 2 {
        String::new()
    } else {
        match p {
            0 => "[L]".into(),
            1 => "[Q]".into(),
            2 => "[C]".into(),
            _ => format!("[^{}]", p + 1),
        }
    }
}

/// One model term (a factor or a pair) and its contrast columns.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModelTerm {
    pub name: String,
    pub factors: Vec<usize>,
    /// Column names in the design matrix (without the constant).
    pub columns: Vec<String>,
}

/// The coded design matrix of the categorical model (constant first).
#[derive(Clone, Debug)]
pub struct CodedModel {
    pub terms: Vec<ModelTerm>,
    pub column_names: Vec<String>,
    pub x: DMatrix<f64>,
    /// Column ranges of each term in `x`.
    pub term_cols: Vec<Vec<usize>>,
}

/// Codes `data` into main effects plus (optionally) all two-factor interactions.
pub fn code_model(data: &Dataset, interactions: bool) -> Result<CodedModel> {
    let n = data.rows.len();
    let nf = data.factors.len();
    let mut cols: Vec<Vec<Vec<f64>>> = Vec::new(); // per factor: contrast columns over runs
    let mut suffixes: Vec<Vec<String>> = Vec::new();
    for k in 0..nf {
        let levels = data.levels(k);
        if levels.len() < 2 {
            return Err(CalibError::invalid(format!("factor `{}` takes a single value in the data; drop it from the analysis", data.factors[k])));
        }
        let c = poly_contrasts(levels.len());
        let idx: Vec<usize> = data.rows.iter().map(|r| data.level_of(k, r[k], &levels)).collect();
        cols.push(c.iter().map(|cc| idx.iter().map(|&i| cc[i]).collect()).collect());
        suffixes.push((0..c.len()).map(|p| contrast_suffix(levels.len(), p)).collect());
    }
    let mut terms = Vec::new();
    let mut columns: Vec<Vec<f64>> = vec![vec![1.0; n]];
    let mut names = vec!["const".to_string()];
    let mut term_cols = Vec::new();
    let mut push_term = |name: String, factors: Vec<usize>, new: Vec<(String, Vec<f64>)>, columns: &mut Vec<Vec<f64>>, names: &mut Vec<String>| {
        let start = columns.len();
        let mut cn = Vec::new();
        for (nm, c) in new {
            names.push(nm.clone());
            cn.push(nm);
            columns.push(c);
        }
        term_cols.push((start..columns.len()).collect());
        terms.push(ModelTerm { name, factors, columns: cn });
    };
    for k in 0..nf {
        let new = cols[k].iter().zip(&suffixes[k]).map(|(c, s)| (format!("{}{s}", data.factors[k]), c.clone())).collect();
        push_term(data.factors[k].clone(), vec![k], new, &mut columns, &mut names);
    }
    if interactions {
        for a in 0..nf {
            for b in a + 1..nf {
                let mut new = Vec::new();
                for (ca, sa) in cols[a].iter().zip(&suffixes[a]) {
                    for (cb, sb) in cols[b].iter().zip(&suffixes[b]) {
                        new.push((format!("{}{sa}*{}{sb}", data.factors[a], data.factors[b]), ca.iter().zip(cb).map(|(x, y)| x * y).collect()));
                    }
                }
                push_term(format!("{}*{}", data.factors[a], data.factors[b]), vec![a, b], new, &mut columns, &mut names);
            }
        }
    }
    let x = DMatrix::from_fn(n, columns.len(), |i, j| columns[j][i]);
    Ok(CodedModel { terms, column_names: names, x, term_cols })
}

/// The test of one term.
#[derive(Clone, Debug, Serialize)]
pub struct TermTest {
    pub name: String,
    pub df: usize,
    pub ss: f64,
    pub f: f64,
    pub p: f64,
    /// Holm-adjusted p over all terms (when requested).
    pub p_holm: Option<f64>,
    pub significant: bool,
}

/// A standardized effect (one contrast column): coefficient, standard error, t, p.
#[derive(Clone, Debug, Serialize)]
pub struct Effect {
    pub name: String,
    pub term: String,
    pub coef: f64,
    pub se: f64,
    pub t: f64,
    pub p: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Anova {
    pub response: String,
    pub n: usize,
    pub df_resid: usize,
    pub mse: f64,
    pub r2: f64,
    pub alpha: f64,
    /// The two-sided critical t at `alpha` (the Pareto chart's line).
    pub t_critical: f64,
    pub holm: bool,
    pub terms: Vec<TermTest>,
    /// Sorted by |t|, largest first (the Pareto chart).
    pub pareto: Vec<Effect>,
    #[serde(skip)]
    pub fit: Option<OlsFit>,
}

impl Anova {
    /// The names of the significant terms, in model order.
    pub fn selected(&self) -> Vec<String> {
        self.terms.iter().filter(|t| t.significant).map(|t| t.name.clone()).collect()
    }
    pub fn term(&self, name: &str) -> Option<&TermTest> {
        self.terms.iter().find(|t| t.name == name)
    }
}

#[derive(Clone, Copy, Debug)]
pub struct AnovaOptions {
    pub alpha: f64,
    pub holm: bool,
    pub interactions: bool,
}

impl Default for AnovaOptions {
    fn default() -> Self {
        AnovaOptions { alpha: 0.05, holm: false, interactions: true }
    }
}

/// The ANOVA of `response` on the categorical model of `data`.
pub fn anova(data: &Dataset, response: &str, opts: &AnovaOptions) -> Result<Anova> {
    let y = data.response(response)?.to_vec();
    if y.iter().any(|v| !v.is_finite()) {
        return Err(CalibError::invalid(format!("response `{response}` has non-finite values; drop failed cases before the analysis")));
    }
    let m = code_model(data, opts.interactions)?;
    let full = ols(&m.column_names, &m.x, &y, true)?;
    let mse = full.sigma2;
    let df = full.df_resid;
    let mut terms = Vec::new();
    for (t, cols) in m.terms.iter().zip(&m.term_cols) {
        let keep: Vec<usize> = (0..m.x.ncols()).filter(|c| !cols.contains(c)).collect();
        let xr = m.x.select_columns(keep.iter());
        let names: Vec<String> = keep.iter().map(|&c| m.column_names[c].clone()).collect();
        let red = ols(&names, &xr, &y, true)?;
        let ss = (red.rss - full.rss).max(0.0);
        let f = ss / cols.len() as f64 / mse;
        let p = crate::stats::f_sf(f, cols.len() as f64, df as f64);
        terms.push(TermTest { name: t.name.clone(), df: cols.len(), ss, f, p, p_holm: None, significant: false });
    }
    if opts.holm {
        let adj = holm(&terms.iter().map(|t| t.p).collect::<Vec<_>>());
        for (t, a) in terms.iter_mut().zip(adj) {
            t.p_holm = Some(a);
        }
    }
    for t in &mut terms {
        t.significant = t.p_holm.unwrap_or(t.p) < opts.alpha;
    }
    let mut pareto: Vec<Effect> = Vec::new();
    for (t, cols) in m.terms.iter().zip(&m.term_cols) {
        for &c in cols {
            pareto.push(Effect { name: m.column_names[c].clone(), term: t.name.clone(), coef: full.coef[c], se: full.se[c], t: full.t[c], p: full.p[c] });
        }
    }
    pareto.sort_by(|a, b| b.t.abs().partial_cmp(&a.t.abs()).unwrap());
    Ok(Anova {
        response: response.into(),
        n: y.len(),
        df_resid: df,
        mse,
        r2: full.r2,
        alpha: opts.alpha,
        t_critical: t_critical(opts.alpha, df as f64),
        holm: opts.holm,
        terms,
        pareto,
        fit: Some(full),
    })
}

/// Box-plot statistics of one group of values (see the module docs for the method).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BoxSummary {
    pub n: usize,
    pub min: f64,
    pub q1: f64,
    pub median: f64,
    pub q3: f64,
    pub max: f64,
    pub mean: f64,
    pub iqr: f64,
    /// q1 - 1.5 IQR, q3 + 1.5 IQR.
    pub inner_fences: (f64, f64),
    /// q1 - 3 IQR, q3 + 3 IQR.
    pub outer_fences: (f64, f64),
    /// The most extreme values within the inner fences.
    pub whiskers: (f64, f64),
    pub mild_outliers: Vec<f64>,
    pub extreme_outliers: Vec<f64>,
}

pub fn box_summary(values: &[f64]) -> Result<BoxSummary> {
    if values.is_empty() {
        return Err(CalibError::invalid("box plot of no values"));
    }
    let mut s = values.to_vec();
    s.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let (q1, median, q3) = (quantile_sorted(&s, 0.25), quantile_sorted(&s, 0.5), quantile_sorted(&s, 0.75));
    let iqr = q3 - q1;
    let inner = (q1 - 1.5 * iqr, q3 + 1.5 * iqr);
    let outer = (q1 - 3.0 * iqr, q3 + 3.0 * iqr);
    let inside: Vec<f64> = s.iter().copied().filter(|v| *v >= inner.0 && *v <= inner.1).collect();
    Ok(BoxSummary {
        n: s.len(),
        min: s[0],
        q1,
        median,
        q3,
        max: s[s.len() - 1],
        mean: mean(&s),
        iqr,
        inner_fences: inner,
        outer_fences: outer,
        whiskers: (inside.first().copied().unwrap_or(q1), inside.last().copied().unwrap_or(q3)),
        mild_outliers: s.iter().copied().filter(|v| (*v < inner.0 && *v >= outer.0) || (*v > inner.1 && *v <= outer.1)).collect(),
        extreme_outliers: s.iter().copied().filter(|v| *v < outer.0 || *v > outer.1).collect(),
    })
}

/// The main effect of one factor: the response's box statistics at each level.
#[derive(Clone, Debug, Serialize)]
pub struct MainEffect {
    pub factor: String,
    pub levels: Vec<f64>,
    pub boxes: Vec<BoxSummary>,
    pub values: Vec<Vec<f64>>,
}

pub fn main_effects(data: &Dataset, response: &str) -> Result<Vec<MainEffect>> {
    let y = data.response(response)?;
    (0..data.factors.len())
        .map(|k| {
            let levels = data.levels(k);
            let values: Vec<Vec<f64>> = levels
                .iter()
                .map(|l| data.rows.iter().zip(y).filter(|(r, _)| data.level_of(k, r[k], &levels) == data.level_of(k, *l, &levels)).map(|(_, v)| *v).collect())
                .collect();
            Ok(MainEffect { factor: data.factors[k].clone(), boxes: values.iter().map(|v| box_summary(v)).collect::<Result<_>>()?, levels, values })
        })
        .collect()
}

/// Mean response in each cell of two factors (rows: levels of `a`; columns: levels of `b`).
#[derive(Clone, Debug, Serialize)]
pub struct InteractionMeans {
    pub a: String,
    pub b: String,
    pub a_levels: Vec<f64>,
    pub b_levels: Vec<f64>,
    pub means: Vec<Vec<f64>>,
}

pub fn interaction_means(data: &Dataset, response: &str, a: usize, b: usize) -> Result<InteractionMeans> {
    let y = data.response(response)?;
    let (la, lb) = (data.levels(a), data.levels(b));
    let mut sum = vec![vec![0.0; lb.len()]; la.len()];
    let mut cnt = vec![vec![0usize; lb.len()]; la.len()];
    for (r, v) in data.rows.iter().zip(y) {
        let (i, j) = (data.level_of(a, r[a], &la), data.level_of(b, r[b], &lb));
        sum[i][j] += v;
        cnt[i][j] += 1;
    }
    let means = sum.iter().zip(&cnt).map(|(s, c)| s.iter().zip(c).map(|(s, c)| if *c > 0 { s / *c as f64 } else { f64::NAN }).collect()).collect();
    Ok(InteractionMeans { a: data.factors[a].clone(), b: data.factors[b].clone(), a_levels: la, b_levels: lb, means })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design::{full_factorial, Factor};

    pub fn thesis_data(y: impl Fn(&[f64]) -> f64) -> Dataset {
        let d = full_factorial(&[
            Factor::with_levels("psd", &[0.07, 0.13]),
            Factor::with_levels("sigma_star", &[0.70e-4, 3.47e-4, 6.94e-4]),
            Factor::with_levels("gamma_star", &[8.68e-7, 4.34e-6, 4.34e-5]),
            Factor::with_levels("mu", &[0.3, 0.5]),
        ])
        .unwrap();
        let rows: Vec<Vec<f64>> = d.cases.iter().map(|c| c.values.clone()).collect();
        let ys = rows.iter().map(|r| y(r)).collect();
        Dataset { factors: d.factor_names(), rows, responses: [("y".to_string(), ys)].into() }
    }

    #[test]
    fn contrasts_are_orthogonal() {
        assert_eq!(poly_contrasts(2), vec![vec![-1.0, 1.0]]);
        assert_eq!(poly_contrasts(3), vec![vec![-1.0, 0.0, 1.0], vec![0.5, -1.0, 0.5]]);
        let c = poly_contrasts(5);
        for i in 0..4 {
            assert!(c[i].iter().sum::<f64>().abs() < 1e-12);
            for j in 0..i {
                assert!(c[i].iter().zip(&c[j]).map(|(a, b)| a * b).sum::<f64>().abs() < 1e-9);
            }
        }
    }

    #[test]
    fn thesis_design_anova_has_16_residual_dof_and_t_2_120() {
        let data =
            thesis_data(|r| 20.0 + 30.0 * r[3] + (r[0] * 1e3).sin() + (r[1] * 1e4).cos() + r[2].sqrt() * 100.0 * (1.0 + r[3]) + (r[0] * r[1] * 1e7).sin());
        let a = anova(&data, "y", &AnovaOptions::default()).unwrap();
        assert_eq!(a.n, 36);
        assert_eq!(a.df_resid, 16);
        assert!((a.t_critical - 2.120).abs() < 5e-4, "{}", a.t_critical);
        assert_eq!(a.terms.len(), 10);
        assert_eq!(a.term("sigma_star").unwrap().df, 2);
        assert_eq!(a.term("sigma_star*gamma_star").unwrap().df, 4);
        assert_eq!(a.pareto.len(), 19);
        assert!(a.pareto.windows(2).all(|w| w[0].t.abs() >= w[1].t.abs()));
        assert!(a.term("mu").unwrap().significant);
    }

    #[test]
    fn box_fences_on_a_known_data_set() {
        // 1..9, 20, 40: type-7 quartiles 3.5, 6, 8.5; IQR 5; inner fences -4, 16; outer -11.5, 23.5.
        let mut v: Vec<f64> = (1..=9).map(|i| i as f64).collect();
        v.extend([20.0, 40.0]);
        let b = box_summary(&v).unwrap();
        assert_eq!((b.q1, b.median, b.q3, b.iqr), (3.5, 6.0, 8.5, 5.0));
        assert_eq!(b.inner_fences, (-4.0, 16.0));
        assert_eq!(b.outer_fences, (-11.5, 23.5));
        assert_eq!(b.mild_outliers, vec![20.0]);
        assert_eq!(b.extreme_outliers, vec![40.0]);
        assert_eq!(b.whiskers, (1.0, 9.0));
    }

    #[test]
    fn main_effects_and_interactions() {
        let data = thesis_data(|r| r[3] * 10.0 + if r[2] > 1e-5 { r[3] * 5.0 } else { 0.0 });
        let me = main_effects(&data, "y").unwrap();
        assert_eq!(me[3].levels, vec![0.3, 0.5]);
        assert!((me[3].boxes[0].mean - (3.0 + 0.5)).abs() < 1e-12);
        let im = interaction_means(&data, "y", 2, 3).unwrap();
        assert!((im.means[2][1] - 7.5).abs() < 1e-12 && (im.means[0][1] - 5.0).abs() < 1e-12);
        let e = anova(&data, "nope", &AnovaOptions::default()).unwrap_err().to_string();
        assert!(e.contains("unknown response `nope`") && e.contains("y"), "{e}");
    }
}
