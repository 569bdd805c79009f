//! `cycomatch run PIPELINE --shard I/N [--phase shapes|edges|collection]`: this process's share
//! of a pipeline, against the store every shard shares (`scheduler/shard.rs` has the assignment).
//!
//! A shard computes its instances and opens the others' from the store, waiting for them while
//! it has nothing else to do, so N shards started at once (N processes here, or a cluster job
//! array) finish the pipeline between them and each instance is computed once. A shard neither
//! evaluates nor exports: afterwards a plain `cycomatch run PIPELINE` (every stage a hit) does,
//! and records the run's entries as gc roots.

use crate::collection::load_collection;
use crate::engine::Engine;
use crate::pipeline::config::RefinerKind;
use crate::pipeline::Pipeline;
use crate::scheduler::{self, Phase, Plan, Progress, Shard, ShardRun};
use anyhow::Context;
use serde::Serialize;
use std::process::ExitCode;

#[derive(Serialize)]
struct ShardSummary {
    pipeline: String,
    shard: String,
    phases: Vec<&'static str>,
    shapes: usize,
    edges: usize,
    store: String,
    seconds: f64,
    stages: std::collections::BTreeMap<String, crate::engine::counters::StageCount>,
    /// The labels of the instances this shard computed.
    computed: Vec<String>,
    claims: crate::engine::ClaimActivity,
    repaired: Vec<crate::engine::Repair>,
    warnings: Vec<String>,
}

pub fn run(a: &super::run::Args, shard: Shard) -> anyhow::Result<ExitCode> {
    let started = std::time::Instant::now();
    let overlay = a.overlay.dir();
    let pipeline = Pipeline::load(a.pipeline.as_deref(), &a.set)?;
    let collection = load_collection(&pipeline)?;
    let warnings =
        crate::mesh_checks::shape_warnings(&collection.shapes.iter().collect::<Vec<_>>());
    crate::mesh_checks::print_warnings(&warnings);
    let store_dir = pipeline.store_dir();
    let store = crate::engine::open_store(&store_dir, overlay.as_deref())
        .with_context(|| format!("opening the cache at {}", store_dir.display()))?;
    if let Some(ro) = crate::engine::store_access::unwritable_store(store.access()) {
        anyhow::bail!(
            "--shard computes into the store, and {} is read-only: give a writable store (or --cache-overlay DIR)",
            ro.display()
        );
    }
    let engine = Engine::new(store);
    if let Some(log) = &a.log_computed {
        engine
            .log_computed_to(log)
            .with_context(|| format!("--log-computed {}", log.display()))?;
    }
    let config = &pipeline.config;
    let phases = match a.phase {
        Some(p) => vec![p],
        None => Phase::ALL.to_vec(),
    };
    let geodesics =
        config.pairwise.refiners.contains(&RefinerKind::Algorithm1) || collection.truth.is_known();
    let workers = config
        .run
        .workers
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()));
    let progress = Progress::new(!a.quiet && !a.json);
    let mut edges: Vec<(usize, usize)> = Vec::new();
    for &phase in &phases {
        if phase > Phase::Shapes && edges.is_empty() {
            // Every shape's stages are stored by now (this shard waited for the others'), so a
            // k-nearest graph can read the eigenvalues it ranks shapes by.
            edges = super::run::graph_edges(&pipeline, &collection, overlay.as_deref())?;
        }
        let plan = Plan {
            shapes: &collection.shapes,
            edges: &edges,
            config,
            geodesics,
            shard: Some(ShardRun {
                shard,
                phase,
                strict: a.phase.is_some(),
            }),
        };
        // A blob found damaged when about to be read is quarantined and the phase run again:
        // its entry then misses and recomputes, the rest hits (as `run` does).
        let mut pass = 1;
        let outcome = loop {
            match scheduler::run(&plan, &engine, workers, &progress) {
                Err(crate::engine::EngineError::InputDamaged(_))
                    if pass < super::run::MAX_PASSES =>
                {
                    pass += 1;
                }
                other => break other,
            }
        };
        super::run::print_repairs(&engine);
        outcome?;
    }
    let computed = engine
        .computed
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .clone();
    let summary = ShardSummary {
        pipeline: pipeline.name.clone(),
        shard: shard.to_string(),
        phases: phases.iter().map(|p| p.name()).collect(),
        shapes: collection.shapes.len(),
        edges: edges.len(),
        store: store_dir.display().to_string(),
        seconds: started.elapsed().as_secs_f64(),
        stages: engine.counts.snapshot(),
        computed,
        claims: engine.sharing.snapshot(),
        repaired: engine.repairs.snapshot(),
        warnings,
    };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        let phases = summary.phases.join(", ");
        println!(
            "shard {} of {} ({phases}): computed {} stage instances in {:.1} s; the others' taken from the store",
            shard.index,
            shard.count,
            summary.computed.len(),
            summary.seconds
        );
        println!(
            "when every shard is done, `cycomatch run` of the same pipeline evaluates, exports and records the run"
        );
    }
    Ok(ExitCode::SUCCESS)
}
