//! Point maps ↔ functional maps.

use super::FmapError;
use crate::knn;
use faer::{Accum, Mat, MatRef, Par};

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
    Mat::from_fn(map.len(), m.ncols(), |r, c| m[(map[r] as usize, c)])
}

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

/// `C = argmin ‖Φ_i[:, :k] C − Φ_j[T, :k]‖_F` by Householder QR (ALGORITHM.md §9's `lstsq`).
pub fn pointmap_to_fmap_lstsq(
    source: &Spectrum,
    target: &Spectrum,
    map: &[u32],
    k: usize,
) -> Result<Mat<f64>, FmapError> {
    check_map(map, source.n_vertices(), target.n_vertices())?;
    let qr = source.basis(k)?.qr();
    lstsq_with(&qr, target, map, k)
}

/// Least squares against a prefactored `Φ_i[:, :k]` (Algorithm 1 solves 7 times per QR).
pub(crate) fn lstsq_with(
    qr: &faer::linalg::solvers::Qr<f64>,
    target: &Spectrum,
    map: &[u32],
    k: usize,
) -> Result<Mat<f64>, FmapError> {
    use faer::linalg::solvers::SolveLstsq;
    let mut rhs = gather_rows(target.basis(k)?, map);
    qr.solve_lstsq_in_place(rhs.as_mut());
    Ok(rhs.subrows(0, k).to_owned())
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
    let (ki, kj) = (c.nrows(), c.ncols());
    let basis = source.basis(ki)?;
    let subset;
    let queries = match rows {
        None => basis,
        Some(r) => {
            subset = gather_rows(basis, r);
            subset.as_ref()
        }
    };
    let phi_j = target.basis(kj)?;
    let mut targets = Mat::zeros(phi_j.nrows(), ki);
    faer::linalg::matmul::matmul(
        &mut targets,
        Accum::Replace,
        phi_j,
        c.transpose(),
        1.0,
        Par::rayon(0),
    );
    Ok(match allowed {
        None => knn::nearest_neighbors(queries, targets.as_ref())?,
        Some(mask) => knn::nearest_neighbors_masked(queries, targets.as_ref(), mask)?
            .into_iter()
            .map(|n| n.index)
            .collect(),
    })
}
