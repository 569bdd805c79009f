//! The collection stages' shared pieces, and Consistent ZoomOut.
//!
//! The consistency refinement (cycle basis, cycle weights, the Eq. 12 solve, the point maps) is
//! four stages of its own (`cycle_stages.rs`, `consistency_stages.rs`); its last entry and Consistent ZoomOut's store their
//! per-edge maps alike (`put_edge_maps`, `open_edge_maps`).
//!
//! Consistent ZoomOut (`cycles::consistent_zoomout`) has as inputs the pairwise point maps, the
//! eigenbases and the meshes for its farthest-point subsamples, and one cache entry for the
//! whole collection.

use super::artifacts::{row_major, ArtifactError, EigenArtifact, MapArtifact};
use super::{keys, Engine, EngineError};
use cycomatch_cache::BlobRef;
use cycomatch_stages::cycles::{self, ConsistentZoomOutParams, ShapeGraph};
use faer::Mat;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Arc;

/// What the refinement did, stored beside its maps.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ConsistencySummary {
    pub cycles: usize,
    pub block: usize,
    pub iterations: usize,
    pub converged: bool,
    pub objective_history: Vec<f64>,
    pub initial_cycle_residual: f64,
    pub final_cycle_residual: f64,
    pub weight_spread: f64,
    /// `[k, m]` of the latent bases the point maps came through (None: pairwise extraction).
    pub latent: Option<[usize; 2]>,
    /// Per edge, the fraction of vertices whose pairwise image was replaced by the consistent
    /// one (`cycles::repair`; None: pairwise extraction).
    #[serde(default)]
    pub repaired_fraction: Option<Vec<f64>>,
}

/// What Consistent ZoomOut did, stored beside its maps.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ConsistentZoomOutSummary {
    pub sizes: Vec<usize>,
    pub latent_residual: Vec<f64>,
}

impl Engine {
    /// Consistent ZoomOut from the pairwise point maps of all `edges`.
    pub fn consistent_zoomout(
        &self,
        shapes: &[super::ShapeInput],
        edges: &[(usize, usize)],
        pairwise: &[Arc<MapArtifact>],
        eigen: &[Arc<EigenArtifact>],
        params: &ConsistentZoomOutParams,
    ) -> Result<Vec<MapArtifact>, EngineError> {
        let stage = "consistent_zoomout";
        let names: Vec<String> = shapes.iter().map(|s| s.name.clone()).collect();
        let meshes: Vec<_> = shapes.iter().map(|s| s.digest).collect();
        let desc = keys::consistent_zoomout(edges, &names, pairwise, eigen, &meshes, params)?;
        self.cached(
            stage,
            "consistent_zoomout/collection",
            &desc,
            |store| {
                let read: Vec<_> = pairwise
                    .iter()
                    .map(|p| &p.map_provenance)
                    .chain(eigen.iter().map(|e| &e.provenance))
                    .collect();
                self.verify_inputs(&read)?;
                let fail =
                    |e: &dyn std::fmt::Display| EngineError::stage(stage, "the collection", e);
                let graph = ShapeGraph::new(names.len(), edges.to_vec()).map_err(|e| fail(&e))?;
                let spectra: Vec<_> = eigen.iter().map(|e| e.spectrum()).collect();
                let samples: Option<Vec<Vec<u32>>> = (params.subsample > 0).then(|| {
                    shapes
                        .par_iter()
                        .map(|s| cycles::farthest_point_sample(s.mesh.vertices(), params.subsample))
                        .collect()
                });
                let initial: Vec<&[u32]> = pairwise.iter().map(|p| p.map()).collect();
                let report = cycles::consistent_zoomout(
                    &graph,
                    &spectra,
                    &initial,
                    samples.as_deref(),
                    params,
                )
                .map_err(|e| fail(&e))?;
                let mut out = put_edge_maps(store, &report.maps, &report.pointmaps)?;
                let summary = ConsistentZoomOutSummary {
                    sizes: report.sizes.clone(),
                    latent_residual: report.latent_residual.clone(),
                };
                out.insert("summary".to_string(), store.put_value(&summary)?);
                Ok(out)
            },
            |store, m| open_edge_maps(store, m, shapes, edges),
        )
    }
}

/// A collection stage's per-edge outputs: `fmap/{e}` and `map/{e}` for every edge `e`.
pub(super) fn put_edge_maps(
    store: &cycomatch_cache::Store,
    fmaps: &[Mat<f64>],
    point_maps: &[Vec<u32>],
) -> Result<BTreeMap<String, BlobRef>, EngineError> {
    let mut out = BTreeMap::new();
    for (e, (c, t)) in fmaps.iter().zip(point_maps).enumerate() {
        out.insert(
            format!("fmap/{e}"),
            store.put_array(&row_major(c.as_ref()), &[c.nrows(), c.ncols()])?,
        );
        out.insert(format!("map/{e}"), store.put_array(t, &[t.len()])?);
    }
    Ok(out)
}

/// The per-edge maps of a collection stage's entry, as [`put_edge_maps`] stored them,
/// range-checked against the shapes of each edge.
pub(super) fn open_edge_maps(
    store: &cycomatch_cache::Store,
    m: &cycomatch_cache::Manifest,
    shapes: &[super::ShapeInput],
    edges: &[(usize, usize)],
) -> Result<Vec<MapArtifact>, ArtifactError> {
    edges
        .iter()
        .enumerate()
        .map(|(e, &(i, j))| {
            MapArtifact::open_named(
                store,
                m,
                &format!("map/{e}"),
                Some(&format!("fmap/{e}")),
                (shapes[i].mesh.n_vertices(), shapes[j].mesh.n_vertices()),
            )
        })
        .collect()
}
