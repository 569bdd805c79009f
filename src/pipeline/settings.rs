//! Stage settings without a collection: the defaults of `docs/algorithm.md` with `--set`-style
//! overrides, checked exactly like a pipeline file (unknown keys and bad values name the key).
//! What `cycomatch match` and the library's one-mesh and one-pair calls use.

use super::config::PipelineConfig;
use super::load::{apply_overrides, PipelineError};
use std::path::Path;

/// The stage settings given by `overrides` (`refine.alpha=0.4`, as `--set` takes them).
/// Per-shape overrides (`shapes.*`) are refused: they belong to pipelines.
pub fn stage_settings(overrides: &[String]) -> Result<PipelineConfig, PipelineError> {
    let at = Path::new("--set");
    let text = apply_overrides("[collection]\nsynthetic = {}\n", overrides, at)?;
    let invalid = |message: String| PipelineError::Invalid {
        path: at.to_path_buf(),
        message,
    };
    let config: PipelineConfig = toml::from_str(&text).map_err(|e| invalid(e.to_string()))?;
    if !config.shapes.is_empty() {
        return Err(invalid(
            "shapes.*: per-shape overrides belong to pipelines (`cycomatch run PIPELINE`); \
             `match` runs both shapes with the same [eigenbasis], [geodesics] and [shot]"
                .into(),
        ));
    }
    Ok(config)
}
