//! Sparse factorisations of shifted operators W − sA: Cholesky for the shift-invert operator,
//! LDLᵀ for the inertia count that proves no eigenvalue was skipped.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::ldlt::factor::LdltRegularization;
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::supernodal::SupernodalLdltRef;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky,
    SymbolicCholeskyRaw, SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::SparseColMat;
use faer::{Conj, MatMut, Par, Side};
use rayon::prelude::*;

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
    /// Sequential supernodal solves are 2–3× faster than parallel ones (NUMERICS.md), so the
    /// columns are split across rayon tasks and each task solves sequentially. Each column's
    /// result does not depend on the split, so the output is deterministic.
    pub fn solve_in_place(&self, rhs: MatMut<'_, f64>) {
        let llt = LltRef::new(&self.symbolic, &self.values);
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
        parts.into_par_iter().for_each(|part| {
            let mut mem = MemBuffer::new(llt.solve_in_place_scratch::<f64>(part.ncols(), Par::Seq));
            llt.solve_in_place_with_conj(Conj::No, part, Par::Seq, MemStack::new(&mut mem));
        });
    }
}

/// Number of negative eigenvalues of the symmetric matrix `m` (Sylvester's law of inertia on
/// an LDLᵀ factorisation). `m` must be non-singular: callers shift into a spectral gap.
pub fn negative_inertia(m: &SparseColMat<usize, f64>) -> Result<usize, String> {
    let symbolic = factorize_symbolic_cholesky(
        m.symbolic(),
        Side::Lower,
        SymmetricOrdering::Amd,
        CholeskySymbolicParams {
            // The diagonal D is read supernode by supernode below.
            supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
            ..Default::default()
        },
    )
    .map_err(|e| format!("symbolic LDLT: {e:?}"))?;
    let mut values = vec![0.0; symbolic.len_val()];
    let par = Par::rayon(0);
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
    let mut negative = 0;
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
        }
    }
    Ok(negative)
}
