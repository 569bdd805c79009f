//! What every collection stage is computed from: the shapes, the graph, every edge's pairwise
//! map and every eigenbasis, with their digests as the keys name them.

use crate::engine::artifacts::{EigenArtifact, MapArtifact};
use crate::engine::keys::CollectionDigests;
use crate::engine::{EngineError, ShapeInput};
use cycomatch_cache::Digest;
use cycomatch_stages::cycles::ShapeGraph;
use std::sync::Arc;

/// A collection stage's shared inputs (see the module doc).
pub struct OnCollection<'a> {
    pub shapes: &'a [ShapeInput],
    pub edges: &'a [(usize, usize)],
    pub pairwise: &'a [Arc<MapArtifact>],
    pub eigen: &'a [Arc<EigenArtifact>],
    pub graph: ShapeGraph,
    names: Vec<String>,
    pairwise_digests: Vec<Digest>,
    eigen_digests: Vec<Digest>,
    mesh_digests: Vec<Digest>,
}

impl<'a> OnCollection<'a> {
    /// The graph of `edges` on `shapes`; one that is not a graph is an error of `stage`.
    pub fn new(
        stage: &'static str,
        shapes: &'a [ShapeInput],
        edges: &'a [(usize, usize)],
        pairwise: &'a [Arc<MapArtifact>],
        eigen: &'a [Arc<EigenArtifact>],
    ) -> Result<Self, EngineError> {
        let graph = ShapeGraph::new(shapes.len(), edges.to_vec())
            .map_err(|e| EngineError::stage(stage, "the collection", e))?;
        Ok(OnCollection {
            shapes,
            edges,
            pairwise,
            eigen,
            graph,
            names: shapes.iter().map(|s| s.name.clone()).collect(),
            pairwise_digests: pairwise.iter().map(|m| m.digest).collect(),
            eigen_digests: eigen.iter().map(|e| e.digest).collect(),
            mesh_digests: shapes.iter().map(|s| s.digest).collect(),
        })
    }

    /// The digests the collection stages' keys name (`engine::keys`).
    pub fn digests(&self) -> CollectionDigests<'_> {
        CollectionDigests {
            edges: self.edges,
            names: &self.names,
            pairwise: &self.pairwise_digests,
            eigen: &self.eigen_digests,
            meshes: &self.mesh_digests,
        }
    }
}
