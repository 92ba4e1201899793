//! Charts of the analyses (via `demcal_plot`, written as SVG and PNG): main effects as box plots, two-factor
//! interaction lines, the Pareto of standardized effects with its critical line, the Pareto
//! front of a calibration, and a calibrated value over sigma_end.

use crate::calibrate::Calibration;
use crate::factorial::{interaction_means, Anova, Dataset, MainEffect};
use demcal_plot::{BoxStats, Figure, Plot, Style};

fn fmt_level(v: f64) -> String {
    if v != 0.0 && (v.abs() < 1e-2 || v.abs() >= 1e4) {
        format!("{v:.2e}")
    } else {
        format!("{v}")
    }
}

/// Figure 6.3 / 6.5 / 6.7: one box plot per factor (mean as x, outliers as circles).
pub fn main_effects_svg(effects: &[MainEffect], response: &str) -> Figure {
    let plots: Vec<Plot> = effects
        .iter()
        .map(|e| {
            let mut p = Plot::new(&format!("{response} by {}", e.factor), &e.factor, response);
            p.width = 360.0;
            p.height = 300.0;
            let boxes = e
                .boxes
                .iter()
                .zip(&e.levels)
                .zip(&e.values)
                .map(|((b, l), v)| BoxStats {
                    label: fmt_level(*l),
                    q1: b.q1,
                    median: b.median,
                    q3: b.q3,
                    whisker_lo: b.whiskers.0,
                    whisker_hi: b.whiskers.1,
                    mean: Some(b.mean),
                    outliers: b.mild_outliers.iter().chain(&b.extreme_outliers).copied().collect(),
                    points: v.clone(),
                })
                .collect();
            p.boxes(boxes, Style::color(0));
            p
        })
        .collect();
    Figure::grid(plots, 2)
}

/// Figure 6.2: mean response over the levels of one factor, a line per level of the other.
pub fn interactions_svg(data: &Dataset, response: &str) -> Figure {
    let mut plots = Vec::new();
    for a in 0..data.factors.len() {
        for b in a + 1..data.factors.len() {
            let Ok(im) = interaction_means(data, response, a, b) else {
                continue;
            };
            let mut p = Plot::new(&format!("{} x {}", im.a, im.b), &format!("{} (level)", im.a), response);
            p.width = 360.0;
            p.height = 300.0;
            let xs: Vec<f64> = (0..im.a_levels.len()).map(|i| i as f64).collect();
            for (j, lv) in im.b_levels.iter().enumerate() {
                let ys: Vec<f64> = (0..im.a_levels.len()).map(|i| im.means[i][j]).collect();
                p.line(&xs, &ys, Style::color(j), Some(&format!("{} = {}", im.b, fmt_level(*lv))));
                p.scatter(&xs, &ys, Style::color(j), None);
            }
            plots.push(p);
        }
    }
    Figure::grid(plots, 3)
}

/// Figure 6.4 / 6.6 / 6.8: |t| of every effect, largest first, with the critical line.
pub fn pareto_svg(anova: &Anova) -> Figure {
    let mut p = Plot::new(&format!("Pareto of standardized effects: {}", anova.response), "|t| (standardized effect)", "");
    p.height = 60.0 + 22.0 * anova.pareto.len() as f64;
    let labels: Vec<String> = anova.pareto.iter().map(|e| e.name.clone()).collect();
    let values: Vec<f64> = anova.pareto.iter().map(|e| e.t.abs()).collect();
    p.bars(&labels, &values, Style::color(0));
    p.vline(anova.t_critical, Style::named("red").dashed(), Some(&format!("t crit = {:.3} ({} dof)", anova.t_critical, anova.df_resid)));
    p.into()
}

/// The calibration's Pareto front (Eq. 6.5 against Eq. 6.6) and its solutions.
pub fn calibration_front_svg(c: &Calibration, title: &str, names: &[String]) -> Figure {
    let (x_name, y_name) = (names.first().cloned().unwrap_or_default(), names.get(1).cloned().unwrap_or_default());
    let mut p = Plot::new(title, &format!("relative error of {x_name} (%)"), &format!("relative error of {y_name} (%)"));
    let fx: Vec<f64> = c.pareto.iter().map(|s| 100.0 * s.errors[0]).collect();
    let fy: Vec<f64> = c.pareto.iter().map(|s| 100.0 * s.errors.get(1).copied().unwrap_or(0.0)).collect();
    p.scatter(&fx, &fy, Style::color(0), Some("NSGA-II front"));
    let sx: Vec<f64> = c.solutions.iter().map(|s| 100.0 * s.errors[0]).collect();
    let sy: Vec<f64> = c.solutions.iter().map(|s| 100.0 * s.errors.get(1).copied().unwrap_or(0.0)).collect();
    p.scatter(&sx, &sy, Style { radius: 5.0, ..Style::color(1) }, Some("polished solutions"));
    p.into()
}

/// A calibrated value against sigma_end (kPa), with its interpolation lines.
pub fn over_sigma_svg(name: &str, points: &[(f64, f64)]) -> Figure {
    let mut p = Plot::new(&format!("calibrated {name} over sigma_end"), "sigma_end (kPa)", name);
    let x: Vec<f64> = points.iter().map(|p| p.0).collect();
    let y: Vec<f64> = points.iter().map(|p| p.1).collect();
    p.line(&x, &y, Style::color(0), Some("linear interpolation"));
    p.scatter(&x, &y, Style::color(1), Some("calibrated"));
    p.into()
}
