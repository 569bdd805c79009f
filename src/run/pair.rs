//! One pair of meshes end to end through the engine, from meshes in memory: both shapes'
//! stages, an initial map (SHOT, the descriptor fit, both, or one given), a refiner, and with
//! ground truth the geodesic error. `cycomatch match` is a thin wrapper over [`match_pair`]
//! (it reads the files and writes the map), and the Python bindings call it with arrays.
//!
//! The stages, parameters and keys are those of a pipeline's edge, so a pair matched here and
//! the same pair inside a pipeline share cache entries.

use super::store::open_for_compute;
use super::CancelToken;
use crate::engine::artifacts::ShotArtifact;
use crate::engine::stages::start_selection::StartChoice;
use crate::engine::EdgeName;
use crate::engine::{Engine, EngineError, MapArtifact, ShapeInput};
use crate::instances::{self, stage};
use crate::pipeline::config::{InitKind, PipelineConfig, RefinerKind};
use crate::pipeline::load::config_from;
use crate::stages::eval;
use crate::stages::fmap::algorithm1::IterationReport;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub mod auto_samples;
mod sampled;

/// The initial map of a pair.
#[derive(Debug, Clone, PartialEq)]
pub enum PairInit {
    /// SHOT nearest neighbours (the paper's).
    Shot,
    /// The descriptor fit with the orientation term (`[descriptor_fit]`).
    DescriptorFit,
    /// Both, Algorithm 1 from each, one kept by `pairwise.start_selection` (`match`'s default).
    FitAndShot,
    /// A point map given by the caller: for each source vertex (in the source's own, input
    /// numbering) a target vertex (in the target's input numbering), 0-based. Stored as a
    /// `given_map` entry keyed by its content.
    Given(Vec<u32>),
}

/// The refinement of a pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PairRefiner {
    /// Algorithm 1 of CyCoMatch (`[refine]`; `match`'s default).
    Algorithm1,
    /// ZoomOut (`[zoomout]`).
    Zoomout,
    /// None: the initial map is the result (to evaluate a given map, say).
    None,
}

/// Ground-truth correspondences in the meshes' input numbering (as `.vts` files give them).
#[derive(Debug, Clone, Default)]
pub struct PairTruth {
    /// (source vertex, target vertex) pairs.
    pub pairs: Vec<(u32, u32)>,
    /// The symmetric ground truth (source vertex, the target's mirror point), for the flip rate.
    pub symmetric: Option<Vec<(u32, u32)>>,
}

/// What to match and how.
pub struct PairRequest {
    pub source: ShapeInput,
    pub target: ShapeInput,
    pub init: PairInit,
    pub refiner: PairRefiner,
    /// Stage settings as in a pipeline file ([`settings`] makes them from `--set` overrides);
    /// `eigenbasis.k` is raised to what the refiner and the fit need.
    pub config: PipelineConfig,
    pub truth: Option<PairTruth>,
}

/// Where the pair's stages are cached, and how the run may be stopped.
#[derive(Debug, Clone, Default)]
pub struct PairOptions {
    /// The store folder; `None`: a temporary store, removed when the match returns (nothing is
    /// reused between calls).
    pub store: Option<PathBuf>,
    /// A writable store over a read-only `store`.
    pub overlay: Option<PathBuf>,
    /// Set from outside to stop at the next stage boundary ([`EngineError::Cancelled`]).
    pub cancel: Option<CancelToken>,
}

/// A functional map, k_source × k_target, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct FunctionalMap {
    pub rows: usize,
    pub cols: usize,
    pub row_major: Vec<f64>,
}

/// The geodesic errors of a pair against its ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct PairErrors {
    /// Mean geodesic error of the final map, normalised by the target's geodesic diameter.
    pub mean_error_diameter: f64,
    /// The same, normalised by the square root of the target's area.
    pub mean_error_sqrt_area: f64,
    /// The initial map's diameter-normalised mean error.
    pub initial_mean_error_diameter: f64,
    /// The share of points matched nearer their mirror point (with symmetric ground truth).
    pub flip_rate: Option<f64>,
}

/// A matched pair; maps are in the meshes' input numbering, owned (the store may be gone).
#[derive(Debug, Clone)]
pub struct PairResult {
    /// The final map: for each source vertex, its target vertex.
    pub map: Vec<u32>,
    /// The initial map the refiner started from (the kept start's, with two).
    pub initial_map: Vec<u32>,
    /// The final map's functional map, when its stage made one.
    pub fmap: Option<FunctionalMap>,
    /// Algorithm 1's outer iterations (threshold, landmarks kept, dimension, mean LMD).
    pub rounds: Option<Vec<IterationReport>>,
    /// With two initial maps: which refined map was kept and each one's scores.
    pub start_choice: Option<StartChoice>,
    pub errors: Option<PairErrors>,
    /// The final map's orientation agreement (in [−1, 1]; `fmap::orientation_agreement`).
    pub orientation_agreement: Option<f64>,
    /// Per stage, how many instances were computed and how many came from the cache, and the
    /// compute time.
    pub stages: BTreeMap<String, crate::engine::counters::StageCount>,
    /// Entries found damaged, quarantined and recomputed.
    pub repaired: Vec<crate::engine::Repair>,
    /// One line per mesh that is not one manifold component (`mesh_checks`), printed already.
    pub warnings: Vec<String>,
    pub seconds: f64,
}

/// Stage settings from defaults and `--set` overrides, checked like a pipeline file (a bad key
/// or value is a [`crate::pipeline::PipelineError`], as in a file).
pub fn settings(overrides: &[String]) -> anyhow::Result<PipelineConfig> {
    let (config, _) = config_from(
        "[collection]\nsynthetic = {}\n",
        overrides,
        Path::new("--set"),
    )?;
    anyhow::ensure!(
        config.shapes.is_empty(),
        "--set shapes.*: per-shape overrides belong to pipelines (`cycomatch run PIPELINE`); \
         `match` runs both shapes with the same [eigenbasis], [geodesics] and [shot]"
    );
    Ok(config)
}

/// A temporary store folder removed when dropped.
struct TempStore(PathBuf);

impl TempStore {
    fn new() -> std::io::Result<Self> {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        static N: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let dir =
            std::env::temp_dir().join(format!("cycomatch-pair-{}-{nanos}-{n}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        Ok(TempStore(dir))
    }
}

impl Drop for TempStore {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Matches `request.source` to `request.target` through the engine (see the module doc).
pub fn match_pair(request: PairRequest, options: &PairOptions) -> anyhow::Result<PairResult> {
    let started = std::time::Instant::now();
    let PairRequest {
        source: sa,
        target: sb,
        init,
        refiner,
        mut config,
        truth,
    } = request;
    let needs_k = match refiner {
        PairRefiner::Algorithm1 => config.refine.k,
        PairRefiner::Zoomout => config.zoomout.k_end,
        PairRefiner::None => 0,
    };
    // The fit's sizes count only when the fit runs: a SHOT or given initial map on a small
    // mesh must not ask for more eigenpairs than the mesh can give.
    let uses_fit = matches!(init, PairInit::DescriptorFit | PairInit::FitAndShot);
    let f = &config.descriptor_fit;
    let fit_k = match (uses_fit, refiner) {
        (false, _) => 0,
        // The fit's own (upsampled) map is the result: room for all of it.
        (true, PairRefiner::None) => f.k.max(f.upsample_to).max(f.descriptor_k),
        (true, _) => f.descriptor_k,
    };
    config.eigenbasis.k = config.eigenbasis.k.max(needs_k).max(fit_k);
    let (na, nb) = (sa.mesh.n_vertices(), sb.mesh.n_vertices());
    if let PairInit::Given(map) = &init {
        anyhow::ensure!(
            map.len() == na,
            "the given map has {} entries, and the source has {na} vertices",
            map.len()
        );
        if let Some((v, &t)) = map.iter().enumerate().find(|(_, &t)| t as usize >= nb) {
            anyhow::bail!(
                "the given map sends source vertex {v} to {t}, and the target has {nb} vertices"
            );
        }
    }
    let truth = match truth {
        Some(t) => {
            for &(a, b) in t.pairs.iter().chain(t.symmetric.iter().flatten()) {
                anyhow::ensure!(
                    (a as usize) < na && (b as usize) < nb,
                    "a ground-truth pair ({a}, {b}) is out of range ({na} and {nb} vertices)"
                );
            }
            Some(PairTruth {
                pairs: sa.pairs_from_input(&sb, &t.pairs),
                symmetric: t.symmetric.map(|s| sa.pairs_from_input(&sb, &s)),
            })
        }
        None => None,
    };
    let warnings = crate::mesh_checks::shape_warnings(&[&sa, &sb]);
    crate::mesh_checks::print_warnings(&warnings);
    let temporary = match options.store {
        Some(_) => None,
        None => Some(TempStore::new()?),
    };
    let store_dir = match (&options.store, &temporary) {
        (Some(d), _) => d.clone(),
        (None, Some(t)) => t.0.clone(),
        (None, None) => unreachable!("a temporary store without a given one"),
    };
    let engine = Engine::new(open_for_compute(&store_dir, options.overlay.as_deref())?)
        .with_cancel(options.cancel.clone().unwrap_or_default());
    let pair = Pair {
        engine: &engine,
        sa: &sa,
        sb: &sb,
        init: &init,
        refiner,
        config: &config,
        truth: truth.as_ref(),
    };
    // A blob found damaged on the way to being read is quarantined: run the stages again
    // (its entry then recomputes), as a pipeline run does.
    let mut pass = 1;
    let mut result = loop {
        match pair.attempt() {
            Err(e) if pass < super::MAX_PASSES && super::pipeline::is_input_damaged(&e) => {
                pass += 1;
                engine.counts.begin_pass();
            }
            other => break other?,
        }
    };
    result.warnings = warnings;
    result.stages = engine.counts.snapshot();
    result.repaired = engine.repairs.snapshot();
    result.seconds = started.elapsed().as_secs_f64();
    super::print_repairs(&engine);
    drop(engine);
    drop(temporary);
    Ok(result)
}

/// One pair's inputs while it is matched.
struct Pair<'a> {
    engine: &'a Engine,
    sa: &'a ShapeInput,
    sb: &'a ShapeInput,
    init: &'a PairInit,
    refiner: PairRefiner,
    config: &'a PipelineConfig,
    /// In canonical numbering.
    truth: Option<&'a PairTruth>,
}

impl Pair<'_> {
    /// One pass over the pair's stages.
    fn attempt(&self) -> anyhow::Result<PairResult> {
        if self.config.geodesics.samples > 0 {
            return sampled::attempt(self);
        }
        let (engine, sa, sb, config) = (self.engine, self.sa, self.sb, self.config);
        let edge = EdgeName {
            source: sa.name.clone(),
            target: sb.name.clone(),
        };
        // The per-shape stages first, all of them even when one fails on a read-only store, so
        // that the error names every missing entry, not only the first.
        let mut misses = ReadOnlyMisses::default();
        let (ea, eb) = (
            misses.note(engine.eigenbasis(sa, &config.eigenbasis))?,
            misses.note(engine.eigenbasis(sb, &config.eigenbasis))?,
        );
        // Which stages run, from the one derivation of a pipeline's instances.
        let init = match self.init {
            PairInit::Shot => Some(InitKind::Shot),
            PairInit::DescriptorFit => Some(InitKind::DescriptorFit),
            PairInit::FitAndShot => Some(InitKind::FitAndShot),
            PairInit::Given(_) => None,
        };
        let refiner = match self.refiner {
            PairRefiner::Algorithm1 => Some(RefinerKind::Algorithm1),
            PairRefiner::Zoomout => Some(RefinerKind::Zoomout),
            PairRefiner::None => None,
        };
        let list = instances::pair(config, init, refiner, self.truth.is_some());
        let has = |s: &str| list.iter().any(|i| i.stage == s);
        let geo = if has(stage::GEODESICS) {
            Some((
                misses.note(engine.geodesics(sa, &config.geodesics))?,
                misses.note(engine.geodesics(sb, &config.geodesics))?,
            ))
        } else {
            None
        };
        let shots = if has(stage::SHOT) {
            Some((
                misses.note(engine.shot(sa, &config.shot))?,
                misses.note(engine.shot(sb, &config.shot))?,
            ))
        } else {
            None
        };
        // The edge stages wait on these: the initial map(s), and the refiner with its choice.
        misses.finish(list.iter().filter(|i| i.shape.is_none()).count())?;
        let (ea, eb) = (ea.expect("present"), eb.expect("present"));
        let geo = geo.map(|(ga, gb)| (ga.expect("present"), gb.expect("present")));
        let shots = shots.map(|(ha, hb)| (ha.expect("present"), hb.expect("present")));
        let shot_map = |shots: Option<(ShotArtifact, ShotArtifact)>| -> anyhow::Result<(MapArtifact, ShotArtifact, ShotArtifact)> {
            let (ha, hb) = shots.expect("SHOT computed for a SHOT initial map");
            Ok((engine.initial_map_shot(&edge, &ha, &hb)?, ha, hb))
        };
        let mut alternative = None;
        let initial: MapArtifact = match self.init {
            PairInit::Given(map) => {
                engine.given_map(&edge, &sa.map_from_input(sb, map), sb.mesh.n_vertices())?
            }
            PairInit::Shot => shot_map(shots)?.0,
            PairInit::DescriptorFit => {
                engine.initial_map_fit(&edge, (sa, sb), &ea, &eb, &config.descriptor_fit)?
            }
            PairInit::FitAndShot => {
                alternative = Some(shot_map(shots)?);
                engine.initial_map_fit(&edge, (sa, sb), &ea, &eb, &config.descriptor_fit)?
            }
        };
        let refined = match self.refiner {
            PairRefiner::Algorithm1 => {
                let (ga, gb) = geo.as_ref().expect("geodesics computed for Algorithm 1");
                let selection = alternative.as_ref().map(|(m, ha, hb)| {
                    let s = crate::engine::stages::start_selection::Selection {
                        criterion: config.pairwise.start_selection,
                        shot: (ha, hb),
                    };
                    (m, s)
                });
                Some(engine.algorithm1(
                    &edge,
                    &initial,
                    selection.as_ref().map(|(m, s)| (*m, s)),
                    &ea,
                    &eb,
                    ga,
                    gb,
                    &config.refine,
                )?)
            }
            PairRefiner::Zoomout => {
                Some(engine.zoomout(&edge, &initial, &ea, &eb, &config.zoomout)?)
            }
            PairRefiner::None => None,
        };
        // What is read below: both maps (and the final functional map), and with ground truth
        // the target's geodesics.
        let last = refined.as_ref().unwrap_or(&initial);
        let mut read = vec![&initial.map_provenance];
        if let Some(r) = &refined {
            read.push(&r.map_provenance);
        }
        read.push(&last.fmap_provenance);
        if let (Some(_), Some((_, gb))) = (&self.truth, &geo) {
            read.push(&gb.provenance);
        }
        engine.verify_inputs(&read)?;
        let final_map = last.map();
        let errors = match (&self.truth, &geo) {
            (Some(truth), Some((_, gb))) => {
                let area = sb.mesh.total_area();
                let n = sa.mesh.n_vertices();
                let error = |map: &[u32], pairs: &[(u32, u32)]| {
                    eval::geodesic_error(map, pairs, n, gb.matrix(), gb.diameter, area)
                };
                let e = error(final_map, &truth.pairs)?;
                let e0 = error(initial.map(), &truth.pairs)?;
                let flip_rate = match &truth.symmetric {
                    Some(sym) => {
                        let s = error(final_map, sym)?;
                        Some(eval::flip_rate(&e.per_point, &s.per_point))
                    }
                    None => None,
                };
                Some(PairErrors {
                    mean_error_diameter: e.mean_error_diameter,
                    mean_error_sqrt_area: e.mean_error_sqrt_area,
                    initial_mean_error_diameter: e0.mean_error_diameter,
                    flip_rate,
                })
            }
            _ => None,
        };
        Ok(PairResult {
            map: sa.map_to_input(sb, final_map),
            initial_map: sa.map_to_input(sb, initial.map()),
            fmap: last.fmap().map(|m| FunctionalMap {
                rows: m.nrows(),
                cols: m.ncols(),
                row_major: crate::engine::artifacts::row_major(m),
            }),
            rounds: refined.as_ref().and_then(|r| r.rounds.clone()),
            start_choice: refined.as_ref().and_then(|r| r.start.clone()),
            errors,
            orientation_agreement:
                crate::stages::fmap::orientation_agreement::orientation_agreement(
                    &sa.mesh, &sb.mesh, final_map,
                ),
            stages: BTreeMap::new(),
            repaired: Vec::new(),
            warnings: Vec::new(),
            seconds: 0.0,
        })
    }
}

/// The entries a read-only store lacks, collected over independent stages so that one error
/// names them all (`EngineError::ReadOnlyMiss`).
#[derive(Default)]
struct ReadOnlyMisses {
    store: Option<PathBuf>,
    missing: Vec<String>,
}

impl ReadOnlyMisses {
    /// The stage's result, `None` when the read-only store lacks it (noted), any other error as it is.
    fn note<T>(&mut self, r: Result<T, EngineError>) -> Result<Option<T>, EngineError> {
        match r {
            Ok(t) => Ok(Some(t)),
            Err(EngineError::ReadOnlyMiss { store, missing, .. }) => {
                self.store = Some(store);
                self.missing.extend(missing);
                Ok(None)
            }
            Err(e) => Err(e),
        }
    }

    /// An error naming every noted miss, with `waiting` more that depend on them.
    fn finish(self, waiting: usize) -> Result<(), EngineError> {
        match self.store {
            None => Ok(()),
            Some(store) => Err(EngineError::ReadOnlyMiss {
                store,
                missing: self.missing,
                waiting,
            }),
        }
    }
}
