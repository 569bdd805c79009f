//! The `consistent_zoomout` stage: Consistent ZoomOut (Huang et al. 2020;
//! `cycles::consistent_zoomout`, section `[consistent_zoomout]`) from every edge's pairwise
//! point map, every eigenbasis and every mesh (its farthest-point subsamples). Outputs
//! `map/{e}`, `fmap/{e}` per edge and `summary`.

use super::collection::OnCollection;
use super::consistency::PAIRWISE_AND_EIGEN;
use super::{name, open_edge_maps, put_edge_maps, KeyInputs, Outputs, PipelineStage, Scope};
use crate::engine::artifacts::{ArtifactError, EigenArtifact, MapArtifact};
use crate::engine::{keys, Engine, EngineError, ShapeInput};
use cycomatch_cache::{KeyDescription, Manifest, Store};
use cycomatch_stages::cycles::{self, ConsistentZoomOutParams, ConsistentZoomOutStage};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// For the collection, from every pairwise map and eigenbasis.
pub struct ConsistentZoomOut;

/// What Consistent ZoomOut did, stored beside its maps.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ConsistentZoomOutSummary {
    pub sizes: Vec<usize>,
    pub latent_residual: Vec<f64>,
}

pub struct ConsistentZoomOutInputs<'a> {
    pub on: &'a OnCollection<'a>,
    pub params: &'a ConsistentZoomOutParams,
}

impl PipelineStage for ConsistentZoomOut {
    type Marker = ConsistentZoomOutStage;
    const SCOPE: Scope = Scope::Collection;
    const SECTION: Option<&'static str> = Some("consistent_zoomout");
    const BARE_PARAMS: bool = false;
    const INPUTS: &'static [&'static str] = &PAIRWISE_AND_EIGEN;
    type Inputs<'a> = ConsistentZoomOutInputs<'a>;
    type Artifact = Vec<MapArtifact>;

    fn target(_: &Self::Inputs<'_>) -> String {
        "collection".into()
    }

    fn describe(i: &Self::Inputs<'_>) -> Result<KeyDescription, EngineError> {
        let c = i.on.digests();
        keys::consistent_zoomout_from_digests(
            c.edges, c.names, c.pairwise, c.eigen, c.meshes, i.params,
        )
    }

    /// Inputs: every pairwise map, then every eigenbasis.
    fn key(k: &KeyInputs) -> Result<KeyDescription, EngineError> {
        let (pw, eg) = k.pairwise_and_eigen(0);
        keys::consistent_zoomout_from_digests(
            k.edges,
            k.names,
            &pw,
            &eg,
            k.meshes,
            &k.config.consistent_zoomout.params(),
        )
    }

    fn compute(
        engine: &Engine,
        store: &Store,
        i: &Self::Inputs<'_>,
    ) -> Result<Outputs, EngineError> {
        let (pairwise, eigen, params) = (i.on.pairwise, i.on.eigen, i.params);
        let read: Vec<_> = pairwise
            .iter()
            .map(|p| &p.map_provenance)
            .chain(eigen.iter().map(|e| &e.provenance))
            .collect();
        engine.verify_inputs(&read)?;
        let fail =
            |e: &dyn std::fmt::Display| EngineError::stage(name::<Self>(), "the collection", e);
        let spectra: Vec<_> = eigen.iter().map(|e| e.spectrum()).collect();
        let samples: Option<Vec<Vec<u32>>> = (params.subsample > 0).then(|| {
            i.on.shapes
                .par_iter()
                .map(|s| cycles::farthest_point_sample(s.mesh.vertices(), params.subsample))
                .collect()
        });
        let initial: Vec<&[u32]> = pairwise.iter().map(|p| p.map()).collect();
        let report =
            cycles::consistent_zoomout(&i.on.graph, &spectra, &initial, samples.as_deref(), params)
                .map_err(|e| fail(&e))?;
        let mut out = put_edge_maps(
            store,
            &report.maps.iter().map(|c| c.as_ref()).collect::<Vec<_>>(),
            &report.pointmaps,
        )?;
        let summary = ConsistentZoomOutSummary {
            sizes: report.sizes.clone(),
            latent_residual: report.latent_residual.clone(),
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

impl Engine {
    /// Consistent ZoomOut from the pairwise point maps of all `edges`.
    pub fn consistent_zoomout(
        &self,
        shapes: &[ShapeInput],
        edges: &[(usize, usize)],
        pairwise: &[Arc<MapArtifact>],
        eigen: &[Arc<EigenArtifact>],
        params: &ConsistentZoomOutParams,
    ) -> Result<Vec<MapArtifact>, EngineError> {
        let on = OnCollection::new(name::<ConsistentZoomOut>(), shapes, edges, pairwise, eigen)?;
        self.run_stage::<ConsistentZoomOut>(&ConsistentZoomOutInputs { on: &on, params })
    }
}
