//! The `cycle_basis` stage: the cycle basis `C_sup`, `C_min` of the shape graph
//! (`cycles::cycle_basis`), from the graph alone, so that only a changed graph reruns it.
//! Output `basis` (one small value).

use super::collection::OnCollection;
use super::{value, KeyInputs, Outputs, PipelineStage, Scope};
use crate::engine::artifacts::{outputs_digest, ArtifactError};
use crate::engine::{keys, Engine, EngineError};
use cycomatch_cache::{Digest, KeyDescription, Manifest, Store};
use cycomatch_stages::cycles::{self, CycleBasisStage};
use std::collections::BTreeMap;

/// The output of the `cycle_basis` stage.
const BASIS: &str = "basis";

/// For the collection; no section, no input: the shape names and edge list are its parameters.
pub struct CycleBasis;

/// The `cycle_basis` entry.
pub struct CycleBasisArtifact {
    pub digest: Digest,
    pub basis: cycles::CycleBasis,
}

impl PipelineStage for CycleBasis {
    type Marker = CycleBasisStage;
    const SCOPE: Scope = Scope::Collection;
    const SECTION: Option<&'static str> = None;
    const BARE_PARAMS: bool = false;
    const INPUTS: &'static [&'static str] = &[];
    type Inputs<'a> = OnCollection<'a>;
    type Artifact = CycleBasisArtifact;

    fn target(_: &Self::Inputs<'_>) -> String {
        "collection".into()
    }

    fn describe(i: &Self::Inputs<'_>) -> Result<KeyDescription, EngineError> {
        keys::cycle_basis(&i.digests())
    }

    fn key(k: &KeyInputs) -> Result<KeyDescription, EngineError> {
        keys::cycle_basis(&k.collection_digests(&[], &[]))
    }

    fn compute(_: &Engine, store: &Store, i: &Self::Inputs<'_>) -> Result<Outputs, EngineError> {
        let basis = cycles::cycle_basis(&i.graph);
        Ok(BTreeMap::from([(
            BASIS.to_string(),
            store.put_value(&basis)?,
        )]))
    }

    fn open(
        store: &Store,
        m: &Manifest,
        _: &Self::Inputs<'_>,
    ) -> Result<CycleBasisArtifact, ArtifactError> {
        Ok(CycleBasisArtifact {
            digest: outputs_digest(m),
            basis: value(store, m, BASIS)?,
        })
    }
}
