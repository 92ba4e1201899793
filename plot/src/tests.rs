use super::*;

/// Width, height and RGB pixels of a PNG.
fn decode(png_bytes: &[u8]) -> (u32, u32, Vec<u8>) {
    assert_eq!(&png_bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
    let mut reader = png::Decoder::new(png_bytes).read_info().expect("a decodable PNG header");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("decodable PNG data");
    assert_eq!((info.color_type, info.bit_depth), (png::ColorType::Rgb, png::BitDepth::Eight));
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

/// Pixels within `tol` per channel of `rgb`.
fn count_color(pixels: &[u8], rgb: [u8; 3], tol: u8) -> usize {
    pixels.chunks(3).filter(|p| p.iter().zip(rgb).all(|(&a, b)| a.abs_diff(b) <= tol)).count()
}

fn sample_plot() -> Plot {
    let mut p = Plot::new("a<b & c", "sigma (kPa)", "tau (kPa)");
    let x: Vec<f64> = (0..50).map(|i| i as f64 * 0.1).collect();
    let y: Vec<f64> = x.iter().map(|v| v * v).collect();
    p.line(&x, &y, Style::color(0), Some("y = x^2"));
    p.scatter(&[1.0, 2.0], &[3.0, 4.0], Style::color(1), Some("pts"));
    p.circle(2.0, 5.0, 1.0, Style::color(2), Some("circle"));
    p.vline(2.12, Style::named("red").dashed(), Some("t crit"));
    p.text(0.5, 20.0, "note");
    p
}

#[test]
fn ticks_are_nice_and_cover_the_range() {
    let t = ticks(0.0, 1.0);
    assert_eq!(t.len(), 6);
    assert!(t.iter().zip([0.0, 0.2, 0.4, 0.6, 0.8, 1.0]).all(|(a, b)| (a - b).abs() < 1e-12), "{t:?}");
    let t = ticks(-3.0, 17.0);
    assert!(t.first().unwrap() >= &-3.0 && t.last().unwrap() <= &17.0 && t.len() >= 4);
    assert_eq!(fmt_tick(0.30000000000000004), "0.3");
    assert_eq!(fmt_tick(-0.0), "0");
    assert_eq!(fmt_tick(2.5e-5), "2.50e-5");
}

#[test]
fn svg_is_well_formed_with_title_axis_labels_and_legend() {
    let s = sample_plot().to_svg();
    assert!(s.starts_with("<svg") && s.trim_end().ends_with("</svg>"), "{}", &s[..s.len().min(200)]);
    // The chart's size outside, the drawing's twice finer grid in the viewBox.
    assert!(s.contains(r#"width="640" height="440" viewBox="0 0 1280 880""#), "{}", &s[..200]);
    for text in ["a&lt;b &amp; c", "sigma (kPa)", "tau (kPa)", "y = x^2", "pts", "circle", "t crit", "note"] {
        assert!(s.contains(text), "missing {text}");
    }
    // Every tag opened is closed (self-closing or paired).
    assert_eq!(s.matches("<text").count(), s.matches("</text>").count());
    assert_eq!(s.matches("<svg").count(), s.matches("</svg>").count());
}

#[test]
fn png_decodes_at_twice_the_size_and_shows_the_items() {
    let p = sample_plot();
    let (w, h, pixels) = decode(&p.to_png());
    assert_eq!((w, h), (1280, 880));
    let white = count_color(&pixels, [255, 255, 255], 0);
    let total = (w * h) as usize;
    assert!(white < total && white > total / 2, "{white} white of {total}");
    // The line's, the markers' and the dashed line's colours are all drawn, and text is black.
    for (rgb, what) in [([0x00, 0x72, 0xB2], "line"), ([0xD5, 0x5E, 0x00], "markers"), ([0xFF, 0, 0], "dashed line"), ([0, 0, 0], "frame and text")] {
        assert!(count_color(&pixels, rgb, 8) > 50, "{what} not drawn");
    }
}

#[test]
fn rendering_is_deterministic() {
    let p = sample_plot();
    assert_eq!(p.to_png(), p.to_png());
    assert_eq!(p.to_svg(), p.to_svg());
}

#[test]
fn boxes_bars_and_grids_render() {
    let boxes = (0..3)
        .map(|i| {
            let b = i as f64;
            BoxStats {
                label: format!("level {i}"),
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
    let mut a = Plot::new("response by factor", "factor", "response");
    a.width = 360.0;
    a.height = 300.0;
    a.boxes(boxes, Style::color(0));
    let mut b = Plot::new("Pareto of standardized effects", "|t| (standardized effect)", "");
    b.width = 360.0;
    b.height = 300.0;
    b.bars(&["phi_inc x gamma".into(), "E".into()], &[3.0, 1.0], Style::color(0));
    b.vline(2.12, Style::named("red").dashed(), Some("t crit = 2.12"));
    let fig = Figure::grid(vec![a.clone(), b, a], 2);
    let s = fig.to_svg();
    assert!(s.contains(r#"width="720" height="600""#) && s.contains("level 2") && s.contains("phi_inc x gamma"));
    let (w, h, pixels) = decode(&fig.to_png());
    assert_eq!((w, h), (1440, 1200));
    // The boxes' tint (palette blue at 20 %) is drawn.
    assert!(count_color(&pixels, [204, 227, 240], 6) > 500);
    assert_eq!(grid_svg(&fig.plots, 2), s);
}

#[test]
fn an_empty_figure_is_still_an_image() {
    let fig = Figure::grid(Vec::new(), 3);
    let (w, h, pixels) = decode(&fig.to_png());
    assert!(w > 0 && h > 0 && count_color(&pixels, [255, 255, 255], 0) < (w * h) as usize);
    assert!(fig.to_svg().contains("(no charts)"));
}

#[test]
fn figure_paths_keep_dots_inside_the_name() {
    let p = |s: &str| figure_paths(Path::new(s)).map(|q| q.to_string_lossy().into_owned());
    assert_eq!(p("out/front-2.5kPa"), ["out/front-2.5kPa.svg", "out/front-2.5kPa.png"]);
    assert_eq!(p("out/locus.svg"), ["out/locus.svg", "out/locus.png"]);
    assert_eq!(p("locus.png"), ["locus.svg", "locus.png"]);
}

#[test]
fn write_puts_svg_and_png_side_by_side() {
    let dir = std::env::temp_dir().join(format!("demcal-plot-test-{}", std::process::id()));
    let mut p = sample_plot();
    p.equal_aspect = true;
    p.write(&dir.join("sample")).unwrap();
    let svg = std::fs::read_to_string(dir.join("sample.svg")).unwrap();
    assert!(svg.contains("tau (kPa)"));
    let (w, h, _) = decode(&std::fs::read(dir.join("sample.png")).unwrap());
    assert_eq!((w, h), (1280, 880));
    std::fs::remove_dir_all(&dir).unwrap();
}
