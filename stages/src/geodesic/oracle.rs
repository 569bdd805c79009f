//! One way to ask for a geodesic distance, whether the shape has its full matrix or only
//! sampled rows (docs/algorithm.md §2b), so that the evaluation works on either.

use super::sampled::SampledDistances;
use crate::fmap::DistanceMatrix;
use std::collections::HashMap;

/// Geodesic distances between vertices of one shape.
pub trait DistanceOracle {
    /// Vertices of the shape.
    fn n(&self) -> usize;
    /// The distance from `from` to `to`. Exact for a full matrix; for sampled rows exact when
    /// `from` is a source vertex, and otherwise off by at most `from`'s distance to its
    /// cell's source ([`SampledDistances::distance`]).
    fn distance(&self, from: usize, to: usize) -> f32;
}

/// Entry (to, from): the one the evaluation has always read, `d(T(x), T*(x))` at row T(x),
/// so a caller's matrix that is not exactly symmetric (Python's `geodesic_error` takes any)
/// gives the bits it gave before; the stage's matrices are symmetric anyway.
impl DistanceOracle for DistanceMatrix<'_> {
    fn n(&self) -> usize {
        DistanceMatrix::n(self)
    }
    fn distance(&self, from: usize, to: usize) -> f32 {
        self.get(to, from)
    }
}

impl<T: DistanceOracle + ?Sized> DistanceOracle for &T {
    fn n(&self) -> usize {
        (**self).n()
    }
    fn distance(&self, from: usize, to: usize) -> f32 {
        (**self).distance(from, to)
    }
}

impl DistanceOracle for super::SampledGeodesics {
    fn n(&self) -> usize {
        self.nearest.len()
    }
    fn distance(&self, from: usize, to: usize) -> f32 {
        self.view().distance(from, to)
    }
}

impl DistanceOracle for SampledDistances<'_> {
    fn n(&self) -> usize {
        SampledDistances::n(self)
    }
    fn distance(&self, from: usize, to: usize) -> f32 {
        SampledDistances::distance(self, from, to)
    }
}

/// The distances of a given list of vertex pairs only, each marched exactly
/// ([`super::GeodesicSolver::distances_between`]): what evaluating maps at a few points on a
/// large shape needs. Asking for a pair that was not computed is a programming error (panics).
#[derive(Debug, Clone)]
pub struct PairDistances {
    n: usize,
    known: HashMap<(u32, u32), f32>,
}

impl PairDistances {
    /// Marches `pairs` (from, to) on `mesh` by fast marching.
    pub fn compute(
        mesh: &crate::mesh::Mesh,
        pairs: &[(u32, u32)],
    ) -> Result<Self, super::GeodesicError> {
        let mut unique = pairs.to_vec();
        unique.sort_unstable();
        unique.dedup();
        let d = super::GeodesicSolver::new(mesh).distances_between(&unique)?;
        Ok(PairDistances {
            n: mesh.n_vertices(),
            known: unique
                .into_iter()
                .zip(d.into_iter().map(|d| d as f32))
                .collect(),
        })
    }
}

impl DistanceOracle for PairDistances {
    fn n(&self) -> usize {
        self.n
    }
    fn distance(&self, from: usize, to: usize) -> f32 {
        *self
            .known
            .get(&(from as u32, to as u32))
            .expect("PairDistances: a pair that was not computed")
    }
}
