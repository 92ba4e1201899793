//! Drawing a [`Figure`] with plotters onto its SVG and bitmap backends.
//!
//! Both outputs are the same drawing at [`SCALE`] pixels per chart pixel: the PNG has that
//! many pixels, the SVG keeps the chart's size in its `width`/`height` and the finer grid in its
//! `viewBox` (plotters places everything on whole pixels). Whatever falls outside a chart's
//! ranges is clipped here, as plotters draws elements where their coordinates map.

use crate::{fmt_tick, ticks, Figure, Item, Plot, Sample, Style};
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint};
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::fmt::Display;

/// Output pixels per chart pixel.
const SCALE: f64 = 2.0;
/// Text size in plotters' units (the SVG's font-size is this / 1.24, 12 px).
const FONT_SIZE: f64 = 14.9;
const TITLE_SIZE: f64 = 17.4;
/// The family every text is drawn in; the one font registered under it.
const FAMILY: &str = "sans-serif";
static DEJAVU_SANS: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");
/// Light grid lines at the ticks.
const GRID: RGBColor = RGBColor(226, 226, 226);

fn err<E: Display>(e: E) -> String {
    e.to_string()
}

/// Registers the embedded font once (plotters' `ab_glyph` font table is global).
fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if plotters::style::register_font(FAMILY, FontStyle::Normal, DEJAVU_SANS).is_err() {
            panic!("the embedded DejaVu Sans does not parse as a font");
        }
    });
}

/// Cell size (chart pixels), columns and rows of the figure's grid.
fn layout(fig: &Figure) -> ((f64, f64), usize, usize) {
    let w = fig.plots.iter().map(|p| p.width).fold(0.0, f64::max);
    let h = fig.plots.iter().map(|p| p.height).fold(0.0, f64::max);
    let (w, h) = if fig.plots.is_empty() { (360.0, 120.0) } else { (w.max(16.0), h.max(16.0)) };
    let columns = fig.columns.max(1).min(fig.plots.len().max(1));
    let rows = fig.plots.len().div_ceil(columns).max(1);
    ((w, h), columns, rows)
}

fn pixel_size(fig: &Figure) -> (u32, u32) {
    let ((w, h), c, r) = layout(fig);
    ((w * c as f64 * SCALE).round() as u32, (h * r as f64 * SCALE).round() as u32)
}

pub(crate) fn svg(fig: &Figure) -> Result<String, String> {
    register_font();
    let (w, h) = pixel_size(fig);
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, (w, h)).into_drawing_area();
        draw_figure(fig, &root)?;
        root.present().map_err(err)?;
    }
    // The document's size is the chart's; the drawing's finer grid stays in the viewBox.
    let ((cw, ch), c, r) = layout(fig);
    Ok(s.replacen(&format!(r#"width="{w}" height="{h}""#), &format!(r#"width="{}" height="{}""#, cw * c as f64, ch * r as f64), 1))
}

pub(crate) fn png(fig: &Figure) -> Result<Vec<u8>, String> {
    register_font();
    let (w, h) = pixel_size(fig);
    let mut rgb = vec![255u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        draw_figure(fig, &root)?;
        root.present().map_err(err)?;
    }
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    // Charts are mostly flat colour: the best deflate with adaptive filtering makes them a few
    // times smaller than the defaults.
    enc.set_compression(png::Compression::Best);
    enc.set_adaptive_filter(png::AdaptiveFilterType::Adaptive);
    let mut writer = enc.write_header().map_err(err)?;
    writer.write_image_data(&rgb).map_err(err)?;
    writer.finish().map_err(err)?;
    Ok(out)
}

fn draw_figure<DB: DrawingBackend>(fig: &Figure, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
    root.fill(&WHITE).map_err(err)?;
    if fig.plots.is_empty() {
        let (w, h) = root.dim_in_pixel();
        let style = font(FONT_SIZE).pos(Pos::new(HPos::Center, VPos::Center));
        return root.draw_text("(no charts)", &style, (w as i32 / 2, h as i32 / 2)).map_err(err);
    }
    let (_, columns, rows) = layout(fig);
    for (plot, cell) in fig.plots.iter().zip(root.split_evenly((rows, columns))) {
        draw_plot(plot, &cell)?;
    }
    Ok(())
}

fn font(size: f64) -> TextStyle<'static> {
    TextStyle::from((FAMILY, size * SCALE).into_font())
}

/// A linear axis from `lo` to `hi` with its ticks at `keys` (plotters' `WithKeyPoints` over an
/// f64 range lacks the label formatting a mesh needs).
#[derive(Clone)]
struct Axis {
    lo: f64,
    hi: f64,
    keys: Vec<f64>,
}

impl Ranged for Axis {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;
    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        let t = (v - self.lo) / (self.hi - self.lo);
        limit.0 + (t * (limit.1 - limit.0) as f64).round() as i32
    }
    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.keys.clone()
        }
    }
    fn range(&self) -> std::ops::Range<f64> {
        self.lo..self.hi
    }
}

/// A length in chart pixels as output pixels.
fn px(v: f64) -> u32 {
    (v * SCALE).round().max(0.0) as u32
}

/// `#rrggbb`, `#rgb` or a few names; black otherwise.
fn parse_color(c: &str) -> RGBColor {
    let c = c.trim();
    if let Some(hex) = c.strip_prefix('#') {
        let digits: Vec<u8> = hex.chars().filter_map(|ch| ch.to_digit(16).map(|d| d as u8)).collect();
        match (hex.len(), digits.len()) {
            (6, 6) => return RGBColor(digits[0] * 16 + digits[1], digits[2] * 16 + digits[3], digits[4] * 16 + digits[5]),
            (3, 3) => return RGBColor(digits[0] * 17, digits[1] * 17, digits[2] * 17),
            _ => {}
        }
    }
    match c.to_ascii_lowercase().as_str() {
        "white" => RGBColor(255, 255, 255),
        "red" => RGBColor(255, 0, 0),
        "green" => RGBColor(0, 128, 0),
        "blue" => RGBColor(0, 0, 255),
        "gray" | "grey" => RGBColor(128, 128, 128),
        "orange" => RGBColor(255, 165, 0),
        _ => RGBColor(0, 0, 0),
    }
}

fn stroke(style: &Style) -> ShapeStyle {
    parse_color(&style.color).stroke_width(px(style.width).max(1))
}

/// Ranges stretched about their centres so one data unit has the same length on both axes of
/// a `pw` x `ph` pixel plotting area.
fn equal_aspect((x0, x1): (f64, f64), (y0, y1): (f64, f64), pw: f64, ph: f64) -> ((f64, f64), (f64, f64)) {
    let sx = (x1 - x0) / pw;
    let sy = (y1 - y0) / ph;
    if sx > sy {
        let c = 0.5 * (y0 + y1);
        ((x0, x1), (c - 0.5 * sx * ph, c + 0.5 * sx * ph))
    } else {
        let c = 0.5 * (x0 + x1);
        ((c - 0.5 * sy * pw, c + 0.5 * sy * pw), (y0, y1))
    }
}

/// The axis-aligned rectangle the chart shows, in data units.
#[derive(Clone, Copy)]
struct Frame {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
}

impl Frame {
    fn contains(&self, (x, y): (f64, f64)) -> bool {
        x >= self.x0 && x <= self.x1 && y >= self.y0 && y <= self.y1
    }

    /// The part of segment a-b inside the frame (Liang-Barsky), if any.
    fn clip(&self, a: (f64, f64), b: (f64, f64)) -> Option<((f64, f64), (f64, f64))> {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for (p, q) in [(-dx, a.0 - self.x0), (dx, self.x1 - a.0), (-dy, a.1 - self.y0), (dy, self.y1 - a.1)] {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else {
                let t = q / p;
                if p < 0.0 {
                    t0 = t0.max(t);
                } else {
                    t1 = t1.min(t);
                }
            }
        }
        // Ends inside stay exactly as given, so the runs of a polyline join up.
        let at = |t: f64| {
            if t == 0.0 {
                a
            } else if t == 1.0 {
                b
            } else {
                (a.0 + t * dx, a.1 + t * dy)
            }
        };
        (t0 <= t1).then(|| (at(t0), at(t1)))
    }

    /// A polyline as the runs of it inside the frame; non-finite points break it.
    fn clip_polyline(&self, points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
        let mut runs: Vec<Vec<(f64, f64)>> = Vec::new();
        let mut open = false;
        for w in points.windows(2) {
            let (a, b) = (w[0], w[1]);
            if !(a.0.is_finite() && a.1.is_finite() && b.0.is_finite() && b.1.is_finite()) {
                open = false;
                continue;
            }
            match self.clip(a, b) {
                Some((ca, cb)) => {
                    if open && ca == a {
                        runs.last_mut().expect("an open run").push(cb);
                    } else {
                        runs.push(vec![ca, cb]);
                    }
                    open = cb == b;
                }
                None => open = false,
            }
        }
        runs
    }

    fn clamp(&self, (x, y): (f64, f64)) -> (f64, f64) {
        (x.clamp(self.x0, self.x1), y.clamp(self.y0, self.y1))
    }
}

/// Output pixels needed beside the y axis for tick marks, tick labels and the axis title.
fn y_label_area<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, labels: &[String], title: &str) -> Result<u32, String> {
    let style = font(FONT_SIZE);
    let mut widest = 0;
    for l in labels {
        widest = widest.max(area.estimate_text_size(l, &style).map_err(err)?.0);
    }
    let title_h = if title.is_empty() { 0 } else { area.estimate_text_size(title, &style).map_err(err)?.1 + px(8.0) };
    Ok(px(14.0) + widest + title_h)
}

fn draw_plot<DB: DrawingBackend>(p: &Plot, cell: &DrawingArea<DB, Shift>) -> Result<(), String> {
    let cell = cell.margin(px(4.0), 0, 0, 0);
    let area = if p.title.is_empty() { cell.clone() } else { cell.titled(&p.title, font(TITLE_SIZE)).map_err(err)? };
    let box_labels: Vec<String> = p
        .items
        .iter()
        .find_map(|i| if let Item::Boxes { boxes, .. } = i { Some(boxes.iter().map(|b| b.label.clone()).collect()) } else { None })
        .unwrap_or_default();
    let bar_labels: Vec<String> = p.items.iter().find_map(|i| if let Item::Bars { labels, .. } = i { Some(labels.clone()) } else { None }).unwrap_or_default();
    let has_boxes = p.items.iter().any(|i| matches!(i, Item::Boxes { .. }));
    let has_bars = p.items.iter().any(|i| matches!(i, Item::Bars { .. }));

    let (margin_top, margin_right, margin_bottom, margin_left) = (px(6.0), px(20.0), px(4.0), px(6.0));
    let label_h = area.estimate_text_size("0.9", &font(FONT_SIZE)).map_err(err)?.1;
    let x_area = px(14.0) + label_h + if p.x_label.is_empty() { 0 } else { label_h + px(8.0) };
    let (aw, ah) = area.dim_in_pixel();
    let ph = ah as f64 - (margin_top + margin_bottom + x_area) as f64;

    let ((x0, x1), (y0, y1)) = p.data_bounds();
    let y_tick_labels = |lo: f64, hi: f64| -> Vec<String> {
        if has_bars {
            bar_labels.clone()
        } else {
            ticks(lo, hi).into_iter().map(fmt_tick).collect()
        }
    };
    // The y label area depends on the y ticks, which an equal aspect changes: settle both.
    let mut y_area = y_label_area(&area, &y_tick_labels(y0, y1), &p.y_label)?;
    let mut ranges = ((x0, x1), (y0, y1));
    if p.equal_aspect {
        for _ in 0..4 {
            let pw = aw as f64 - (margin_left + margin_right + y_area) as f64;
            ranges = equal_aspect((x0, x1), (y0, y1), pw.max(1.0), ph.max(1.0));
            let need = y_label_area(&area, &y_tick_labels(ranges.1 .0, ranges.1 .1), &p.y_label)?;
            if need <= y_area {
                break;
            }
            y_area = need;
        }
    }
    let ((x0, x1), (y0, y1)) = ranges;
    let frame = Frame { x0, x1, y0, y1 };

    let x_keys: Vec<f64> = if has_boxes { (0..box_labels.len()).map(|i| i as f64).collect() } else { ticks(x0, x1) };
    let y_keys: Vec<f64> = if has_bars { (0..bar_labels.len()).map(|i| i as f64).collect() } else { ticks(y0, y1) };
    let x_fmt = |v: &f64| -> String {
        if has_boxes {
            index_label(&box_labels, *v, false)
        } else {
            fmt_tick(*v)
        }
    };
    let y_fmt = |v: &f64| -> String {
        if has_bars {
            index_label(&bar_labels, *v, true)
        } else {
            fmt_tick(*v)
        }
    };

    let mut chart = ChartBuilder::on(&area)
        .margin_top(margin_top)
        .margin_right(margin_right)
        .margin_bottom(margin_bottom)
        .margin_left(margin_left)
        .x_label_area_size(x_area)
        .y_label_area_size(y_area)
        .build_cartesian_2d(Axis { lo: x0, hi: x1, keys: x_keys.clone() }, Axis { lo: y0, hi: y1, keys: y_keys.clone() })
        .map_err(err)?;
    {
        let mut mesh = chart.configure_mesh();
        mesh.x_desc(p.x_label.as_str())
            .y_desc(p.y_label.as_str())
            .axis_desc_style(font(FONT_SIZE))
            .label_style(font(FONT_SIZE))
            .x_labels(x_keys.len().max(1))
            .y_labels(y_keys.len().max(1))
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&y_fmt)
            .bold_line_style(GRID.stroke_width(px(1.0)))
            .light_line_style(TRANSPARENT)
            .axis_style(BLACK.stroke_width(px(1.0)))
            .set_all_tick_mark_size(px(5.0));
        if has_boxes {
            mesh.disable_x_mesh();
        }
        if has_bars {
            mesh.disable_y_mesh();
        }
        mesh.draw().map_err(err)?;
    }

    let (pw_px, ph_px) = chart.plotting_area().dim_in_pixel();
    let px_per_unit = (pw_px as f64 / (x1 - x0)).max(ph_px as f64 / (y1 - y0));
    let mut legend_points: Vec<(f64, f64)> = Vec::new();
    for item in &p.items {
        match item {
            Item::Line { x, y, style } => {
                let pts: Vec<(f64, f64)> = x.iter().copied().zip(y.iter().copied()).collect();
                legend_points.extend(densify(&pts));
                draw_runs(&mut chart, &frame.clip_polyline(&pts), style)?;
            }
            Item::Scatter { x, y, style } => {
                let r = px(style.radius).max(1);
                let color = parse_color(&style.color);
                let pts: Vec<(f64, f64)> = x.iter().copied().zip(y.iter().copied()).filter(|&q| frame.contains(q)).collect();
                legend_points.extend(&pts);
                chart.draw_series(pts.iter().map(|&q| Circle::new(q, r, color.filled()))).map_err(err)?;
            }
            Item::Circle { cx, cy, r, style } => {
                // A polygon fine enough to look round: a vertex every ~3 px of arc.
                let n = ((std::f64::consts::TAU * r.abs() * px_per_unit / px(3.0) as f64).ceil() as usize).clamp(12, 360);
                let pts: Vec<(f64, f64)> = (0..=n)
                    .map(|k| {
                        let t = std::f64::consts::TAU * k as f64 / n as f64;
                        (cx + r * t.cos(), cy + r * t.sin())
                    })
                    .collect();
                legend_points.extend(&pts);
                draw_runs(&mut chart, &frame.clip_polyline(&pts), style)?;
            }
            Item::VLine { x, style } => {
                draw_runs(&mut chart, &frame.clip_polyline(&[(*x, y0), (*x, y1)]), style)?;
            }
            Item::HLine { y, style } => {
                draw_runs(&mut chart, &frame.clip_polyline(&[(x0, *y), (x1, *y)]), style)?;
            }
            Item::Text { x, y, text } => {
                if frame.contains((*x, *y)) {
                    // What the legend should not cover: the text's extent, in data units.
                    let w = area.estimate_text_size(text, &font(FONT_SIZE)).map(|s| s.0).unwrap_or(0) as f64 * (x1 - x0) / pw_px.max(1) as f64;
                    legend_points.extend((0..=8).map(|k| (x + w * k as f64 / 8.0, *y)));
                    let style = font(FONT_SIZE).pos(Pos::new(HPos::Left, VPos::Bottom));
                    chart.draw_series(std::iter::once(Text::new(text.clone(), (*x, *y), style))).map_err(err)?;
                }
            }
            Item::Boxes { boxes, style } => {
                for (i, b) in boxes.iter().enumerate() {
                    let ys = [b.whisker_lo, b.q1, b.median, b.q3, b.whisker_hi].into_iter().chain(b.outliers.iter().copied());
                    legend_points.extend(ys.flat_map(|v| [(i as f64 - 0.25, v), (i as f64, v), (i as f64 + 0.25, v)]));
                }
                draw_boxes(&mut chart, &frame, boxes, style)?
            }
            Item::Bars { values, style, .. } => {
                let n = values.len();
                let color = parse_color(&style.color);
                for (i, &v) in values.iter().enumerate() {
                    legend_points.extend((0..=16).map(|k| (v * k as f64 / 16.0, (n - 1 - i) as f64)));
                }
                let rects = values.iter().enumerate().filter(|(_, v)| v.is_finite()).map(|(i, &v)| {
                    let yc = (n - 1 - i) as f64;
                    Rectangle::new([frame.clamp((0.0f64.min(v), yc - 0.35)), frame.clamp((0.0f64.max(v), yc + 0.35))], color.filled())
                });
                chart.draw_series(rects).map_err(err)?;
            }
        }
    }
    chart.draw_series(std::iter::once(Rectangle::new([(x0, y0), (x1, y1)], BLACK.stroke_width(px(1.0))))).map_err(err)?;

    if !p.legend.is_empty() {
        let sample_len = px(22.0) as i32;
        for (label, style, sample) in &p.legend {
            let st = stroke(style);
            let anno = chart.draw_series(std::iter::empty::<PathElement<(f64, f64)>>()).map_err(err)?;
            anno.label(label.as_str());
            match (sample, style.dashed) {
                (Sample::Marker, _) => {
                    let r = px(style.radius).max(1);
                    let color = parse_color(&style.color);
                    anno.legend(move |(x, y)| Circle::new((x + sample_len / 2, y), r, color.filled()));
                }
                (Sample::Line, false) => {
                    anno.legend(move |(x, y)| PathElement::new(vec![(x, y), (x + sample_len, y)], st));
                }
                (Sample::Line, true) => {
                    anno.legend(move |(x, y)| DashedPathElement::new(vec![(x, y), (x + sample_len, y)], px(5.0), px(3.0), st));
                }
            }
        }
        let label_w = p.legend.iter().map(|(l, _, _)| area.estimate_text_size(l, &font(FONT_SIZE)).map(|s| s.0).unwrap_or(0)).max().unwrap_or(0);
        let box_w = (label_w + px(40.0)) as f64 / pw_px.max(1) as f64;
        let box_h = (p.legend.len() as u32 * (label_h + px(6.0)) + px(12.0)) as f64 / ph_px.max(1) as f64;
        chart
            .configure_series_labels()
            .position(emptiest_corner(&frame, &legend_points, box_w, box_h))
            .margin(px(8.0))
            .legend_area_size(px(30.0))
            .label_font(font(FONT_SIZE))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(150, 150, 150))
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

/// The label of index `v` (counted from the end for bars, whose first label is at the top).
fn index_label(labels: &[String], v: f64, from_top: bool) -> String {
    let i = v.round();
    if (v - i).abs() > 1e-6 || i < 0.0 || i as usize >= labels.len() {
        return String::new();
    }
    let i = i as usize;
    labels[if from_top { labels.len() - 1 - i } else { i }].clone()
}

/// Points along a polyline close enough together that the legend avoids the line between them.
fn densify(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    for w in points.windows(2) {
        for k in 0..16 {
            let t = k as f64 / 16.0;
            out.push((w[0].0 + t * (w[1].0 - w[0].0), w[0].1 + t * (w[1].1 - w[0].1)));
        }
    }
    out.extend(points.last());
    out
}

/// The corner whose legend-sized box (fractions `w` x `h` of the plot) covers the fewest data
/// points; the upper right where they tie.
fn emptiest_corner(frame: &Frame, points: &[(f64, f64)], w: f64, h: f64) -> SeriesLabelPosition {
    let count = |right: bool, upper: bool| {
        points
            .iter()
            .filter(|&&(x, y)| {
                let u = (x - frame.x0) / (frame.x1 - frame.x0);
                let v = (y - frame.y0) / (frame.y1 - frame.y0);
                let in_u = if right { u >= 1.0 - w } else { u <= w };
                let in_v = if upper { v >= 1.0 - h } else { v <= h };
                in_u && in_v && (0.0..=1.0).contains(&u) && (0.0..=1.0).contains(&v)
            })
            .count()
    };
    let corners = [
        (SeriesLabelPosition::UpperRight, count(true, true)),
        (SeriesLabelPosition::UpperLeft, count(false, true)),
        (SeriesLabelPosition::LowerRight, count(true, false)),
        (SeriesLabelPosition::LowerLeft, count(false, false)),
    ];
    let best = corners.iter().map(|c| c.1).min().unwrap_or(0);
    corners.into_iter().find(|c| c.1 == best).map(|c| c.0).unwrap_or(SeriesLabelPosition::UpperRight)
}

type KeyedChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<Axis, Axis>>;

fn draw_runs<DB: DrawingBackend>(chart: &mut KeyedChart<'_, DB>, runs: &[Vec<(f64, f64)>], style: &Style) -> Result<(), String> {
    let st = stroke(style);
    for run in runs {
        if style.dashed {
            chart.draw_series(std::iter::once(DashedPathElement::new(run.clone(), px(6.0), px(4.0), st))).map_err(err)?;
        } else {
            chart.draw_series(std::iter::once(PathElement::new(run.clone(), st))).map_err(err)?;
        }
    }
    Ok(())
}

/// Box plots at x = 0, 1, ...: the quartile box (tinted), the median, whiskers with caps, the
/// data as grey dots beside the box, outliers as open circles and the mean as a cross.
fn draw_boxes<DB: DrawingBackend>(chart: &mut KeyedChart<'_, DB>, frame: &Frame, boxes: &[crate::BoxStats], style: &Style) -> Result<(), String> {
    let color = parse_color(&style.color);
    let st = stroke(style);
    let half = 0.25;
    for (i, b) in boxes.iter().enumerate() {
        let cx = i as f64;
        if [b.q1, b.q3].iter().all(|v| v.is_finite()) {
            let corners = [frame.clamp((cx - half, b.q3)), frame.clamp((cx + half, b.q1))];
            chart.draw_series([Rectangle::new(corners, color.mix(0.2).filled()), Rectangle::new(corners, st)]).map_err(err)?;
        }
        let mut segments = vec![[(cx - half, b.median), (cx + half, b.median)], [(cx, b.q3), (cx, b.whisker_hi)], [(cx, b.q1), (cx, b.whisker_lo)]];
        for w in [b.whisker_lo, b.whisker_hi] {
            segments.push([(cx - half / 2.0, w), (cx + half / 2.0, w)]);
        }
        for s in segments {
            draw_runs(chart, &frame.clip_polyline(&s), style)?;
        }
        let gray = RGBColor(128, 128, 128).mix(0.6);
        let dots = b.points.iter().map(|&v| (cx + 1.3 * half, v)).filter(|&q| frame.contains(q));
        chart.draw_series(dots.map(|q| Circle::new(q, px(2.0), gray.filled()))).map_err(err)?;
        let outliers = b.outliers.iter().map(|&v| (cx, v)).filter(|&q| frame.contains(q));
        chart.draw_series(outliers.map(|q| Circle::new(q, px(3.5), BLACK.stroke_width(px(1.0))))).map_err(err)?;
        if let Some(m) = b.mean.filter(|&m| frame.contains((cx, m))) {
            let d = px(4.0) as i32;
            let line = BLACK.stroke_width(px(1.0));
            let cross = EmptyElement::at((cx, m)) + PathElement::new(vec![(-d, -d), (d, d)], line) + PathElement::new(vec![(-d, d), (d, -d)], line);
            chart.draw_series(std::iter::once(cross)).map_err(err)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_are_clipped_to_the_frame() {
        let f = Frame { x0: 0.0, x1: 1.0, y0: 0.0, y1: 1.0 };
        assert_eq!(f.clip((0.2, 0.2), (0.8, 0.8)), Some(((0.2, 0.2), (0.8, 0.8))));
        assert_eq!(f.clip((-1.0, 0.5), (2.0, 0.5)), Some(((0.0, 0.5), (1.0, 0.5))));
        assert_eq!(f.clip((0.5, 0.5), (0.5, 3.0)), Some(((0.5, 0.5), (0.5, 1.0))));
        assert_eq!(f.clip((-1.0, 2.0), (2.0, 2.0)), None);
        assert_eq!(f.clip((1.5, -1.0), (3.0, 0.5)), None);
        // A line that leaves and comes back is two runs; NaN breaks a run.
        let runs = f.clip_polyline(&[(0.1, 0.1), (0.5, 2.0), (0.9, 0.1), (0.9, 0.5), (f64::NAN, 0.5), (0.2, 0.2), (0.3, 0.3)]);
        assert_eq!(runs.len(), 3, "{runs:?}");
        assert_eq!(runs[1].len(), 3);
        assert_eq!(runs[2], vec![(0.2, 0.2), (0.3, 0.3)]);
    }

    #[test]
    fn equal_aspect_gives_one_scale_on_both_axes() {
        let ((x0, x1), (y0, y1)) = equal_aspect((0.0, 10.0), (0.0, 2.0), 550.0, 352.0);
        assert!(((x1 - x0) / 550.0 - (y1 - y0) / 352.0).abs() < 1e-12);
        assert_eq!((x0, x1), (0.0, 10.0));
        assert!((y0 + y1 - 2.0).abs() < 1e-12, "centred");
        let ((x0, x1), (y0, y1)) = equal_aspect((0.0, 1.0), (0.0, 10.0), 550.0, 352.0);
        assert!(((x1 - x0) / 550.0 - (y1 - y0) / 352.0).abs() < 1e-12 && (y0, y1) == (0.0, 10.0));
    }

    #[test]
    fn colors_parse() {
        assert_eq!(parse_color("#0072B2"), RGBColor(0x00, 0x72, 0xB2));
        assert_eq!(parse_color("#c03030"), RGBColor(0xc0, 0x30, 0x30));
        assert_eq!(parse_color("#fff"), RGBColor(255, 255, 255));
        assert_eq!(parse_color("red"), RGBColor(255, 0, 0));
        assert_eq!(parse_color("no such colour"), RGBColor(0, 0, 0));
    }

    #[test]
    fn the_embedded_font_measures_text() {
        register_font();
        let mut s = String::new();
        let root = SVGBackend::with_string(&mut s, (200, 100)).into_drawing_area();
        let (w_short, h) = root.estimate_text_size("ab", &font(FONT_SIZE)).unwrap();
        let (w_long, _) = root.estimate_text_size("abababab", &font(FONT_SIZE)).unwrap();
        assert!(h > 10 && w_long > 3 * w_short, "{w_short} {w_long} {h}");
    }
}
