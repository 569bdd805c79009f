//! The Laplace–Beltrami eigenbasis (docs/algorithm.md §1): the k smallest pairs of W φ = λ A φ.
//!
//! Route: cotangent stiffness W and Meyer mass A (`laplacian`), restricted to vertices with
//! positive mass (`problem`); the spectrum is cut into slices of ≈ 100 pairs (`slices`); the
//! first is found by shift-invert around σ < 0 with a sparse Cholesky of W − σA (`factor`),
//! the others around shifts s inside the spectrum with an LDLᵀ of W − sA; each by block
//! Lanczos on S = A^{1/2}(W − sA)^{-1}A^{1/2} (`lanczos`), λ = s + 1/μ, φ = A^{-1/2}ψ; final
//! eigenvalues are the Rayleigh quotients φᵀWφ. Small problems use a dense decomposition
//! (`dense`).
//!
//! Completeness is proved, not assumed: every slice ends at a cut τ placed in a spectral gap,
//! and the number of eigenvalues below τ is counted from the inertia of an LDLᵀ of W − τA. If
//! the count exceeds what was found, a second Lanczos run, deflated against the slice's pairs,
//! looks for the rest.
//!
//! **Shift.** Eigenvalues scale like 1/area, so the shift parameter is unit-free:
//! σ = `shift` · 4π / area, i.e. `shift` is the shift the same surface would use if it were
//! scaled to the area of the unit sphere (whose spectrum is l(l+1)).
//!
//! **Sign convention** (vertex-order invariant): each eigenvector is signed so that
//! Σ_i A_i φ_i³ > 0; when that sum vanishes (|Σ A φ³| ≤ 1e-8 Σ A |φ|³, e.g. an odd function on
//! a symmetric surface) so that Σ A φ > 0; when that vanishes too, so that the entry of largest
//! magnitude is positive. Within a repeated eigenvalue the basis of the eigenspace is whatever
//! the solver returns (deterministic, but not vertex-order invariant).
//!
//! **Determinism**: fixed pseudo-random start blocks, no data-dependent thread scheduling in
//! the reductions; the same mesh and parameters give bit-identical output.

mod dense;
mod factor;
mod lanczos;
mod problem;
mod slices;

use crate::laplacian::cotangent_laplacian;
use crate::mesh::Mesh;
use crate::stage::Stage;
use faer::prelude::*;
use faer::sparse::linalg::matmul::sparse_dense_matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};
use problem::ActiveProblem;
use serde::{Deserialize, Serialize};
use thiserror::Error;

pub use factor::negative_inertia;

/// Parameters of the eigenbasis stage (defaults: docs/algorithm.md §1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EigenParams {
    /// Number of eigenpairs (the reference uses 500).
    pub k: usize,
    /// Unit-free shift: σ = shift · 4π / area (see the module doc). Must be negative.
    pub shift: f64,
    /// Largest accepted relative residual ‖Wφ − λAφ‖ / ‖λAφ‖ of any returned pair.
    pub tolerance: f64,
    /// Lanczos block size: eigenvalues of multiplicity up to this are found directly (higher
    /// multiplicities by the inertia check's deflated reruns). 8 needs a ≈ 25 % smaller basis
    /// than 16 on the benchmark shapes (BENCHMARKS.md, Eigenbasis).
    pub block_size: usize,
}

impl Default for EigenParams {
    fn default() -> Self {
        Self {
            k: 500,
            shift: -0.01,
            tolerance: 1e-8,
            block_size: 8,
        }
    }
}

/// The k smallest Laplace–Beltrami eigenpairs of a mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct Eigenbasis {
    /// Eigenvalues, ascending (the first ≈ 0, one per connected component).
    pub values: Vec<f64>,
    /// Eigenvectors as columns (n × k), A-orthonormal: ΦᵀAΦ = I. Zero on zero-mass vertices.
    pub vectors: Mat<f64>,
    /// Lumped Meyer mass of every vertex (the diagonal of A; 0 for unreferenced vertices).
    pub mass: Vec<f64>,
}

/// How the solve went (for benchmarks and diagnostics; not part of the stage's output).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SolveStats {
    /// "dense" or "lanczos".
    pub method: &'static str,
    /// Number of active (positive-mass) vertices.
    pub n_active: usize,
    /// The shift σ actually used.
    pub sigma: f64,
    /// Krylov dimension of each Lanczos run: one per spectrum slice, plus one per deflated
    /// rerun where the inertia check found a missed pair.
    pub krylov_dims: Vec<usize>,
    /// Largest relative residual over the returned pairs.
    pub max_residual: f64,
    /// Eigenvalue count below the inertia cut, and the cut.
    pub inertia_count: usize,
    pub inertia_cut: f64,
    /// Slices whose plain shift-invert solves stalled above the tolerance and were run again
    /// with iterative refinement (`slices::ShiftInvert`).
    pub refined_slices: usize,
}

#[derive(Debug, Error, Clone, PartialEq)]
pub enum EigenError {
    #[error("k = {k} is invalid: it must be between 1 and the number of vertices with positive area ({n_active})")]
    InvalidK { k: usize, n_active: usize },
    #[error("shift = {0} is invalid: it must be a finite negative number (default -0.01)")]
    InvalidShift(f64),
    #[error("tolerance = {0} is invalid: it must be in (0, 1) (default 1e-8)")]
    InvalidTolerance(f64),
    #[error("block_size = {0} is invalid: it must be between 1 and 256 (default 8)")]
    InvalidBlockSize(usize),
    #[error("the factorisation failed: {0}")]
    Factorisation(String),
    #[error("the eigensolver did not converge: {0}; try a larger tolerance or a smaller k")]
    NotConverged(String),
}

/// Marker type: the eigenbasis stage.
pub struct EigenbasisStage;

impl Stage for EigenbasisStage {
    const NAME: &'static str = "eigenbasis";
    const VERSION: u32 = 2;
    type Params = EigenParams;
}

/// The k smallest generalised eigenpairs of the cotangent Laplacian of `mesh`.
pub fn eigenbasis(mesh: &Mesh, params: &EigenParams) -> Result<Eigenbasis, EigenError> {
    eigenbasis_with_stats(mesh, params).map(|(basis, _)| basis)
}

/// [`eigenbasis`], also returning how the solve went.
pub fn eigenbasis_with_stats(
    mesh: &Mesh,
    params: &EigenParams,
) -> Result<(Eigenbasis, SolveStats), EigenError> {
    if !(params.shift < 0.0 && params.shift.is_finite()) {
        return Err(EigenError::InvalidShift(params.shift));
    }
    if !(params.tolerance > 0.0 && params.tolerance < 1.0) {
        return Err(EigenError::InvalidTolerance(params.tolerance));
    }
    if params.block_size == 0 || params.block_size > 256 {
        return Err(EigenError::InvalidBlockSize(params.block_size));
    }
    let (w, mass) = cotangent_laplacian(mesh);
    let problem = ActiveProblem::new(&w, &mass);
    let n_active = problem.n();
    if params.k == 0 || params.k > n_active {
        return Err(EigenError::InvalidK {
            k: params.k,
            n_active,
        });
    }
    let sigma = params.shift * 4.0 * std::f64::consts::PI / problem.total_mass();
    let mut stats = SolveStats {
        n_active,
        sigma,
        ..Default::default()
    };
    let b = params.block_size;
    let wanted = params.k + (params.k / 10).max(b);
    let (values, vectors) = if n_active <= dense_limit(wanted, b) {
        stats.method = "dense";
        dense::smallest(&problem, params.k).map_err(EigenError::NotConverged)?
    } else {
        stats.method = "lanczos";
        slices::solve(&problem, params, sigma, &mut stats)?
    };
    let (values, mut vectors, residuals) = polish(&problem, vectors, values, params.k, sigma);
    stats.max_residual = residuals.iter().copied().fold(0.0, f64::max);
    fix_signs(&problem.mass, vectors.as_mut());
    let mut full = Mat::<f64>::zeros(mesh.n_vertices(), params.k);
    for (ia, &i) in problem.to_mesh.iter().enumerate() {
        for j in 0..params.k {
            full[(i, j)] = vectors[(ia, j)];
        }
    }
    Ok((
        Eigenbasis {
            values,
            vectors: full,
            mass,
        },
        stats,
    ))
}

/// Up to this many active vertices the dense decomposition is used.
fn dense_limit(wanted: usize, b: usize) -> usize {
    (3 * wanted + 4 * b).max(1200)
}

/// Relative residuals ‖Wφ − λAφ‖/‖λAφ‖. For a zero mode (|λ| ≤ 1e-6 |σ|, i.e. a constant
/// per component) the denominator is ‖W‖_∞ ‖φ‖ instead: Wφ is then pure rounding.
fn residuals(
    problem: &ActiveProblem,
    phi: MatRef<'_, f64>,
    lambda: &[f64],
    sigma: f64,
) -> Vec<f64> {
    let mut wphi = Mat::<f64>::zeros(phi.nrows(), phi.ncols());
    sparse_dense_matmul(
        wphi.as_mut(),
        Accum::Replace,
        problem.w.as_ref(),
        phi,
        1.0,
        Par::rayon(0),
    );
    residuals_given(problem, phi, wphi.as_ref(), lambda, sigma)
}

/// [`residuals`] with W φ already computed (`wphi`).
fn residuals_given(
    problem: &ActiveProblem,
    phi: MatRef<'_, f64>,
    wphi: MatRef<'_, f64>,
    lambda: &[f64],
    sigma: f64,
) -> Vec<f64> {
    let w = problem.w.as_ref();
    let w_norm = (0..w.ncols())
        .map(|j| {
            w.val()[w.col_ptr()[j]..w.col_ptr()[j + 1]]
                .iter()
                .map(|v| v.abs())
                .sum::<f64>()
        })
        .fold(0.0, f64::max);
    (0..phi.ncols())
        .map(|j| {
            let (mut num, mut den, mut norm2) = (0.0, 0.0, 0.0);
            for i in 0..phi.nrows() {
                let aphi = problem.mass[i] * phi[(i, j)];
                num += (wphi[(i, j)] - lambda[j] * aphi).powi(2);
                den += (lambda[j] * aphi).powi(2);
                norm2 += phi[(i, j)].powi(2);
            }
            if lambda[j].abs() <= 1e-6 * sigma.abs() {
                den = w_norm * w_norm * norm2;
            }
            (num / den).sqrt()
        })
        .collect()
}

/// Rayleigh quotients as the final eigenvalues (second-order accurate in the vector error),
/// re-sorted with their vectors, and the true residuals.
fn polish(
    problem: &ActiveProblem,
    vectors: Mat<f64>,
    _values: Vec<f64>,
    k: usize,
    sigma: f64,
) -> (Vec<f64>, Mat<f64>, Vec<f64>) {
    let n = problem.n();
    let mut wphi = Mat::<f64>::zeros(n, k);
    sparse_dense_matmul(
        wphi.as_mut(),
        Accum::Replace,
        problem.w.as_ref(),
        vectors.as_ref(),
        1.0,
        Par::rayon(0),
    );
    let rq: Vec<f64> = (0..k)
        .map(|j| {
            let (mut num, mut den) = (0.0, 0.0);
            for i in 0..n {
                num += vectors[(i, j)] * wphi[(i, j)];
                den += problem.mass[i] * vectors[(i, j)] * vectors[(i, j)];
            }
            num / den
        })
        .collect();
    let mut order: Vec<usize> = (0..k).collect();
    order.sort_by(|&a, &b| rq[a].total_cmp(&rq[b]));
    let values: Vec<f64> = order.iter().map(|&j| rq[j]).collect();
    let vectors = Mat::from_fn(n, k, |i, j| vectors[(i, order[j])]);
    let wphi = Mat::from_fn(n, k, |i, j| wphi[(i, order[j])]);
    let res = residuals_given(problem, vectors.as_ref(), wphi.as_ref(), &values, sigma);
    (values, vectors, res)
}

/// The vertex-order-invariant sign convention of the module doc.
fn fix_signs(mass: &[f64], mut vectors: MatMut<'_, f64>) {
    let active: Vec<f64> = mass.iter().copied().filter(|&m| m > 0.0).collect();
    for j in 0..vectors.ncols() {
        let col = vectors.rb().col(j);
        let (mut s3, mut r3, mut s1, mut r1) = (0.0, 0.0, 0.0, 0.0);
        let (mut big, mut big_abs) = (0.0f64, 0.0f64);
        for (i, &m) in active.iter().enumerate() {
            let v = col[i];
            s3 += m * v * v * v;
            r3 += m * (v * v * v).abs();
            s1 += m * v;
            r1 += m * v.abs();
            if v.abs() > big_abs {
                big_abs = v.abs();
                big = v;
            }
        }
        let flip = if s3.abs() > 1e-8 * r3 {
            s3 < 0.0
        } else if s1.abs() > 1e-8 * r1 {
            s1 < 0.0
        } else {
            big < 0.0
        };
        if flip {
            vectors
                .rb_mut()
                .col_mut(j)
                .iter_mut()
                .for_each(|v| *v = -*v);
        }
    }
}

#[cfg(test)]
mod tests;
