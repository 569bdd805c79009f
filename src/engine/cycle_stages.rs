//! The first two collection stages, which read the graph and `[cycles]` but no map, so that
//! tuning the solve or the point maps (`engine/consistency_stages.rs`) reruns neither:
//!
//! 1. `cycle_basis`: the cycle basis `C_sup`, `C_min` of the shape graph (`cycles::cycle_basis`),
//!    from the graph alone;
//! 2. `cycle_weights`: the cycle weights (Eq. 9), the importance sampling (Eqs. 10–11) and the
//!    orientation of the sampled cycles (`cycles::weighted_cycles_of`), from the basis and
//!    `[cycles]`.
//!
//! Changing `cycles.weights.*` or `cycles.sampling.*` reruns step 2 and what follows (the solve
//! and the point maps, unless the new cycles are byte-identical); only a changed graph reruns
//! step 1.

use super::artifacts::{outputs_digest, ArtifactError};
use super::keys::{self, CollectionDigests};
use super::{Engine, EngineError};
use cycomatch_cache::{Digest, Manifest, Store};
use cycomatch_stages::cycles::{self, CycleBasis, CycleWeightsParams, ShapeGraph, WeightedCycle};
use cycomatch_stages::Stage;
use serde::{de::DeserializeOwned, Deserialize, Serialize};
use std::collections::BTreeMap;

/// The output of the `cycle_basis` stage.
const BASIS: &str = "basis";
/// The output of the `cycle_weights` stage (the name the one cycle stage used for it up to the
/// `cycle_basis` stage's version 2, so its digest, which the solve's key names, is unchanged).
const CYCLES: &str = "cycles";

/// The sampled, oriented cycles Eq. 12 runs over, and what the weights achieved.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct StoredCycles {
    pub cycles: Vec<WeightedCycle>,
    /// `λ_max − λ_min` of the weighted cycle matrix at the weights found.
    pub weight_spread: f64,
}

/// The `cycle_basis` entry.
pub struct CycleBasisArtifact {
    pub digest: Digest,
    pub basis: CycleBasis,
}

/// The `cycle_weights` entry: what the solve and the point maps read.
pub struct CycleWeightsArtifact {
    pub digest: Digest,
    pub cycles: StoredCycles,
}

/// The one small value `output` of entry `m`, decoded (`get_value` verifies the blob first).
fn value<T: DeserializeOwned>(
    store: &Store,
    m: &Manifest,
    output: &str,
) -> Result<T, ArtifactError> {
    let r = m
        .outputs
        .get(output)
        .ok_or_else(|| ArtifactError::MissingOutput {
            key: m.key.to_hex(),
            stage: m.description.stage.clone(),
            output: output.into(),
        })?;
    Ok(store.get_value(r)?)
}

impl Engine {
    /// The cycle basis of `graph` (whose shape names and edges `c` gives).
    pub(super) fn cycle_basis(
        &self,
        c: &CollectionDigests,
        graph: &ShapeGraph,
    ) -> Result<CycleBasisArtifact, EngineError> {
        let stage = cycles::CycleBasisStage::NAME;
        let desc = keys::cycle_basis(c)?;
        self.cached(
            stage,
            &format!("{stage}/collection"),
            &desc,
            |store| {
                let basis = cycles::cycle_basis(graph);
                Ok(BTreeMap::from([(
                    BASIS.to_string(),
                    store.put_value(&basis)?,
                )]))
            },
            |store, m| {
                Ok(CycleBasisArtifact {
                    digest: outputs_digest(m),
                    basis: value(store, m, BASIS)?,
                })
            },
        )
    }

    /// The weighted, sampled, oriented cycles on `basis`.
    pub(super) fn cycle_weights(
        &self,
        c: &CollectionDigests,
        graph: &ShapeGraph,
        basis: &CycleBasisArtifact,
        params: &CycleWeightsParams,
    ) -> Result<CycleWeightsArtifact, EngineError> {
        let stage = cycles::CycleWeightsStage::NAME;
        let desc = keys::cycle_weights(c, basis.digest, params)?;
        self.cached(
            stage,
            &format!("{stage}/collection"),
            &desc,
            |store| {
                let set = cycles::weighted_cycles_of(graph, basis.basis.clone(), params)
                    .map_err(|e| EngineError::stage(stage, "the collection", e))?;
                let value = StoredCycles {
                    cycles: set.cycles,
                    weight_spread: set.weights.spread,
                };
                Ok(BTreeMap::from([(
                    CYCLES.to_string(),
                    store.put_value(&value)?,
                )]))
            },
            |store, m| {
                Ok(CycleWeightsArtifact {
                    digest: outputs_digest(m),
                    cycles: value(store, m, CYCLES)?,
                })
            },
        )
    }
}
