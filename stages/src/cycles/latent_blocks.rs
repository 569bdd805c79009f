//! Block vectors for the iterative latent solver (`latent_lobpcg.rs`): `n` blocks of `k × c`, one
//! per shape, so that products and inner products run one shape per task and every reduction
//! runs over fixed chunks of shapes in index order (bit-identical for any rayon thread count).

use super::CyclesError;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;

/// Shapes per partial sum of an inner product: fixed, so the reduction order is fixed.
const CHUNK: usize = 4;

/// Symmetric eigendecomposition, ascending, sequential (bit-identical for any thread count).
pub(super) fn eigh_seq(a: MatRef<'_, f64>) -> Result<(Vec<f64>, Mat<f64>), CyclesError> {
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

/// `Σ_i a_iᵀ b_i` (`ca × cb`), reduced over fixed chunks in index order.
pub(super) fn gram(a: &[Mat<f64>], b: &[Mat<f64>]) -> Mat<f64> {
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
pub(super) fn col_norms(a: &[Mat<f64>]) -> Vec<f64> {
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
pub(super) fn times(a: &[Mat<f64>], q: MatRef<'_, f64>) -> Vec<Mat<f64>> {
    a.par_iter()
        .map(|b| {
            let mut o = Mat::zeros(b.nrows(), q.ncols());
            matmul(&mut o, Accum::Replace, b, q, 1.0, Par::Seq);
            o
        })
        .collect()
}

/// `a_i −= x_i q` per shape.
pub(super) fn sub_times(a: &mut [Mat<f64>], x: &[Mat<f64>], q: MatRef<'_, f64>) {
    a.par_iter_mut().zip(x).for_each(|(b, xb)| {
        matmul(b, Accum::Add, xb, q, -1.0, Par::Seq);
    });
}

/// The listed columns of each block.
pub(super) fn columns(a: &[Mat<f64>], cols: &[usize]) -> Vec<Mat<f64>> {
    a.iter()
        .map(|b| Mat::from_fn(b.nrows(), cols.len(), |r, c| b[(r, cols[c])]))
        .collect()
}

/// Blocks side by side.
pub(super) fn hcat(parts: &[&[Mat<f64>]]) -> Vec<Mat<f64>> {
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

/// The squared condition number below which one SVQB pass is enough. A pass leaves `Zᵀ Z` within
/// about `ε κ²` of the identity (Stathopoulos & Wu 2002), so `κ² ≤ 1e3` leaves it within ~1e-13,
/// far below the solver's tolerances; a worse-conditioned block gets a second pass.
const ONE_PASS_CONDITION: f64 = 1e3;

/// SVQB: the `c × c'` matrix `Q` with `Zᵀ Z = I` for `Z ← Z Q`, dropping directions whose
/// relative squared singular value is below `1e-12` (numerically dependent columns); and whether
/// `Z` was conditioned well enough ([`ONE_PASS_CONDITION`], nothing dropped) for one pass.
pub(super) fn svqb(z: &[Mat<f64>]) -> Result<(Mat<f64>, bool), CyclesError> {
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
    let bottom = vals.first().copied().unwrap_or(0.0);
    let one_pass = keep.len() == c && bottom * ONE_PASS_CONDITION >= top;
    let q = Mat::from_fn(c, keep.len(), |a, b| {
        d[a] * vecs[(a, keep[b])] / vals[keep[b]].sqrt()
    });
    Ok((q, one_pass))
}

/// Orthonormalise `z` (and transform `az = M z` alike) by SVQB: a second pass where the first
/// was ill-conditioned (`svqb`).
pub(super) fn orthonormalise(
    z: &mut Vec<Mat<f64>>,
    mut az: Option<&mut Vec<Mat<f64>>>,
) -> Result<(), CyclesError> {
    for _ in 0..2 {
        if z[0].ncols() == 0 {
            return Ok(());
        }
        let (q, one_pass) = svqb(z)?;
        *z = times(z, q.as_ref());
        if let Some(az) = az.as_deref_mut() {
            *az = times(az, q.as_ref());
        }
        if one_pass {
            break;
        }
    }
    Ok(())
}

/// A projection lost more than this fraction of a column's norm: rounding may have left that
/// column with components along what was projected out, so the projection is repeated ("twice
/// is enough", Kahan and Parlett: without such cancellation, once is).
const CANCELLATION: f64 = std::f64::consts::FRAC_1_SQRT_2;

/// Whether some column kept less than [`CANCELLATION`] of its norm.
pub(super) fn cancelled(before: &[f64], after: &[f64]) -> bool {
    before.iter().zip(after).any(|(b, a)| *a < CANCELLATION * b)
}

/// `Sᵀ (M S)` for `S = [S_1 … S_p]`, `M S = [A_1 … A_p]` given part by part, from its upper
/// blocks only (`S_aᵀ A_b` for `a ≤ b`; the lower ones are their transposes, the diagonal
/// ones symmetrised): `M` is symmetric, and this is two thirds of the work of the whole product
/// for three parts.
pub(super) fn symmetric_gram(s: &[&[Mat<f64>]], as_: &[&[Mat<f64>]]) -> Mat<f64> {
    let widths: Vec<usize> = s.iter().map(|p| p[0].ncols()).collect();
    let offsets: Vec<usize> = widths
        .iter()
        .scan(0, |at, w| {
            let o = *at;
            *at += w;
            Some(o)
        })
        .collect();
    let total: usize = widths.iter().sum();
    let mut h = Mat::zeros(total, total);
    for a in 0..s.len() {
        for b in a..s.len() {
            let g = gram(s[a], as_[b]);
            let (oa, ob) = (offsets[a], offsets[b]);
            for j in 0..widths[b] {
                for i in 0..widths[a] {
                    if a == b {
                        let v = 0.5 * (g[(i, j)] + g[(j, i)]);
                        h[(oa + i, ob + j)] = v;
                    } else {
                        h[(oa + i, ob + j)] = g[(i, j)];
                        h[(ob + j, oa + i)] = g[(i, j)];
                    }
                }
            }
        }
    }
    h
}

/// Remove from `z` (and `az`) its components along the orthonormal `x` (with `ax = M x`).
pub(super) fn project_out(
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
