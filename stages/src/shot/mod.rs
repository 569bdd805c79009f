//! SHOT descriptors (Signature of Histograms of OrienTations; Tombari, Salti & Di Stefano,
//! ECCV 2010) at every vertex: the input of the initial point maps (docs/algorithm.md §3–4).
//!
//! # Pipeline
//!
//! 1. **Normalise** the mesh: centre it at the vertex centroid and divide by the RMS distance
//!    of the vertices to it. This makes the descriptor invariant to translation and scale (and,
//!    through the local frames, to rotation) and makes the radius comparable across shapes.
//! 2. **Support radius** `R = radius_factor · √(total area of the normalised mesh)` (reference:
//!    `0.05`, the MATLAB code's `shot_radius = 5` per cent), used for both the local reference
//!    frame and the histogram.
//! 3. **Neighbours**: all vertices within Euclidean distance `R` (inclusive), by a k-d tree
//!    radius query (kiddo, squared Euclidean). The centre itself and vertices at the same
//!    position are not neighbours (their direction is undefined). Neighbours are sorted by
//!    (distance, position) — so every sum below runs in an order that does not depend on the
//!    vertex numbering, and shuffling the vertices shuffles the descriptors exactly.
//! 4. **Frame** ([`frame`]): weighted covariance, eigenvectors, majority-vote signs.
//! 5. **Histogram** ([`histogram`]): cosine between each neighbour's vertex normal
//!    ([`Mesh::vertex_normals`]) and the frame's z axis, 32 volumes × (nbins + 1) slots,
//!    interpolated as in the authors' code; neighbours with no normal (a vertex in no
//!    non-degenerate face) are skipped, as PCL skips NaN normals.
//! 6. **L2 normalisation**. A vertex with fewer than `min_neighbors` neighbours, or whose frame
//!    is undefined, gets the zero descriptor.
//!
//! Parallel over vertices with rayon; everything in f64, stored as f32.

pub mod eigen3;
pub mod frame;
pub mod histogram;
#[cfg(test)]
mod tests;

use crate::mesh::{dot, norm, scale, sub, Mesh};
use crate::stage::Stage;
use frame::{local_frame, LocalFrame, Offset};
use histogram::{accumulate, Sample, VOLUMES};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The SHOT stage (cache identity and parameters).
pub struct Shot;

impl Stage for Shot {
    const NAME: &'static str = "shot";
    const VERSION: u32 = 1;
    type Params = ShotParams;
}

/// Parameters of [`shot`]; `Default` is the reference configuration (352 values).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShotParams {
    /// Support radius as a fraction of √(area) of the normalised mesh.
    pub radius_factor: f64,
    /// Cosine bins; each volume stores `cosine_bins + 1` slots.
    pub cosine_bins: usize,
    /// Vertices with fewer neighbours (other than themselves) get the zero descriptor.
    pub min_neighbors: usize,
    /// The authors' cosine interpolation, which wraps the top bin's neighbour to bin 0 (see
    /// [`histogram`]); `false` interpolates between true neighbours.
    pub wrap_cosine_bins: bool,
}

impl Default for ShotParams {
    fn default() -> Self {
        Self {
            radius_factor: 0.05,
            cosine_bins: 10,
            min_neighbors: 3,
            wrap_cosine_bins: true,
        }
    }
}

impl ShotParams {
    /// Values per descriptor: 32 volumes × (cosine_bins + 1).
    pub fn descriptor_len(&self) -> usize {
        VOLUMES * (self.cosine_bins + 1)
    }
}

/// Why descriptors cannot be computed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ShotError {
    #[error("radius_factor must be a finite number > 0 (reference: 0.05), got {0}")]
    BadRadius(f64),
    #[error("cosine_bins must be at least 1 (reference: 10), got 0")]
    NoBins,
    #[error("all vertices coincide: the mesh has no extent to normalise")]
    NoExtent,
    #[error("the mesh has zero total area: the support radius would be 0")]
    NoArea,
    #[error("building the k-d tree over the vertices failed: {0}")]
    Tree(String),
}

/// Descriptors of every vertex, row-major: row `i` (`dim` values) belongs to vertex `i`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShotDescriptors {
    pub n: usize,
    pub dim: usize,
    pub values: Vec<f32>,
}

impl ShotDescriptors {
    pub fn row(&self, i: usize) -> &[f32] {
        &self.values[i * self.dim..(i + 1) * self.dim]
    }

    /// The `n × dim` matrix view (row-major storage), e.g. for [`crate::knn`].
    pub fn as_mat(&self) -> faer::MatRef<'_, f32> {
        faer::MatRef::from_row_major_slice(&self.values, self.n, self.dim)
    }
}

/// A mesh normalised as in step 1, with its support radius.
#[derive(Debug, Clone)]
pub struct Normalized {
    pub points: Vec<[f64; 3]>,
    pub normals: Vec<[f64; 3]>,
    pub radius: f64,
}

/// Step 1–2: centred, RMS-scaled positions, vertex normals and the support radius.
pub fn normalize(mesh: &Mesh, params: &ShotParams) -> Result<Normalized, ShotError> {
    if !(params.radius_factor.is_finite() && params.radius_factor > 0.0) {
        return Err(ShotError::BadRadius(params.radius_factor));
    }
    if params.cosine_bins == 0 {
        return Err(ShotError::NoBins);
    }
    let n = mesh.n_vertices() as f64;
    // Sums over the vertices in sorted-position order, so that the result — to the last bit —
    // does not depend on how the vertices are numbered.
    let mut sorted: Vec<[f64; 3]> = mesh.vertices().to_vec();
    sorted.sort_by(|a, b| {
        a[0].total_cmp(&b[0])
            .then(a[1].total_cmp(&b[1]))
            .then(a[2].total_cmp(&b[2]))
    });
    let mut centroid = [0.0; 3];
    for p in &sorted {
        for d in 0..3 {
            centroid[d] += p[d];
        }
    }
    let centroid = scale(centroid, 1.0 / n);
    let rms = (sorted
        .iter()
        .map(|&p| dot(sub(p, centroid), sub(p, centroid)))
        .sum::<f64>()
        / n)
        .sqrt();
    if rms.is_nan() || rms <= 0.0 {
        return Err(ShotError::NoExtent);
    }
    let points: Vec<[f64; 3]> = mesh
        .vertices()
        .iter()
        .map(|&p| scale(sub(p, centroid), 1.0 / rms))
        .collect();
    let area = mesh.total_area() / (rms * rms);
    if area.is_nan() || area <= 0.0 {
        return Err(ShotError::NoArea);
    }
    Ok(Normalized {
        points,
        normals: mesh.vertex_normals(),
        radius: params.radius_factor * area.sqrt(),
    })
}

/// The neighbours of every vertex within `radius`, excluding coincident points, sorted by
/// (distance, position); as vertex indices.
pub fn neighborhoods(points: &[[f64; 3]], radius: f64) -> Result<Vec<Vec<u32>>, ShotError> {
    let all: Vec<u32> = (0..points.len() as u32).collect();
    neighborhoods_at(points, &all, radius)
}

/// [`neighborhoods`] of the vertices `at` only, in that order.
fn neighborhoods_at(
    points: &[[f64; 3]],
    at: &[u32],
    radius: f64,
) -> Result<Vec<Vec<u32>>, ShotError> {
    let tree: ImmutableKdTree<f64, 3> =
        ImmutableKdTree::new_from_slice(points).map_err(|e| ShotError::Tree(format!("{e:?}")))?;
    let r2 = radius * radius;
    Ok(at
        .par_iter()
        .map(|&v| {
            let p = &points[v as usize];
            let found = tree
                .query(p)
                .within::<SquaredEuclidean<f64>>(r2)
                .unsorted()
                .execute();
            let mut nb: Vec<(f64, u32)> = found
                .into_iter()
                .map(|hit| {
                    (
                        dot(
                            sub(points[hit.item as usize], *p),
                            sub(points[hit.item as usize], *p),
                        ),
                        hit.item,
                    )
                })
                .filter(|&(d2, _)| d2 > 0.0 && d2 <= r2)
                .collect();
            nb.sort_by(|a, b| {
                a.0.total_cmp(&b.0).then_with(|| {
                    let (pa, pb) = (points[a.1 as usize], points[b.1 as usize]);
                    pa[0]
                        .total_cmp(&pb[0])
                        .then(pa[1].total_cmp(&pb[1]))
                        .then(pa[2].total_cmp(&pb[2]))
                })
            });
            nb.into_iter().map(|(_, i)| i).collect()
        })
        .collect())
}

/// The local reference frame of every vertex (`None`: too few neighbours or no frame); the
/// diagnostics the invariance tests use to tell well-defined frames from ambiguous ones.
pub fn local_frames(
    mesh: &Mesh,
    params: &ShotParams,
) -> Result<Vec<Option<LocalFrame>>, ShotError> {
    let norm_mesh = normalize(mesh, params)?;
    let nbhd = neighborhoods(&norm_mesh.points, norm_mesh.radius)?;
    Ok((0..mesh.n_vertices())
        .into_par_iter()
        .map(|i| frame_at(&norm_mesh, &nbhd[i], i, params))
        .collect())
}

fn offsets(points: &[[f64; 3]], nb: &[u32], i: usize) -> Vec<Offset> {
    nb.iter()
        .map(|&j| {
            let delta = sub(points[j as usize], points[i]);
            Offset {
                delta,
                distance: norm(delta),
            }
        })
        .collect()
}

fn frame_at(m: &Normalized, nb: &[u32], i: usize, params: &ShotParams) -> Option<LocalFrame> {
    if nb.len() < params.min_neighbors {
        return None;
    }
    local_frame(&offsets(&m.points, nb, i), m.radius)
}

/// SHOT descriptors at every vertex (see the module documentation): an `n × descriptor_len`
/// row-major f32 matrix; each row has unit L2 norm or is zero.
pub fn shot(mesh: &Mesh, params: &ShotParams) -> Result<ShotDescriptors, ShotError> {
    let all: Vec<u32> = (0..mesh.n_vertices() as u32).collect();
    shot_at(mesh, params, &all)
}

/// SHOT descriptors at the vertices `at` only (row r is vertex `at[r]`'s descriptor, the
/// same bits as row `at[r]` of [`shot`]): a large shape's samples need 1000 of its 63k.
pub fn shot_at(mesh: &Mesh, params: &ShotParams, at: &[u32]) -> Result<ShotDescriptors, ShotError> {
    let m = normalize(mesh, params)?;
    let nbhd = neighborhoods_at(&m.points, at, m.radius)?;
    let dim = params.descriptor_len();
    let mut values = vec![0f32; at.len() * dim];
    values.par_chunks_mut(dim).enumerate().for_each_init(
        || vec![0f64; dim],
        |hist, (r, out)| {
            let (nb, i) = (&nbhd[r], at[r] as usize);
            let Some(frame) = frame_at(&m, nb, i, params) else {
                return;
            };
            let samples: Vec<Sample> = offsets(&m.points, nb, i)
                .into_iter()
                .zip(nb)
                .map(|(o, &j)| Sample {
                    delta: o.delta,
                    distance: o.distance,
                    normal: m.normals[j as usize],
                })
                .filter(|s| s.normal != [0.0; 3])
                .collect();
            hist.iter_mut().for_each(|h| *h = 0.0);
            accumulate(
                hist,
                &frame,
                &samples,
                m.radius,
                params.cosine_bins,
                params.wrap_cosine_bins,
            );
            let l2 = hist.iter().map(|h| h * h).sum::<f64>().sqrt();
            if l2 > 0.0 {
                for (o, h) in out.iter_mut().zip(hist.iter()) {
                    *o = (h / l2) as f32;
                }
            }
        },
    );
    Ok(ShotDescriptors {
        n: at.len(),
        dim,
        values,
    })
}
