//! Geodesics of a large shape through samples: the distances from s source vertices to every
//! vertex (s × n f32, O(n · s) memory instead of n²), every vertex's nearest source (its
//! Voronoi cell) and the distance oracle over them (docs/algorithm.md §2b).
//!
//! At 60k vertices the full matrix is 14 GB and O(n² log n) to march; from 1000–3000
//! farthest-point samples it is 0.2–0.7 GB, marched in parallel over the sources like the
//! matrix's rows. The sources need not be farthest-point samples: the evaluation marches from
//! the ground-truth targets it needs, through the same type, and reads exact distances.
//!
//! What a row gives is exactly a row of the full matrix before its symmetrisation (the same
//! march), so [`SampledDistances::among_samples`] is bit for bit the full matrix's s × s
//! block at the samples (both are ½(d(a→b) + d(b→a)) formed in f64).

use super::dijkstra::EdgeGraph;
use super::march::Workspace;
use super::matrix::Marcher;
use super::solver::GeodesicSolver;
use super::stage::GeodesicMethod;
use super::GeodesicError;
use crate::mesh::Mesh;
use rayon::prelude::*;

/// Owned sampled geodesics, as computed; [`SampledGeodesics::view`] reads them.
#[derive(Debug, Clone, PartialEq)]
pub struct SampledGeodesics {
    /// The source vertices, in order.
    pub samples: Vec<u32>,
    /// Row-major s × n: row r holds the distances from `samples[r]` to every vertex.
    pub distances: Vec<f32>,
    /// For each vertex, the row of its geodesically nearest sample (ties to the earlier row;
    /// a vertex no sample reaches gets the Euclidean-nearest sample, so every vertex has a cell).
    pub nearest: Vec<u32>,
}

impl SampledGeodesics {
    /// Marches from every vertex of `samples` (in parallel) on `mesh` by `method`.
    pub fn compute(
        mesh: &Mesh,
        method: GeodesicMethod,
        samples: Vec<u32>,
    ) -> Result<Self, GeodesicError> {
        super::march::check_sources(mesh.n_vertices(), &samples)?;
        let distances = match method {
            GeodesicMethod::FastMarching => rows(&GeodesicSolver::new(mesh), &samples),
            GeodesicMethod::EdgeDijkstra => rows(&EdgeGraph::new(mesh), &samples),
        };
        let nearest = nearest_rows(mesh, &samples, &distances);
        Ok(SampledGeodesics {
            samples,
            distances,
            nearest,
        })
    }

    pub fn view(&self) -> SampledDistances<'_> {
        SampledDistances {
            n: self.nearest.len(),
            samples: &self.samples,
            distances: &self.distances,
            nearest: &self.nearest,
        }
    }
}

/// The rows of `m` from `sources`, s × n f32.
fn rows<M: Marcher>(m: &M, sources: &[u32]) -> Vec<f32> {
    let n = m.n();
    let mut out = vec![0.0f32; sources.len() * n];
    out.par_chunks_mut(n)
        .zip(sources)
        .for_each_init(|| Workspace::new(n), |ws, (row, &s)| m.row(s, ws, row));
    out
}

/// Each vertex's nearest row: geodesically, or Euclidean where no row reaches it.
fn nearest_rows(mesh: &Mesh, samples: &[u32], distances: &[f32]) -> Vec<u32> {
    let n = mesh.n_vertices();
    let v = mesh.vertices();
    (0..n)
        .into_par_iter()
        .map(|x| {
            let mut best = (u32::MAX, f32::INFINITY);
            for r in 0..samples.len() {
                let d = distances[r * n + x];
                if d < best.1 {
                    best = (r as u32, d);
                }
            }
            if best.0 != u32::MAX {
                return best.0;
            }
            let mut euclid = (0u32, f64::INFINITY);
            for (r, &s) in samples.iter().enumerate() {
                let p = v[s as usize];
                let d: f64 = (0..3).map(|a| (p[a] - v[x][a]).powi(2)).sum();
                if d < euclid.1 {
                    euclid = (r as u32, d);
                }
            }
            euclid.0
        })
        .collect()
}

/// Why stored sampled geodesics cannot be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("sampled geodesics do not fit together: {0}")]
pub struct SampledShapeError(pub String);

/// A read-only view of sampled geodesics (it may sit on memory-mapped blobs).
#[derive(Debug, Clone, Copy)]
pub struct SampledDistances<'a> {
    n: usize,
    samples: &'a [u32],
    distances: &'a [f32],
    nearest: &'a [u32],
}

impl<'a> SampledDistances<'a> {
    /// Checks that the parts fit: s samples below n, s × n distances, n cells below s.
    pub fn new(
        samples: &'a [u32],
        distances: &'a [f32],
        nearest: &'a [u32],
    ) -> Result<Self, SampledShapeError> {
        let (s, n) = (samples.len(), nearest.len());
        if s == 0 || distances.len() != s * n {
            return Err(SampledShapeError(format!(
                "{s} samples, {n} vertices and {} distances (need s ≥ 1 and s × n)",
                distances.len()
            )));
        }
        if samples.iter().any(|&v| v as usize >= n) || nearest.iter().any(|&r| r as usize >= s) {
            return Err(SampledShapeError(
                "a sample or a cell index is out of range".into(),
            ));
        }
        Ok(SampledDistances {
            n,
            samples,
            distances,
            nearest,
        })
    }

    /// Vertices of the shape.
    pub fn n(&self) -> usize {
        self.n
    }

    /// The source vertices.
    pub fn samples(&self) -> &'a [u32] {
        self.samples
    }

    /// For each vertex, the row of its nearest sample.
    pub fn nearest(&self) -> &'a [u32] {
        self.nearest
    }

    /// The distances from `samples[r]` to every vertex.
    pub fn row(&self, r: usize) -> &'a [f32] {
        &self.distances[r * self.n..(r + 1) * self.n]
    }

    /// The s × s symmetrised distances between the samples (row-major), exactly the full
    /// matrix's entries at those vertices.
    pub fn among_samples(&self) -> Vec<f32> {
        let s = self.samples.len();
        let mut out = vec![0.0f32; s * s];
        out.par_chunks_mut(s).enumerate().for_each(|(a, row)| {
            let ra = self.row(a);
            for (b, o) in row.iter_mut().enumerate() {
                let (ab, ba) = (
                    ra[self.samples[b] as usize],
                    self.row(b)[self.samples[a] as usize],
                );
                *o = if a == b {
                    0.0
                } else {
                    ((ab as f64 + ba as f64) * 0.5) as f32
                };
            }
        });
        out
    }

    /// Each sample's cell area: the sum of `mass` (lumped vertex areas) over its cell.
    pub fn cell_areas(&self, mass: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.samples.len()];
        for (&r, &a) in self.nearest.iter().zip(mass) {
            out[r as usize] += a;
        }
        out
    }

    /// The largest finite distance from a sample: a lower bound of the geodesic diameter,
    /// short of it by at most [`SampledDistances::radius`].
    pub fn diameter(&self) -> f64 {
        super::matrix::diameter(self.distances) as f64
    }

    /// The covering radius: the largest distance from a vertex to its cell's sample
    /// (finite vertices only). The oracle's error is at most this.
    pub fn radius(&self) -> f64 {
        (0..self.n)
            .map(|x| self.row(self.nearest[x] as usize)[x])
            .filter(|d| d.is_finite())
            .fold(0.0f32, f32::max) as f64
    }

    /// The distance oracle `d(x, y) ≈ d(σ(x), y)` through x's cell sample σ(x): exact when x
    /// is a sample, otherwise off by at most d(x, σ(x)) (triangle inequality).
    pub fn distance(&self, x: usize, y: usize) -> f32 {
        let r = self.nearest[x] as usize;
        self.row(r)[y]
    }
}

#[cfg(test)]
#[path = "sampled_tests.rs"]
mod tests;
