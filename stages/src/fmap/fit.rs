//! The descriptor-preserving functional map fit with Laplacian commutativity (Ovsjanikov et al.
//! 2012; pyFM's `FunctionalMapping.fit` without its orientation term): an initial map that
//! needs no extrinsic descriptor, for remeshed shapes where SHOT fails.
//!
//! With descriptors F on both shapes, coefficients `A_i = Φ_iᵀ M_i F_i`, `A_j = Φ_jᵀ M_j F_j`,
//! the map satisfies `A_i ≈ C A_j` and commutes with the Laplacians, `Λ_i C ≈ C Λ_j`. The energy
//! `‖C A_j − A_i‖² + μ ‖Λ_i C − C Λ_j‖²` separates over the rows of C, each a k × k linear
//! system `(A_j A_jᵀ + μ D_r) c_r = A_j a_r`, `D_r = diag((λ^i_r − λ^j_b)²)` (normalised as
//! pyFM does), solved exactly.

use super::convert::{fmap_to_pointmap, Spectrum};
use super::descriptors::wave_kernel_signature;
use super::FmapError;
use crate::stage::Stage;
use faer::{Accum, Mat, Par};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DescriptorFitParams {
    /// Size of the fitted map.
    pub k: usize,
    /// Eigenpairs used to compute the descriptors.
    pub descriptor_k: usize,
    /// Number of WKS energies.
    pub n_descriptors: usize,
    /// Weight of Laplacian commutativity.
    pub laplacian_weight: f64,
}

impl Default for DescriptorFitParams {
    fn default() -> Self {
        DescriptorFitParams {
            k: 30,
            descriptor_k: 100,
            n_descriptors: 100,
            laplacian_weight: 1e-2,
        }
    }
}

pub struct DescriptorFit;

impl Stage for DescriptorFit {
    const NAME: &'static str = "descriptor_fit";
    const VERSION: u32 = 1;
    type Params = DescriptorFitParams;
}

fn coefficients(s: &Spectrum, f: &Mat<f64>, k: usize) -> Result<Mat<f64>, FmapError> {
    let phi = s.basis(k)?;
    let weighted = Mat::from_fn(f.nrows(), f.ncols(), |r, c| f[(r, c)] * s.mass[r]);
    let mut a = Mat::zeros(k, f.ncols());
    faer::linalg::matmul::matmul(
        &mut a,
        Accum::Replace,
        phi.transpose(),
        &weighted,
        1.0,
        Par::rayon(0),
    );
    Ok(a)
}

/// Fits the `k × k` map and returns it with the point map it induces.
pub fn descriptor_fit(
    source: &Spectrum,
    target: &Spectrum,
    params: &DescriptorFitParams,
) -> Result<(Mat<f64>, Vec<u32>), FmapError> {
    let k = params.k;
    source.basis(k.max(params.descriptor_k.min(source.k())))?;
    target.basis(k.max(params.descriptor_k.min(target.k())))?;
    let fi = wave_kernel_signature(source, params.descriptor_k, params.n_descriptors);
    let fj = wave_kernel_signature(target, params.descriptor_k, params.n_descriptors);
    let ai = coefficients(source, &fi, k)?;
    let aj = coefficients(target, &fj, k)?;
    let mut gram = Mat::zeros(k, k);
    faer::linalg::matmul::matmul(
        &mut gram,
        Accum::Replace,
        &aj,
        aj.transpose(),
        1.0,
        Par::Seq,
    );
    // pyFM scales the squared eigenvalue differences to unit norm, so μ is scale free.
    let mut sq = Mat::from_fn(k, k, |r, b| (source.values[r] - target.values[b]).powi(2));
    let norm = sq.norm_l2();
    if norm > 0.0 {
        sq = Mat::from_fn(k, k, |r, b| sq[(r, b)] / norm);
    }
    let mut c = Mat::zeros(k, k);
    for r in 0..k {
        let system = Mat::from_fn(k, k, |a, b| {
            gram[(a, b)]
                + if a == b {
                    params.laplacian_weight * sq[(r, a)]
                } else {
                    0.0
                }
        });
        let mut rhs = Mat::zeros(k, 1);
        faer::linalg::matmul::matmul(
            &mut rhs,
            Accum::Replace,
            &aj,
            ai.subrows(r, 1).transpose(),
            1.0,
            Par::Seq,
        );
        let lu = system.partial_piv_lu();
        use faer::linalg::solvers::Solve;
        lu.solve_in_place(rhs.as_mut());
        for b in 0..k {
            c[(r, b)] = rhs[(b, 0)];
        }
    }
    let map = fmap_to_pointmap(source, target, c.as_ref(), None)?;
    Ok((c, map))
}
