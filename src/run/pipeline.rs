//! A pipeline run to completion through the cache: the preamble every command shares
//! ([`prepare`]), the run of the plan with its repair passes ([`execute`]), and what `run`,
//! `eval`, `export` and `report` read afterwards ([`Executed`]).

use super::CancelToken;
use crate::collection::{load_collection, Collection};
use crate::engine::{Engine, EngineError, MapArtifact};
use crate::evaluation::{MethodMaps, RunEvaluation};
use crate::pipeline::config::{GraphKind, PipelineConfig};
use crate::pipeline::Pipeline;
use crate::scheduler::{self, Plan, Progress};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// How a pipeline is run, besides the pipeline itself.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Progress bars on stderr.
    pub show_progress: bool,
    /// A writable store over a read-only one (`--cache-overlay`; `None`: the environment's,
    /// if any, is resolved by the caller).
    pub overlay: Option<PathBuf>,
    /// Set from outside to stop the run at the next stage boundary (`engine/cancel.rs`).
    pub cancel: Option<CancelToken>,
}

/// The preamble every command that computes a pipeline shares: the pipeline, its collection
/// (meshes read and checked, the warnings printed), and an engine over its store.
pub struct Prepared {
    pub pipeline: Pipeline,
    pub collection: Collection,
    pub engine: Engine,
    pub store_dir: PathBuf,
    /// One line per shape whose mesh is not one manifold component, printed already.
    pub warnings: Vec<String>,
}

/// Reads the pipeline's collection, checks its meshes and opens its store for computing.
pub fn prepare(pipeline: Pipeline, options: &RunOptions) -> anyhow::Result<Prepared> {
    let collection = load_collection(&pipeline)?;
    let warnings =
        crate::mesh_checks::shape_warnings(&collection.shapes.iter().collect::<Vec<_>>());
    crate::mesh_checks::print_warnings(&warnings);
    let store_dir = pipeline.store_dir();
    let store = super::store::open_for_compute(&store_dir, options.overlay.as_deref())?;
    let engine = Engine::new(store).with_cancel(options.cancel.clone().unwrap_or_default());
    Ok(Prepared {
        pipeline,
        collection,
        engine,
        store_dir,
        warnings,
    })
}

/// Whether the geodesic matrices are computed: Algorithm 1 reads them, and so does the
/// evaluation against ground truth.
pub fn needs_geodesics(config: &PipelineConfig, collection: &Collection) -> bool {
    crate::instances::needs_geodesics(config, collection.truth.is_known())
}

/// The worker count of `run.workers` (default: every core).
pub fn workers(config: &PipelineConfig) -> usize {
    config
        .run
        .workers
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()))
}

/// Says on stderr which entries this process found damaged and recomputed since it last said
/// (nothing when none).
pub fn print_repairs(engine: &Engine) {
    let repairs = engine.repairs.unprinted();
    if repairs.is_empty() {
        return;
    }
    eprintln!(
        "warning: {} damaged cache {} found and recomputed:",
        repairs.len(),
        if repairs.len() == 1 {
            "entry"
        } else {
            "entries"
        }
    );
    for r in &repairs {
        eprintln!("  repaired {r}");
    }
}

/// Whether `e` is a cancelled run's error ([`EngineError::Cancelled`]).
pub fn is_cancelled(e: &anyhow::Error) -> bool {
    matches!(
        e.downcast_ref::<EngineError>(),
        Some(EngineError::Cancelled)
    )
}

/// A pipeline run to completion: everything `run`, `export` and the report need.
pub struct Executed {
    pub pipeline: Pipeline,
    pub collection: Collection,
    pub edges: Vec<(usize, usize)>,
    pub engine: Engine,
    pub outputs: scheduler::Outputs,
    /// `initial`, then `pairwise` (the first refiner), then the other refiners by name.
    pub methods: Vec<MethodMaps>,
    pub store_dir: PathBuf,
    pub geodesics: bool,
    /// One line per shape whose mesh is not one manifold component, printed before the run.
    pub warnings: Vec<String>,
    show_progress: bool,
}

/// Loads the pipeline (the built-in demo when `pipeline` is `None`, with `set` overrides) and
/// runs every stage through the cache (a filled cache makes this a sequence of lookups).
pub fn execute(
    pipeline: Option<&Path>,
    set: &[String],
    options: &RunOptions,
) -> anyhow::Result<Executed> {
    execute_pipeline(Pipeline::load(pipeline, set)?, options)
}

/// [`execute`] of a pipeline already loaded.
pub fn execute_pipeline(pipeline: Pipeline, options: &RunOptions) -> anyhow::Result<Executed> {
    let Prepared {
        pipeline,
        collection,
        engine,
        store_dir,
        warnings,
    } = prepare(pipeline, options)?;
    let config = &pipeline.config;
    if config.graph.kind == GraphKind::Knn {
        // The k-nearest graph ranks shapes by their eigenvalues: compute the eigenbases (through
        // the cache, so the scheduler then finds them: each shape's own, with its overrides)
        // before the edges exist.
        for s in &collection.shapes {
            let params = config.shape_params(&s.name)?.eigenbasis;
            let e = engine.eigenbasis(s, &params)?;
            // The graph reads the eigenvalues: a damaged blob is quarantined here and its
            // entry recomputed by the second call.
            if let Err(EngineError::InputDamaged(_)) = engine.verify_inputs(&[&e.provenance]) {
                engine.eigenbasis(s, &params)?;
            }
        }
    }
    let edges = super::graph::graph_edges_in(&pipeline, &collection, Some(&engine.store))?;
    if let Some(store) = crate::engine::store_access::unwritable_store(engine.store.access()) {
        // Name every instance the read-only store lacks now, rather than the first one the
        // scheduler happens to reach.
        let st = crate::status::status(&pipeline, &collection, &edges, &engine.store)?;
        // The evaluation is computed without being stored when the store cannot take it
        // (`Engine::evaluation`).
        let missing: Vec<String> = st
            .iter()
            .filter(|t| {
                t.state == crate::status::State::Stale
                    && t.stage != crate::instances::stage::EVALUATION
            })
            .map(|t| format!("{}: {}", t.label, t.reasons.join("; ")))
            .collect();
        let waiting = st
            .iter()
            .filter(|t| {
                t.state == crate::status::State::Waiting
                    && t.stage != crate::instances::stage::EVALUATION
            })
            .count();
        if !missing.is_empty() {
            return Err(EngineError::ReadOnlyMiss {
                store,
                missing,
                waiting,
            }
            .into());
        }
    }
    let geodesics = needs_geodesics(config, &collection);
    let mut x = Executed {
        pipeline,
        collection,
        edges,
        engine,
        outputs: scheduler::Outputs::default(),
        methods: Vec::new(),
        store_dir,
        geodesics,
        warnings,
        show_progress: options.show_progress,
    };
    x.run_plan()?;
    Ok(x)
}

/// How many times at most the plan runs in one command: a blob found damaged when it is about
/// to be read makes the plan run again (its entry then misses and recomputes). Each pass that
/// fails so has quarantined at least one more blob, so the passes end; this bounds them.
pub const MAX_PASSES: usize = 5;

pub(crate) fn is_input_damaged(e: &anyhow::Error) -> bool {
    matches!(
        e.downcast_ref::<EngineError>(),
        Some(EngineError::InputDamaged(_))
    )
}

/// Runs `plan` on `engine`, again while a stage finds an input damaged (its entry then misses
/// and recomputes, the rest hits), [`MAX_PASSES`] times in all; says what was repaired.
pub(crate) fn run_passes(
    plan: &Plan,
    engine: &Engine,
    show_progress: bool,
    progress: Option<&Progress>,
) -> Result<scheduler::Outputs, EngineError> {
    let workers = workers(plan.config);
    let mut pass = 1;
    let outputs = loop {
        let own;
        let progress = match progress {
            Some(p) => p,
            None => {
                own = Progress::new(show_progress);
                &own
            }
        };
        match scheduler::run(plan, engine, workers, progress) {
            Err(EngineError::InputDamaged(_)) if pass < MAX_PASSES => {
                pass += 1;
                engine.counts.begin_pass();
            }
            other => break other,
        }
    };
    print_repairs(engine);
    outputs
}

impl Executed {
    /// Runs every stage through the cache (again, when called again: what a damaged input's
    /// quarantine made miss recomputes, the rest hits), up to [`MAX_PASSES`] times while a
    /// stage finds an input damaged; then gathers each method's maps.
    fn run_plan(&mut self) -> anyhow::Result<()> {
        let plan = Plan {
            shapes: &self.collection.shapes,
            edges: &self.edges,
            config: &self.pipeline.config,
            geodesics: self.geodesics,
            shard: None,
        };
        let outputs = run_passes(&plan, &self.engine, self.show_progress, None)?;
        self.methods = methods_of(&outputs);
        self.outputs = outputs;
        Ok(())
    }

    /// Runs `work`, which reads stored blobs (verifying them first, `Engine::verify_inputs`);
    /// when it finds one damaged (quarantined and recorded as a repair), runs the plan again and
    /// retries, [`MAX_PASSES`] times in all.
    pub fn with_inputs<T>(
        &mut self,
        mut work: impl FnMut(&Executed) -> anyhow::Result<T>,
    ) -> anyhow::Result<T> {
        let mut pass = 1;
        loop {
            match work(self) {
                Err(e) if pass < MAX_PASSES && is_input_damaged(&e) => {
                    pass += 1;
                    self.engine.counts.begin_pass();
                    self.run_plan()?;
                }
                Err(e) => {
                    print_repairs(&self.engine);
                    return Err(e);
                }
                Ok(t) => return Ok(t),
            }
        }
    }

    /// The evaluation of every method, through the cache (`Engine::evaluate`).
    pub fn evaluate(&self) -> Result<RunEvaluation, EngineError> {
        self.engine.evaluate(
            &self.collection,
            &self.edges,
            &self.methods,
            &self.outputs.geodesics,
        )
    }

    /// Verifies the point maps (and with `fmaps` the functional maps) of `methods` before
    /// they are read.
    pub fn verify_maps<'a>(
        &self,
        methods: impl IntoIterator<Item = &'a MethodMaps>,
        fmaps: bool,
    ) -> Result<(), EngineError> {
        let mut read = Vec::new();
        for m in methods {
            for a in &m.maps {
                read.push(&a.map_provenance);
                if fmaps {
                    read.push(&a.fmap_provenance);
                }
            }
        }
        self.engine.verify_inputs(&read)
    }
}

/// `initial`, then `pairwise` (the first refiner), then the other refiners, then the collection
/// stages' maps.
fn methods_of(outputs: &scheduler::Outputs) -> Vec<MethodMaps> {
    let finished = |slots: &[std::sync::OnceLock<Arc<MapArtifact>>]| -> Vec<Arc<MapArtifact>> {
        slots
            .iter()
            .map(|s| s.get().expect("finished").clone())
            .collect()
    };
    let mut methods = vec![MethodMaps {
        name: crate::evaluation::INITIAL.into(),
        maps: finished(&outputs.initial),
    }];
    for (k, (r, slots)) in outputs.refined.iter().enumerate() {
        let name = if k == 0 {
            crate::evaluation::PAIRWISE.to_string()
        } else {
            r.name().to_string()
        };
        methods.push(MethodMaps {
            name,
            maps: finished(slots),
        });
    }
    if let Some(maps) = outputs.consistent.get() {
        methods.push(MethodMaps {
            name: crate::evaluation::REFINED.into(),
            maps: maps.clone(),
        });
    }
    if let Some(maps) = outputs.consistent_zoomout.get() {
        methods.push(MethodMaps {
            name: crate::evaluation::CONSISTENT_ZOOMOUT.into(),
            maps: maps.clone(),
        });
    }
    methods
}
