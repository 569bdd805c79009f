//! Both directions of one search from one GEMM: each query's nearest target and each target's
//! nearest query.
//!
//! # Why
//!
//! The latent point maps of an edge `i → j` and of its reverse `j → i` are nearest-neighbour
//! searches between the same two embeddings, once each way (`cycles/latent.rs`). The f32 dot
//! products `t·q` of one direction are the other's, transposed, and that GEMM is nearly all of
//! a search's time (at 80 shapes, 616 searches in 200 dimensions were ≈ 45 s of the collection
//! phase). So the scores of each block of queries are scanned twice: down each column for that
//! query's nearest target (exactly as [`Prepared::search`]), and along each row for every
//! target's nearest query among the block.
//!
//! # Exactness
//!
//! The reverse direction is certified like the forward one (module docs of `knn`): the query
//! and target sets swap roles, both are centred at the same point, and the target's f32 score
//! `‖q‖² − 2 q·t` is within `c (‖t‖ + max ‖q‖)² + c64 (‖t‖_raw + max ‖q‖_raw)²` of the exact one
//! (the bound is symmetric in the two points). Every block keeps, per target, the queries
//! within twice that of the *block's* smallest score; the block minimum is at least the global
//! one, so this is a superset of the candidates against the global minimum, which are then cut
//! to those and re-ranked by the naive loop's f64 distance in ascending query order. Both
//! answers are therefore the naive loop's, bit for bit, as two separate searches give.

use rayon::prelude::*;

use super::{f32_scores, Filter, Prepared, BLOCK, MIN_BLOCK, U32};
use crate::knn::lanes::{lane_mask, norm, set_lanes, LANES};
use crate::knn::packing::RowMajor;
use crate::knn::{KnnScalar, Neighbor};

/// One reverse-direction candidate: a target, a query of the block, and its f32 score.
type Candidate = (u32, u32, f32);

/// The query side's centred f32 rows and their norms, for the reverse direction.
struct Queries {
    /// Every query, centred like the targets, m × d row-major (a block is a contiguous slice).
    centred: Vec<f32>,
    /// `‖q‖²` of the centred f32 rows, in f32 (the reverse scores' own precision).
    sq: Vec<f32>,
    norm_max: f64,
    raw_max: f64,
}

impl<'t, S: KnnScalar> Prepared<'t, S> {
    /// For each row of `q64`, its exact nearest target; and for each target, its exact nearest
    /// row of `q64` (as an index into `q64`'s rows). The targets must be unmasked (`ids` every
    /// row in order): the reverse answers are indexed by target row.
    pub(in crate::knn) fn search_both_ways(
        &self,
        q64: &RowMajor<S>,
    ) -> (Vec<Neighbor>, Vec<Neighbor>) {
        debug_assert!(self.ids.iter().enumerate().all(|(k, &id)| id as usize == k));
        let (d, n, m) = (self.t64.d, self.t64.n, q64.n);
        #[allow(unreachable_patterns)]
        let t32 = match &self.filter {
            Filter::F32(t32) => t32,
            _ => self
                .f32_fallback
                .get_or_init(|| Self::f32_copy(self.t64, &self.mean)),
        };
        let queries = self.centred_queries(q64);
        // Per target, the reverse score's error bound, doubled (module docs), and rounded up.
        let reverse_slack: Vec<f32> = (0..n)
            .into_par_iter()
            .map(|y| {
                let t_norm = (self.t_sq[y] as f64).sqrt();
                let half = self.score_error(
                    t_norm,
                    queries.norm_max,
                    norm(self.t64.row(y)),
                    queries.raw_max,
                );
                (2.0 * half * (1.0 + 4.0 * U32)) as f32
            })
            .collect();
        let threads = rayon::current_num_threads().max(1);
        let block_size = m.div_ceil(threads).clamp(MIN_BLOCK, BLOCK);
        let rows: Vec<u32> = (0..m as u32).collect();
        let blocks: Vec<(Vec<Neighbor>, Vec<Candidate>)> = rows
            .par_chunks(block_size)
            .map_init(
                Default::default,
                |(scores, cand, lower, keep, low), block| {
                    let q32 = &queries.centred[block[0] as usize * d..][..block.len() * d];
                    let b = block.len();
                    f32_scores(t32, q32, b, d, scores);
                    let scores: &[f32] = scores;
                    let forward = block
                        .iter()
                        .enumerate()
                        .map(|(jb, &r)| {
                            let qi = q64.row(r as usize);
                            let q_sq: f64 =
                                q32[jb * d..][..d].iter().map(|&v| (v as f64).powi(2)).sum();
                            let half = self.score_error(
                                q_sq.sqrt(),
                                self.t_norm_max,
                                norm(qi),
                                self.t_raw_max,
                            );
                            let col = &scores[jb * n..][..n];
                            self.winner(qi, col, 2.0 * half, cand, (lower, keep))
                        })
                        .collect();
                    let reverse =
                        block_candidates(scores, n, block, &queries.sq, &reverse_slack, low);
                    (forward, reverse)
                },
            )
            .collect();
        let mut forward = Vec::with_capacity(m);
        let mut candidates: Vec<Vec<Candidate>> = Vec::with_capacity(blocks.len());
        for (f, r) in blocks {
            forward.extend(f);
            candidates.push(r);
        }
        let reverse = self.reverse_winners(q64, candidates, &reverse_slack);
        (forward, reverse)
    }

    /// The queries centred like the targets, in f32, with the norms the reverse bound needs.
    fn centred_queries(&self, q64: &RowMajor<S>) -> Queries {
        let d = q64.d;
        let mut centred = vec![0.0f32; q64.n * d];
        let (sq, raw): (Vec<f32>, Vec<f64>) = centred
            .par_chunks_mut(d.max(1))
            .take(q64.n)
            .enumerate()
            .map(|(x, out)| {
                let row = q64.row(x);
                for ((o, &v), &mu) in out.iter_mut().zip(row).zip(&self.mean) {
                    *o = (v.to_f64() - mu) as f32;
                }
                (norm(out).powi(2) as f32, norm(row))
            })
            .unzip();
        // d = 0: every score is 0 and every row is a zero-length slice.
        let (sq, raw) = if d == 0 {
            (vec![0.0; q64.n], vec![0.0; q64.n])
        } else {
            (sq, raw)
        };
        Queries {
            norm_max: sq.iter().fold(0f64, |a, &b| a.max((b as f64).sqrt())),
            raw_max: raw.iter().copied().fold(0f64, f64::max),
            centred,
            sq,
        }
    }

    /// Each target's exact nearest query from the blocks' candidates (in block order, each
    /// block's in ascending query order within a target).
    fn reverse_winners(
        &self,
        q64: &RowMajor<S>,
        blocks: Vec<Vec<Candidate>>,
        slack: &[f32],
    ) -> Vec<Neighbor> {
        let n = self.t64.n;
        // Counting sort by target, stable: each target's candidates in ascending query order.
        let mut start = vec![0usize; n + 1];
        for &(y, _, _) in blocks.iter().flatten() {
            start[y as usize + 1] += 1;
        }
        for y in 0..n {
            start[y + 1] += start[y];
        }
        let mut next = start.clone();
        let mut sorted = vec![(0u32, 0f32); start[n]];
        for &(y, x, v) in blocks.iter().flatten() {
            sorted[next[y as usize]] = (x, v);
            next[y as usize] += 1;
        }
        (0..n)
            .into_par_iter()
            .map_init(
                Default::default,
                |(cand, lower, keep): &mut (Vec<u32>, _, _), y| {
                    let own = &sorted[start[y]..start[y + 1]];
                    // The global minimum is some block's minimum, which that block kept.
                    let best = own.iter().map(|&(_, v)| v).fold(f32::INFINITY, f32::min);
                    let cut = best + slack[y];
                    cand.clear();
                    cand.extend(own.iter().filter(|&&(_, v)| v <= cut).map(|&(x, _)| x));
                    let ty = self.t64.row(y);
                    self.screen
                        .nearest(ty, q64, cand, lower, keep)
                        .expect("every target's smallest score is a candidate")
                },
            )
            .collect()
    }
}

/// Per target `y` of one block's scores (`n × b`, column `jb` = query `block[jb]`), every query of
/// the block whose reverse score `‖q‖² − 2 q·t` is within `slack[y]` of the block's smallest for
/// `y`. `low` is scratch (the block minima).
fn block_candidates(
    scores: &[f32],
    n: usize,
    block: &[u32],
    q_sq: &[f32],
    slack: &[f32],
    low: &mut Vec<f32>,
) -> Vec<Candidate> {
    low.clear();
    low.resize(n, f32::INFINITY);
    // Pass 1, along the columns (contiguous in y, so it vectorises): the block minimum per target.
    for (jb, &x) in block.iter().enumerate() {
        let (col, qx) = (&scores[jb * n..][..n], q_sq[x as usize]);
        for (l, &g) in low.iter_mut().zip(col) {
            let v = qx - 2.0 * g;
            *l = if v < *l { v } else { *l };
        }
    }
    for (l, &s) in low.iter_mut().zip(slack) {
        *l += s;
    }
    // Pass 2: the queries under each target's cut, query after query (so each target's list is
    // in ascending query order).
    let mut out = Vec::new();
    let full = n - n % LANES;
    for (jb, &x) in block.iter().enumerate() {
        let (col, qx) = (&scores[jb * n..][..n], q_sq[x as usize]);
        for base in (0..full).step_by(LANES) {
            let (g, cut) = (&col[base..base + LANES], &low[base..base + LANES]);
            let set = set_lanes(base, lane_mask(|l| qx - 2.0 * g[l] <= cut[l]));
            out.extend(set.map(|y| (y as u32, x, qx - 2.0 * col[y])));
        }
        for y in full..n {
            let v = qx - 2.0 * col[y];
            if v <= low[y] {
                out.push((y as u32, x, v));
            }
        }
    }
    out
}
