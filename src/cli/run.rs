//! `cycomatch run [PIPELINE]`: the whole pipeline, incrementally.

//!
//! A thin wrapper over the run service (`crate::run`): this runs the pipeline, then evaluates,
//! exports the maps, records the run and prints the summary.

use crate::evaluation::RunEvaluation;
use crate::io;
use crate::run::{execute, Executed, RunOptions};
use serde::Serialize;
use std::path::PathBuf;
use std::process::ExitCode;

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

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    if let Some(shard) = a.shard {
        return super::run_shard::run(&a, shard);
    }
    let started = std::time::Instant::now();
    let overlay = a.overlay.dir();
    let mut x = execute(
        a.pipeline.as_deref(),
        &a.set,
        &RunOptions {
            show_progress: !a.quiet && !a.json,
            overlay,
            cancel: None,
        },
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
