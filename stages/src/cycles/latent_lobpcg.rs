//! The `m` smallest eigenpairs of the latent-basis matrix `M = Σ_e w_e B_eᵀ B_e` without forming
//! it (issue 18): a blocked, preconditioned LOBPCG on block vectors stored shape by shape.
//!
//! # Why
//!
//! `M` is `nk × nk` but has only one `k × k` block per directed edge plus the diagonal blocks, and
//! only its `m` smallest eigenpairs are wanted. The dense path (`latent.rs`) stores `M` whole
//! (`8 (nk)²` bytes: 2 GB at nk = 16 000) and diagonalises it completely (`O((nk)³)`); here memory
//! is `O(n k b)` for block size `b ≈ 1.1 m` and the work per iteration is one product `M W`
//! (`O(E k² b)`) plus dense algebra on `nk × 3b` blocks (`O(nk b²)`).
//!
//! # Method (Knyazev 2001, with the SVQB orthonormalisation of Stathopoulos & Wu 2002 and the
//! soft locking and explicit residual checks of Duersch, Shao, Yang & Gu 2018)
//!
//! Each iteration builds the trial space `S = [X, P, W]`: the current Ritz vectors `X` (`b`
//! columns, `m` wanted plus guard vectors that speed up the convergence of the last wanted ones),
//! the previous search directions `P`, and the preconditioned residuals `W = T (M X − X Θ)` of the
//! columns not yet converged. `P` and `W` are orthogonalised against `X` (and `W` against `P`)
//! and orthonormalised by SVQB, which drops directions that are numerically dependent instead of
//! failing like a Cholesky-based orthonormalisation would; a projection is repeated only after
//! cancellation and an SVQB pass only after an ill-conditioned one (`latent_blocks.rs`), which
//! on the 80 FAUST_r shapes makes an iteration 17 % cheaper (1.69 → 1.40 s) at the same Σθ.
//! Rayleigh–Ritz on the orthonormal `S` (from the upper blocks of `Sᵀ M S`) gives the next `X`
//! and `P`. `M X` and `M P` are updated by the same linear combinations as `X` and `P` (one
//! operator product per iteration, on `W`), and recomputed explicitly every [`REFRESH`]
//! iterations and before convergence is accepted, so the reported residuals are those of the
//! returned vectors.
//!
//! The preconditioner `T` (`latent_precond.rs`) is by default the shifted inverse of the
//! connection Laplacian the maps would give if they were exactly consistent, built from frames
//! propagated along a spanning tree; block Jacobi (the inverse diagonal blocks of `M`) is the
//! alternative. Both are SPD for any maps, so a poor preconditioner only costs iterations.
//!
//! Convergence: every wanted column has `‖M x − θ x‖ ≤ tolerance · ‖M‖₂` (‖M‖₂ from a short power
//! iteration), or the objective has stopped falling: `Σ θ` over the wanted columns (the
//! `tr(Xᵀ M X)` that the latent bases minimise, and that LOBPCG lowers monotonically) fell by at
//! most `objective_tolerance` of itself over the last [`STALL_WINDOW`] iterations.
//!
//! The second rule exists because of real maps at `m = k`. On synthetic, nearly consistent maps the
//! wanted eigenvalues sit near 0, far below the rest, and the residuals reach 1e-9 in 10–30
//! iterations. On the 80 FAUST_r shapes (k = m = 200) the high-frequency latent directions are
//! inconsistent: `θ_m ≈ 0.444` against `θ_b ≈ 0.487` for the last guard vector, so the last wanted
//! eigenvectors sit in a dense band of the spectrum and converge at a crawl (residual 2e-4 after
//! 120 iterations; the run failed after 1000 at 8e-9). Inside such a band the individual
//! eigenvectors are ill-determined by the maps themselves, while the objective, which is
//! quadratic in the subspace error, settles early; measured there (BENCHMARKS.md, "Latent bases
//! on real maps"), stopping at an objective tolerance of 1e-4 (86 iterations) moves 0.07 % of the
//! point maps' vertices against a 10× tighter stop (120 iterations), 1e-3 (37 iterations) 0.42 %;
//! and the collection's errors against the ground truth are the same at 1e-3 as at 1e-4 (mean
//! 0.01203, cycle error 0.01191, 419 against 418 edges better than pairwise), so 1e-3 is the
//! default. The result records which rule stopped it ([`IterativeEigen::stalled`]). Reaching the
//! iteration cap with neither rule met is [`CyclesError::LatentNotConverged`], never a silent
//! answer.
//!
//! # Determinism
//!
//! The start is a deterministic function of the maps (spanning-tree propagation plus seeded
//! noise, [`start_block`]), the operator product runs one shape per task, sums over a shape's
//! edges in edge order, and every inner product `Σ_i X_iᵀ Y_i` is reduced over fixed chunks of
//! shapes in index order; the small dense parts run sequentially (`Par::Seq`). Nothing depends on
//! the number of rayon threads, so results are bit-identical for any thread count.

use super::graph::ShapeGraph;
use super::latent_blocks::{
    cancelled, col_norms, columns, eigh_seq, hcat, orthonormalise, project_out, sub_times,
    symmetric_gram, times,
};
use super::latent_precond::tree_frames;
pub use super::latent_precond::{Preconditioner, PreconditionerKind};
use super::CyclesError;
use crate::synth::SplitMix64;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;

/// Explicit recomputation of `M X` and `M P` every this many iterations (bounds the drift of the
/// implicitly updated products).
pub const REFRESH: usize = 20;

/// The iterations over which [`IterativeParams::objective_tolerance`] measures the objective's
/// decrease.
pub const STALL_WINDOW: usize = 10;

/// The default [`IterativeParams::objective_tolerance`] (and of the pipeline key
/// `consistency.latent_objective_tolerance`): see the module docs and BENCHMARKS.md, "Latent bases on real maps", for the point maps and
/// errors it gives against tighter solves.
pub const OBJECTIVE_TOLERANCE: f64 = 1e-3;

/// A block vector: `n` blocks of `k × c`, one per shape.
type Blocks = Vec<Mat<f64>>;

/// Knobs of the iterative solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IterativeParams {
    /// Converged when every wanted residual `‖M x − θ x‖ ≤ tolerance · ‖M‖₂`.
    pub tolerance: f64,
    /// Also converged when the objective `Σ θ` over the wanted columns fell by at most this
    /// fraction of itself over the last [`STALL_WINDOW`] iterations (0 disables). See
    /// [`lobpcg`] for why this is a stopping rule and not a failure.
    pub objective_tolerance: f64,
    /// LOBPCG iterations before giving up with [`CyclesError::LatentNotConverged`].
    pub max_iterations: usize,
    /// Guard vectors as a fraction of `m` (at least 4): the last wanted eigenpairs converge at a
    /// rate set by the gap between `λ_m` and `λ_{b+1}`, so more guards mean fewer, dearer
    /// iterations.
    pub guard: f64,
    /// The preconditioner (`latent_precond.rs`).
    pub preconditioner: PreconditionerKind,
}

impl Default for IterativeParams {
    fn default() -> Self {
        IterativeParams {
            tolerance: 1e-9,
            objective_tolerance: OBJECTIVE_TOLERANCE,
            max_iterations: 1000,
            guard: 0.1,
            preconditioner: PreconditionerKind::default(),
        }
    }
}

/// The eigenpairs found and how.
#[derive(Debug, Clone)]
pub struct IterativeEigen {
    /// The `m` smallest eigenvalues, ascending.
    pub values: Vec<f64>,
    /// The eigenvectors, shape by shape: `n` blocks of `k × m`, orthonormal as one `nk × m`.
    pub vectors: Vec<Mat<f64>>,
    pub iterations: usize,
    /// Largest `‖M x − θ x‖ / ‖M‖₂` over the wanted columns, from an explicit product.
    pub residual: f64,
    /// Whether the objective rule stopped the solve before every residual met the tolerance.
    pub stalled: bool,
    /// That residual at every iteration (for benchmarks and diagnosis).
    pub history: Vec<f64>,
}

/// The block size for `m` wanted eigenpairs: `m` plus `guard · m` (at least 4) guard vectors.
pub fn block_size(m: usize, guard: f64) -> usize {
    m + ((guard.max(0.0) * m as f64).ceil() as usize).max(4)
}

/// `M` as an operator on block vectors (`n` blocks of `k × c`).
pub struct LatentOperator<'a> {
    pub(super) k: usize,
    maps: Vec<MatRef<'a, f64>>,
    weights: Vec<f64>,
    /// Per shape, its off-diagonal terms in edge order: (edge, other shape, whether the shape is
    /// the edge's target, i.e. the term is `−w C_eᵀ y_other` rather than `−w C_e y_other`).
    coupling: Vec<Vec<(usize, usize, bool)>>,
    pub(super) diag: Vec<Mat<f64>>,
}

impl<'a> LatentOperator<'a> {
    /// The operator of the leading `k × k` blocks of `maps` (validated by the caller).
    pub fn new(
        graph: &ShapeGraph,
        maps: &[MatRef<'a, f64>],
        k: usize,
        weights: Option<&[f64]>,
    ) -> Self {
        let n = graph.n();
        let maps: Vec<MatRef<'a, f64>> = maps.iter().map(|c| c.submatrix(0, 0, k, k)).collect();
        let weights: Vec<f64> = (0..maps.len())
            .map(|e| weights.map_or(1.0, |w| w[e]))
            .collect();
        let mut coupling = vec![Vec::new(); n];
        for (e, &(i, j)) in graph.edges().iter().enumerate() {
            if weights[e] != 0.0 {
                coupling[i].push((e, j, false));
                coupling[j].push((e, i, true));
            }
        }
        let diag = coupling
            .par_iter()
            .map(|terms| {
                let mut d = Mat::<f64>::zeros(k, k);
                for &(e, _, target) in terms {
                    let w = weights[e];
                    if target {
                        let c = maps[e];
                        matmul(&mut d, Accum::Add, c.transpose(), c, w, Par::Seq);
                    } else {
                        for a in 0..k {
                            d[(a, a)] += w;
                        }
                    }
                }
                d
            })
            .collect();
        LatentOperator {
            k,
            maps,
            weights,
            coupling,
            diag,
        }
    }

    pub fn shapes(&self) -> usize {
        self.diag.len()
    }

    /// `M y`, one shape per task.
    pub fn apply(&self, y: &[Mat<f64>]) -> Vec<Mat<f64>> {
        (0..self.shapes())
            .into_par_iter()
            .map(|s| {
                let mut out = Mat::zeros(self.k, y[s].ncols());
                matmul(
                    &mut out,
                    Accum::Replace,
                    &self.diag[s],
                    &y[s],
                    1.0,
                    Par::Seq,
                );
                for &(e, other, target) in &self.coupling[s] {
                    let c = if target {
                        self.maps[e].transpose()
                    } else {
                        self.maps[e]
                    };
                    matmul(
                        &mut out,
                        Accum::Add,
                        c,
                        &y[other],
                        -self.weights[e],
                        Par::Seq,
                    );
                }
                out
            })
            .collect()
    }

    /// `‖M‖₂` from 30 power iterations on a fixed start (a lower bound within a few percent;
    /// only used to make the tolerance relative).
    fn norm_estimate(&self) -> f64 {
        let mut rng = SplitMix64::new(0x6c61_7465_6e74);
        let mut v: Vec<Mat<f64>> = (0..self.shapes())
            .map(|_| Mat::from_fn(self.k, 1, |_, _| rng.uniform() - 0.5))
            .collect();
        let mut norm = 0.0;
        for _ in 0..30 {
            let len = col_norms(&v)[0];
            if len == 0.0 {
                return 0.0;
            }
            for b in &mut v {
                *b = &*b * faer::Scale(1.0 / len);
            }
            v = self.apply(&v);
            norm = col_norms(&v)[0];
        }
        norm
    }
}

/// The deterministic start: the first `b` latent directions propagated from shape 0 along a
/// breadth-first spanning tree (`Y_j = C_ji Y_i`, or `C_ijᵀ Y_i` where only `i → j` exists), which
/// is close to the answer for a nearly consistent collection, plus seeded Gaussian noise of
/// relative size 1e-2 so that no eigenvector is missed, and pure noise in the columns beyond `k`.
pub fn start_block(
    graph: &ShapeGraph,
    maps: &[MatRef<'_, f64>],
    k: usize,
    b: usize,
) -> Vec<Mat<f64>> {
    let y = tree_frames(graph, maps, k, b);
    let mut rng = SplitMix64::new(0x5eed_1a7e);
    y.into_iter()
        .map(|yi| {
            Mat::from_fn(k, b, |r, c| {
                let noise = normal(&mut rng);
                if c < k {
                    yi[(r, c)] + 1e-2 * noise
                } else {
                    noise
                }
            })
        })
        .collect()
}

fn normal(rng: &mut SplitMix64) -> f64 {
    let u1 = rng.uniform().max(1e-300);
    let u2 = rng.uniform();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Rayleigh–Ritz on an orthonormal `S = [S_1 …]` with `M S = [A_1 …]`, given part by part: the
/// ascending Ritz values and the coefficient matrix of the Ritz vectors.
fn rayleigh_ritz(
    s: &[&[Mat<f64>]],
    as_: &[&[Mat<f64>]],
) -> Result<(Vec<f64>, Mat<f64>), CyclesError> {
    eigh_seq(symmetric_gram(s, as_).as_ref())
}

/// One iteration's state, for [`lobpcg_observed`].
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    pub iteration: usize,
    /// Largest `‖M x − θ x‖ / ‖M‖₂` over the wanted columns (implicitly updated products).
    pub residual: f64,
    /// `Σ θ` over the wanted columns: the objective `tr(Xᵀ M X)` the solver minimises.
    pub objective: f64,
    /// The `m`-th (last wanted) and the last (`b`-th) Ritz value.
    pub last_wanted: f64,
    pub last_guard: f64,
    /// Columns still iterated (not yet below the tolerance).
    pub active: usize,
}

/// The `m` smallest eigenpairs of `op` by LOBPCG from `start` (`b ≥ m` columns per block).
pub fn lobpcg(
    op: &LatentOperator<'_>,
    pre: &Preconditioner,
    start: Vec<Mat<f64>>,
    m: usize,
    params: &IterativeParams,
) -> Result<IterativeEigen, CyclesError> {
    lobpcg_observed(op, pre, start, m, params, &mut |_| {})
}

/// [`lobpcg`], calling `observe` once per iteration (benchmarks and diagnosis).
pub fn lobpcg_observed(
    op: &LatentOperator<'_>,
    pre: &Preconditioner,
    start: Vec<Mat<f64>>,
    m: usize,
    params: &IterativeParams,
    observe: &mut dyn FnMut(&Progress),
) -> Result<IterativeEigen, CyclesError> {
    let b = start[0].ncols();
    let norm = op.norm_estimate();
    let mut x = start;
    orthonormalise(&mut x, None)?;
    if x[0].ncols() < m {
        return Err(CyclesError::Eigen);
    }
    if norm == 0.0 {
        // M = 0: every orthonormal block is an eigenbasis.
        return Ok(IterativeEigen {
            values: vec![0.0; m],
            vectors: columns(&x, &(0..m).collect::<Vec<_>>()),
            iterations: 0,
            residual: 0.0,
            stalled: false,
            history: Vec::new(),
        });
    }
    let threshold = params.tolerance * norm;
    let mut ax = op.apply(&x);
    let (mut theta, v) = rayleigh_ritz(&[&x], &[&ax])?;
    x = times(&x, v.as_ref());
    ax = times(&ax, v.as_ref());
    let b = b.min(x[0].ncols());
    // The search directions and M times them.
    let mut p: Option<(Blocks, Blocks)> = None;
    let mut since_refresh = 0usize;
    let mut worst = f64::INFINITY;
    let mut history = Vec::new();
    let mut objectives: Vec<f64> = Vec::new();
    for iteration in 0..params.max_iterations {
        let mut r = ax.clone();
        let diag = Mat::from_fn(b, b, |a, c| if a == c { theta[a] } else { 0.0 });
        sub_times(&mut r, &x, diag.as_ref());
        let res = col_norms(&r);
        worst = res[..m].iter().fold(0.0f64, |w, &v| w.max(v));
        history.push(worst / norm);
        let objective: f64 = theta[..m].iter().sum();
        objectives.push(objective);
        let stalled = params.objective_tolerance > 0.0
            && objectives.len() > STALL_WINDOW
            && objectives[objectives.len() - 1 - STALL_WINDOW] - objective
                <= params.objective_tolerance * objective.abs();
        let done = worst <= threshold || stalled;
        if done || since_refresh >= REFRESH {
            if since_refresh > 0 {
                // Accept only on an explicit product; this also bounds the drift of the
                // implicit updates and of the orthonormality of X.
                orthonormalise(&mut x, None)?;
                ax = op.apply(&x);
                let (values, v) = rayleigh_ritz(&[&x], &[&ax])?;
                x = times(&x, v.as_ref());
                ax = times(&ax, v.as_ref());
                theta = values;
                if let Some((pp, ap)) = p.as_mut() {
                    *ap = op.apply(pp);
                }
                since_refresh = 0;
                continue;
            }
            if done {
                return Ok(IterativeEigen {
                    values: theta[..m].to_vec(),
                    vectors: columns(&x, &(0..m).collect::<Vec<_>>()),
                    iterations: iteration,
                    residual: worst / norm,
                    stalled: worst > threshold,
                    history,
                });
            }
        }
        since_refresh += 1;
        let active: Vec<usize> = (0..b).filter(|&c| res[c] > threshold).collect();
        observe(&Progress {
            iteration,
            residual: worst / norm,
            objective: theta[..m].iter().sum(),
            last_wanted: theta[m - 1],
            last_guard: theta[b - 1],
            active: active.len(),
        });
        // Preconditioned residuals of the active columns.
        let mut w = pre.apply(&columns(&r, &active));
        // P and W against X (and W against P): a projection is repeated only where it cancelled
        // most of a column (`cancelled`), and orthonormalisation takes a second pass only where
        // the first was ill-conditioned.
        if let Some((pp, ap)) = p.as_mut() {
            for _ in 0..2 {
                let before = col_norms(pp);
                project_out(pp, Some(ap), &x, Some(&ax));
                if !cancelled(&before, &col_norms(pp)) {
                    break;
                }
            }
            orthonormalise(pp, Some(ap))?;
        }
        for _ in 0..2 {
            let before = col_norms(&w);
            project_out(&mut w, None, &x, None);
            if let Some((pp, _)) = p.as_ref() {
                if pp[0].ncols() > 0 {
                    project_out(&mut w, None, pp, None);
                }
            }
            let again = cancelled(&before, &col_norms(&w));
            orthonormalise(&mut w, None)?;
            if !again {
                break;
            }
        }
        let aw = op.apply(&w);
        let (values, v) = match p.as_ref() {
            Some((pp, ap)) => rayleigh_ritz(&[&x, pp, &w], &[&ax, ap, &aw])?,
            None => rayleigh_ritz(&[&x, &w], &[&ax, &aw])?,
        };
        let (s, as_) = match p.as_ref() {
            Some((pp, ap)) => (hcat(&[&x, pp, &w]), hcat(&[&ax, ap, &aw])),
            None => (hcat(&[&x, &w]), hcat(&[&ax, &aw])),
        };
        let total = v.nrows();
        let coef_x = v.as_ref().submatrix(0, 0, total, b);
        // The new directions: the non-X part of the new Ritz vectors of the active columns.
        let tail = total - b;
        let coef_p = Mat::from_fn(tail, active.len(), |a, c| v[(b + a, active[c])]);
        let s_tail: Vec<Mat<f64>> = s
            .iter()
            .map(|blk| blk.as_ref().submatrix(0, b, blk.nrows(), tail).to_owned())
            .collect();
        let as_tail: Vec<Mat<f64>> = as_
            .iter()
            .map(|blk| blk.as_ref().submatrix(0, b, blk.nrows(), tail).to_owned())
            .collect();
        x = times(&s, coef_x);
        ax = times(&as_, coef_x);
        p = if tail > 0 && !active.is_empty() {
            Some((
                times(&s_tail, coef_p.as_ref()),
                times(&as_tail, coef_p.as_ref()),
            ))
        } else {
            None
        };
        theta = values[..b].to_vec();
    }
    Err(CyclesError::LatentNotConverged {
        iterations: params.max_iterations,
        residual: worst / norm,
        tolerance: params.tolerance,
    })
}
