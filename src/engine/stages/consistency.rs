//! The `consistency` stage: the Eq. 12 solve over every edge's pairwise functional map, in the
//! unit-area frame (`cycles::refine_consistency_at_unit_area`), from the weighted cycles;
//! section `[consistency]` (the solve's keys: `k beta mu max_iterations tolerance
//! gradient_tolerance memory`). Outputs the refined `fmap/{e}` per edge and `solve` (the
//! report).
//!
//! The consistency refinement is four stages, run in order by [`Engine::consistency`] (the
//! scheduler's `Consistency` task), so that tuning one step reruns only it and what follows:
//! `cycle_basis`, `cycle_weights`, this solve, `consistent_pointmaps`. Changing
//! `consistency.beta` reruns the last two; `consistency.latent_k` the point maps only;
//! `[cycles]` the last three; only a changed graph the basis.

use super::algorithm1::Algorithm1Stage;
use super::collection::OnCollection;
use super::consistent_pointmaps::{ConsistentPointMaps, PointMapsInputs};
use super::cycle_basis::CycleBasis;
use super::cycle_weights::{CycleWeights, CycleWeightsArtifact, CycleWeightsInputs};
use super::eigenbasis::Eigenbasis;
use super::start_selection::StartSelectionStep;
use super::zoomout::ZoomOutStage;
use super::{name, value, KeyInputs, Outputs, PipelineStage, Scope};
use crate::engine::artifacts::{
    output, outputs_digest, row_major, ArtifactError, EigenArtifact, MapArtifact, Provenance,
};
use crate::engine::{keys, Engine, EngineError, ShapeInput};
use cycomatch_cache::{ArrayBlob, Digest, KeyDescription, Manifest, Store};
use cycomatch_stages::cycles::{self, ConsistencyParams, ConsistencyStage, CycleWeightsParams};
use faer::MatRef;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Arc;

/// For the collection, from the weighted cycles, every edge's pairwise map, every eigenbasis.
pub struct ConsistencySolve;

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
    /// Edge `e`'s refined functional map (read only after `verify_inputs` of `provenance`).
    pub fn fmap(&self, e: usize) -> MatRef<'_, f64> {
        let f = &self.fmaps[e];
        let s = f.shape();
        MatRef::from_row_major_slice(f.as_slice(), s[0], s[1])
    }
}

pub struct SolveInputs<'a> {
    pub on: &'a OnCollection<'a>,
    pub cycles: &'a CycleWeightsArtifact,
    pub params: &'a ConsistencyParams,
}

/// What a collection stage reads besides its own chain: the stages whose output is an edge's
/// pairwise map (the refiners, the start selection), and the eigenbases.
pub(super) const PAIRWISE_AND_EIGEN: [&str; 4] = [
    name::<Algorithm1Stage>(),
    name::<ZoomOutStage>(),
    name::<StartSelectionStep>(),
    name::<Eigenbasis>(),
];

impl PipelineStage for ConsistencySolve {
    type Marker = ConsistencyStage;
    const SCOPE: Scope = Scope::Collection;
    const SECTION: Option<&'static str> = Some("consistency");
    const BARE_PARAMS: bool = false;
    const INPUTS: &'static [&'static str] = &{
        let p = PAIRWISE_AND_EIGEN;
        [name::<CycleWeights>(), p[0], p[1], p[2], p[3]]
    };
    type Inputs<'a> = SolveInputs<'a>;
    type Artifact = SolvedArtifact;

    fn target(_: &Self::Inputs<'_>) -> String {
        "collection".into()
    }

    fn describe(i: &Self::Inputs<'_>) -> Result<KeyDescription, EngineError> {
        keys::consistency_solve(&i.on.digests(), i.cycles.digest, i.params)
    }

    /// Inputs: the weighted cycles, then every pairwise map, then every eigenbasis.
    fn key(k: &KeyInputs) -> Result<KeyDescription, EngineError> {
        let (pw, eg) = k.pairwise_and_eigen(1);
        let params = k.config.consistency.params();
        keys::consistency_solve(&k.collection_digests(&pw, &eg), k.input(0), &params)
    }

    fn compute(
        engine: &Engine,
        store: &Store,
        i: &Self::Inputs<'_>,
    ) -> Result<Outputs, EngineError> {
        let (pairwise, eigen) = (i.on.pairwise, i.on.eigen);
        let maps: Vec<_> = pairwise.iter().map(|p| p.fmap_provenance.clone()).collect();
        let read: Vec<&Provenance> = maps
            .iter()
            .chain(eigen.iter().map(|e| &e.provenance))
            .collect();
        engine.verify_inputs(&read)?;
        let fail =
            |e: &dyn std::fmt::Display| EngineError::stage(name::<Self>(), "the collection", e);
        // Views of the stored (mapped) maps, not copies: the solve makes its own unit-area copy.
        let maps: Vec<MatRef<'_, f64>> = pairwise
            .iter()
            .enumerate()
            .map(|(e, p)| {
                p.fmap().ok_or_else(|| {
                    fail(&format!("edge {e} has no functional map: use a refiner (algorithm1 or zoomout) before the consistency stage"))
                })
            })
            .collect::<Result<_, _>>()?;
        let areas: Vec<f64> = eigen
            .iter()
            .map(|e| e.spectrum().mass.iter().sum())
            .collect();
        let report = cycles::refine_consistency_at_unit_area(
            &i.on.graph,
            &maps,
            &areas,
            &i.cycles.cycles.cycles,
            i.params,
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
    }

    fn open(
        store: &Store,
        m: &Manifest,
        i: &Self::Inputs<'_>,
    ) -> Result<SolvedArtifact, ArtifactError> {
        let names: Vec<String> = (0..i.on.edges.len()).map(|e| format!("fmap/{e}")).collect();
        let fmaps = names
            .iter()
            .map(|n| output::<f64>(store, m, n))
            .collect::<Result<Vec<_>, _>>()?;
        let summary = value(store, m, "solve")?;
        let refs: Vec<&str> = names.iter().map(String::as_str).collect();
        Ok(SolvedArtifact {
            digest: outputs_digest(m),
            fmaps,
            summary,
            provenance: Provenance::of(m, &refs),
        })
    }
}

impl Engine {
    /// Refines the pairwise maps of all `edges` (shape indices) jointly: the four stages of the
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
        let on = OnCollection::new(name::<ConsistencySolve>(), shapes, edges, pairwise, eigen)?;
        let basis = self.run_stage::<CycleBasis>(&on)?;
        let cycles = self.run_stage::<CycleWeights>(&CycleWeightsInputs {
            on: &on,
            basis: &basis,
            params: cycle_params,
        })?;
        let solved = self.run_stage::<ConsistencySolve>(&SolveInputs {
            on: &on,
            cycles: &cycles,
            params,
        })?;
        self.run_stage::<ConsistentPointMaps>(&PointMapsInputs {
            on: &on,
            cycles: &cycles,
            solved: &solved,
            params,
        })
    }
}
