//! The `algorithm1` stage: Algorithm 1 of CyCoMatch from an initial map (`stages::fmap::refine`,
//! section `[refine]`). Outputs `map` u32 [n_source], `fmap` f64 [k_i, k_j], `iterations` (the
//! outer iterations' report). An edge with two initial maps (`init = "fit_and_shot"`) has two
//! instances, `algorithm1/{edge}` and `algorithm1/{edge} (shot)`, and the `start_selection`
//! stage keeps one ([`Engine::algorithm1`] runs all three).

use super::eigenbasis::Eigenbasis;
use super::geodesics::GeodesicsStage;
use super::given_map::GivenMapStage;
use super::initial_map::InitialMapStage;
use super::start_selection::{Selection, SelectionInputs};
use super::{map_outputs, name, KeyInputs, Outputs, PipelineStage, Scope};
use crate::engine::artifacts::{ArtifactError, EigenArtifact, GeodesicArtifact, MapArtifact};
use crate::engine::{keys, EdgeName, Engine, EngineError};
use crate::instances::ALTERNATIVE_SUFFIX;
use cycomatch_cache::{KeyDescription, Manifest, Store};
use cycomatch_stages::fmap::{self, algorithm1::Algorithm1, Algorithm1Params};

/// Per edge (per start), from an initial map, both eigenbases and both geodesic matrices.
pub struct Algorithm1Stage;

pub struct Algorithm1Inputs<'a> {
    pub edge: &'a EdgeName,
    /// `""`, or [`ALTERNATIVE_SUFFIX`] for the second start of a two-start edge.
    pub suffix: &'a str,
    pub initial: &'a MapArtifact,
    pub source: &'a EigenArtifact,
    pub target: &'a EigenArtifact,
    pub source_geo: &'a GeodesicArtifact,
    pub target_geo: &'a GeodesicArtifact,
    pub params: &'a Algorithm1Params,
}

impl PipelineStage for Algorithm1Stage {
    type Marker = Algorithm1;
    const SCOPE: Scope = Scope::Edge;
    const SECTION: Option<&'static str> = Some("refine");
    const BARE_PARAMS: bool = true;
    const INPUTS: &'static [&'static str] = &[
        name::<InitialMapStage>(),
        name::<GivenMapStage>(),
        name::<Eigenbasis>(),
        name::<GeodesicsStage>(),
    ];
    type Inputs<'a> = Algorithm1Inputs<'a>;
    type Artifact = MapArtifact;

    fn target(i: &Self::Inputs<'_>) -> String {
        format!("{}{}", i.edge, i.suffix)
    }

    fn describe(i: &Self::Inputs<'_>) -> Result<KeyDescription, EngineError> {
        let pair = keys::PairDigests {
            initial: i.initial.digest,
            source_eigen: i.source.digest,
            target_eigen: i.target.digest,
        };
        keys::algorithm1(&pair, i.source_geo.digest, i.target_geo.digest, i.params)
    }

    /// Inputs: the initial map, both eigenbases, both geodesic matrices (source first).
    fn key(k: &KeyInputs) -> Result<KeyDescription, EngineError> {
        let pair = keys::PairDigests {
            initial: k.input(0),
            source_eigen: k.input(1),
            target_eigen: k.input(2),
        };
        keys::algorithm1(&pair, k.input(3), k.input(4), &k.config.refine)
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
            &i.source_geo.provenance,
            &i.target_geo.provenance,
        ])?;
        let (s, t) = (i.source.spectrum(), i.target.spectrum());
        let (sd, td) = (i.source_geo.matrix(), i.target_geo.matrix());
        let r = fmap::refine(&s, &t, sd, td, i.initial.map(), i.params)
            .map_err(|e| EngineError::stage(name::<Self>(), &Self::target(i), e))?;
        let mut out = map_outputs(store, &r.map, Some(r.fmap.as_ref()))?;
        out.insert("iterations".to_string(), store.put_value(&r.iterations)?);
        Ok(out)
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
    /// Algorithm 1 from an initial map; with an alternative one too, Algorithm 1 from each (two
    /// cache entries, `algorithm1/{edge}` and `algorithm1/{edge} (shot)`) and the
    /// `start_selection` stage keeping one of the two refined maps (`fmap::multistart`).
    #[allow(clippy::too_many_arguments)]
    pub fn algorithm1(
        &self,
        edge: &EdgeName,
        initial: &MapArtifact,
        alternative: Option<(&MapArtifact, &Selection)>,
        source: &EigenArtifact,
        target: &EigenArtifact,
        source_geo: &GeodesicArtifact,
        target_geo: &GeodesicArtifact,
        params: &Algorithm1Params,
    ) -> Result<MapArtifact, EngineError> {
        let refine = |start: &MapArtifact, suffix: &str| {
            self.run_stage::<Algorithm1Stage>(&Algorithm1Inputs {
                edge,
                suffix,
                initial: start,
                source,
                target,
                source_geo,
                target_geo,
                params,
            })
        };
        let first = refine(initial, "")?;
        let Some((alternative, selection)) = alternative else {
            return Ok(first);
        };
        let second = refine(alternative, ALTERNATIVE_SUFFIX)?;
        let inputs = SelectionInputs {
            source,
            target,
            source_geo,
            target_geo,
            source_shot: selection.shot.0,
            target_shot: selection.shot.1,
            lmd: params.lmd,
        };
        self.start_selection(edge, &first, &second, &inputs, selection.criterion)
    }
}
