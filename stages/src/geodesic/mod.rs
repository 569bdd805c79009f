//! Geodesic distances on triangle meshes (docs/algorithm.md §2).
//!
//! The reference computes, for every shape, the dense matrix of geodesic distances by
//! first-order fast marching (Kimmel & Sethian, "Computing geodesic paths on manifolds",
//! PNAS 1998) from every vertex, symmetrised as ½(D + Dᵀ) since marching from i to j and from
//! j to i differ by the scheme's error. This module does the same:
//!
//! | piece | file | why it is shaped this way |
//! |---|---|---|
//! | vertex → face CSR, face dedup | `adjacency.rs` | real data repeats faces and has index-degenerate ones |
//! | obtuse unfolding | `unfold.rs` | an obtuse corner has no valid two-point update of its own |
//! | stencils (inverse Gram per corner) | `solver.rs` | all geometry precomputed once per mesh |
//! | the march | `march.rs` | flat arrays, reused scratch, no allocation per source |
//! | lazy-deletion heap | `heap.rs` | ties by index: results are a function of the input only |
//! | all-pairs, symmetrisation, diameter | `matrix.rs` | caller-provided buffer, O(n) extra per thread |
//! | edge-graph Dijkstra | `dijkstra.rs` | the baseline fast marching must beat |
//! | the stage | `stage.rs` | `geodesics`, method = fast marching by default |
//! | farthest-point samples | `sampling.rs` | large shapes: which vertices to march from |
//! | rows from samples, cells | `sampled.rs` | large shapes: O(n · s) instead of n² |
//! | distance oracle | `oracle.rs` | the evaluation reads either form |
//!
//! Robustness, and what the output means on imperfect meshes:
//! * **Several components / unreferenced vertices**: a vertex no edge path links to a source is
//!   at `+inf` (so the matrix has `+inf` blocks between components); [`diameter`] ignores them.
//! * **Duplicate faces** (either winding) are marched once; **non-manifold edges** are used by
//!   every face around them (distances are finite across them) and stop an unfolding.
//! * **Degenerate faces** (repeated index or no area) keep their edges as paths but give no
//!   two-point update. **Boundaries** need nothing special (the unfolding stops there).
//!
//! Accuracy: first order, error O(h) in the edge length h. Measured (tests): on icosphere(5)
//! the mean |d − great circle| is 0.0093 (0.30 % of π), against 0.0997 (3.2 % of π) for edge
//! Dijkstra; on flat grids, beyond four edge lengths from the source, the relative error
//! against Euclidean distance is at most 3 % (regular grid) to 7 % (sheared grid with obtuse
//! triangles, unfolded), 1–1.4 % on average. It is largest near the source, where the front's
//! curvature is not resolved by a plane wave per triangle.
//!
//! Speed (BENCHMARKS.md, "Geodesics"): about 1.2 ms per source on a 5k mesh on one core,
//! 4–5× faster than potpourri3d's fast marching; peak memory is the matrix plus a few MB.
//! The heat method was not added: fast marching is the reference's choice and already meets
//! the time target.

mod adjacency;
mod dijkstra;
mod heap;
mod march;
mod matrix;
mod oracle;
mod sampled;
mod sampling;
mod solver;
mod stage;
mod unfold;

#[cfg(test)]
mod tests;

pub use dijkstra::EdgeGraph;
pub use march::Workspace;
pub use matrix::{diameter, symmetrize_in_place};
pub use oracle::{DistanceOracle, PairDistances};
pub use sampled::{SampledDistances, SampledGeodesics, SampledShapeError};
pub use sampling::farthest_point_samples;
pub use solver::{GeodesicSolver, SolverStats};
pub use stage::{GeodesicMethod, GeodesicParams, Geodesics};

use crate::mesh::Mesh;
use thiserror::Error;

/// Why a geodesic query cannot be answered.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum GeodesicError {
    #[error("no source vertex given: pass at least one vertex index")]
    NoSources,
    #[error("source vertex {vertex} is out of range: the mesh has {n_vertices} vertices (valid: 0..{n_vertices})")]
    SourceOutOfRange { vertex: u32, n_vertices: usize },
    #[error("the output buffer has {got} entries but the mesh has {expected} vertices: pass one entry per vertex")]
    OutputLength { expected: usize, got: usize },
    #[error(
        "the matrix buffer has {got} entries but a mesh of {n} vertices needs n × n = {expected}"
    )]
    MatrixLength {
        n: usize,
        expected: usize,
        got: usize,
    },
    #[error("an n × n matrix for n = {n} vertices does not fit in this machine's address space")]
    TooLarge { n: usize },
}

/// Fast-marching distance from the nearest of `sources` to every vertex of `mesh`
/// (`+inf` where unreachable). Prepare a [`GeodesicSolver`] instead when querying repeatedly.
pub fn distances_from(mesh: &Mesh, sources: &[u32]) -> Result<Vec<f64>, GeodesicError> {
    GeodesicSolver::new(mesh).distances_from(sources)
}

/// The symmetrised all-pairs fast-marching matrix of `mesh`, f32 row-major n × n.
pub fn distance_matrix(mesh: &Mesh) -> Result<Vec<f32>, GeodesicError> {
    GeodesicSolver::new(mesh).distance_matrix()
}
