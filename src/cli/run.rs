//! `cycomatch run [PIPELINE]`: the whole pipeline, incrementally.

//!
//! A thin wrapper over the run service (`crate::run::complete`: the pipeline run, evaluated, its
//! maps exported, the run recorded): this prints the summary.

use crate::run::complete::RunSummary;
use crate::run::RunOptions;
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

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    if let Some(shard) = a.shard {
        return super::run_shard::run(&a, shard);
    }
    let overlay = a.overlay.dir();
    let (_, summary) = crate::run::complete::run_pipeline(
        a.pipeline.as_deref(),
        &a.set,
        &RunOptions {
            show_progress: !a.quiet && !a.json,
            overlay,
            cancel: None,
        },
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
    // The stage column is as wide as the longest name (`consistent_pointmaps` is 20).
    let w = s.stages.keys().map(|name| name.len()).fold(14, usize::max);
    println!(
        "  {:<w$} {:>9} {:>7} {:>10}",
        "stage", "computed", "cached", "seconds"
    );
    for (name, c) in &s.stages {
        println!(
            "  {:<w$} {:>9} {:>7} {:>10.2}",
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
