//! Pipeline files: TOML, every section optional except `[collection]`, every key checked.
//!
//! Unknown keys and bad values are errors that name the key, the line and the allowed values
//! (serde's `deny_unknown_fields` through the `toml` crate, which reports the span). Any key can
//! be overridden from the command line with `--set section.key=value` (the value is TOML, and a
//! bare word is taken as a string), applied to the document before it is checked, so one
//! pipeline file serves many collections.

use crate::stages::fmap::{Algorithm1Params, DescriptorFitParams, ZoomOutParams};
use crate::stages::geodesic::GeodesicParams;
use crate::stages::synth::SynthParams;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The whole file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineConfig {
    /// A name for reports and for the cache's run records (default: the file's stem).
    #[serde(default)]
    pub name: Option<String>,
    pub collection: CollectionConfig,
    #[serde(default)]
    pub graph: GraphConfig,
    #[serde(default)]
    pub eigenbasis: crate::stages::eigen::EigenParams,
    #[serde(default)]
    pub geodesics: GeodesicParams,
    #[serde(default)]
    pub shot: crate::stages::shot::ShotParams,
    /// Per-shape overrides of the per-shape sections: `[shapes.<name>.eigenbasis]` etc.
    /// (see `overrides`; read them through `PipelineConfig::shape_params`).
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub shapes: super::overrides::RawOverrides,
    #[serde(default)]
    pub pairwise: PairwiseConfig,
    #[serde(default)]
    pub descriptor_fit: DescriptorFitParams,
    /// Algorithm 1's parameters.
    #[serde(default)]
    pub refine: Algorithm1Params,
    #[serde(default)]
    pub zoomout: ZoomOutParams,
    /// The collection stage: consistency refinement over the cycle basis (Eq. 12).
    #[serde(default)]
    pub consistency: ConsistencyConfig,
    /// Cycle basis, weights and sampling.
    #[serde(default)]
    pub cycles: crate::stages::cycles::CycleWeightsParams,
    /// The second collection stage: Consistent ZoomOut (Huang et al. 2020) from the pairwise maps.
    #[serde(default)]
    pub consistent_zoomout: ConsistentZoomOutConfig,
    #[serde(default)]
    pub export: ExportConfig,
    #[serde(default)]
    pub cache: CacheConfig,
    #[serde(default)]
    pub run: RunConfig,
}

/// Which shapes, and their ground truth.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollectionConfig {
    /// Folder of the collection, relative to the pipeline file. Meshes are read from its `off/`
    /// subfolder when there is one, else from the folder itself.
    #[serde(default)]
    pub dir: Option<PathBuf>,
    /// Generate the built-in synthetic collection instead of reading `dir`.
    #[serde(default)]
    pub synthetic: Option<SynthParams>,
    /// Only these shapes (file names without extension), in this order.
    #[serde(default)]
    pub shapes: Option<Vec<String>>,
    /// Only shapes whose name matches this pattern (`*` and `?` wildcards).
    #[serde(default)]
    pub glob: Option<String>,
    #[serde(default)]
    pub ground_truth: GroundTruthKind,
    /// Folder of `.vts` files, relative to `dir` (default `corres`).
    #[serde(default)]
    pub corres: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GroundTruthKind {
    /// `.vts` files when the collection has them, else none.
    #[default]
    Auto,
    /// `<corres>/<shape>.vts` (1-based template indices).
    Vts,
    /// Same vertex count and order: vertex i ↔ vertex i.
    Identity,
    None,
}

/// Which directed edges are matched.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraphConfig {
    #[serde(default)]
    pub kind: GraphKind,
    /// For `kind = "edges"`: explicit directed edges `[["a", "b"], ...]`.
    #[serde(default)]
    pub edges: Vec<[String; 2]>,
    /// For `kind = "knn"`: each shape is linked (both directions) to its `k` nearest shapes by
    /// shape-DNA distance (default 3).
    #[serde(default)]
    pub k: Option<usize>,
    /// For `kind = "knn"`: eigenvalues compared by the shape-DNA distance (default 30).
    #[serde(default)]
    pub shape_dna_count: Option<usize>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GraphKind {
    /// Every ordered pair (n(n − 1) edges), as the reference.
    #[default]
    Complete,
    /// The edges listed in `edges`.
    Edges,
    /// The k-nearest-shapes graph by shape-DNA distance (`k`, `shape_dna_count`); needs the
    /// eigenbases, which a run computes first.
    Knn,
}

/// How each edge is matched.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PairwiseConfig {
    /// The initial map: SHOT nearest neighbours (the paper's; the default here), the
    /// descriptor fit, or both (`fit_and_shot`, what the shipped pipelines use).
    #[serde(default)]
    pub init: InitKind,
    /// The refiners to run on each edge; the first is the pipeline's pairwise result.
    #[serde(default = "default_refiners")]
    pub refiners: Vec<RefinerKind>,
    /// With `fit_and_shot` and Algorithm 1: how one of the two refined maps is kept:
    /// "combined" (the default: all three below), "shot_agreement", "distortion" or
    /// "coverage" (`fmap::multistart`).
    #[serde(default)]
    pub start_selection: crate::stages::fmap::multistart::StartSelection,
}

impl Default for PairwiseConfig {
    fn default() -> Self {
        PairwiseConfig {
            init: InitKind::default(),
            refiners: default_refiners(),
            start_selection: Default::default(),
        }
    }
}

fn default_refiners() -> Vec<RefinerKind> {
    vec![RefinerKind::Algorithm1]
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InitKind {
    /// SHOT nearest neighbours (the paper's initialisation). The default of a pipeline file
    /// that does not name one (the shipped real-data pipelines and `cycomatch match` use
    /// `fit_and_shot`).
    #[default]
    Shot,
    /// The descriptor fit with the orientation term, upsampled (`[descriptor_fit]`).
    DescriptorFit,
    /// Both: Algorithm 1 refines each and `start_selection` keeps one refined map
    /// (`fmap::multistart`). The most accurate on the dev pairs (README, "Accuracy"); other
    /// refiners start from the descriptor fit.
    FitAndShot,
}

impl InitKind {
    /// Whether the descriptor fit is computed (it needs the eigenbases and meshes).
    pub fn uses_fit(self) -> bool {
        matches!(self, InitKind::DescriptorFit | InitKind::FitAndShot)
    }

    /// Whether SHOT nearest neighbours are computed (they need the SHOT descriptors).
    pub fn uses_shot(self) -> bool {
        matches!(self, InitKind::Shot | InitKind::FitAndShot)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RefinerKind {
    Algorithm1,
    Zoomout,
}

impl RefinerKind {
    /// The refiner's stage name (its `stages/` marker's `NAME`, which is also its method name).
    pub fn name(self) -> &'static str {
        crate::instances::refiner_stage(self)
    }
}

/// What `run` writes besides the cache.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExportConfig {
    /// Output folder, relative to the pipeline file (default: `<name>-out` beside it).
    #[serde(default)]
    pub dir: Option<PathBuf>,
    /// Write one point-map file per edge.
    #[serde(default = "yes")]
    pub maps: bool,
}

impl Default for ExportConfig {
    fn default() -> Self {
        ExportConfig {
            dir: None,
            maps: true,
        }
    }
}

fn yes() -> bool {
    true
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CacheConfig {
    /// Store folder, relative to the pipeline file (default `.cycomatch-cache` beside it;
    /// `CYCOMATCH_CACHE` overrides both).
    #[serde(default)]
    pub dir: Option<PathBuf>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Worker threads (default: all cores).
    #[serde(default)]
    pub workers: Option<usize>,
    /// Geodesic matrices computed at the same time. Each in flight holds about 8 n² bytes
    /// (the matrix and its copy into the store: 1.25 GB for a 12.5k-vertex shape), so this is
    /// the bound on the run's peak memory; each computation already uses every core.
    #[serde(default = "one")]
    pub max_concurrent_geodesics: usize,
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            workers: None,
            max_concurrent_geodesics: 1,
        }
    }
}

fn one() -> usize {
    1
}

/// `[consistency]`: whether the collection stage runs, and its solver's parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConsistencyConfig {
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Leading block refined (the rest of each map is kept).
    #[serde(default = "default_block")]
    pub k: usize,
    #[serde(default = "one_f")]
    pub beta: f64,
    #[serde(default = "one_f")]
    pub mu: f64,
    #[serde(default = "default_iterations")]
    pub max_iterations: usize,
    #[serde(default = "default_tolerance")]
    pub tolerance: f64,
    /// Point maps of the refined maps: "latent" (through consistent latent bases) or
    /// "pairwise" (each edge on its own).
    #[serde(default = "default_point_maps")]
    pub point_maps: crate::stages::cycles::PointMapExtraction,
    /// Leading block of the refined maps the latent bases use (0: the whole map).
    #[serde(default = "default_latent_k")]
    pub latent_k: usize,
    /// Latent functions as a fraction of `latent_k`.
    #[serde(default = "default_latent_ratio")]
    pub latent_ratio: f64,
    /// Large collections (more than 4000 latent unknowns: shapes × latent_k): the iterative
    /// latent solver stops when its objective fell by at most this fraction over 10 iterations.
    #[serde(default = "default_latent_objective_tolerance")]
    pub latent_objective_tolerance: f64,
    /// How each vertex chooses between its edge's own image and the consistent one: "vote"
    /// (the other shapes' maps decide; `cycles::repair_vote`) or "threshold" (the consistent
    /// image wherever it is farther than `repair_threshold` from the edge's own).
    #[serde(default = "default_repair")]
    pub repair: crate::stages::cycles::RepairRule,
    /// Keep an edge's own point map where the consistent one is within this fraction of the
    /// target's √area of it (0: the consistent maps everywhere; `cycles::repair`): the rule of
    /// `repair = "threshold"`, and of the vote on edges whose ends share no neighbour.
    #[serde(default = "default_repair_threshold")]
    pub repair_threshold: f64,
}

fn default_repair() -> crate::stages::cycles::RepairRule {
    crate::stages::cycles::ConsistencyParams::default().repair
}

fn default_repair_threshold() -> f64 {
    crate::stages::cycles::ConsistencyParams::default().repair_threshold
}

fn default_point_maps() -> crate::stages::cycles::PointMapExtraction {
    crate::stages::cycles::ConsistencyParams::default().point_maps
}
fn default_latent_k() -> usize {
    crate::stages::cycles::ConsistencyParams::default().latent_k
}
fn default_latent_ratio() -> f64 {
    crate::stages::cycles::ConsistencyParams::default().latent_ratio
}
fn default_latent_objective_tolerance() -> f64 {
    crate::stages::cycles::ConsistencyParams::default().latent_objective_tolerance
}

fn default_block() -> usize {
    crate::stages::cycles::ConsistencyParams::default().k
}
fn one_f() -> f64 {
    1.0
}
fn default_iterations() -> usize {
    crate::stages::cycles::ConsistencyParams::default().max_iterations
}
fn default_tolerance() -> f64 {
    crate::stages::cycles::ConsistencyParams::default().tolerance
}

impl Default for ConsistencyConfig {
    fn default() -> Self {
        let d = crate::stages::cycles::ConsistencyParams::default();
        ConsistencyConfig {
            enabled: true,
            k: d.k,
            beta: d.beta,
            mu: d.mu,
            max_iterations: d.max_iterations,
            tolerance: d.tolerance,
            point_maps: d.point_maps,
            latent_k: d.latent_k,
            latent_ratio: d.latent_ratio,
            latent_objective_tolerance: d.latent_objective_tolerance,
            repair: d.repair,
            repair_threshold: d.repair_threshold,
        }
    }
}

impl ConsistencyConfig {
    /// The solver's parameters (the others keep their defaults).
    pub fn params(&self) -> crate::stages::cycles::ConsistencyParams {
        crate::stages::cycles::ConsistencyParams {
            k: self.k,
            beta: self.beta,
            mu: self.mu,
            max_iterations: self.max_iterations,
            tolerance: self.tolerance,
            point_maps: self.point_maps,
            latent_k: self.latent_k,
            latent_ratio: self.latent_ratio,
            latent_objective_tolerance: self.latent_objective_tolerance,
            repair: self.repair,
            repair_threshold: self.repair_threshold,
            ..Default::default()
        }
    }
}

/// `[consistent_zoomout]`: whether the second collection stage runs, and its parameters
/// (defaults: `ConsistentZoomOutParams`, after the authors' pyFM port).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConsistentZoomOutConfig {
    #[serde(default)]
    pub enabled: bool,
    #[serde(default = "czo_k_init")]
    pub k_init: usize,
    #[serde(default = "czo_k_final")]
    pub k_final: usize,
    #[serde(default = "czo_step")]
    pub step: usize,
    #[serde(default = "czo_latent_ratio")]
    pub latent_ratio: f64,
    /// Farthest-point sample per shape for the intermediate point maps (0: all vertices).
    #[serde(default = "czo_subsample")]
    pub subsample: usize,
    #[serde(default = "czo_isometric")]
    pub isometric: bool,
}

fn czo() -> crate::stages::cycles::ConsistentZoomOutParams {
    crate::stages::cycles::ConsistentZoomOutParams::default()
}
fn czo_k_init() -> usize {
    czo().k_init
}
fn czo_k_final() -> usize {
    czo().k_final
}
fn czo_step() -> usize {
    czo().step
}
fn czo_latent_ratio() -> f64 {
    czo().latent_ratio
}
fn czo_subsample() -> usize {
    czo().subsample
}
fn czo_isometric() -> bool {
    czo().isometric
}

impl Default for ConsistentZoomOutConfig {
    fn default() -> Self {
        let d = czo();
        ConsistentZoomOutConfig {
            enabled: false,
            k_init: d.k_init,
            k_final: d.k_final,
            step: d.step,
            latent_ratio: d.latent_ratio,
            subsample: d.subsample,
            isometric: d.isometric,
        }
    }
}

impl ConsistentZoomOutConfig {
    pub fn params(&self) -> crate::stages::cycles::ConsistentZoomOutParams {
        crate::stages::cycles::ConsistentZoomOutParams {
            k_init: self.k_init,
            k_final: self.k_final,
            step: self.step,
            latent_ratio: self.latent_ratio,
            subsample: self.subsample,
            isometric: self.isometric,
        }
    }
}
