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

use faer::{Accum, Mat, MatMut, MatRef, Par};
use rayon::prelude::*;
use thiserror::Error;

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
mod amx;
pub mod moving;
mod screen;
pub use moving::{MovingStats, MovingTargets};

/// Queries per GEMM block: large enough for the GEMM to run at full speed, small enough that
/// the `n × b` score block of each thread stays ~10 MB at n = 12.5k. Measured single-threaded
/// at n = 12.5k, d = 200 (noisy shared machine): 128 → 3.0 s, 256 → 2.2 s, 512 → 2.7 s,
/// 1024 → 3.0 s; the bare f32 GEMM takes 1.45 s.
const BLOCK: usize = 256;

/// The smallest block a search is split into for parallelism.
const MIN_BLOCK: usize = 32;

/// Unit round-off of f32.
const U32: f64 = 1.0 / (1u64 << 24) as f64;

/// Rows per task in the parallel reductions over targets (the mean).
const ROW_CHUNK: usize = 512;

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
fn squared_distance<S: KnnScalar>(a: &[S], b: &[S]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x.to_f64() - y.to_f64()) * (x.to_f64() - y.to_f64()))
        .sum()
}

/// `Σ term(a_k, b_k)` in f64 over 16 lanes, so that it vectorises: for the error bounds and
/// drifts, which need their sums to a relative `(d + 2) 2⁻⁵³`, far inside their margins
/// (unlike [`squared_distance`], whose order of summation defines the answer).
#[inline(always)]
fn lane_sum<S: KnnScalar>(a: &[S], b: &[S], term: impl Fn(S, S) -> f64) -> f64 {
    const W: usize = 16;
    let mut acc = [0.0f64; W];
    let (ca, cb) = (a.chunks_exact(W), b.chunks_exact(W));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..W {
            acc[l] += term(x[l], y[l]);
        }
    }
    for (l, (&x, &y)) in ra.iter().zip(rb).enumerate() {
        acc[l] += term(x, y);
    }
    acc.iter().sum()
}

/// `Σ (a_k − b_k)²` in f64 (entries promoted), by [`lane_sum`].
fn lane_squared_difference<S: KnnScalar>(a: &[S], b: &[S]) -> f64 {
    lane_sum(a, b, |x, y| {
        (x.to_f64() - y.to_f64()) * (x.to_f64() - y.to_f64())
    })
}

/// `‖a‖` for the error bounds, by [`lane_sum`].
fn norm<S: KnnScalar>(a: &[S]) -> f64 {
    lane_sum(a, a, |x, _| x.to_f64() * x.to_f64()).sqrt()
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

/// Selected rows of a matrix, copied row-major in their own precision (contiguous rows for the
/// exact re-check, which promotes them to f64). The default is empty (a buffer for
/// [`RowMajor::refill`]).
pub(crate) struct RowMajor<S> {
    data: Vec<S>,
    n: usize,
    d: usize,
}

impl<S> Default for RowMajor<S> {
    fn default() -> Self {
        RowMajor {
            data: Vec::new(),
            n: 0,
            d: 0,
        }
    }
}

/// Rows per task of the transposing copy: 32 output rows stay in cache while the columns
/// stream past (a plain column loop strides by d per write).
const TILE: usize = 32;

impl<S: KnnScalar> RowMajor<S> {
    pub(crate) fn from_rows(m: MatRef<'_, S>, rows: &[u32]) -> Self {
        let mut out = RowMajor::default();
        out.refill(m, rows);
        out
    }

    /// Overwrites `self` with `rows` of `m`, reusing its buffer when it is large enough: the
    /// repeated searches of a refinement copy 20–40 MB per call, and fresh allocations of that
    /// size come from the kernel as zeroed pages (page faults were 10 % of Algorithm 1's time).
    pub(crate) fn refill(&mut self, m: MatRef<'_, S>, rows: &[u32]) {
        let d = m.ncols();
        self.n = rows.len();
        self.d = d;
        // Every entry is written below; the resize only touches new capacity.
        self.data.resize(rows.len() * d, S::ZERO);
        if d == 0 {
            return;
        }
        // Row-major input (a transposed product, as `PointMapSearch` makes): rows are copied
        // whole instead of gathered column by column.
        if m.col_stride() == 1 {
            self.data
                .par_chunks_mut(TILE * d)
                .zip(rows.par_chunks(TILE))
                .for_each(|(out, chunk)| {
                    for (dst, &r) in out.chunks_exact_mut(d).zip(chunk) {
                        let row = m.row(r as usize).try_as_row_major();
                        dst.copy_from_slice(row.expect("unit column stride").as_slice());
                    }
                });
            return;
        }
        self.data
            .par_chunks_mut(TILE * d)
            .zip(rows.par_chunks(TILE))
            .for_each(|(out, chunk)| {
                for j in 0..d {
                    let col = m.col(j);
                    for (k, &r) in chunk.iter().enumerate() {
                        out[k * d + j] = col[r as usize];
                    }
                }
            });
    }

    /// The first row with a NaN or infinite entry.
    pub(crate) fn first_non_finite_row(&self) -> Option<usize> {
        let d = self.d.max(1);
        self.data
            .par_chunks(ROW_CHUNK * d)
            .enumerate()
            .find_map_first(|(chunk, rows)| {
                rows.chunks_exact(d)
                    .position(|row| row.iter().any(|x| !x.to_f64().is_finite()))
                    .map(|i| chunk * ROW_CHUNK + i)
            })
    }

    pub(crate) fn row(&self, i: usize) -> &[S] {
        &self.data[i * self.d..(i + 1) * self.d]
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

/// Lower bounds on query–target distances for [`moving::MovingTargets`]: one row of `n` per
/// query, and the drift already subtracted from each target (see `moving.rs`).
pub(crate) struct BoundRows<'a> {
    pub rows: Vec<&'a mut [Bound]>,
    /// Per target, its drift so far rounded *down* to f32.
    pub drift: &'a [f32],
}

/// The allowed targets, ready for the blocked GEMM search: exact f64 rows (borrowed), the
/// filter's low-precision copy and the norms of the error bound.
pub(crate) struct Prepared<'t, S> {
    ids: Vec<u32>,
    t64: &'t RowMajor<S>,
    mean: Vec<f64>,
    filter: Filter,
    /// The f32 copy for query blocks out of the bf16 filter's range, made when first needed.
    f32_fallback: std::sync::OnceLock<Mat<f32>>,
    /// ‖t‖² of the centred f32 targets, in f32 (the score's own precision).
    t_sq: Vec<f32>,
    t_norm_max: f64,
    t_raw_max: f64,
    /// The exact re-check's screening constants for this dimension.
    screen: screen::Screen,
}

/// How the candidate filter computes its dot products `q·t` (the targets centred at `mean`
/// and rounded to f32 either way; the certificate covers both, module docs).
enum Filter {
    /// faer's f32 GEMM against an n × d column-major copy.
    F32(Mat<f32>),
    /// bf16 products on the AMX tile unit (`knn/amx.rs`).
    #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
    Bf16(amx::Bf16Targets),
}

/// Which filter a search uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum FilterKind {
    /// (Chosen by the tests, which compare the two.)
    #[cfg_attr(not(test), allow(dead_code))]
    F32,
    /// The AMX tile unit where there is one (else the f32 filter).
    Fastest,
}

/// Centred coordinates up to this magnitude take the bf16 filter: their products and sums
/// stay far from f32's overflow (larger ones, never met by spectral embeddings, take the f32
/// filter).
const BF16_INPUT_LIMIT: f64 = 1e15;

/// Columns per task when the f32 copy is built: 16 contiguous f64 of each row (two cache lines).
const COLUMN_BLOCK: usize = 16;

impl<'t, S: KnnScalar> Prepared<'t, S> {
    /// Everything here is parallel over rows or columns. None of it can change an answer: the
    /// mean is only a translation of the f32 data (any value keeps the certificate, whose
    /// bound covers the centring's rounding) and the f32 copy only selects candidates that
    /// the f64 re-check ranks.
    fn new(t64: &'t RowMajor<S>, ids: Vec<u32>, kind: FilterKind) -> Self {
        let (n, d) = (t64.n, t64.d);
        // The f32 GEMM works on data centred at the targets' mean: distances do not change,
        // and the f32 error, proportional to (‖q‖ + ‖t‖)², shrinks when the data sit far from 0.
        let mut mean = t64
            .data
            .par_chunks((ROW_CHUNK * d).max(1))
            .map(|rows| {
                let mut sum = vec![0.0f64; d];
                for row in rows.chunks_exact(d.max(1)) {
                    sum.iter_mut().zip(row).for_each(|(s, &x)| *s += x.to_f64());
                }
                sum
            })
            .collect::<Vec<_>>()
            .into_iter()
            // Partial sums added in chunk order: the same mean on any thread count.
            .fold(vec![0.0f64; d], |mut a, b| {
                a.iter_mut().zip(&b).for_each(|(x, y)| *x += y);
                a
            });
        mean.iter_mut().for_each(|mu| *mu /= n.max(1) as f64);
        let ((t_sq, raw), fits): ((Vec<f32>, Vec<f64>), Vec<bool>) = (0..n)
            .into_par_iter()
            .map_init(Vec::new, |centred: &mut Vec<f32>, i| {
                let row = t64.row(i);
                centred.clear();
                centred.extend(
                    row.iter()
                        .zip(&mean)
                        .map(|(&x, &mu)| (x.to_f64() - mu) as f32),
                );
                let fits = centred.iter().all(|x| x.abs() as f64 <= BF16_INPUT_LIMIT);
                ((norm(centred).powi(2) as f32, norm(row)), fits)
            })
            .unzip();
        let t_norm_max = t_sq.iter().fold(0f64, |a, &b| a.max((b as f64).sqrt()));
        let t_raw_max = raw.iter().copied().fold(0f64, f64::max);
        let fits = fits.iter().all(|&f| f);
        let filter = Self::filter(t64, &mean, kind, fits);
        Prepared {
            ids,
            t64,
            mean,
            filter,
            f32_fallback: std::sync::OnceLock::new(),
            t_sq,
            t_norm_max,
            t_raw_max,
            screen: screen::Screen::new::<S>(d),
        }
    }

    /// The filter's copy of the targets: bf16 tiles where asked for, available and in range.
    fn filter(t64: &RowMajor<S>, mean: &[f64], kind: FilterKind, fits: bool) -> Filter {
        #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
        if kind == FilterKind::Fastest && fits && t64.d > 0 && amx::available() {
            let centred = |i: usize, out: &mut [f32]| {
                for ((o, &x), &mu) in out.iter_mut().zip(t64.row(i)).zip(mean) {
                    *o = (x.to_f64() - mu) as f32;
                }
            };
            return Filter::Bf16(amx::Bf16Targets::new(t64.n, t64.d, centred));
        }
        let _ = (kind, fits);
        Filter::F32(Self::f32_copy(t64, mean))
    }

    /// The centred targets in f32, n × d column-major.
    fn f32_copy(t64: &RowMajor<S>, mean: &[f64]) -> Mat<f32> {
        let n = t64.n;
        let mut t32 = Mat::<f32>::zeros(n, t64.d);
        t32.par_col_chunks_mut(COLUMN_BLOCK)
            .enumerate()
            .for_each(|(block, mut cols)| {
                let j0 = block * COLUMN_BLOCK;
                for i in 0..n {
                    let row = &t64.row(i)[j0..j0 + cols.ncols()];
                    for (jj, &x) in row.iter().enumerate() {
                        cols[(i, jj)] = (x.to_f64() - mean[j0 + jj]) as f32;
                    }
                }
            });
        t32
    }

    /// Error constants of the f32 scores and of the f64 arithmetic (centring, brute force).
    fn constants(&self) -> (f64, f64) {
        let d = self.t64.d as f64;
        (4.0 * (d + 4.0) * U32, 4.0 * (d + 4.0) * f64::EPSILON)
    }

    /// The exact nearest allowed target of each query row `rows` of `q64`, in order. With
    /// `bounds`, also writes for every listed query (its entry of `bounds.rows`, same order)
    /// and every target `y` a lower bound on their distance plus `bounds.drift[y]`.
    fn search(
        &self,
        q64: &RowMajor<S>,
        rows: &[u32],
        bounds: Option<BoundRows<'_>>,
    ) -> Vec<Neighbor> {
        let (d, n) = (self.t64.d, self.t64.n);
        let (c, c64) = self.constants();
        let (mut bound_rows, drift) = match bounds {
            Some(b) => (b.rows.into_iter().map(Some).collect(), Some(b.drift)),
            None => (Vec::new(), None),
        };
        if bound_rows.is_empty() {
            bound_rows.resize_with(rows.len(), || None);
        }
        // Full blocks where there are enough queries; a few queries (a repeated search's
        // fallback) are split so that every thread gets some.
        let threads = rayon::current_num_threads().max(1);
        let block_size = rows.len().div_ceil(threads).clamp(MIN_BLOCK, BLOCK);
        let blocks: Vec<Vec<Neighbor>> = rows
            .par_chunks(block_size)
            .zip(bound_rows.par_chunks_mut(block_size))
            .map_init(
                Default::default,
                |(q32, scores, cand, lower, keep): &mut (Vec<f32>, Vec<f32>, _, _, _),
                 (block, block_bounds)| {
                    // b × d row-major f32 queries, centred like the targets.
                    q32.clear();
                    for &r in block {
                        let row = q64.row(r as usize).iter().zip(&self.mean);
                        q32.extend(row.map(|(&x, &mu)| (x.to_f64() - mu) as f32));
                    }
                    let q_sq: Vec<f64> = (0..block.len())
                        .map(|jb| q32[jb * d..][..d].iter().map(|&v| (v as f64).powi(2)).sum())
                        .collect();
                    let (stride, extra) = self.scores(q32, &q_sq, scores);
                    block
                        .iter()
                        .enumerate()
                        .map(|(jb, &r)| {
                            let qi = q64.row(r as usize);
                            let q_norm = q_sq[jb].sqrt();
                            let col = &scores[jb * stride..][..n];
                            // Every f32 score is within `half` of the exact one (module docs).
                            let half = c * (q_norm + self.t_norm_max).powi(2)
                                + c64 * (norm(qi) + self.t_raw_max).powi(2)
                                + extra.get(jb).copied().unwrap_or(0.0);
                            if let (Some(row), Some(drift)) =
                                (block_bounds[jb].as_deref_mut(), drift)
                            {
                                write_bounds(row, col, &self.t_sq, q_sq[jb], half, drift);
                            }
                            self.winner(qi, col, 2.0 * half, cand, (lower, keep))
                        })
                        .collect()
                },
            )
            .collect();
        blocks.into_iter().flatten().collect()
    }

    /// The dot products `q·t` of the centred f32 queries `q32` (b × d row-major, squared
    /// norms `q_sq`) with every target into `scores`, query after query. Returns the stride
    /// between queries and, for the bf16 filter, each query's extra score error `4 δ`: twice
    /// the score's share `2 δ` of the dot-product bound `δ` of `amx.rs` (the f32 GEMM's own
    /// error is already in the certificate's constant). Empty for the f32 filter.
    fn scores(&self, q32: &[f32], q_sq: &[f64], scores: &mut Vec<f32>) -> (usize, Vec<f64>) {
        let (n, d) = (self.t64.n, self.t64.d);
        let b = q_sq.len();
        let gemm = |t32: &Mat<f32>, scores: &mut Vec<f32>| {
            faer::linalg::matmul::matmul(
                MatMut::from_column_major_slice_mut(at_least(scores, n * b), n, b),
                Accum::Replace,
                t32.as_ref(),
                MatRef::from_row_major_slice(q32, b, d).transpose(),
                1.0f32,
                Par::Seq,
            );
            (n, Vec::new())
        };
        match &self.filter {
            Filter::F32(t32) => gemm(t32, scores),
            #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
            Filter::Bf16(targets) => {
                if q32.iter().any(|x| x.abs() as f64 > BF16_INPUT_LIMIT) {
                    let t32 = self
                        .f32_fallback
                        .get_or_init(|| Self::f32_copy(self.t64, &self.mean));
                    return gemm(t32, scores);
                }
                let queries = amx::Bf16Queries::new(q32, targets);
                queries.scores(targets, at_least(scores, queries.scores_len(targets)));
                // ‖t‖ ≤ t_norm_max up to the f32 rounding of ‖t‖² (relative 2⁻²⁴ at most),
                // ‖q‖ up to the f64 sum's.
                let t_norm_max = self.t_norm_max * (1.0 + 1e-6);
                let extra = q_sq
                    .iter()
                    .enumerate()
                    .map(|(jb, &sq)| {
                        let q_norm = sq.sqrt() * (1.0 + 1e-9);
                        4.0 * queries.dot_error(jb, q_norm, targets, t_norm_max)
                    })
                    .collect();
                (targets.n_pad(), extra)
            }
        }
    }

    /// The exact winner for one query from its f32 scores `col`: the smallest score, every
    /// target within `slack` of it, and the naive loop's f64 distance on those.
    fn winner(
        &self,
        qi: &[S],
        col: &[f32],
        slack: f64,
        cand: &mut Vec<u32>,
        (lower, keep): (&mut Vec<f64>, &mut Vec<u32>),
    ) -> Neighbor {
        // Pass 1: the smallest f32 score ‖t‖² − 2 q·t.
        let best = min_score(&self.t_sq, col);
        // Pass 2: every target whose score may hide the exact minimum. The slack is rounded
        // up to f32 (and a hair more) so the cut never shrinks.
        let cut = best + (slack * (1.0 + 4.0 * U32)) as f32;
        cand.clear();
        let full = col.len() - col.len() % LANES;
        for base in (0..full).step_by(LANES) {
            let (ts, g) = (&self.t_sq[base..base + LANES], &col[base..base + LANES]);
            let set = set_lanes(base, lane_mask(|l| ts[l] - 2.0 * g[l] <= cut));
            cand.extend(set.map(|k| k as u32));
        }
        let rest = (full..col.len()).filter(|&k| self.t_sq[k] - 2.0 * col[k] <= cut);
        cand.extend(rest.map(|k| k as u32));
        // Exact re-check in the naive loop's arithmetic, smallest index first.
        let winner = self.screen.nearest(qi, self.t64, cand, lower, keep);
        let winner = winner.expect("the smallest score is always a candidate");
        Neighbor {
            index: self.ids[winner.index as usize],
            ..winner
        }
    }
}

/// The first `len` entries of `buffer`, grown (never shrunk or cleared: every user overwrites
/// them, and clearing 5 MB per block of queries cost 2 % of Algorithm 1's time) to hold them.
fn at_least(buffer: &mut Vec<f32>, len: usize) -> &mut [f32] {
    if buffer.len() < len {
        buffer.resize(len, 0.0);
    }
    &mut buffer[..len]
}

/// `min_t (‖t‖² − 2 q·t)` over one score column, in 16 independent lanes so that it
/// vectorises (a single running `min` is a serial dependency chain).
fn min_score(t_sq: &[f32], col: &[f32]) -> f32 {
    const LANES: usize = 16;
    let mut acc = [f32::INFINITY; LANES];
    let (ts_chunks, col_chunks) = (t_sq.chunks_exact(LANES), col.chunks_exact(LANES));
    let (ts_rest, col_rest) = (ts_chunks.remainder(), col_chunks.remainder());
    for (ts, g) in ts_chunks.zip(col_chunks) {
        for l in 0..LANES {
            let v = ts[l] - 2.0 * g[l];
            acc[l] = if v < acc[l] { v } else { acc[l] };
        }
    }
    let mut best = acc.iter().copied().fold(f32::INFINITY, f32::min);
    for (&ts, &g) in ts_rest.iter().zip(col_rest) {
        best = best.min(ts - 2.0 * g);
    }
    best
}

/// Lanes of the filters over f32 rows (the GEMM's candidate filter, the repeated search's
/// bound test): 16 compares per chunk into one mask, then only the set bits are visited.
pub(crate) const LANES: usize = 16;

/// Bit `l` set where `test(l)`, for `l < LANES` (written as a loop over lanes so that it
/// compiles to one vector compare).
#[inline(always)]
pub(crate) fn lane_mask(test: impl Fn(usize) -> bool) -> u32 {
    let mut mask = 0u32;
    for l in 0..LANES {
        mask |= (test(l) as u32) << l;
    }
    mask
}

/// `base + l` for each set bit `l` of `mask`, in increasing order.
#[inline(always)]
pub(crate) fn set_lanes(base: usize, mut mask: u32) -> impl Iterator<Item = usize> {
    std::iter::from_fn(move || {
        (mask != 0).then(|| {
            let l = mask.trailing_zeros() as usize;
            mask &= mask - 1;
            base + l
        })
    })
}

/// One query's lower bounds from its f32 scores: the exact squared distance is at least
/// `‖q‖² + score − half`, so `sqrt` of that (rounded down) bounds the distance; stored plus
/// the target's drift so far (`drift_down`: rounded down to f32, which only lowers a bound).
///
/// In f32 so that it vectorises (25 M entries per full search). The f32 sum `base + score`
/// and the conversion of `base` each err by at most `u₃₂ (‖q‖ + max ‖t‖)²`, less than
/// `half / 16` (`half ≥ 4 (d + 4) u₃₂ (‖q‖ + max ‖t‖)²`), so subtracting `3·half` instead of
/// the certificate's `half` (which already carries a factor 2 of margin) covers them; the
/// square root and the final add round by half an ulp each, which the factor `1 − 1e-6` covers.
fn write_bounds(
    row: &mut [Bound],
    col: &[f32],
    t_sq: &[f32],
    q_sq: f64,
    half: f64,
    drift_down: &[f32],
) {
    // ‖q‖² was summed in f64 from f32 squares: a relative 1e-9 covers its rounding.
    let base = round_down_f32(q_sq * (1.0 - 1e-9) - 3.0 * half);
    const SHRINK: f32 = 1.0 - 1e-6;
    for (((out, &ts), &g), &s) in row.iter_mut().zip(t_sq).zip(col).zip(drift_down) {
        let lower = (base + (ts - 2.0 * g)).max(0.0).sqrt();
        *out = bound_down((lower + s) * SHRINK);
    }
}

/// A stored lower bound: the bf16 bits of a non-negative f32, rounded *down* (truncated), so
/// that the repeated search's m × n table and its scan take half the bytes of f32 (the scan
/// is bound by memory; a bound lower by at most 2⁻⁸ relative lets a few more candidates
/// through).
pub(crate) type Bound = u16;

/// `x ≥ 0` rounded down to a [`Bound`].
#[inline(always)]
pub(crate) fn bound_down(x: f32) -> Bound {
    (x.max(0.0).to_bits() >> 16) as Bound
}

/// The value of a stored bound.
#[inline(always)]
pub(crate) fn bound_value(b: Bound) -> f32 {
    f32::from_bits((b as u32) << 16)
}

/// The largest f32 not above `x`.
fn round_down_f32(x: f64) -> f32 {
    let f = x as f32;
    if f as f64 > x {
        f.next_down()
    } else {
        f
    }
}

/// `x` rounded down to f32 with room for the f64 rounding before it (the bounds only ever
/// need to be smaller than the truth).
pub(crate) fn store_down(x: f64) -> f32 {
    (x * (1.0 - 1e-6)) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SplitMix64: a tiny deterministic generator, so the tests need no `rand`.
    struct Rng(u64);
    impl Rng {
        fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        }
        fn uniform(&mut self) -> f64 {
            (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    fn random(rng: &mut Rng, rows: usize, cols: usize) -> Mat<f64> {
        Mat::from_fn(rows, cols, |_, _| rng.uniform() * 2.0 - 1.0)
    }

    /// The fast search with either filter (the bf16 one where the machine has AMX) equals
    /// the brute force.
    fn check<T: KnnScalar>(q: MatRef<'_, T>, t: MatRef<'_, T>) {
        let fast = nearest_neighbors_with_distances(q, t).unwrap();
        let slow = nearest_neighbors_brute_force(q, t, None).unwrap();
        assert_eq!(fast, slow);
        assert_eq!(search_with(q, t, None, FilterKind::F32).unwrap(), slow);
        assert_eq!(
            nearest_neighbors(q, t).unwrap(),
            slow.iter().map(|nb| nb.index).collect::<Vec<_>>()
        );
    }

    #[test]
    fn equals_brute_force_on_random_data() {
        let mut rng = Rng(1);
        for &(m, n, d) in &[
            (4, 6, 0),
            (1, 1, 3),
            (7, 300, 50),
            (300, 7, 50),
            (257, 513, 100),
            (130, 400, 352),
            (200, 300, 500),
        ] {
            let q = random(&mut rng, m, d);
            let t = random(&mut rng, n, d);
            check(q.as_ref(), t.as_ref());
            let q32 = Mat::<f32>::from_fn(m, d, |i, j| q[(i, j)] as f32);
            let t32 = Mat::<f32>::from_fn(n, d, |i, j| t[(i, j)] as f32);
            check(q32.as_ref(), t32.as_ref());
        }
    }

    /// Near-ties that f32 cannot resolve: targets that differ from each other by 1e-9, queries
    /// that are targets plus 1e-9 noise, duplicated targets (the smallest index must win), and
    /// large common offsets (cancellation in ‖q‖² − 2q·t + ‖t‖²).
    #[test]
    fn resolves_near_ties_and_duplicates_exactly() {
        let mut rng = Rng(2);
        let (n, d) = (400, 64);
        let base = random(&mut rng, 40, d);
        let t = Mat::<f64>::from_fn(n, d, |i, j| {
            100.0 + base[(i % 40, j)] + 1e-9 * (i / 40) as f64 * (j % 3) as f64
        });
        let q = Mat::<f64>::from_fn(300, d, |i, j| {
            t[((i * 7) % n, j)] + 1e-9 * (rng.uniform() - 0.5)
        });
        check(q.as_ref(), t.as_ref());
        // The test is only meaningful if f32 alone gets some of these wrong: check it does.
        let exact = nearest_neighbors(q.as_ref(), t.as_ref()).unwrap();
        let f32_argmin = |i: usize| {
            let d2 = |k: usize| {
                (0..d)
                    .map(|j| (q[(i, j)] as f32 - t[(k, j)] as f32).powi(2))
                    .sum::<f32>()
            };
            (0..n).min_by(|&a, &b| d2(a).total_cmp(&d2(b))).unwrap() as u32
        };
        let wrong = (0..q.nrows())
            .filter(|&i| f32_argmin(i) != exact[i])
            .count();
        assert!(
            wrong > 0,
            "f32 arithmetic alone resolved every near-tie: the test is too easy"
        );
        // Exact duplicates: every target appears 3 times; the first copy must be returned.
        let t = Mat::<f64>::from_fn(90, d, |i, j| base[(i % 30, j)]);
        let q = Mat::<f64>::from_fn(30, d, |i, j| base[(i, j)]);
        let nn = nearest_neighbors(q.as_ref(), t.as_ref()).unwrap();
        assert_eq!(nn, (0..30).collect::<Vec<u32>>());
        check(q.as_ref(), t.as_ref());
    }

    #[test]
    fn dimension_one_and_integer_ties() {
        // Points on a line at integers; the query 2.5 is equidistant from 2 and 3: 2 wins.
        let t = Mat::<f64>::from_fn(6, 1, |i, _| [5.0, 3.0, 2.0, 0.0, 4.0, 1.0][i]);
        let q = Mat::<f64>::from_fn(4, 1, |i, _| [2.5, -7.0, 4.4, 0.5][i]);
        let nn = nearest_neighbors(q.as_ref(), t.as_ref()).unwrap();
        assert_eq!(nn, vec![1, 3, 4, 3]); // 2.5 → 3.0 (row 1) ties with 2.0 (row 2): row 1 first
        check(q.as_ref(), t.as_ref());
    }

    /// Coordinates beyond the bf16 filter's range (queries, then targets) take the f32 one,
    /// with the same exact answers.
    #[test]
    fn large_coordinates_take_the_f32_filter() {
        let mut rng = Rng(4);
        let (m, n, d) = (70, 90, 40);
        let t = random(&mut rng, n, d);
        let mut q = random(&mut rng, m, d);
        for j in 0..d {
            q[(m - 1, j)] *= 1e16;
        }
        check(q.as_ref(), t.as_ref());
        let t_far = Mat::<f64>::from_fn(n, d, |i, j| t[(i, j)] * if i == 3 { 1e16 } else { 1.0 });
        check(q.as_ref(), t_far.as_ref());
    }

    #[test]
    fn masked_search_uses_only_allowed_targets() {
        let mut rng = Rng(3);
        let (m, n, d) = (150, 500, 30);
        let q = random(&mut rng, m, d);
        let t = random(&mut rng, n, d);
        let allowed: Vec<bool> = (0..n).map(|_| rng.uniform() < 0.3).collect();
        let fast = nearest_neighbors_masked(q.as_ref(), t.as_ref(), &allowed).unwrap();
        let slow = nearest_neighbors_brute_force(q.as_ref(), t.as_ref(), Some(&allowed)).unwrap();
        assert_eq!(fast, slow);
        assert!(fast.iter().all(|nb| allowed[nb.index as usize]));
        // A query equal to a forbidden target must not get it.
        let forbidden = allowed.iter().position(|&a| !a).unwrap();
        let q1 = Mat::<f64>::from_fn(1, d, |_, j| t[(forbidden, j)]);
        let nb = nearest_neighbors_masked(q1.as_ref(), t.as_ref(), &allowed).unwrap()[0];
        assert_ne!(nb.index as usize, forbidden);
        assert!(nb.squared_distance > 0.0);
    }

    #[test]
    fn errors_name_the_problem() {
        let q = Mat::<f64>::zeros(3, 4);
        let t = Mat::<f64>::zeros(5, 4);
        let e = nearest_neighbors_masked(q.as_ref(), t.as_ref(), &[false; 5]).unwrap_err();
        assert_eq!(e, KnnError::EmptyMask { n_targets: 5 });
        assert!(e.to_string().contains("allowed"), "{e}");
        let e = nearest_neighbors_masked(q.as_ref(), t.as_ref(), &[true; 4]).unwrap_err();
        assert_eq!(
            e,
            KnnError::MaskLength {
                mask_len: 4,
                n_targets: 5
            }
        );
        let e = nearest_neighbors(q.as_ref(), Mat::<f64>::zeros(5, 3).as_ref()).unwrap_err();
        assert_eq!(
            e,
            KnnError::DimensionMismatch {
                query_dim: 4,
                target_dim: 3
            }
        );
        let e = nearest_neighbors(q.as_ref(), Mat::<f64>::zeros(0, 4).as_ref()).unwrap_err();
        assert_eq!(e, KnnError::NoTargets);
        let mut bad = Mat::<f64>::zeros(5, 4);
        bad[(2, 1)] = f64::NAN;
        let e = nearest_neighbors(q.as_ref(), bad.as_ref()).unwrap_err();
        assert_eq!(
            e,
            KnnError::NonFinite {
                which: "target",
                row: 2
            }
        );
        // No queries is not an error: no answers.
        assert!(
            nearest_neighbors(Mat::<f64>::zeros(0, 4).as_ref(), t.as_ref())
                .unwrap()
                .is_empty()
        );
    }
}
