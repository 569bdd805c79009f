//! One way to ask for a geodesic distance, whether the shape has its full matrix or only
//! sampled rows (docs/algorithm.md §2b), so that the evaluation works on either.

use super::sampled::SampledDistances;
use crate::fmap::DistanceMatrix;

/// Geodesic distances between vertices of one shape.
pub trait DistanceOracle {
    /// Vertices of the shape.
    fn n(&self) -> usize;
    /// The distance from `from` to `to`. Exact for a full matrix; for sampled rows exact when
    /// `from` is a source vertex, and otherwise off by at most `from`'s distance to its
    /// cell's source ([`SampledDistances::distance`]).
    fn distance(&self, from: usize, to: usize) -> f32;
}

impl DistanceOracle for DistanceMatrix<'_> {
    fn n(&self) -> usize {
        DistanceMatrix::n(self)
    }
    fn distance(&self, from: usize, to: usize) -> f32 {
        self.get(from, to)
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
