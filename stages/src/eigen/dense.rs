//! Small meshes: a dense eigendecomposition of A^{-1/2} W A^{-1/2}.
//!
//! The Krylov solver needs a basis several times larger than k, so for small problems (and
//! whenever k is close to n) the dense route is both faster and exact.

use super::problem::ActiveProblem;
use faer::{Mat, Side};

/// The `k` smallest eigenpairs (values ascending, vectors A-orthonormal on the active vertices).
pub fn smallest(problem: &ActiveProblem, k: usize) -> Result<(Vec<f64>, Mat<f64>), String> {
    let n = problem.n();
    let d = &problem.inv_sqrt_mass;
    let w = problem.w.as_ref();
    let mut m = Mat::<f64>::zeros(n, n);
    for j in 0..n {
        for p in w.col_ptr()[j]..w.col_ptr()[j + 1] {
            let i = w.row_idx()[p];
            m[(i, j)] += d[i] * w.val()[p] * d[j];
        }
    }
    let evd = m
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| format!("dense eigen: {e:?}"))?;
    let values = (0..k).map(|i| evd.S()[i]).collect();
    let vectors = Mat::from_fn(n, k, |i, j| evd.U()[(i, j)] * d[i]);
    Ok((values, vectors))
}
