//! Preconditioners for the iterative latent solver (`latent_lobpcg.rs`).
//!
//! LOBPCG converges at a rate set by how well the preconditioner `T` approximates `M⁻¹` on the
//! slow directions. Those are the smooth ones over the shape graph: a kNN graph of many shapes has
//! a small algebraic connectivity, so the near-null space of `M` (the `k` consistent latent
//! directions) is separated from the next eigenvalues by a gap that shrinks with `n`.
//!
//! * [`PreconditionerKind::BlockJacobi`]: the inverses of the diagonal blocks `D_i` of `M`. Cheap
//!   and always valid, but for orthogonal maps `D_i` is the weighted degree times `I`, so it only
//!   rescales shapes and does nothing for the smooth directions.
//! * [`PreconditionerKind::Connection`] (default): for a consistent orthogonal collection,
//!   `C_ij = F_i F_jᵀ` with frames `F_i`, and `M = F (L ⊗ I_k) Fᵀ` where `F = diag(F_i)` and `L` is
//!   the weighted graph Laplacian (each directed edge adds `w` to `L_ii` and `L_jj`, `−w` to `L_ij`
//!   and `L_ji`). So `T = F ((L + σI)⁻¹ ⊗ I_k) Fᵀ` is the inverse of a shifted `M` there, and a
//!   good approximation of it for nearly consistent maps. The frames come from propagating the
//!   maps along a breadth-first spanning tree from shape 0 ([`tree_frames`]) and taking their
//!   orthogonal polar factors; `L` is `n × n` and inverted densely. Applying `T` costs two
//!   `k × k` products per shape plus an `n × n` mix, far less than one product with `M`.
//!
//! Both are symmetric positive definite, as LOBPCG needs, whatever the maps are: a poor frame only
//! makes convergence slower, never wrong (the residual test is on `M` itself).

use super::graph::ShapeGraph;
use super::latent_blocks::eigh_seq;
use super::latent_lobpcg::LatentOperator;
use super::CyclesError;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;

/// The connection preconditioner's shift `σ` as a fraction of the mean weighted degree. The
/// wanted eigenvalues are not 0 but the inconsistency of the maps; `(L + σI)⁻¹` with `σ` near
/// that level mimics `(M − λ_m)⁻¹` best. Measured (k = m = 200, noise 0.01, kNN graphs): 0.1 took
/// 11 iterations at n = 20 and 17 at n = 40; 0.03 and 0.3 took 12 at n = 20, 1e-3 took 61 and 71
/// (block Jacobi: 21 and 44).
const CONNECTION_SHIFT: f64 = 0.1;

/// Which preconditioner the iterative solver uses (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PreconditionerKind {
    BlockJacobi,
    #[default]
    Connection,
}

/// A built preconditioner.
pub enum Preconditioner {
    /// `T_i = D_i⁻¹` per shape.
    BlockJacobi(Vec<Mat<f64>>),
    /// `T = F ((L + σI)⁻¹ ⊗ I) Fᵀ`: the orthogonal frames and `(L + σI)⁻¹`.
    Connection {
        frames: Vec<Mat<f64>>,
        mix: Mat<f64>,
    },
}

/// The first `cols` columns of `I_k` propagated from shape 0 along a breadth-first spanning tree
/// of the undirected graph: `Y_j = C_ji Y_i`, or `C_ijᵀ Y_i` where only `i → j` exists (for an
/// exactly consistent orthogonal collection, `Y_i = R_i R_0ᵀ` on `C_ij = R_i R_jᵀ`).
pub fn tree_frames(
    graph: &ShapeGraph,
    maps: &[MatRef<'_, f64>],
    k: usize,
    cols: usize,
) -> Vec<Mat<f64>> {
    let n = graph.n();
    let mut y: Vec<Option<Mat<f64>>> = vec![None; n];
    y[0] = Some(Mat::from_fn(k, cols, |r, c| if r == c { 1.0 } else { 0.0 }));
    let mut queue = std::collections::VecDeque::from([0usize]);
    while let Some(i) = queue.pop_front() {
        for &j in graph.neighbours(i) {
            if y[j].is_some() {
                continue;
            }
            let yi = y[i].as_ref().expect("visited");
            let mut yj = Mat::zeros(k, cols);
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
    y.into_iter()
        .map(|f| f.expect("the graph is connected"))
        .collect()
}

/// `f (fᵀf)^{-1/2}`: the orthogonal polar factor of a square `f` (directions with a singular
/// value below `1e-8` of the largest are dropped, so a singular frame still gives a bounded one).
fn polar(f: &Mat<f64>) -> Result<Mat<f64>, CyclesError> {
    let k = f.ncols();
    let mut g = Mat::zeros(k, k);
    matmul(&mut g, Accum::Replace, f.transpose(), f, 1.0, Par::Seq);
    let (vals, vecs) = eigh_seq(g.as_ref())?;
    let top = vals.last().copied().unwrap_or(0.0).max(0.0);
    let scaled = Mat::from_fn(k, k, |a, c| {
        if vals[c] > 1e-16 * top {
            vecs[(a, c)] / vals[c].sqrt()
        } else {
            0.0
        }
    });
    let mut inv_sqrt = Mat::zeros(k, k);
    matmul(
        &mut inv_sqrt,
        Accum::Replace,
        &scaled,
        vecs.transpose(),
        1.0,
        Par::Seq,
    );
    let mut q = Mat::zeros(k, k);
    matmul(&mut q, Accum::Replace, f, &inv_sqrt, 1.0, Par::Seq);
    Ok(q)
}

/// `V diag(1 / (θ + shift)) Vᵀ` of a symmetric PSD `a`.
fn shifted_inverse(a: MatRef<'_, f64>, shift: f64) -> Result<Mat<f64>, CyclesError> {
    let k = a.nrows();
    let (vals, vecs) = eigh_seq(a)?;
    let scaled = Mat::from_fn(k, k, |r, c| vecs[(r, c)] / (vals[c].max(0.0) + shift));
    let mut inv = Mat::zeros(k, k);
    matmul(
        &mut inv,
        Accum::Replace,
        &scaled,
        vecs.transpose(),
        1.0,
        Par::Seq,
    );
    Ok(inv)
}

impl Preconditioner {
    /// Build the preconditioner of `kind` for `op` (the operator of `maps` on `graph`).
    pub fn new(
        kind: PreconditionerKind,
        op: &LatentOperator<'_>,
        graph: &ShapeGraph,
        maps: &[MatRef<'_, f64>],
        weights: Option<&[f64]>,
    ) -> Result<Self, CyclesError> {
        let (n, k) = (op.shapes(), op.k);
        // Block Jacobi: a shift of 1e-6 of the mean diagonal only keeps T bounded.
        let mean_diag = op
            .diag
            .iter()
            .map(|d| (0..k).map(|a| d[(a, a)]).sum::<f64>())
            .sum::<f64>()
            / (n * k) as f64;
        match kind {
            PreconditionerKind::BlockJacobi => Ok(Preconditioner::BlockJacobi(
                op.diag
                    .par_iter()
                    .map(|d| shifted_inverse(d.as_ref(), 1e-6 * mean_diag))
                    .collect::<Result<_, _>>()?,
            )),
            PreconditionerKind::Connection => {
                let frames = tree_frames(graph, maps, k, k)
                    .par_iter()
                    .map(polar)
                    .collect::<Result<Vec<_>, _>>()?;
                let mut lap = Mat::<f64>::zeros(n, n);
                for (e, &(i, j)) in graph.edges().iter().enumerate() {
                    let w = weights.map_or(1.0, |w| w[e]);
                    lap[(i, i)] += w;
                    lap[(j, j)] += w;
                    lap[(i, j)] -= w;
                    lap[(j, i)] -= w;
                }
                let mean_degree = (0..n).map(|i| lap[(i, i)]).sum::<f64>() / n as f64;
                let shift = CONNECTION_SHIFT * mean_degree.max(mean_diag);
                let mix = shifted_inverse(lap.as_ref(), shift)?;
                Ok(Preconditioner::Connection { frames, mix })
            }
        }
    }

    /// `T r` for a block vector `r`, one shape per task (deterministic).
    pub fn apply(&self, r: &[Mat<f64>]) -> Vec<Mat<f64>> {
        match self {
            Preconditioner::BlockJacobi(t) => r
                .par_iter()
                .zip(t.par_iter())
                .map(|(rb, ti)| {
                    let mut o = Mat::zeros(rb.nrows(), rb.ncols());
                    matmul(&mut o, Accum::Replace, ti, rb, 1.0, Par::Seq);
                    o
                })
                .collect(),
            Preconditioner::Connection { frames, mix } => {
                let g: Vec<Mat<f64>> = r
                    .par_iter()
                    .zip(frames.par_iter())
                    .map(|(rb, f)| {
                        let mut o = Mat::zeros(f.ncols(), rb.ncols());
                        matmul(&mut o, Accum::Replace, f.transpose(), rb, 1.0, Par::Seq);
                        o
                    })
                    .collect();
                (0..r.len())
                    .into_par_iter()
                    .map(|i| {
                        let mut z = Mat::<f64>::zeros(g[i].nrows(), g[i].ncols());
                        for (j, gj) in g.iter().enumerate() {
                            let c = mix[(i, j)];
                            if c != 0.0 {
                                z += gj * faer::Scale(c);
                            }
                        }
                        let mut o = Mat::zeros(frames[i].nrows(), z.ncols());
                        matmul(&mut o, Accum::Replace, &frames[i], &z, 1.0, Par::Seq);
                        o
                    })
                    .collect()
            }
        }
    }
}
