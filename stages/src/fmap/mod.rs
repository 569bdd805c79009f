//! Functional maps: conversions, Algorithm 1 (landmarks, dimension, wavelet reconstruction)
//! and ZoomOut.
//!
//! # Convention (docs/algorithm.md, the ZoomOut convention)
//!
//! For a directed edge i → j with a point map `T` (one vertex of S_j per vertex of S_i), the
//! functional map `C_ij` is `k_i × k_j` with `Φ_i C_ij ≈ Φ_j[T, :]`: it pulls S_j's spectral
//! coefficients back to S_i's. The point map is recovered from a map by nearest neighbours:
//! `T(x) = argmin_y ‖Φ_j(y) C_ijᵀ − Φ_i(x)‖`, exact for an orthogonal `C` and a perfect map.
//!
//! | piece | file |
//! |---|---|
//! | spectral views, the two conversions, repeated point maps (`PointMapSearch`) | `convert.rs` |
//! | local mapping distortion (both variants) | `lmd.rs` |
//! | landmark Procrustes map, dimension extraction | `landmarks.rs` |
//! | Meyer filter bank, wavelet (MWP) reconstruction | `mwp.rs` |
//! | Algorithm 1 | `algorithm1.rs` |
//! | Algorithm 1 from several initial maps, the least distorted result kept | `multistart.rs` |
//! | SVD and Cholesky with a thread-count-independent result | `dense.rs` |
//! | ZoomOut (Melzi et al. 2019) | `zoomout.rs` |
//! | large shapes: the basis at the samples, the final map extended to every vertex | `sampled.rs` |
//! | WKS / HKS descriptors | `descriptors.rs` |
//! | the orientation operator `g ↦ ⟨n × ∇f, ∇g⟩` on the eigenbasis | `orientation.rs` |
//! | a point map's orientation agreement (does it mirror triangles?) | `orientation_agreement.rs` |
//! | the descriptor fit with the orientation term; its quadratic energy, solved exactly; its weights | `fit.rs`, `fit_energy.rs`, `fit_weights.rs` |

pub mod algorithm1;
pub mod convert;
pub mod dense;
pub mod descriptors;
pub mod fit;
pub mod fit_energy;
pub mod fit_weights;
pub mod initial;
pub mod landmarks;
pub mod lmd;
pub mod multistart;
pub mod mwp;
pub mod orientation;
pub mod orientation_agreement;
pub mod sampled;
#[cfg(test)]
mod test_spectra;
pub mod zoomout;

pub use algorithm1::{refine, Algorithm1Params, RefineReport};
pub use convert::{fmap_to_pointmap, pointmap_to_fmap, pointmap_to_fmap_lstsq, Spectrum};
pub use fit::{descriptor_fit, DescriptorFitParams, FitShape, Orientation};
pub use lmd::{DistanceMatrix, LmdVariant};
pub use zoomout::{zoomout, ZoomOutParams};

use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum FmapError {
    #[error("the eigenbasis has {available} functions but {requested} are needed: compute more eigenpairs (eigenbasis.k) or lower the parameter")]
    TooFewEigenfunctions { requested: usize, available: usize },
    #[error("the point map has {got} entries but the source has {expected} vertices")]
    MapLength { expected: usize, got: usize },
    #[error("the point map sends a vertex to {index}, but the target has only {n} vertices")]
    MapIndex { index: u32, n: usize },
    #[error("the distance matrix has {got} entries, but {n} vertices need {n} × {n}")]
    DistanceMatrix { n: usize, got: usize },
    #[error("invalid parameter {name} = {value}: {expected}")]
    Parameter {
        name: &'static str,
        value: String,
        expected: &'static str,
    },
    #[error("nearest-neighbour search failed: {0}")]
    Knn(#[from] crate::knn::KnnError),
    #[error("singular value decomposition failed to converge")]
    Svd,
}
