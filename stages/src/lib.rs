//! The numerical stages of cycomatch: pure functions from typed inputs to typed outputs.
//!
//! This crate knows nothing of files or caches: the `cycomatch` crate loads meshes, derives
//! cache keys and stores what these functions return.

pub mod cycles;
pub mod eigen;
pub mod eval;
pub mod fmap;
pub mod geodesic;
pub mod knn;
pub mod laplacian;
pub mod mesh;
pub mod primitives;
pub mod shot;
pub mod stage;
pub mod synth;
pub mod topology;

pub use eigen::{eigenbasis, EigenParams, Eigenbasis, EigenbasisStage};
pub use laplacian::cotangent_laplacian;
pub use mesh::{Mesh, MeshError};
pub use stage::Stage;
