//! # demcal-plot
//!
//! demcal's figures: axes with ticks and labels, scatter points, lines, box plots, horizontal
//! bars (Pareto charts), circles (Mohr circles), vertical and horizontal reference lines, text
//! and a legend, drawn with `plotters` and written side by side as SVG and PNG. Coordinates are
//! in data units; the chart maps them to pixels and clips what falls outside its ranges.
//!
//! Text is measured and (in the PNG) drawn with DejaVu Sans, shipped in `plot/fonts/` (Bitstream
//! Vera licence, `plot/fonts/LICENSE-DejaVu.txt`), so no system font library is needed.
//!
//! ```
//! use demcal_plot::{Plot, Style};
//! let mut p = Plot::new("title", "x", "y");
//! p.line(&[0.0, 1.0], &[0.0, 1.0], Style::color(0), Some("y = x"));
//! let svg = p.to_svg();
//! assert!(svg.starts_with("<svg"));
//! let png = p.to_png();
//! assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
//! ```

mod render;

use std::path::{Path, PathBuf};

/// A colour palette (colour-blind friendly, Okabe-Ito).
pub const PALETTE: [&str; 8] = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000"];

/// How an item is drawn.
#[derive(Clone, Debug, PartialEq)]
pub struct Style {
    /// `#rrggbb`, `#rgb` or one of black, white, gray (grey), red, green, blue, orange; anything
    /// else is drawn black.
    pub color: String,
    /// Stroke width in pixels.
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
    /// All data points (drawn as small dots beside the box when non-empty).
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

/// What a legend entry shows beside its label.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Sample {
    Line,
    Marker,
}

/// One chart.
#[derive(Clone, Debug)]
pub struct Plot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    /// Size in pixels of the SVG; the PNG has twice as many pixels each way.
    pub width: f64,
    pub height: f64,
    /// Keep one data unit the same length on both axes (Mohr circles).
    pub equal_aspect: bool,
    x_range: Option<(f64, f64)>,
    y_range: Option<(f64, f64)>,
    items: Vec<Item>,
    legend: Vec<(String, Style, Sample)>,
}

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
    fn add_legend(&mut self, label: Option<&str>, style: &Style, sample: Sample) {
        if let Some(l) = label {
            self.legend.push((l.to_string(), style.clone(), sample));
        }
    }
    pub fn line(&mut self, x: &[f64], y: &[f64], style: Style, label: Option<&str>) -> &mut Self {
        self.add_legend(label, &style, Sample::Line);
        self.items.push(Item::Line { x: x.to_vec(), y: y.to_vec(), style });
        self
    }
    pub fn scatter(&mut self, x: &[f64], y: &[f64], style: Style, label: Option<&str>) -> &mut Self {
        self.add_legend(label, &style, Sample::Marker);
        self.items.push(Item::Scatter { x: x.to_vec(), y: y.to_vec(), style });
        self
    }
    pub fn circle(&mut self, cx: f64, cy: f64, r: f64, style: Style, label: Option<&str>) -> &mut Self {
        self.add_legend(label, &style, Sample::Line);
        self.items.push(Item::Circle { cx, cy, r, style });
        self
    }
    pub fn vline(&mut self, x: f64, style: Style, label: Option<&str>) -> &mut Self {
        self.add_legend(label, &style, Sample::Line);
        self.items.push(Item::VLine { x, style });
        self
    }
    pub fn hline(&mut self, y: f64, style: Style, label: Option<&str>) -> &mut Self {
        self.add_legend(label, &style, Sample::Line);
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
    /// Text with its left end at (x, y) in data units.
    pub fn text(&mut self, x: f64, y: f64, text: &str) -> &mut Self {
        self.items.push(Item::Text { x, y, text: text.into() });
        self
    }

    /// The ranges the axes span: the ones set, else the data's with 4 % padding.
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
        let pad = |lo: f64, hi: f64| -> (f64, f64) {
            if !lo.is_finite() || !hi.is_finite() {
                (0.0, 1.0)
            } else {
                let d = 0.04 * (hi - lo);
                (lo - d, hi + d)
            }
        };
        let xr = self.x_range.unwrap_or_else(|| pad(x0, x1));
        let yr = self.y_range.unwrap_or_else(|| pad(y0, y1));
        (widen_degenerate(xr), widen_degenerate(yr))
    }

    /// The chart as an SVG document.
    pub fn to_svg(&self) -> String {
        Figure::from(self.clone()).to_svg()
    }

    /// The chart as a PNG image (twice the SVG's pixels each way).
    pub fn to_png(&self) -> Vec<u8> {
        Figure::from(self.clone()).to_png()
    }

    /// Writes `stem.svg` and `stem.png` atomically (see [`Figure::write`]).
    pub fn write(&self, stem: &Path) -> demcal_core::Result<()> {
        Figure::from(self.clone()).write(stem)
    }
}

/// A range of positive length: one of zero length (a single value) or reversed gets a margin.
fn widen_degenerate((lo, hi): (f64, f64)) -> (f64, f64) {
    if !lo.is_finite() || !hi.is_finite() {
        (0.0, 1.0)
    } else if hi - lo <= 1e-12 * lo.abs().max(hi.abs()).max(1e-300) {
        let d = if lo == 0.0 { 1.0 } else { lo.abs() * 0.1 };
        (lo.min(hi) - d, lo.max(hi) + d)
    } else {
        (lo, hi)
    }
}

/// One or more charts in a grid, `columns` wide, each in a cell the size of the largest chart:
/// what is written as one SVG and one PNG.
#[derive(Clone, Debug)]
pub struct Figure {
    pub plots: Vec<Plot>,
    pub columns: usize,
}

impl From<Plot> for Figure {
    fn from(plot: Plot) -> Self {
        Figure { plots: vec![plot], columns: 1 }
    }
}

impl Figure {
    /// Several charts side by side, `columns` to a row.
    pub fn grid(plots: Vec<Plot>, columns: usize) -> Self {
        Figure { plots, columns: columns.max(1) }
    }

    /// The figure as an SVG document.
    pub fn to_svg(&self) -> String {
        render::svg(self).unwrap_or_else(|e| panic!("drawing the SVG of '{}': {e}", self.name()))
    }

    /// The figure as a PNG image (RGB, twice the SVG's pixels each way).
    pub fn to_png(&self) -> Vec<u8> {
        render::png(self).unwrap_or_else(|e| panic!("drawing the PNG of '{}': {e}", self.name()))
    }

    /// Writes `stem.svg` and `stem.png` side by side, each atomically (a temporary file in the
    /// same folder, then a rename). A final `.svg` or `.png` on `stem` is dropped, so
    /// `dir/locus.svg` and `dir/locus` both give `dir/locus.svg` and `dir/locus.png`; any other
    /// dot stays part of the name (`front-2.5kPa` gives `front-2.5kPa.svg`).
    pub fn write(&self, stem: &Path) -> demcal_core::Result<()> {
        let [svg_path, png_path] = figure_paths(stem);
        let svg = render::svg(self).map_err(|e| render_error(&svg_path, e))?;
        demcal_core::io::write_atomic(&svg_path, svg.as_bytes())?;
        let png = render::png(self).map_err(|e| render_error(&png_path, e))?;
        demcal_core::io::write_atomic(&png_path, &png)
    }

    /// Title of the first chart, for messages.
    fn name(&self) -> &str {
        self.plots.first().map(|p| p.title.as_str()).unwrap_or("empty figure")
    }
}

fn render_error(path: &Path, e: String) -> demcal_core::CoreError {
    demcal_core::CoreError::io(format!("drawing {}", path.display()), std::io::Error::other(e))
}

/// The SVG and PNG paths [`Figure::write`] writes for `stem`.
pub fn figure_paths(stem: &Path) -> [PathBuf; 2] {
    let name = stem.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let base = name.strip_suffix(".svg").or_else(|| name.strip_suffix(".png")).unwrap_or(&name).to_string();
    [stem.with_file_name(format!("{base}.svg")), stem.with_file_name(format!("{base}.png"))]
}

/// Several charts side by side in a grid, as one SVG.
pub fn grid_svg(plots: &[Plot], columns: usize) -> String {
    Figure::grid(plots.to_vec(), columns).to_svg()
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

/// A tick label: at most four decimals without trailing zeros, scientific outside [1e-3, 1e5).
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

#[cfg(test)]
mod tests;
