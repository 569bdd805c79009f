//! The `initial_map` stage: SHOT nearest neighbours (each source vertex to the target vertex
//! with the nearest descriptor), or the descriptor fit (WKS, Laplacian and descriptor
//! commutativity, orientation; section `[descriptor_fit]`). One stage with the method among its
//! parameters; outputs `map` u32 [n_source], and for the fit `fmap` f64 [k_i, k_j].

use super::eigenbasis::Eigenbasis;
use super::shot::ShotStage;
use super::{map_outputs, name, KeyInputs, Outputs, PipelineStage, Scope};
use crate::engine::artifacts::{ArtifactError, EigenArtifact, MapArtifact, ShotArtifact};
use crate::engine::{keys, EdgeName, Engine, EngineError, ShapeInput};
use cycomatch_cache::{KeyDescription, Manifest, Store};
use cycomatch_stages::fmap::{self, initial::InitialMap, DescriptorFitParams};
use cycomatch_stages::knn;

/// Per edge, from both shapes' SHOT descriptors or from both eigenbases and meshes.
pub struct InitialMapStage;

/// One initial map, by method.
pub enum InitialInputs<'a> {
    Shot {
        edge: &'a EdgeName,
        source: &'a ShotArtifact,
        target: &'a ShotArtifact,
    },
    Fit {
        edge: &'a EdgeName,
        shapes: (&'a ShapeInput, &'a ShapeInput),
        source: &'a EigenArtifact,
        target: &'a EigenArtifact,
        fit: &'a DescriptorFitParams,
    },
}

impl InitialInputs<'_> {
    fn edge(&self) -> &EdgeName {
        match self {
            InitialInputs::Shot { edge, .. } | InitialInputs::Fit { edge, .. } => edge,
        }
    }
}

impl PipelineStage for InitialMapStage {
    type Marker = InitialMap;
    const SCOPE: Scope = Scope::Edge;
    const SECTION: Option<&'static str> = Some("descriptor_fit");
    const BARE_PARAMS: bool = false;
    const INPUTS: &'static [&'static str] = &[name::<ShotStage>(), name::<Eigenbasis>()];
    type Inputs<'a> = InitialInputs<'a>;
    type Artifact = MapArtifact;

    fn target(i: &Self::Inputs<'_>) -> String {
        i.edge().to_string()
    }

    fn describe(i: &Self::Inputs<'_>) -> Result<KeyDescription, EngineError> {
        match i {
            InitialInputs::Shot { source, target, .. } => {
                keys::initial_shot(source.digest, target.digest)
            }
            InitialInputs::Fit {
                shapes,
                source,
                target,
                fit,
                ..
            } => keys::initial_fit(
                &keys::FitDigests {
                    source_eigen: source.digest,
                    target_eigen: target.digest,
                    source_mesh: shapes.0.digest,
                    target_mesh: shapes.1.digest,
                },
                fit,
            ),
        }
    }

    /// The method is the one its inputs say: SHOT descriptors, or eigenbases for the fit.
    fn key(k: &KeyInputs) -> Result<KeyDescription, EngineError> {
        let (i, j) = k.edge();
        match k.input_stage(0) == name::<ShotStage>() {
            true => keys::initial_shot(k.input(0), k.input(1)),
            false => keys::initial_fit(
                &keys::FitDigests {
                    source_eigen: k.input(0),
                    target_eigen: k.input(1),
                    source_mesh: k.meshes[i],
                    target_mesh: k.meshes[j],
                },
                &k.config.descriptor_fit,
            ),
        }
    }

    fn compute(
        engine: &Engine,
        store: &Store,
        i: &Self::Inputs<'_>,
    ) -> Result<Outputs, EngineError> {
        let fail = |e: &dyn std::fmt::Display| {
            EngineError::stage(name::<Self>(), &i.edge().to_string(), e)
        };
        match i {
            InitialInputs::Shot { source, target, .. } => {
                engine.verify_inputs(&[&source.provenance, &target.provenance])?;
                let map = knn::nearest_neighbors(source.matrix(), target.matrix())
                    .map_err(|e| fail(&e))?;
                map_outputs(store, &map, None)
            }
            InitialInputs::Fit {
                shapes,
                source,
                target,
                fit,
                ..
            } => {
                engine.verify_inputs(&[&source.provenance, &target.provenance])?;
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
                .map_err(|e| fail(&e))?;
                map_outputs(store, &map, Some(c.as_ref()))
            }
        }
    }

    fn open(
        store: &Store,
        m: &Manifest,
        i: &Self::Inputs<'_>,
    ) -> Result<MapArtifact, ArtifactError> {
        let vertices = match i {
            InitialInputs::Shot { source, target, .. } => (source.vertices(), target.vertices()),
            InitialInputs::Fit { shapes, .. } => {
                (shapes.0.mesh.n_vertices(), shapes.1.mesh.n_vertices())
            }
        };
        MapArtifact::open(store, m, vertices)
    }
}

impl Engine {
    /// SHOT nearest neighbours (each source vertex to the target vertex with the nearest
    /// descriptor).
    pub fn initial_map_shot(
        &self,
        edge: &EdgeName,
        source: &ShotArtifact,
        target: &ShotArtifact,
    ) -> Result<MapArtifact, EngineError> {
        self.run_stage::<InitialMapStage>(&InitialInputs::Shot {
            edge,
            source,
            target,
        })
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
        self.run_stage::<InitialMapStage>(&InitialInputs::Fit {
            edge,
            shapes,
            source,
            target,
            fit,
        })
    }
}
