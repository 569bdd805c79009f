//! The `evaluation` stage: one entry per method (`evaluation/{method}`), holding that method's
//! figures (`crate::evaluation::evaluate_method`) as one small value `figures`, so a warm `eval`,
//! `run` or `report` reads those and not the geodesic matrices. The key (`keys::evaluation`)
//! names the maps, ground truth, meshes and geodesic outputs it reads; on a miss those blobs
//! are verified before the figures are computed.

use super::consistent_pointmaps::ConsistentPointMaps;
use super::consistent_zoomout::ConsistentZoomOut;
use super::geodesics::GeodesicsStage;
use super::{find, name, value, KeyInputs, Outputs, PipelineStage, Scope};
use crate::collection::Collection;
use crate::engine::artifacts::{named_map_digest, ArtifactError, Provenance};
use crate::engine::{keys, Engine, EngineError, GeodesicArtifact, StageEvent};
use crate::evaluation::RunEvaluation;
use crate::evaluation::{assemble, evaluate_method, geodesics_read, MethodEvaluation, MethodMaps};
use cycomatch_cache::{KeyDescription, Lookup, Manifest, Store};
use cycomatch_stages::eval::EvaluationStage;
use std::collections::BTreeMap;
use std::sync::{Arc, OnceLock};

/// Per method, from each edge's map (or the collection entry holding them all) and every
/// shape's geodesic output.
pub struct Evaluation;

pub struct EvaluationInputs<'a> {
    pub collection: &'a Collection,
    pub edges: &'a [(usize, usize)],
    pub method: &'a MethodMaps,
    pub geodesics: &'a [OnceLock<Arc<GeodesicArtifact>>],
}

impl EvaluationInputs<'_> {
    fn figures(&self, engine: &Engine) -> Result<MethodEvaluation, EngineError> {
        let geodesics = self.geodesics;
        let read: Vec<&Provenance> = self
            .method
            .maps
            .iter()
            .map(|m| &m.map_provenance)
            .chain(
                geodesics_read(self.collection, self.edges)
                    .into_iter()
                    .filter_map(|i| geodesics[i].get().map(|g| &g.provenance)),
            )
            .collect();
        engine.verify_inputs(&read)?;
        let maps: Vec<&[u32]> = self.method.maps.iter().map(|m| m.map()).collect();
        let geo = |i: usize| geodesics[i].get().map(|g| g.as_ref());
        evaluate_method(self.collection, self.edges, &maps, &geo)
            .map_err(|e| EngineError::stage(name::<Evaluation>(), &self.method.name, e))
    }
}

/// The output holding the figures.
const FIGURES: &str = "figures";

impl PipelineStage for Evaluation {
    type Marker = EvaluationStage;
    const SCOPE: Scope = Scope::Method;
    const SECTION: Option<&'static str> = None;
    const BARE_PARAMS: bool = false;
    /// The edge stages' maps reach it as `MethodMaps`; its instances name the stages listed here.
    const INPUTS: &'static [&'static str] = &{
        let p = super::consistency::PAIRWISE_AND_EIGEN;
        [
            name::<super::initial_map::InitialMapStage>(),
            p[0],
            p[1],
            p[2],
            name::<ConsistentPointMaps>(),
            name::<ConsistentZoomOut>(),
            name::<GeodesicsStage>(),
        ]
    };
    type Inputs<'a> = EvaluationInputs<'a>;
    type Artifact = MethodEvaluation;

    fn target(i: &Self::Inputs<'_>) -> String {
        i.method.name.clone()
    }

    fn describe(i: &Self::Inputs<'_>) -> Result<KeyDescription, EngineError> {
        let digests: Vec<_> = i.method.maps.iter().map(|m| m.digest).collect();
        let geo: Vec<_> = i
            .geodesics
            .iter()
            .map(|g| g.get().map(|g| g.digest))
            .collect();
        keys::evaluation(i.collection, i.edges, &digests, &geo)
    }

    /// Inputs: each edge's map, or the one collection entry holding every edge's map
    /// (`map/{e}`, `fmap/{e}`); then the geodesic outputs.
    fn key(k: &KeyInputs) -> Result<KeyDescription, EngineError> {
        let edges = k.edges.len();
        let from_collection = find(k.input_stage(0)).is_some_and(|s| s.scope == Scope::Collection);
        let maps = match (from_collection, k.input_manifests[0]) {
            (true, Some(m)) => (0..edges)
                .map(|e| named_map_digest(m, &format!("map/{e}"), Some(&format!("fmap/{e}"))))
                .collect(),
            (true, None) => unreachable!("a fresh collection input keeps its manifest"),
            (false, _) => (0..edges).map(|e| k.input(e)).collect::<Vec<_>>(),
        };
        let geo: Vec<_> = (0..k.names.len())
            .map(|s| (k.per_shape)(name::<GeodesicsStage>(), s))
            .collect();
        keys::evaluation(k.collection, k.edges, &maps, &geo)
    }

    fn compute(
        engine: &Engine,
        store: &Store,
        i: &Self::Inputs<'_>,
    ) -> Result<Outputs, EngineError> {
        Ok(BTreeMap::from([(
            FIGURES.to_string(),
            store.put_value(&i.figures(engine)?)?,
        )]))
    }

    fn open(
        store: &Store,
        m: &Manifest,
        _: &Self::Inputs<'_>,
    ) -> Result<MethodEvaluation, ArtifactError> {
        value(store, m, FIGURES)
    }
}

impl Engine {
    /// One method's evaluation through the cache.
    pub fn evaluation(
        &self,
        collection: &Collection,
        edges: &[(usize, usize)],
        method: &MethodMaps,
        geodesics: &[OnceLock<Arc<GeodesicArtifact>>],
    ) -> Result<MethodEvaluation, EngineError> {
        let inputs = EvaluationInputs {
            collection,
            edges,
            method,
            geodesics,
        };
        if crate::engine::store_access::unwritable_store(self.store.access()).is_none() {
            return self.run_stage::<Evaluation>(&inputs);
        }
        // A read-only store without an overlay (filled before the evaluation was a stage):
        // its stored figures when it has them, else computed here and not stored.
        let stage = name::<Evaluation>();
        let key = Evaluation::describe(&inputs)?.key();
        if let Lookup::Hit(m) = self.store.lookup(&key)? {
            if let Ok(f) = Evaluation::open(&self.store, &m, &inputs) {
                self.counts.record(stage, &key, StageEvent::Cached);
                return Ok(f);
            }
        }
        let started = std::time::Instant::now();
        let f = inputs.figures(self)?;
        let event = StageEvent::Computed(started.elapsed());
        self.counts.record(stage, &key, event);
        Ok(f)
    }

    /// Every method's evaluation through the cache, assembled as `crate::evaluation::evaluate`
    /// assembles the uncached one.
    pub fn evaluate(
        &self,
        collection: &Collection,
        edges: &[(usize, usize)],
        methods: &[MethodMaps],
        geodesics: &[OnceLock<Arc<GeodesicArtifact>>],
    ) -> Result<RunEvaluation, EngineError> {
        let mut out = Vec::with_capacity(methods.len());
        for m in methods {
            out.push((
                m.name.clone(),
                self.evaluation(collection, edges, m, geodesics)?,
            ));
        }
        Ok(assemble(out))
    }
}
