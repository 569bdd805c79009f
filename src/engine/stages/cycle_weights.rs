//! The `cycle_weights` stage: the cycle weights (Eq. 9), the importance sampling (Eqs. 10–11)
//! and the orientation of the sampled cycles (`cycles::weighted_cycles_of`), from the cycle
//! basis and `[cycles]`; it reads no map, so tuning the solve or the point maps reruns neither
//! it nor the basis. Output `cycles` (one small value: [`StoredCycles`]).

use super::collection::OnCollection;
use super::cycle_basis::{CycleBasis, CycleBasisArtifact};
use super::{name, value, KeyInputs, Outputs, PipelineStage, Scope};
use crate::engine::artifacts::{outputs_digest, ArtifactError};
use crate::engine::{keys, Engine, EngineError};
use cycomatch_cache::{Digest, KeyDescription, Manifest, Store};
use cycomatch_stages::cycles::{self, CycleWeightsParams, CycleWeightsStage, WeightedCycle};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The output of the `cycle_weights` stage (the name the one cycle stage used for it up to the
/// `cycle_basis` stage's version 2, so its digest, which the solve's key names, is unchanged).
const CYCLES: &str = "cycles";

/// For the collection, section `[cycles]`, from the cycle basis.
pub struct CycleWeights;

/// The sampled, oriented cycles Eq. 12 runs over, and what the weights achieved.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct StoredCycles {
    pub cycles: Vec<WeightedCycle>,
    /// `λ_max − λ_min` of the weighted cycle matrix at the weights found.
    pub weight_spread: f64,
}

/// The `cycle_weights` entry: what the solve and the point maps read.
pub struct CycleWeightsArtifact {
    pub digest: Digest,
    pub cycles: StoredCycles,
}

pub struct CycleWeightsInputs<'a> {
    pub on: &'a OnCollection<'a>,
    pub basis: &'a CycleBasisArtifact,
    pub params: &'a CycleWeightsParams,
}

impl PipelineStage for CycleWeights {
    type Marker = CycleWeightsStage;
    const SCOPE: Scope = Scope::Collection;
    const SECTION: Option<&'static str> = Some("cycles");
    const BARE_PARAMS: bool = false;
    const INPUTS: &'static [&'static str] = &[name::<CycleBasis>()];
    type Inputs<'a> = CycleWeightsInputs<'a>;
    type Artifact = CycleWeightsArtifact;

    fn target(_: &Self::Inputs<'_>) -> String {
        "collection".into()
    }

    fn describe(i: &Self::Inputs<'_>) -> Result<KeyDescription, EngineError> {
        keys::cycle_weights(&i.on.digests(), i.basis.digest, i.params)
    }

    /// Input: the cycle basis.
    fn key(k: &KeyInputs) -> Result<KeyDescription, EngineError> {
        keys::cycle_weights(
            &k.collection_digests(&[], &[]),
            k.input(0),
            &k.config.cycles,
        )
    }

    fn compute(_: &Engine, store: &Store, i: &Self::Inputs<'_>) -> Result<Outputs, EngineError> {
        let set = cycles::weighted_cycles_of(&i.on.graph, i.basis.basis.clone(), i.params)
            .map_err(|e| EngineError::stage(name::<Self>(), "the collection", e))?;
        let value = StoredCycles {
            cycles: set.cycles,
            weight_spread: set.weights.spread,
        };
        Ok(BTreeMap::from([(
            CYCLES.to_string(),
            store.put_value(&value)?,
        )]))
    }

    fn open(
        store: &Store,
        m: &Manifest,
        _: &Self::Inputs<'_>,
    ) -> Result<CycleWeightsArtifact, ArtifactError> {
        Ok(CycleWeightsArtifact {
            digest: outputs_digest(m),
            cycles: value(store, m, CYCLES)?,
        })
    }
}
