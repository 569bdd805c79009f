//! The run service: what every subcommand (and the Python bindings) calls to run pipelines and
//! pairs, so that no caller repeats the preamble (load the pipeline, read the collection, check
//! its meshes, open the store, build the engine, choose the graph) or opens the store itself.
//!
//! | what | file |
//! |---|---|
//! | a pipeline through the scheduler, with the passes that repair damaged inputs | `pipeline.rs` |
//! | a whole `cycomatch run`: evaluation, map export, run record, summary | `complete.rs` |
//! | the graph's edges (complete, listed, k-nearest from the eigenvalues) | `graph.rs` |
//! | one shard of a pipeline against a shared store | `shard.rs` |
//! | one pair of meshes in memory end to end (`cycomatch match`, Python) | `pair.rs` |
//! | one mesh's per-shape stages, verified for a caller that reads them (Python's `Mesh`) | `shape.rs` |
//! | opening stores for the commands that only look (`status`, `cache`) | `store.rs` |
//!
//! Every run may be cancelled from outside ([`CancelToken`], `engine/cancel.rs`): no new
//! stage starts, running ones finish and are stored, and the run returns
//! [`crate::engine::EngineError::Cancelled`] (test: `tests/run_cancel.rs`).

pub mod complete;
pub mod graph;
pub mod pair;
pub mod pipeline;
pub mod shape;
pub mod shard;
pub mod store;

pub use crate::engine::CancelToken;
pub use graph::{edges_known_so_far, graph_edges, GraphNeedsEigenbases};
pub use pipeline::{
    execute, execute_pipeline, is_cancelled, needs_geodesics, prepare, print_repairs, Executed,
    Prepared, RunOptions, MAX_PASSES,
};
