//! The report's building blocks: figures made from a run's results, with no file I/O.
//!
//! * [`plot`]: CQC curves (fraction of correspondences within a geodesic error) as SVG text or
//!   PNG bytes, drawn with `plotters`.
//! * [`raster`]: a small software rasteriser that draws a vertex-coloured mesh to an [`Image`]
//!   (orthographic, z-buffered, Lambert-shaded), so colour-transfer figures need no GPU, window
//!   or external renderer.
//! * [`colour`]: the colour function of a shape (position → colour) and its pull-back through
//!   a point map, shared by the report and `cycomatch export`.
//! * [`image`]: the RGB image type both produce, PNG encoding and side-by-side composition.
//!
//! Everything here returns bytes or strings; writing them (HTML with embedded data URIs, PNG
//! files) is the caller's business. The HTML page is laid out by [`html`] from what the
//! `report` command computed.

pub mod colour;
mod error;
pub mod html;
pub mod image;
pub mod plot;
pub mod raster;

pub use error::ReportError;
pub use image::{side_by_side, Image};
pub use plot::{cqc_png, cqc_svg, CqcSeries, PlotOptions};
pub use raster::{render, View};
