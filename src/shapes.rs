//! One mesh's per-shape stages through the store, for callers other than the command line (the
//! Python bindings, `python/`): each result is fully verified (the blob hashes) before it is
//! returned, since the caller reads its bytes, and an entry found damaged is quarantined and
//! recomputed, as the commands do (`Engine::verify_inputs`).

use crate::engine::{
    EigenArtifact, Engine, EngineError, GeodesicArtifact, Provenance, ShapeInput, ShotArtifact,
};
use crate::pipeline::PipelineConfig;
use anyhow::Context;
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

/// The store a caller outside a pipeline uses: `cache`, or `.cycomatch-cache` in the working
/// directory, either overridden by `CYCOMATCH_CACHE` (as for `cycomatch match --cache`).
pub fn store_dir(cache: Option<&Path>) -> std::path::PathBuf {
    cycomatch_cache::resolve_store_dir(cache.unwrap_or(Path::new(".cycomatch-cache")))
}

/// The engine on that store, opened as the commands open it (full verification of what is
/// read, read-only stores, an overlay: `overlay`, else `CYCOMATCH_CACHE_OVERLAY`).
pub fn open_engine(cache: Option<&Path>, overlay: Option<&Path>) -> anyhow::Result<Engine> {
    let dir = store_dir(cache);
    let overlay = cycomatch_cache::resolve_overlay_dir(overlay);
    let store = crate::engine::open_store(&dir, overlay.as_deref())
        .with_context(|| format!("opening the cache at {}", dir.display()))?;
    Ok(Engine::new(store))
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
        let config = crate::pipeline::settings::stage_settings(overrides)?;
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
                Err(EngineError::InputDamaged(_)) if pass < crate::run::MAX_PASSES => {
                    pass += 1;
                    self.engine.counts.begin_pass();
                }
                Err(e) => return Err(e.into()),
            }
        }
    }
}
