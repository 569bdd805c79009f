//! Exact nearest neighbours between two point sets in 1–1000 dimensions: the matcher's hot loop
//! (SHOT initial maps in 352-d, spectral point maps in 30–500-d).
//!
//! # Method
//!
//! k-d trees lose to brute force above ~30 dimensions (docs/numerics.md §5), so this is brute force
//! organised as a matrix product: `‖q − t‖² = ‖q‖² − 2 q·t + ‖t‖²`, and `‖q‖²` is constant per
//! query, so the nearest target minimises `s(t) = ‖t‖² − 2 q·t`. The dot products of a block of
//! queries with all targets are one f32 GEMM (faer, sequential inside); the blocks run in
//! parallel with rayon.
//!
//! Layout: targets are packed as an `n × d` column-major f32 matrix `T` and the queries as the
//! transposed `d × m` matrix `Qᵀ`; a block of `b` queries is then `b` *contiguous* columns of
//! `Qᵀ`, and the product `T · Qᵀ[:, block]` is `n × b` column-major, so the scores of one query
//! against all targets are one contiguous column: the scan below streams it.
//!
//! # Exactness
//!
//! f32 rounds, so the GEMM's argmin can differ from the true one when two targets are nearly
//! equidistant. The answer is made *exact* — equal to [`nearest_neighbors_brute_force`], the
//! naive loop over f64 direct distances `Σ_k (q_k − t_k)²` with the smallest index winning
//! ties — by a certified candidate filter:
//!
//! * the f32 data are centred at the targets' mean (distances are translation invariant, and
//!   the f32 error scales with the norms, so centring matters for data far from the origin);
//! * every f32 score is within `E = c · (‖q‖ + max_t ‖t‖)²` (centred norms) of the exact one,
//!   with `c = 4 (d + 4) u`, `u = 2⁻²⁴`: rounding the inputs to f32 moves `‖q − t‖²` by at most
//!   `≈ 2u (‖q‖ + ‖t‖)²`, an f32 dot product of length `d` errs by at most `γ_d ‖q‖ ‖t‖`
//!   (`γ_d ≈ d u`), the norm and subtraction by a few `u (‖q‖ + ‖t‖)²`; `c` is twice the sum.
//!   The f64 arithmetic (centring, and the brute force's own rounding) adds the same bound
//!   with `u = 2⁻⁵²` on the raw norms;
//! * so the brute-force winner's f32 score is at most `min s + 2E`; every target with an f32
//!   score in `[min s, min s + 2E]` is a candidate, and the candidates (typically 1–3) are
//!   re-ranked by the same f64 direct distance, in the same summation order, as the naive loop.
//!
//! The result is therefore identical to the naive loop, bit for bit in the returned distance.
//!
//! # The bf16 filter
//!
//! Where the CPU has Intel AMX (`knn/amx.rs`), the filter's dot products are bf16 products on
//! the tile unit instead of the f32 GEMM, about five times faster. Its extra error has a
//! bound per query (from the norms of the bf16 rounding residuals, `amx.rs`), which is added
//! to `E` with the same factor 2; the candidates grow from 1–3 to some 2–35 per query, and
//! the answers stay the naive loop's. So the choice of filter changes no answer and no
//! cached result, only the time (`CYCOMATCH_NO_AMX=1` forces the f32 filter).
//!
//! # Repeated searches
//!
//! [`MovingTargets`] (`knn/moving.rs`) answers the same queries against targets that change a
//! little from call to call (the point maps of an iterative refinement) from lower bounds kept
//! between calls, with the same exact answers; see there.
//!
//! # Files
//!
//! * this file: the public API (the three searches, [`Neighbor`], [`KnnError`], [`KnnScalar`])
//!   and the input checks;
//! * `brute.rs`: the naive loop every answer must equal, and its f64 distance;
//! * `packing.rs`: `RowMajor`, the contiguous row copies every search reads;
//! * `prepared.rs`: the blocked GEMM search with its certified candidate filter;
//! * `quantise.rs`: the rounded-down f32 and bf16 lower bounds kept by `moving.rs`;
//! * `lanes.rs`: the 16-lane sums and compares the hot loops are written with, so they vectorise;
//! * `amx.rs`, `screen.rs`, `moving.rs`: the bf16 filter, the exact re-check's screening and the
//!   repeated search.

use faer::MatRef;
use rayon::prelude::*;
use thiserror::Error;

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
mod amx;
mod brute;
mod lanes;
pub mod moving;
mod packing;
mod prepared;
mod quantise;
mod screen;
#[cfg(test)]
mod tests;

pub use brute::nearest_neighbors_brute_force;
pub use moving::{MovingStats, MovingTargets};
pub(crate) use packing::RowMajor;
use prepared::{FilterKind, Prepared};

/// Why a nearest-neighbour search cannot run.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum KnnError {
    #[error("queries have {query_dim} columns but targets have {target_dim}: both must be points of the same dimension")]
    DimensionMismatch { query_dim: usize, target_dim: usize },
    #[error("there are no targets to search: the target matrix has 0 rows")]
    NoTargets,
    #[error("the mask `allowed` has {mask_len} entries but there are {n_targets} targets: pass one bool per target row")]
    MaskLength { mask_len: usize, n_targets: usize },
    #[error(
        "the mask `allowed` allows no target: at least one of its {n_targets} entries must be true"
    )]
    EmptyMask { n_targets: usize },
    #[error(
        "{which} row {row} has a non-finite entry (NaN or infinite): distances to it are undefined"
    )]
    NonFinite { which: &'static str, row: usize },
    #[error("{0} targets is more than a u32 index can address")]
    TooManyTargets(usize),
}

/// The scalar types the search accepts (f32 and f64).
pub trait KnnScalar: Copy + Send + Sync + 'static {
    const ZERO: Self;
    /// Unit round-off of the type (2⁻²⁴, 2⁻⁵³).
    const UNIT: f64;
    fn to_f64(self) -> f64;
    /// `Σ (a_k − b_k)²` in the type's own precision over 32 lanes (so that it vectorises):
    /// the screening value of `knn/screen.rs`, which bounds its error.
    fn lane_squared_distance(a: &[Self], b: &[Self]) -> f64;
}

macro_rules! knn_scalar {
    ($t:ty) => {
        impl KnnScalar for $t {
            const ZERO: Self = 0.0;
            const UNIT: f64 = <$t>::EPSILON as f64 / 2.0;
            fn to_f64(self) -> f64 {
                self as f64
            }
            fn lane_squared_distance(a: &[Self], b: &[Self]) -> f64 {
                const W: usize = 32;
                let mut acc = [0.0 as $t; W];
                let (ca, cb) = (a.chunks_exact(W), b.chunks_exact(W));
                let (ra, rb) = (ca.remainder(), cb.remainder());
                for (x, y) in ca.zip(cb) {
                    for l in 0..W {
                        let e = x[l] - y[l];
                        acc[l] += e * e;
                    }
                }
                for (l, (x, y)) in ra.iter().zip(rb).enumerate() {
                    let e = x - y;
                    acc[l] += e * e;
                }
                acc.iter().sum::<$t>() as f64
            }
        }
    };
}

knn_scalar!(f32);
knn_scalar!(f64);

/// One query's nearest target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbor {
    /// Row of the target matrix (the smallest such row when several are equally near).
    pub index: u32,
    /// Squared Euclidean distance `Σ_k (q_k − t_k)²`, summed in f64 in index order.
    pub squared_distance: f64,
}

/// For each row of `queries` (m × d), the index of the nearest row of `targets` (n × d).
///
/// Exact: equal to [`nearest_neighbors_brute_force`] (see the module documentation).
pub fn nearest_neighbors<T: KnnScalar>(
    queries: MatRef<'_, T>,
    targets: MatRef<'_, T>,
) -> Result<Vec<u32>, KnnError> {
    Ok(search(queries, targets, None)?
        .into_iter()
        .map(|nb| nb.index)
        .collect())
}

/// Like [`nearest_neighbors`], with the squared distance of each match.
pub fn nearest_neighbors_with_distances<T: KnnScalar>(
    queries: MatRef<'_, T>,
    targets: MatRef<'_, T>,
) -> Result<Vec<Neighbor>, KnnError> {
    search(queries, targets, None)
}

/// Both directions between two point sets at once: for each row of `a` the index of its nearest
/// row of `b`, and for each row of `b` the index of its nearest row of `a`.
///
/// Exact, and equal to `(nearest_neighbors(a, b), nearest_neighbors(b, a))`; on the f32 filter
/// the two directions share one GEMM (`knn/prepared/both_ways.rs`), about half the work of the
/// two searches. Where the bf16 filter runs (AMX), two bf16 searches are faster than one f32
/// GEMM, and they are what runs.
pub fn nearest_neighbors_both_ways<T: KnnScalar>(
    a: MatRef<'_, T>,
    b: MatRef<'_, T>,
) -> Result<(Vec<u32>, Vec<u32>), KnnError> {
    let indices = |nbs: Vec<Neighbor>| nbs.into_iter().map(|nb| nb.index).collect();
    let (forward, reverse) = search_both_ways(a, b, FilterKind::Fastest)?;
    Ok((indices(forward), indices(reverse)))
}

fn search_both_ways<T: KnnScalar>(
    a: MatRef<'_, T>,
    b: MatRef<'_, T>,
    filter: FilterKind,
) -> Result<(Vec<Neighbor>, Vec<Neighbor>), KnnError> {
    let ids = validate(a, b, None)?;
    validate(b, a, None)?;
    #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
    if filter == FilterKind::Fastest && amx::available() {
        return Ok((
            search_with(a, b, None, filter)?,
            search_with(b, a, None, filter)?,
        ));
    }
    let _ = filter;
    let b64 = RowMajor::from_rows(b, &ids);
    let prepared = Prepared::new(&b64, ids, FilterKind::F32);
    let a64 = RowMajor::from_rows(a, &(0..a.nrows() as u32).collect::<Vec<_>>());
    Ok(prepared.search_both_ways(&a64))
}

/// Nearest neighbours among the targets whose `allowed` entry is true (one entry per target
/// row); the returned indices are rows of the full `targets` matrix.
///
/// This is Algorithm 1's re-matching of non-landmarks among the targets not already taken by
/// landmarks.
pub fn nearest_neighbors_masked<T: KnnScalar>(
    queries: MatRef<'_, T>,
    targets: MatRef<'_, T>,
    allowed: &[bool],
) -> Result<Vec<Neighbor>, KnnError> {
    search(queries, targets, Some(allowed))
}

/// The first row of `m` with a NaN or infinite entry, as an error naming `which` matrix.
/// Columns are checked in parallel (the matrices are up to 12.5k × 500); the smallest bad row
/// of any column is the first bad row.
fn check_finite<T: KnnScalar>(which: &'static str, m: MatRef<'_, T>) -> Result<(), KnnError> {
    let first_bad = (0..m.ncols())
        .into_par_iter()
        .filter_map(|j| (0..m.nrows()).find(|&i| !m[(i, j)].to_f64().is_finite()))
        .min();
    match first_bad {
        Some(row) => Err(KnnError::NonFinite { which, row }),
        None => Ok(()),
    }
}

/// Checks shapes, mask and finiteness; returns the allowed target rows in ascending order.
fn validate<T: KnnScalar>(
    queries: MatRef<'_, T>,
    targets: MatRef<'_, T>,
    allowed: Option<&[bool]>,
) -> Result<Vec<u32>, KnnError> {
    let n = targets.nrows();
    if queries.ncols() != targets.ncols() {
        return Err(KnnError::DimensionMismatch {
            query_dim: queries.ncols(),
            target_dim: targets.ncols(),
        });
    }
    if n == 0 {
        return Err(KnnError::NoTargets);
    }
    if n > u32::MAX as usize {
        return Err(KnnError::TooManyTargets(n));
    }
    check_finite("query", queries)?;
    check_finite("target", targets)?;
    match allowed {
        None => Ok((0..n as u32).collect()),
        Some(mask) => {
            if mask.len() != n {
                return Err(KnnError::MaskLength {
                    mask_len: mask.len(),
                    n_targets: n,
                });
            }
            let ids: Vec<u32> = (0..n as u32).filter(|&i| mask[i as usize]).collect();
            if ids.is_empty() {
                return Err(KnnError::EmptyMask { n_targets: n });
            }
            Ok(ids)
        }
    }
}

fn search<T: KnnScalar>(
    queries: MatRef<'_, T>,
    targets: MatRef<'_, T>,
    allowed: Option<&[bool]>,
) -> Result<Vec<Neighbor>, KnnError> {
    search_with(queries, targets, allowed, FilterKind::Fastest)
}

fn search_with<T: KnnScalar>(
    queries: MatRef<'_, T>,
    targets: MatRef<'_, T>,
    allowed: Option<&[bool]>,
    filter: FilterKind,
) -> Result<Vec<Neighbor>, KnnError> {
    let ids = validate(queries, targets, allowed)?;
    let m = queries.nrows();
    let t64 = RowMajor::from_rows(targets, &ids);
    let prepared = Prepared::new(&t64, ids, filter);
    let q64 = RowMajor::from_rows(queries, &(0..m as u32).collect::<Vec<_>>());
    let rows: Vec<u32> = (0..m as u32).collect();
    Ok(prepared.search(&q64, &rows, None))
}
