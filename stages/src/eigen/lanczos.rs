//! Block Lanczos with full reorthogonalisation, for the largest eigenvalues of a symmetric
//! positive operator S (here the shift-inverted, mass-symmetrised Laplacian).
//!
//! Why not faer's `partial_self_adjoint_eigen`: it reorthogonalises vector by vector (over
//! 80 % of its time, NUMERICS.md) and, being a single-vector method, can miss copies of a
//! repeated eigenvalue. Here every block of `b` new vectors is orthogonalised against the whole
//! basis by two passes of classical Gram–Schmidt written as matrix products (CGS2), which run at
//! GEMM speed, and blocks find eigenvalues of multiplicity up to `b` directly. The basis is not
//! restarted: the driver grows it until the wanted Ritz pairs converge (shift-invert makes that
//! quick: the wanted part of the spectrum is the well-separated top of S).
//!
//! Deflation: the first `n_locked` basis columns are given, already converged eigenvectors.
//! New blocks are orthogonalised against them too, so a second run finds what the first missed.

use faer::linalg::matmul::matmul;
use faer::prelude::*;
use faer::{Accum, Mat, MatMut, MatRef, Par, Side};

/// Deterministic pseudo-random numbers in [−1, 1) (splitmix64), for start and replacement blocks.
pub struct SplitMix(pub u64);

impl SplitMix {
    pub fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// Ritz approximations from the current basis, largest first.
pub struct Ritz {
    pub values: Vec<f64>,
    /// Estimated ‖S y − θ y‖ for each Ritz pair (y of unit norm).
    pub residuals: Vec<f64>,
    /// Coordinates of the Ritz vectors in the Krylov part of the basis (m × p).
    pub coords: Mat<f64>,
}

pub struct BlockLanczos<F> {
    op: F,
    b: usize,
    /// [locked | finished Krylov blocks | current block], orthonormal columns.
    basis: Mat<f64>,
    n_locked: usize,
    /// Krylov columns whose image under S has been orthogonalised into `t`.
    m: usize,
    /// Projected matrix: t[.., block j] = coefficients of S·(block j); (m + b) × (m + b) used.
    t: Mat<f64>,
    rng: SplitMix,
}

/// Dense products use every rayon thread: they are large (n × m by n × b).
fn par() -> Par {
    Par::rayon(0)
}

impl<F: Fn(MatRef<'_, f64>, MatMut<'_, f64>)> BlockLanczos<F> {
    /// `op(x, y)` writes y = S x. `locked` (n × p) must have orthonormal columns.
    pub fn new(op: F, locked: MatRef<'_, f64>, b: usize, seed: u64) -> Self {
        let n = locked.nrows();
        let n_locked = locked.ncols();
        let mut basis = Mat::zeros(n, n_locked + b);
        basis.as_mut().get_mut(.., 0..n_locked).copy_from(locked);
        let mut this = Self { op, b, basis, n_locked, m: 0, t: Mat::zeros(b, b), rng: SplitMix(seed) };
        let mut start = Mat::zeros(n, b);
        for j in 0..b {
            for i in 0..n {
                start[(i, j)] = this.rng.next_f64();
            }
        }
        let _ = this.orthogonalise_against(start.as_mut(), n_locked);
        let _ = this.orthonormalise_block(start.as_mut(), n_locked);
        this.basis.as_mut().get_mut(.., n_locked..n_locked + b).copy_from(&start);
        this
    }

    pub fn krylov_dim(&self) -> usize {
        self.m
    }

    /// The Krylov columns of the basis (n × m).
    pub fn krylov_basis(&self) -> MatRef<'_, f64> {
        self.basis.as_ref().get(.., self.n_locked..self.n_locked + self.m)
    }

    /// Two passes of block classical Gram–Schmidt of `x` against the first `c` basis columns.
    /// Returns the summed coefficients (c × ncols).
    fn orthogonalise_against(&self, mut x: MatMut<'_, f64>, c: usize) -> Mat<f64> {
        let q = self.basis.as_ref().get(.., 0..c);
        let mut h_total = Mat::<f64>::zeros(c, x.ncols());
        if c == 0 {
            return h_total;
        }
        let mut h = Mat::<f64>::zeros(c, x.ncols());
        for _ in 0..2 {
            matmul(h.as_mut(), Accum::Replace, q.transpose(), x.rb(), 1.0, par());
            matmul(x.rb_mut(), Accum::Add, q, h.as_ref(), -1.0, par());
            h_total += &h;
        }
        h_total
    }

    /// Orthogonalises the image `x = S·(current block)` against the basis (first `c` columns,
    /// the current block last). The three-term part (current and previous block) is removed
    /// first; what remains along older vectors is only rounding drift, so one full pass of
    /// CGS usually suffices ("twice is enough": a second full pass runs only when the full pass
    /// shrank some column below 1/√2 of its norm). Returns the summed coefficients (c × b).
    fn orthogonalise_image(&self, mut x: MatMut<'_, f64>, c: usize) -> Mat<f64> {
        let b = x.ncols();
        let lo = c.saturating_sub(2 * self.b).max(self.n_locked);
        let mut h_total = Mat::<f64>::zeros(c, b);
        let local = self.basis.as_ref().get(.., lo..c);
        let mut h = Mat::<f64>::zeros(c - lo, b);
        matmul(h.as_mut(), Accum::Replace, local.transpose(), x.rb(), 1.0, par());
        matmul(x.rb_mut(), Accum::Add, local, h.as_ref(), -1.0, par());
        h_total.as_mut().get_mut(lo..c, ..).copy_from(&h);
        let q = self.basis.as_ref().get(.., 0..c);
        let mut h = Mat::<f64>::zeros(c, b);
        for pass in 0..2 {
            let before: Vec<f64> = (0..b).map(|j| x.rb().col(j).norm_l2()).collect();
            matmul(h.as_mut(), Accum::Replace, q.transpose(), x.rb(), 1.0, par());
            matmul(x.rb_mut(), Accum::Add, q, h.as_ref(), -1.0, par());
            h_total += &h;
            let enough = (0..b).all(|j| x.rb().col(j).norm_l2() >= std::f64::consts::FRAC_1_SQRT_2 * before[j]);
            if enough || pass == 1 {
                break;
            }
        }
        h_total
    }

    /// Orthonormalises the columns of `x` among themselves (modified Gram–Schmidt, twice),
    /// where `x` is already orthogonal to the first `c` basis columns. Returns R (b × b) with
    /// x_in = Q R. A column that is (numerically) in the span of the others is replaced by a
    /// fresh random direction orthogonal to everything, with a zero diagonal in R: the Krylov
    /// space was invariant there, and the fresh direction lets the search continue.
    fn orthonormalise_block(&mut self, mut x: MatMut<'_, f64>, c: usize) -> Mat<f64> {
        let (n, b) = (x.nrows(), x.ncols());
        let mut r = Mat::<f64>::zeros(b, b);
        for j in 0..b {
            let before = x.rb().col(j).norm_l2();
            for _ in 0..2 {
                for i in 0..j {
                    let d = x.rb().col(i).transpose() * x.rb().col(j);
                    let (xi, mut xj) = {
                        let (left, right) = x.rb_mut().split_at_col_mut(j);
                        (left.col(i).to_owned(), right.col_mut(0).to_owned())
                    };
                    xj -= d * &xi;
                    x.rb_mut().col_mut(j).copy_from(&xj);
                    r[(i, j)] += d;
                }
            }
            let after = x.rb().col(j).norm_l2();
            if after > 1e-10 * before && after > 0.0 {
                r[(j, j)] = after;
                let s = 1.0 / after;
                x.rb_mut().col_mut(j).iter_mut().for_each(|v| *v *= s);
            } else {
                // Fresh direction orthogonal to the basis and to the block's earlier columns.
                let mut fresh = Mat::<f64>::zeros(n, 1);
                for i in 0..n {
                    fresh[(i, 0)] = self.rng.next_f64();
                }
                let _ = self.orthogonalise_against(fresh.as_mut(), c);
                for _ in 0..2 {
                    for i in 0..j {
                        let d = x.rb().col(i).transpose() * fresh.col(0);
                        let xi = x.rb().col(i).to_owned();
                        fresh.col_mut(0).iter_mut().zip(xi.iter()).for_each(|(f, v)| *f -= d * v);
                    }
                }
                let norm = fresh.col(0).norm_l2();
                let s = if norm > 0.0 { 1.0 / norm } else { 0.0 };
                x.rb_mut().col_mut(j).copy_from(fresh.col(0));
                x.rb_mut().col_mut(j).iter_mut().for_each(|v| *v *= s);
                for i in 0..b {
                    r[(i, j)] = if i < j { r[(i, j)] } else { 0.0 };
                }
            }
        }
        r
    }

    /// Adds blocks until the Krylov dimension is at least `target` (one block at a time).
    pub fn extend_to(&mut self, target: usize) {
        let n = self.basis.nrows();
        let b = self.b;
        while self.m < target {
            let j0 = self.n_locked + self.m;
            let mut x = Mat::<f64>::zeros(n, b);
            let t0 = std::time::Instant::now();
            (self.op)(self.basis.as_ref().get(.., j0..j0 + b), x.as_mut());
            let t1 = std::time::Instant::now();
            let h = self.orthogonalise_image(x.as_mut(), j0 + b);
            let t2 = std::time::Instant::now();
            let r = self.orthonormalise_block(x.as_mut(), j0 + b);
            let t3 = std::time::Instant::now();
            TIMES.with(|t| {
                let mut t = t.borrow_mut();
                t[0] += (t1 - t0).as_secs_f64();
                t[1] += (t2 - t1).as_secs_f64();
                t[2] += (t3 - t2).as_secs_f64();
            });
            let m = self.m;
            let size = m + 2 * b;
            self.t.resize_with(size, size, |_, _| 0.0);
            self.t
                .as_mut()
                .get_mut(0..m + b, m..m + b)
                .copy_from(h.as_ref().get(self.n_locked..j0 + b, ..));
            self.t.as_mut().get_mut(m + b..m + 2 * b, m..m + b).copy_from(&r);
            let cols = self.basis.ncols();
            self.basis.resize_with(n, cols + b, |_, _| 0.0);
            self.basis.as_mut().get_mut(.., cols..cols + b).copy_from(&x);
            self.m += b;
        }
    }

    /// Rayleigh–Ritz on the current Krylov basis: the `p` largest Ritz pairs.
    pub fn ritz(&self, p: usize) -> Result<Ritz, String> {
        let t0 = std::time::Instant::now();
        let out = self.ritz_imp(p);
        TIMES.with(|t| t.borrow_mut()[3] += t0.elapsed().as_secs_f64());
        out
    }
    fn ritz_imp(&self, p: usize) -> Result<Ritz, String> {
        let (m, b) = (self.m, self.b);
        let p = p.min(m);
        let t = self.t.as_ref().get(0..m, 0..m);
        let sym = Mat::<f64>::from_fn(m, m, |i, j| 0.5 * (t[(i, j)] + t[(j, i)]));
        let evd = sym.self_adjoint_eigen(Side::Lower).map_err(|e| format!("projected eigen: {e:?}"))?;
        let s = evd.S();
        let u = evd.U();
        let r_last = self.t.as_ref().get(m..m + b, m - b..m);
        let mut values = Vec::with_capacity(p);
        let mut residuals = Vec::with_capacity(p);
        let mut coords = Mat::<f64>::zeros(m, p);
        for c in 0..p {
            let idx = m - 1 - c;
            values.push(s[idx]);
            let tail = u.get(m - b..m, idx);
            residuals.push((r_last * tail).norm_l2());
            coords.col_mut(c).copy_from(u.col(idx));
        }
        Ok(Ritz { values, residuals, coords })
    }
}

thread_local! { pub static TIMES: std::cell::RefCell<[f64; 4]> = const { std::cell::RefCell::new([0.0; 4]) }; }
