//! The evaluation as a cached stage: one entry per method (`evaluation/{method}`), holding that
//! method's figures (`crate::evaluation::evaluate_method`) as one small value, so a warm `eval`,
//! `run` or `report` reads those and not the geodesic matrices. The key (`keys::evaluation`)
//! names the maps, ground truth, meshes and geodesic matrices it reads; on a miss those blobs
//! are verified before the figures are computed.

use super::artifacts::{ArtifactError, Provenance};
use super::{keys, Engine, EngineError, GeodesicArtifact};
use crate::collection::Collection;
use crate::evaluation::RunEvaluation;
use crate::evaluation::{assemble, evaluate_method, geodesics_read, MethodEvaluation, MethodMaps};
use cycomatch_stages::eval::EvaluationStage;
use cycomatch_stages::Stage;
use std::collections::BTreeMap;
use std::sync::{Arc, OnceLock};

impl Engine {
    /// One method's evaluation through the cache.
    pub fn evaluation(
        &self,
        collection: &Collection,
        edges: &[(usize, usize)],
        method: &MethodMaps,
        geodesics: &[OnceLock<Arc<GeodesicArtifact>>],
    ) -> Result<MethodEvaluation, EngineError> {
        let stage = EvaluationStage::NAME;
        let digests: Vec<_> = method.maps.iter().map(|m| m.digest).collect();
        let geo_digests: Vec<_> = geodesics
            .iter()
            .map(|g| g.get().map(|g| g.digest))
            .collect();
        let desc = keys::evaluation(collection, edges, &digests, &geo_digests)?;
        let figures = || {
            let read: Vec<&Provenance> = method
                .maps
                .iter()
                .map(|m| &m.map_provenance)
                .chain(
                    geodesics_read(collection, edges)
                        .into_iter()
                        .filter_map(|i| geodesics[i].get().map(|g| &g.provenance)),
                )
                .collect();
            self.verify_inputs(&read)?;
            let maps: Vec<&[u32]> = method.maps.iter().map(|m| m.map()).collect();
            let geo = |i: usize| geodesics[i].get().map(|g| g.as_ref());
            evaluate_method(collection, edges, &maps, &geo)
                .map_err(|e| EngineError::stage(stage, &method.name, e))
        };
        let open = |store: &cycomatch_cache::Store, m: &cycomatch_cache::Manifest| {
            let r = m
                .outputs
                .get("figures")
                .ok_or_else(|| ArtifactError::MissingOutput {
                    key: m.key.to_hex(),
                    stage: m.description.stage.clone(),
                    output: "figures".into(),
                })?;
            Ok(store.get_value::<MethodEvaluation>(r)?)
        };
        if super::store_access::unwritable_store(self.store.access()).is_some() {
            // A read-only store without an overlay (filled before the evaluation was a stage):
            // its stored figures when it has them, else computed here and not stored.
            if let cycomatch_cache::Lookup::Hit(m) = self.store.lookup(&desc.key())? {
                if let Ok(f) = open(&self.store, &m) {
                    self.counts
                        .record(stage, &desc.key(), super::StageEvent::Cached);
                    return Ok(f);
                }
            }
            let started = std::time::Instant::now();
            let f = figures()?;
            let event = super::StageEvent::Computed(started.elapsed());
            self.counts.record(stage, &desc.key(), event);
            return Ok(f);
        }
        self.cached(
            stage,
            &format!("{stage}/{}", method.name),
            &desc,
            |store| {
                Ok(BTreeMap::from([(
                    "figures".to_string(),
                    store.put_value(&figures()?)?,
                )]))
            },
            open,
        )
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
