//! The reference: the naive loop over f64 direct distances that every search's answer must
//! equal bit for bit, and the distance itself, which the exact re-checks (`prepared.rs`,
//! `screen.rs`) compute in the same order of summation so that their answers are this one's.

use faer::MatRef;
use rayon::prelude::*;

use super::{validate, KnnError, KnnScalar, Neighbor, RowMajor};

/// The reference the fast search must equal: for each query, a plain loop over the (allowed)
/// targets computing `Σ_k (q_k − t_k)²` in f64, keeping the first minimum. Parallel over
/// queries only. Used by the tests and as the benchmarks' baseline.
pub fn nearest_neighbors_brute_force<T: KnnScalar>(
    queries: MatRef<'_, T>,
    targets: MatRef<'_, T>,
    allowed: Option<&[bool]>,
) -> Result<Vec<Neighbor>, KnnError> {
    let ids = validate(queries, targets, allowed)?;
    let t = RowMajor::from_rows(targets, &ids);
    let q = RowMajor::from_rows(queries, &(0..queries.nrows() as u32).collect::<Vec<_>>());
    Ok((0..q.n)
        .into_par_iter()
        .map(|i| {
            let qi = q.row(i);
            let mut best = Neighbor {
                index: 0,
                squared_distance: f64::INFINITY,
            };
            for (k, &id) in ids.iter().enumerate() {
                let d2 = squared_distance(qi, t.row(k));
                if d2 < best.squared_distance {
                    best = Neighbor {
                        index: id,
                        squared_distance: d2,
                    };
                }
            }
            best
        })
        .collect())
}

/// The f64 distance both the brute force and the fast search's re-check use (same order of
/// summation, hence the same bits). f32 entries are promoted to f64 first.
pub(super) fn squared_distance<S: KnnScalar>(a: &[S], b: &[S]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x.to_f64() - y.to_f64()) * (x.to_f64() - y.to_f64()))
        .sum()
}
