//! The `geodesics` stage: the all-pairs geodesic distance matrix of a shape (fast marching,
//! `stages::geodesic`). Outputs `distances` f32 [n, n], `diameter` f64 [1]. With
//! `[geodesics] samples = N` the same stage stores sampled rows instead
//! (`sampled_geodesics.rs`): same name, version and key function, a key that differs by
//! `samples`.

use super::{name, KeyInputs, OnShape, Outputs, PipelineStage, Scope};
use crate::engine::artifacts::{ArtifactError, GeodesicArtifact};
use crate::engine::{keys, Engine, EngineError, ShapeInput};
use cycomatch_cache::{KeyDescription, Manifest, Store};
use cycomatch_stages::geodesic::{GeodesicParams, Geodesics};
use std::collections::BTreeMap;

/// Section `[geodesics]`, per shape, from the mesh alone.
pub struct GeodesicsStage;

impl PipelineStage for GeodesicsStage {
    type Marker = Geodesics;
    const SCOPE: Scope = Scope::Shape;
    const SECTION: Option<&'static str> = Some("geodesics");
    const BARE_PARAMS: bool = true;
    const INPUTS: &'static [&'static str] = &[];
    type Inputs<'a> = OnShape<'a, GeodesicParams>;
    type Artifact = GeodesicArtifact;

    fn target(i: &Self::Inputs<'_>) -> String {
        i.shape.name.clone()
    }

    fn describe(i: &Self::Inputs<'_>) -> Result<KeyDescription, EngineError> {
        keys::geodesics(i.shape.digest, i.params)
    }

    fn key(k: &KeyInputs) -> Result<KeyDescription, EngineError> {
        let (mesh, p) = k.shape();
        keys::geodesics(mesh, &p.geodesics)
    }

    fn compute(_: &Engine, store: &Store, i: &Self::Inputs<'_>) -> Result<Outputs, EngineError> {
        let matrix = Geodesics::run(&i.shape.mesh, i.params)
            .map_err(|e| EngineError::stage(name::<Self>(), &i.shape.name, e))?;
        let n = i.shape.mesh.n_vertices();
        let diameter = cycomatch_stages::geodesic::diameter(&matrix) as f64;
        Ok(BTreeMap::from([
            ("distances".to_string(), store.put_array(&matrix, &[n, n])?),
            ("diameter".to_string(), store.put_array(&[diameter], &[1])?),
        ]))
    }

    fn open(
        store: &Store,
        m: &Manifest,
        _: &Self::Inputs<'_>,
    ) -> Result<GeodesicArtifact, ArtifactError> {
        GeodesicArtifact::open(store, m)
    }
}

impl Engine {
    /// The geodesic matrix of `shape` (`params.samples == 0`; sampled geodesics have no full
    /// matrix: [`Engine::sampled_geodesics`]).
    pub fn geodesics(
        &self,
        shape: &ShapeInput,
        params: &GeodesicParams,
    ) -> Result<GeodesicArtifact, EngineError> {
        if params.samples > 0 {
            return Err(EngineError::stage(
                name::<GeodesicsStage>(),
                &shape.name,
                "geodesics.samples > 0 has no full matrix: read it with Engine::sampled_geodesics",
            ));
        }
        self.run_stage::<GeodesicsStage>(&OnShape { shape, params })
    }
}
