//! Per-edge stages through the cache: the initial map and the refiners.

use super::artifacts::{row_major, EigenArtifact, GeodesicArtifact, MapArtifact, ShotArtifact};
use super::{keys, Engine, EngineError, ShapeInput};
use cycomatch_cache::{BlobRef, Store};
use cycomatch_stages::fmap::{
    self,
    algorithm1::Algorithm1,
    lmd::LmdVariant,
    multistart::{StartSelection, StartSelectionStage},
    zoomout::ZoomOut,
    Algorithm1Params, DescriptorFitParams, ZoomOutParams,
};
use cycomatch_stages::knn;
use serde::Serialize;
use std::collections::BTreeMap;

/// A directed edge's two shape names, for labels and error messages.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct EdgeName {
    pub source: String,
    pub target: String,
}

impl std::fmt::Display for EdgeName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}->{}", self.source, self.target)
    }
}

pub use cycomatch_stages::fmap::initial::{InitialMap, InitialMapParams, InitialMethod};

fn map_outputs(
    store: &Store,
    map: &[u32],
    fmap: Option<faer::MatRef<'_, f64>>,
) -> Result<BTreeMap<String, BlobRef>, EngineError> {
    let mut out = BTreeMap::from([("map".to_string(), store.put_array(map, &[map.len()])?)]);
    if let Some(c) = fmap {
        out.insert(
            "fmap".to_string(),
            store.put_array(&row_major(c), &[c.nrows(), c.ncols()])?,
        );
    }
    Ok(out)
}

/// Which refined map `start_selection` kept (0: the one from the initial map, 1: from the
/// alternative), by which criterion, each one's score by it (lower is better) and each one's
/// coverage of the target (`fmap::multistart::coverage`).
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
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

pub use crate::instances::ALTERNATIVE_SUFFIX;

impl Engine {
    /// SHOT nearest neighbours (each source vertex to the target vertex with the nearest descriptor).
    pub fn initial_map_shot(
        &self,
        edge: &EdgeName,
        source: &ShotArtifact,
        target: &ShotArtifact,
    ) -> Result<MapArtifact, EngineError> {
        let stage = <InitialMap as cycomatch_stages::Stage>::NAME;
        let desc = keys::initial_shot(source.digest, target.digest)?;
        self.cached(
            stage,
            &format!("{stage}/{edge}"),
            &desc,
            |store| {
                self.verify_inputs(&[&source.provenance, &target.provenance])?;
                let map = knn::nearest_neighbors(source.matrix(), target.matrix())
                    .map_err(|e| EngineError::stage(stage, &edge.to_string(), e))?;
                map_outputs(store, &map, None)
            },
            |store, m| MapArtifact::open(store, m, (source.vertices(), target.vertices())),
        )
    }

    /// A map given by the user (a file): stored like any output, so refiners downstream cache
    /// on its content.
    /// `target_vertices`: the target's vertex count (the map was checked against it when read).
    pub fn given_map(
        &self,
        edge: &EdgeName,
        map: &[u32],
        target_vertices: usize,
    ) -> Result<MapArtifact, EngineError> {
        let stage = crate::instances::stage::GIVEN_MAP;
        let digest = cycomatch_cache::Digest::of_bytes(bytemuck::cast_slice(map));
        let desc = cycomatch_cache::KeyDescription::from_serialize(stage, 1, &())
            .map_err(|e| EngineError::stage(stage, &edge.to_string(), e))?
            .input("map", digest);
        self.cached(
            stage,
            &format!("{stage}/{edge}"),
            &desc,
            |store| map_outputs(store, map, None),
            |store, m| MapArtifact::open(store, m, (map.len(), target_vertices)),
        )
    }

    /// The descriptor fit (WKS, Laplacian and descriptor commutativity, orientation).
    pub fn initial_map_fit(
        &self,
        edge: &EdgeName,
        shapes: (&ShapeInput, &ShapeInput),
        source: &EigenArtifact,
        target: &EigenArtifact,
        fit: &DescriptorFitParams,
    ) -> Result<MapArtifact, EngineError> {
        let stage = <InitialMap as cycomatch_stages::Stage>::NAME;
        let desc = keys::initial_fit(
            &keys::FitDigests {
                source_eigen: source.digest,
                target_eigen: target.digest,
                source_mesh: shapes.0.digest,
                target_mesh: shapes.1.digest,
            },
            fit,
        )?;
        self.cached(
            stage,
            &format!("{stage}/{edge}"),
            &desc,
            |store| {
                self.verify_inputs(&[&source.provenance, &target.provenance])?;
                let (c, map) = fmap::descriptor_fit(
                    &fmap::FitShape {
                        spectrum: source.spectrum(),
                        mesh: &shapes.0.mesh,
                    },
                    &fmap::FitShape {
                        spectrum: target.spectrum(),
                        mesh: &shapes.1.mesh,
                    },
                    fit,
                )
                .map_err(|e| EngineError::stage(stage, &edge.to_string(), e))?;
                map_outputs(store, &map, Some(c.as_ref()))
            },
            |store, m| {
                MapArtifact::open(
                    store,
                    m,
                    (shapes.0.mesh.n_vertices(), shapes.1.mesh.n_vertices()),
                )
            },
        )
    }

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
            self.algorithm1_from(
                edge, suffix, start, source, target, source_geo, target_geo, params,
            )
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

    /// One Algorithm 1 run, labelled `algorithm1/{edge}{suffix}`.
    #[allow(clippy::too_many_arguments)]
    fn algorithm1_from(
        &self,
        edge: &EdgeName,
        suffix: &str,
        initial: &MapArtifact,
        source: &EigenArtifact,
        target: &EigenArtifact,
        source_geo: &GeodesicArtifact,
        target_geo: &GeodesicArtifact,
        params: &Algorithm1Params,
    ) -> Result<MapArtifact, EngineError> {
        let stage = <Algorithm1 as cycomatch_stages::Stage>::NAME;
        let pair = keys::PairDigests {
            initial: initial.digest,
            source_eigen: source.digest,
            target_eigen: target.digest,
        };
        let desc = keys::algorithm1(&pair, source_geo.digest, target_geo.digest, params)?;
        self.cached(
            stage,
            &format!("{stage}/{edge}{suffix}"),
            &desc,
            |store| {
                self.verify_inputs(&[
                    &initial.map_provenance,
                    &source.provenance,
                    &target.provenance,
                    &source_geo.provenance,
                    &target_geo.provenance,
                ])?;
                let (s, t) = (source.spectrum(), target.spectrum());
                let (sd, td) = (source_geo.matrix(), target_geo.matrix());
                let r = fmap::refine(&s, &t, sd, td, initial.map(), params)
                    .map_err(|e| EngineError::stage(stage, &format!("{edge}{suffix}"), e))?;
                let mut out = map_outputs(store, &r.map, Some(r.fmap.as_ref()))?;
                out.insert("iterations".to_string(), store.put_value(&r.iterations)?);
                Ok(out)
            },
            |store, m| MapArtifact::open(store, m, (source.vertices(), target.vertices())),
        )
    }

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
        let stage = <StartSelectionStage as cycomatch_stages::Stage>::NAME;
        let desc = keys::start_selection(first.digest, second.digest, inputs, criterion)?;
        let (n_source, n_target) = (inputs.source.vertices(), inputs.target.vertices());
        self.cached(
            stage,
            &format!("{stage}/{edge}"),
            &desc,
            |store| {
                let (p1, p2) = (first.provenance(), second.provenance());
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
                self.verify_inputs(&read)?;
                let fail = |e| EngineError::stage(stage, &edge.to_string(), e);
                let (s, t) = (inputs.source.spectrum(), inputs.target.spectrum());
                let maps = [first, second];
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
            },
            |store, m| MapArtifact::open(store, m, (n_source, n_target)),
        )
    }

    /// ZoomOut from an initial map.
    pub fn zoomout(
        &self,
        edge: &EdgeName,
        initial: &MapArtifact,
        source: &EigenArtifact,
        target: &EigenArtifact,
        params: &ZoomOutParams,
    ) -> Result<MapArtifact, EngineError> {
        let stage = <ZoomOut as cycomatch_stages::Stage>::NAME;
        let pair = keys::PairDigests {
            initial: initial.digest,
            source_eigen: source.digest,
            target_eigen: target.digest,
        };
        let desc = keys::zoomout(&pair, params)?;
        self.cached(
            stage,
            &format!("{stage}/{edge}"),
            &desc,
            |store| {
                self.verify_inputs(&[
                    &initial.map_provenance,
                    &source.provenance,
                    &target.provenance,
                ])?;
                let (c, map) = fmap::zoomout(
                    &source.spectrum(),
                    &target.spectrum(),
                    initial.map(),
                    params,
                )
                .map_err(|e| EngineError::stage(stage, &edge.to_string(), e))?;
                map_outputs(store, &map, Some(c.as_ref()))
            },
            |store, m| MapArtifact::open(store, m, (source.vertices(), target.vertices())),
        )
    }
}
