//! The `eigenbasis` stage: the first k eigenpairs of a shape's cotangent Laplacian with its
//! Meyer mass (`stages::eigen`). Outputs `values` f64 [k], `vectors` f64 [k, n] (row-major
//! [k, n] is faer's column-major n × k, viewed in place), `mass` f64 [n].

use super::{name, KeyInputs, OnShape, Outputs, PipelineStage, Scope};
use crate::engine::artifacts::{ArtifactError, EigenArtifact};
use crate::engine::{keys, Engine, EngineError, ShapeInput};
use cycomatch_cache::{KeyDescription, Manifest, Store};
use cycomatch_stages::eigen::{self, EigenParams, EigenbasisStage};
use std::collections::BTreeMap;

/// Section `[eigenbasis]`, per shape, from the mesh alone.
pub struct Eigenbasis;

impl PipelineStage for Eigenbasis {
    type Marker = EigenbasisStage;
    const SCOPE: Scope = Scope::Shape;
    const SECTION: Option<&'static str> = Some("eigenbasis");
    const BARE_PARAMS: bool = true;
    const INPUTS: &'static [&'static str] = &[];
    type Inputs<'a> = OnShape<'a, EigenParams>;
    type Artifact = EigenArtifact;

    fn target(i: &Self::Inputs<'_>) -> String {
        i.shape.name.clone()
    }

    fn describe(i: &Self::Inputs<'_>) -> Result<KeyDescription, EngineError> {
        keys::eigenbasis(i.shape.digest, i.params)
    }

    fn key(k: &KeyInputs) -> Result<KeyDescription, EngineError> {
        let (mesh, p) = k.shape();
        keys::eigenbasis(mesh, &p.eigenbasis)
    }

    fn compute(_: &Engine, store: &Store, i: &Self::Inputs<'_>) -> Result<Outputs, EngineError> {
        let basis = eigen::eigenbasis(&i.shape.mesh, i.params)
            .map_err(|e| EngineError::stage(name::<Self>(), &i.shape.name, e))?;
        let (n, k) = (basis.vectors.nrows(), basis.vectors.ncols());
        let mut columns = Vec::with_capacity(n * k);
        for c in 0..k {
            columns.extend(basis.vectors.col(c).iter().copied());
        }
        Ok(BTreeMap::from([
            ("values".to_string(), store.put_array(&basis.values, &[k])?),
            ("vectors".to_string(), store.put_array(&columns, &[k, n])?),
            ("mass".to_string(), store.put_array(&basis.mass, &[n])?),
        ]))
    }

    fn open(
        store: &Store,
        m: &Manifest,
        _: &Self::Inputs<'_>,
    ) -> Result<EigenArtifact, ArtifactError> {
        EigenArtifact::open(store, m)
    }
}

impl Engine {
    /// The eigenbasis of `shape` with `params`.
    pub fn eigenbasis(
        &self,
        shape: &ShapeInput,
        params: &EigenParams,
    ) -> Result<EigenArtifact, EngineError> {
        self.run_stage::<Eigenbasis>(&OnShape { shape, params })
    }
}
