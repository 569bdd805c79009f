//! The collection stage: cycle basis, cycle weights, sampling and the consistency refinement
//! of Eq. 12, over every edge's pairwise functional map; then the point maps of the refined
//! functional maps. One cache entry for the whole collection: its inputs are every edge's
//! pairwise output and every shape's eigenbasis, so adding a shape or changing one edge
//! reruns it, while changing only its own parameters reruns nothing upstream.

use super::artifacts::{row_major, EigenArtifact, MapArtifact};
use super::{keys, Engine, EngineError};
use cycomatch_cache::BlobRef;
use cycomatch_stages::cycles::{self, ConsistencyParams, CycleBasisParams, ShapeGraph};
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
}

impl Engine {
    /// Refines the pairwise maps of all `edges` (shape indices) jointly.
    pub fn consistency(
        &self,
        names: &[String],
        edges: &[(usize, usize)],
        pairwise: &[Arc<MapArtifact>],
        eigen: &[Arc<EigenArtifact>],
        cycle_params: &CycleBasisParams,
        params: &ConsistencyParams,
    ) -> Result<Vec<MapArtifact>, EngineError> {
        let stage = "consistency";
        let desc = keys::consistency(edges, names, pairwise, eigen, cycle_params, params)?;
        let m = self.cached(stage, "consistency/collection", &desc, |store| {
            let fail = |e: &dyn std::fmt::Display| EngineError::stage(stage, "the collection", e);
            let graph = ShapeGraph::new(names.len(), edges.to_vec()).map_err(|e| fail(&e))?;
            let set = cycles::weighted_cycles(&graph, cycle_params).map_err(|e| fail(&e))?;
            let maps: Vec<Mat<f64>> = pairwise
                .iter()
                .enumerate()
                .map(|(e, p)| p.fmap().map(|c| c.to_owned()).ok_or_else(|| fail(&format!("edge {e} has no functional map: use a refiner (algorithm1 or zoomout) before the consistency stage"))))
                .collect::<Result<_, _>>()?;
            let report = cycles::refine_consistency(&graph, &maps, &set.cycles, params).map_err(|e| fail(&e))?;
            let point_maps: Vec<Vec<u32>> = edges
                .par_iter()
                .zip(report.maps.par_iter())
                .map(|(&(i, j), c)| fmap::fmap_to_pointmap(&eigen[i].spectrum(), &eigen[j].spectrum(), c.as_ref(), None))
                .collect::<Result<_, _>>()
                .map_err(|e| fail(&e))?;
            let mut out: BTreeMap<String, BlobRef> = BTreeMap::new();
            for (e, (c, t)) in report.maps.iter().zip(&point_maps).enumerate() {
                out.insert(format!("fmap/{e}"), store.put_array(&row_major(c.as_ref()), &[c.nrows(), c.ncols()])?);
                out.insert(format!("map/{e}"), store.put_array(t, &[t.len()])?);
            }
            let summary = ConsistencySummary {
                cycles: set.cycles.len(),
                block: report.block,
                iterations: report.iterations,
                converged: report.converged,
                objective_history: report.objective_history.clone(),
                initial_cycle_residual: report.initial_cycle_residual,
                final_cycle_residual: report.final_cycle_residual,
                weight_spread: set.weights.spread,
            };
            out.insert("summary".to_string(), store.put_value(&summary)?);
            Ok(out)
        })?;
        (0..edges.len())
            .map(|e| {
                Ok(MapArtifact::open_named(
                    &self.store,
                    &m,
                    &format!("map/{e}"),
                    Some(&format!("fmap/{e}")),
                )?)
            })
            .collect()
    }
}
