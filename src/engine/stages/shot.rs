//! The `shot` stage: SHOT descriptors of every vertex (`stages::shot`). Output `descriptors`
//! f32 [n, 352].

use super::{name, KeyInputs, OnShape, Outputs, PipelineStage, Scope};
use crate::engine::artifacts::{ArtifactError, ShotArtifact};
use crate::engine::{keys, Engine, EngineError, ShapeInput};
use cycomatch_cache::{KeyDescription, Manifest, Store};
use cycomatch_stages::shot::{self, Shot, ShotParams};
use std::collections::BTreeMap;

/// Section `[shot]`, per shape, from the mesh alone.
pub struct ShotStage;

impl PipelineStage for ShotStage {
    type Marker = Shot;
    const SCOPE: Scope = Scope::Shape;
    const SECTION: Option<&'static str> = Some("shot");
    const BARE_PARAMS: bool = true;
    const INPUTS: &'static [&'static str] = &[];
    type Inputs<'a> = OnShape<'a, ShotParams>;
    type Artifact = ShotArtifact;

    fn target(i: &Self::Inputs<'_>) -> String {
        i.shape.name.clone()
    }

    fn describe(i: &Self::Inputs<'_>) -> Result<KeyDescription, EngineError> {
        keys::shot(i.shape.digest, i.params)
    }

    fn key(k: &KeyInputs) -> Result<KeyDescription, EngineError> {
        let (mesh, p) = k.shape();
        keys::shot(mesh, &p.shot)
    }

    fn compute(_: &Engine, store: &Store, i: &Self::Inputs<'_>) -> Result<Outputs, EngineError> {
        let d = shot::shot(&i.shape.mesh, i.params)
            .map_err(|e| EngineError::stage(name::<Self>(), &i.shape.name, e))?;
        Ok(BTreeMap::from([(
            "descriptors".to_string(),
            store.put_array(&d.values, &[d.n, d.dim])?,
        )]))
    }

    fn open(
        store: &Store,
        m: &Manifest,
        _: &Self::Inputs<'_>,
    ) -> Result<ShotArtifact, ArtifactError> {
        ShotArtifact::open(store, m)
    }
}

impl Engine {
    /// The SHOT descriptors of `shape` with `params`.
    pub fn shot(
        &self,
        shape: &ShapeInput,
        params: &ShotParams,
    ) -> Result<ShotArtifact, EngineError> {
        self.run_stage::<ShotStage>(&OnShape { shape, params })
    }
}
