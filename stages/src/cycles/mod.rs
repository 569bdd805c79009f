//! The collection stages (docs/algorithm.md §11–15): the shape graph, the cycle-consistency basis,
//! the cycle weights, importance sampling and the consistency refinement of Eq. 12.
//!
//! # Convention
//!
//! For a directed edge i → j, `C_ij` is `k × k` with `Φ_i C_ij ≈ Φ_j[T_ij, :]` (see
//! `fmap`). Maps compose left to right along a path: `Φ_i C_ij C_jl ≈ Φ_l[T_jl[T_ij], :]`, so the
//! cycle `(i1 → i2 → … → im → i1)` has the product `C_{i1 i2} C_{i2 i3} ⋯ C_{im i1}`, which is
//! `≈ I` for a consistent collection.
//!
//! | piece | file |
//! |---|---|
//! | directed shape graph, complete / edge list / k-nearest, shape-DNA distance | `graph.rs` |
//! | cycle basis (Guibas, Huang & Liang 2019): C_sup, C_min, orientation | `basis.rs` |
//! | cycle weights (Eq. 9 as coded), first-order solver with a certificate | `weights.rs` |
//! | importance sampling (Eqs. 10–11) | `sampling.rs` |
//! | consistency refinement (Eq. 12), L-BFGS with Armijo backtracking | `refine.rs` |
//! | the same on the unit-area maps, for shapes of different areas | `area_frame.rs` |
//! | functional cycle residual for logging | `residual.rs` |
//! | consistent latent bases, consistent point maps (Huang et al. 2020) | `latent.rs` |
//! | Consistent ZoomOut (Huang et al. 2020) | `consistent_zoomout.rs` |
//!
//! Each step is a pure function with typed parameters; the marker types at the bottom of this
//! file give the pipeline their cache identities.

pub mod area_frame;
pub mod basis;
pub mod consistent_zoomout;
pub mod graph;
pub mod latent;
mod latent_blocks;
pub mod latent_lobpcg;
pub mod latent_precond;
pub mod refine;
pub mod repair;
pub mod repair_vote;
pub mod residual;
pub mod sampling;
pub mod weights;

#[cfg(test)]
mod latent_lobpcg_tests;
#[cfg(test)]
mod latent_tests;
#[cfg(test)]
mod tests;

pub use area_frame::{edge_scales, refine_consistency_at_unit_area};
pub use basis::{cycle_basis, orient, Cycle, CycleBasis, WeightedCycle};
pub use consistent_zoomout::{
    consistent_zoomout, farthest_point_sample, ConsistentZoomOutParams, ConsistentZoomOutReport,
    ConsistentZoomOutStage,
};
pub use graph::{shape_dna_distance, GraphKind, GraphParams, ShapeGraph};
pub use latent::{
    consistent_pointmaps, latent_bases, latent_bases_with, latent_embeddings, latent_maps,
    latent_pointmaps, LatentBases, LatentSolver, DENSE_MAX_NK,
};
pub use latent_lobpcg::{IterativeParams, OBJECTIVE_TOLERANCE};
pub use latent_precond::PreconditionerKind;
pub use refine::{
    refine_consistency, ConsistencyParams, ConsistencyReport, PointMapExtraction, RepairRule,
};
pub use repair::{repair_pointmaps, EdgeMaps, RepairReport};
pub use repair_vote::{vote_pointmaps, VoteInput};
pub use residual::cycle_residuals;
pub use sampling::{default_target, sample, SampledCycles, SamplingParams, CYCLES_PER_DIMENSION};
pub use weights::{cycle_weights, WeightParams, Weights};

use serde::{Deserialize, Serialize};
use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum CyclesError {
    #[error("invalid parameter {name} = {value}: {expected}")]
    Parameter {
        name: &'static str,
        value: String,
        expected: &'static str,
    },
    #[error("the shape graph needs at least {needed} vertices, got {n}")]
    TooFewVertices { n: usize, needed: usize },
    #[error("edge ({i}, {j}) names a vertex outside 0..{n}")]
    VertexOutOfRange { i: usize, j: usize, n: usize },
    #[error("edge ({i}, {i}) is a self-loop: a shape is not matched to itself in the graph")]
    SelfLoop { i: usize },
    #[error("edge ({i}, {j}) is listed more than once")]
    DuplicateEdge { i: usize, j: usize },
    #[error("the shape graph is not connected: {components} components (vertex {unreached} is not reachable from vertex 0); add edges or raise graph.k")]
    Disconnected { components: usize, unreached: usize },
    #[error("the distance matrix has {got} entries, but {n} shapes need {n} × {n}")]
    DistanceMatrix { n: usize, got: usize },
    #[error("distance ({i}, {j}) = {value} is not a finite non-negative number")]
    BadDistance { i: usize, j: usize, value: f64 },
    #[error("{which} has {got} eigenvalues after the zero modes, but shape_dna_count = {needed} are needed: compute more eigenpairs or lower shape_dna_count")]
    TooFewEigenvalues {
        which: &'static str,
        got: usize,
        needed: usize,
    },
    #[error("cycle {cycle:?} can be traversed in neither direction: the directed graph lacks one of its edges in each")]
    NoOrientation { cycle: Vec<usize> },
    #[error("cycle {cycle:?} uses the directed edge ({i}, {j}), which is not in the graph")]
    MissingEdge {
        cycle: Vec<usize>,
        i: usize,
        j: usize,
    },
    #[error("{what}: expected {expected} entries, got {got}")]
    Length {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("map {edge} is {rows} × {cols}; it must be square")]
    MapShape {
        edge: usize,
        rows: usize,
        cols: usize,
    },
    #[error("map {edge} has a non-finite entry")]
    NonFiniteMap { edge: usize },
    #[error("cycle weight {index} = {value} is not finite and non-negative")]
    BadWeight { index: usize, value: f64 },
    #[error(
        "the cycles do not span the cycle space: rank {rank}, expected |E| − |V| + 1 = {expected}"
    )]
    Rank { rank: usize, expected: usize },
    #[error("symmetric eigendecomposition failed to converge")]
    Eigen,
    #[error("the iterative latent-basis eigensolver did not converge in {iterations} iterations: relative residual {residual:e} > tolerance {tolerance:e}")]
    LatentNotConverged {
        iterations: usize,
        residual: f64,
        tolerance: f64,
    },
    #[error(transparent)]
    Fmap(#[from] crate::fmap::FmapError),
    #[error("nearest-neighbour search: {0}")]
    Knn(#[from] crate::knn::KnnError),
}

/// What the `cycle_weights` stage reads of `[cycles]`: the weights' solver and the sampling.
/// (The basis itself has no parameters: it is a function of the graph.)
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CycleWeightsParams {
    pub weights: WeightParams,
    pub sampling: SamplingParams,
}

/// The output of [`weighted_cycles`]: each step's result, for logging and caching.
#[derive(Debug, Clone)]
pub struct CycleSet {
    pub basis: CycleBasis,
    pub weights: Weights,
    pub sampled: SampledCycles,
    /// The sampled cycles oriented along the directed graph, ready for [`refine_consistency`].
    pub cycles: Vec<WeightedCycle>,
}

/// Basis → weights → sampling → orientation, with the given parameters.
pub fn weighted_cycles(
    graph: &ShapeGraph,
    params: &CycleWeightsParams,
) -> Result<CycleSet, CyclesError> {
    weighted_cycles_of(graph, cycle_basis(graph), params)
}

/// Weights → sampling → orientation on a basis of `graph` found before (the `cycle_weights`
/// stage, which reads the `cycle_basis` stage's output): the same result as
/// [`weighted_cycles`] given `cycle_basis(graph)`.
pub fn weighted_cycles_of(
    graph: &ShapeGraph,
    basis: CycleBasis,
    params: &CycleWeightsParams,
) -> Result<CycleSet, CyclesError> {
    let weights = cycle_weights(graph, &basis, &params.weights)?;
    let sampled = sample(&basis, &weights.w, &params.sampling)?;
    let chosen: Vec<Cycle> = sampled
        .cycles
        .iter()
        .map(|&c| basis.sup[c].clone())
        .collect();
    let cycles = orient(graph, &chosen, &sampled.weights)?;
    Ok(CycleSet {
        basis,
        weights,
        sampled,
        cycles,
    })
}

/// Stage marker: the cycle basis `C_sup`, `C_min` of the shape graph ([`cycle_basis`]), cached
/// on its own: it depends on the graph alone (no parameters; the shape names and the edge list
/// enter its key), so tuning the weights, the sampling, the refinement or the point-map
/// extraction does not redo it. (The shape graph has no marker: it is not cached, and the edge
/// list it gives enters every collection key.)
pub struct CycleBasisStage;
impl crate::Stage for CycleBasisStage {
    const NAME: &'static str = "cycle_basis";
    // 3: the basis alone; the weights, sampling and orientation are the `cycle_weights` stage
    // (so `[cycles]` no longer enters this key, and its output is the basis, not the cycles).
    // 2: a cached stage of its own (it ran inside the consistency stage).
    const VERSION: u32 = 3;
    type Params = ();
}

/// Stage marker: the cycle weights (Eq. 9), the importance sampling (Eqs. 10–11) and the
/// orientation of the sampled cycles ([`weighted_cycles_of`]) on the `cycle_basis` stage's
/// basis: `[cycles]` and the graph. Its output is the one the `cycle_basis` stage gave up to
/// version 2 (the oriented, weighted cycles and the weights' spread), so the solve reads the same
/// bytes as before the split.
pub struct CycleWeightsStage;
impl crate::Stage for CycleWeightsStage {
    const NAME: &'static str = "cycle_weights";
    // 2: the default sampling target is at most 4 cycles per dimension of the cycle space
    // (`sampling::default_target`); complete graphs of up to 12 shapes keep every cycle, as before.
    const VERSION: u32 = 2;
    type Params = CycleWeightsParams;
}

/// Stage marker: the consistency refinement of Eq. 12 ([`refine_consistency`]).
pub struct ConsistencyStage;
impl crate::Stage for ConsistencyStage {
    const NAME: &'static str = "consistency";
    // 5: the solve alone; the cycle basis and the point maps are stages of their own.
    // 4: the refinement runs on the unit-area maps (`area_frame.rs`), and the pairwise
    // maps' point maps come from the scale-aware extraction (`fmap::convert::adjoint_scale`).
    // 3: latent point maps repaired edge by edge (`repair_threshold`, `repair.rs`), so the
    // stage reads the meshes. 2: point maps through the latent bases of the refined maps
    // (`point_maps`, `latent_*`).
    const VERSION: u32 = 5;
    type Params = ConsistencyParams;
}

/// Stage marker: the point maps of the refined functional maps, through consistent latent
/// bases or edge by edge, with the repair step (`latent.rs`, `repair.rs`): the parameters
/// `point_maps`, `latent_k`, `latent_ratio`, `repair`, `repair_threshold` of [`ConsistencyParams`].
pub struct ConsistentPointMapsStage;
impl crate::Stage for ConsistentPointMapsStage {
    const NAME: &'static str = "consistent_pointmaps";
    const VERSION: u32 = 1;
    type Params = ConsistencyParams;
}
