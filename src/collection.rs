//! Collections on disk: the benchmark layout `DIR/off/<shape>.off` with optional ground truth
//! `DIR/corres/<shape>.vts`, as FAUST_r and TOSCA_r ship and as `synth` writes.

use crate::io::{self, IoError};
use crate::stages::synth::{synth_collection, SynthParams};
use serde::Serialize;
use std::path::Path;

#[derive(Debug, Serialize)]
pub struct WrittenCollection {
    pub dir: String,
    pub vertices_per_shape: usize,
    pub shapes: Vec<String>,
    pub params: SynthParams,
}

/// Generates the synthetic collection and writes it in the benchmark layout.
pub fn write_synthetic_collection(
    params: &SynthParams,
    dir: &Path,
) -> Result<WrittenCollection, IoError> {
    let shapes = synth_collection(params);
    let off = dir.join("off");
    let corres = dir.join("corres");
    for s in &shapes {
        io::write_mesh(off.join(format!("{}.off", s.name)), &s.mesh)?;
        let vts: String = s.template.iter().map(|v| format!("{}\n", v + 1)).collect();
        io::write_atomically(&corres.join(format!("{}.vts", s.name)), vts.as_bytes())?;
    }
    Ok(WrittenCollection {
        dir: dir.display().to_string(),
        vertices_per_shape: shapes.first().map_or(0, |s| s.mesh.n_vertices()),
        shapes: shapes.into_iter().map(|s| s.name).collect(),
        params: params.clone(),
    })
}

use crate::engine::ShapeInput;
use crate::pipeline::config::{CollectionConfig, GroundTruthKind};
use crate::pipeline::Pipeline;

/// Ground truth of a collection, all 0-based, in canonical vertex indices (`ShapeInput`): the
/// files' input indices are converted on load, `ground_truth = "identity"` (input vertex i of
/// every shape is the same point) included, which becomes the template of input vertices.
#[derive(Debug, Clone)]
pub enum GroundTruth {
    None,
    /// Per shape, the canonical vertex of each template point (line k of its `.vts`).
    Template(Vec<Vec<u32>>),
}

/// A shape's template of input vertex indices in canonical indices.
fn template_to_canonical(shape: &ShapeInput, template: Vec<u32>) -> Vec<u32> {
    template
        .into_iter()
        .map(|v| shape.to_canonical(v))
        .collect()
}

impl GroundTruth {
    /// The pairs (source vertex, true target vertex) of shapes `i` → `j`, if known.
    pub fn pairs(&self, i: usize, j: usize) -> Option<Vec<(u32, u32)>> {
        match self {
            GroundTruth::None => None,
            GroundTruth::Template(t) => {
                Some(crate::stages::eval::pairs_from_template(&t[i], &t[j]))
            }
        }
    }

    pub fn is_known(&self) -> bool {
        !matches!(self, GroundTruth::None)
    }
}

/// The shapes of a pipeline, loaded, in order, with their ground truth.
#[derive(Debug, Clone)]
pub struct Collection {
    pub shapes: Vec<ShapeInput>,
    pub truth: GroundTruth,
    /// Per shape, the template composed with the left/right symmetry (`<shape>.sym.vts`), when
    /// every shape has one: maps close to it are symmetric flips.
    pub symmetric: Option<Vec<Vec<u32>>>,
    /// Where the meshes came from (a folder, or "synthetic").
    pub source: String,
}

#[derive(Debug, thiserror::Error)]
pub enum CollectionError {
    #[error(transparent)]
    Io(#[from] IoError),
    #[error("{dir}: cannot list the folder: {source}")]
    List {
        dir: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{0}")]
    Invalid(String),
}

/// `*` matches any run of characters, `?` any one character.
pub fn wildcard_match(pattern: &str, name: &str) -> bool {
    fn go(p: &[char], s: &[char]) -> bool {
        match (p.first(), s.first()) {
            (None, None) => true,
            (Some('*'), _) => go(&p[1..], s) || (!s.is_empty() && go(p, &s[1..])),
            (Some('?'), Some(_)) => go(&p[1..], &s[1..]),
            (Some(a), Some(b)) if a == b => go(&p[1..], &s[1..]),
            _ => false,
        }
    }
    go(
        &pattern.chars().collect::<Vec<_>>(),
        &name.chars().collect::<Vec<_>>(),
    )
}

impl Collection {
    /// Pairs (source vertex, symmetric image of its true target) for shapes `i` → `j`.
    pub fn symmetric_pairs(&self, i: usize, j: usize) -> Option<Vec<(u32, u32)>> {
        let (GroundTruth::Template(t), Some(sym)) = (&self.truth, &self.symmetric) else {
            return None;
        };
        Some(crate::stages::eval::pairs_from_template(&t[i], &sym[j]))
    }
}

/// Per-shape overrides must name shapes of the collection: an error for a name the source does
/// not have, a warning (on stderr) for one the filter leaves out (see `check_shape_names`).
fn check_overrides(
    pipeline: &Pipeline,
    available: &[String],
    selected: &[String],
) -> Result<(), CollectionError> {
    let warnings =
        crate::pipeline::overrides::check_shape_names(&pipeline.config, available, selected)
            .map_err(CollectionError::Invalid)?;
    for w in warnings {
        eprintln!("warning: {w}");
    }
    Ok(())
}

/// Loads the collection a pipeline names.
pub fn load_collection(pipeline: &Pipeline) -> Result<Collection, CollectionError> {
    let c: &CollectionConfig = &pipeline.config.collection;
    if let Some(params) = &c.synthetic {
        let mut shapes = synth_collection(params);
        let available: Vec<String> = shapes.iter().map(|s| s.name.clone()).collect();
        if let Some(list) = &c.shapes {
            let mut kept = Vec::new();
            for n in list {
                let s = shapes.iter().find(|s| s.name == *n).ok_or_else(|| {
                    CollectionError::Invalid(format!("collection.shapes names {n:?}, which the synthetic collection does not have"))
                })?;
                kept.push(s.clone());
            }
            shapes = kept;
        }
        if let Some(g) = &c.glob {
            shapes.retain(|s| wildcard_match(g, &s.name));
        }
        let selected: Vec<String> = shapes.iter().map(|s| s.name.clone()).collect();
        check_overrides(pipeline, &available, &selected)?;
        let templates: Vec<Vec<u32>> = shapes.iter().map(|s| s.template.clone()).collect();
        let inputs: Vec<ShapeInput> = shapes
            .into_iter()
            .map(|s| ShapeInput::new(s.name, s.mesh))
            .collect();
        let truth = match c.ground_truth {
            GroundTruthKind::None => GroundTruth::None,
            _ => GroundTruth::Template(
                inputs
                    .iter()
                    .zip(templates)
                    .map(|(s, t)| template_to_canonical(s, t))
                    .collect(),
            ),
        };
        return Ok(Collection {
            shapes: inputs,
            truth,
            symmetric: None,
            source: "synthetic".into(),
        });
    }
    let dir = pipeline.resolve(c.dir.as_deref().expect("checked on load: dir or synthetic"));
    let mesh_dir = if dir.join("off").is_dir() {
        dir.join("off")
    } else {
        dir.clone()
    };
    let mut files: Vec<std::path::PathBuf> = std::fs::read_dir(&mesh_dir)
        .map_err(|source| CollectionError::List {
            dir: mesh_dir.clone(),
            source,
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && io::is_mesh_file(p))
        .collect();
    files.sort();
    let name_of = |p: &Path| {
        p.file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or_default()
            .to_string()
    };
    let available: Vec<String> = files.iter().map(|p| name_of(p)).collect();
    let mut selected: Vec<std::path::PathBuf> = match &c.shapes {
        Some(list) => list
            .iter()
            .map(|n| {
                files
                    .iter()
                    .find(|p| name_of(p) == *n)
                    .cloned()
                    .ok_or_else(|| {
                        CollectionError::Invalid(format!(
                            "collection.shapes names {n:?}, but {} has no mesh of that name",
                            mesh_dir.display()
                        ))
                    })
            })
            .collect::<Result<_, _>>()?,
        None => files,
    };
    if let Some(g) = &c.glob {
        selected.retain(|p| wildcard_match(g, &name_of(p)));
    }
    let names: Vec<String> = selected.iter().map(|p| name_of(p)).collect();
    check_overrides(pipeline, &available, &names)?;
    if selected.len() < 2 {
        return Err(CollectionError::Invalid(format!(
            "the collection in {} has {} shape(s) after filtering; a collection needs at least 2",
            mesh_dir.display(),
            selected.len()
        )));
    }
    let shapes = selected
        .iter()
        .map(|p| Ok(ShapeInput::new(name_of(p), io::read_mesh(p)?)))
        .collect::<Result<Vec<_>, IoError>>()?;
    let corres = dir.join(c.corres.as_deref().unwrap_or(Path::new("corres")));
    let kind = match c.ground_truth {
        GroundTruthKind::Auto if corres.is_dir() => GroundTruthKind::Vts,
        GroundTruthKind::Auto => GroundTruthKind::None,
        k => k,
    };
    let truth = match kind {
        GroundTruthKind::Vts => GroundTruth::Template(
            shapes
                .iter()
                .map(|s| {
                    io::read_vts(
                        corres.join(format!("{}.vts", s.name)),
                        Some(s.mesh.n_vertices()),
                    )
                    .map(|t| template_to_canonical(s, t))
                })
                .collect::<Result<_, _>>()?,
        ),
        GroundTruthKind::Identity => {
            let n = shapes[0].mesh.n_vertices();
            if let Some(s) = shapes.iter().find(|s| s.mesh.n_vertices() != n) {
                return Err(CollectionError::Invalid(format!(
                    "ground_truth = \"identity\" needs equal vertex counts, but {} has {} and {} has {n}",
                    s.name,
                    s.mesh.n_vertices(),
                    shapes[0].name
                )));
            }
            GroundTruth::Template(
                shapes
                    .iter()
                    .map(|s| template_to_canonical(s, (0..n as u32).collect()))
                    .collect(),
            )
        }
        _ => GroundTruth::None,
    };
    let symmetric = match kind {
        GroundTruthKind::Vts
            if shapes
                .iter()
                .all(|s| corres.join(format!("{}.sym.vts", s.name)).is_file()) =>
        {
            Some(
                shapes
                    .iter()
                    .map(|s| {
                        io::read_vts(
                            corres.join(format!("{}.sym.vts", s.name)),
                            Some(s.mesh.n_vertices()),
                        )
                        .map(|t| template_to_canonical(s, t))
                    })
                    .collect::<Result<_, _>>()?,
            )
        }
        _ => None,
    };
    Ok(Collection {
        shapes,
        truth,
        symmetric,
        source: mesh_dir.display().to_string(),
    })
}
