//! The `start_selection` stage: of an edge's two refined maps (`init = "fit_and_shot"`), the
//! one with the best score by `[pairwise] start_selection` (`stages::fmap::multistart`). Its
//! entry holds the kept map's outputs (`map`, `fmap`, `iterations`) and `start`, the choice
//! with each map's scores.

use super::algorithm1::Algorithm1Stage;
use super::eigenbasis::Eigenbasis;
use super::geodesics::GeodesicsStage;
use super::shot::ShotStage;
use super::{map_outputs, name, KeyInputs, Outputs, PipelineStage, Scope};
use crate::engine::artifacts::{
    ArtifactError, EigenArtifact, GeodesicArtifact, MapArtifact, ShotArtifact,
};
use crate::engine::{keys, EdgeName, Engine, EngineError};
use cycomatch_cache::{KeyDescription, Manifest, Store};
use cycomatch_stages::fmap::{
    self,
    lmd::LmdVariant,
    multistart::{StartSelection, StartSelectionStage},
};
use serde::{Deserialize, Serialize};

/// Which refined map `start_selection` kept (0: the one from the initial map, 1: from the
/// alternative), by which criterion, each one's score by it (lower is better) and each one's
/// coverage of the target (`fmap::multistart::coverage`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StartChoice {
    pub chosen: usize,
    pub criterion: StartSelection,
    pub scores: Vec<f64>,
    pub coverages: Vec<f64>,
}

/// How an edge with two initial maps chooses between their refinements: the criterion and
/// the SHOT descriptors of both shapes (computed for the SHOT initial map anyway).
pub struct Selection<'a> {
    pub criterion: StartSelection,
    pub shot: (&'a ShotArtifact, &'a ShotArtifact),
}

/// Everything a selection criterion may read; the key names only what its criterion uses.
pub struct SelectionInputs<'a> {
    pub source: &'a EigenArtifact,
    pub target: &'a EigenArtifact,
    pub source_geo: &'a GeodesicArtifact,
    pub target_geo: &'a GeodesicArtifact,
    pub source_shot: &'a ShotArtifact,
    pub target_shot: &'a ShotArtifact,
    pub lmd: LmdVariant,
}

/// Per edge with two starts, from both refined maps and what its criterion reads.
pub struct StartSelectionStep;

pub struct StartSelectionInputs<'a> {
    pub edge: &'a EdgeName,
    pub first: &'a MapArtifact,
    pub second: &'a MapArtifact,
    pub inputs: &'a SelectionInputs<'a>,
    pub criterion: StartSelection,
}

impl PipelineStage for StartSelectionStep {
    type Marker = StartSelectionStage;
    const SCOPE: Scope = Scope::Edge;
    const SECTION: Option<&'static str> = Some("pairwise");
    const BARE_PARAMS: bool = false;
    const INPUTS: &'static [&'static str] = &[name::<Algorithm1Stage>()];
    const ALSO_READS: &'static [&'static str] = &[
        name::<Eigenbasis>(),
        name::<GeodesicsStage>(),
        name::<ShotStage>(),
    ];
    type Inputs<'a> = StartSelectionInputs<'a>;
    type Artifact = MapArtifact;

    fn target(i: &Self::Inputs<'_>) -> String {
        i.edge.to_string()
    }

    fn describe(i: &Self::Inputs<'_>) -> Result<KeyDescription, EngineError> {
        keys::start_selection(i.first.digest, i.second.digest, i.inputs, i.criterion)
    }

    /// Inputs: the two refined maps; the edge's per-shape outputs from the dry run's findings.
    fn key(k: &KeyInputs) -> Result<KeyDescription, EngineError> {
        let (i, j) = k.edge();
        keys::start_selection_from_digests(
            k.input(0),
            k.input(1),
            &keys::SelectionDigests {
                source_eigen: k.per_shape_digest(name::<Eigenbasis>(), i),
                target_eigen: k.per_shape_digest(name::<Eigenbasis>(), j),
                source_geodesics: k.per_shape_digest(name::<GeodesicsStage>(), i),
                target_geodesics: k.per_shape_digest(name::<GeodesicsStage>(), j),
                source_shot: k.per_shape_digest(name::<ShotStage>(), i),
                target_shot: k.per_shape_digest(name::<ShotStage>(), j),
            },
            k.config.refine.lmd,
            k.config.pairwise.start_selection,
        )
    }

    fn compute(
        engine: &Engine,
        store: &Store,
        i: &Self::Inputs<'_>,
    ) -> Result<Outputs, EngineError> {
        let (criterion, inputs) = (i.criterion, i.inputs);
        let (p1, p2) = (i.first.provenance(), i.second.provenance());
        let mut read = vec![
            &p1,
            &p2,
            &inputs.source.provenance,
            &inputs.target.provenance,
        ];
        if matches!(
            criterion,
            StartSelection::Distortion | StartSelection::Combined
        ) {
            read.extend([&inputs.source_geo.provenance, &inputs.target_geo.provenance]);
        }
        if matches!(
            criterion,
            StartSelection::ShotAgreement | StartSelection::Combined
        ) {
            read.extend([
                &inputs.source_shot.provenance,
                &inputs.target_shot.provenance,
            ]);
        }
        engine.verify_inputs(&read)?;
        let fail = |e| EngineError::stage(name::<Self>(), &i.edge.to_string(), e);
        let (s, t) = (inputs.source.spectrum(), inputs.target.spectrum());
        let maps = [i.first, i.second];
        let coverages: Vec<f64> = maps
            .iter()
            .map(|m| fmap::multistart::coverage(m.map(), t.mass.len()))
            .collect();
        let distortions = || -> Result<Vec<f64>, EngineError> {
            maps.iter()
                .map(|m| {
                    fmap::multistart::mean_distortion(
                        s.mass,
                        t.mass,
                        inputs.source_geo.matrix(),
                        inputs.target_geo.matrix(),
                        m.map(),
                        inputs.lmd,
                    )
                })
                .collect::<Result<_, fmap::FmapError>>()
                .map_err(fail)
        };
        let shot = || -> Result<Vec<f64>, EngineError> {
            maps.iter()
                .map(|m| {
                    fmap::multistart::shot_distance(
                        inputs.source_shot.matrix(),
                        inputs.target_shot.matrix(),
                        s.mass,
                        m.map(),
                    )
                })
                .collect::<Result<_, _>>()
                .map_err(fail)
        };
        let scores: Vec<f64> = match criterion {
            StartSelection::Coverage => coverages.iter().map(|c| -c).collect(),
            StartSelection::Distortion => distortions()?,
            StartSelection::ShotAgreement => shot()?,
            StartSelection::Combined => {
                fmap::multistart::combined_scores(&distortions()?, &shot()?, &coverages)
            }
        };
        let chosen = fmap::multistart::choose_start(&scores).map_err(fail)?;
        let kept = maps[chosen];
        let mut out = map_outputs(store, kept.map(), kept.fmap())?;
        if let Some(r) = &kept.rounds {
            out.insert("iterations".to_string(), store.put_value(r)?);
        }
        let choice = StartChoice {
            chosen,
            criterion,
            scores,
            coverages,
        };
        out.insert("start".to_string(), store.put_value(&choice)?);
        Ok(out)
    }

    fn open(
        store: &Store,
        m: &Manifest,
        i: &Self::Inputs<'_>,
    ) -> Result<MapArtifact, ArtifactError> {
        let vertices = (i.inputs.source.vertices(), i.inputs.target.vertices());
        MapArtifact::open(store, m, vertices)
    }
}

impl Engine {
    /// The refined map with the best score by `criterion` (`fmap::multistart`); its entry
    /// holds that map's outputs and the choice.
    pub fn start_selection(
        &self,
        edge: &EdgeName,
        first: &MapArtifact,
        second: &MapArtifact,
        inputs: &SelectionInputs,
        criterion: StartSelection,
    ) -> Result<MapArtifact, EngineError> {
        self.run_stage::<StartSelectionStep>(&StartSelectionInputs {
            edge,
            first,
            second,
            inputs,
            criterion,
        })
    }
}
