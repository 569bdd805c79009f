//! The blocked search against prepared targets: the targets centred and copied for the
//! candidate filter (f32 GEMM, or bf16 on AMX), each block of queries scored against all of
//! them at once, and every query's candidates (those the certificate of the module docs cannot
//! rule out) re-ranked in the naive loop's arithmetic. One-shot searches and the repeated
//! search's fallback both run here.

use faer::{Accum, Mat, MatMut, MatRef, Par};
use rayon::prelude::*;

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
use super::amx;
use super::lanes::{lane_mask, norm, set_lanes, LANES};
use super::packing::{RowMajor, ROW_CHUNK};
use super::quantise::{write_bounds, Bound};
use super::{screen, KnnScalar, Neighbor};

mod both_ways;

/// Queries per GEMM block: large enough for the GEMM to run at full speed, small enough that
/// the `n × b` score block of each thread stays ~10 MB at n = 12.5k. Measured single-threaded
/// at n = 12.5k, d = 200 (noisy shared machine): 128 → 3.0 s, 256 → 2.2 s, 512 → 2.7 s,
/// 1024 → 3.0 s; the bare f32 GEMM takes 1.45 s.
const BLOCK: usize = 256;

/// The smallest block a search is split into for parallelism.
const MIN_BLOCK: usize = 32;

/// Unit round-off of f32.
const U32: f64 = 1.0 / (1u64 << 24) as f64;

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
    /// faer's f32 GEMM (the two-way search's, and the tests', which compare the two).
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
    pub(super) fn new(t64: &'t RowMajor<S>, ids: Vec<u32>, kind: FilterKind) -> Self {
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

    /// How far the f32 filter's score of a point against any point of the other set may be from
    /// the exact one (module docs): `c (‖p‖ + max ‖o‖)² + c64 (‖p‖_raw + max ‖o‖_raw)²`, from
    /// the point's centred and raw norms and the other set's largest ones. The bound is
    /// symmetric in the two points, so it serves both directions of a two-way search.
    fn score_error(&self, norm: f64, other_max: f64, raw: f64, other_raw_max: f64) -> f64 {
        let d = self.t64.d as f64;
        let (c, c64) = (4.0 * (d + 4.0) * U32, 4.0 * (d + 4.0) * f64::EPSILON);
        c * (norm + other_max).powi(2) + c64 * (raw + other_raw_max).powi(2)
    }

    /// The exact nearest allowed target of each query row `rows` of `q64`, in order. With
    /// `bounds`, also writes for every listed query (its entry of `bounds.rows`, same order)
    /// and every target `y` a lower bound on their distance plus `bounds.drift[y]`.
    pub(super) fn search(
        &self,
        q64: &RowMajor<S>,
        rows: &[u32],
        bounds: Option<BoundRows<'_>>,
    ) -> Vec<Neighbor> {
        let (d, n) = (self.t64.d, self.t64.n);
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
                            let half =
                                self.score_error(q_norm, self.t_norm_max, norm(qi), self.t_raw_max)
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
            f32_scores(t32, q32, b, d, scores);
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

/// The f32 filter's dot products: `scores[.. n b]` = `t32 · q32ᵀ`, `n × b` column-major, so that
/// each of the `b` queries (`q32`: `b × d` row-major) has its scores against the `n` targets
/// (`t32`: `n × d`) as one contiguous column.
fn f32_scores(t32: &Mat<f32>, q32: &[f32], b: usize, d: usize, scores: &mut Vec<f32>) {
    let n = t32.nrows();
    faer::linalg::matmul::matmul(
        MatMut::from_column_major_slice_mut(at_least(scores, n * b), n, b),
        Accum::Replace,
        t32.as_ref(),
        MatRef::from_row_major_slice(q32, b, d).transpose(),
        1.0f32,
        Par::Seq,
    );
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
