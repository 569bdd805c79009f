//! The `given_map` stage: a point map given by the caller (`match --init-map`, `eval
//! --external`), stored like any output and keyed by its content, so the refiners downstream
//! cache on it as on a computed initial map. Output `map` u32 [n_source].

use super::{map_outputs, name, KeyInputs, Outputs, PipelineStage, Scope};
use crate::engine::artifacts::{ArtifactError, MapArtifact};
use crate::engine::{describe, EdgeName, Engine, EngineError};
use cycomatch_cache::{Digest, KeyDescription, Manifest, Store};
use cycomatch_stages::fmap::initial::GivenMap;

/// No section and no upstream stage: the map's content is its one input.
pub struct GivenMapStage;

/// One given map: the edge, the map in canonical numbering, and the target's vertex count (the
/// map was checked against it when read).
pub struct GivenInputs<'a> {
    pub edge: &'a EdgeName,
    pub map: &'a [u32],
    pub target_vertices: usize,
}

impl PipelineStage for GivenMapStage {
    type Marker = GivenMap;
    const SCOPE: Scope = Scope::Edge;
    const SECTION: Option<&'static str> = None;
    const BARE_PARAMS: bool = false;
    const INPUTS: &'static [&'static str] = &[];
    type Inputs<'a> = GivenInputs<'a>;
    type Artifact = MapArtifact;

    fn target(i: &Self::Inputs<'_>) -> String {
        i.edge.to_string()
    }

    fn describe(i: &Self::Inputs<'_>) -> Result<KeyDescription, EngineError> {
        let digest = Digest::of_bytes(bytemuck::cast_slice(i.map));
        Ok(describe::<GivenMap>(&())?.input("map", digest))
    }

    /// A dry run has no given map (pipelines never list one; `match` keys it when it has the
    /// map), so this is an error naming why rather than a key.
    fn key(k: &KeyInputs) -> Result<KeyDescription, EngineError> {
        Err(EngineError::stage(
            name::<Self>(),
            &k.instance.target,
            "a given map is keyed by its content, which only the caller that gives it has",
        ))
    }

    fn compute(_: &Engine, store: &Store, i: &Self::Inputs<'_>) -> Result<Outputs, EngineError> {
        map_outputs(store, i.map, None)
    }

    fn open(
        store: &Store,
        m: &Manifest,
        i: &Self::Inputs<'_>,
    ) -> Result<MapArtifact, ArtifactError> {
        MapArtifact::open(store, m, (i.map.len(), i.target_vertices))
    }
}

impl Engine {
    /// A map given by the user (a file), stored like any output.
    pub fn given_map(
        &self,
        edge: &EdgeName,
        map: &[u32],
        target_vertices: usize,
    ) -> Result<MapArtifact, EngineError> {
        self.run_stage::<GivenMapStage>(&GivenInputs {
            edge,
            map,
            target_vertices,
        })
    }
}
