//! The collection stage: cycle basis, cycle weights, sampling and the consistency refinement
//! of Eq. 12, over every edge's pairwise functional map; then the point maps of the refined
//! functional maps, by default all through one set of consistent latent bases of their leading
//! `latent_k` block (`cycles::latent`; `point_maps = "pairwise"` extracts each edge alone,
//! which throws most of the refinement's consistency away at the nearest-neighbour step).
//!
//! One cache entry for the whole collection: its inputs are every edge's pairwise output and
//! every shape's eigenbasis, so adding a shape or changing one edge reruns it, while changing
//! only its own parameters reruns nothing upstream.
//!
//! The second collection stage, Consistent ZoomOut (`cycles::consistent_zoomout`), has the same
//! inputs (the pairwise point maps, the eigenbases) plus the meshes for its farthest-point
//! subsamples, and its own cache entry.

use super::artifacts::{row_major, ArtifactError, EigenArtifact, MapArtifact};
use super::{keys, Engine, EngineError};
use cycomatch_cache::BlobRef;
use cycomatch_stages::cycles::{
    self, ConsistencyParams, ConsistentZoomOutParams, CycleBasisParams, PointMapExtraction,
    ShapeGraph,
};
use cycomatch_stages::fmap;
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
    /// Refines the pairwise maps of all `edges` (shape indices) jointly.
    pub fn consistency(
        &self,
        shapes: &[super::ShapeInput],
        edges: &[(usize, usize)],
        pairwise: &[Arc<MapArtifact>],
        eigen: &[Arc<EigenArtifact>],
        cycle_params: &CycleBasisParams,
        params: &ConsistencyParams,
    ) -> Result<Vec<MapArtifact>, EngineError> {
        let stage = "consistency";
        let names: Vec<String> = shapes.iter().map(|s| s.name.clone()).collect();
        let meshes: Vec<_> = shapes.iter().map(|s| s.digest).collect();
        let desc = keys::consistency(
            edges,
            &names,
            pairwise,
            eigen,
            &meshes,
            cycle_params,
            params,
        )?;
        self.cached(stage, "consistency/collection", &desc, |store| {
            let maps: Vec<_> = pairwise.iter().map(|p| p.provenance()).collect();
            self.verify_inputs(&maps.iter().chain(eigen.iter().map(|e| &e.provenance)).collect::<Vec<_>>())?;
            let fail = |e: &dyn std::fmt::Display| EngineError::stage(stage, "the collection", e);
            let graph = ShapeGraph::new(names.len(), edges.to_vec()).map_err(|e| fail(&e))?;
            let set = cycles::weighted_cycles(&graph, cycle_params).map_err(|e| fail(&e))?;
            let maps: Vec<Mat<f64>> = pairwise
                .iter()
                .enumerate()
                .map(|(e, p)| p.fmap().map(|c| c.to_owned()).ok_or_else(|| fail(&format!("edge {e} has no functional map: use a refiner (algorithm1 or zoomout) before the consistency stage"))))
                .collect::<Result<_, _>>()?;
            let areas: Vec<f64> = eigen.iter().map(|e| e.spectrum().mass.iter().sum()).collect();
            let report = cycles::refine_consistency_at_unit_area(&graph, &maps, &areas, &set.cycles, params).map_err(|e| fail(&e))?;
            let mut repaired = None;
            let (point_maps, latent) = match params.point_maps {
                PointMapExtraction::Pairwise => (
                    edges
                        .par_iter()
                        .zip(report.maps.par_iter())
                        .map(|(&(i, j), c)| fmap::fmap_to_pointmap(&eigen[i].spectrum(), &eigen[j].spectrum(), c.as_ref(), None))
                        .collect::<Result<Vec<Vec<u32>>, _>>()
                        .map_err(|e| fail(&e))?,
                    None,
                ),
                PointMapExtraction::Latent => {
                    let full = report.maps.iter().map(|c| c.nrows().min(c.ncols())).min().unwrap_or(0);
                    let k = if params.latent_k == 0 { full } else { params.latent_k.min(full) };
                    let m = ((params.latent_ratio * k as f64).floor() as usize).max(1);
                    let refs: Vec<_> = report.maps.iter().map(|c| c.as_ref()).collect();
                    let spectra: Vec<_> = eigen.iter().map(|e| e.spectrum()).collect();
                    let consistent = cycles::consistent_pointmaps(&graph, &refs, &spectra, k, m).map_err(|e| fail(&e))?;
                    let mesh_areas: Vec<f64> = shapes.iter().map(|s| s.mesh.total_area()).collect();
                    let inputs: Vec<cycles::EdgeMaps> = edges
                        .iter()
                        .zip(pairwise)
                        .zip(&consistent)
                        .map(|((&(_, j), p), c)| cycles::EdgeMaps {
                            pairwise: p.map(),
                            consistent: c,
                            target_vertices: shapes[j].mesh.vertices(),
                            target_area: mesh_areas[j],
                        })
                        .collect();
                    let (t, r) = cycles::repair_pointmaps(&inputs, params.repair_threshold).map_err(|e| fail(&e))?;
                    repaired = Some(r.repaired_fraction);
                    (t, Some((k, m)))
                }
            };
            let mut out = put_edge_maps(store, &report.maps, &point_maps)?;
            let summary = ConsistencySummary {
                cycles: set.cycles.len(),
                block: report.block,
                iterations: report.iterations,
                converged: report.converged,
                objective_history: report.objective_history.clone(),
                initial_cycle_residual: report.initial_cycle_residual,
                final_cycle_residual: report.final_cycle_residual,
                weight_spread: set.weights.spread,
                latent: latent.map(|(k, m)| [k, m]),
                repaired_fraction: repaired,
            };
            out.insert("summary".to_string(), store.put_value(&summary)?);
            Ok(out)
        }, |store, m| open_edge_maps(store, m, shapes, edges))
    }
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
fn put_edge_maps(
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
fn open_edge_maps(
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
