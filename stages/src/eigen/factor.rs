//! Sparse factorisations of shifted operators W − sA: Cholesky for the shift-invert operator,
//! LDLᵀ for the inertia count that proves no eigenvalue was skipped.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::ldlt::factor::LdltRegularization;
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::supernodal::SupernodalLdltRef;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LdltRef, LltRef, SymbolicCholesky,
    SymbolicCholeskyRaw, SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::SparseColMat;
use faer::{Conj, MatMut, Par, Side};
use rayon::prelude::*;
use std::sync::Arc;

/// A Cholesky factor L Lᵀ of an SPD sparse matrix, solvable from several threads at once.
pub struct Cholesky {
    symbolic: SymbolicCholesky<usize>,
    values: Vec<f64>,
}

impl Cholesky {
    /// Factors `k` (both triangles stored; the lower one is read). Fails when `k` is not
    /// numerically positive definite.
    pub fn new(k: &SparseColMat<usize, f64>) -> Result<Self, String> {
        let symbolic = factorize_symbolic_cholesky(
            k.symbolic(),
            Side::Lower,
            SymmetricOrdering::Amd,
            CholeskySymbolicParams::default(),
        )
        .map_err(|e| format!("symbolic Cholesky: {e:?}"))?;
        let mut values = vec![0.0; symbolic.len_val()];
        // Sequential: the factorisation takes milliseconds, and a sequential one is
        // bit-reproducible whatever the thread count (the stage promises identical output).
        let par = Par::Seq;
        let mut mem =
            MemBuffer::new(symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()));
        symbolic
            .factorize_numeric_llt(
                &mut values,
                k.as_ref(),
                Side::Lower,
                LltRegularization::default(),
                par,
                MemStack::new(&mut mem),
                Default::default(),
            )
            .map_err(|e| format!("numeric Cholesky: {e:?}"))?;
        Ok(Self { symbolic, values })
    }

    /// Solves K X = B in place for every column of `rhs`.
    ///
    /// Sequential supernodal solves are 2–3× faster than parallel ones (docs/numerics.md §2), so the
    /// columns are split across rayon tasks and each task solves sequentially. Each column's
    /// result does not depend on the split, so the output is deterministic.
    pub fn solve_in_place(&self, rhs: MatMut<'_, f64>) {
        let llt = LltRef::new(&self.symbolic, &self.values);
        for_column_chunks(rhs, |part| {
            let mut mem = MemBuffer::new(llt.solve_in_place_scratch::<f64>(part.ncols(), Par::Seq));
            llt.solve_in_place_with_conj(Conj::No, part, Par::Seq, MemStack::new(&mut mem));
        });
    }
}

/// An LDLᵀ factor of a symmetric, possibly indefinite sparse matrix W − sA with a shift s
/// inside the spectrum: the shift-invert operator of an interior spectrum slice, and (from
/// the signs of D, Sylvester's law of inertia) the number of eigenvalues below s.
///
/// No pivoting (faer's sparse LDLᵀ): a pivot near zero would make the solves inaccurate.
/// The eigensolver does not trust the solves for that reason: every returned pair's true
/// residual on (W, A) is checked, and the slice shift is moved if a pivot is tiny.
pub struct Ldlt {
    symbolic: Arc<SymbolicCholesky<usize>>,
    values: Vec<f64>,
    negative: usize,
    /// min |d_i| / max |d_i| over the pivots.
    pivot_ratio: f64,
}

/// The symbolic LDLᵀ (AMD ordering, supernodal structure) of a sparsity pattern: every
/// shifted matrix W − sA has W's pattern, so the solver computes it once for all its
/// interior shifts and inertia counts.
pub fn ldlt_symbolic(m: &SparseColMat<usize, f64>) -> Result<Arc<SymbolicCholesky<usize>>, String> {
    factorize_symbolic_cholesky(
        m.symbolic(),
        Side::Lower,
        SymmetricOrdering::Amd,
        CholeskySymbolicParams {
            // The diagonal D is read supernode by supernode (see `Ldlt::with_symbolic`).
            supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
            ..Default::default()
        },
    )
    .map(Arc::new)
    .map_err(|e| format!("symbolic LDLT: {e:?}"))
}

impl Ldlt {
    /// Factors `m` (both triangles stored; the lower one is read). Sequential, like
    /// [`Cholesky::new`], so that the values (and every solve) are bit-reproducible.
    pub fn new(m: &SparseColMat<usize, f64>) -> Result<Self, String> {
        Self::with_symbolic(ldlt_symbolic(m)?, m)
    }

    /// [`Ldlt::new`] with a symbolic factorisation from [`ldlt_symbolic`] of `m`'s pattern.
    pub fn with_symbolic(
        symbolic: Arc<SymbolicCholesky<usize>>,
        m: &SparseColMat<usize, f64>,
    ) -> Result<Self, String> {
        let mut values = vec![0.0; symbolic.len_val()];
        let par = Par::Seq;
        let mut mem =
            MemBuffer::new(symbolic.factorize_numeric_ldlt_scratch::<f64>(par, Default::default()));
        symbolic
            .factorize_numeric_ldlt(
                &mut values,
                m.as_ref(),
                Side::Lower,
                LdltRegularization::default(),
                par,
                MemStack::new(&mut mem),
                Default::default(),
            )
            .map_err(|e| format!("numeric LDLT: {e:?}"))?;
        let SymbolicCholeskyRaw::Supernodal(sn) = symbolic.raw() else {
            return Err("LDLT was not supernodal".into());
        };
        let ldlt = SupernodalLdltRef::new(sn, &values);
        let (mut negative, mut dmin, mut dmax) = (0, f64::INFINITY, 0.0f64);
        for s in 0..sn.n_supernodes() {
            let block = ldlt.supernode(s).val();
            for i in 0..block.ncols() {
                let d = block[(i, i)];
                if !d.is_finite() || d == 0.0 {
                    return Err(format!("LDLT pivot {d} (the shift sits on an eigenvalue)"));
                }
                if d < 0.0 {
                    negative += 1;
                }
                dmin = dmin.min(d.abs());
                dmax = dmax.max(d.abs());
            }
        }
        Ok(Self {
            symbolic,
            values,
            negative,
            pivot_ratio: dmin / dmax,
        })
    }

    /// Number of negative pivots = number of eigenvalues of the pencil below the shift.
    pub fn negative_count(&self) -> usize {
        self.negative
    }

    /// Smallest over largest pivot magnitude (tiny: the shift is close to an eigenvalue or
    /// the unpivoted elimination met a near-zero pivot).
    pub fn pivot_ratio(&self) -> f64 {
        self.pivot_ratio
    }

    /// Solves M X = B in place, columns split across rayon tasks as in
    /// [`Cholesky::solve_in_place`] (deterministic for the same reason).
    pub fn solve_in_place(&self, rhs: MatMut<'_, f64>) {
        let ldlt = LdltRef::new(&self.symbolic, &self.values);
        for_column_chunks(rhs, |part| {
            let mut mem =
                MemBuffer::new(ldlt.solve_in_place_scratch::<f64>(part.ncols(), Par::Seq));
            ldlt.solve_in_place_with_conj(Conj::No, part, Par::Seq, MemStack::new(&mut mem));
        });
    }
}

/// Splits the columns of `rhs` into one chunk per rayon thread and runs `f` on each.
fn for_column_chunks(rhs: MatMut<'_, f64>, f: impl Fn(MatMut<'_, f64>) + Sync + Send) {
    let ncols = rhs.ncols();
    let chunk = ncols.div_ceil(rayon::current_num_threads().max(1)).max(1);
    let mut parts = Vec::new();
    let mut rest = rhs;
    while rest.ncols() > 0 {
        let take = chunk.min(rest.ncols());
        let (head, tail) = rest.split_at_col_mut(take);
        parts.push(head);
        rest = tail;
    }
    parts.into_par_iter().for_each(&f);
}

/// Number of negative eigenvalues of the symmetric matrix `m` (Sylvester's law of inertia on
/// an LDLᵀ factorisation). `m` must be non-singular: callers shift into a spectral gap.
pub fn negative_inertia(m: &SparseColMat<usize, f64>) -> Result<usize, String> {
    Ldlt::new(m).map(|f| f.negative_count())
}
