//! Per-edge stages through the cache: the initial map and the refiners.

use super::artifacts::{row_major, EigenArtifact, GeodesicArtifact, MapArtifact, ShotArtifact};
use super::{keys, Engine, EngineError, ShapeInput};
use crate::pipeline::config::InitKind;
use cycomatch_cache::{BlobRef, Store};
use cycomatch_stages::fmap::{
    self, algorithm1::Algorithm1, zoomout::ZoomOut, Algorithm1Params, DescriptorFitParams,
    ZoomOutParams,
};
use cycomatch_stages::knn;
use faer::Mat;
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

/// The initial-map stage: SHOT nearest neighbours, or the descriptor fit.
pub struct InitialMap;

#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize, Default)]
pub struct InitialMapParams {
    pub method: InitKind,
    pub descriptor_fit: Option<DescriptorFitParams>,
    /// The fit's own stage version (`fmap::fit::DescriptorFit::VERSION`), so that bumping it
    /// invalidates fitted maps (absent for SHOT maps, whose keys it leaves as they were).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fit_version: Option<u32>,
}

impl cycomatch_stages::Stage for InitialMap {
    const NAME: &'static str = "initial_map";
    const VERSION: u32 = 1;
    type Params = InitialMapParams;
}

fn map_outputs(
    store: &Store,
    map: &[u32],
    fmap: Option<&Mat<f64>>,
) -> Result<BTreeMap<String, BlobRef>, EngineError> {
    let mut out = BTreeMap::from([("map".to_string(), store.put_array(map, &[map.len()])?)]);
    if let Some(c) = fmap {
        out.insert(
            "fmap".to_string(),
            store.put_array(&row_major(c.as_ref()), &[c.nrows(), c.ncols()])?,
        );
    }
    Ok(out)
}

/// Which start a multi-start Algorithm 1 kept (0: the initial map, 1: the alternative), and
/// the final mean distortion of each.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct StartChoice {
    pub chosen: usize,
    pub mean_distortions: Vec<f64>,
    /// Each start's coverage of the target (`fmap::multistart::coverage`).
    #[serde(default)]
    pub coverages: Vec<f64>,
}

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
        let stage = "given_map";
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
                map_outputs(store, &map, Some(&c))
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

    /// Algorithm 1 from an initial map, or from it and an alternative one (the refined map
    /// with the lower mean geodesic distortion is kept; `fmap::multistart`).
    #[allow(clippy::too_many_arguments)]
    pub fn algorithm1(
        &self,
        edge: &EdgeName,
        initial: &MapArtifact,
        alternative: Option<&MapArtifact>,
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
        let desc = keys::algorithm1(
            &pair,
            alternative.map(|a| a.digest),
            source_geo.digest,
            target_geo.digest,
            params,
        )?;
        self.cached(
            stage,
            &format!("{stage}/{edge}"),
            &desc,
            |store| {
                let fail = |e| EngineError::stage(stage, &edge.to_string(), e);
                let (s, t) = (source.spectrum(), target.spectrum());
                let (sd, td) = (source_geo.matrix(), target_geo.matrix());
                let (r, choice) = match alternative {
                    None => (
                        fmap::refine(&s, &t, sd, td, initial.map(), params).map_err(fail)?,
                        None,
                    ),
                    Some(a) => {
                        let starts = [initial.map(), a.map()];
                        let m = fmap::multistart::refine_best_of(
                            &s,
                            &t,
                            sd,
                            td,
                            &starts,
                            params,
                            keys::START_SELECTION,
                        )
                        .map_err(fail)?;
                        let choice = StartChoice {
                            chosen: m.chosen,
                            mean_distortions: m.distortions,
                            coverages: m.coverages,
                        };
                        (m.best, Some(choice))
                    }
                };
                let mut out = map_outputs(store, &r.map, Some(&r.fmap))?;
                out.insert("iterations".to_string(), store.put_value(&r.iterations)?);
                if let Some(choice) = choice {
                    out.insert("start".to_string(), store.put_value(&choice)?);
                }
                Ok(out)
            },
            |store, m| MapArtifact::open(store, m, (source.vertices(), target.vertices())),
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
                let (c, map) = fmap::zoomout(
                    &source.spectrum(),
                    &target.spectrum(),
                    initial.map(),
                    params,
                )
                .map_err(|e| EngineError::stage(stage, &edge.to_string(), e))?;
                map_outputs(store, &map, Some(&c))
            },
            |store, m| MapArtifact::open(store, m, (source.vertices(), target.vertices())),
        )
    }
}
