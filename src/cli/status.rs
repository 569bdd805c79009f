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
    if a.json {
        println!("{}", serde_json::to_string_pretty(&st)?);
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
    Ok(ExitCode::SUCCESS)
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
