//! `cycomatch run [PIPELINE]`: the whole pipeline, incrementally.

use crate::collection::{load_collection, Collection};
use crate::engine::{Engine, MapArtifact};
use crate::evaluation::{MethodMaps, RunEvaluation};
use crate::io;
use crate::pipeline::config::{GraphKind, RefinerKind};
use crate::pipeline::Pipeline;
use crate::scheduler::{self, Plan, Progress};
use anyhow::Context;
use serde::Serialize;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

#[derive(clap::Args, Debug)]
#[command(
    long_about = "Run a pipeline: per-shape stages (eigenbasis, geodesics, SHOT), per-edge \
matching (initial map, Algorithm 1 or ZoomOut), evaluation against ground truth when the \
collection has it, and export of the maps. Every stage goes through the cache, so a rerun \
computes only what a change invalidated, and a run killed half-way resumes where it stopped.\n\n\
Without PIPELINE it runs the built-in demo on a synthetic collection.\n\n\
Examples:\n  cycomatch run\n  cycomatch run pipelines/faust_r_subject.toml --set collection.glob='tr_reg_01*'\n  cycomatch run pipelines/faust_r_subject.toml --set refine.alpha=0.4 --json"
)]
pub struct Args {
    /// Pipeline file (TOML). Default: the built-in demo.
    pub pipeline: Option<PathBuf>,
    /// Override a key of the pipeline: --set refine.alpha=0.4 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// No progress bars.
    #[arg(long, short)]
    pub quiet: bool,
    /// Print one JSON document (summary, per stage computed and cached counts, errors).
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub overlay: super::OverlayArg,
    /// Compute only shard I of N of the stage instances (e.g. 0/4), against the store every
    /// shard shares; the others' are taken from it when they are stored. Start N shards (one per
    /// process or cluster task), then `cycomatch run` once more to evaluate and export.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<crate::scheduler::Shard>,
    /// With --shard: only this phase, whose earlier phases every shard has finished (shapes:
    /// eigenbases, geodesics, SHOT; edges: initial maps, refiners; collection: the collection
    /// stages). Without it a shard runs the phases in order.
    #[arg(long, value_enum, requires = "shard")]
    pub phase: Option<crate::scheduler::Phase>,
    /// With --shard: append a line (label, key, host, pid) to FILE for every stage instance this
    /// shard computes, as soon as it is stored: which shard computed what, kept even if the
    /// process is killed.
    #[arg(long, value_name = "FILE", requires = "shard")]
    pub log_computed: Option<PathBuf>,
}

#[derive(Serialize)]
struct RunSummary {
    pipeline: String,
    collection: String,
    shapes: usize,
    edges: usize,
    store: String,
    output: String,
    seconds: f64,
    stages: std::collections::BTreeMap<String, crate::engine::counters::StageCount>,
    #[serde(skip_serializing_if = "Option::is_none")]
    evaluation: Option<RunEvaluation>,
    /// Entries found damaged (a blob that failed its hash, size, header or range check, a
    /// corrupt manifest, a missing blob), quarantined and recomputed by this run.
    repaired: Vec<crate::engine::Repair>,
    /// What full verification of blobs hashed (`CYCOMATCH_VERIFY_BLOBS=0` turns it off).
    verified: cycomatch_cache::ReadVerification,
    /// Entries other processes on the store were computing (taken from the store when they
    /// were done), and stale claims of dead or silent processes taken over.
    claims: crate::engine::ClaimActivity,
    /// How the store was opened: `read_write`, `read_only` (hits only, nothing written) or
    /// `overlay` (a read-only store with new entries in a writable overlay).
    store_access: cycomatch_cache::StoreAccess,
    /// One line per shape whose mesh is not one manifold component (`mesh_checks`).
    warnings: Vec<String>,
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

/// A k-nearest graph is chosen from the shapes' eigenvalues, so before their eigenbases are
/// stored its edges are not known (`status` and `graph` then show the shapes' stages only).
#[derive(Debug, thiserror::Error)]
#[error("graph.kind = \"knn\" needs the eigenbasis of {shape:?}, which is not in the cache yet: `cycomatch run` computes the eigenbases first")]
pub struct GraphNeedsEigenbases {
    pub shape: String,
}

/// The graph's edges for commands that only look (`status`, `graph`): none yet, with a note on
/// stderr, while a k-nearest graph waits for the eigenbases it is chosen from.
pub fn edges_known_so_far(
    p: &Pipeline,
    c: &Collection,
    overlay: Option<&std::path::Path>,
) -> anyhow::Result<Vec<(usize, usize)>> {
    match graph_edges(p, c, overlay) {
        Err(e) if e.downcast_ref::<GraphNeedsEigenbases>().is_some() => {
            let shape = &e
                .downcast_ref::<GraphNeedsEigenbases>()
                .expect("checked")
                .shape;
            eprintln!(
                "note: graph.kind = \"knn\" chooses the edges from the shapes' eigenvalues, and the \
                 eigenbasis of {shape:?} is not in the cache yet: only the per-shape stages are listed \
                 (a run computes the eigenbases first, then the edges)"
            );
            Ok(Vec::new())
        }
        r => r,
    }
}

/// The directed edges of the pipeline's graph. `kind = "knn"` reads every shape's eigenvalues
/// from the cache (a run computes the eigenbases before it asks; `status`, `graph` and `cache`
/// report the missing ones instead of computing them).
pub fn graph_edges(
    p: &Pipeline,
    c: &Collection,
    overlay: Option<&std::path::Path>,
) -> anyhow::Result<Vec<(usize, usize)>> {
    let n = c.shapes.len();
    match p.config.graph.kind {
        GraphKind::Knn => {
            let store_dir = p.store_dir();
            let store = crate::engine::open_store(&store_dir, overlay)
                .with_context(|| format!("opening the cache at {}", store_dir.display()))?;
            let mut values = Vec::with_capacity(n);
            for s in &c.shapes {
                let desc = crate::engine::keys::eigenbasis(s.digest, &p.config.eigenbasis)?;
                match store.lookup(&desc.key())? {
                    cycomatch_cache::Lookup::Hit(m) => {
                        // Only the eigenvalues are read, after their full check.
                        if let Some(r) = m.outputs.get("values") {
                            store.verify_blob(r)?;
                        }
                        values.push(crate::engine::EigenArtifact::open(&store, &m)?)
                    }
                    cycomatch_cache::Lookup::Miss(_) => {
                        return Err(GraphNeedsEigenbases {
                            shape: s.name.clone(),
                        }
                        .into())
                    }
                }
            }
            let spectra: Vec<&[f64]> = values.iter().map(|e| e.spectrum().values).collect();
            let defaults = cycomatch_stages::cycles::GraphParams::default();
            let params = cycomatch_stages::cycles::GraphParams {
                kind: cycomatch_stages::cycles::GraphKind::KNearest {
                    k: p.config.graph.k.unwrap_or(3),
                },
                shape_dna_count: p
                    .config
                    .graph
                    .shape_dna_count
                    .unwrap_or(defaults.shape_dna_count),
            };
            let graph = cycomatch_stages::cycles::ShapeGraph::from_params(&params, &spectra)
                .context("building the k-nearest shape graph ([graph] kind = \"knn\")")?;
            Ok(graph.edges().to_vec())
        }
        GraphKind::Complete => Ok((0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .collect()),
        GraphKind::Edges => {
            let find = |name: &str| {
                c.shapes
                    .iter()
                    .position(|s| s.name == name)
                    .with_context(|| {
                        format!("graph.edges names {name:?}, which is not in the collection")
                    })
            };
            p.config
                .graph
                .edges
                .iter()
                .map(|[a, b]| Ok((find(a)?, find(b)?)))
                .collect()
        }
    }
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

/// Loads the pipeline and runs every stage through the cache (a fresh cache makes this a
/// sequence of lookups).
pub fn execute(
    pipeline: Option<&std::path::Path>,
    set: &[String],
    show_progress: bool,
    overlay: Option<&std::path::Path>,
) -> anyhow::Result<Executed> {
    let pipeline = Pipeline::load(pipeline, set)?;
    let collection = load_collection(&pipeline)?;
    let warnings =
        crate::mesh_checks::shape_warnings(&collection.shapes.iter().collect::<Vec<_>>());
    crate::mesh_checks::print_warnings(&warnings);
    let store_dir = pipeline.store_dir();
    let store = crate::engine::open_store(&store_dir, overlay)
        .with_context(|| format!("opening the cache at {}", store_dir.display()))?;
    let engine = Engine::new(store);
    let config = &pipeline.config;
    if config.graph.kind == GraphKind::Knn {
        // The k-nearest graph ranks shapes by their eigenvalues: compute the eigenbases (through
        // the cache, so the scheduler then finds them) before the edges exist.
        for s in &collection.shapes {
            let e = engine.eigenbasis(s, &config.eigenbasis)?;
            // The graph reads the eigenvalues: a damaged blob is quarantined here and its
            // entry recomputed by the second call.
            if let Err(crate::engine::EngineError::InputDamaged(_)) =
                engine.verify_inputs(&[&e.provenance])
            {
                engine.eigenbasis(s, &config.eigenbasis)?;
            }
        }
    }
    let edges = graph_edges(&pipeline, &collection, overlay)?;
    if let Some(store) = crate::engine::store_access::unwritable_store(engine.store.access()) {
        // Name every instance the read-only store lacks now, rather than the first one the
        // scheduler happens to reach.
        let st = crate::status::status(&pipeline, &collection, &edges, &engine.store)?;
        // The evaluation is computed without being stored when the store cannot take it
        // (`Engine::evaluation`).
        let missing: Vec<String> = st
            .iter()
            .filter(|t| t.state == crate::status::State::Stale && t.stage != "evaluation")
            .map(|t| format!("{}: {}", t.label, t.reasons.join("; ")))
            .collect();
        let waiting = st
            .iter()
            .filter(|t| t.state == crate::status::State::Waiting && t.stage != "evaluation")
            .count();
        if !missing.is_empty() {
            return Err(crate::engine::EngineError::ReadOnlyMiss {
                store,
                missing,
                waiting,
            }
            .into());
        }
    }
    let geodesics =
        config.pairwise.refiners.contains(&RefinerKind::Algorithm1) || collection.truth.is_known();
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
        show_progress,
    };
    x.run_plan()?;
    Ok(x)
}

/// How many times at most the plan runs in one command: a blob found damaged when it is about
/// to be read makes the plan run again (its entry then misses and recomputes). Each pass that
/// fails so has quarantined at least one more blob, so the passes end; this bounds them.
pub const MAX_PASSES: usize = 5;

fn is_input_damaged(e: &anyhow::Error) -> bool {
    matches!(
        e.downcast_ref::<crate::engine::EngineError>(),
        Some(crate::engine::EngineError::InputDamaged(_))
    )
}

impl Executed {
    /// Runs every stage through the cache (again, when called again: what a damaged input's
    /// quarantine made miss recomputes, the rest hits), up to [`MAX_PASSES`] times while a
    /// stage finds an input damaged; then gathers each method's maps.
    fn run_plan(&mut self) -> anyhow::Result<()> {
        let config = &self.pipeline.config;
        let plan = Plan {
            shapes: &self.collection.shapes,
            edges: &self.edges,
            config,
            geodesics: self.geodesics,
            shard: None,
        };
        let workers = config
            .run
            .workers
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()));
        let mut pass = 1;
        let outputs = loop {
            let progress = Progress::new(self.show_progress);
            match scheduler::run(&plan, &self.engine, workers, &progress) {
                Err(crate::engine::EngineError::InputDamaged(_)) if pass < MAX_PASSES => {
                    pass += 1;
                    self.engine.counts.begin_pass();
                }
                other => break other,
            }
        };
        print_repairs(&self.engine);
        let outputs = outputs?;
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
    pub fn evaluate(&self) -> Result<RunEvaluation, crate::engine::EngineError> {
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
    ) -> Result<(), crate::engine::EngineError> {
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
        name: "initial".into(),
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
            name: "refined".into(),
            maps: maps.clone(),
        });
    }
    if let Some(maps) = outputs.consistent_zoomout.get() {
        methods.push(MethodMaps {
            name: "consistent_zoomout".into(),
            maps: maps.clone(),
        });
    }
    methods
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    if let Some(shard) = a.shard {
        return super::run_shard::run(&a, shard);
    }
    let started = std::time::Instant::now();
    let overlay = a.overlay.dir();
    let mut x = execute(
        a.pipeline.as_deref(),
        &a.set,
        !a.quiet && !a.json,
        overlay.as_deref(),
    )?;
    let out_dir = x.pipeline.export_dir();
    let evaluation = x.with_inputs(|x| {
        let evaluation = match x.collection.truth.is_known() || x.geodesics {
            true => Some(x.evaluate()?),
            false => None,
        };
        if x.pipeline.config.export.maps {
            x.verify_maps(&x.methods, false)?;
            for m in &x.methods {
                let dir = out_dir.join("maps").join(&m.name);
                for (e, &(i, j)) in x.edges.iter().enumerate() {
                    let (s, t) = (&x.collection.shapes[i], &x.collection.shapes[j]);
                    io::write_map(
                        dir.join(io::groundtruth::map_file_name(&s.name, &t.name)),
                        &s.map_to_input(t, m.maps[e].map()),
                        &s.name,
                        &t.name,
                    )?;
                }
            }
        }
        Ok(evaluation)
    })?;
    let Executed {
        pipeline,
        collection,
        edges,
        engine,
        store_dir,
        warnings,
        ..
    } = &x;
    engine.record_run(&pipeline.name)?;
    let summary = RunSummary {
        pipeline: pipeline
            .file
            .as_ref()
            .map_or("<built-in demo>".into(), |p| p.display().to_string()),
        collection: collection.source.clone(),
        shapes: collection.shapes.len(),
        edges: edges.len(),
        store: store_dir.display().to_string(),
        output: out_dir.display().to_string(),
        seconds: started.elapsed().as_secs_f64(),
        stages: engine.counts.snapshot(),
        evaluation,
        repaired: engine.repairs.snapshot(),
        verified: engine.store.read_verification(),
        claims: engine.sharing.snapshot(),
        store_access: engine.store.access().clone(),
        warnings: warnings.clone(),
    };
    io::write_atomically(
        &out_dir.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print_summary(&summary);
    }
    Ok(ExitCode::SUCCESS)
}

fn print_summary(s: &RunSummary) {
    println!(
        "pipeline {} on {} ({} shapes, {} directed edges) in {:.2} s",
        s.pipeline, s.collection, s.shapes, s.edges, s.seconds
    );
    println!(
        "  {:<14} {:>9} {:>7} {:>10}",
        "stage", "computed", "cached", "seconds"
    );
    for (name, c) in &s.stages {
        println!(
            "  {:<14} {:>9} {:>7} {:>10.2}",
            name, c.computed, c.cached, c.compute_seconds
        );
    }
    if let Some(e) = &s.evaluation {
        print!("{}", super::table::methods_table(e));
    }
    println!(
        "results: {} (maps/, summary.json); cache: {}",
        s.output, s.store
    );
}
