//! CQC curves ("cumulative correspondence quality"): for each method, the fraction of
//! correspondences whose diameter-normalised geodesic error is ≤ r, for r in [0, r_max] — the
//! figure the paper reports next to mean errors.
//!
//! Drawn with `plotters`, as SVG text (vector, for the HTML page) or PNG bytes (for files, or
//! base64 data URIs). Fonts: plotters' `ttf` feature would find system fonts through font-kit and
//! fontconfig, which a clean machine may lack; we build plotters with `ab_glyph` instead and
//! register DejaVu Sans, embedded in the binary by the `dejavu` crate, as "sans-serif". The SVG
//! needs the font only to measure text for layout (the viewer draws it). Nothing else in the
//! workspace may turn on plotters' `ttf` feature, or it would take precedence over `ab_glyph`
//! and need system fonts again.

use super::{Image, ReportError};
use crate::stages::eval;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::sync::OnceLock;

/// The axis labels, shared with tests that look for them.
pub const X_LABEL: &str = "geodesic error / diameter";
pub const Y_LABEL: &str = "fraction of correspondences";

/// Distinct, colour-blind-tolerant series colours (matplotlib's "tab10"), in series order.
pub const PALETTE: [[u8; 3]; 10] = [
    [0x1f, 0x77, 0xb4],
    [0xff, 0x7f, 0x0e],
    [0x2c, 0xa0, 0x2c],
    [0xd6, 0x27, 0x28],
    [0x94, 0x67, 0xbd],
    [0x8c, 0x56, 0x4b],
    [0xe3, 0x77, 0xc2],
    [0x7f, 0x7f, 0x7f],
    [0xbc, 0xbd, 0x22],
    [0x17, 0xbe, 0xcf],
];

/// One method's CQC curve: `fractions[i]` of the correspondences have error ≤ `thresholds[i]`.
#[derive(Debug, Clone, PartialEq)]
pub struct CqcSeries {
    pub name: String,
    pub thresholds: Vec<f64>,
    pub fractions: Vec<f64>,
}

impl CqcSeries {
    /// The curve of per-correspondence errors (diameter-normalised, e.g. the `per_point` of
    /// `eval::geodesic_error`, pooled over a collection's edges) at `samples` evenly spaced
    /// thresholds in [0, r_max], through `eval::cqc_curve`.
    pub fn from_errors(
        name: impl Into<String>,
        errors: &[f64],
        r_max: f64,
        samples: usize,
    ) -> Result<Self, ReportError> {
        let name = name.into();
        check_r_max(r_max)?;
        if samples < 2 {
            return Err(ReportError::BadParameter {
                parameter: "samples",
                value: samples as f64,
                expected: "at least 2 thresholds",
            });
        }
        if errors.is_empty() {
            return Err(ReportError::EmptySeries { series: name });
        }
        if let Some((index, &value)) = errors
            .iter()
            .enumerate()
            .find(|(_, e)| !(e.is_finite() && **e >= 0.0))
        {
            return Err(ReportError::BadSeriesValue {
                series: name,
                what: "error",
                index,
                value,
                expected: "a finite error ≥ 0",
            });
        }
        let thresholds: Vec<f64> = (0..samples)
            .map(|i| r_max * i as f64 / (samples - 1) as f64)
            .collect();
        let fractions = eval::cqc_curve(errors, &thresholds);
        Ok(Self {
            name,
            thresholds,
            fractions,
        })
    }

    fn check(&self) -> Result<(), ReportError> {
        let series = || self.name.clone();
        if self.thresholds.len() != self.fractions.len() {
            return Err(ReportError::SeriesLength {
                series: series(),
                thresholds: self.thresholds.len(),
                fractions: self.fractions.len(),
            });
        }
        if self.thresholds.is_empty() {
            return Err(ReportError::EmptySeries { series: series() });
        }
        let bad = |what, index, value, expected| ReportError::BadSeriesValue {
            series: series(),
            what,
            index,
            value,
            expected,
        };
        let mut previous = 0.0;
        for (i, &r) in self.thresholds.iter().enumerate() {
            if !(r.is_finite() && r >= previous) {
                return Err(bad("threshold", i, r, "finite, ≥ 0 and non-decreasing"));
            }
            previous = r;
        }
        for (i, &f) in self.fractions.iter().enumerate() {
            if !(0.0..=1.0).contains(&f) {
                return Err(bad("fraction", i, f, "a fraction in [0, 1]"));
            }
        }
        Ok(())
    }

    /// The points to draw in [0, r_max]: those inside, and the curve's value at r_max
    /// (linearly interpolated) if it goes on past it.
    fn points(&self, r_max: f64) -> Vec<(f64, f64)> {
        let mut out: Vec<(f64, f64)> = Vec::new();
        for (&r, &f) in self.thresholds.iter().zip(&self.fractions) {
            if r <= r_max {
                out.push((r, f));
                continue;
            }
            if let Some(&(r0, f0)) = out.last() {
                if r0 < r_max {
                    out.push((r_max, f0 + (f - f0) * (r_max - r0) / (r - r0)));
                }
            }
            break;
        }
        out
    }
}

/// Size, range and title of a CQC figure.
#[derive(Debug, Clone, PartialEq)]
pub struct PlotOptions {
    pub width: u32,
    pub height: u32,
    /// Right end of the error axis (diameter-normalised).
    pub r_max: f64,
    pub title: String,
}

impl Default for PlotOptions {
    fn default() -> Self {
        Self {
            width: 640,
            height: 480,
            r_max: 0.25,
            title: "CQC: correspondence quality".to_string(),
        }
    }
}

/// The smallest figure whose labels, legend and plot area still fit.
const MIN_SIZE: (u32, u32) = (200, 150);

/// The CQC figure as an SVG document.
pub fn cqc_svg(curves: &[CqcSeries], opts: &PlotOptions) -> Result<String, ReportError> {
    check(curves, opts)?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (opts.width, opts.height)).into_drawing_area();
        draw(&root, curves, opts)?;
    }
    Ok(svg)
}

/// The CQC figure as PNG bytes (8-bit RGB).
pub fn cqc_png(curves: &[CqcSeries], opts: &PlotOptions) -> Result<Vec<u8>, ReportError> {
    Ok(cqc_image(curves, opts)?.to_png())
}

/// The CQC figure as an RGB image (what [`cqc_png`] encodes).
pub fn cqc_image(curves: &[CqcSeries], opts: &PlotOptions) -> Result<Image, ReportError> {
    check(curves, opts)?;
    let mut rgb = vec![255u8; opts.width as usize * opts.height as usize * 3];
    {
        let root =
            BitMapBackend::with_buffer(&mut rgb, (opts.width, opts.height)).into_drawing_area();
        draw(&root, curves, opts)?;
    }
    Image::from_raw(opts.width, opts.height, rgb)
}

fn check_r_max(r_max: f64) -> Result<(), ReportError> {
    if !(r_max.is_finite() && r_max > 0.0) {
        return Err(ReportError::BadParameter {
            parameter: "r_max",
            value: r_max,
            expected: "a finite error > 0",
        });
    }
    Ok(())
}

fn check(curves: &[CqcSeries], opts: &PlotOptions) -> Result<(), ReportError> {
    check_r_max(opts.r_max)?;
    if opts.width < MIN_SIZE.0 || opts.height < MIN_SIZE.1 {
        return Err(ReportError::BadParameter {
            parameter: if opts.width < MIN_SIZE.0 {
                "width"
            } else {
                "height"
            },
            value: opts.width.min(opts.height) as f64,
            expected: "a figure of at least 200 x 150 pixels",
        });
    }
    if curves.is_empty() {
        return Err(ReportError::NoSeries);
    }
    if curves.len() > PALETTE.len() {
        return Err(ReportError::BadParameter {
            parameter: "curves",
            value: curves.len() as f64,
            expected: "at most 10 series (one distinct colour each)",
        });
    }
    curves.iter().try_for_each(CqcSeries::check)
}

/// Registers the embedded font once; plotters looks fonts up by family name.
fn ensure_font() -> Result<(), ReportError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular())
            .is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(ReportError::Font)
    }
}

fn draw_error(e: impl std::fmt::Display) -> ReportError {
    ReportError::Draw(e.to_string())
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    curves: &[CqcSeries],
    opts: &PlotOptions,
) -> Result<(), ReportError> {
    ensure_font()?;
    root.fill(&WHITE).map_err(draw_error)?;
    let mut chart = ChartBuilder::on(root)
        .caption(&opts.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0f64..opts.r_max, 0f64..1f64)
        .map_err(draw_error)?;
    chart
        .configure_mesh()
        .x_desc(X_LABEL)
        .y_desc(Y_LABEL)
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 15))
        .max_light_lines(1)
        .light_line_style(RGBColor(240, 240, 240))
        .bold_line_style(RGBColor(200, 200, 200))
        .draw()
        .map_err(draw_error)?;
    for (curve, &[r, g, b]) in curves.iter().zip(&PALETTE) {
        let style = RGBColor(r, g, b).stroke_width(2);
        chart
            .draw_series(LineSeries::new(curve.points(opts.r_max), style))
            .map_err(draw_error)?
            .label(curve.name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .label_font(("sans-serif", 14))
        .background_style(WHITE.mix(0.9))
        .border_style(RGBColor(160, 160, 160))
        .draw()
        .map_err(draw_error)?;
    root.present().map_err(draw_error)
}

#[cfg(test)]
#[path = "plot_tests.rs"]
mod tests;
