//! The `geodesics` stage in its sampled form (`[geodesics] samples = N`, docs/algorithm.md
//! §2b): the same marker (name and version) and key function as `geodesics.rs`, whose key
//! differs by the `samples` parameter, and whose outputs are `samples` u32 [s], `distances` f32 [s, n] (row r from `samples[r]`),
//! `nearest` u32 [n] (each vertex's cell) and `diameter` f64 [1] (the sampled lower bound).

use super::geodesics::GeodesicsStage;
use super::{name, KeyInputs, OnShape, Outputs, PipelineStage, Scope};
use crate::engine::artifacts::{output, outputs_digest, shape_error, ArtifactError, Provenance};
use crate::engine::{Engine, EngineError, ShapeInput};
use cycomatch_cache::{ArrayBlob, Digest, KeyDescription, Manifest, Store};
use cycomatch_stages::geodesic::{GeodesicParams, Geodesics, SampledDistances};
use std::collections::BTreeMap;

/// Sampled geodesics as they live in the store (memory-mapped).
pub struct SampledGeodesicArtifact {
    pub digest: Digest,
    pub provenance: Provenance,
    samples: ArrayBlob<u32>,
    distances: ArrayBlob<f32>,
    nearest: ArrayBlob<u32>,
    pub diameter: f64,
}

impl SampledGeodesicArtifact {
    pub fn open(store: &Store, m: &Manifest) -> Result<Self, ArtifactError> {
        let samples = output::<u32>(store, m, "samples")?;
        let distances = output::<f32>(store, m, "distances")?;
        let nearest = output::<u32>(store, m, "nearest")?;
        let diameter = output::<f64>(store, m, "diameter")?;
        let expected = format!("[{}, {}]", samples.len(), nearest.len());
        if distances.shape() != [samples.len(), nearest.len()] || diameter.len() != 1 {
            return Err(shape_error(m, "distances", distances.shape(), expected));
        }
        SampledDistances::new(samples.as_slice(), distances.as_slice(), nearest.as_slice())
            .map_err(|e| ArtifactError::Corrupt {
                key: m.key.to_hex(),
                output: "nearest".into(),
                digest: nearest.digest(),
                detail: e.to_string(),
            })?;
        Ok(SampledGeodesicArtifact {
            digest: outputs_digest(m),
            provenance: Provenance::of(m, &["samples", "distances", "nearest", "diameter"]),
            diameter: diameter[0],
            samples,
            distances,
            nearest,
        })
    }

    pub fn view(&self) -> SampledDistances<'_> {
        SampledDistances::new(
            self.samples.as_slice(),
            self.distances.as_slice(),
            self.nearest.as_slice(),
        )
        .expect("checked on open")
    }
}

/// The `geodesics` stage with `samples > 0`: one stage with [`GeodesicsStage`] (its row in
/// the table), stored and opened in the sampled layout.
pub struct SampledGeodesics;

impl PipelineStage for SampledGeodesics {
    type Marker = Geodesics;
    const SCOPE: Scope = GeodesicsStage::SCOPE;
    const SECTION: Option<&'static str> = GeodesicsStage::SECTION;
    const BARE_PARAMS: bool = GeodesicsStage::BARE_PARAMS;
    const INPUTS: &'static [&'static str] = GeodesicsStage::INPUTS;
    type Inputs<'a> = OnShape<'a, GeodesicParams>;
    type Artifact = SampledGeodesicArtifact;

    fn target(i: &Self::Inputs<'_>) -> String {
        GeodesicsStage::target(i)
    }

    fn describe(i: &Self::Inputs<'_>) -> Result<KeyDescription, EngineError> {
        GeodesicsStage::describe(i)
    }

    fn key(k: &KeyInputs) -> Result<KeyDescription, EngineError> {
        GeodesicsStage::key(k)
    }

    fn compute(_: &Engine, store: &Store, i: &Self::Inputs<'_>) -> Result<Outputs, EngineError> {
        let g = Geodesics::run_sampled(&i.shape.mesh, i.params)
            .map_err(|e| EngineError::stage(name::<Self>(), &i.shape.name, e))?;
        let (s, n) = (g.samples.len(), g.nearest.len());
        let diameter = g.view().diameter();
        Ok(BTreeMap::from([
            ("samples".to_string(), store.put_array(&g.samples, &[s])?),
            (
                "distances".to_string(),
                store.put_array(&g.distances, &[s, n])?,
            ),
            ("nearest".to_string(), store.put_array(&g.nearest, &[n])?),
            ("diameter".to_string(), store.put_array(&[diameter], &[1])?),
        ]))
    }

    fn open(
        store: &Store,
        m: &Manifest,
        _: &Self::Inputs<'_>,
    ) -> Result<SampledGeodesicArtifact, ArtifactError> {
        SampledGeodesicArtifact::open(store, m)
    }
}

impl Engine {
    /// The sampled geodesics of `shape` (`params.samples > 0`).
    pub fn sampled_geodesics(
        &self,
        shape: &ShapeInput,
        params: &GeodesicParams,
    ) -> Result<SampledGeodesicArtifact, EngineError> {
        self.run_stage::<SampledGeodesics>(&OnShape { shape, params })
    }
}
