//! Dense factorisations with a fixed schedule: their bits do not depend on the number of
//! threads.
//!
//! faer's blocked SVD and QR split their work by the global thread count, and the split
//! changes the rounding: a 2-core and a 1-core run of Algorithm 1 gave maps differing on 29 of
//! 4999 vertices. The pipeline runs edges one per core and `cycomatch match` runs one edge on
//! every core, and both must store the same answer under the same cache key, so the
//! factorisations Algorithm 1 uses are run sequentially here (the k × k ones cost no more that
//! way: a 500 × 500 SVD took 0.16 s sequential and 0.17 s on two threads). Matrix products
//! stay parallel: faer's GEMM splits only the output, never a sum, so its bits are the same on
//! any thread count (checked by the test below).

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::svd::ComputeSvdVectors;
use faer::{Mat, MatRef, Par};

/// A thin SVD `A = U diag(s) Vᵀ` of a square matrix, singular values descending.
pub struct Svd {
    pub u: Mat<f64>,
    pub s: Vec<f64>,
    pub v: Mat<f64>,
}

/// The SVD of the square `a`, computed on one thread; `None` if it does not converge.
pub fn svd_sequential(a: MatRef<'_, f64>) -> Option<Svd> {
    let n = a.nrows();
    assert_eq!(n, a.ncols(), "svd_sequential takes a square matrix");
    let mut u = Mat::zeros(n, n);
    let mut v = Mat::zeros(n, n);
    let mut s = faer::diag::Diag::<f64>::zeros(n);
    let par = Par::Seq;
    let mut mem = MemBuffer::new(faer::linalg::svd::svd_scratch::<f64>(
        n,
        n,
        ComputeSvdVectors::Full,
        ComputeSvdVectors::Full,
        par,
        Default::default(),
    ));
    faer::linalg::svd::svd(
        a,
        s.as_mut(),
        Some(u.as_mut()),
        Some(v.as_mut()),
        par,
        MemStack::new(&mut mem),
        Default::default(),
    )
    .ok()?;
    Some(Svd {
        u,
        s: s.column_vector().iter().copied().collect(),
        v,
    })
}

/// The lower Cholesky factor `L` of the symmetric positive definite `a` (`a = L Lᵀ`), on one
/// thread; `None` if `a` is not numerically positive definite.
pub fn cholesky_sequential(a: MatRef<'_, f64>) -> Option<Mat<f64>> {
    let n = a.nrows();
    assert_eq!(n, a.ncols(), "cholesky_sequential takes a square matrix");
    let mut l = Mat::zeros(n, n);
    l.copy_from_triangular_lower(a);
    let par = Par::Seq;
    let mut mem = MemBuffer::new(
        faer::linalg::cholesky::llt::factor::cholesky_in_place_scratch::<f64>(
            n,
            par,
            Default::default(),
        ),
    );
    faer::linalg::cholesky::llt::factor::cholesky_in_place(
        l.as_mut(),
        Default::default(),
        par,
        MemStack::new(&mut mem),
        Default::default(),
    )
    .ok()?;
    // Only the lower triangle is the factor (the routine may use the rest as workspace).
    for j in 0..n {
        for i in 0..j {
            l[(i, j)] = 0.0;
        }
    }
    Some(l)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::SplitMix64;
    use faer::Accum;

    fn random(rng: &mut SplitMix64, rows: usize, cols: usize) -> Mat<f64> {
        Mat::from_fn(rows, cols, |_, _| rng.uniform() - 0.5)
    }

    fn bits(m: &Mat<f64>) -> Vec<u64> {
        (0..m.ncols())
            .flat_map(|j| (0..m.nrows()).map(move |i| (i, j)))
            .map(|(i, j)| m[(i, j)].to_bits())
            .collect()
    }

    #[test]
    fn svd_reconstructs_and_is_orthogonal() {
        let mut rng = SplitMix64::new(1);
        let a = random(&mut rng, 60, 60);
        let svd = svd_sequential(a.as_ref()).unwrap();
        assert!(svd.s.windows(2).all(|w| w[0] >= w[1]), "descending");
        let us = Mat::from_fn(60, 60, |i, j| svd.u[(i, j)] * svd.s[j]);
        let back = &us * svd.v.transpose();
        assert!((&back - &a).norm_max() < 1e-12);
        let utu = svd.u.transpose() * &svd.u;
        assert!((&utu - Mat::<f64>::identity(60, 60)).norm_max() < 1e-12);
    }

    #[test]
    fn cholesky_reconstructs_and_rejects_indefinite() {
        let mut rng = SplitMix64::new(2);
        let b = random(&mut rng, 80, 40);
        let g = b.transpose() * &b;
        let l = cholesky_sequential(g.as_ref()).unwrap();
        assert!((0..40).all(|j| (0..j).all(|i| l[(i, j)] == 0.0)), "lower");
        assert!((&l * l.transpose() - &g).norm_max() < 1e-12 * g.norm_max());
        let mut bad = g.clone();
        bad[(3, 3)] = -1.0;
        assert!(cholesky_sequential(bad.as_ref()).is_none());
    }

    /// The premise of the module: faer's matrix products give the same bits on one thread and
    /// on several, for the shapes Algorithm 1 uses (a tall product and a long reduction).
    #[test]
    fn matrix_products_do_not_depend_on_the_thread_count() {
        let mut rng = SplitMix64::new(3);
        let phi = random(&mut rng, 3000, 300);
        let c = random(&mut rng, 300, 300);
        for (a, b) in [
            (phi.as_ref(), c.transpose()),
            (phi.transpose(), phi.as_ref()),
        ] {
            let product = |par| {
                let mut out = Mat::zeros(a.nrows(), b.ncols());
                faer::linalg::matmul::matmul(&mut out, Accum::Replace, a, b, 1.0, par);
                out
            };
            assert_eq!(bits(&product(Par::Seq)), bits(&product(Par::rayon(4))));
        }
    }
}
