//! `cycomatch status PIPELINE`: a dry run.

use crate::collection::load_collection;
use crate::pipeline::Pipeline;
use crate::status::{status, State};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
#[command(
    long_about = "Show, without running anything, which stage instances of a pipeline are \
fresh (in the cache) and which a run would compute, with the reason: the parameter that changed \
(old and new value), the input that changed, or never computed."
)]
pub struct Args {
    /// Pipeline file (default: the built-in demo).
    pub pipeline: Option<PathBuf>,
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// List every instance, not only the stale ones.
    #[arg(long)]
    pub all: bool,
    #[arg(long)]
    pub json: bool,
    /// Also show how `run --shard I/N` would split the plan N ways: per phase and shard, its
    /// instances, how many are still to compute, the expected seconds the split balances and the
    /// compute seconds the store recorded for the shard's stored entries.
    #[arg(long, value_name = "N")]
    pub shards: Option<usize>,
    #[command(flatten)]
    pub overlay: super::OverlayArg,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let pipeline = Pipeline::load(a.pipeline.as_deref(), &a.set)?;
    let collection = load_collection(&pipeline)?;
    let overlay = a.overlay.dir();
    let edges = crate::run::edges_known_so_far(&pipeline, &collection, overlay.as_deref())?;
    let store = crate::run::store::open_for_inspection(&pipeline.store_dir(), overlay.as_deref())?;
    let st = status(&pipeline, &collection, &edges, &store)?;
    let shards = match a.shards {
        Some(0) => anyhow::bail!("--shards must be at least 1"),
        Some(n) => Some(shard_table(&pipeline, &collection, &edges, &st, n)),
        None => None,
    };
    if a.json {
        let doc = match &shards {
            Some(rows) => serde_json::json!({ "instances": st, "shards": rows }),
            None => serde_json::to_value(&st)?,
        };
        println!("{}", serde_json::to_string_pretty(&doc)?);
        return Ok(ExitCode::SUCCESS);
    }
    let mut counts: BTreeMap<&str, [usize; 3]> = BTreeMap::new();
    for t in &st {
        let c = counts.entry(&t.stage).or_default();
        c[match t.state {
            State::Fresh => 0,
            State::Stale => 1,
            State::Waiting => 2,
        }] += 1;
    }
    // The stage column is as wide as the longest name.
    let w = counts.keys().map(|s| s.len()).fold(14, usize::max);
    println!(
        "{:<w$} {:>6} {:>6} {:>8}",
        "stage", "fresh", "stale", "waiting"
    );
    for (s, c) in &counts {
        println!("{:<w$} {:>6} {:>6} {:>8}", s, c[0], c[1], c[2]);
    }
    for t in st.iter().filter(|t| a.all || t.state != State::Fresh) {
        let state = format!("{:?}", t.state).to_lowercase();
        println!("{:<8} {}: {}", state, t.label, reasons_line(&t.reasons));
    }
    if let (Some(rows), Some(n)) = (&shards, a.shards) {
        print_shards(rows, n, edges.len());
    }
    Ok(ExitCode::SUCCESS)
}

/// One phase's share of one shard (`status --shards N`).
#[derive(Debug, Clone, Default, serde::Serialize)]
struct ShardRow {
    phase: &'static str,
    shard: usize,
    /// Stage instances (cache entries) of the shard's tasks.
    instances: usize,
    /// Of those, the ones a run would compute (stale or waiting).
    to_compute: usize,
    /// The cost model the split balances (seconds of one FAUST_r-sized instance on one core).
    expected_seconds: f64,
    /// Compute seconds the store recorded for the shard's stored entries.
    recorded_seconds: f64,
    /// How many of its entries have a recorded time.
    recorded_instances: usize,
}

/// Per phase and shard: the split `run --shard I/count` makes (`scheduler::shard_plan`, the
/// function the run uses), with each shard's instances from `st`.
fn shard_table(
    pipeline: &Pipeline,
    collection: &crate::collection::Collection,
    edges: &[(usize, usize)],
    st: &[crate::status::TaskStatus],
    count: usize,
) -> Vec<ShardRow> {
    use crate::scheduler::{shard_plan, Phase};
    let config = &pipeline.config;
    let names: Vec<String> = collection.shapes.iter().map(|s| s.name.clone()).collect();
    let geodesics = crate::run::pipeline::needs_geodesics(config, collection);
    let plan = shard_plan(config, &names, edges, geodesics, count);
    let shard_of: std::collections::HashMap<_, _> = plan.iter().map(|&(t, s, _)| (t, s)).collect();
    let mut rows: Vec<ShardRow> = Phase::ALL
        .iter()
        .flat_map(|&phase| {
            (0..count).map(move |shard| ShardRow {
                phase: phase.name(),
                shard,
                ..Default::default()
            })
        })
        .collect();
    let row = |phase: Phase, shard: usize| phase as usize * count + shard;
    for &(task, s, cost) in &plan {
        rows[row(Phase::of(task), s)].expected_seconds += cost;
    }
    for t in st {
        let Some(task) = t.task else { continue };
        let Some(&s) = shard_of.get(&task) else {
            continue;
        };
        let r = &mut rows[row(Phase::of(task), s)];
        r.instances += 1;
        if t.state != State::Fresh {
            r.to_compute += 1;
        }
        if let Some(secs) = t.compute_seconds {
            r.recorded_seconds += secs;
            r.recorded_instances += 1;
        }
    }
    rows
}

fn print_shards(rows: &[ShardRow], count: usize, edges: usize) {
    println!();
    println!(
        "split {count} ways (`run --shard I/{count}`; {edges} edges known): instances, to compute, \
         expected s (the cost model the split balances), recorded s (the store's compute seconds \
         of the stored entries, with how many have one)"
    );
    println!(
        "{:<11} {:>6} {:>10} {:>11} {:>11} {:>12}",
        "phase", "shard", "instances", "to compute", "expected s", "recorded s"
    );
    for r in rows
        .iter()
        .filter(|r| r.instances > 0 || r.expected_seconds > 0.0)
    {
        println!(
            "{:<11} {:>6} {:>10} {:>11} {:>11.1} {:>12.1} ({})",
            r.phase,
            format!("{}/{count}", r.shard),
            r.instances,
            r.to_compute,
            r.expected_seconds,
            r.recorded_seconds,
            r.recorded_instances
        );
    }
    // How even the split is: the busiest shard's recorded time against the mean of the phase.
    for phase in ["shapes", "edges", "collection"] {
        let secs: Vec<f64> = rows
            .iter()
            .filter(|r| r.phase == phase)
            .map(|r| r.recorded_seconds)
            .collect();
        let total: f64 = secs.iter().sum();
        let busy = secs.iter().filter(|&&x| x > 0.0).count();
        if busy == 1 {
            println!("{phase}: one unit of work, on one shard ({total:.1} s recorded)");
        } else if total > 0.0 {
            let most = secs.iter().copied().fold(0.0, f64::max);
            println!(
                "{phase}: the busiest shard has {:.3} × the mean recorded time ({:.1} of {:.1} s)",
                most * count as f64 / total,
                most,
                total
            );
        }
    }
}

/// Reasons shown on one line of the table: a collection stage waiting on all of a large
/// collection's edges would print hundreds (616 at 80 shapes), so after [`SHOWN_REASONS`] the line
/// says how many more there are (`--json` lists them all).
const SHOWN_REASONS: usize = 3;

fn reasons_line(reasons: &[String]) -> String {
    match reasons.len() {
        0 => "-".to_string(),
        n if n <= SHOWN_REASONS + 1 => reasons.join("; "),
        n => format!(
            "{}; and {} more (--json lists them)",
            reasons[..SHOWN_REASONS].join("; "),
            n - SHOWN_REASONS
        ),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn long_reason_lists_are_cut_with_a_count() {
        let r = |n: usize| -> Vec<String> { (0..n).map(|i| format!("waits on e{i}")).collect() };
        assert_eq!(super::reasons_line(&r(0)), "-");
        assert_eq!(
            super::reasons_line(&r(4)),
            "waits on e0; waits on e1; waits on e2; waits on e3"
        );
        assert_eq!(
            super::reasons_line(&r(616)),
            "waits on e0; waits on e1; waits on e2; and 613 more (--json lists them)"
        );
    }
}
