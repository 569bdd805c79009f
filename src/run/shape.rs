//! One mesh's per-shape stages through the store, for callers that read the results themselves
//! (the Python bindings' `Mesh`, `python/`): each result is fully verified (the blob hashes) before it is
//! returned, since the caller reads its bytes, and an entry found damaged is quarantined and
//! recomputed, as the commands do (`Engine::verify_inputs`).

use crate::engine::{
    EigenArtifact, Engine, EngineError, GeodesicArtifact, Provenance, ShapeInput, ShotArtifact,
};
use crate::pipeline::PipelineConfig;
use std::path::Path;

/// A mesh file read as a shape named `name`, or by its file stem as `cycomatch match` names it.
pub fn load_shape(path: &Path, name: Option<&str>) -> anyhow::Result<ShapeInput> {
    let mesh = crate::io::read_mesh(path)?;
    let name = match name {
        Some(n) => n.to_string(),
        None => path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("shape")
            .to_string(),
    };
    Ok(ShapeInput::new(name, mesh))
}

/// The engine on the store `cache` (default `.cycomatch-cache` here; `CYCOMATCH_CACHE`
/// overrides it, as for `cycomatch match --cache`), opened as the commands open it (full verification of what is
/// read, read-only stores, an overlay: `overlay`, else `CYCOMATCH_CACHE_OVERLAY`).
pub fn open_engine(cache: Option<&Path>, overlay: Option<&Path>) -> anyhow::Result<Engine> {
    let dir = super::store::store_dir(cache);
    let overlay = cycomatch_cache::resolve_overlay_dir(overlay);
    Ok(Engine::new(super::store::open_for_compute(
        &dir,
        overlay.as_deref(),
    )?))
}

/// A shape's per-shape stages with one set of stage settings.
pub struct ShapeStages {
    pub engine: Engine,
    pub config: PipelineConfig,
}

impl ShapeStages {
    /// Settings from `overrides` (`eigenbasis.k=60`, as `--set` takes them) on the store of
    /// [`open_engine`].
    pub fn open(
        cache: Option<&Path>,
        overlay: Option<&Path>,
        overrides: &[String],
    ) -> anyhow::Result<ShapeStages> {
        let config = super::pair::settings(overrides)?;
        Ok(ShapeStages {
            engine: open_engine(cache, overlay)?,
            config,
        })
    }

    /// The eigenbasis (`[eigenbasis]`, with `k` when given), verified.
    pub fn eigenbasis(
        &self,
        shape: &ShapeInput,
        k: Option<usize>,
    ) -> anyhow::Result<EigenArtifact> {
        let mut params = self.config.eigenbasis.clone();
        if let Some(k) = k {
            params.k = k;
        }
        self.verified(|| self.engine.eigenbasis(shape, &params), |a| &a.provenance)
    }

    /// The all-pairs geodesic matrix and diameter (`[geodesics]`), verified.
    pub fn geodesics(&self, shape: &ShapeInput) -> anyhow::Result<GeodesicArtifact> {
        self.verified(
            || self.engine.geodesics(shape, &self.config.geodesics),
            |a| &a.provenance,
        )
    }

    /// The SHOT descriptors (`[shot]`), verified.
    pub fn shot(&self, shape: &ShapeInput) -> anyhow::Result<ShotArtifact> {
        self.verified(
            || self.engine.shot(shape, &self.config.shot),
            |a| &a.provenance,
        )
    }

    /// `stage()` until its outputs pass their full check (a damaged one is quarantined by the
    /// check, so the next call recomputes it), at most `MAX_PASSES` times.
    fn verified<T>(
        &self,
        stage: impl Fn() -> Result<T, EngineError>,
        provenance: impl Fn(&T) -> &Provenance,
    ) -> anyhow::Result<T> {
        let mut pass = 1;
        loop {
            let t = stage()?;
            match self.engine.verify_inputs(&[provenance(&t)]) {
                Ok(()) => return Ok(t),
                Err(EngineError::InputDamaged(_)) if pass < super::MAX_PASSES => {
                    pass += 1;
                    self.engine.counts.begin_pass();
                }
                Err(e) => return Err(e.into()),
            }
        }
    }
}
