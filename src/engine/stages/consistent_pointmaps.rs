//! The `consistent_pointmaps` stage: the point maps of the solve's refined functional maps, by
//! default all through one set of consistent latent bases of their leading `latent_k` block
//! with the repair step (`cycles::latent`, `cycles::repair`; `point_maps = "pairwise"`
//! extracts each edge alone, which throws most of the refinement's consistency away at the
//! nearest-neighbour step); section `[consistency]` (the extraction's keys: `point_maps
//! latent_k latent_ratio latent_objective_tolerance repair repair_threshold`). Outputs `map/{e}` and `fmap/{e}` per edge
//! (the refined functional maps are the solve's blobs: the same bytes, stored once) and
//! `summary`: what the pipeline reads, as the one collection entry held before the split.

use super::collection::OnCollection;
use super::consistency::{ConsistencySolve, SolvedArtifact, PAIRWISE_AND_EIGEN};
use super::cycle_weights::{CycleWeights, CycleWeightsArtifact};
use super::{name, open_edge_maps, put_edge_maps, KeyInputs, Outputs, PipelineStage, Scope};
use crate::engine::artifacts::{ArtifactError, MapArtifact, Provenance};
use crate::engine::{keys, Engine, EngineError};
use cycomatch_cache::{KeyDescription, Manifest, Store};
use cycomatch_stages::cycles::{
    self, ConsistencyParams, ConsistentPointMapsStage, PointMapExtraction,
};
use cycomatch_stages::fmap;
use faer::MatRef;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// For the collection, from the weighted cycles, the solve, every pairwise map, every
/// eigenbasis and every mesh (the repair measures on the target's vertices).
pub struct ConsistentPointMaps;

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

pub struct PointMapsInputs<'a> {
    pub on: &'a OnCollection<'a>,
    pub cycles: &'a CycleWeightsArtifact,
    pub solved: &'a SolvedArtifact,
    pub params: &'a ConsistencyParams,
}

impl PipelineStage for ConsistentPointMaps {
    type Marker = ConsistentPointMapsStage;
    const SCOPE: Scope = Scope::Collection;
    const SECTION: Option<&'static str> = Some("consistency");
    const BARE_PARAMS: bool = false;
    const INPUTS: &'static [&'static str] = &{
        let p = PAIRWISE_AND_EIGEN;
        [
            name::<CycleWeights>(),
            name::<ConsistencySolve>(),
            p[0],
            p[1],
            p[2],
            p[3],
        ]
    };
    type Inputs<'a> = PointMapsInputs<'a>;
    type Artifact = Vec<MapArtifact>;

    fn target(_: &Self::Inputs<'_>) -> String {
        "collection".into()
    }

    fn describe(i: &Self::Inputs<'_>) -> Result<KeyDescription, EngineError> {
        keys::consistent_pointmaps(&i.on.digests(), i.cycles.digest, i.solved.digest, i.params)
    }

    /// Inputs: the weighted cycles, the solve, then every pairwise map and every eigenbasis.
    fn key(k: &KeyInputs) -> Result<KeyDescription, EngineError> {
        let (pw, eg) = k.pairwise_and_eigen(2);
        keys::consistent_pointmaps(
            &k.collection_digests(&pw, &eg),
            k.input(0),
            k.input(1),
            &k.config.consistency.params(),
        )
    }

    fn compute(
        engine: &Engine,
        store: &Store,
        i: &Self::Inputs<'_>,
    ) -> Result<Outputs, EngineError> {
        let (cycles, solved, params) = (i.cycles, i.solved, i.params);
        let (shapes, edges, graph) = (i.on.shapes, i.on.edges, &i.on.graph);
        let (pairwise, eigen) = (i.on.pairwise, i.on.eigen);
        let mut read: Vec<&Provenance> = vec![&solved.provenance];
        read.extend(eigen.iter().map(|e| &e.provenance));
        read.extend(pairwise.iter().map(|p| &p.map_provenance));
        engine.verify_inputs(&read)?;
        let fail =
            |e: &dyn std::fmt::Display| EngineError::stage(name::<Self>(), "the collection", e);
        // Views of the stored (mapped) maps: at 80 shapes an owned copy was 1.2 GB of the
        // collection phase's anonymous memory.
        let refined: Vec<MatRef<'_, f64>> = (0..edges.len()).map(|e| solved.fmap(e)).collect();
        let mut repaired = None;
        let (point_maps, latent) = match params.point_maps {
            PointMapExtraction::Pairwise => (
                edges
                    .par_iter()
                    .zip(refined.par_iter())
                    .map(|(&(i, j), c)| {
                        fmap::fmap_to_pointmap(&eigen[i].spectrum(), &eigen[j].spectrum(), *c, None)
                    })
                    .collect::<Result<Vec<Vec<u32>>, _>>()
                    .map_err(|e| fail(&e))?,
                None,
            ),
            PointMapExtraction::Latent => {
                let full = refined
                    .iter()
                    .map(|c| c.nrows().min(c.ncols()))
                    .min()
                    .unwrap_or(0);
                let k = match params.latent_k {
                    0 => full,
                    k => k.min(full),
                };
                let m = ((params.latent_ratio * k as f64).floor() as usize).max(1);
                let spectra: Vec<_> = eigen.iter().map(|e| e.spectrum()).collect();
                let consistent = cycles::consistent_pointmaps(
                    graph,
                    &refined,
                    &spectra,
                    k,
                    m,
                    params.latent_objective_tolerance,
                )
                .map_err(|e| fail(&e))?;
                let mesh_areas: Vec<f64> = shapes.iter().map(|s| s.mesh.total_area()).collect();
                let (t, r) = match params.repair {
                    cycles::RepairRule::Vote => {
                        let own: Vec<&[u32]> = pairwise.iter().map(|p| p.map()).collect();
                        let cons: Vec<&[u32]> = consistent.iter().map(|c| c.as_slice()).collect();
                        let vertices: Vec<&[[f64; 3]]> =
                            shapes.iter().map(|s| s.mesh.vertices()).collect();
                        let input = cycles::VoteInput {
                            edges,
                            pairwise: &own,
                            consistent: &cons,
                            vertices: &vertices,
                            areas: &mesh_areas,
                        };
                        cycles::vote_pointmaps(&input, params.repair_threshold)
                    }
                    cycles::RepairRule::Threshold => {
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
                        cycles::repair_pointmaps(&inputs, params.repair_threshold)
                    }
                }
                .map_err(|e| fail(&e))?;
                repaired = Some(r.repaired_fraction);
                (t, Some((k, m)))
            }
        };
        let mut out = put_edge_maps(store, &refined, &point_maps)?;
        let s = &solved.summary;
        let summary = ConsistencySummary {
            cycles: cycles.cycles.cycles.len(),
            block: s.block,
            iterations: s.iterations,
            converged: s.converged,
            objective_history: s.objective_history.clone(),
            initial_cycle_residual: s.initial_cycle_residual,
            final_cycle_residual: s.final_cycle_residual,
            weight_spread: cycles.cycles.weight_spread,
            latent: latent.map(|(k, m)| [k, m]),
            repaired_fraction: repaired,
        };
        out.insert("summary".to_string(), store.put_value(&summary)?);
        Ok(out)
    }

    fn open(
        store: &Store,
        m: &Manifest,
        i: &Self::Inputs<'_>,
    ) -> Result<Vec<MapArtifact>, ArtifactError> {
        open_edge_maps(store, m, i.on.shapes, i.on.edges)
    }
}
