//! One shard of a pipeline against the store every shard shares (`scheduler/shard.rs` has the
//! assignment): this process's instances computed, the others' opened from the store, waiting
//! for them while it has nothing else to do. A shard neither evaluates nor exports.

use super::pipeline::{needs_geodesics, prepare, run_passes, Prepared, RunOptions};
use crate::pipeline::Pipeline;
use crate::scheduler::{Phase, Plan, Progress, Shard, ShardRun};
use anyhow::Context;
use std::path::PathBuf;

/// Which share of the pipeline this process computes.
#[derive(Debug, Clone)]
pub struct ShardRequest {
    pub shard: Shard,
    /// Only this phase, whose earlier phases every shard has finished; `None`: all in order.
    pub phase: Option<Phase>,
    /// Append a line (label, key, host, pid) here for every instance this shard computes.
    pub log_computed: Option<PathBuf>,
}

/// A shard's run: the preamble's pipeline, collection and engine (with its counts and the
/// labels it computed), the phases run and the graph's edges.
pub struct ShardOutcome {
    pub prepared: Prepared,
    pub phases: Vec<Phase>,
    pub edges: Vec<(usize, usize)>,
}

/// Runs `request`'s share of `pipeline`; the store must be writable (or have an overlay).
pub fn run_shard(
    pipeline: Pipeline,
    request: &ShardRequest,
    options: &RunOptions,
) -> anyhow::Result<ShardOutcome> {
    let prepared = prepare(pipeline, options)?;
    let Prepared {
        pipeline,
        collection,
        engine,
        ..
    } = &prepared;
    if let Some(ro) = crate::engine::store_access::unwritable_store(engine.store.access()) {
        anyhow::bail!(
            "--shard computes into the store, and {} is read-only: give a writable store (or --cache-overlay DIR)",
            ro.display()
        );
    }
    if let Some(log) = &request.log_computed {
        engine
            .log_computed_to(log)
            .with_context(|| format!("--log-computed {}", log.display()))?;
    }
    let config = &pipeline.config;
    let phases = match request.phase {
        Some(p) => vec![p],
        None => Phase::ALL.to_vec(),
    };
    let geodesics = needs_geodesics(config, collection);
    let progress = Progress::new(options.show_progress);
    let mut edges: Vec<(usize, usize)> = Vec::new();
    for &phase in &phases {
        if phase > Phase::Shapes && edges.is_empty() {
            // Every shape's stages are stored by now (this shard waited for the others'), so a
            // k-nearest graph can read the eigenvalues it ranks shapes by.
            edges = super::graph::graph_edges_in(pipeline, collection, Some(&engine.store))?;
        }
        let plan = Plan {
            shapes: &collection.shapes,
            edges: &edges,
            config,
            geodesics,
            shard: Some(ShardRun {
                shard: request.shard,
                phase,
                strict: request.phase.is_some(),
            }),
        };
        // A blob found damaged when about to be read is quarantined and the phase run again:
        // its entry then misses and recomputes, the rest hits (as a plain run does).
        run_passes(&plan, engine, options.show_progress, Some(&progress))?;
    }
    Ok(ShardOutcome {
        prepared,
        phases,
        edges,
    })
}
