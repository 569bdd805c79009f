//! `cycomatch graph PIPELINE`: the DAG of stage instances as Graphviz DOT, drawn from the one
//! derivation of the pipeline's instances (`crate::instances`) that the scheduler runs, with
//! each stage's section from the stage table (`engine::stages::ALL`).

use crate::collection::load_collection;
use crate::instances::{instances, needs_geodesics, Pipeline as Instances};
use crate::pipeline::Pipeline;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
#[command(
    long_about = "Print the pipeline's DAG of stage instances (per shape, per edge) as \
Graphviz DOT: `cycomatch graph p.toml | dot -Tsvg > dag.svg`."
)]
pub struct Args {
    pub pipeline: Option<PathBuf>,
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let pipeline = Pipeline::load(a.pipeline.as_deref(), &a.set)?;
    let collection = load_collection(&pipeline)?;
    let edges = crate::run::edges_known_so_far(&pipeline, &collection, None)?;
    print!("{}", dot(&pipeline, &collection, &edges)?);
    Ok(ExitCode::SUCCESS)
}

/// The DOT text: one node line per instance (a per-shape node lists the keys the shape
/// overrides, from the same function the run uses), one arrow per input.
pub fn dot(
    pipeline: &Pipeline,
    collection: &crate::collection::Collection,
    edges: &[(usize, usize)],
) -> anyhow::Result<String> {
    let c = &pipeline.config;
    let names: Vec<String> = collection.shapes.iter().map(|s| s.name.clone()).collect();
    let geodesics = needs_geodesics(c, collection.truth.is_known());
    let all = instances(&Instances {
        config: c,
        shapes: &names,
        edges,
        geodesics,
        evaluation: true,
    });
    let mut dot =
        String::from("digraph pipeline {\n  rankdir=LR;\n  node [shape=box, fontsize=10];\n");
    let params: Vec<_> = names
        .iter()
        .map(|n| c.shape_params(n))
        .collect::<Result<_, _>>()?;
    for i in &all {
        let id = i.label();
        // A per-shape node lists its shape's overrides of its stage's section (the stage table's).
        let section = crate::engine::stages::find(i.stage).and_then(|s| s.section);
        let over = match (i.shape, section) {
            (Some(s), Some(section)) => params[s].overridden_in(section),
            _ => Vec::new(),
        };
        if over.is_empty() {
            let _ = writeln!(dot, "  {};", quoted(&id));
        } else {
            let label = format!("{id}\\n{}", over.join("\\n"));
            let _ = writeln!(
                dot,
                "  {} [label={}, color=blue];",
                quoted(&id),
                quoted(&label)
            );
        }
    }
    for i in &all {
        let id = i.label();
        for &k in &i.inputs {
            let _ = writeln!(dot, "  {} -> {};", quoted(&all[k].label()), quoted(&id));
        }
    }
    dot.push_str("}\n");
    Ok(dot)
}

/// A DOT string literal (`\n` stays a DOT line break; quotes are escaped).
fn quoted(s: &str) -> String {
    format!("\"{}\"", s.replace('"', "\\\""))
}
