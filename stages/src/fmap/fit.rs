//! The descriptor fit: an initial functional map from intrinsic descriptors, Laplacian and
//! descriptor commutativity, and the orientation term that tells a map from its mirror image
//! (Ovsjanikov et al. 2012; Nogneng & Ovsjanikov 2017; Ren et al. 2018 — the energy of pyFM's
//! `FunctionalMapping.fit`). It needs no extrinsic descriptor, so it survives remeshing where
//! SHOT nearest neighbours break down.
//!
//! Per shape, with the WKS descriptors `F` (every `descriptor_step`-th of `n_descriptors`
//! energies) and the first `k` eigenfunctions Φ:
//! * descriptor coefficients `A = Φᵀ M F`;
//! * for every descriptor f, its multiplication operator `Φᵀ M diag(f) Φ` and its orientation
//!   operator `Φᵀ W_f Φ` (`orientation.rs`).
//!
//! The energy (`fit_energy.rs`) is a convex quadratic in C and is minimised exactly.
//!
//! # Scale
//!
//! Everything is computed as if each shape had unit area (as pyFM's area-normalised meshes
//! are): with `Φ̃ = √area Φ` the unit-area basis, eigenvalues become `λ·area`, multiplication
//! operators scale by `√area` and orientation operators by `area^{3/2}`; descriptor
//! coefficients are already scale free. The fitted unit-area map `C̃` is returned in the raw
//! bases' convention, `C = √(area_i / area_j) C̃`.
//!
//! # Weights
//!
//! Each weight is relative to its term's expected value at a random orthogonal map, and the
//! Laplacian term uses the bounded resolvent mask by default (`fit_weights.rs`), so the
//! weights mean the same for every pair of shapes and every `k`.

use super::convert::{fmap_to_pointmap, Spectrum};
use super::descriptors::wave_kernel_signature;
use super::fit_energy::{FitProblem, OperatorPair};
pub use super::fit_weights::LaplacianMask;
use super::fit_weights::{laplacian_mask, term_scales};
use super::orientation::projected_orientation_operators;
use super::FmapError;
use crate::mesh::Mesh;
use crate::stage::Stage;
use faer::{Accum, Mat, MatRef, Par};
use serde::{Deserialize, Serialize};

/// Which maps the orientation term favours.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Orientation {
    /// Orientation-preserving maps (the usual case: the shapes are not mirror images).
    #[default]
    Preserving,
    /// Orientation-reversing maps (matching a shape to a mirror image).
    Reversing,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DescriptorFitParams {
    /// Size of the fitted map (eigenfunctions per shape; at most the eigenbasis's size, like
    /// `descriptor_k` and `upsample_to`, so that a small eigenbasis gives a smaller fit rather
    /// than an error).
    pub k: usize,
    /// Eigenpairs used to compute the descriptors (at most the eigenbasis's size).
    pub descriptor_k: usize,
    /// Number of WKS energies computed.
    pub n_descriptors: usize,
    /// Every `descriptor_step`-th descriptor is used (pyFM's `subsample_step`).
    pub descriptor_step: usize,
    /// Weight of descriptor preservation `‖C A_j − A_i‖²`.
    pub descriptor_weight: f64,
    /// Weight of Laplacian commutativity.
    pub laplacian_weight: f64,
    /// Weight of descriptor (multiplication operator) commutativity.
    pub commutativity_weight: f64,
    /// Weight of the orientation term (0 turns it off).
    pub orientation_weight: f64,
    pub orientation: Orientation,
    /// The Laplacian commutativity mask (`fit_weights.rs`).
    pub laplacian_mask: LaplacianMask,
    /// The resolvent mask's exponent γ in (0, 1]: larger is a stronger isometry prior.
    pub resolvent_gamma: f64,
    /// Spectral upsampling of the fitted map (ZoomOut from the map itself, as pyFM's
    /// `zoomout_refine`): to this size, in steps of `upsample_step`. `k` (or less) turns it off.
    pub upsample_to: usize,
    pub upsample_step: usize,
}

impl Default for DescriptorFitParams {
    fn default() -> Self {
        // pyFM's standard pipeline (pyfmaps 1.3): preprocess(n_descr=100, descr_type='WKS',
        // subsample_step=5; WKS from 128 eigenpairs), fit(K=30, w_descr=1, w_lap=1e-1,
        // w_dcomm=1, w_orient=1; resolvent mask, γ = 0.5).
        DescriptorFitParams {
            k: 30,
            descriptor_k: 128,
            n_descriptors: 100,
            descriptor_step: 5,
            descriptor_weight: 1.0,
            laplacian_weight: 0.1,
            commutativity_weight: 1.0,
            orientation_weight: 1.0,
            orientation: Orientation::Preserving,
            laplacian_mask: LaplacianMask::Resolvent,
            resolvent_gamma: 0.5,
            upsample_to: 110,
            upsample_step: 5,
        }
    }
}

pub struct DescriptorFit;

/// Version 3: the point map (and the ZoomOut upsampling) by the scale-aware extraction
/// (`convert::adjoint_scale`).
impl Stage for DescriptorFit {
    const NAME: &'static str = "descriptor_fit";
    const VERSION: u32 = 3;
    type Params = DescriptorFitParams;
}

/// A shape as the fit sees it: its eigenbasis and the mesh it was computed on (the orientation
/// operators need the faces and their winding).
pub struct FitShape<'a> {
    pub spectrum: Spectrum<'a>,
    pub mesh: &'a Mesh,
}

/// The projected terms of one shape, in the unit-area frame.
struct ShapeTerms {
    descriptors: Mat<f64>,
    multiplication: Vec<Mat<f64>>,
    orientation: Vec<Mat<f64>>,
    values: Vec<f64>,
    area: f64,
    constant_sign: f64,
}

fn product(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    let mut out = Mat::zeros(a.nrows(), b.ncols());
    faer::linalg::matmul::matmul(&mut out, Accum::Replace, a, b, 1.0, Par::Seq);
    out
}

fn check(params: &DescriptorFitParams) -> Result<(), FmapError> {
    let bad = |name, value: String, expected| {
        Err(FmapError::Parameter {
            name,
            value,
            expected,
        })
    };
    if params.k < 2 {
        return bad("descriptor_fit.k", params.k.to_string(), "at least 2");
    }
    if params.descriptor_k < 3 {
        return bad(
            "descriptor_fit.descriptor_k",
            params.descriptor_k.to_string(),
            "at least 3 (the WKS needs two non-zero eigenvalues)",
        );
    }
    if params.n_descriptors == 0 || params.descriptor_step == 0 {
        return bad(
            "descriptor_fit.n_descriptors / descriptor_step",
            format!("{} / {}", params.n_descriptors, params.descriptor_step),
            "both at least 1",
        );
    }
    for (name, w) in [
        ("descriptor_fit.descriptor_weight", params.descriptor_weight),
        ("descriptor_fit.laplacian_weight", params.laplacian_weight),
        (
            "descriptor_fit.commutativity_weight",
            params.commutativity_weight,
        ),
        (
            "descriptor_fit.orientation_weight",
            params.orientation_weight,
        ),
        ("descriptor_fit.resolvent_gamma", params.resolvent_gamma),
    ] {
        if !(w.is_finite() && w >= 0.0) {
            return bad(name, w.to_string(), "a finite number >= 0");
        }
    }
    if params.resolvent_gamma == 0.0 || params.resolvent_gamma > 1.0 {
        return bad(
            "descriptor_fit.resolvent_gamma",
            params.resolvent_gamma.to_string(),
            "in (0, 1]",
        );
    }
    if params.descriptor_weight == 0.0 {
        return bad(
            "descriptor_fit.descriptor_weight",
            "0".into(),
            "greater than 0 (without descriptors the fit has no data)",
        );
    }
    Ok(())
}

fn shape_terms(
    shape: &FitShape,
    params: &DescriptorFitParams,
    reversing: bool,
) -> Result<ShapeTerms, FmapError> {
    let s = &shape.spectrum;
    if shape.mesh.n_vertices() != s.n_vertices() {
        return Err(FmapError::MapLength {
            expected: shape.mesh.n_vertices(),
            got: s.n_vertices(),
        });
    }
    let k = params.k;
    let phi = s.basis(k)?;
    let f = wave_kernel_signature(
        s,
        params.descriptor_k,
        params.n_descriptors,
        params.descriptor_step,
    );
    let area: f64 = s.mass.iter().sum();
    let mphi = Mat::from_fn(phi.nrows(), k, |r, c| s.mass[r] * phi[(r, c)]);
    let descriptors = product(mphi.transpose(), f.as_ref());
    let multiplication = if params.commutativity_weight > 0.0 {
        (0..f.ncols())
            .map(|t| {
                let scaled = Mat::from_fn(phi.nrows(), k, |r, c| f[(r, t)] * phi[(r, c)]);
                product(mphi.transpose(), scaled.as_ref()) * faer::Scale(area.sqrt())
            })
            .collect()
    } else {
        Vec::new()
    };
    let orientation = if params.orientation_weight > 0.0 {
        projected_orientation_operators(shape.mesh, phi, f.as_ref(), reversing)
            .into_iter()
            .map(|o| o * faer::Scale(area.powf(1.5)))
            .collect()
    } else {
        Vec::new()
    };
    let constant: f64 = (0..phi.nrows()).map(|r| s.mass[r] * phi[(r, 0)]).sum();
    Ok(ShapeTerms {
        descriptors,
        multiplication,
        orientation,
        values: s.values[..k].iter().map(|l| l * area).collect(),
        area,
        constant_sign: if constant < 0.0 { -1.0 } else { 1.0 },
    })
}

fn pairs(source: &[Mat<f64>], target: &[Mat<f64>], weight: f64) -> Vec<OperatorPair> {
    source
        .iter()
        .zip(target)
        .map(|(q, p)| OperatorPair {
            source: q.clone(),
            target: p.clone(),
            weight,
        })
        .collect()
}

/// The fit's problem in the unit-area frame, and the factor `√(area_i / area_j)` back to the
/// raw bases.
fn problem(
    source: &FitShape,
    target: &FitShape,
    params: &DescriptorFitParams,
) -> Result<(FitProblem, f64), FmapError> {
    check(params)?;
    let available = source.spectrum.k().min(target.spectrum.k());
    let clipped = DescriptorFitParams {
        k: params.k.min(available),
        ..params.clone()
    };
    let params = &clipped;
    let (ti, tj) = rayon::join(
        || shape_terms(source, params, false),
        || shape_terms(target, params, params.orientation == Orientation::Reversing),
    );
    let (ti, tj) = (ti?, tj?);
    let k = params.k;
    let mask = laplacian_mask(
        &ti.values,
        &tj.values,
        params.laplacian_mask,
        params.resolvent_gamma,
    );
    let multiplication: Vec<(&Mat<f64>, &Mat<f64>)> =
        ti.multiplication.iter().zip(&tj.multiplication).collect();
    let orientation: Vec<(&Mat<f64>, &Mat<f64>)> =
        ti.orientation.iter().zip(&tj.orientation).collect();
    let scales = term_scales(
        ti.descriptors.as_ref(),
        tj.descriptors.as_ref(),
        mask.as_ref(),
        &multiplication,
        &orientation,
    );
    let mut first_column = vec![0.0; k];
    first_column[0] = ti.constant_sign * tj.constant_sign;
    let mut operators = pairs(
        &ti.multiplication,
        &tj.multiplication,
        params.commutativity_weight / scales.commutativity,
    );
    operators.extend(pairs(
        &ti.orientation,
        &tj.orientation,
        params.orientation_weight / scales.orientation,
    ));
    let p = FitProblem {
        source_descriptors: ti.descriptors,
        target_descriptors: tj.descriptors,
        descriptor_weight: params.descriptor_weight / scales.descriptors,
        eigenvalue_gaps: mask,
        laplacian_weight: params.laplacian_weight / scales.mask,
        operators,
        first_column,
    };
    Ok((p, (ti.area / tj.area).sqrt()))
}

/// The fitted `k × k` map alone (raw bases' convention), before any upsampling or point map:
/// what a large shape's pair fits on the full meshes and then upsamples on its samples
/// (`sampled.rs`).
pub fn fitted_map(
    source: &FitShape,
    target: &FitShape,
    params: &DescriptorFitParams,
) -> Result<Mat<f64>, FmapError> {
    let (p, to_raw) = problem(source, target, params)?;
    let unit = p.solve().ok_or(FmapError::Parameter {
        name: "descriptor_fit",
        value: format!("{params:?}"),
        expected: "weights that make the fit's system positive definite (raise laplacian_weight)",
    })?;
    Ok(unit * faer::Scale(to_raw))
}

/// Fits the `k × k` map (raw bases' convention, see `fmap`), upsamples it to `upsample_to`
/// when that is larger, and returns the map with the point map it induces.
pub fn descriptor_fit(
    source: &FitShape,
    target: &FitShape,
    params: &DescriptorFitParams,
) -> Result<(Mat<f64>, Vec<u32>), FmapError> {
    let c = fitted_map(source, target, params)?;
    let upsample_to = params
        .upsample_to
        .min(source.spectrum.k())
        .min(target.spectrum.k());
    if upsample_to > c.nrows() {
        return super::zoomout::upsample(
            &source.spectrum,
            &target.spectrum,
            c,
            upsample_to,
            params.upsample_step,
        );
    }
    let map = fmap_to_pointmap(&source.spectrum, &target.spectrum, c.as_ref(), None)?;
    Ok((c, map))
}

#[cfg(test)]
#[path = "fit_tests.rs"]
mod tests;
