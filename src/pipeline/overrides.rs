//! Per-shape parameter overrides: `[shapes.<name>.<stage>]` tables that replace some keys of
//! the global `[eigenbasis]`, `[geodesics]` or `[shot]` section for one shape.
//!
//! Collections are rarely uniform: one scan is noisier, bigger or has a boundary and needs its
//! own eigen-solver tolerance or SHOT radius. Only the per-shape stages take overrides: an
//! edge stage sees two shapes and a collection stage all of them, so "this shape's Algorithm 1
//! parameters" has no meaning.
//!
//! An override is partial: the keys it gives replace the global section's, the others are the
//! global section's. Each key is checked against exactly what the global section accepts (the
//! keys of the section's serialised parameters, and the section type's own deserialisation for
//! the value), so a key valid in `[eigenbasis]` is valid in `[shapes.x.eigenbasis]` and nothing
//! else is.
//!
//! [`PipelineConfig::shape_params`] is the one place that turns the configuration into the
//! parameters a shape's stages run with. The scheduler, the dry run (`status`, `cache why`)
//! and the DOT graph all call it, so they can never disagree; the per-shape parameters then
//! simply enter that shape's cache keys (`engine::keys`), and everything downstream of a
//! changed output reruns through the usual input digests.

use super::config::PipelineConfig;
use crate::stages::eigen::EigenParams;
use crate::stages::geodesic::GeodesicParams;
use crate::stages::shot::ShotParams;
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::collections::BTreeMap;
use thiserror::Error;

/// The sections that take per-shape overrides: the per-shape stages' (each stated in its stage's
/// definition, `engine::stages`).
pub const PER_SHAPE_SECTIONS: [&str; 3] = [EIGENBASIS, GEODESICS, SHOT];

const EIGENBASIS: &str = section::<crate::engine::stages::eigenbasis::Eigenbasis>();
const GEODESICS: &str = section::<crate::engine::stages::geodesics::GeodesicsStage>();
const SHOT: &str = section::<crate::engine::stages::shot::ShotStage>();

/// A per-shape stage's section.
const fn section<S: crate::engine::stages::PipelineStage>() -> &'static str {
    match S::SECTION {
        Some(s) => s,
        None => panic!("a per-shape stage has a section"),
    }
}

/// `[shapes]` as written: shape → section → key → value, each value with its byte range in the
/// (post-`--set`) text, so errors can name the line.
pub type RawOverrides =
    BTreeMap<String, BTreeMap<String, BTreeMap<String, toml::Spanned<toml::Value>>>>;

/// The parameters one shape's per-shape stages run with.
#[derive(Debug, Clone, PartialEq)]
pub struct ShapeParams {
    pub eigenbasis: EigenParams,
    pub geodesics: GeodesicParams,
    pub shot: ShotParams,
    /// The keys this shape overrides, in file order of sections then keys (for reports).
    pub overridden: Vec<Overridden>,
}

/// One overridden key of one shape.
#[derive(Debug, Clone, PartialEq)]
pub struct Overridden {
    pub section: &'static str,
    pub key: String,
    pub value: toml::Value,
}

impl ShapeParams {
    /// The overridden keys of one section, as `key = value` (for labels).
    pub fn overridden_in(&self, section: &str) -> Vec<String> {
        self.overridden
            .iter()
            .filter(|o| o.section == section)
            .map(|o| format!("{} = {}", o.key, o.value))
            .collect()
    }

    /// Whether `section.key` is overridden for this shape.
    pub fn is_overridden(&self, section: &str, key: &str) -> bool {
        self.overridden
            .iter()
            .any(|o| o.section == section && o.key == key)
    }
}

/// What is wrong with one override, without its place in the file (`load` adds the line or
/// the `--set` argument, from [`PipelineConfig::override_span`]).
#[derive(Debug, Clone, PartialEq, Error)]
#[error("`{}` {problem}", self.path())]
pub struct OverrideError {
    pub shape: String,
    pub section: String,
    /// The key, for errors about one key (none: the whole section).
    pub key: Option<String>,
    pub problem: Problem,
}

#[derive(Debug, Clone, PartialEq, Error)]
pub enum Problem {
    #[error("is not allowed: only the per-shape stages take per-shape overrides ([shapes.<name>.eigenbasis], .geodesics, .shot); this section applies to edges or to the whole collection, so set it for all shapes")]
    NotPerShape,
    #[error("is not a key of the section; its keys are {allowed}")]
    UnknownKey { allowed: String },
    #[error("= {value}: {message}")]
    BadValue { value: String, message: String },
}

impl OverrideError {
    /// The dotted key path the error is about, as a user writes it.
    pub fn path(&self) -> String {
        match &self.key {
            Some(k) => key_path(&self.shape, &self.section, k),
            None => format!(
                "shapes.{}.{}",
                toml_key(&self.shape),
                toml_key(&self.section)
            ),
        }
    }
}

/// `name` as a TOML key: bare when it can be, else quoted (`shapes."cat 2".shot`).
pub fn toml_key(name: &str) -> String {
    let bare = !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    if bare {
        name.to_string()
    } else {
        toml::Value::String(name.to_string()).to_string()
    }
}

/// The dotted path of a key of a shape's override.
pub fn key_path(shape: &str, section: &str, key: &str) -> String {
    format!("shapes.{}.{section}.{}", toml_key(shape), toml_key(key))
}

/// The global section's values as a TOML table: its keys are exactly the keys it accepts.
fn as_table<P: Serialize>(global: &P) -> toml::Table {
    toml::Table::try_from(global).expect("stage parameters serialise to a TOML table")
}

/// `global` with the keys of `given` replaced, checked key by key so an error names its key.
fn overlay<P: Serialize + DeserializeOwned>(
    global: &P,
    shape: &str,
    section: &'static str,
    given: &BTreeMap<String, toml::Spanned<toml::Value>>,
) -> Result<P, OverrideError> {
    let error = |key: Option<&String>, problem| OverrideError {
        shape: shape.to_string(),
        section: section.to_string(),
        key: key.cloned(),
        problem,
    };
    let base = as_table(global);
    let mut merged = base.clone();
    for (key, value) in given {
        if !base.contains_key(key) {
            let allowed: Vec<String> = base.keys().map(|k| format!("`{k}`")).collect();
            return Err(error(
                Some(key),
                Problem::UnknownKey {
                    allowed: allowed.join(", "),
                },
            ));
        }
        // Alone first, so that a bad value is reported against its own key.
        let mut one = base.clone();
        one.insert(key.clone(), value.get_ref().clone());
        if let Err(e) = toml::Value::Table(one).try_into::<P>() {
            return Err(error(
                Some(key),
                Problem::BadValue {
                    value: value.get_ref().to_string(),
                    message: e.message().trim().to_string(),
                },
            ));
        }
        merged.insert(key.clone(), value.get_ref().clone());
    }
    toml::Value::Table(merged).try_into::<P>().map_err(|e| {
        error(
            None,
            Problem::BadValue {
                value: "(these keys together)".into(),
                message: e.message().trim().to_string(),
            },
        )
    })
}

impl PipelineConfig {
    /// The parameters of `shape`'s per-shape stages: the global sections with the shape's
    /// overrides applied. The only way the pipeline derives them (see the module doc).
    pub fn shape_params(&self, shape: &str) -> Result<ShapeParams, OverrideError> {
        let mut p = ShapeParams {
            eigenbasis: self.eigenbasis.clone(),
            geodesics: self.geodesics.clone(),
            shot: self.shot.clone(),
            overridden: Vec::new(),
        };
        let Some(sections) = self.shapes.get(shape) else {
            return Ok(p);
        };
        for (section, keys) in sections {
            let section: &'static str = match section.as_str() {
                EIGENBASIS => {
                    p.eigenbasis = overlay(&self.eigenbasis, shape, EIGENBASIS, keys)?;
                    EIGENBASIS
                }
                GEODESICS => {
                    p.geodesics = overlay(&self.geodesics, shape, GEODESICS, keys)?;
                    GEODESICS
                }
                SHOT => {
                    p.shot = overlay(&self.shot, shape, SHOT, keys)?;
                    SHOT
                }
                other => {
                    return Err(OverrideError {
                        shape: shape.to_string(),
                        section: other.to_string(),
                        key: None,
                        problem: Problem::NotPerShape,
                    })
                }
            };
            p.overridden.extend(keys.iter().map(|(k, v)| Overridden {
                section,
                key: k.clone(),
                value: v.get_ref().clone(),
            }));
        }
        Ok(p)
    }

    /// The byte range in the text of the first value under `shapes.<shape>.<section>[.<key>]`.
    pub fn override_span(
        &self,
        shape: &str,
        section: &str,
        key: Option<&str>,
    ) -> Option<std::ops::Range<usize>> {
        let keys = self.shapes.get(shape)?.get(section)?;
        match key {
            Some(k) => keys.get(k).map(|v| v.span()),
            None => keys.values().map(|v| v.span()).min_by_key(|r| r.start),
        }
    }
}

/// Levenshtein distance between two names (in characters).
pub fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diag = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let next = (diag + usize::from(ca != cb))
                .min(row[j] + 1)
                .min(row[j + 1] + 1);
            diag = row[j + 1];
            row[j + 1] = next;
        }
    }
    row[b.len()]
}

/// Up to five of `names` within a third of `name`'s length (at least 2 edits) of it, nearest
/// first.
pub fn near_names(name: &str, names: &[String]) -> Vec<String> {
    let limit = (name.chars().count() / 3).max(2);
    let mut scored: Vec<(usize, &String)> = names
        .iter()
        .map(|n| (edit_distance(name, n), n))
        .filter(|(d, _)| *d <= limit)
        .collect();
    scored.sort();
    scored.into_iter().take(5).map(|(_, n)| n.clone()).collect()
}

/// What the collection's shapes say about the overrides: an error when an override names a
/// shape the collection's source does not have at all (a typo), a warning when it names one
/// the filter (`collection.shapes` or `collection.glob`) left out.
///
/// Why a warning for a filtered-out shape: one pipeline file serves many collections through
/// `--set collection.glob=...` (the FAUST_r file selects a subject that way), and an override
/// written for a scan of subject 0 must not stop the same file from running on subject 3. A
/// name that no mesh of the source carries, though, can only be a mistake.
pub fn check_shape_names(
    config: &PipelineConfig,
    available: &[String],
    selected: &[String],
) -> Result<Vec<String>, String> {
    let mut warnings = Vec::new();
    for shape in config.shapes.keys() {
        if selected.iter().any(|s| s == shape) {
            continue;
        }
        let key = format!("shapes.{}", toml_key(shape));
        if available.iter().any(|s| s == shape) {
            warnings.push(format!(
                "`{key}` overrides {shape:?}, which the collection filter leaves out: ignored"
            ));
            continue;
        }
        let near = near_names(shape, available);
        // Nothing near: show some of the names, so the user sees what they look like.
        let (lead, shown) = if near.is_empty() {
            (
                "its shapes include",
                available.iter().take(5).cloned().collect(),
            )
        } else {
            ("did you mean", near)
        };
        let shown: Vec<String> = shown.iter().map(|n| format!("{n:?}")).collect();
        return Err(format!(
            "`{key}` names {shape:?}, which is not a shape of the collection ({} shapes); {lead} {}?",
            available.len(),
            shown.join(", ")
        ));
    }
    Ok(warnings)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(text: &str) -> PipelineConfig {
        toml::from_str(&format!("[collection]\nsynthetic = {{}}\n{text}")).unwrap()
    }

    #[test]
    fn edit_distance_known_values() {
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        assert_eq!(edit_distance("", "abc"), 3);
        assert_eq!(edit_distance("abc", "abc"), 0);
        assert_eq!(edit_distance("tr_reg_003", "tr_reg_030"), 2);
        // Symmetric.
        assert_eq!(edit_distance("flaw", "lawn"), edit_distance("lawn", "flaw"));
    }

    #[test]
    fn partial_override_keeps_the_global_keys() {
        let c = config(
            "[eigenbasis]\nk = 60\nshift = -0.02\n[shapes.a.eigenbasis]\ntolerance = 1e-9\n\
             [shapes.\"cat 2\".shot]\nradius_factor = 0.08\n",
        );
        let a = c.shape_params("a").unwrap();
        assert_eq!(a.eigenbasis.k, 60);
        assert_eq!(a.eigenbasis.shift, -0.02);
        assert_eq!(a.eigenbasis.tolerance, 1e-9);
        assert_eq!(a.shot, c.shot);
        assert_eq!(a.overridden.len(), 1);
        assert_eq!(a.overridden[0].key, "tolerance");
        assert_eq!(a.overridden[0].value, toml::Value::Float(1e-9));
        assert!(a.is_overridden("eigenbasis", "tolerance"));
        assert!(!a.is_overridden("eigenbasis", "k"));
        let cat = c.shape_params("cat 2").unwrap();
        assert_eq!(cat.shot.radius_factor, 0.08);
        assert_eq!(cat.shot.cosine_bins, c.shot.cosine_bins);
        assert_eq!(cat.eigenbasis, c.eigenbasis);
        let other = c.shape_params("b").unwrap();
        assert_eq!(other.eigenbasis, c.eigenbasis);
        assert!(other.overridden.is_empty());
    }

    #[test]
    fn override_keys_and_values_are_checked_like_the_section() {
        let e = config("[shapes.a.eigenbasis]\ntolernce = 1e-9\n")
            .shape_params("a")
            .unwrap_err();
        assert_eq!(e.path(), "shapes.a.eigenbasis.tolernce");
        assert!(matches!(e.problem, Problem::UnknownKey { .. }), "{e}");
        assert!(e.to_string().contains("`tolerance`"), "{e}");
        let e = config("[shapes.a.geodesics]\nmethod = \"exact\"\n")
            .shape_params("a")
            .unwrap_err();
        assert_eq!(e.path(), "shapes.a.geodesics.method");
        assert!(matches!(e.problem, Problem::BadValue { .. }), "{e}");
        assert!(e.to_string().contains("fast_marching"), "{e}");
        let e = config("[shapes.a.refine]\nalpha = 0.4\n")
            .shape_params("a")
            .unwrap_err();
        assert_eq!(e.problem, Problem::NotPerShape, "{e}");
        assert_eq!(e.path(), "shapes.a.refine");
    }

    #[test]
    fn unknown_and_filtered_shapes() {
        let c = config("[shapes.tr_reg_03.eigenbasis]\nk = 50\n");
        let names: Vec<String> = ["tr_reg_000", "tr_reg_003", "tr_reg_030"]
            .map(String::from)
            .into();
        let e = check_shape_names(&c, &names, &names).unwrap_err();
        assert!(e.contains("did you mean"), "{e}");
        assert!(
            e.contains("\"tr_reg_003\"") && e.contains("\"tr_reg_030\""),
            "{e}"
        );
        let c = config("[shapes.tr_reg_003.eigenbasis]\nk = 50\n");
        let w = check_shape_names(&c, &names, &names[..1]).unwrap();
        assert_eq!(w.len(), 1, "filtered out: a warning");
        assert!(check_shape_names(&c, &names, &names).unwrap().is_empty());
    }

    #[test]
    fn keys_are_quoted_when_they_must_be() {
        assert_eq!(toml_key("tr_reg_003"), "tr_reg_003");
        assert_eq!(toml_key("cat 2"), "\"cat 2\"");
        assert_eq!(
            key_path("a.b", "shot", "radius_factor"),
            "shapes.\"a.b\".shot.radius_factor"
        );
    }
}
