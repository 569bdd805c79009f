//! `cycomatch graph PIPELINE`: the DAG of stage instances as Graphviz DOT.

use crate::collection::load_collection;
use crate::engine::edge_stages::ALTERNATIVE_SUFFIX;
use crate::pipeline::config::{InitKind, RefinerKind};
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
    let c = &pipeline.config;
    let geodesics =
        c.pairwise.refiners.contains(&RefinerKind::Algorithm1) || collection.truth.is_known();
    let mut dot =
        String::from("digraph pipeline {\n  rankdir=LR;\n  node [shape=box, fontsize=10];\n");
    for s in &collection.shapes {
        // Per-shape nodes carry the keys the shape overrides, from the same function the run uses.
        let params = c.shape_params(&s.name)?;
        let mut node = |stage: &str| {
            let over = params.overridden_in(stage);
            let id = format!("{stage}/{}", s.name);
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
        };
        node("eigenbasis");
        if geodesics {
            node("geodesics");
        }
        if c.pairwise.init.uses_shot() {
            node("shot");
        }
    }
    for &(i, j) in &edges {
        let (x, y) = (&collection.shapes[i].name, &collection.shapes[j].name);
        let init = format!("initial_map/{x}->{y}");
        let shot_init = format!("initial_map/{x}->{y} (shot)");
        let mut inits = Vec::new();
        if c.pairwise.init.uses_fit() {
            inits.push(("eigenbasis", init.clone()));
        }
        if c.pairwise.init == InitKind::FitAndShot {
            inits.push(("shot", shot_init.clone()));
        } else if c.pairwise.init == InitKind::Shot {
            inits.push(("shot", init.clone()));
        }
        for (upstream, node) in &inits {
            let _ = writeln!(
                dot,
                "  \"{upstream}/{x}\" -> \"{node}\";\n  \"{upstream}/{y}\" -> \"{node}\";"
            );
        }
        for r in &c.pairwise.refiners {
            let node = format!("{}/{x}->{y}", r.name());
            let two_starts =
                *r == RefinerKind::Algorithm1 && c.pairwise.init == InitKind::FitAndShot;
            let mut refinements = vec![(init.clone(), node.clone())];
            if two_starts {
                refinements.push((shot_init.clone(), format!("{node}{ALTERNATIVE_SUFFIX}")));
            }
            for (start, node) in &refinements {
                let _ = writeln!(dot, "  \"{start}\" -> \"{node}\";\n  \"eigenbasis/{x}\" -> \"{node}\";\n  \"eigenbasis/{y}\" -> \"{node}\";");
                if *r == RefinerKind::Algorithm1 {
                    let _ = writeln!(
                        dot,
                        "  \"geodesics/{x}\" -> \"{node}\";\n  \"geodesics/{y}\" -> \"{node}\";"
                    );
                }
            }
            if two_starts {
                let select = format!("start_selection/{x}->{y}");
                for (_, node) in &refinements {
                    let _ = writeln!(dot, "  \"{node}\" -> \"{select}\";");
                }
                let _ = writeln!(dot, "  \"eigenbasis/{y}\" -> \"{select}\";");
            }
        }
    }
    // The collection stages: every edge's first-refiner map and every eigenbasis feed each.
    let collection_stage = edges.len() >= 3 && collection.shapes.len() >= 3;
    let first = match (c.pairwise.refiners[0], c.pairwise.init) {
        (RefinerKind::Algorithm1, InitKind::FitAndShot) => "start_selection",
        (r, _) => r.name(),
    };
    for (enabled, node) in [
        (c.consistency.enabled, "consistency/collection"),
        (
            c.consistent_zoomout.enabled,
            "consistent_zoomout/collection",
        ),
    ] {
        if !(enabled && collection_stage) {
            continue;
        }
        for &(i, j) in &edges {
            let (x, y) = (&collection.shapes[i].name, &collection.shapes[j].name);
            let _ = writeln!(dot, "  \"{first}/{x}->{y}\" -> \"{node}\";");
        }
        for s in &collection.shapes {
            let _ = writeln!(dot, "  \"eigenbasis/{}\" -> \"{node}\";", s.name);
        }
    }
    // The consistency refinement is three stages in a row (engine/consistency_stages.rs): the
    // cycle basis feeds the solve, and both feed the point maps, which also read every pairwise
    // map, eigenbasis and mesh.
    if c.consistency.enabled && collection_stage {
        let (basis, points) = ("cycle_basis/collection", "consistent_pointmaps/collection");
        let _ = writeln!(dot, "  \"{basis}\" -> \"consistency/collection\";");
        let _ = writeln!(dot, "  \"{basis}\" -> \"{points}\";");
        let _ = writeln!(dot, "  \"consistency/collection\" -> \"{points}\";");
        for &(i, j) in &edges {
            let (x, y) = (&collection.shapes[i].name, &collection.shapes[j].name);
            let _ = writeln!(dot, "  \"{first}/{x}->{y}\" -> \"{points}\";");
        }
        for s in &collection.shapes {
            let _ = writeln!(dot, "  \"eigenbasis/{}\" -> \"{points}\";", s.name);
        }
    }
    // The evaluation of each method: its maps and the geodesic matrices.
    if geodesics {
        let mut methods: Vec<(String, Vec<String>)> = Vec::new();
        let per_edge = |stage: &str| -> Vec<String> {
            edges
                .iter()
                .map(|&(i, j)| {
                    let (x, y) = (&collection.shapes[i].name, &collection.shapes[j].name);
                    format!("{stage}/{x}->{y}")
                })
                .collect()
        };
        methods.push(("initial".into(), per_edge("initial_map")));
        for (k, r) in c.pairwise.refiners.iter().enumerate() {
            match k {
                0 => methods.push((crate::evaluation::PAIRWISE.into(), per_edge(first))),
                _ => methods.push((r.name().into(), per_edge(r.name()))),
            }
        }
        for (enabled, method, node) in [
            (
                c.consistency.enabled,
                "refined",
                "consistent_pointmaps/collection",
            ),
            (
                c.consistent_zoomout.enabled,
                "consistent_zoomout",
                "consistent_zoomout/collection",
            ),
        ] {
            if enabled && collection_stage {
                methods.push((method.into(), vec![node.to_string()]));
            }
        }
        for (method, inputs) in methods {
            let node = format!("evaluation/{method}");
            for input in inputs {
                let _ = writeln!(dot, "  {} -> {};", quoted(&input), quoted(&node));
            }
            for s in &collection.shapes {
                let _ = writeln!(dot, "  \"geodesics/{}\" -> {};", s.name, quoted(&node));
            }
        }
    }
    dot.push_str("}\n");
    print!("{dot}");
    Ok(ExitCode::SUCCESS)
}

/// A DOT string literal (`\n` stays a DOT line break; quotes are escaped).
fn quoted(s: &str) -> String {
    format!("\"{}\"", s.replace('"', "\\\""))
}
