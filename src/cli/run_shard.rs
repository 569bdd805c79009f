//! `cycomatch run PIPELINE --shard I/N [--phase shapes|edges|collection]`: this process's share
//! of a pipeline, against the store every shard shares (`scheduler/shard.rs` has the assignment).
//!
//! A shard computes its instances and opens the others' from the store, waiting for them while
//! it has nothing else to do, so N shards started at once (N processes here, or a cluster job
//! array) finish the pipeline between them and each instance is computed once. A shard neither
//! evaluates nor exports: afterwards a plain `cycomatch run PIPELINE` (every stage a hit) does,
//! and records the run's entries as gc roots.

//!
//! A thin wrapper over the run service's `run::shard::run_shard`, which shares the preamble of
//! every pipeline run (`run::prepare`).

use crate::pipeline::Pipeline;
use crate::run::shard::{run_shard, ShardOutcome, ShardRequest};
use crate::run::{Prepared, RunOptions};
use crate::scheduler::Shard;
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
    let pipeline = Pipeline::load(a.pipeline.as_deref(), &a.set)?;
    let request = ShardRequest {
        shard,
        phase: a.phase,
        log_computed: a.log_computed.clone(),
    };
    let options = RunOptions {
        show_progress: !a.quiet && !a.json,
        overlay: a.overlay.dir(),
        cancel: None,
    };
    let ShardOutcome {
        prepared:
            Prepared {
                pipeline,
                collection,
                engine,
                store_dir,
                warnings,
            },
        phases,
        edges,
    } = run_shard(pipeline, &request, &options)?;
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
