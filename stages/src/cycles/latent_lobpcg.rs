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
//! twice and orthonormalised by SVQB, which drops directions that are numerically dependent
//! instead of failing like a Cholesky-based orthonormalisation would. Rayleigh–Ritz on the
//! orthonormal `S` gives the next `X` and `P`. `M X` and `M P` are updated by the same linear
//! combinations as `X` and `P` (one operator product per iteration, on `W`), and recomputed
//! explicitly every [`REFRESH`] iterations and before convergence is accepted, so the reported
//! residuals are those of the returned vectors.
//!
//! The preconditioner `T` is the inverse of the diagonal blocks of `M`, `D_i = Σ_{i→j} w I +
//! Σ_{l→i} w C_liᵀ C_li` (block Jacobi, with a tiny shift): for orthogonal maps `D_i` is the
//! weighted degree of shape i, so `T M` is the normalised connection Laplacian, whose spectrum
//! does not depend on the degree spread of a kNN graph.
//!
//! Convergence: every wanted column has `‖M x − θ x‖ ≤ tolerance · ‖M‖₂` (‖M‖₂ from a short power
//! iteration). Not converging within the iteration cap is [`CyclesError::LatentNotConverged`],
//! never a silent answer.
//!
//! # Determinism
//!
//! The start is a deterministic function of the maps (spanning-tree propagation plus seeded
//! noise, [`start_block`]), the operator product runs one shape per task, sums over a shape's
//! edges in edge order, and every inner product `Σ_i X_iᵀ Y_i` is reduced over fixed chunks of
//! shapes in index order; the small dense parts run sequentially (`Par::Seq`). Nothing depends on
//! the number of rayon threads, so results are bit-identical for any thread count.

use super::graph::ShapeGraph;
use super::CyclesError;
use crate::synth::SplitMix64;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;

/// Explicit recomputation of `M X` and `M P` every this many iterations (bounds the drift of the
/// implicitly updated products).
pub const REFRESH: usize = 20;

/// Shapes per partial sum of an inner product: fixed, so the reduction order is fixed.
const CHUNK: usize = 4;

/// Knobs of the iterative solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IterativeParams {
    /// Converged when every wanted residual `‖M x − θ x‖ ≤ tolerance · ‖M‖₂`.
    pub tolerance: f64,
    /// LOBPCG iterations before giving up with [`CyclesError::LatentNotConverged`].
    pub max_iterations: usize,
}

impl Default for IterativeParams {
    fn default() -> Self {
        IterativeParams {
            tolerance: 1e-9,
            max_iterations: 1000,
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
}

/// The block size for `m` wanted eigenpairs: `m` plus guard vectors.
pub fn block_size(m: usize) -> usize {
    m + (m / 10).max(4)
}

/// `M` as an operator on block vectors (`n` blocks of `k × c`).
pub struct LatentOperator<'a> {
    k: usize,
    maps: Vec<MatRef<'a, f64>>,
    weights: Vec<f64>,
    /// Per shape, its off-diagonal terms in edge order: (edge, other shape, whether the shape is
    /// the edge's target, i.e. the term is `−w C_eᵀ y_other` rather than `−w C_e y_other`).
    coupling: Vec<Vec<(usize, usize, bool)>>,
    diag: Vec<Mat<f64>>,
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

    /// The diagonal blocks' inverses (shifted by `1e-6` of the mean diagonal so that a shape
    /// whose block is singular still gets a bounded preconditioner).
    fn preconditioner(&self) -> Result<Vec<Mat<f64>>, CyclesError> {
        let n = self.shapes();
        let trace: f64 = self
            .diag
            .iter()
            .map(|d| (0..self.k).map(|a| d[(a, a)]).sum::<f64>())
            .sum();
        let shift = 1e-6 * trace / (n * self.k) as f64;
        self.diag
            .par_iter()
            .map(|d| {
                let (vals, vecs) = eigh_seq(d.as_ref())?;
                let scaled = Mat::from_fn(self.k, self.k, |a, c| {
                    vecs[(a, c)] / (vals[c].max(0.0) + shift)
                });
                let mut inv = Mat::zeros(self.k, self.k);
                matmul(
                    &mut inv,
                    Accum::Replace,
                    &scaled,
                    vecs.transpose(),
                    1.0,
                    Par::Seq,
                );
                Ok(inv)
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

/// Symmetric eigendecomposition, ascending, sequential (bit-identical for any thread count).
pub fn eigh_seq(a: MatRef<'_, f64>) -> Result<(Vec<f64>, Mat<f64>), CyclesError> {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::evd;
    let n = a.nrows();
    let mut u = Mat::zeros(n, n);
    let mut s = faer::diag::Diag::zeros(n);
    let scratch = evd::self_adjoint_evd_scratch::<f64>(
        n,
        evd::ComputeEigenvectors::Yes,
        Par::Seq,
        Default::default(),
    );
    evd::self_adjoint_evd(
        a,
        s.as_mut(),
        Some(u.as_mut()),
        Par::Seq,
        MemStack::new(&mut MemBuffer::new(scratch)),
        Default::default(),
    )
    .map_err(|_| CyclesError::Eigen)?;
    Ok(((0..n).map(|i| s[i]).collect(), u))
}

// ---------------------------------------------------------------------------------------------
// Block vectors: `n` blocks of `k × c`, one per shape.

/// `Σ_i a_iᵀ b_i` (`ca × cb`), reduced over fixed chunks in index order.
fn gram(a: &[Mat<f64>], b: &[Mat<f64>]) -> Mat<f64> {
    let (ca, cb) = (a[0].ncols(), b[0].ncols());
    let partial: Vec<Mat<f64>> = a
        .par_chunks(CHUNK)
        .zip(b.par_chunks(CHUNK))
        .map(|(xa, xb)| {
            let mut g = Mat::zeros(ca, cb);
            for (p, q) in xa.iter().zip(xb) {
                matmul(&mut g, Accum::Add, p.transpose(), q, 1.0, Par::Seq);
            }
            g
        })
        .collect();
    let mut g = Mat::zeros(ca, cb);
    for p in &partial {
        g += p;
    }
    g
}

/// Column norms of a block vector.
fn col_norms(a: &[Mat<f64>]) -> Vec<f64> {
    let c = a[0].ncols();
    let partial: Vec<Vec<f64>> = a
        .par_chunks(CHUNK)
        .map(|blocks| {
            let mut s = vec![0.0; c];
            for b in blocks {
                for (j, sj) in s.iter_mut().enumerate() {
                    *sj += b.col(j).squared_norm_l2();
                }
            }
            s
        })
        .collect();
    let mut s = vec![0.0; c];
    for p in &partial {
        for (x, y) in s.iter_mut().zip(p) {
            *x += y;
        }
    }
    s.into_iter().map(f64::sqrt).collect()
}

/// `a_i q` per shape.
fn times(a: &[Mat<f64>], q: MatRef<'_, f64>) -> Vec<Mat<f64>> {
    a.par_iter()
        .map(|b| {
            let mut o = Mat::zeros(b.nrows(), q.ncols());
            matmul(&mut o, Accum::Replace, b, q, 1.0, Par::Seq);
            o
        })
        .collect()
}

/// `a_i −= x_i q` per shape.
fn sub_times(a: &mut [Mat<f64>], x: &[Mat<f64>], q: MatRef<'_, f64>) {
    a.par_iter_mut().zip(x).for_each(|(b, xb)| {
        matmul(b, Accum::Add, xb, q, -1.0, Par::Seq);
    });
}

/// The listed columns of each block.
fn columns(a: &[Mat<f64>], cols: &[usize]) -> Vec<Mat<f64>> {
    a.iter()
        .map(|b| Mat::from_fn(b.nrows(), cols.len(), |r, c| b[(r, cols[c])]))
        .collect()
}

/// Blocks side by side.
fn hcat(parts: &[&[Mat<f64>]]) -> Vec<Mat<f64>> {
    let n = parts[0].len();
    (0..n)
        .map(|i| {
            let rows = parts[0][i].nrows();
            let cols: usize = parts.iter().map(|p| p[i].ncols()).sum();
            let mut o = Mat::zeros(rows, cols);
            let mut at = 0;
            for p in parts {
                let w = p[i].ncols();
                o.as_mut().submatrix_mut(0, at, rows, w).copy_from(&p[i]);
                at += w;
            }
            o
        })
        .collect()
}

/// SVQB: the `c × c'` matrix `Q` with `Zᵀ Z = I` for `Z ← Z Q`, dropping directions whose
/// relative squared singular value is below `1e-12` (numerically dependent columns).
fn svqb(z: &[Mat<f64>]) -> Result<Mat<f64>, CyclesError> {
    let g = gram(z, z);
    let c = g.ncols();
    let d: Vec<f64> = (0..c)
        .map(|j| {
            let v = g[(j, j)];
            if v > 0.0 {
                1.0 / v.sqrt()
            } else {
                0.0
            }
        })
        .collect();
    let scaled = Mat::from_fn(c, c, |a, b| 0.5 * (g[(a, b)] + g[(b, a)]) * d[a] * d[b]);
    let (vals, vecs) = eigh_seq(scaled.as_ref())?;
    let top = vals.last().copied().unwrap_or(0.0);
    let keep: Vec<usize> = (0..c).filter(|&j| vals[j] > 1e-12 * top).collect();
    Ok(Mat::from_fn(c, keep.len(), |a, b| {
        d[a] * vecs[(a, keep[b])] / vals[keep[b]].sqrt()
    }))
}

/// Orthonormalise `z` (and transform `az = M z` alike) by two SVQB passes.
fn orthonormalise(
    z: &mut Vec<Mat<f64>>,
    mut az: Option<&mut Vec<Mat<f64>>>,
) -> Result<(), CyclesError> {
    for _ in 0..2 {
        if z[0].ncols() == 0 {
            return Ok(());
        }
        let q = svqb(z)?;
        *z = times(z, q.as_ref());
        if let Some(az) = az.as_deref_mut() {
            *az = times(az, q.as_ref());
        }
    }
    Ok(())
}

/// Remove from `z` (and `az`) its components along the orthonormal `x` (with `ax = M x`).
fn project_out(
    z: &mut [Mat<f64>],
    az: Option<&mut [Mat<f64>]>,
    x: &[Mat<f64>],
    ax: Option<&[Mat<f64>]>,
) {
    let h = gram(x, z);
    sub_times(z, x, h.as_ref());
    if let (Some(az), Some(ax)) = (az, ax) {
        sub_times(az, ax, h.as_ref());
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
    let n = graph.n();
    let mut y: Vec<Option<Mat<f64>>> = vec![None; n];
    y[0] = Some(Mat::from_fn(k, b, |r, c| if r == c { 1.0 } else { 0.0 }));
    let mut queue = std::collections::VecDeque::from([0usize]);
    while let Some(i) = queue.pop_front() {
        for &j in graph.neighbours(i) {
            if y[j].is_some() {
                continue;
            }
            let yi = y[i].as_ref().expect("visited");
            let mut yj = Mat::zeros(k, b);
            if let Some(e) = graph.edge_index(j, i) {
                let c = maps[e].submatrix(0, 0, k, k);
                matmul(&mut yj, Accum::Replace, c, yi, 1.0, Par::Seq);
            } else {
                let e = graph.edge_index(i, j).expect("neighbours share an edge");
                let c = maps[e].submatrix(0, 0, k, k);
                matmul(&mut yj, Accum::Replace, c.transpose(), yi, 1.0, Par::Seq);
            }
            y[j] = Some(yj);
            queue.push_back(j);
        }
    }
    let mut rng = SplitMix64::new(0x5eed_1a7e);
    y.into_iter()
        .map(|yi| {
            let yi = yi.expect("the graph is connected");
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

/// Rayleigh–Ritz on an orthonormal `s` with `as_ = M s`: the ascending Ritz values and the
/// coefficient matrix of the Ritz vectors.
fn rayleigh_ritz(s: &[Mat<f64>], as_: &[Mat<f64>]) -> Result<(Vec<f64>, Mat<f64>), CyclesError> {
    let h = gram(s, as_);
    let c = h.ncols();
    let sym = Mat::from_fn(c, c, |a, b| 0.5 * (h[(a, b)] + h[(b, a)]));
    eigh_seq(sym.as_ref())
}

/// The `m` smallest eigenpairs of `op` by LOBPCG from `start` (`b ≥ m` columns per block).
pub fn lobpcg(
    op: &LatentOperator<'_>,
    start: Vec<Mat<f64>>,
    m: usize,
    params: &IterativeParams,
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
        });
    }
    let threshold = params.tolerance * norm;
    let mut ax = op.apply(&x);
    let (mut theta, v) = rayleigh_ritz(&x, &ax)?;
    x = times(&x, v.as_ref());
    ax = times(&ax, v.as_ref());
    let b = b.min(x[0].ncols());
    let mut p: Option<(Vec<Mat<f64>>, Vec<Mat<f64>>)> = None;
    let pre = op.preconditioner()?;
    let mut since_refresh = 0usize;
    let mut worst = f64::INFINITY;
    for iteration in 0..params.max_iterations {
        let mut r = ax.clone();
        let diag = Mat::from_fn(b, b, |a, c| if a == c { theta[a] } else { 0.0 });
        sub_times(&mut r, &x, diag.as_ref());
        let res = col_norms(&r);
        worst = res[..m].iter().fold(0.0f64, |w, &v| w.max(v));
        if worst <= threshold || since_refresh >= REFRESH {
            if since_refresh > 0 {
                // Accept only on an explicit product; this also bounds the drift of the
                // implicit updates and of the orthonormality of X.
                orthonormalise(&mut x, None)?;
                ax = op.apply(&x);
                let (values, v) = rayleigh_ritz(&x, &ax)?;
                x = times(&x, v.as_ref());
                ax = times(&ax, v.as_ref());
                theta = values;
                if let Some((pp, ap)) = p.as_mut() {
                    *ap = op.apply(pp);
                }
                since_refresh = 0;
                continue;
            }
            if worst <= threshold {
                return Ok(IterativeEigen {
                    values: theta[..m].to_vec(),
                    vectors: columns(&x, &(0..m).collect::<Vec<_>>()),
                    iterations: iteration,
                    residual: worst / norm,
                });
            }
        }
        since_refresh += 1;
        let active: Vec<usize> = (0..b).filter(|&c| res[c] > threshold).collect();
        // Preconditioned residuals of the active columns.
        let r_active = columns(&r, &active);
        let mut w: Vec<Mat<f64>> = r_active
            .par_iter()
            .zip(pre.par_iter())
            .map(|(rb, t)| {
                let mut o = Mat::zeros(rb.nrows(), rb.ncols());
                matmul(&mut o, Accum::Replace, t, rb, 1.0, Par::Seq);
                o
            })
            .collect();
        if let Some((pp, ap)) = p.as_mut() {
            for _ in 0..2 {
                project_out(pp, Some(ap), &x, Some(&ax));
            }
            orthonormalise(pp, Some(ap))?;
        }
        for _ in 0..2 {
            project_out(&mut w, None, &x, None);
            if let Some((pp, _)) = p.as_ref() {
                if pp[0].ncols() > 0 {
                    project_out(&mut w, None, pp, None);
                }
            }
            orthonormalise(&mut w, None)?;
        }
        let aw = op.apply(&w);
        let (s, as_) = match p.as_ref() {
            Some((pp, ap)) => (hcat(&[&x, pp, &w]), hcat(&[&ax, ap, &aw])),
            None => (hcat(&[&x, &w]), hcat(&[&ax, &aw])),
        };
        let (values, v) = rayleigh_ritz(&s, &as_)?;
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
