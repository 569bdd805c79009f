//! The `zoomout` stage: ZoomOut from an initial map (`stages::fmap::zoomout`, section
//! `[zoomout]`). Outputs `map` u32 [n_source], `fmap` f64 [k_i, k_j].

use super::eigenbasis::Eigenbasis;
use super::given_map::GivenMapStage;
use super::initial_map::InitialMapStage;
use super::{map_outputs, name, KeyInputs, Outputs, PipelineStage, Scope};
use crate::engine::artifacts::{ArtifactError, EigenArtifact, MapArtifact};
use crate::engine::{keys, EdgeName, Engine, EngineError};
use cycomatch_cache::{KeyDescription, Manifest, Store};
use cycomatch_stages::fmap::{self, zoomout::ZoomOut, ZoomOutParams};

/// Per edge, from its initial (or given) map and both eigenbases.
pub struct ZoomOutStage;

pub struct ZoomOutInputs<'a> {
    pub edge: &'a EdgeName,
    pub initial: &'a MapArtifact,
    pub source: &'a EigenArtifact,
    pub target: &'a EigenArtifact,
    pub params: &'a ZoomOutParams,
}

impl PipelineStage for ZoomOutStage {
    type Marker = ZoomOut;
    const SCOPE: Scope = Scope::Edge;
    const SECTION: Option<&'static str> = Some("zoomout");
    const BARE_PARAMS: bool = true;
    const INPUTS: &'static [&'static str] = &[
        name::<InitialMapStage>(),
        name::<GivenMapStage>(),
        name::<Eigenbasis>(),
    ];
    type Inputs<'a> = ZoomOutInputs<'a>;
    type Artifact = MapArtifact;

    fn target(i: &Self::Inputs<'_>) -> String {
        i.edge.to_string()
    }

    fn describe(i: &Self::Inputs<'_>) -> Result<KeyDescription, EngineError> {
        let pair = keys::PairDigests {
            initial: i.initial.digest,
            source_eigen: i.source.digest,
            target_eigen: i.target.digest,
        };
        keys::zoomout(&pair, i.params)
    }

    /// Inputs: the initial map, the source's and the target's eigenbasis.
    fn key(k: &KeyInputs) -> Result<KeyDescription, EngineError> {
        let pair = keys::PairDigests {
            initial: k.input(0),
            source_eigen: k.input(1),
            target_eigen: k.input(2),
        };
        keys::zoomout(&pair, &k.config.zoomout)
    }

    fn compute(
        engine: &Engine,
        store: &Store,
        i: &Self::Inputs<'_>,
    ) -> Result<Outputs, EngineError> {
        engine.verify_inputs(&[
            &i.initial.map_provenance,
            &i.source.provenance,
            &i.target.provenance,
        ])?;
        let (c, map) = fmap::zoomout(
            &i.source.spectrum(),
            &i.target.spectrum(),
            i.initial.map(),
            i.params,
        )
        .map_err(|e| EngineError::stage(name::<Self>(), &i.edge.to_string(), e))?;
        map_outputs(store, &map, Some(c.as_ref()))
    }

    fn open(
        store: &Store,
        m: &Manifest,
        i: &Self::Inputs<'_>,
    ) -> Result<MapArtifact, ArtifactError> {
        MapArtifact::open(store, m, (i.source.vertices(), i.target.vertices()))
    }
}

impl Engine {
    /// ZoomOut from an initial map.
    pub fn zoomout(
        &self,
        edge: &EdgeName,
        initial: &MapArtifact,
        source: &EigenArtifact,
        target: &EigenArtifact,
        params: &ZoomOutParams,
    ) -> Result<MapArtifact, EngineError> {
        self.run_stage::<ZoomOutStage>(&ZoomOutInputs {
            edge,
            initial,
            source,
            target,
            params,
        })
    }
}
