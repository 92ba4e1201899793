use demcal_plot::*;
use std::path::Path;
fn main() {
    let mut p = Plot::new("a<b & c: sample figure", "sigma (kPa)", "tau (kPa)");
    let x: Vec<f64> = (0..50).map(|i| i as f64 * 0.1).collect();
    let y: Vec<f64> = x.iter().map(|v| v * v).collect();
    p.line(&x, &y, Style::color(0), Some("y = x^2"));
    p.scatter(&[1.0, 2.0], &[3.0, 4.0], Style::color(1), Some("pts"));
    p.circle(2.0, 5.0, 1.0, Style::color(2), Some("circle"));
    p.vline(2.12, Style::named("red").dashed(), Some("t crit"));
    p.text(0.5, 20.0, "note");
    p.write(Path::new("/tmp/plotsamples/sample")).unwrap();
    let boxes: Vec<BoxStats> = (0..3)
        .map(|i| {
            let b = i as f64;
            BoxStats {
                label: format!("{}", 0.5 + b),
                q1: b + 1.0,
                median: b + 1.5,
                q3: b + 2.0,
                whisker_lo: b + 0.5,
                whisker_hi: b + 2.8,
                mean: Some(b + 1.6),
                outliers: vec![b + 4.0],
                points: vec![b + 0.5, b + 1.2, b + 1.8, b + 2.8],
            }
        })
        .collect();
    let mut a = Plot::new("phi_inc_deg by gamma", "gamma", "phi_inc_deg");
    a.width = 360.0;
    a.height = 300.0;
    a.boxes(boxes, Style::color(0));
    let mut b = Plot::new("Pareto of standardized effects: phi", "|t| (standardized effect)", "");
    b.height = 60.0 + 22.0 * 4.0;
    b.bars(&["phi_inc x gamma".into(), "E".into(), "mu_r".into(), "gamma x E x mu_r".into()], &[3.0, 2.4, 1.0, 0.3], Style::color(0));
    b.vline(2.12, Style::named("red").dashed(), Some("t crit = 2.120 (8 dof)"));
    Figure::grid(vec![a.clone(), a.clone(), a], 2).write(Path::new("/tmp/plotsamples/boxes")).unwrap();
    b.write(Path::new("/tmp/plotsamples/pareto")).unwrap();
}
