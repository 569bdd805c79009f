//! Block Lanczos with full reorthogonalisation, for the eigenvalues of largest magnitude of a
//! symmetric operator S (here the shift-inverted, mass-symmetrised Laplacian; positive definite
//! for the first spectrum slice, indefinite for the interior ones).
//!
//! Why not faer's `partial_self_adjoint_eigen`: it reorthogonalises vector by vector (over
//! 80 % of its time, docs/numerics.md §3) and, being a single-vector method, can miss copies of a
//! repeated eigenvalue. Here every block of `b` new vectors is orthogonalised against the whole
//! basis by two passes of classical Gram–Schmidt written as matrix products (CGS2), which run at
//! GEMM speed, and blocks find eigenvalues of multiplicity up to `b` directly; a new block is
//! orthonormalised within itself by Cholesky QR (twice), with column-wise Gram–Schmidt as the
//! fallback for ill-conditioned blocks. The basis is not restarted: the driver grows it until
//! the wanted Ritz pairs converge, and keeps it small by asking each run for one spectrum slice
//! of ≈ 100 pairs only (`slices`: the cost per run grows like m² and m³).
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

/// Ritz approximations from the current basis, largest |θ| first.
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
    /// Columns reserved for `basis`.
    reserved: usize,
    rng: SplitMix,
}

/// Rows per task in the tall-skinny products below. Fixed (not derived from the thread count)
/// so that the summation order, and hence every bit of the result, is the same on any machine.
const ROW_CHUNK: usize = 1024;

/// Qᵀ X for tall Q (n × c) and X (n × b). faer's parallel GEMM splits this reduction shape
/// poorly (3–5× slower than sequential here), so rows are split into fixed chunks, each chunk's
/// product is sequential, and the partial products are summed in chunk order.
pub fn gram(q: MatRef<'_, f64>, x: MatRef<'_, f64>) -> Mat<f64> {
    use rayon::prelude::*;
    let n = q.nrows();
    let chunks = n.div_ceil(ROW_CHUNK).max(1);
    let partials: Vec<Mat<f64>> = (0..chunks)
        .into_par_iter()
        .map(|c| {
            let (r0, r1) = (c * ROW_CHUNK, ((c + 1) * ROW_CHUNK).min(n));
            // Computed as (Xᵀ Q)ᵀ: with the tall Q as the right-hand side GEMM streams it in
            // place, while as a transposed left-hand side it would be packed (copied) first.
            let mut ht = Mat::<f64>::zeros(x.ncols(), q.ncols());
            matmul(
                ht.as_mut(),
                Accum::Replace,
                x.get(r0..r1, ..).transpose(),
                q.get(r0..r1, ..),
                1.0,
                Par::Seq,
            );
            ht
        })
        .collect();
    let mut out = Mat::<f64>::zeros(x.ncols(), q.ncols());
    for p in &partials {
        out += p;
    }
    out.transpose().to_owned()
}

/// X ← X − Q H, rows split into fixed chunks (each row's result does not depend on the split).
pub fn subtract_product(x: MatMut<'_, f64>, q: MatRef<'_, f64>, h: MatRef<'_, f64>) {
    use rayon::prelude::*;
    let n = x.nrows();
    let mut parts = Vec::new();
    let mut rest = x;
    let mut r0 = 0;
    while r0 < n {
        let take = ROW_CHUNK.min(n - r0);
        let (head, tail) = rest.split_at_row_mut(take);
        parts.push((r0, head));
        rest = tail;
        r0 += take;
    }
    parts.into_par_iter().for_each(|(r0, part)| {
        let rows = part.nrows();
        matmul(
            part,
            Accum::Add,
            q.get(r0..r0 + rows, ..),
            h,
            -1.0,
            Par::Seq,
        );
    });
}

impl<F: Fn(MatRef<'_, f64>, MatMut<'_, f64>)> BlockLanczos<F> {
    /// `op(x, y)` writes y = S x. `locked` (n × p) must have orthonormal columns.
    pub fn new(op: F, locked: MatRef<'_, f64>, b: usize, seed: u64) -> Self {
        let n = locked.nrows();
        let n_locked = locked.ncols();
        let mut basis = Mat::zeros(n, n_locked + b);
        basis.as_mut().get_mut(.., 0..n_locked).copy_from(locked);
        let mut this = Self {
            op,
            b,
            basis,
            n_locked,
            m: 0,
            t: Mat::zeros(b, b),
            reserved: 0,
            rng: SplitMix(seed),
        };
        let mut start = Mat::zeros(n, b);
        for j in 0..b {
            for i in 0..n {
                start[(i, j)] = this.rng.next_f64();
            }
        }
        let _ = this.orthogonalise_against(start.as_mut(), n_locked);
        let _ = this.orthonormalise_block(&mut start, n_locked);
        this.basis
            .as_mut()
            .get_mut(.., n_locked..n_locked + b)
            .copy_from(&start);
        this
    }

    pub fn krylov_dim(&self) -> usize {
        self.m
    }

    /// The Krylov columns of the basis (n × m).
    pub fn krylov_basis(&self) -> MatRef<'_, f64> {
        self.basis
            .as_ref()
            .get(.., self.n_locked..self.n_locked + self.m)
    }

    /// Two passes of block classical Gram–Schmidt of `x` against the first `c` basis columns.
    /// Returns the summed coefficients (c × ncols).
    fn orthogonalise_against(&self, mut x: MatMut<'_, f64>, c: usize) -> Mat<f64> {
        let q = self.basis.as_ref().get(.., 0..c);
        let mut h_total = Mat::<f64>::zeros(c, x.ncols());
        if c == 0 {
            return h_total;
        }
        for _ in 0..2 {
            let h = gram(q, x.rb());
            subtract_product(x.rb_mut(), q, h.as_ref());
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
        let h = gram(local, x.rb());
        subtract_product(x.rb_mut(), local, h.as_ref());
        h_total.as_mut().get_mut(lo..c, ..).copy_from(&h);
        let q = self.basis.as_ref().get(.., 0..c);
        for pass in 0..2 {
            let before: Vec<f64> = (0..b).map(|j| plain_norm(x.rb(), j)).collect();
            let h = gram(q, x.rb());
            subtract_product(x.rb_mut(), q, h.as_ref());
            h_total += &h;
            let enough = (0..b)
                .all(|j| plain_norm(x.rb(), j) >= std::f64::consts::FRAC_1_SQRT_2 * before[j]);
            if enough || pass == 1 {
                break;
            }
        }
        h_total
    }

    /// Orthonormalises the columns of `x` among themselves (classical Gram–Schmidt, twice),
    /// where `x` is already orthogonal to the first `c` basis columns. Returns R (b × b) with
    /// x_in = Q R. A column that is (numerically) in the span of the others is replaced by a
    /// fresh random direction orthogonal to everything, with a zero diagonal in R: the Krylov
    /// space was invariant there, and the fresh direction lets the search continue.
    fn orthonormalise_block(&mut self, x: &mut Mat<f64>, c: usize) -> Mat<f64> {
        // Fast path: Cholesky QR twice, at GEMM speed. It is exact enough when the block is
        // well conditioned, which `cholesky_qr` checks; otherwise (and for the columns that
        // must be replaced) the column-by-column path below runs on what is left.
        let b = x.ncols();
        let mut r_acc = Mat::<f64>::identity(b, b);
        for _ in 0..2 {
            match cholesky_qr(x) {
                Some(r) => r_acc = small_product(&r, &r_acc),
                None => {
                    let r = self.orthonormalise_columns(x, c);
                    return small_product(&r, &r_acc);
                }
            }
        }
        r_acc
    }

    /// Column-by-column classical Gram–Schmidt (twice) of [`Self::orthonormalise_block`].
    fn orthonormalise_columns(&mut self, x: &mut Mat<f64>, c: usize) -> Mat<f64> {
        let (n, b) = (x.nrows(), x.ncols());
        let mut r = Mat::<f64>::zeros(b, b);
        for j in 0..b {
            let before = x.col(j).norm_l2();
            let mut coeffs = vec![0.0; j];
            for _ in 0..2 {
                project_out_previous(x, j, &mut coeffs);
                for i in 0..j {
                    r[(i, j)] += coeffs[i];
                }
            }
            let after = x.col(j).norm_l2();
            if after > 1e-10 * before && after > 0.0 {
                r[(j, j)] = after;
                x.col_as_slice_mut(j).iter_mut().for_each(|v| *v /= after);
            } else {
                // Fresh direction orthogonal to the basis and to the block's earlier columns.
                let mut fresh = Mat::<f64>::from_fn(n, 1, |_, _| self.rng.next_f64());
                let _ = self.orthogonalise_against(fresh.as_mut(), c);
                x.col_as_slice_mut(j).copy_from_slice(fresh.col_as_slice(0));
                for _ in 0..2 {
                    project_out_previous(x, j, &mut coeffs);
                }
                let norm = x.col(j).norm_l2();
                let scale = if norm > 0.0 { 1.0 / norm } else { 0.0 };
                x.col_as_slice_mut(j).iter_mut().for_each(|v| *v *= scale);
            }
        }
        r
    }

    /// Adds blocks until the Krylov dimension is at least `target` (one block at a time).
    pub fn extend_to(&mut self, target: usize) {
        let n = self.basis.nrows();
        let b = self.b;
        // Reserve ahead: faer's `resize_with` reserves the exact size, so growing block by
        // block would copy the whole basis every step; and the driver extends several times
        // (checkpoints), so the reservation grows geometrically (each growth copies the basis
        // and faults in fresh pages).
        let cols = self.n_locked + target + 2 * b;
        if cols > self.reserved {
            self.reserved = cols.max(self.reserved + self.reserved / 2);
            self.basis.reserve(n, self.reserved);
            let t_size = self.reserved - self.n_locked;
            self.t.reserve(t_size, t_size);
        }
        while self.m < target {
            let j0 = self.n_locked + self.m;
            let mut x = Mat::<f64>::zeros(n, b);
            (self.op)(self.basis.as_ref().get(.., j0..j0 + b), x.as_mut());
            let h = self.orthogonalise_image(x.as_mut(), j0 + b);
            let r = self.orthonormalise_block(&mut x, j0 + b);
            let m = self.m;
            let size = m + 2 * b;
            self.t.resize_with(size, size, |_, _| 0.0);
            self.t
                .as_mut()
                .get_mut(0..m + b, m..m + b)
                .copy_from(h.as_ref().get(self.n_locked..j0 + b, ..));
            self.t
                .as_mut()
                .get_mut(m + b..m + 2 * b, m..m + b)
                .copy_from(&r);
            let cols = self.basis.ncols();
            self.basis.resize_with(n, cols + b, |_, _| 0.0);
            self.basis
                .as_mut()
                .get_mut(.., cols..cols + b)
                .copy_from(&x);
            self.m += b;
        }
    }

    /// Rayleigh–Ritz on the current Krylov basis: the `p` Ritz pairs of largest |θ|.
    pub fn ritz(&self, p: usize) -> Result<Ritz, String> {
        let (m, b) = (self.m, self.b);
        let p = p.min(m);
        let t = self.t.as_ref().get(0..m, 0..m);
        let sym = Mat::<f64>::from_fn(m, m, |i, j| 0.5 * (t[(i, j)] + t[(j, i)]));
        let evd = sym
            .self_adjoint_eigen(Side::Lower)
            .map_err(|e| format!("projected eigen: {e:?}"))?;
        let s = evd.S();
        let u = evd.U();
        let r_last = self.t.as_ref().get(m..m + b, m - b..m);
        let mut values = Vec::with_capacity(p);
        let mut residuals = Vec::with_capacity(p);
        let mut coords = Mat::<f64>::zeros(m, p);
        // Largest |θ| first: for an interior shift S is indefinite, and the eigenvalues nearest
        // the shift are the largest in magnitude at either end. (For a positive definite S
        // this is the descending order.) Ties keep the descending order (stable sort).
        let mut order: Vec<usize> = (0..m).rev().collect();
        order.sort_by(|&a, &b| s[b].abs().total_cmp(&s[a].abs()));
        for (c, &idx) in order.iter().enumerate().take(p) {
            values.push(s[idx]);
            let tail = u.get(m - b..m, idx);
            residuals.push((r_last * tail).norm_l2());
            coords.col_mut(c).copy_from(u.col(idx));
        }
        Ok(Ritz {
            values,
            residuals,
            coords,
        })
    }
}

/// √(Σ x_ij²) of column j. faer's `norm_l2` guards against overflow by scaling, which costs
/// ≈ 10 % of a solve here; the entries (unit basis vectors and their images under S) are far
/// from the overflow range, and this norm only feeds the "twice is enough" test.
fn plain_norm(x: MatRef<'_, f64>, j: usize) -> f64 {
    x.col(j).iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// a · b for small square matrices, sequential (bit-reproducible whatever the thread count).
fn small_product(a: &Mat<f64>, b: &Mat<f64>) -> Mat<f64> {
    let mut out = Mat::<f64>::zeros(a.nrows(), b.ncols());
    matmul(
        out.as_mut(),
        Accum::Replace,
        a.as_ref(),
        b.as_ref(),
        1.0,
        Par::Seq,
    );
    out
}

/// Cholesky QR: x ← x R⁻¹ where RᵀR = xᵀx (R upper triangular), returning R. Declines (None,
/// `x` untouched) when some column keeps less than 1e-4 of its norm after the previous ones
/// are projected out (pivot² < 1e-8 · its squared norm): then xᵀx is too ill-conditioned for
/// the Gram route (its error grows like cond²) and the caller uses Gram–Schmidt instead.
fn cholesky_qr(x: &mut Mat<f64>) -> Option<Mat<f64>> {
    use rayon::prelude::*;
    let b = x.ncols();
    let g = gram(x.as_ref(), x.as_ref());
    let mut r = Mat::<f64>::zeros(b, b);
    for j in 0..b {
        let d = g[(j, j)] - (0..j).map(|i| r[(i, j)] * r[(i, j)]).sum::<f64>();
        let well_conditioned = d.is_finite() && d > 1e-8 * g[(j, j)];
        if !well_conditioned {
            return None;
        }
        r[(j, j)] = d.sqrt();
        for l in j + 1..b {
            let v = g[(j, l)] - (0..j).map(|i| r[(i, j)] * r[(i, l)]).sum::<f64>();
            r[(j, l)] = v / r[(j, j)];
        }
    }
    // R⁻¹ (upper triangular), by back substitution on the columns of the identity.
    let mut rinv = Mat::<f64>::zeros(b, b);
    for col in 0..b {
        for i in (0..=col).rev() {
            let mut v = if i == col { 1.0 } else { 0.0 };
            for l in i + 1..=col {
                v -= r[(i, l)] * rinv[(l, col)];
            }
            rinv[(i, col)] = v / r[(i, i)];
        }
    }
    let n = x.nrows();
    let mut parts = Vec::new();
    let mut rest = x.as_mut();
    let mut r0 = 0;
    while r0 < n {
        let take = ROW_CHUNK.min(n - r0);
        let (head, tail) = rest.split_at_row_mut(take);
        parts.push(head);
        rest = tail;
        r0 += take;
    }
    parts.into_par_iter().for_each(|mut part| {
        let mut t = Mat::<f64>::zeros(part.nrows(), b);
        matmul(
            t.as_mut(),
            Accum::Replace,
            part.rb(),
            rinv.as_ref(),
            1.0,
            Par::Seq,
        );
        part.copy_from(&t);
    });
    Some(r)
}

/// x_j ← x_j − Σ_{i<j} (x_i·x_j) x_i (one classical Gram–Schmidt pass within the block);
/// `coeffs` receives the x_i·x_j.
fn project_out_previous(x: &mut Mat<f64>, j: usize, coeffs: &mut [f64]) {
    let (left, mut right) = x.as_mut().split_at_col_mut(j);
    let xj = right
        .rb_mut()
        .col_mut(0)
        .try_as_col_major_mut()
        .expect("owned columns are contiguous")
        .as_slice_mut();
    for (i, d) in coeffs.iter_mut().enumerate() {
        let xi = left
            .rb()
            .col(i)
            .try_as_col_major()
            .expect("contiguous")
            .as_slice();
        *d = xi.iter().zip(xj.iter()).map(|(a, b)| a * b).sum();
    }
    for (i, &d) in coeffs.iter().enumerate() {
        let xi = left
            .rb()
            .col(i)
            .try_as_col_major()
            .expect("contiguous")
            .as_slice();
        xj.iter_mut().zip(xi).for_each(|(v, a)| *v -= d * a);
    }
}
