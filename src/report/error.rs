//! The one error type of the report module: every bad input names the parameter at fault.

use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum ReportError {
    #[error("no CQC series to plot (curves is empty)")]
    NoSeries,
    #[error("CQC series {series:?} has no points")]
    EmptySeries { series: String },
    #[error("CQC series {series:?} has {thresholds} thresholds but {fractions} fractions")]
    SeriesLength {
        series: String,
        thresholds: usize,
        fractions: usize,
    },
    #[error("CQC series {series:?}: {what} {index} is {value}, expected {expected}")]
    BadSeriesValue {
        series: String,
        what: &'static str,
        index: usize,
        value: f64,
        expected: &'static str,
    },
    #[error("{parameter} = {value} is invalid: {expected}")]
    BadParameter {
        parameter: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error("image size {width} x {height} is invalid: both must be at least 1")]
    ImageSize { width: u32, height: u32 },
    #[error("image data has {got} bytes, but {width} x {height} RGB needs {expected}")]
    ImageData {
        width: u32,
        height: u32,
        expected: usize,
        got: usize,
    },
    #[error("no images to put side by side")]
    NoImages,
    #[error("{got} vertex colours for a mesh of {expected} vertices")]
    ColourCount { expected: usize, got: usize },
    #[error("the mesh projects to a single point in this view: nothing to draw")]
    DegenerateProjection,
    #[error("map entry {vertex} is {target}, but the target has only {n_target} colours (valid: 0..{n_target})")]
    MapOutOfRange {
        vertex: usize,
        target: u32,
        n_target: usize,
    },
    #[error("the embedded plot font could not be loaded")]
    Font,
    #[error("drawing the plot failed: {0}")]
    Draw(String),
}
