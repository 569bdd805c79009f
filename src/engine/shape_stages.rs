//! Per-shape stages through the cache: eigenbasis, geodesic distances, SHOT.

use super::artifacts::{EigenArtifact, GeodesicArtifact, ShotArtifact};
use super::{keys, Engine, EngineError, ShapeInput};
use cycomatch_stages::eigen::{self, EigenParams, EigenbasisStage};
use cycomatch_stages::geodesic::{GeodesicParams, Geodesics};
use cycomatch_stages::shot::{self, ShotParams};
use std::collections::BTreeMap;

impl Engine {
    pub fn eigenbasis(
        &self,
        shape: &ShapeInput,
        params: &EigenParams,
    ) -> Result<EigenArtifact, EngineError> {
        let stage = <EigenbasisStage as cycomatch_stages::Stage>::NAME;
        let desc = keys::eigenbasis(shape.digest, params)?;
        self.cached(
            stage,
            &format!("{stage}/{}", shape.name),
            &desc,
            |store| {
                let basis = eigen::eigenbasis(&shape.mesh, params)
                    .map_err(|e| EngineError::stage(stage, &shape.name, e))?;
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
            },
            EigenArtifact::open,
        )
    }

    pub fn geodesics(
        &self,
        shape: &ShapeInput,
        params: &GeodesicParams,
    ) -> Result<GeodesicArtifact, EngineError> {
        let stage = <Geodesics as cycomatch_stages::Stage>::NAME;
        if params.samples > 0 {
            return Err(EngineError::stage(
                stage,
                &shape.name,
                "geodesics.samples > 0 has no full matrix: read it with Engine::sampled_geodesics",
            ));
        }
        let desc = keys::geodesics(shape.digest, params)?;
        self.cached(
            stage,
            &format!("{stage}/{}", shape.name),
            &desc,
            |store| {
                let matrix = Geodesics::run(&shape.mesh, params)
                    .map_err(|e| EngineError::stage(stage, &shape.name, e))?;
                let n = shape.mesh.n_vertices();
                let diameter = cycomatch_stages::geodesic::diameter(&matrix) as f64;
                Ok(BTreeMap::from([
                    ("distances".to_string(), store.put_array(&matrix, &[n, n])?),
                    ("diameter".to_string(), store.put_array(&[diameter], &[1])?),
                ]))
            },
            GeodesicArtifact::open,
        )
    }

    pub fn shot(
        &self,
        shape: &ShapeInput,
        params: &ShotParams,
    ) -> Result<ShotArtifact, EngineError> {
        let stage = <shot::Shot as cycomatch_stages::Stage>::NAME;
        let desc = keys::shot(shape.digest, params)?;
        self.cached(
            stage,
            &format!("{stage}/{}", shape.name),
            &desc,
            |store| {
                let d = shot::shot(&shape.mesh, params)
                    .map_err(|e| EngineError::stage(stage, &shape.name, e))?;
                Ok(BTreeMap::from([(
                    "descriptors".to_string(),
                    store.put_array(&d.values, &[d.n, d.dim])?,
                )]))
            },
            ShotArtifact::open,
        )
    }
}
