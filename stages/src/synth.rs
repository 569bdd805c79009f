//! The built-in synthetic collection: near-isometric deformations of one asymmetric closed
//! surface, each with its vertex order shuffled, with exact ground truth.
//!
//! The base surface is an icosphere pushed out into an ellipsoid with distinct axes and a
//! handful of smooth bumps of different sizes at random directions, so it has no intrinsic
//! symmetry and matching is well posed. Each shape bends the base along its long axis and
//! twists it about that axis by small random amounts (near-isometric for a body this slender),
//! then applies a random rigid motion and a random vertex permutation. Everything derives from
//! one seed through SplitMix64, so the same parameters give the same bytes.

use crate::mesh::{dot, norm, Mesh};
use crate::primitives;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SynthParams {
    /// Number of shapes.
    pub shapes: usize,
    pub seed: u64,
    /// Icosphere subdivisions of the base surface: 4 gives 2562 vertices, 5 gives 10242.
    pub subdivisions: u32,
    /// Largest bend, as the angle (radians) the long axis turns through end to end.
    pub max_bend: f64,
    /// Largest twist (radians) between the two ends.
    pub max_twist: f64,
}

impl Default for SynthParams {
    fn default() -> Self {
        SynthParams {
            shapes: 6,
            seed: 1,
            subdivisions: 4,
            max_bend: 1.2,
            max_twist: 0.8,
        }
    }
}

/// One generated shape.
#[derive(Debug, Clone)]
pub struct SynthShape {
    pub name: String,
    pub mesh: Mesh,
    /// `template[k]` is this shape's vertex for point k of the common template (the base
    /// surface): line k of the shape's `.vts` file, 0-based.
    pub template: Vec<u32>,
}

/// SplitMix64: tiny, fast, and the same everywhere.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// A uniformly random unit vector.
    pub fn direction(&mut self) -> [f64; 3] {
        loop {
            let p = [
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
            ];
            let l = norm(p);
            if l > 1e-3 && l <= 1.0 {
                return p.map(|c| c / l);
            }
        }
    }

    /// A uniformly random permutation of 0..n (Fisher–Yates).
    pub fn permutation(&mut self, n: usize) -> Vec<u32> {
        let mut p: Vec<u32> = (0..n as u32).collect();
        for i in (1..n).rev() {
            let j = (self.next_u64() % (i as u64 + 1)) as usize;
            p.swap(i, j);
        }
        p
    }

    /// A uniformly random rotation matrix (from a random unit quaternion).
    pub fn rotation(&mut self) -> [[f64; 3]; 3] {
        let (u1, u2, u3) = (self.uniform(), self.uniform(), self.uniform());
        let tau = std::f64::consts::TAU;
        let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
        let (w, x, y, z) = (
            a * (tau * u2).sin(),
            a * (tau * u2).cos(),
            b * (tau * u3).sin(),
            b * (tau * u3).cos(),
        );
        [
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - w * z),
                2.0 * (x * z + w * y),
            ],
            [
                2.0 * (x * y + w * z),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - w * x),
            ],
            [
                2.0 * (x * z - w * y),
                2.0 * (y * z + w * x),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ]
    }
}

pub fn rotate(r: &[[f64; 3]; 3], p: [f64; 3]) -> [f64; 3] {
    [dot(r[0], p), dot(r[1], p), dot(r[2], p)]
}

/// The asymmetric base surface (long axis x, about 3.2 units long).
pub fn base_surface(params: &SynthParams) -> Mesh {
    let mut rng = SplitMix64::new(params.seed ^ 0xBA5E);
    let bumps: Vec<([f64; 3], f64, f64)> = (0..7)
        .map(|i| {
            let dir = rng.direction();
            let width = 0.18 + 0.07 * i as f64;
            let height = rng.range(0.15, 0.45);
            (dir, width, height)
        })
        .collect();
    let axes = [1.6, 0.75, 0.55];
    primitives::icosphere(params.subdivisions)
        .map_vertices(|p| {
            let r = 1.0
                + bumps
                    .iter()
                    .map(|(d, w, h)| {
                        let angle = dot(p, *d).clamp(-1.0, 1.0).acos();
                        h * (-(angle / w).powi(2)).exp()
                    })
                    .sum::<f64>();
            [p[0] * axes[0] * r, p[1] * axes[1] * r, p[2] * axes[2] * r]
        })
        .expect("finite deformation")
}

/// Bends the x axis into a circular arc through `bend` radians and twists about it by `twist`.
fn bend_and_twist(p: [f64; 3], half_length: f64, bend: f64, twist: f64) -> [f64; 3] {
    let t = p[0] / half_length; // −1..1 along the body
    let (s, c) = (0.5 * twist * t).sin_cos();
    let (y, z) = (c * p[1] - s * p[2], s * p[1] + c * p[2]);
    if bend.abs() < 1e-9 {
        return [p[0], y, z];
    }
    let radius = 2.0 * half_length / bend; // arc length of the axis is preserved
    let theta = p[0] / radius;
    let r = radius - z;
    [r * theta.sin(), y, radius - r * theta.cos()]
}

/// Generates the collection.
pub fn synth_collection(params: &SynthParams) -> Vec<SynthShape> {
    let base = base_surface(params);
    let half_length = base
        .vertices()
        .iter()
        .map(|p| p[0].abs())
        .fold(0.0, f64::max);
    let mut rng = SplitMix64::new(params.seed);
    (0..params.shapes)
        .map(|i| {
            let bend = rng.range(-params.max_bend, params.max_bend);
            let twist = rng.range(-params.max_twist, params.max_twist);
            let rotation = rng.rotation();
            let shift = [
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
            ];
            let posed = base
                .map_vertices(|p| {
                    let q = rotate(&rotation, bend_and_twist(p, half_length, bend, twist));
                    [q[0] + shift[0], q[1] + shift[1], q[2] + shift[2]]
                })
                .expect("finite deformation");
            let template = rng.permutation(base.n_vertices());
            SynthShape {
                name: format!("synth_{i:02}"),
                mesh: posed.permuted(&template),
                template,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn edge_lengths(m: &Mesh, template: &[u32]) -> Vec<f64> {
        // Edge lengths in template order, so shapes can be compared.
        let mut inverse = vec![0u32; template.len()];
        for (k, &v) in template.iter().enumerate() {
            inverse[v as usize] = k as u32;
        }
        let mut edges: Vec<(u32, u32, f64)> = m
            .faces()
            .iter()
            .flat_map(|f| [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])])
            .map(|(a, b)| {
                let (ta, tb) = (inverse[a as usize], inverse[b as usize]);
                let d = norm(crate::mesh::sub(
                    m.vertices()[a as usize],
                    m.vertices()[b as usize],
                ));
                (ta.min(tb), ta.max(tb), d)
            })
            .collect();
        edges.sort_by_key(|e| (e.0, e.1));
        edges.dedup_by(|x, y| (x.0, x.1) == (y.0, y.1));
        edges.into_iter().map(|e| e.2).collect()
    }

    #[test]
    fn deterministic_and_exact_ground_truth() {
        let p = SynthParams {
            shapes: 3,
            ..Default::default()
        };
        let a = synth_collection(&p);
        let b = synth_collection(&p);
        let base = base_surface(&p);
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.mesh, y.mesh);
            assert_eq!(x.template, y.template);
            // The template map carries the base's triangles onto the shape's exactly.
            let mapped: Vec<[u32; 3]> = base
                .faces()
                .iter()
                .map(|f| f.map(|v| x.template[v as usize]))
                .collect();
            assert_eq!(mapped, x.mesh.faces());
        }
        let other = synth_collection(&SynthParams { seed: 2, ..p });
        assert_ne!(other[0].mesh, a[0].mesh);
    }

    #[test]
    fn near_isometric() {
        let shapes = synth_collection(&SynthParams {
            shapes: 4,
            ..Default::default()
        });
        let reference = edge_lengths(&shapes[0].mesh, &shapes[0].template);
        for s in &shapes[1..] {
            let e = edge_lengths(&s.mesh, &s.template);
            let rel: f64 = e
                .iter()
                .zip(&reference)
                .map(|(a, b)| (a - b).abs() / b)
                .sum::<f64>()
                / e.len() as f64;
            assert!(rel < 0.08, "mean relative edge-length change {rel}");
            assert!(rel > 1e-4, "shapes must differ: {rel}");
        }
    }
}
