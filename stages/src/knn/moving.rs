//! Exact nearest neighbours of *fixed* queries among targets that *move a little* between calls:
//! the point-map step of iterative map refinement (Algorithm 1's wavelet rounds recover a point
//! map 7 times from the same source basis; each time only the target embedding `Φ_j Cᵀ` changes,
//! and late rounds change few matches).
//!
//! # Method (Elkan's bounds for k-means, applied to a nearest-neighbour search)
//!
//! For every query `x` and target `y` a lower bound on their distance is kept in one `m × n`
//! table (bf16, rounded down: `knn::Bound`), together with the drift `S_y`: the sum over calls of how far target `y` moved,
//! `‖t'_y − t_y‖`. By the triangle inequality `‖q − t'_y‖ ≥ ‖q − t_y‖ − ‖t'_y − t_y‖`, so the
//! table stores `B(x, y) = bound + S_y` at the time the bound was made, and `B(x, y) − S_y` is a
//! lower bound now, without touching the table when targets move.
//!
//! Each call, for each query:
//! * `v₀` = an upper bound on the naive loop's f64 squared distance to the previous call's
//!   answer (`screen.rs`), and `τ = √(v₀ + ε)` with `ε` the naive loop's own rounding bound
//!   (module `knn`);
//! * every target with `B(x, y) − S_y ≤ τ` is a candidate; any other target `y` has true
//!   distance above `τ`, hence a naive f64 value above `v₀`, so it cannot be the answer;
//! * the candidates get the naive loop's answer among them (screened, `screen.rs`: first
//!   strict minimum of the naive loop's values), and their bounds refreshed from the
//!   screening's lower ends.
//!
//! A query whose bounds leave too many candidates is answered by the blocked GEMM search of
//! the module (which rewrites its whole row of bounds), or when only a few queries are left
//! over, by the screened check against every target.
//!
//! Either way the answer equals [`super::nearest_neighbors_brute_force`], bit for bit.
//!
//! Every bound is rounded *down* and every drift *up* (margins far above the f64 rounding), so
//! the pruning is certified, never heuristic.

use super::lanes::{lane_mask, lane_squared_difference, norm, set_lanes, LANES};
use super::prepared::{BoundRows, FilterKind, Prepared};
use super::quantise::{bound_down, bound_value, store_down, Bound};
use super::screen::Screen;
use super::{check_finite, KnnError, KnnScalar, Neighbor, RowMajor};
use faer::MatRef;
use rayon::prelude::*;

/// The bound table is skipped (every call is a plain search) above this many entries: 2²⁸
/// entries are 512 MiB (a 12.5k-vertex pair needs 0.3 GiB).
const MAX_TABLE: usize = 1 << 28;

/// A query takes the GEMM path when more than `n / CANDIDATE_FRACTION` targets survive its
/// bounds: its GEMM column costs `n·d` flops at GEMM speed, an exact f64 distance `d` flops
/// at a rate some 10–30× lower, so beyond ~n/32 candidates the GEMM is no dearer (and it
/// refreshes the whole row of bounds).
const CANDIDATE_FRACTION: usize = 32;

/// Up to this many queries left over by the bounds are answered one by one against every
/// target (the screened exact check of `screen.rs`, about 50 µs a query at 5000 × 500)
/// instead of by the GEMM search, whose set-up alone (the filter's copy of all targets) takes
/// 5–15 ms there whatever the number of queries.
const DIRECT_FALLBACK: usize = 128;

/// What the last [`MovingTargets::search`] did (for benchmarks and tests).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MovingStats {
    /// Queries answered by the blocked GEMM search (all of them on a first call).
    pub gemm_queries: usize,
    /// Queries answered from their bounds.
    pub pruned_queries: usize,
    /// Queries the bounds left over that were checked against every target instead of
    /// going through the GEMM search (few of them: [`DIRECT_FALLBACK`]).
    pub direct_queries: usize,
    /// Exact (screened) distances computed for the pruned and the direct queries.
    pub candidates: usize,
}

struct State<S> {
    targets: RowMajor<S>,
    /// `m × n`, row per query: lower bound on the distance plus the target's drift then.
    bounds: Vec<Bound>,
    /// Per target, the sum of its moves so far (rounded up).
    drift: Vec<f64>,
    answers: Vec<u32>,
}

/// Exact nearest neighbours of fixed queries among targets given anew at each call.
pub struct MovingTargets<S> {
    queries: RowMajor<S>,
    /// `‖q‖` of each query (for the rounding bound).
    query_norms: Vec<f64>,
    state: Option<State<S>>,
    /// The buffer the next call's targets are copied into (the call before's targets).
    spare: RowMajor<S>,
    /// A bound table to reuse when a new one is needed (from [`Self::recycle`] or a change
    /// of shape): a fresh 100 MB table is 25k zeroed pages from the kernel, 30–150 ms of
    /// page faults on the benchmark machine.
    spare_bounds: Vec<Bound>,
    stats: MovingStats,
    /// The GEMM filter of the searches (the answers do not depend on it).
    filter: FilterKind,
}

impl<S: KnnScalar> MovingTargets<S> {
    /// The queries (m × d), fixed for the life of the search.
    pub fn new(queries: MatRef<'_, S>) -> Result<Self, KnnError> {
        // Finiteness of the queries (the targets are checked at each call).
        check_finite("query", queries)?;
        let rows: Vec<u32> = (0..queries.nrows() as u32).collect();
        let queries = RowMajor::from_rows(queries, &rows);
        Ok(MovingTargets {
            query_norms: (0..queries.n).map(|x| norm(queries.row(x))).collect(),
            queries,
            state: None,
            spare: RowMajor::default(),
            spare_bounds: Vec::new(),
            stats: MovingStats::default(),
            filter: FilterKind::Fastest,
        })
    }

    /// The same search with the GEMM filter `filter` (the tests compare them).
    #[cfg(test)]
    fn with_filter(mut self, filter: FilterKind) -> Self {
        self.filter = filter;
        self
    }

    /// Takes over the buffers of a search that is done with (its bound table and target
    /// copy), so that this one's first call need not fault in fresh memory.
    pub fn recycle(&mut self, old: MovingTargets<S>) {
        let (bounds, targets) = match old.state {
            Some(state) => (state.bounds, state.targets),
            None => (old.spare_bounds, old.spare),
        };
        if bounds.capacity() > self.spare_bounds.capacity() {
            self.spare_bounds = bounds;
        }
        if targets.data.capacity() > self.spare.data.capacity() {
            self.spare = targets;
        }
    }

    /// The number of queries.
    pub fn n_queries(&self) -> usize {
        self.queries.n
    }

    /// The dimension of the queries.
    pub fn dim(&self) -> usize {
        self.queries.d
    }

    pub fn stats(&self) -> MovingStats {
        self.stats
    }

    /// For each query, its nearest row of `targets` (n × d): equal to
    /// [`super::nearest_neighbors_brute_force`] on the same data.
    pub fn search(&mut self, targets: MatRef<'_, S>) -> Result<Vec<Neighbor>, KnnError> {
        let (m, n) = (self.queries.n, targets.nrows());
        if targets.ncols() != self.queries.d {
            return Err(KnnError::DimensionMismatch {
                query_dim: self.queries.d,
                target_dim: targets.ncols(),
            });
        }
        if n == 0 {
            return Err(KnnError::NoTargets);
        }
        if n > u32::MAX as usize {
            return Err(KnnError::TooManyTargets(n));
        }
        let ids: Vec<u32> = (0..n as u32).collect();
        // The new targets go into the spare buffer (the previous call's), so that no call
        // allocates (and page-faults) tens of MB afresh. Finiteness is checked on the copy,
        // whose rows are contiguous whatever the layout of `targets`.
        let mut t64 = std::mem::take(&mut self.spare);
        t64.refill(targets, &ids);
        if let Some(row) = t64.first_non_finite_row() {
            self.spare = t64;
            return Err(KnnError::NonFinite {
                which: "target",
                row,
            });
        }
        let table = m.checked_mul(n).filter(|&e| e <= MAX_TABLE);
        let reuse = self
            .state
            .as_ref()
            .is_some_and(|s| s.targets.n == n && s.targets.d == t64.d);
        let Some(entries) = table else {
            // Too large to keep bounds: a plain search.
            self.state = None;
            self.stats = MovingStats {
                gemm_queries: m,
                ..Default::default()
            };
            let rows: Vec<u32> = (0..m as u32).collect();
            let found = Prepared::new(&t64, ids, self.filter).search(&self.queries, &rows, None);
            self.spare = t64;
            return Ok(found);
        };
        if !reuse {
            // The old table's storage (or a recycled one) becomes the new table. Its stale
            // entries are never read: the first search below writes every row whole.
            if let Some(old) = self.state.take() {
                self.spare_bounds = old.bounds;
            }
            let mut bounds = std::mem::take(&mut self.spare_bounds);
            bounds.resize(entries, 0);
            bounds.truncate(entries);
            let mut state = State {
                targets: t64,
                bounds,
                drift: vec![0.0; n],
                answers: Vec::new(),
            };
            let rows: Vec<u32> = (0..m as u32).collect();
            let found = Prepared::new(&state.targets, ids, self.filter).search(
                &self.queries,
                &rows,
                Some(BoundRows {
                    rows: state.bounds.chunks_mut(n.max(1)).collect(),
                    drift: &vec![0.0; n],
                }),
            );
            state.answers = found.iter().map(|nb| nb.index).collect();
            self.state = Some(state);
            self.stats = MovingStats {
                gemm_queries: m,
                ..Default::default()
            };
            return Ok(found);
        }
        let state = self.state.as_mut().expect("reuse implies a state");
        // How far each target moved, rounded up: the computed norm errs by a relative
        // (d + 2)·2⁻⁵³ at most, far below the 1e-9 added; the sum is rounded up too. Also the
        // largest norm of the new targets (for the rounding bound).
        let t_raw_max = state
            .drift
            .par_iter_mut()
            .enumerate()
            .map(|(y, s)| {
                let moved = norm_of_difference(t64.row(y), state.targets.row(y));
                *s = (*s + moved * (1.0 + 1e-9)) * (1.0 + 4.0 * f64::EPSILON);
                norm(t64.row(y))
            })
            .reduce(|| 0.0, f64::max);
        self.spare = std::mem::replace(&mut state.targets, t64);
        let c64 = 4.0 * (state.targets.d as f64 + 4.0) * f64::EPSILON;
        let limit = (n / CANDIDATE_FRACTION).max(16);
        // The drift rounded up to f32 for the test (see `candidates`).
        let drift_up: Vec<f32> = state.drift.iter().map(|&s| round_up_f32(s)).collect();
        // And rounded down for the bounds the GEMM fallback writes (a lower drift only
        // lowers a stored bound).
        let drift_down: Vec<f32> = state.drift.iter().map(|&s| store_down(s)).collect();

        let targets = &state.targets;
        let screen = Screen::new::<S>(targets.d);
        let queries = &self.queries;
        let query_norms = &self.query_norms;
        let answers = &state.answers;
        let drift = &state.drift;
        let pruned: Vec<(Option<Neighbor>, usize)> = state
            .bounds
            .par_chunks_mut(n)
            .enumerate()
            .map_init(
                || (Vec::<u32>::new(), Vec::<f64>::new(), Vec::<u32>::new()),
                |(cand, lower, keep), (x, row)| {
                    let q = queries.row(x);
                    let v0 = screen.upper_distance(q, targets.row(answers[x] as usize));
                    // The naive loop's value differs from the true squared distance by at most this.
                    let eps = c64 * (query_norms[x] + t_raw_max).powi(2);
                    let tau = round_up_f32((v0 + eps).sqrt() * (1.0 + 2e-12));
                    if !candidates(row, &drift_up, tau, limit, cand) {
                        return (None, 0);
                    }
                    // The previous answer is a candidate (its bound is at most its distance).
                    let winner = screen.nearest(q, targets, cand, lower, keep);
                    for (&y, &low) in cand.iter().zip(lower.iter()) {
                        row[y as usize] = bound_down(store_down(low.sqrt() + drift[y as usize]));
                    }
                    (winner, cand.len())
                },
            )
            .collect();

        // The rest through the GEMM search, rewriting their rows of bounds.
        let fallback: Vec<u32> = (0..m as u32)
            .filter(|&x| pruned[x as usize].0.is_none())
            .collect();
        let mut found: Vec<Neighbor> = pruned
            .iter()
            .map(|(nb, _)| {
                nb.unwrap_or(Neighbor {
                    index: 0,
                    squared_distance: f64::INFINITY,
                })
            })
            .collect();
        // Their rows of bounds, in the order of `fallback`.
        let mut rows: Vec<&mut [Bound]> = state
            .bounds
            .chunks_mut(n)
            .zip(&pruned)
            .filter(|(_, (nb, _))| nb.is_none())
            .map(|(row, _)| row)
            .collect();
        let direct = fallback.len() <= DIRECT_FALLBACK;
        let answered: Vec<Neighbor> = if fallback.is_empty() {
            Vec::new()
        } else if direct {
            let all: Vec<u32> = (0..n as u32).collect();
            fallback
                .par_iter()
                .zip(rows.par_iter_mut())
                .map_init(
                    || (Vec::new(), Vec::new()),
                    |(lower, keep), (&x, row)| {
                        let q = queries.row(x as usize);
                        let winner = screen.nearest(q, targets, &all, lower, keep);
                        for ((out, &low), &s) in row.iter_mut().zip(lower.iter()).zip(drift) {
                            *out = bound_down(store_down(low.sqrt() + s));
                        }
                        winner.expect("there are targets")
                    },
                )
                .collect()
        } else {
            Prepared::new(targets, (0..n as u32).collect(), self.filter).search(
                queries,
                &fallback,
                Some(BoundRows {
                    rows,
                    drift: &drift_down,
                }),
            )
        };
        for (&x, nb) in fallback.iter().zip(answered) {
            found[x as usize] = nb;
        }
        state.answers = found.iter().map(|nb| nb.index).collect();
        self.stats = MovingStats {
            gemm_queries: if direct { 0 } else { fallback.len() },
            pruned_queries: m - fallback.len(),
            direct_queries: if direct { fallback.len() } else { 0 },
            candidates: pruned.iter().map(|(_, c)| c).sum::<usize>()
                + if direct { fallback.len() * n } else { 0 },
        };
        Ok(found)
    }
}

/// `‖a − b‖` in f64.
fn norm_of_difference<S: KnnScalar>(a: &[S], b: &[S]) -> f64 {
    lane_squared_difference(a, b).sqrt()
}

/// The targets whose bound does not rule them out, `B(x, y) ≤ τ + S_y`, in index order; false
/// (and `cand` incomplete) as soon as there are more than `limit`. In f32 (a stored bound is
/// an exact f32 value), 16 lanes at a time:
/// `drift_up` is `S_y` and `tau` is `τ`, each rounded *up* by a relative 1e-6 before the
/// conversion to f32 (see [`round_up_f32`]), far more than the f32 sum's own rounding
/// (6e-8), so the f32 sum is still at least `τ + S_y`: a target left out has `B − S_y > τ`
/// exactly.
fn candidates(
    row: &[Bound],
    drift_up: &[f32],
    tau: f32,
    limit: usize,
    cand: &mut Vec<u32>,
) -> bool {
    cand.clear();
    let full = row.len() - row.len() % LANES;
    for base in (0..full).step_by(LANES) {
        let (b, s) = (&row[base..base + LANES], &drift_up[base..base + LANES]);
        let mask = lane_mask(|l| bound_value(b[l]) <= tau + s[l]);
        cand.extend(set_lanes(base, mask).map(|y| y as u32));
        if cand.len() > limit {
            return false;
        }
    }
    for y in full..row.len() {
        if bound_value(row[y]) <= tau + drift_up[y] {
            cand.push(y as u32);
        }
    }
    cand.len() <= limit
}

/// `x` (≥ 0) raised by a relative 1e-6 and converted to f32: at least `x · (1 + 9e-7)` after
/// the conversion's rounding to nearest (relative 6e-8).
fn round_up_f32(x: f64) -> f32 {
    (x * (1.0 + 1e-6)) as f32
}

#[cfg(test)]
mod tests {
    use super::super::nearest_neighbors_brute_force;
    use super::*;
    use crate::synth::SplitMix64;
    use faer::Mat;

    fn random(rng: &mut SplitMix64, rows: usize, cols: usize) -> Mat<f64> {
        Mat::from_fn(rows, cols, |_, _| rng.uniform() * 2.0 - 1.0)
    }

    /// Targets that drift by `step` per call (a random walk), searched 6 times: every answer
    /// equals the naive loop's, and small drifts are answered from the bounds.
    #[test]
    fn drifting_targets_give_the_naive_answer() {
        let mut rng = SplitMix64::new(7);
        for &(m, n, d, step) in &[
            (300, 400, 20, 0.01),
            (257, 300, 64, 0.05),
            (200, 500, 100, 0.3),
            (50, 40, 3, 0.0),
        ] {
            let q = random(&mut rng, m, d);
            // Targets near the queries, as in a point-map refinement.
            let mut t =
                Mat::<f64>::from_fn(n, d, |i, j| q[(i % m, j)] + 0.2 * (rng.uniform() - 0.5));
            let mut search = MovingTargets::new(q.as_ref()).unwrap();
            let mut with_f32 = MovingTargets::new(q.as_ref())
                .unwrap()
                .with_filter(FilterKind::F32);
            let mut pruned = 0;
            for call in 0..6 {
                let fast = search.search(t.as_ref()).unwrap();
                let slow = nearest_neighbors_brute_force(q.as_ref(), t.as_ref(), None).unwrap();
                assert_eq!(fast, slow, "m {m} n {n} d {d} step {step} call {call}");
                assert_eq!(with_f32.search(t.as_ref()).unwrap(), slow);
                let stats = search.stats();
                assert_eq!(
                    stats.gemm_queries + stats.pruned_queries + stats.direct_queries,
                    m
                );
                if call == 0 {
                    assert_eq!(stats.gemm_queries, m, "a first call has no bounds");
                }
                pruned += stats.pruned_queries;
                t = Mat::from_fn(n, d, |i, j| t[(i, j)] + step * (rng.uniform() - 0.5));
            }
            if step <= 0.05 {
                assert!(pruned > 0, "small drifts must be answered from the bounds");
            }
        }
    }

    /// The same in f32 (the refinements' point maps): exact among the f32 points.
    #[test]
    fn drifting_f32_targets_give_the_naive_answer() {
        let mut rng = SplitMix64::new(17);
        let (m, n, d) = (300, 500, 48);
        let q = Mat::<f32>::from_fn(m, d, |_, _| (rng.uniform() * 2.0 - 1.0) as f32);
        let mut t = Mat::<f32>::from_fn(n, d, |i, j| {
            q[(i % m, j)] + (0.2 * (rng.uniform() - 0.5)) as f32
        });
        let mut search = MovingTargets::new(q.as_ref()).unwrap();
        let mut pruned = 0;
        for call in 0..6 {
            // Row-major targets on odd calls (as `PointMapSearch` passes them).
            let fast = if call % 2 == 1 {
                let rows = t.transpose().to_owned();
                search.search(rows.transpose()).unwrap()
            } else {
                search.search(t.as_ref()).unwrap()
            };
            let slow = nearest_neighbors_brute_force(q.as_ref(), t.as_ref(), None).unwrap();
            assert_eq!(fast, slow, "call {call}");
            pruned += search.stats().pruned_queries;
            t = Mat::from_fn(n, d, |i, j| {
                t[(i, j)] + (0.01 * (rng.uniform() - 0.5)) as f32
            });
        }
        assert!(pruned > 0, "small drifts must be answered from the bounds");
        let mut bad = t.clone();
        bad[(7, 3)] = f32::NAN;
        assert!(matches!(
            search.search(bad.as_ref()),
            Err(KnnError::NonFinite {
                which: "target",
                row: 7
            })
        ));
    }

    /// Exact ties and duplicates survive the bounds: the smallest index still wins, and a
    /// target moving onto another one's place is found.
    #[test]
    fn ties_and_duplicates_stay_exact() {
        let mut rng = SplitMix64::new(11);
        let (d, base_n) = (16, 30);
        let base = random(&mut rng, base_n, d);
        let q = Mat::<f64>::from_fn(base_n, d, |i, j| base[(i, j)]);
        let mut search = MovingTargets::new(q.as_ref()).unwrap();
        for call in 0..5 {
            // Three copies of every point; on odd calls the copies are shifted by a hair, so
            // the first copy is no longer always the nearest.
            let shift = if call % 2 == 1 { 1e-12 } else { 0.0 };
            let t = Mat::<f64>::from_fn(3 * base_n, d, |i, j| {
                base[(i % base_n, j)] + shift * (i / base_n) as f64
            });
            let fast = search.search(t.as_ref()).unwrap();
            let slow = nearest_neighbors_brute_force(q.as_ref(), t.as_ref(), None).unwrap();
            assert_eq!(fast, slow, "call {call}");
        }
    }

    #[test]
    fn shape_changes_restart_and_errors_name_the_problem() {
        let mut rng = SplitMix64::new(5);
        let q = random(&mut rng, 20, 4);
        let mut search = MovingTargets::new(q.as_ref()).unwrap();
        for n in [30, 30, 25, 25] {
            let t = random(&mut rng, n, 4);
            let fast = search.search(t.as_ref()).unwrap();
            let slow = nearest_neighbors_brute_force(q.as_ref(), t.as_ref(), None).unwrap();
            assert_eq!(fast, slow);
        }
        let e = search.search(Mat::<f64>::zeros(5, 3).as_ref()).unwrap_err();
        assert_eq!(
            e,
            KnnError::DimensionMismatch {
                query_dim: 4,
                target_dim: 3
            }
        );
        let e = search.search(Mat::<f64>::zeros(0, 4).as_ref()).unwrap_err();
        assert_eq!(e, KnnError::NoTargets);
        let mut bad = random(&mut rng, 6, 4);
        bad[(3, 2)] = f64::INFINITY;
        assert!(matches!(
            MovingTargets::new(bad.as_ref()),
            Err(KnnError::NonFinite {
                which: "query",
                row: 3
            })
        ));
        assert!(matches!(
            search.search(bad.as_ref()),
            Err(KnnError::NonFinite {
                which: "target",
                row: 3
            })
        ));
    }
}
