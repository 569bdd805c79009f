//! Spectrum slicing: the k smallest pairs as a few consecutive slices of the spectrum, each
//! found by its own shift-invert block Lanczos run, each proved complete by inertia counts.
//!
//! Why: one shift below the spectrum needs a Krylov basis of m ≈ 3.5 k (the pairs near λ_k
//! are poorly separated after the inversion), and both the reorthogonalisation (∝ n m²) and
//! the Rayleigh–Ritz checkpoints (∝ m³) grow faster than m. With s slices of ≈ k/s pairs,
//! each with a shift at its centre, the bases are ≈ s times smaller: the work drops to about
//! 1/s (reorthogonalisation) and 1/s² (Rayleigh–Ritz), for s extra sparse factorisations.
//!
//! Slice 0 shifts below the spectrum (σ < 0, Cholesky, as a single-slice solve would). A
//! later slice starts at the previous cut `lo`, below which every eigenvalue is already found
//! (proved: ν(lo) = number found, ν = negative inertia of W − ·A). Its shift s sits above `lo`
//! by half a slice, estimated from the spacing of the eigenvalues found so far (Weyl: it is
//! roughly constant on a surface), and the shift-inverted operator A^{1/2}(W − sA)^{-1}A^{1/2}
//! (indefinite, LDLᵀ) has the eigenvalues nearest s at both ends. The run stops when its
//! converged window reaches below `lo` and holds enough pairs above it. The next cut τ goes
//! into the widest relative gap among the new pairs, and ν(τ) − ν(lo) must equal the number
//! of new pairs in (lo, τ); if it is larger, a run deflated against the slice's pairs finds
//! the missed ones (as for a single shift). Pairs below `lo` are duplicates and dropped.
//!
//! Vectors from different slices come from different Krylov bases, so they are orthogonal
//! only up to (residual / gap); each slice's vectors are projected against all earlier ones
//! (one block Gram–Schmidt pass) and renormalised, which keeps ΦᵀAΦ = I to rounding.

use super::factor::{ldlt_symbolic, Cholesky, Ldlt};
use super::lanczos::{gram, subtract_product, BlockLanczos};
use super::problem::ActiveProblem;
use super::{residuals, EigenError, EigenParams, SolveStats};
use faer::linalg::matmul::matmul;
use faer::prelude::*;
use faer::sparse::linalg::matmul::sparse_dense_matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};

/// Pairs per slice aimed at (the number of slices is k / SLICE_PAIRS, rounded, at least 1).
/// Measured on FAUST_r and SCAPE at k = 200 and 500 with block size 8 (BENCHMARKS.md,
/// Eigenbasis): 70, 100 and 150 are within the noise of each other, and a slice needs a basis
/// of ≈ 150 + 2.5 p for p pairs, so much smaller slices waste the fixed part.
const SLICE_PAIRS: usize = 100;

/// Below this pivot ratio min|d|/max|d| an interior shift is moved (see [`Ldlt`]).
const MIN_PIVOT_RATIO: f64 = 1e-13;

/// A shift-invert factor: Cholesky below the spectrum, LDLᵀ inside it.
enum Factor {
    Cholesky(Box<Cholesky>),
    Ldlt(Ldlt),
}

impl Factor {
    fn solve_in_place(&self, rhs: MatMut<'_, f64>) {
        match self {
            Factor::Cholesky(c) => c.solve_in_place(rhs),
            Factor::Ldlt(l) => l.solve_in_place(rhs),
        }
    }
}

/// The shift-invert operator of one slice in ψ = A^{1/2} φ coordinates,
/// `y = A^{1/2} (W − sA)⁻¹ A^{1/2} x`.
///
/// Why the refinement: the interior factor is an LDLᵀ without pivoting, and on some meshes
/// (badly shaped triangles, so large cotangent weights) its solves carry an error that puts a
/// floor under the true residuals of the pairs found: TOSCA_orig cat0 in canonical vertex order
/// stalls at 2.1e-8 against the default tolerance 1e-8 however far the Krylov basis grows.
/// One step of iterative refinement (`z += F⁻¹ (b − (W − sA) z)`) removes that error. It
/// costs a second solve and a sparse product per application, so a slice uses it only when its
/// plain run stalled: meshes that converge without it get the same bits as before.
struct ShiftInvert<'a> {
    problem: &'a ActiveProblem,
    factor: Factor,
    /// `W − sA`, present when the solves are refined.
    refine_with: Option<faer::sparse::SparseColMat<usize, f64>>,
}

impl ShiftInvert<'_> {
    fn apply(&self, x: MatRef<'_, f64>, mut y: MatMut<'_, f64>) {
        let n = self.problem.n();
        let d = &self.problem.sqrt_mass;
        for j in 0..x.ncols() {
            for i in 0..n {
                y[(i, j)] = d[i] * x[(i, j)];
            }
        }
        match &self.refine_with {
            None => self.factor.solve_in_place(y.rb_mut()),
            Some(shifted) => {
                let rhs = y.to_owned();
                self.factor.solve_in_place(y.rb_mut());
                // r = b − M z, then z += M⁻¹ r.
                let mut r = rhs;
                sparse_dense_matmul(
                    r.as_mut(),
                    Accum::Add,
                    shifted.as_ref(),
                    y.rb(),
                    -1.0,
                    Par::rayon(0),
                );
                self.factor.solve_in_place(r.as_mut());
                for j in 0..y.ncols() {
                    for i in 0..n {
                        y[(i, j)] += r[(i, j)];
                    }
                }
            }
        }
        for j in 0..y.ncols() {
            for i in 0..n {
                y[(i, j)] *= d[i];
            }
        }
    }
}

/// Why a Lanczos run gave up: `stalled` when every pair converged in the Krylov sense but the
/// true residuals stayed above the tolerance through every tightening (the solves' floor).
struct RunFailure {
    error: EigenError,
    stalled: bool,
}

impl From<EigenError> for RunFailure {
    fn from(error: EigenError) -> Self {
        RunFailure {
            error,
            stalled: false,
        }
    }
}

/// The k smallest pairs (λ ascending, vectors A-orthonormal on the active vertices).
pub(super) fn solve(
    problem: &ActiveProblem,
    params: &EigenParams,
    sigma: f64,
    stats: &mut SolveStats,
) -> Result<(Vec<f64>, Mat<f64>), EigenError> {
    solve_sliced(problem, params, sigma, stats, SLICE_PAIRS)
}

/// [`solve`] with about `slice_pairs` pairs per slice (tests compare slice sizes).
pub(super) fn solve_sliced(
    problem: &ActiveProblem,
    params: &EigenParams,
    sigma: f64,
    stats: &mut SolveStats,
    slice_pairs: usize,
) -> Result<(Vec<f64>, Mat<f64>), EigenError> {
    let n = problem.n();
    let k = params.k;
    let slices = ((k as f64 / slice_pairs.max(1) as f64).round() as usize).max(1);
    let per_slice = k.div_ceil(slices);
    // Found so far: every eigenvalue below `lo`, ascending, with orthonormal ψ = A^{1/2} φ.
    let mut lambda: Vec<f64> = Vec::new();
    let mut psi = Mat::<f64>::zeros(n, 0);
    let mut lo = sigma;
    let mut slice = 0usize;
    // One symbolic LDLᵀ for every interior shift and inertia count (all share W's pattern).
    let symbolic = ldlt_symbolic(&problem.shifted(sigma)).map_err(EigenError::Factorisation)?;
    while lambda.len() < k {
        let remaining = k - lambda.len();
        // Run the rest as one slice when it is not much more than a slice.
        let p = if remaining * 2 <= per_slice * 3 {
            remaining
        } else {
            per_slice
        };
        let last = p == remaining;
        // The cut must leave at least this many new pairs below it.
        let min_new = if last { remaining } else { (3 * p) / 4 };
        let slice_run = SliceRun {
            problem,
            params,
            sigma,
            slice,
            lo,
            p,
            min_new,
            lambda: &lambda,
            symbolic: &symbolic,
        };
        // A stalled slice is run once more with refined solves (see `ShiftInvert`).
        let (sl, sp, cut_at, tau) = match slice_run.run(false, stats) {
            Err(RunFailure { stalled: true, .. }) => {
                stats.refined_slices += 1;
                slice_run.run(true, stats).map_err(|f| f.error)?
            }
            other => other.map_err(|f| f.error)?,
        };
        let mut sl = sl;
        sl.truncate(cut_at);
        let mut sp = sp.as_ref().get(.., 0..cut_at).to_owned();
        if !lambda.is_empty() {
            let h = gram(psi.as_ref(), sp.as_ref());
            subtract_product(sp.as_mut(), psi.as_ref(), h.as_ref());
            for j in 0..sp.ncols() {
                let norm = sp.col(j).norm_l2();
                sp.col_mut(j).iter_mut().for_each(|v| *v /= norm);
            }
        }
        let c0 = psi.ncols();
        psi.resize_with(n, c0 + cut_at, |_, _| 0.0);
        psi.as_mut().get_mut(.., c0..).copy_from(&sp);
        lambda.extend(sl);
        lo = tau;
        slice += 1;
    }
    let dinv = &problem.inv_sqrt_mass;
    let vectors = Mat::from_fn(n, k, |i, j| psi[(i, j)] * dinv[i]);
    lambda.truncate(k);
    Ok((lambda, vectors))
}

/// One spectrum slice: its shift, factor and Lanczos runs, up to the inertia-checked cut.
struct SliceRun<'a> {
    problem: &'a ActiveProblem,
    params: &'a EigenParams,
    sigma: f64,
    slice: usize,
    /// Every eigenvalue below `lo` is found already (`lambda`, ascending).
    lo: f64,
    lambda: &'a [f64],
    /// Pairs aimed at, and the fewest new pairs the cut must leave below it.
    p: usize,
    min_new: usize,
    symbolic: &'a std::sync::Arc<faer::sparse::linalg::cholesky::SymbolicCholesky<usize>>,
}

impl SliceRun<'_> {
    /// The slice's new pairs above `lo` (λ ascending, ψ), how many lie below the cut, and the
    /// cut τ (proved by the inertia count).
    fn run(
        &self,
        refine: bool,
        stats: &mut SolveStats,
    ) -> Result<(Vec<f64>, Mat<f64>, usize, f64), RunFailure> {
        let (problem, params, sigma, slice, lo) =
            (self.problem, self.params, self.sigma, self.slice, self.lo);
        let (p, min_new, lambda) = (self.p, self.min_new, self.lambda);
        let n = problem.n();
        let b = params.block_size;
        let margin = (p / 10).max(b);
        let ldlt = |s: f64| {
            Ldlt::with_symbolic(self.symbolic.clone(), &problem.shifted(s))
                .map_err(EigenError::Factorisation)
        };
        let (shift, factor, overlap) = if slice == 0 {
            let chol = Cholesky::new(&problem.shifted(sigma)).map_err(EigenError::Factorisation)?;
            (sigma, Factor::Cholesky(Box::new(chol)), 0)
        } else {
            let spacing = mean_spacing(lambda);
            let overlap = b;
            let window = p + margin + overlap;
            let mut shift = lo + spacing * (window as f64 / 2.0 - overlap as f64);
            let mut factor = ldlt(shift);
            for _ in 0..3 {
                match &factor {
                    Ok(f) if f.pivot_ratio() >= MIN_PIVOT_RATIO => break,
                    _ => {
                        shift += 0.137 * spacing;
                        factor = ldlt(shift);
                    }
                }
            }
            (shift, Factor::Ldlt(factor?), overlap)
        };
        let operator = ShiftInvert {
            problem,
            factor,
            refine_with: refine.then(|| problem.shifted(shift)),
        };
        let op = |x: MatRef<'_, f64>, y: MatMut<'_, f64>| operator.apply(x, y);
        let below_required = slice > 0;
        let accept = |l: &[f64]| {
            let above = l.iter().filter(|&&v| v > lo).count();
            above > min_new && (!below_required || l.iter().any(|&v| v < lo))
        };
        let run = Run {
            problem,
            params,
            sigma,
            shift,
            seed: 0x5eed + 97 * slice as u64,
        };
        let wanted = p + margin + overlap;
        let (mut sl, mut sp, dim) =
            run.lanczos(&op, Mat::<f64>::zeros(n, 0).as_ref(), wanted, &accept)?;
        stats.krylov_dims.push(dim);
        let mut accepted = None;
        for round in 1..=4 {
            keep_above(&mut sl, &mut sp, lo);
            let (cut_at, tau) = cut(&sl, min_new, sigma);
            let count = ldlt(tau)?.negative_count();
            stats.inertia_count = count;
            stats.inertia_cut = tau;
            let expected = lambda.len() + cut_at;
            if count == expected {
                accepted = Some((cut_at, tau));
                break;
            }
            if count < expected {
                return Err(EigenError::NotConverged(format!(
                    "inertia counts {count} eigenvalues below {tau:.6e} but {expected} were found"
                ))
                .into());
            }
            // Missed pairs in (lo, τ): search again, deflated against this slice's pairs.
            let missing = count - expected;
            let locked = sp.clone();
            let deflated = Run {
                seed: run.seed + round as u64,
                ..run
            };
            let (nl, np, dim) =
                deflated.lanczos(&op, locked.as_ref(), missing + b.max(8), &|_: &[f64]| true)?;
            stats.krylov_dims.push(dim);
            let c0 = sp.ncols();
            sp.resize_with(n, c0 + np.ncols(), |_, _| 0.0);
            sp.as_mut().get_mut(.., c0..).copy_from(&np);
            sl.extend(nl);
        }
        let Some((cut_at, tau)) = accepted else {
            return Err(EigenError::NotConverged(
                "eigenvalues still missing after 4 deflated runs".into(),
            )
            .into());
        };
        Ok((sl, sp, cut_at, tau))
    }
}

/// Mean eigenvalue spacing over the upper half of the found eigenvalues (ascending).
fn mean_spacing(lambda: &[f64]) -> f64 {
    let f = lambda.len();
    let h = f / 2;
    (lambda[f - 1] - lambda[h.min(f - 2)]) / (f - 1 - h.min(f - 2)) as f64
}

/// Sorts the pairs ascending by λ and drops those at or below `lo` (found by earlier slices).
fn keep_above(lambda: &mut Vec<f64>, psi: &mut Mat<f64>, lo: f64) {
    let mut order: Vec<usize> = (0..lambda.len()).filter(|&i| lambda[i] > lo).collect();
    order.sort_by(|&a, &b| lambda[a].total_cmp(&lambda[b]));
    *psi = Mat::from_fn(psi.nrows(), order.len(), |i, j| psi[(i, order[j])]);
    *lambda = order.iter().map(|&i| lambda[i]).collect();
}

/// The cut: the widest relative gap (λ_j − λ_{j−1}) / (λ_j − σ) with j ≥ `min_new`, among the
/// ascending `lambda`; returns j (pairs below the cut) and the cut value (the gap's midpoint).
fn cut(lambda: &[f64], min_new: usize, sigma: f64) -> (usize, f64) {
    let found = lambda.len();
    let mut cut_at = found;
    let mut best = -1.0;
    for j in min_new.max(1)..found {
        let gap = (lambda[j] - lambda[j - 1]) / (lambda[j] - sigma);
        if gap > best {
            best = gap;
            cut_at = j;
        }
    }
    if cut_at < found {
        (cut_at, 0.5 * (lambda[cut_at - 1] + lambda[cut_at]))
    } else {
        (found, lambda[found - 1])
    }
}

/// One block Lanczos run around one shift.
#[derive(Clone, Copy)]
struct Run<'a> {
    problem: &'a ActiveProblem,
    params: &'a EigenParams,
    /// The global shift (for the zero-mode test of the residuals).
    sigma: f64,
    /// The shift of this run's operator: λ = shift + 1/θ.
    shift: f64,
    seed: u64,
}

impl Run<'_> {
    /// Grows a Krylov basis (deflated against `locked`) until the `p ≥ wanted` Ritz pairs
    /// nearest the shift have converged, `accept` holds for their eigenvalues, and their
    /// true residuals on (W, A) are within the tolerance. Returns λ (nearest the shift
    /// first), ψ (orthonormal) and the final Krylov dimension.
    fn lanczos<F: Fn(MatRef<'_, f64>, MatMut<'_, f64>)>(
        &self,
        op: &F,
        locked: MatRef<'_, f64>,
        wanted: usize,
        accept: &dyn Fn(&[f64]) -> bool,
    ) -> Result<(Vec<f64>, Mat<f64>, usize), RunFailure> {
        let (problem, params) = (self.problem, self.params);
        let n = problem.n();
        let b = params.block_size;
        let cap = n.saturating_sub(locked.ncols() + 2 * b);
        let mut wanted = wanted.min(cap);
        let mut lanczos = BlockLanczos::new(
            |x: MatRef<'_, f64>, y: MatMut<'_, f64>| op(x, y),
            locked,
            b,
            self.seed,
        );
        let round_up = |m: usize| m.div_ceil(b) * b;
        // Measured on spheres and real scans: convergence of `wanted` pairs needs a basis of
        // 3–5× `wanted`, so the first Rayleigh–Ritz (a dense m × m eigenproblem) waits until 2×.
        let mut target = round_up(2 * wanted + 2 * b).min(round_up(cap) - b);
        let mut previous: Option<(usize, usize)> = None;
        // The Krylov residual is on the shift-inverted operator; the true residual of (W, A)
        // is checked after extraction, and the basis grows again if needed.
        let mut est_tol = params.tolerance * 1e-2;
        let mut tightenings = 0;
        loop {
            lanczos.extend_to(target);
            let ritz = lanczos.ritz(wanted).map_err(EigenError::NotConverged)?;
            let converged = ritz
                .residuals
                .iter()
                .zip(&ritz.values)
                .take_while(|(r, v)| **r <= est_tol * v.abs())
                .count();
            let dim = lanczos.krylov_dim();
            let lambda: Vec<f64> = ritz.values.iter().map(|mu| self.shift + 1.0 / mu).collect();
            if converged >= wanted && !accept(&lambda) {
                // Converged but the window is too narrow: ask for more pairs.
                wanted = (wanted + 2 * b).min(cap);
            } else if converged >= wanted {
                let mut psi = Mat::<f64>::zeros(n, wanted);
                matmul(
                    psi.as_mut(),
                    Accum::Replace,
                    lanczos.krylov_basis(),
                    ritz.coords.as_ref(),
                    1.0,
                    Par::rayon(0),
                );
                let phi = Mat::from_fn(n, wanted, |i, j| psi[(i, j)] * problem.inv_sqrt_mass[i]);
                let res = residuals(problem, phi.as_ref(), &lambda, self.sigma);
                if res.iter().all(|&r| r <= params.tolerance) {
                    return Ok((lambda, psi, dim));
                }
                tightenings += 1;
                if tightenings > 3 {
                    let worst = res.iter().copied().fold(0.0, f64::max);
                    return Err(RunFailure {
                        error: EigenError::NotConverged(format!(
                            "relative residual {worst:.2e} above the tolerance {:.2e} with a Krylov basis of {dim}",
                            params.tolerance
                        )),
                        stalled: true,
                    });
                }
                est_tol *= 0.1;
            }
            if dim + b > cap || target >= cap {
                return Err(EigenError::NotConverged(format!(
                    "{converged} of {wanted} pairs converged with a Krylov basis of {dim} (limit {cap})"
                ))
                .into());
            }
            // Extrapolate the (roughly linear) growth of the converged count to the wanted
            // count, so that few expensive Rayleigh–Ritz checkpoints are spent.
            let mut next = dim + (wanted / 4).max(2 * b);
            if let Some((pd, pc)) = previous {
                if converged > pc && dim > pd {
                    let rate = (converged - pc) as f64 / (dim - pd) as f64;
                    let need = dim as f64 + wanted.saturating_sub(converged) as f64 / rate;
                    next =
                        ((need * 1.05) as usize).clamp(dim + 2 * b, dim + (wanted / 2).max(2 * b));
                }
            }
            previous = Some((dim, converged));
            target = round_up(next).min(round_up(cap) - b).max(dim + b);
        }
    }
}
