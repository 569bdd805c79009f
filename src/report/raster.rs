//! A software rasteriser for colour-transfer figures: a vertex-coloured mesh, seen
//! orthographically, drawn into an RGB [`Image`].
//!
//! Why our own: the report must render on a headless machine with `cargo` alone (no GPU, no
//! window system, no external renderer), and a figure needs only the basics — a z-buffer,
//! barycentric (Gouraud) interpolation of the vertex colours, and a Lambert factor per face so
//! the shape reads as 3D. Orthographic projection keeps depth and colour interpolation exactly
//! linear in screen space, so no perspective correction is needed.
//!
//! Conventions. The camera looks at the mesh from the front, along −z, with +y up and +x to the
//! right (how the FAUST scans are stored). [`View::azimuth_deg`] orbits the camera about
//! the up axis towards +x (90° looks from the +x side, 180° shows the back),
//! [`View::elevation_deg`] then raises it towards +y (90° looks down from above). The projected
//! bounding box of the vertices that faces use is scaled uniformly to fill the image less a
//! margin, and centred. Pixel (i, j) is covered by a triangle when its centre (i + ½, j + ½) is inside.
//! Lighting is two-sided (`|n·l|`), so meshes with inverted or inconsistent winding are not
//! drawn black.

use super::{Image, ReportError};
use crate::stages::mesh::{cross, dot, norm, sub};
use crate::stages::Mesh;

/// How to look at a mesh. `View::default()` is the front view at 400 × 400.
#[derive(Debug, Clone, PartialEq)]
pub struct View {
    pub width: u32,
    pub height: u32,
    /// Camera orbit about the up (+y) axis, degrees, towards +x.
    pub azimuth_deg: f64,
    /// Camera elevation towards +y after the azimuth, degrees.
    pub elevation_deg: f64,
    /// Empty border on each side, as a fraction of the image size, in [0, 0.5).
    pub margin: f64,
    /// Direction towards the light in camera coordinates (x right, y up, z towards the viewer);
    /// need not be unit length.
    pub light: [f64; 3],
    /// Shading factor = ambient + diffuse · |n · l|, applied to the interpolated vertex colour.
    pub ambient: f64,
    pub diffuse: f64,
    pub background: [u8; 3],
}

impl Default for View {
    fn default() -> Self {
        Self {
            width: 400,
            height: 400,
            azimuth_deg: 0.0,
            elevation_deg: 0.0,
            margin: 0.05,
            // Mostly from the camera, a little from the upper left: faces turned to the viewer
            // are bright, the silhouette darkens, and relief shows.
            light: [-0.3, 0.4, 1.0],
            ambient: 0.3,
            diffuse: 0.7,
            background: [255, 255, 255],
        }
    }
}

impl View {
    /// The default view of `width × height` from the given azimuth and elevation.
    pub fn orbit(width: u32, height: u32, azimuth_deg: f64, elevation_deg: f64) -> Self {
        Self {
            width,
            height,
            azimuth_deg,
            elevation_deg,
            ..Self::default()
        }
    }

    fn check(&self) -> Result<(), ReportError> {
        if self.width == 0 || self.height == 0 {
            return Err(ReportError::ImageSize {
                width: self.width,
                height: self.height,
            });
        }
        let finite = |parameter, value: f64| {
            if value.is_finite() {
                Ok(())
            } else {
                Err(ReportError::BadParameter {
                    parameter,
                    value,
                    expected: "a finite number",
                })
            }
        };
        finite("view.azimuth_deg", self.azimuth_deg)?;
        finite("view.elevation_deg", self.elevation_deg)?;
        if !(0.0..0.5).contains(&self.margin) {
            return Err(ReportError::BadParameter {
                parameter: "view.margin",
                value: self.margin,
                expected: "a fraction in [0, 0.5)",
            });
        }
        for (parameter, value) in [
            ("view.ambient", self.ambient),
            ("view.diffuse", self.diffuse),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ReportError::BadParameter {
                    parameter,
                    value,
                    expected: "a finite number ≥ 0",
                });
            }
        }
        let l = norm(self.light);
        if !(l.is_finite() && l > 0.0) {
            return Err(ReportError::BadParameter {
                parameter: "view.light",
                value: l,
                expected: "a finite, non-zero direction (this is its length)",
            });
        }
        Ok(())
    }

    /// World → camera rotation: Rx(elevation) · Ry(−azimuth), as rows.
    fn rotation(&self) -> [[f64; 3]; 3] {
        let (sa, ca) = (-self.azimuth_deg).to_radians().sin_cos();
        let (se, ce) = self.elevation_deg.to_radians().sin_cos();
        let ry = [[ca, 0.0, sa], [0.0, 1.0, 0.0], [-sa, 0.0, ca]];
        let rx = [[1.0, 0.0, 0.0], [0.0, ce, -se], [0.0, se, ce]];
        std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| rx[i][k] * ry[k][j]).sum()))
    }
}

/// Draws `mesh` with one colour per vertex (`colours[v]` for vertex `v`) as seen from `view`.
pub fn render(mesh: &Mesh, colours: &[[u8; 3]], view: &View) -> Result<Image, ReportError> {
    view.check()?;
    if colours.len() != mesh.n_vertices() {
        return Err(ReportError::ColourCount {
            expected: mesh.n_vertices(),
            got: colours.len(),
        });
    }
    let rot = view.rotation();
    let cam: Vec<[f64; 3]> = mesh
        .vertices()
        .iter()
        .map(|p| std::array::from_fn(|i| (0..3).map(|k| rot[i][k] * p[k]).sum()))
        .collect();
    let (w, h) = (view.width as f64, view.height as f64);
    let screen = fit(&cam, mesh.faces(), w, h, view.margin)?;
    let light = {
        let l = norm(view.light);
        view.light.map(|c| c / l)
    };
    let mut depth = vec![f64::NEG_INFINITY; view.width as usize * view.height as usize];
    let mut image = Image::filled(view.width, view.height, view.background)?;
    let colours: Vec<[f64; 3]> = colours.iter().map(|c| c.map(f64::from)).collect();
    for face in mesh.faces() {
        let [a, b, c] = face.map(|v| v as usize);
        let n = cross(sub(cam[b], cam[a]), sub(cam[c], cam[a]));
        let n_len = norm(n);
        if n_len == 0.0 {
            continue; // degenerate face: no area, no normal
        }
        let shade = view.ambient + view.diffuse * (dot(n, light) / n_len).abs();
        let tri = Triangle {
            xy: [screen[a], screen[b], screen[c]],
            z: [cam[a][2], cam[b][2], cam[c][2]],
            colour: [colours[a], colours[b], colours[c]].map(|c| c.map(|v| v * shade)),
        };
        tri.draw(&mut image, &mut depth);
    }
    Ok(image)
}

/// Pixel coordinates (x right, y down) of the camera-space points: the xy bounding box of the
/// vertices that faces use (an unreferenced stray vertex, common in raw scans, must not shrink
/// the figure) scaled uniformly into the image less the margin, and centred.
fn fit(
    cam: &[[f64; 3]],
    faces: &[[u32; 3]],
    w: f64,
    h: f64,
    margin: f64,
) -> Result<Vec<[f64; 2]>, ReportError> {
    let mut used = vec![false; cam.len()];
    for f in faces {
        for &v in f {
            used[v as usize] = true;
        }
    }
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in cam.iter().zip(&used).filter(|(_, &u)| u).map(|(p, _)| p) {
        for d in 0..2 {
            lo[d] = lo[d].min(p[d]);
            hi[d] = hi[d].max(p[d]);
        }
    }
    let extent = [hi[0] - lo[0], hi[1] - lo[1]];
    // A single point (or a tiny one far from the origin, which f64 cannot resolve) fills no
    // pixel at any scale.
    let magnitude = lo.iter().chain(&hi).fold(0.0f64, |m, c| m.max(c.abs()));
    // (Coordinates are finite: `Mesh` checks them, and a rotation keeps them so.)
    if extent[0].max(extent[1]) <= 1e-12 * magnitude.max(f64::MIN_POSITIVE) {
        return Err(ReportError::DegenerateProjection);
    }
    let avail = [w * (1.0 - 2.0 * margin), h * (1.0 - 2.0 * margin)];
    let scale = (0..2)
        .filter(|&d| extent[d] > 0.0)
        .map(|d| avail[d] / extent[d])
        .fold(f64::INFINITY, f64::min);
    let centre = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
    Ok(cam
        .iter()
        .map(|p| {
            [
                0.5 * w + scale * (p[0] - centre[0]),
                0.5 * h - scale * (p[1] - centre[1]),
            ]
        })
        .collect())
}

/// One screen-space triangle with per-corner depth (larger = nearer) and shaded colour.
struct Triangle {
    xy: [[f64; 2]; 3],
    z: [f64; 3],
    colour: [[f64; 3]; 3],
}

impl Triangle {
    fn draw(&self, image: &mut Image, depth: &mut [f64]) {
        let [p0, p1, p2] = self.xy;
        let area = edge(p0, p1, p2);
        if area == 0.0 || !area.is_finite() {
            return; // edge-on in this view
        }
        let (width, height) = (image.width() as i64, image.height() as i64);
        // Pixels whose centres can lie inside: i + ½ ∈ [min x, max x].
        let range = |d: usize, limit: i64| {
            let lo = self.xy.iter().map(|p| p[d]).fold(f64::INFINITY, f64::min);
            let hi = self
                .xy
                .iter()
                .map(|p| p[d])
                .fold(f64::NEG_INFINITY, f64::max);
            let first = ((lo - 0.5).ceil() as i64).max(0);
            let last = ((hi - 0.5).floor() as i64).min(limit - 1);
            (first, last)
        };
        let (x0, x1) = range(0, width);
        let (y0, y1) = range(1, height);
        // A hair of tolerance so that pixel centres exactly on a shared edge are not lost to
        // rounding between the two triangles; the z-buffer settles any double cover.
        let tolerance = -1e-9;
        for y in y0..=y1 {
            for x in x0..=x1 {
                let p = [x as f64 + 0.5, y as f64 + 0.5];
                let b = [
                    edge(p1, p2, p) / area,
                    edge(p2, p0, p) / area,
                    edge(p0, p1, p) / area,
                ];
                if b.iter().any(|&t| t < tolerance) {
                    continue;
                }
                let z = b[0] * self.z[0] + b[1] * self.z[1] + b[2] * self.z[2];
                let at = (y * width + x) as usize;
                if z <= depth[at] {
                    continue;
                }
                depth[at] = z;
                let rgb: [u8; 3] = std::array::from_fn(|k| {
                    (b[0] * self.colour[0][k] + b[1] * self.colour[1][k] + b[2] * self.colour[2][k])
                        .round()
                        .clamp(0.0, 255.0) as u8
                });
                image.set_pixel(x as u32, y as u32, rgb);
            }
        }
    }
}

/// Twice the signed area of (a, b, p): positive when p is left of a → b (y down: clockwise).
fn edge(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
}

#[cfg(test)]
#[path = "raster_tests.rs"]
mod tests;
