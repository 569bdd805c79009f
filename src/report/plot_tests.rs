//! Tests of the CQC figures: the curve values, what the SVG and PNG contain, where a curve is
//! drawn, and the errors for bad input.

use super::*;

/// (stroke colour, points) of every `<polyline>` in a plotters SVG.
fn polylines(svg: &str) -> Vec<(String, Vec<(f64, f64)>)> {
    let attr = |line: &str, name: &str| -> Option<String> {
        let start = line.find(&format!("{name}=\""))? + name.len() + 2;
        let end = start + line[start..].find('"')?;
        Some(line[start..end].to_string())
    };
    svg.lines()
        .filter(|l| l.trim_start().starts_with("<polyline"))
        .map(|l| {
            let points = attr(l, "points")
                .unwrap()
                .split_whitespace()
                .map(|p| {
                    let (x, y) = p.split_once(',').unwrap();
                    (x.parse().unwrap(), y.parse().unwrap())
                })
                .collect();
            (attr(l, "stroke").unwrap().to_uppercase(), points)
        })
        .collect()
}

fn hex(c: [u8; 3]) -> String {
    format!("#{:02X}{:02X}{:02X}", c[0], c[1], c[2])
}

fn constant(name: &str, value: f64) -> CqcSeries {
    CqcSeries {
        name: name.to_string(),
        thresholds: (0..=10).map(|i| 0.025 * i as f64).collect(),
        fractions: vec![value; 11],
    }
}

fn five_methods() -> Vec<CqcSeries> {
    // Errors spread uniformly on [0, s]: the CQC is r / s up to s, then 1.
    [
        "initial",
        "pairwise",
        "zoomout",
        "refined",
        "consistent_zoomout",
    ]
    .iter()
    .enumerate()
    .map(|(i, name)| {
        let s = 0.3 - 0.05 * i as f64;
        let errors: Vec<f64> = (0..1000).map(|k| s * k as f64 / 999.0).collect();
        CqcSeries::from_errors(*name, &errors, 0.25, 51).unwrap()
    })
    .collect()
}

#[test]
fn from_errors_counts_the_errors_within_each_threshold() {
    let c = CqcSeries::from_errors("m", &[0.25, 0.0, 0.125], 0.25, 3).unwrap();
    assert_eq!(c.thresholds, vec![0.0, 0.125, 0.25]);
    assert_eq!(c.fractions, vec![1.0 / 3.0, 2.0 / 3.0, 1.0]);
    // Uniform errors on [0, 0.2]: the curve is r / 0.2 (to one point in 1000).
    let errors: Vec<f64> = (0..1000).map(|k| 0.2 * (k as f64 + 0.5) / 1000.0).collect();
    let c = CqcSeries::from_errors("u", &errors, 0.25, 26).unwrap();
    for (&r, &f) in c.thresholds.iter().zip(&c.fractions) {
        assert!((f - (r / 0.2).min(1.0)).abs() <= 1e-3, "r = {r}: {f}");
    }
}

#[test]
fn points_stop_at_r_max_with_the_interpolated_value() {
    let c = CqcSeries {
        name: "m".into(),
        thresholds: vec![0.0, 0.2, 0.4],
        fractions: vec![0.0, 0.5, 1.0],
    };
    assert_eq!(c.points(0.3), vec![(0.0, 0.0), (0.2, 0.5), (0.3, 0.75)]);
    assert_eq!(c.points(0.5), vec![(0.0, 0.0), (0.2, 0.5), (0.4, 1.0)]);
}

#[test]
fn svg_has_one_curve_per_method_a_legend_and_the_labels() {
    let curves = five_methods();
    let opts = PlotOptions {
        title: "FAUST_r: CQC".into(),
        ..PlotOptions::default()
    };
    let svg = cqc_svg(&curves, &opts).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    assert_eq!(svg.matches("<text").count(), svg.matches("</text>").count());
    for label in [X_LABEL, Y_LABEL, "FAUST_r: CQC"] {
        assert!(svg.contains(label), "{label:?} missing");
    }
    let lines = polylines(&svg);
    for (curve, &colour) in curves.iter().zip(&PALETTE) {
        assert!(
            svg.contains(&format!("\n{}\n", curve.name)),
            "legend {:?}",
            curve.name
        );
        let mine: Vec<_> = lines.iter().filter(|(c, _)| *c == hex(colour)).collect();
        // The curve itself (one vertex per threshold) and its legend swatch (two points).
        let mut sizes: Vec<usize> = mine.iter().map(|(_, p)| p.len()).collect();
        sizes.sort();
        assert_eq!(sizes, vec![2, 51], "{}", curve.name);
    }
    let distinct: std::collections::HashSet<_> = PALETTE[..5].iter().collect();
    assert_eq!(distinct.len(), 5);
}

#[test]
fn curves_are_drawn_at_their_heights() {
    let curves = [
        constant("perfect", 1.0),
        constant("half", 0.5),
        constant("none", 0.0),
    ];
    let svg = cqc_svg(&curves, &PlotOptions::default()).unwrap();
    let lines = polylines(&svg);
    // The y axis: the long vertical black polyline; its ends are fractions 1 (top) and 0.
    let axis = lines
        .iter()
        .filter(|(c, p)| c == "#000000" && p.len() == 2 && p[0].0 == p[1].0)
        .max_by(|a, b| {
            let len = |p: &[(f64, f64)]| (p[0].1 - p[1].1).abs();
            len(&a.1).total_cmp(&len(&b.1))
        })
        .unwrap();
    let (top, bottom) = (axis.1[0].1.min(axis.1[1].1), axis.1[0].1.max(axis.1[1].1));
    assert!(bottom - top > 300.0);
    let curve_y = |colour: [u8; 3]| -> Vec<f64> {
        lines
            .iter()
            .find(|(c, p)| *c == hex(colour) && p.len() == 11)
            .unwrap()
            .1
            .iter()
            .map(|p| p.1)
            .collect()
    };
    assert!(
        curve_y(PALETTE[0]).iter().all(|&y| y == top),
        "perfect map at the top"
    );
    assert!(curve_y(PALETTE[2])
        .iter()
        .all(|&y| (y - bottom).abs() <= 1.0));
    let middle = 0.5 * (top + bottom);
    assert!(curve_y(PALETTE[1])
        .iter()
        .all(|&y| (y - middle).abs() <= 1.0));
}

fn decode(png_bytes: &[u8]) -> (u32, u32, Vec<[u8; 3]>) {
    let decoder = png::Decoder::new(std::io::Cursor::new(png_bytes));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    let pixels = buf[..info.buffer_size()]
        .chunks_exact(3)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    (info.width, info.height, pixels)
}

#[test]
fn png_decodes_to_the_size_with_the_curve_colours() {
    let opts = PlotOptions {
        width: 500,
        height: 360,
        ..PlotOptions::default()
    };
    let (w, h, pixels) = decode(&cqc_png(&five_methods(), &opts).unwrap());
    assert_eq!((w, h), (500, 360));
    let distinct: std::collections::HashSet<_> = pixels.iter().collect();
    assert!(distinct.len() > 20, "only {} colours", distinct.len());
    for &colour in &PALETTE[..5] {
        let n = pixels.iter().filter(|&&p| p == colour).count();
        assert!(n > 200, "{colour:?}: {n} pixels");
    }
    assert!(pixels.iter().filter(|&&p| p == [255; 3]).count() > pixels.len() / 2);
}

#[test]
fn png_draws_a_perfect_map_along_the_top() {
    let opts = PlotOptions::default();
    let curves = [constant("perfect", 1.0), constant("none", 0.0)];
    let (w, h, pixels) = decode(&cqc_png(&curves, &opts).unwrap());
    let rows = |colour: [u8; 3]| -> Vec<u32> {
        (0..w * h)
            .filter(|&i| pixels[i as usize] == colour)
            .map(|i| i / w)
            .collect()
    };
    let perfect = rows(PALETTE[0]);
    let top_share = perfect.iter().filter(|&&y| y < h / 8).count() as f64 / perfect.len() as f64;
    assert!(
        top_share > 0.9,
        "{top_share} of the perfect curve in the top eighth"
    );
    let none = rows(PALETTE[1]);
    let bottom_share = none.iter().filter(|&&y| y > h * 3 / 4).count() as f64 / none.len() as f64;
    assert!(
        bottom_share > 0.9,
        "{bottom_share} of the zero curve in the bottom quarter"
    );
}

#[test]
fn bad_input_gives_typed_errors() {
    let opts = PlotOptions::default();
    assert_eq!(cqc_svg(&[], &opts), Err(ReportError::NoSeries));
    assert_eq!(cqc_png(&[], &opts), Err(ReportError::NoSeries));
    let empty = CqcSeries {
        name: "e".into(),
        thresholds: vec![],
        fractions: vec![],
    };
    assert_eq!(
        cqc_svg(&[empty], &opts),
        Err(ReportError::EmptySeries { series: "e".into() })
    );
    let mut nan = constant("n", 0.5);
    nan.fractions[3] = f64::NAN;
    assert!(matches!(
        cqc_png(&[nan], &opts),
        Err(ReportError::BadSeriesValue {
            what: "fraction",
            index: 3,
            ..
        })
    ));
    let mut backwards = constant("b", 0.5);
    backwards.thresholds.swap(1, 2);
    assert!(matches!(
        cqc_svg(&[backwards], &opts),
        Err(ReportError::BadSeriesValue {
            what: "threshold",
            index: 2,
            ..
        })
    ));
    let mut short = constant("s", 0.5);
    short.fractions.pop();
    assert!(matches!(
        cqc_svg(&[short], &opts),
        Err(ReportError::SeriesLength {
            thresholds: 11,
            fractions: 10,
            ..
        })
    ));
    for r_max in [0.0, -0.1, f64::NAN, f64::INFINITY] {
        let bad = PlotOptions {
            r_max,
            ..PlotOptions::default()
        };
        assert!(matches!(
            cqc_svg(&[constant("c", 1.0)], &bad),
            Err(ReportError::BadParameter {
                parameter: "r_max",
                ..
            })
        ));
        assert!(matches!(
            CqcSeries::from_errors("c", &[0.1], r_max, 10),
            Err(ReportError::BadParameter {
                parameter: "r_max",
                ..
            })
        ));
    }
    assert!(matches!(
        CqcSeries::from_errors("c", &[0.1, f64::NAN], 0.25, 10),
        Err(ReportError::BadSeriesValue {
            what: "error",
            index: 1,
            ..
        })
    ));
    assert_eq!(
        CqcSeries::from_errors("c", &[], 0.25, 10),
        Err(ReportError::EmptySeries { series: "c".into() })
    );
    let tiny = PlotOptions {
        width: 0,
        ..PlotOptions::default()
    };
    assert!(matches!(
        cqc_png(&[constant("c", 1.0)], &tiny),
        Err(ReportError::BadParameter {
            parameter: "width",
            ..
        })
    ));
    let many: Vec<CqcSeries> = (0..11).map(|i| constant(&format!("m{i}"), 0.5)).collect();
    assert!(matches!(
        cqc_svg(&many, &opts),
        Err(ReportError::BadParameter {
            parameter: "curves",
            ..
        })
    ));
}

#[test]
fn names_are_escaped_in_the_svg() {
    let svg = cqc_svg(&[constant("a<b & c", 0.5)], &PlotOptions::default()).unwrap();
    assert!(svg.contains("a&lt;b &amp; c"));
    assert!(!svg.contains("a<b"));
}
