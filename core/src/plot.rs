//! A small dependency-free SVG plot writer: axes with ticks and labels, scatter points, lines,
//! box plots, horizontal bars (Pareto charts), circles (Mohr circles), vertical reference lines
//! and a legend. Coordinates are in data units; the plot maps them to pixels.
//!
//! ```
//! use demcal_core::plot::{Plot, Style};
//! let mut p = Plot::new("title", "x", "y");
//! p.line(&[0.0, 1.0], &[0.0, 1.0], Style::color(0), Some("y = x"));
//! let svg = p.to_svg();
//! assert!(svg.starts_with("<svg"));
//! ```

use std::fmt::Write as _;
use std::path::Path;

/// A colour palette (colour-blind friendly, Okabe-Ito).
pub const PALETTE: [&str; 8] = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000"];

/// How an item is drawn.
#[derive(Clone, Debug, PartialEq)]
pub struct Style {
    pub color: String,
    pub width: f64,
    pub dashed: bool,
    /// Marker radius in pixels for scatter points.
    pub radius: f64,
}

impl Style {
    /// The `i`-th palette colour, solid, 1.5 px wide.
    pub fn color(i: usize) -> Self {
        Style { color: PALETTE[i % PALETTE.len()].to_string(), width: 1.5, dashed: false, radius: 3.0 }
    }
    pub fn named(color: &str) -> Self {
        Style { color: color.to_string(), width: 1.5, dashed: false, radius: 3.0 }
    }
    pub fn dashed(mut self) -> Self {
        self.dashed = true;
        self
    }
}

/// Five-number summary and outliers of one box.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxStats {
    pub label: String,
    pub q1: f64,
    pub median: f64,
    pub q3: f64,
    /// Whisker ends (the most extreme data within the 1.5 IQR fences).
    pub whisker_lo: f64,
    pub whisker_hi: f64,
    pub mean: Option<f64>,
    /// Points outside the whiskers.
    pub outliers: Vec<f64>,
    /// All data points (drawn jittered-free as small dots when non-empty).
    pub points: Vec<f64>,
}

#[derive(Clone, Debug)]
enum Item {
    Line { x: Vec<f64>, y: Vec<f64>, style: Style },
    Scatter { x: Vec<f64>, y: Vec<f64>, style: Style },
    Circle { cx: f64, cy: f64, r: f64, style: Style },
    VLine { x: f64, style: Style },
    HLine { y: f64, style: Style },
    Boxes { boxes: Vec<BoxStats>, style: Style },
    Bars { labels: Vec<String>, values: Vec<f64>, style: Style },
    Text { x: f64, y: f64, text: String },
}

/// One chart.
#[derive(Clone, Debug)]
pub struct Plot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub width: f64,
    pub height: f64,
    /// Keep one data unit the same length on both axes (Mohr circles).
    pub equal_aspect: bool,
    x_range: Option<(f64, f64)>,
    y_range: Option<(f64, f64)>,
    items: Vec<Item>,
    legend: Vec<(String, Style)>,
}

const MARGIN_L: f64 = 70.0;
const MARGIN_R: f64 = 20.0;
const MARGIN_T: f64 = 36.0;
const MARGIN_B: f64 = 52.0;

impl Plot {
    pub fn new(title: &str, x_label: &str, y_label: &str) -> Self {
        Plot {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            width: 640.0,
            height: 440.0,
            equal_aspect: false,
            x_range: None,
            y_range: None,
            items: Vec::new(),
            legend: Vec::new(),
        }
    }
    pub fn x_range(&mut self, lo: f64, hi: f64) -> &mut Self {
        self.x_range = Some((lo, hi));
        self
    }
    pub fn y_range(&mut self, lo: f64, hi: f64) -> &mut Self {
        self.y_range = Some((lo, hi));
        self
    }
    fn add_legend(&mut self, label: Option<&str>, style: &Style) {
        if let Some(l) = label {
            self.legend.push((l.to_string(), style.clone()));
        }
    }
    pub fn line(&mut self, x: &[f64], y: &[f64], style: Style, label: Option<&str>) -> &mut Self {
        self.add_legend(label, &style);
        self.items.push(Item::Line { x: x.to_vec(), y: y.to_vec(), style });
        self
    }
    pub fn scatter(&mut self, x: &[f64], y: &[f64], style: Style, label: Option<&str>) -> &mut Self {
        self.add_legend(label, &style);
        self.items.push(Item::Scatter { x: x.to_vec(), y: y.to_vec(), style });
        self
    }
    pub fn circle(&mut self, cx: f64, cy: f64, r: f64, style: Style, label: Option<&str>) -> &mut Self {
        self.add_legend(label, &style);
        self.items.push(Item::Circle { cx, cy, r, style });
        self
    }
    pub fn vline(&mut self, x: f64, style: Style, label: Option<&str>) -> &mut Self {
        self.add_legend(label, &style);
        self.items.push(Item::VLine { x, style });
        self
    }
    pub fn hline(&mut self, y: f64, style: Style, label: Option<&str>) -> &mut Self {
        self.add_legend(label, &style);
        self.items.push(Item::HLine { y, style });
        self
    }
    /// Box plots at x = 0, 1, 2, ... labelled by `BoxStats::label`.
    pub fn boxes(&mut self, boxes: Vec<BoxStats>, style: Style) -> &mut Self {
        self.items.push(Item::Boxes { boxes, style });
        self
    }
    /// Horizontal bars, first label at the top (Pareto chart); x is the value.
    pub fn bars(&mut self, labels: &[String], values: &[f64], style: Style) -> &mut Self {
        self.items.push(Item::Bars { labels: labels.to_vec(), values: values.to_vec(), style });
        self
    }
    pub fn text(&mut self, x: f64, y: f64, text: &str) -> &mut Self {
        self.items.push(Item::Text { x, y, text: text.into() });
        self
    }

    fn data_bounds(&self) -> ((f64, f64), (f64, f64)) {
        let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        let ex = |v: f64, lo: &mut f64, hi: &mut f64| {
            if v.is_finite() {
                *lo = lo.min(v);
                *hi = hi.max(v);
            }
        };
        for it in &self.items {
            match it {
                Item::Line { x, y, .. } | Item::Scatter { x, y, .. } => {
                    x.iter().for_each(|&v| ex(v, &mut x0, &mut x1));
                    y.iter().for_each(|&v| ex(v, &mut y0, &mut y1));
                }
                Item::Circle { cx, cy, r, .. } => {
                    ex(cx - r, &mut x0, &mut x1);
                    ex(cx + r, &mut x0, &mut x1);
                    ex(cy - r, &mut y0, &mut y1);
                    ex(cy + r, &mut y0, &mut y1);
                }
                Item::VLine { x, .. } => ex(*x, &mut x0, &mut x1),
                Item::HLine { y, .. } => ex(*y, &mut y0, &mut y1),
                Item::Text { x, y, .. } => {
                    ex(*x, &mut x0, &mut x1);
                    ex(*y, &mut y0, &mut y1);
                }
                Item::Boxes { boxes, .. } => {
                    ex(-0.5, &mut x0, &mut x1);
                    ex(boxes.len() as f64 - 0.5, &mut x0, &mut x1);
                    for b in boxes {
                        for v in [b.whisker_lo, b.whisker_hi, b.q1, b.q3].iter().chain(b.outliers.iter()).chain(b.points.iter()) {
                            ex(*v, &mut y0, &mut y1);
                        }
                    }
                }
                Item::Bars { labels, values, .. } => {
                    ex(0.0, &mut x0, &mut x1);
                    values.iter().for_each(|&v| ex(v, &mut x0, &mut x1));
                    ex(-0.5, &mut y0, &mut y1);
                    ex(labels.len() as f64 - 0.5, &mut y0, &mut y1);
                }
            }
        }
        let fix = |lo: f64, hi: f64| -> (f64, f64) {
            if !lo.is_finite() || !hi.is_finite() {
                (0.0, 1.0)
            } else if hi - lo <= 1e-300 * lo.abs().max(1.0) {
                let d = if lo == 0.0 { 1.0 } else { lo.abs() * 0.1 };
                (lo - d, hi + d)
            } else {
                let pad = 0.04 * (hi - lo);
                (lo - pad, hi + pad)
            }
        };
        let xr = self.x_range.unwrap_or_else(|| fix(x0, x1));
        let yr = self.y_range.unwrap_or_else(|| fix(y0, y1));
        (xr, yr)
    }

    /// The chart as an SVG document.
    pub fn to_svg(&self) -> String {
        let ((mut x0, mut x1), (mut y0, mut y1)) = self.data_bounds();
        let has_bars = self.items.iter().any(|i| matches!(i, Item::Bars { .. }));
        let has_boxes = self.items.iter().any(|i| matches!(i, Item::Boxes { .. }));
        let margin_l = if has_bars { 210.0 } else { MARGIN_L };
        let pw = self.width - margin_l - MARGIN_R;
        let ph = self.height - MARGIN_T - MARGIN_B;
        if self.equal_aspect {
            let sx = (x1 - x0) / pw;
            let sy = (y1 - y0) / ph;
            if sx > sy {
                let c = 0.5 * (y0 + y1);
                y0 = c - 0.5 * sx * ph;
                y1 = c + 0.5 * sx * ph;
            } else {
                let c = 0.5 * (x0 + x1);
                x0 = c - 0.5 * sy * pw;
                x1 = c + 0.5 * sy * pw;
            }
        }
        let px = |x: f64| margin_l + (x - x0) / (x1 - x0) * pw;
        let py = |y: f64| MARGIN_T + (1.0 - (y - y0) / (y1 - y0)) * ph;
        let mut s = String::new();
        let _ = write!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12">
<rect width="100%" height="100%" fill="white"/>
<text x="{tx}" y="20" text-anchor="middle" font-size="14">{title}</text>
"#,
            w = self.width,
            h = self.height,
            tx = self.width / 2.0,
            title = esc(&self.title)
        );
        // Frame.
        let _ = writeln!(s, r#"<rect x="{margin_l}" y="{MARGIN_T}" width="{pw}" height="{ph}" fill="none" stroke="black"/>"#);
        // Ticks.
        let box_labels: Vec<String> = self
            .items
            .iter()
            .find_map(|i| if let Item::Boxes { boxes, .. } = i { Some(boxes.iter().map(|b| b.label.clone()).collect()) } else { None })
            .unwrap_or_default();
        if has_boxes {
            for (i, l) in box_labels.iter().enumerate() {
                let x = px(i as f64);
                let _ = writeln!(s, r#"<text x="{x:.1}" y="{:.1}" text-anchor="middle">{}</text>"#, MARGIN_T + ph + 16.0, esc(l));
            }
        } else {
            for t in ticks(x0, x1) {
                let x = px(t);
                let _ = writeln!(s, r#"<line x1="{x:.1}" y1="{:.1}" x2="{x:.1}" y2="{:.1}" stroke="black"/>"#, MARGIN_T + ph, MARGIN_T + ph + 5.0);
                let _ = writeln!(s, r#"<text x="{x:.1}" y="{:.1}" text-anchor="middle">{}</text>"#, MARGIN_T + ph + 18.0, fmt_tick(t));
            }
        }
        let bar_labels: Vec<String> =
            self.items.iter().find_map(|i| if let Item::Bars { labels, .. } = i { Some(labels.clone()) } else { None }).unwrap_or_default();
        if has_bars {
            let n = bar_labels.len();
            for (i, l) in bar_labels.iter().enumerate() {
                let y = py((n - 1 - i) as f64);
                let _ = writeln!(s, r#"<text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"#, margin_l - 6.0, y + 4.0, esc(l));
            }
        } else {
            for t in ticks(y0, y1) {
                let y = py(t);
                let _ = writeln!(s, r#"<line x1="{:.1}" y1="{y:.1}" x2="{margin_l}" y2="{y:.1}" stroke="black"/>"#, margin_l - 5.0);
                let _ = writeln!(s, r#"<text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"#, margin_l - 8.0, y + 4.0, fmt_tick(t));
            }
        }
        let _ = writeln!(s, r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#, margin_l + pw / 2.0, self.height - 12.0, esc(&self.x_label));
        let _ = writeln!(
            s,
            r#"<text x="16" y="{:.1}" text-anchor="middle" transform="rotate(-90 16 {:.1})">{}</text>"#,
            MARGIN_T + ph / 2.0,
            MARGIN_T + ph / 2.0,
            esc(&self.y_label)
        );
        // A unique clip id: several charts may share one document (grid_svg).
        static CLIP_ID: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let clip = CLIP_ID.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let _ = writeln!(
            s,
            r#"<clipPath id="plotarea{clip}"><rect x="{margin_l}" y="{MARGIN_T}" width="{pw}" height="{ph}"/></clipPath><g clip-path="url(#plotarea{clip})">"#
        );
        let stroke = |st: &Style| format!(r#"stroke="{}" stroke-width="{}"{}"#, st.color, st.width, if st.dashed { r#" stroke-dasharray="6,4""# } else { "" });
        for it in &self.items {
            match it {
                Item::Line { x, y, style } => {
                    let pts: Vec<String> =
                        x.iter().zip(y).filter(|(a, b)| a.is_finite() && b.is_finite()).map(|(&a, &b)| format!("{:.2},{:.2}", px(a), py(b))).collect();
                    let _ = writeln!(s, r#"<polyline points="{}" fill="none" {}/>"#, pts.join(" "), stroke(style));
                }
                Item::Scatter { x, y, style } => {
                    for (&a, &b) in x.iter().zip(y) {
                        if a.is_finite() && b.is_finite() {
                            let _ = writeln!(s, r#"<circle cx="{:.2}" cy="{:.2}" r="{}" fill="{}"/>"#, px(a), py(b), style.radius, style.color);
                        }
                    }
                }
                Item::Circle { cx, cy, r, style } => {
                    let rx = (px(cx + r) - px(*cx)).abs();
                    let ry = (py(cy + r) - py(*cy)).abs();
                    let _ = writeln!(s, r#"<ellipse cx="{:.2}" cy="{:.2}" rx="{rx:.2}" ry="{ry:.2}" fill="none" {}/>"#, px(*cx), py(*cy), stroke(style));
                }
                Item::VLine { x, style } => {
                    let _ = writeln!(s, r#"<line x1="{0:.2}" y1="{MARGIN_T}" x2="{0:.2}" y2="{1:.2}" {2}/>"#, px(*x), MARGIN_T + ph, stroke(style));
                }
                Item::HLine { y, style } => {
                    let _ = writeln!(s, r#"<line x1="{margin_l}" y1="{0:.2}" x2="{1:.2}" y2="{0:.2}" {2}/>"#, py(*y), margin_l + pw, stroke(style));
                }
                Item::Text { x, y, text } => {
                    let _ = writeln!(s, r#"<text x="{:.2}" y="{:.2}">{}</text>"#, px(*x), py(*y), esc(text));
                }
                Item::Boxes { boxes, style } => {
                    let half = 0.25 * pw / boxes.len().max(1) as f64;
                    for (i, b) in boxes.iter().enumerate() {
                        let cx = px(i as f64);
                        let st = stroke(style);
                        let _ = writeln!(
                            s,
                            r#"<rect x="{:.2}" y="{:.2}" width="{:.2}" height="{:.2}" fill="{}" fill-opacity="0.2" {st}/>"#,
                            cx - half,
                            py(b.q3),
                            2.0 * half,
                            (py(b.q1) - py(b.q3)).max(0.5),
                            style.color
                        );
                        let _ = writeln!(s, r#"<line x1="{:.2}" y1="{2:.2}" x2="{:.2}" y2="{2:.2}" {st}/>"#, cx - half, cx + half, py(b.median));
                        let _ = writeln!(s, r#"<line x1="{cx:.2}" y1="{:.2}" x2="{cx:.2}" y2="{:.2}" {st}/>"#, py(b.q3), py(b.whisker_hi));
                        let _ = writeln!(s, r#"<line x1="{cx:.2}" y1="{:.2}" x2="{cx:.2}" y2="{:.2}" {st}/>"#, py(b.q1), py(b.whisker_lo));
                        for w in [b.whisker_lo, b.whisker_hi] {
                            let _ = writeln!(s, r#"<line x1="{:.2}" y1="{2:.2}" x2="{:.2}" y2="{2:.2}" {st}/>"#, cx - half / 2.0, cx + half / 2.0, py(w));
                        }
                        for &p in &b.points {
                            let _ = writeln!(s, r#"<circle cx="{:.2}" cy="{:.2}" r="2" fill="gray" fill-opacity="0.6"/>"#, cx + half * 1.3, py(p));
                        }
                        for &o in &b.outliers {
                            let _ = writeln!(s, r#"<circle cx="{cx:.2}" cy="{:.2}" r="3.5" fill="none" stroke="black"/>"#, py(o));
                        }
                        if let Some(m) = b.mean {
                            let (mx, my) = (cx, py(m));
                            let _ = writeln!(
                                s,
                                r#"<path d="M{:.2},{:.2}L{:.2},{:.2}M{:.2},{:.2}L{:.2},{:.2}" stroke="black"/>"#,
                                mx - 4.0,
                                my - 4.0,
                                mx + 4.0,
                                my + 4.0,
                                mx - 4.0,
                                my + 4.0,
                                mx + 4.0,
                                my - 4.0
                            );
                        }
                    }
                }
                Item::Bars { labels, values, style } => {
                    let n = labels.len();
                    let h = 0.35 * ph / n.max(1) as f64;
                    for (i, v) in values.iter().enumerate() {
                        let yc = py((n - 1 - i) as f64);
                        let (a, b) = (px(0.0), px(*v));
                        let _ = writeln!(
                            s,
                            r#"<rect x="{:.2}" y="{:.2}" width="{:.2}" height="{:.2}" fill="{}"/>"#,
                            a.min(b),
                            yc - h,
                            (b - a).abs(),
                            2.0 * h,
                            style.color
                        );
                    }
                }
            }
        }
        s.push_str("</g>\n");
        if !self.legend.is_empty() {
            let lx = margin_l + pw - 170.0;
            let mut ly = MARGIN_T + 10.0;
            let _ = writeln!(
                s,
                r#"<rect x="{:.1}" y="{:.1}" width="165" height="{:.1}" fill="white" fill-opacity="0.85" stroke="gray"/>"#,
                lx - 5.0,
                ly - 6.0,
                18.0 * self.legend.len() as f64 + 4.0
            );
            for (label, st) in &self.legend {
                let _ = writeln!(s, r#"<line x1="{lx:.1}" y1="{0:.1}" x2="{1:.1}" y2="{0:.1}" {2}/>"#, ly + 4.0, lx + 20.0, stroke(st));
                let _ = writeln!(s, r#"<text x="{:.1}" y="{:.1}">{}</text>"#, lx + 26.0, ly + 8.0, esc(label));
                ly += 18.0;
            }
        }
        s.push_str("</svg>\n");
        s
    }

    /// Writes the SVG to `path` (atomically: a temp file in the same folder, then rename).
    pub fn save(&self, path: &Path) -> std::io::Result<()> {
        let tmp = path.with_extension("svg.tmp");
        std::fs::write(&tmp, self.to_svg())?;
        std::fs::rename(&tmp, path)
    }
}

/// Several charts side by side in a grid, as one SVG.
pub fn grid_svg(plots: &[Plot], columns: usize) -> String {
    let columns = columns.max(1);
    let w = plots.iter().map(|p| p.width).fold(0.0, f64::max);
    let h = plots.iter().map(|p| p.height).fold(0.0, f64::max);
    let rows = plots.len().div_ceil(columns);
    let mut s = format!(r#"<svg xmlns="http://www.w3.org/2000/svg" width="{}" height="{}">"#, w * columns.min(plots.len().max(1)) as f64, h * rows as f64);
    for (i, p) in plots.iter().enumerate() {
        let (c, r) = (i % columns, i / columns);
        let inner = p.to_svg();
        let _ = write!(s, r#"<g transform="translate({},{})">{}</g>"#, c as f64 * w, r as f64 * h, inner);
    }
    s.push_str("</svg>\n");
    s
}

/// "Nice" tick positions (1, 2, 5 x 10^k steps) covering [lo, hi].
pub fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    if !(hi > lo) || !lo.is_finite() || !hi.is_finite() {
        return vec![];
    }
    let raw = (hi - lo) / 6.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * mag).find(|s| *s >= raw).unwrap_or(10.0 * mag);
    let (k0, k1) = ((lo / step - 1e-9).ceil() as i64, (hi / step + 1e-9).floor() as i64);
    (k0..=k1).map(|k| k as f64 * step).collect()
}

fn fmt_tick(t: f64) -> String {
    let a = t.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        format!("{t:.2e}")
    } else {
        let s = format!("{t:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.').to_string();
        if s == "-0" {
            "0".into()
        } else {
            s
        }
    }
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_nice_and_cover_the_range() {
        let t = ticks(0.0, 1.0);
        assert_eq!(t.len(), 6);
        assert!(t.iter().zip([0.0, 0.2, 0.4, 0.6, 0.8, 1.0]).all(|(a, b)| (a - b).abs() < 1e-12), "{t:?}");
        let t = ticks(-3.0, 17.0);
        assert!(t.first().unwrap() >= &-3.0 && t.last().unwrap() <= &17.0 && t.len() >= 4);
    }

    #[test]
    fn svg_contains_every_item() {
        let mut p = Plot::new("a<b", "x", "y");
        p.scatter(&[1.0, 2.0], &[3.0, 4.0], Style::color(1), Some("pts"));
        p.circle(0.0, 0.0, 1.0, Style::color(2), None);
        p.bars(&["t1".into(), "t2".into()], &[3.0, 1.0], Style::color(0));
        p.vline(2.12, Style::named("red").dashed(), Some("t crit"));
        let s = p.to_svg();
        assert_eq!(s.matches("<circle").count(), 2);
        assert!(s.contains("<ellipse") && s.contains("a&lt;b") && s.contains("t crit") && s.contains("stroke-dasharray"));
    }
}
