//! The consistency refinement of a collection as four cached stages, so that tuning one step
//! reruns only it and what follows:
//!
//! 1. `cycle_basis` and 2. `cycle_weights` (`engine/cycle_stages.rs`): the cycle basis, then its
//!    weights, sampling and orientation, from the graph and `[cycles]` alone;
//! 3. `consistency`: the Eq. 12 solve over every edge's pairwise functional map, in the unit-area
//!    frame (`cycles::refine_consistency_at_unit_area`): the refined functional maps;
//! 4. `consistent_pointmaps`: their point maps, by default all through one set of consistent
//!    latent bases of their leading `latent_k` block with the repair step (`cycles::latent`,
//!    `cycles::repair`; `point_maps = "pairwise"` extracts each edge alone, which throws most of
//!    the refinement's consistency away at the nearest-neighbour step).
//!
//! Changing `consistency.beta` reruns steps 3 and 4; `consistency.latent_k` step 4 only;
//! `[cycles]` steps 2 to 4; only a changed graph step 1. The last entry holds what the pipeline reads (`map/{e}`, `fmap/{e}`, `summary`), as
//! the one collection entry did before the split; the refined functional maps it repeats are
//! the solve's blobs (the same bytes, stored once).

use super::artifacts::Provenance;
use super::artifacts::{
    output, outputs_digest, row_major, ArtifactError, EigenArtifact, MapArtifact,
};
use super::collection_stages::{open_edge_maps, put_edge_maps, ConsistencySummary};
use super::cycle_stages::CycleWeightsArtifact;
use super::keys::{self, CollectionDigests};
use super::{Engine, EngineError, ShapeInput};
use cycomatch_cache::{ArrayBlob, Digest, Manifest, Store};
use cycomatch_stages::cycles::{
    self, ConsistencyParams, CycleWeightsParams, PointMapExtraction, ShapeGraph,
};
use cycomatch_stages::fmap;
use faer::{Mat, MatRef};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Arc;

/// What the solve reports beside its maps.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SolveSummary {
    pub block: usize,
    pub iterations: usize,
    pub converged: bool,
    pub objective_history: Vec<f64>,
    pub initial_cycle_residual: f64,
    pub final_cycle_residual: f64,
}

/// The `consistency` entry: the refined functional map of every edge (`fmap/{e}`).
pub struct SolvedArtifact {
    pub digest: Digest,
    fmaps: Vec<ArrayBlob<f64>>,
    pub summary: SolveSummary,
    pub provenance: Provenance,
}

impl SolvedArtifact {
    fn open(store: &Store, m: &Manifest, edges: usize) -> Result<Self, ArtifactError> {
        let names: Vec<String> = (0..edges).map(|e| format!("fmap/{e}")).collect();
        let fmaps = names
            .iter()
            .map(|n| output::<f64>(store, m, n))
            .collect::<Result<Vec<_>, _>>()?;
        let summary = match m.outputs.get("solve") {
            Some(r) => store.get_value(r)?,
            None => {
                return Err(ArtifactError::MissingOutput {
                    key: m.key.to_hex(),
                    stage: m.description.stage.clone(),
                    output: "solve".into(),
                })
            }
        };
        let refs: Vec<&str> = names.iter().map(String::as_str).collect();
        Ok(SolvedArtifact {
            digest: outputs_digest(m),
            fmaps,
            summary,
            provenance: Provenance::of(m, &refs),
        })
    }

    /// Edge `e`'s refined functional map (read only after `verify_inputs` of `provenance`).
    fn fmap(&self, e: usize) -> MatRef<'_, f64> {
        let f = &self.fmaps[e];
        let s = f.shape();
        MatRef::from_row_major_slice(f.as_slice(), s[0], s[1])
    }
}

impl Engine {
    /// Refines the pairwise maps of all `edges` (shape indices) jointly: the three stages of the
    /// module doc, in order.
    pub fn consistency(
        &self,
        shapes: &[ShapeInput],
        edges: &[(usize, usize)],
        pairwise: &[Arc<MapArtifact>],
        eigen: &[Arc<EigenArtifact>],
        cycle_params: &CycleWeightsParams,
        params: &ConsistencyParams,
    ) -> Result<Vec<MapArtifact>, EngineError> {
        let names: Vec<String> = shapes.iter().map(|s| s.name.clone()).collect();
        let digests = (
            pairwise.iter().map(|m| m.digest).collect::<Vec<_>>(),
            eigen.iter().map(|e| e.digest).collect::<Vec<_>>(),
            shapes.iter().map(|s| s.digest).collect::<Vec<_>>(),
        );
        let c = CollectionDigests {
            edges,
            names: &names,
            pairwise: &digests.0,
            eigen: &digests.1,
            meshes: &digests.2,
        };
        let graph = ShapeGraph::new(names.len(), edges.to_vec())
            .map_err(|e| EngineError::stage("consistency", "the collection", e))?;
        let basis = self.cycle_basis(&c, &graph)?;
        let cycles = self.cycle_weights(&c, &graph, &basis, cycle_params)?;
        let solved = self.consistency_solve(&c, &graph, &cycles, pairwise, eigen, params)?;
        self.consistent_pointmaps(
            &c, &graph, &cycles, &solved, shapes, pairwise, eigen, params,
        )
    }

    fn consistency_solve(
        &self,
        c: &CollectionDigests,
        graph: &ShapeGraph,
        cycles: &CycleWeightsArtifact,
        pairwise: &[Arc<MapArtifact>],
        eigen: &[Arc<EigenArtifact>],
        params: &ConsistencyParams,
    ) -> Result<SolvedArtifact, EngineError> {
        let stage = <cycles::ConsistencyStage as cycomatch_stages::Stage>::NAME;
        let desc = keys::consistency_solve(c, cycles.digest, params)?;
        self.cached(
            stage,
            &format!("{stage}/collection"),
            &desc,
            |store| {
                let maps: Vec<_> = pairwise.iter().map(|p| p.fmap_provenance.clone()).collect();
                let read: Vec<&Provenance> =
                    maps.iter().chain(eigen.iter().map(|e| &e.provenance)).collect();
                self.verify_inputs(&read)?;
                let fail = |e: &dyn std::fmt::Display| EngineError::stage(stage, "the collection", e);
                let maps: Vec<Mat<f64>> = pairwise
                    .iter()
                    .enumerate()
                    .map(|(e, p)| {
                        p.fmap().map(|c| c.to_owned()).ok_or_else(|| {
                            fail(&format!("edge {e} has no functional map: use a refiner (algorithm1 or zoomout) before the consistency stage"))
                        })
                    })
                    .collect::<Result<_, _>>()?;
                let areas: Vec<f64> =
                    eigen.iter().map(|e| e.spectrum().mass.iter().sum()).collect();
                let report = cycles::refine_consistency_at_unit_area(
                    graph,
                    &maps,
                    &areas,
                    &cycles.cycles.cycles,
                    params,
                )
                .map_err(|e| fail(&e))?;
                let mut out = BTreeMap::new();
                for (e, m) in report.maps.iter().enumerate() {
                    out.insert(
                        format!("fmap/{e}"),
                        store.put_array(&row_major(m.as_ref()), &[m.nrows(), m.ncols()])?,
                    );
                }
                let summary = SolveSummary {
                    block: report.block,
                    iterations: report.iterations,
                    converged: report.converged,
                    objective_history: report.objective_history.clone(),
                    initial_cycle_residual: report.initial_cycle_residual,
                    final_cycle_residual: report.final_cycle_residual,
                };
                out.insert("solve".to_string(), store.put_value(&summary)?);
                Ok(out)
            },
            |store, m| SolvedArtifact::open(store, m, c.edges.len()),
        )
    }

    #[allow(clippy::too_many_arguments)]
    fn consistent_pointmaps(
        &self,
        c: &CollectionDigests,
        graph: &ShapeGraph,
        cycles: &CycleWeightsArtifact,
        solved: &SolvedArtifact,
        shapes: &[ShapeInput],
        pairwise: &[Arc<MapArtifact>],
        eigen: &[Arc<EigenArtifact>],
        params: &ConsistencyParams,
    ) -> Result<Vec<MapArtifact>, EngineError> {
        let stage = <cycles::ConsistentPointMapsStage as cycomatch_stages::Stage>::NAME;
        let desc = keys::consistent_pointmaps(c, cycles.digest, solved.digest, params)?;
        let edges = c.edges;
        self.cached(
            stage,
            &format!("{stage}/collection"),
            &desc,
            |store| {
                let mut read: Vec<&Provenance> = vec![&solved.provenance];
                read.extend(eigen.iter().map(|e| &e.provenance));
                read.extend(pairwise.iter().map(|p| &p.map_provenance));
                self.verify_inputs(&read)?;
                let fail =
                    |e: &dyn std::fmt::Display| EngineError::stage(stage, "the collection", e);
                let refined: Vec<Mat<f64>> = (0..edges.len())
                    .map(|e| solved.fmap(e).to_owned())
                    .collect();
                let mut repaired = None;
                let (point_maps, latent) = match params.point_maps {
                    PointMapExtraction::Pairwise => (
                        edges
                            .par_iter()
                            .zip(refined.par_iter())
                            .map(|(&(i, j), c)| {
                                fmap::fmap_to_pointmap(
                                    &eigen[i].spectrum(),
                                    &eigen[j].spectrum(),
                                    c.as_ref(),
                                    None,
                                )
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
                        let refs: Vec<_> = refined.iter().map(|c| c.as_ref()).collect();
                        let spectra: Vec<_> = eigen.iter().map(|e| e.spectrum()).collect();
                        let consistent = cycles::consistent_pointmaps(graph, &refs, &spectra, k, m)
                            .map_err(|e| fail(&e))?;
                        let mesh_areas: Vec<f64> =
                            shapes.iter().map(|s| s.mesh.total_area()).collect();
                        let (t, r) = match params.repair {
                            cycles::RepairRule::Vote => {
                                let own: Vec<&[u32]> = pairwise.iter().map(|p| p.map()).collect();
                                let cons: Vec<&[u32]> =
                                    consistent.iter().map(|c| c.as_slice()).collect();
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
            },
            |store, m| open_edge_maps(store, m, shapes, edges),
        )
    }
}
