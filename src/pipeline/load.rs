//! Reading a pipeline file, applying `--set` overrides, and resolving its paths.

use super::config::{PipelineConfig, RefinerKind};
use super::overrides::toml_key;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// The built-in pipeline `cycomatch run` uses when given none: the synthetic collection.
pub const BUILTIN_DEMO: &str = include_str!("../../pipelines/demo.toml");

#[derive(Debug, Error)]
pub enum PipelineError {
    #[error("{path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("--set {arg:?}: {message}")]
    Override { arg: String, message: String },
}

/// A loaded pipeline: the checked configuration and the folder its relative paths start from.
#[derive(Debug, Clone)]
pub struct Pipeline {
    pub config: PipelineConfig,
    /// The file it came from (`None` for the built-in demo).
    pub file: Option<PathBuf>,
    /// Relative paths in the file are relative to this folder.
    pub base_dir: PathBuf,
    /// The name used in run records and output folders.
    pub name: String,
}

impl Pipeline {
    /// Loads `path` (or the built-in demo when `None`), with `overrides` (`key.path=value`).
    pub fn load(path: Option<&Path>, overrides: &[String]) -> Result<Pipeline, PipelineError> {
        let (text, shown, base_dir, stem) = match path {
            Some(p) => {
                let text = std::fs::read_to_string(p).map_err(|source| PipelineError::Read {
                    path: p.to_path_buf(),
                    source,
                })?;
                let base = p
                    .parent()
                    .filter(|d| !d.as_os_str().is_empty())
                    .unwrap_or(Path::new("."))
                    .to_path_buf();
                let stem = p
                    .file_stem()
                    .and_then(|s| s.to_str())
                    .unwrap_or("pipeline")
                    .to_string();
                (text, p.to_path_buf(), base, stem)
            }
            None => (
                BUILTIN_DEMO.to_string(),
                PathBuf::from("<built-in demo pipeline>"),
                PathBuf::from("."),
                "demo".to_string(),
            ),
        };
        let (config, text) = config_from(&text, overrides, &shown)?;
        check(&config, &shown)?;
        check_overrides(&config, &shown, &text, overrides)?;
        let name = config.name.clone().unwrap_or(stem);
        Ok(Pipeline {
            config,
            file: path.map(Path::to_path_buf),
            base_dir,
            name,
        })
    }

    /// A path from the file, made relative to the pipeline's folder.
    pub fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base_dir.join(p)
        }
    }

    /// The store folder: `CYCOMATCH_CACHE`, else `[cache] dir`, else `.cycomatch-cache` beside the file.
    pub fn store_dir(&self) -> PathBuf {
        let default = self.resolve(
            self.config
                .cache
                .dir
                .as_deref()
                .unwrap_or(Path::new(".cycomatch-cache")),
        );
        cycomatch_cache::resolve_store_dir(&default)
    }

    /// The export folder: `[export] dir`, else `<name>-out` beside the file.
    pub fn export_dir(&self) -> PathBuf {
        match &self.config.export.dir {
            Some(d) => self.resolve(d),
            None => self.base_dir.join(format!("{}-out", self.name)),
        }
    }
}

/// Checks that serde cannot express: values in range, combinations that make sense.
fn check(c: &PipelineConfig, path: &Path) -> Result<(), PipelineError> {
    let invalid = |message: String| {
        Err(PipelineError::Invalid {
            path: path.to_path_buf(),
            message,
        })
    };
    match (&c.collection.dir, &c.collection.synthetic) {
        (None, None) => return invalid("[collection] needs either `dir` (a folder of meshes) or `synthetic` (the built-in collection)".into()),
        (Some(_), Some(_)) => return invalid("[collection] has both `dir` and `synthetic`: choose one".into()),
        _ => {}
    }
    if c.pairwise.refiners.is_empty() {
        return invalid(
            "[pairwise] refiners is empty: list at least one of \"algorithm1\", \"zoomout\"".into(),
        );
    }
    let uses = |r| c.pairwise.refiners.contains(&r);
    if uses(RefinerKind::Algorithm1) && c.refine.k > c.eigenbasis.k {
        return invalid(format!(
            "refine.k = {} needs at least that many eigenpairs, but eigenbasis.k = {}",
            c.refine.k, c.eigenbasis.k
        ));
    }
    if uses(RefinerKind::Zoomout) && c.zoomout.k_end > c.eigenbasis.k {
        return invalid(format!(
            "zoomout.k_end = {} exceeds eigenbasis.k = {}",
            c.zoomout.k_end, c.eigenbasis.k
        ));
    }
    // (A per-shape override with samples is stopped by the engine: `Engine::geodesics`.)
    if c.geodesics.samples > 0 {
        return invalid(
            "geodesics.samples (large shapes through sampled geodesics) is supported by \
             `cycomatch match` only so far; a pipeline's edges and evaluation read full matrices"
                .into(),
        );
    }
    // The solve checks these too, but a cached solve does not run, and the point maps' own
    // parameters (latent_*, repair_*) would then reach their stage unchecked.
    if c.consistency.enabled {
        if let Err(e) = c.consistency.params().check() {
            return invalid(e.to_string());
        }
    }
    if c.run.max_concurrent_geodesics == 0 {
        return invalid("run.max_concurrent_geodesics must be at least 1".into());
    }
    if c.run.workers == Some(0) {
        return invalid("run.workers must be at least 1".into());
    }
    Ok(())
}

/// Checks every per-shape override (`[shapes.<name>.<section>]`) as its global section is
/// checked, and that a shape's own eigenbasis still has the eigenpairs its edges need. Errors
/// name the key and where it was written: the line of the file, or the `--set` argument.
///
/// A shape with fewer eigenpairs than an edge stage's k is an error, not a truncation: the
/// refiners (refine.k, zoomout.k_end) and the descriptor fit (descriptor_fit.k) compute a
/// k × k map from the leading k eigenfunctions of *both* shapes, so cutting k on one shape
/// would silently change the size of every map of its edges (and the consistency stage
/// would then see maps of different sizes). The consistency stage itself needs no check: it
/// refines the leading min(consistency.k, map size) block of each map, whatever the bases.
fn check_overrides(
    c: &PipelineConfig,
    path: &Path,
    text: &str,
    set: &[String],
) -> Result<(), PipelineError> {
    let at = |key_path: &str, span: Option<std::ops::Range<usize>>, message: String| {
        if let Some(arg) = set_argument(set, key_path) {
            return PipelineError::Override {
                arg: arg.clone(),
                message,
            };
        }
        let message = match span {
            Some(span) => format!("{}: {message}", line_of(text, span.start)),
            None => message,
        };
        PipelineError::Invalid {
            path: path.to_path_buf(),
            message,
        }
    };
    for shape in c.shapes.keys() {
        let p = c.shape_params(shape).map_err(|e| {
            let span = c.override_span(shape, &e.section, e.key.as_deref());
            at(&e.path(), span, e.to_string())
        })?;
        if !p.is_overridden("eigenbasis", "k") {
            continue;
        }
        let k = p.eigenbasis.k;
        let uses = |r| c.pairwise.refiners.contains(&r);
        let needs = [
            (
                uses(RefinerKind::Algorithm1),
                RefinerKind::Algorithm1.name(),
                "refine.k",
                c.refine.k,
            ),
            (
                uses(RefinerKind::Zoomout),
                RefinerKind::Zoomout.name(),
                "zoomout.k_end",
                c.zoomout.k_end,
            ),
        ];
        if let Some((_, stage, key, need)) = needs.iter().find(|(on, _, _, need)| *on && k < *need)
        {
            let override_key = super::overrides::key_path(shape, "eigenbasis", "k");
            return Err(at(
                &override_key,
                c.override_span(shape, "eigenbasis", Some("k")),
                format!(
                    "`{override_key}` = {k} gives {shape:?} {k} eigenpairs, but the {stage} stage \
                     on its edges uses {key} = {need} eigenfunctions of both shapes: raise the \
                     override to at least {need} or lower {key}"
                ),
            ));
        }
        // The fit's WKS descriptors use min(descriptor_k, k) eigenpairs of each shape: with
        // different counts on the two sides of an edge they would not describe the same thing.
        let used = |k: usize| c.descriptor_fit.descriptor_k.min(k);
        if c.pairwise.init.uses_fit() && used(k) != used(c.eigenbasis.k) {
            let override_key = super::overrides::key_path(shape, "eigenbasis", "k");
            return Err(at(
                &override_key,
                c.override_span(shape, "eigenbasis", Some("k")),
                format!(
                    "`{override_key}` = {k}: the descriptor fit (init = \"descriptor_fit\") would \
                     compute {shape:?}'s descriptors from {} eigenpairs and the other shapes' from \
                     {}; set descriptor_fit.descriptor_k to at most {}",
                    used(k),
                    used(c.eigenbasis.k),
                    k.min(c.eigenbasis.k)
                ),
            ));
        }
    }
    Ok(())
}

/// `line N (`text`)` for a byte offset of `text`.
fn line_of(text: &str, offset: usize) -> String {
    let before = &text[..offset.min(text.len())];
    let n = before.matches('\n').count() + 1;
    let line = text.lines().nth(n - 1).unwrap_or_default().trim();
    format!("line {n} (`{line}`)")
}

/// The `--set` argument that wrote `key_path` (or a key under it), if one did.
fn set_argument<'a>(set: &'a [String], key_path: &str) -> Option<&'a String> {
    set.iter().rev().find(|arg| {
        let Some((key, _)) = arg.split_once('=') else {
            return false;
        };
        let Ok(parts) = toml_edit::Key::parse(key.trim()) else {
            return false;
        };
        let dotted: Vec<String> = parts.iter().map(|k| toml_key(k.get())).collect();
        let dotted = dotted.join(".");
        dotted == key_path || dotted.starts_with(&format!("{key_path}."))
    })
}

/// The configuration of `base` (a pipeline's text, named `shown` in errors) with `overrides`
/// applied, and the text it was read from. A value or key that one `--set` argument makes
/// wrong on its own is that argument's error, with the reader's message alone: the line of the
/// merged text a TOML error points to is not one the user wrote (for `match` the whole text is
/// generated). Mistakes in the file itself keep their line.
pub fn config_from(
    base: &str,
    overrides: &[String],
    shown: &Path,
) -> Result<(PipelineConfig, String), PipelineError> {
    let text = apply_overrides(base, overrides, shown)?;
    match toml::from_str(&text) {
        Ok(config) => Ok((config, text)),
        Err(e) => Err(
            blame_override(base, overrides, shown).unwrap_or(PipelineError::Invalid {
                path: shown.to_path_buf(),
                message: e.to_string(),
            }),
        ),
    }
}

/// The first `--set` argument that, applied alone to `base`, makes it unreadable as a
/// configuration (when `base` itself reads), as that argument's error.
fn blame_override(base: &str, overrides: &[String], shown: &Path) -> Option<PipelineError> {
    if overrides.is_empty() || toml::from_str::<PipelineConfig>(base).is_err() {
        return None;
    }
    overrides.iter().find_map(|arg| {
        let alone = apply_overrides(base, std::slice::from_ref(arg), shown).ok()?;
        let e = toml::from_str::<PipelineConfig>(&alone).err()?;
        Some(PipelineError::Override {
            arg: arg.clone(),
            message: e.message().to_string(),
        })
    })
}

/// Applies `key.path=value` overrides to the TOML text, keeping its other lines (and so the
/// line numbers of errors elsewhere) as they were.
pub fn apply_overrides(
    text: &str,
    overrides: &[String],
    path: &Path,
) -> Result<String, PipelineError> {
    if overrides.is_empty() {
        return Ok(text.to_string());
    }
    let mut doc: toml_edit::DocumentMut =
        text.parse()
            .map_err(|e: toml_edit::TomlError| PipelineError::Invalid {
                path: path.to_path_buf(),
                message: e.to_string(),
            })?;
    for arg in overrides {
        let bad = |message: &str| PipelineError::Override {
            arg: arg.clone(),
            message: message.to_string(),
        };
        let (key, value) = arg
            .split_once('=')
            .ok_or_else(|| bad("expected KEY=VALUE, e.g. refine.alpha=0.4"))?;
        // A TOML dotted key, so a shape name with spaces or dots can be quoted:
        // shapes."cat 2".shot.radius_factor=0.08
        let keys = toml_edit::Key::parse(key.trim()).map_err(|_| {
            bad(
                "cannot read the key: write section.key, e.g. collection.dir, quoting a part \
                 with spaces or dots: shapes.\"cat 2\".shot.radius_factor=0.08",
            )
        })?;
        let parts: Vec<&str> = keys.iter().map(|k| k.get()).collect();
        if parts.is_empty() || parts.iter().any(|p| p.is_empty()) {
            return Err(bad(
                "the key has an empty part: write section.key, e.g. collection.dir",
            ));
        }
        let value = value.trim();
        let parsed: toml_edit::Value = value
            .parse()
            .unwrap_or_else(|_| toml_edit::Value::from(value));
        let mut table = doc.as_table_mut();
        for part in &parts[..parts.len() - 1] {
            let entry = table
                .entry(part)
                .or_insert_with(|| toml_edit::Item::Table(toml_edit::Table::new()));
            if let Some(inline) = entry.as_inline_table().cloned() {
                *entry = toml_edit::Item::Table(inline.into_table());
            }
            table = entry
                .as_table_mut()
                .ok_or_else(|| bad(&format!("`{part}` is a value, not a section")))?;
        }
        table.insert(parts[parts.len() - 1], toml_edit::Item::Value(parsed));
    }
    Ok(doc.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The consistency parameters are checked when the pipeline loads (here the latent solver's
    /// objective tolerance): the solve that also checks them may be a cache hit, and its key does
    /// not hold the point maps' parameters.
    #[test]
    fn a_latent_objective_tolerance_outside_0_1_is_refused_when_loading() {
        for bad in ["1.0", "-0.001", "2"] {
            let set = format!("consistency.latent_objective_tolerance={bad}");
            let Err(err) = Pipeline::load(None, &[set]) else {
                panic!("{bad} was accepted");
            };
            let err = err.to_string();
            assert!(
                err.contains("consistency.latent_objective_tolerance") && err.contains("[0, 1)"),
                "{err}"
            );
        }
        let ok = ["consistency.latent_objective_tolerance=0.0".to_string()];
        let p = Pipeline::load(None, &ok).unwrap();
        assert_eq!(p.config.consistency.latent_objective_tolerance, 0.0);
    }
}
