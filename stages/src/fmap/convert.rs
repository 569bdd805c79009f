//! Point maps ↔ functional maps.

use super::FmapError;
use crate::knn;
use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;

/// A read-only view of one shape's eigenbasis: `vectors` is n × k (columns A-orthonormal),
/// `values` ascending, `mass` the lumped vertex areas. A view, so that it can sit on
/// memory-mapped cache blobs without a copy.
#[derive(Debug, Clone, Copy)]
pub struct Spectrum<'a> {
    pub values: &'a [f64],
    pub vectors: MatRef<'a, f64>,
    pub mass: &'a [f64],
}

impl<'a> Spectrum<'a> {
    pub fn n_vertices(&self) -> usize {
        self.vectors.nrows()
    }

    pub fn k(&self) -> usize {
        self.vectors.ncols()
    }

    /// The first `k` eigenfunctions, or an error naming how many exist.
    pub fn basis(&self, k: usize) -> Result<MatRef<'a, f64>, FmapError> {
        if k > self.k() || k == 0 {
            return Err(FmapError::TooFewEigenfunctions {
                requested: k,
                available: self.k(),
            });
        }
        Ok(self.vectors.subcols(0, k))
    }
}

pub(crate) fn check_map(map: &[u32], n_source: usize, n_target: usize) -> Result<(), FmapError> {
    if map.len() != n_source {
        return Err(FmapError::MapLength {
            expected: n_source,
            got: map.len(),
        });
    }
    if let Some(&index) = map.iter().find(|&&t| t as usize >= n_target) {
        return Err(FmapError::MapIndex { index, n: n_target });
    }
    Ok(())
}

/// Rows `map` of `m` (the pulled-back basis `Φ_j[T, :]`).
pub fn gather_rows(m: MatRef<'_, f64>, map: &[u32]) -> Mat<f64> {
    by_columns(map.len(), m.ncols(), |j, mut out| {
        let column = m.col(j);
        for (r, &row) in map.iter().enumerate() {
            out[r] = column[row as usize];
        }
    })
}

/// A `rows × cols` matrix whose column `j` is written by `column(j, …)`, in parallel blocks of
/// columns (a 5000 × 500 gather or copy is 20 MB; Algorithm 1 makes a dozen per edge).
fn by_columns<T: faer::traits::ComplexField + Send>(
    rows: usize,
    cols: usize,
    column: impl Fn(usize, faer::ColMut<'_, T>) + Sync,
) -> Mat<T> {
    let mut out = Mat::zeros(rows, cols);
    out.par_col_chunks_mut(GATHER_COLUMNS)
        .enumerate()
        .for_each(|(block, mut chunk)| {
            for jj in 0..chunk.ncols() {
                column(block * GATHER_COLUMNS + jj, chunk.as_mut().col_mut(jj));
            }
        });
    out
}

/// Columns per task of [`by_columns`].
const GATHER_COLUMNS: usize = 16;

/// `C = Φ_iᵀ A_i Φ_j[T, :]` (k_i × k_j): the A-weighted projection, exact least squares in the
/// mass inner product for which Φ_i is orthonormal (what ZoomOut uses).
pub fn pointmap_to_fmap(
    source: &Spectrum,
    target: &Spectrum,
    map: &[u32],
    k_source: usize,
    k_target: usize,
) -> Result<Mat<f64>, FmapError> {
    check_map(map, source.n_vertices(), target.n_vertices())?;
    let phi_i = source.basis(k_source)?;
    let pulled = gather_rows(target.basis(k_target)?, map);
    let weighted = Mat::from_fn(phi_i.nrows(), k_source, |r, c| {
        phi_i[(r, c)] * source.mass[r]
    });
    let mut c = Mat::zeros(k_source, k_target);
    faer::linalg::matmul::matmul(
        &mut c,
        Accum::Replace,
        weighted.transpose(),
        &pulled,
        1.0,
        Par::rayon(0),
    );
    Ok(c)
}

/// `C = argmin ‖Φ_i[:, :k] C − Φ_j[T, :k]‖_F` by Householder QR (docs/algorithm.md §9's `lstsq`).
pub fn pointmap_to_fmap_lstsq(
    source: &Spectrum,
    target: &Spectrum,
    map: &[u32],
    k: usize,
) -> Result<Mat<f64>, FmapError> {
    check_map(map, source.n_vertices(), target.n_vertices())?;
    use faer::linalg::solvers::SolveLstsq;
    let qr = source.basis(k)?.qr();
    let mut rhs = gather_rows(target.basis(k)?, map);
    qr.solve_lstsq_in_place(rhs.as_mut());
    Ok(rhs.subrows(0, k).to_owned())
}

/// The least-squares operator `Φ⁺ = (ΦᵀΦ)⁻¹ Φᵀ` (k × n) of `basis` (n × k, full column rank):
/// `Φ⁺ B` solves `min ‖Φ C − B‖_F`. For many right-hand sides against one basis (Algorithm 1's
/// 7 wavelet rounds), one GEMM per solve (2nk² flops) instead of a QR solve each time.
///
/// By the normal equations: the Gram matrix by one GEMM, its Cholesky factor `L` on one thread
/// (so the bits do not depend on the thread count, `dense.rs`), then `L⁻ᵀ L⁻¹ Φᵀ`: 3.5× faster
/// than the Householder QR and thin Q it replaces (0.12 s against 0.42 s at 5000 × 500). The
/// normal equations square the condition number, which is harmless here: an eigenbasis is
/// A-orthonormal, so `cond(Φ)² ≤ max(mass) / min(mass)`, and the test below checks the
/// residual's orthogonality. Falls back to the QR route if the Gram matrix is not numerically
/// positive definite (a rank-deficient basis).
pub(crate) fn lstsq_operator(basis: MatRef<'_, f64>) -> Mat<f64> {
    let k = basis.ncols();
    let mut gram = Mat::zeros(k, k);
    faer::linalg::matmul::matmul(
        &mut gram,
        Accum::Replace,
        basis.transpose(),
        basis,
        1.0,
        Par::rayon(0),
    );
    let Some(l) = super::dense::cholesky_sequential(gram.as_ref()) else {
        return lstsq_operator_by_qr(basis);
    };
    let mut p = basis.transpose().to_owned();
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(
        l.as_ref(),
        p.as_mut(),
        Par::rayon(0),
    );
    faer::linalg::triangular_solve::solve_upper_triangular_in_place(
        l.transpose(),
        p.as_mut(),
        Par::rayon(0),
    );
    p
}

/// `Φ⁺ = R⁻¹ Qᵀ` from a Householder QR: the rank-deficient fallback of [`lstsq_operator`].
fn lstsq_operator_by_qr(basis: MatRef<'_, f64>) -> Mat<f64> {
    let qr = basis.qr();
    let mut p = qr.compute_thin_Q().transpose().to_owned();
    faer::linalg::triangular_solve::solve_upper_triangular_in_place(
        qr.thin_R(),
        p.as_mut(),
        Par::rayon(0),
    );
    p
}

/// `lstsq(Φ_i[:, :k], Φ_j[T, :k])` with the operator of [`lstsq_operator`].
pub(crate) fn lstsq_apply(
    operator: MatRef<'_, f64>,
    target: &Spectrum,
    map: &[u32],
) -> Result<Mat<f64>, FmapError> {
    let k = operator.nrows();
    let rhs = gather_rows(target.basis(k)?, map);
    let mut c = Mat::zeros(k, k);
    faer::linalg::matmul::matmul(&mut c, Accum::Replace, operator, &rhs, 1.0, Par::rayon(0));
    Ok(c)
}

/// `fit` = `lstsq_apply(operator, target, old)` turned into `lstsq_apply(operator, target, new)`
/// by a rank update over the vertices whose image changed: `C_f += Φ⁺[:, X] (Φ_j[new(X)] −
/// Φ_j[old(X)])`, 2k²|X| flops instead of 2nk². Equal up to rounding (a few ulps of `C_f`);
/// with more than half the vertices changed the full product is cheaper and is used.
pub(crate) fn lstsq_update(
    fit: &mut Mat<f64>,
    operator: MatRef<'_, f64>,
    target: &Spectrum,
    old: &[u32],
    new: &[u32],
) -> Result<(), FmapError> {
    let k = operator.nrows();
    let changed: Vec<usize> = (0..new.len()).filter(|&x| old[x] != new[x]).collect();
    if 2 * changed.len() > new.len() {
        *fit = lstsq_apply(operator, target, new)?;
        return Ok(());
    }
    let phi_j = target.basis(k)?;
    let p = Mat::from_fn(k, changed.len(), |a, c| operator[(a, changed[c])]);
    let delta = Mat::from_fn(changed.len(), k, |c, b| {
        let x = changed[c];
        phi_j[(new[x] as usize, b)] - phi_j[(old[x] as usize, b)]
    });
    faer::linalg::matmul::matmul(fit, Accum::Add, &p, &delta, 1.0, Par::rayon(0));
    Ok(())
}

/// `T(x) = argmin_y ‖Φ_j(y)[:k_j] Cᵀ − Φ_i(x)[:k_i]‖` for a `k_i × k_j` map `C`, optionally
/// restricted to the target vertices whose `allowed` entry is true.
pub fn fmap_to_pointmap(
    source: &Spectrum,
    target: &Spectrum,
    c: MatRef<'_, f64>,
    allowed: Option<&[bool]>,
) -> Result<Vec<u32>, FmapError> {
    fmap_to_pointmap_rows(source, target, c, None, allowed)
}

/// As [`fmap_to_pointmap`] for the source vertices `rows` only (all when `None`): one target
/// vertex per listed row, in order.
pub fn fmap_to_pointmap_rows(
    source: &Spectrum,
    target: &Spectrum,
    c: MatRef<'_, f64>,
    rows: Option<&[u32]>,
    allowed: Option<&[bool]>,
) -> Result<Vec<u32>, FmapError> {
    let ki = c.nrows();
    let basis = source.basis(ki)?;
    let subset;
    let queries = match rows {
        None => basis,
        Some(r) => {
            subset = gather_rows(basis, r);
            subset.as_ref()
        }
    };
    let targets = embedded_targets(source, target, c)?;
    Ok(match allowed {
        None => knn::nearest_neighbors(queries, targets.as_ref())?,
        Some(mask) => knn::nearest_neighbors_masked(queries, targets.as_ref(), mask)?
            .into_iter()
            .map(|n| n.index)
            .collect(),
    })
}

/// `area_j / area_i`, the factor that turns `Cᵀ` into the inverse of `C` for shapes of
/// different area.
///
/// The eigenfunctions are A-orthonormal, so they scale as `1/√area`, and a map with
/// `Φ_i C ≈ Φ_j[T]` is `C = √(area_i/area_j) C̃` with `C̃` the (near-orthogonal) map
/// between the unit-area shapes. The target's embedding in the source's coordinates is
/// `Φ_j C⁻¹ ≈ Φ_j C̃ᵀ / √(area_i/area_j) = (area_j/area_i) Φ_j Cᵀ`. Without the factor, two
/// poses normalised to one height (FAUST_r: 19 % apart in area) were compared at a wrong
/// scale of their embeddings, which biases every nearest neighbour; exactly 1 for shapes of
/// one area.
pub fn adjoint_scale(source: &Spectrum, target: &Spectrum) -> f64 {
    let (a, b) = (
        source.mass.iter().sum::<f64>(),
        target.mass.iter().sum::<f64>(),
    );
    if a > 0.0 && b > 0.0 && a.is_finite() && b.is_finite() {
        b / a
    } else {
        1.0
    }
}

/// The target vertices in the source's spectral coordinates, `(area_j/area_i) Φ_j[:, :k_j] Cᵀ`
/// (n_j × k_i; [`adjoint_scale`]).
fn embedded_targets(
    source: &Spectrum,
    target: &Spectrum,
    c: MatRef<'_, f64>,
) -> Result<Mat<f64>, FmapError> {
    let mut targets = Mat::zeros(0, 0);
    embed_targets_into(&mut targets, target, c, adjoint_scale(source, target))?;
    Ok(targets)
}

/// [`embedded_targets`] into `out`, whose storage is reused when its shape fits (a refinement
/// embeds the targets 16 times; fresh 20–40 MB buffers are zeroed pages from the kernel).
fn embed_targets_into(
    out: &mut Mat<f64>,
    target: &Spectrum,
    c: MatRef<'_, f64>,
    scale: f64,
) -> Result<(), FmapError> {
    let phi_j = target.basis(c.ncols())?;
    if out.nrows() != phi_j.nrows() || out.ncols() != c.nrows() {
        *out = Mat::zeros(phi_j.nrows(), c.nrows());
    }
    faer::linalg::matmul::matmul(
        out.as_mut(),
        Accum::Replace,
        phi_j,
        c.transpose(),
        scale,
        Par::rayon(0),
    );
    Ok(())
}

/// [`fmap_to_pointmap`] for a sequence of maps `C` between the same two shapes, in f32: the
/// nearest-neighbour search keeps bounds between calls ([`knn::MovingTargets`]), so that a
/// map that changed little costs little.
///
/// Single precision, because this is the refinements' hot loop and f32 halves both its
/// products and the bytes every distance reads: the queries are `Φ_i[:, :k]` rounded to f32
/// once, the targets `C Φ_jᵀ` are an f32 product (written transposed, so each target's
/// coordinates are contiguous, as the search reads them), and each answer is the exact
/// nearest neighbour among those f32 points (distances summed in f64). Against the f64
/// [`fmap_to_pointmap`], a vertex moves only where two targets are equally near to within
/// f32 rounding (≈ 1e-7 relative).
pub struct PointMapSearch {
    search: knn::MovingTargets<f32>,
    work: SearchWork,
    /// `(area_j/area_i) Φ_j[:, :k]ᵀ` in f32 (k × n_j; [`adjoint_scale`]).
    target_t: Mat<f32>,
    /// `C` of the last call in f32, zero-padded to k × k.
    c32: Mat<f32>,
    /// `C Φ_jᵀ` of the last call (k × n_j): column `y` is target `y` in the source's coordinates.
    embedded_t: Mat<f32>,
}

/// What a [`PointMapSearch`]'s calls cost in multiply-adds: a count, unlike time on a shared
/// machine, so two versions can be compared on one run each (the benchmark prints it).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SearchWork {
    pub calls: usize,
    /// Queries that went through the blocked GEMM (all of them on a first call).
    pub gemm_queries: usize,
    /// `Σ gemm queries × targets × k`.
    pub gemm_madds: f64,
    /// `Σ exact candidate distances × k` of the queries answered from bounds or checked
    /// against every target (a repeated search's few left-over queries).
    pub candidate_madds: f64,
}

impl SearchWork {
    pub fn add(&mut self, other: SearchWork) {
        self.calls += other.calls;
        self.gemm_queries += other.gemm_queries;
        self.gemm_madds += other.gemm_madds;
        self.candidate_madds += other.candidate_madds;
    }
}

/// `m` rounded to f32.
fn to_f32(m: MatRef<'_, f64>) -> Mat<f32> {
    by_columns(m.nrows(), m.ncols(), |j, mut out| {
        let column = m.col(j);
        for r in 0..column.nrows() {
            out[r] = column[r] as f32;
        }
    })
}

impl PointMapSearch {
    /// For `k × k` maps from `source` to `target` (their first `k` eigenfunctions).
    pub fn new(source: &Spectrum, target: &Spectrum, k: usize) -> Result<Self, FmapError> {
        Ok(PointMapSearch {
            search: knn::MovingTargets::new(to_f32(source.basis(k)?).as_ref())?,
            work: SearchWork::default(),
            target_t: {
                let scale = adjoint_scale(source, target);
                let phi_t = target.basis(k)?.transpose();
                if scale == 1.0 {
                    to_f32(phi_t)
                } else {
                    to_f32((phi_t.to_owned() * faer::Scale(scale)).as_ref())
                }
            },
            c32: Mat::zeros(k, k),
            embedded_t: Mat::zeros(k, target.n_vertices()),
        })
    }

    /// Takes over the large buffers of a search that is done with (see
    /// [`knn::MovingTargets::recycle`]); answers are unaffected.
    pub fn recycle(&mut self, old: PointMapSearch) {
        self.work.add(old.work);
        self.search.recycle(old.search);
    }

    /// The `k` of the maps.
    pub fn k(&self) -> usize {
        self.search.dim()
    }

    /// The point map of the square map `c`, `k' × k'` with `k' ≤ k`.
    ///
    /// A smaller map is zero-padded to `k × k`, which finds the same nearest targets as a
    /// search of its own width: the padded coordinates of every target are 0, so each
    /// distance of a query gains the same `Σ_{a ≥ k'} q_a²`, and the rounded sum is monotone
    /// in the first `k'` terms (a target can only tie with the nearest one where their
    /// distances agree to the sum's last bit). Algorithm 1 uses this to keep one search, and
    /// its bounds, across the wavelet rounds and the blend when k* is close to k.
    pub fn point_map(&mut self, c: MatRef<'_, f64>) -> Result<Vec<u32>, FmapError> {
        let k = self.k();
        let small = c.nrows();
        if c.ncols() != small || small > k {
            return Err(FmapError::Parameter {
                name: "fmap shape",
                value: format!("{} × {}", c.nrows(), c.ncols()),
                expected:
                    "a square map no larger than the k × k this point-map search was made for",
            });
        }
        for b in 0..k {
            for a in 0..k {
                self.c32[(a, b)] = if a < small && b < small {
                    c[(a, b)] as f32
                } else {
                    0.0
                };
            }
        }
        faer::linalg::matmul::matmul(
            self.embedded_t.as_mut(),
            Accum::Replace,
            self.c32.as_ref(),
            self.target_t.as_ref(),
            1.0f32,
            Par::rayon(0),
        );
        let found = self.search.search(self.embedded_t.transpose())?;
        let stats = self.search.stats();
        let k = k as f64;
        self.work.add(SearchWork {
            calls: 1,
            gemm_queries: stats.gemm_queries,
            gemm_madds: stats.gemm_queries as f64 * self.embedded_t.ncols() as f64 * k,
            candidate_madds: stats.candidates as f64 * k,
        });
        Ok(found.into_iter().map(|nb| nb.index).collect())
    }

    /// What all calls so far cost.
    pub fn work(&self) -> SearchWork {
        self.work
    }

    /// What the last search did.
    pub fn stats(&self) -> knn::MovingStats {
        self.search.stats()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::SplitMix64;

    /// The explicit operator solves the same least-squares problems as the QR solve.
    #[test]
    fn lstsq_operator_matches_the_qr_solve() {
        let mut rng = SplitMix64::new(3);
        let (n, k) = (300, 40);
        let vectors = Mat::from_fn(n, k, |_, _| rng.uniform() - 0.5);
        let values: Vec<f64> = (0..k).map(|i| i as f64).collect();
        let mass = vec![1.0; n];
        let spectrum = Spectrum {
            values: &values,
            vectors: vectors.as_ref(),
            mass: &mass,
        };
        let map: Vec<u32> = (0..n as u32).map(|i| (i * 7 + 3) % n as u32).collect();
        let by_qr = pointmap_to_fmap_lstsq(&spectrum, &spectrum, &map, k).unwrap();
        let op = lstsq_operator(spectrum.basis(k).unwrap());
        let by_op = lstsq_apply(op.as_ref(), &spectrum, &map).unwrap();
        let diff = (&by_qr - &by_op).norm_max();
        assert!(diff < 1e-12 * by_qr.norm_max().max(1.0), "{diff}");
        // And it is the least-squares solution: the residual is orthogonal to the basis.
        let rhs = gather_rows(spectrum.basis(k).unwrap(), &map);
        let residual = &rhs - spectrum.basis(k).unwrap() * &by_op;
        let normal = spectrum.basis(k).unwrap().transpose() * &residual;
        assert!(normal.norm_max() < 1e-10, "{}", normal.norm_max());
        // The rank update from another map gives the fresh solve, for few and for many changes.
        for changes in [5, 200] {
            let mut other = map.clone();
            for i in 0..changes {
                other[(i * 13) % n] = ((i * 29 + 1) % n) as u32;
            }
            let mut fit = by_op.clone();
            lstsq_update(&mut fit, op.as_ref(), &spectrum, &map, &other).unwrap();
            let fresh = lstsq_apply(op.as_ref(), &spectrum, &other).unwrap();
            let diff = (&fit - &fresh).norm_max();
            assert!(
                diff < 1e-12 * fresh.norm_max().max(1.0),
                "{changes}: {diff}"
            );
        }
    }

    /// The f32 repeated search against the f64 one-off conversion: the same vertex wherever
    /// the nearest target is nearer than the runner-up by more than f32 rounding, and
    /// otherwise an equally near one; and a repeated call answers as a fresh search does.
    #[test]
    fn repeated_f32_point_maps_agree_with_the_f64_conversion() {
        let mut rng = SplitMix64::new(21);
        let (n, k) = (900, 60);
        // The target: the source's vertices shuffled and jittered.
        let pair =
            super::super::test_spectra::SpectrumPair::new(&mut rng, (n, k), 1.0, 0.05, |i| {
                (i * 379 + 11) % n
            });
        let (source, target) = (pair.source(), pair.target());
        let source_vectors = &pair.source_vectors;
        let mut search = PointMapSearch::new(&source, &target, k).unwrap();
        let mut c = Mat::<f64>::identity(k, k);
        for round in 0..4 {
            let fast = search.point_map(c.as_ref()).unwrap();
            let exact = fmap_to_pointmap(&source, &target, c.as_ref(), None).unwrap();
            let embedded = embedded_targets(&source, &target, c.as_ref()).unwrap();
            let dist = |x: usize, y: u32| -> f64 {
                (0..k)
                    .map(|a| (source_vectors[(x, a)] - embedded[(y as usize, a)]).powi(2))
                    .sum()
            };
            let mut differ = 0;
            for x in 0..n {
                if fast[x] != exact[x] {
                    differ += 1;
                    let (f, e) = (dist(x, fast[x]), dist(x, exact[x]));
                    assert!(
                        (f - e).abs() <= 1e-5 * e,
                        "round {round} vertex {x}: {f} vs {e}"
                    );
                }
            }
            assert!(differ <= n / 100, "round {round}: {differ} of {n} differ");
            let mut fresh = PointMapSearch::new(&source, &target, k).unwrap();
            assert_eq!(fresh.point_map(c.as_ref()).unwrap(), fast, "round {round}");
            // A small change of the map, as between refinement rounds.
            c = Mat::from_fn(k, k, |a, b| c[(a, b)] + 0.01 * (rng.uniform() - 0.5));
        }
        assert!(matches!(
            search.point_map(Mat::<f64>::zeros(k, k - 1).as_ref()),
            Err(FmapError::Parameter { .. })
        ));
    }
}
