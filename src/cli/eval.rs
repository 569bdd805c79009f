//! `cycomatch eval PIPELINE`: the evaluation of every method the pipeline ran, as a table in
//! the terminal and as CSV / JSON files (`<export dir>/eval/`).

use super::table;
use crate::engine::EdgeName;
use crate::evaluation::{MethodMaps, RunEvaluation};
use crate::io;
use crate::report::{cqc_png, cqc_svg, CqcSeries, PlotOptions};
use crate::run::{execute, Executed, RunOptions};
use anyhow::Context;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

#[derive(clap::Args, Debug)]
#[command(
    long_about = "Evaluate a pipeline's results: per edge and per method (initial, pairwise, each \
refiner, refined, consistent_zoomout — whichever ran) the mean geodesic error against ground truth \
normalised by the target's geodesic diameter and by sqrt(area), the symmetric-flip rate where the \
collection has symmetric ground truth, the cycle error over every directed 3-cycle, and the CQC \
curves. The pipeline is run first through the cache, so after `run` this only reads.\n\n\
Writes methods.csv, edges.csv, cycles.csv, cqc.csv, evaluation.json and the CQC plot (cqc.svg, cqc.png) to --out (default: the \
pipeline's export folder + /eval).\n\n\
Examples:\n  cycomatch eval pipelines/faust_r_subject.toml\n  cycomatch eval pipelines/tosca_r.toml --set collection.glob='dog*' --json"
)]
pub struct Args {
    /// Pipeline file (TOML). Default: the built-in demo.
    pub pipeline: Option<PathBuf>,
    /// Override a key of the pipeline: --set refine.alpha=0.4 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Folder for the CSV and JSON files.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bars.
    #[arg(long, short)]
    pub quiet: bool,
    /// Print the evaluation as one JSON document (its `methods` object is keyed by method).
    #[arg(long)]
    pub json: bool,
    /// Also evaluate maps made elsewhere, as method NAME: DIR holds one point-map file per
    /// edge, `SOURCE-to-TARGET.map.txt` (one target vertex per source vertex, per line), as
    /// `cycomatch export` writes them (repeatable).
    #[arg(long, value_name = "NAME=DIR")]
    pub external: Vec<String>,
    /// Index base of the --external map files.
    #[arg(long, default_value = "0")]
    pub external_base: io::groundtruth::IndexBase,
    #[command(flatten)]
    pub overlay: super::OverlayArg,
}

/// Reads one external method's maps, one file per edge of the pipeline, into the cache (as
/// `given_map` entries, so they are evaluated exactly like the pipeline's own maps).
fn external_method(
    x: &Executed,
    spec: &str,
    base: io::groundtruth::IndexBase,
) -> anyhow::Result<MethodMaps> {
    let (name, dir) = spec
        .split_once('=')
        .with_context(|| format!("--external {spec:?}: expected NAME=DIR"))?;
    anyhow::ensure!(
        !name.is_empty() && !x.methods.iter().any(|m| m.name == name),
        "--external {spec:?}: the name must be new (this pipeline's methods are {:?})",
        x.methods
            .iter()
            .map(|m| m.name.as_str())
            .collect::<Vec<_>>()
    );
    let dir = Path::new(dir);
    let shapes = &x.collection.shapes;
    let maps = x
        .edges
        .iter()
        .map(|&(i, j)| {
            let (s, t) = (&shapes[i], &shapes[j]);
            let path = dir.join(io::groundtruth::map_file_name(&s.name, &t.name));
            let map = io::read_map(
                &path,
                base,
                Some(s.mesh.n_vertices()),
                Some(t.mesh.n_vertices()),
            )
            .with_context(|| format!("--external {name}: the map {} → {}", s.name, t.name))?;
            let edge = EdgeName {
                source: s.name.clone(),
                target: t.name.clone(),
            };
            Ok(Arc::new(x.engine.given_map(
                &edge,
                &s.map_from_input(t, &map),
                t.mesh.n_vertices(),
            )?))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    Ok(MethodMaps {
        name: name.to_string(),
        maps,
    })
}

/// The JSON document of `eval --json` and `evaluation.json`.
#[derive(Serialize)]
pub struct EvalDocument<'a> {
    pub pipeline: String,
    pub collection: &'a str,
    pub shapes: usize,
    pub edges: usize,
    pub output: String,
    /// Per stage kind, how many instances this invocation computed and took from the cache.
    pub stages: std::collections::BTreeMap<String, crate::engine::counters::StageCount>,
    /// Entries found damaged, quarantined and recomputed by this invocation.
    pub repaired: Vec<crate::engine::Repair>,
    /// How the store was opened (`read_write`, `read_only`, `overlay`; see `run --json`).
    pub store_access: cycomatch_cache::StoreAccess,
    /// What full verification of blobs hashed before they were read (see `run --json`); in
    /// `eval --json` only, not in `evaluation.json` (it varies from one invocation to the next).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub verified: Option<cycomatch_cache::ReadVerification>,
    #[serde(flatten)]
    pub evaluation: &'a RunEvaluation,
}

/// Whether an executed pipeline has anything to evaluate (ground truth or geodesic matrices).
pub fn can_evaluate(x: &Executed) -> bool {
    x.collection.truth.is_known() || x.geodesics
}

/// Evaluates `methods` of an executed pipeline through the cache (`Engine::evaluate`); an
/// error when there is nothing to measure.
pub fn evaluate_executed(x: &Executed, methods: &[MethodMaps]) -> anyhow::Result<RunEvaluation> {
    anyhow::ensure!(
        can_evaluate(x),
        "collection {} has no ground truth and the pipeline computes no geodesic matrices \
         (they come with Algorithm 1): there is nothing to evaluate; set \
         collection.ground_truth or use refiners = [\"algorithm1\"]",
        x.collection.source
    );
    Ok(x.engine
        .evaluate(&x.collection, &x.edges, methods, &x.outputs.geodesics)?)
}

/// One CQC curve per method with ground truth, in the evaluation's (alphabetical) method
/// order, so a method keeps its colour from one figure to the next.
pub fn cqc_series(e: &RunEvaluation) -> Vec<CqcSeries> {
    e.methods
        .iter()
        .filter_map(|(name, m)| {
            m.cqc.as_ref().map(|c| CqcSeries {
                name: name.clone(),
                thresholds: e.cqc_thresholds.clone(),
                fractions: c.clone(),
            })
        })
        .collect()
}

/// The CQC figure's options for an evaluation's radii.
pub fn cqc_options(e: &RunEvaluation) -> PlotOptions {
    PlotOptions {
        r_max: *e.cqc_thresholds.last().unwrap_or(&0.25),
        ..Default::default()
    }
}

/// Writes the CSV files, `evaluation.json` and (with ground truth) `cqc.svg` / `cqc.png` into
/// `dir`; returns the paths written.
pub fn write_files(dir: &Path, doc: &EvalDocument) -> anyhow::Result<Vec<PathBuf>> {
    let e = doc.evaluation;
    let mut files: Vec<(&str, Vec<u8>)> = vec![
        ("methods.csv", table::methods_csv(e).into_bytes()),
        ("edges.csv", table::edges_csv(e).into_bytes()),
        ("cycles.csv", table::cycles_csv(e).into_bytes()),
        ("cqc.csv", table::cqc_csv(e).into_bytes()),
        (
            "evaluation.json",
            serde_json::to_string_pretty(doc)?.into_bytes(),
        ),
    ];
    let series = cqc_series(e);
    if !series.is_empty() {
        let opts = cqc_options(e);
        files.push(("cqc.svg", cqc_svg(&series, &opts)?.into_bytes()));
        files.push(("cqc.png", cqc_png(&series, &opts)?));
    }
    let mut written = Vec::new();
    for (name, bytes) in files {
        let path = dir.join(name);
        io::write_atomically(&path, &bytes)
            .with_context(|| format!("writing {}", path.display()))?;
        written.push(path);
    }
    Ok(written)
}

pub fn pipeline_label(x: &Executed) -> String {
    x.pipeline
        .file
        .as_ref()
        .map_or("<built-in demo>".into(), |p| p.display().to_string())
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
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
    let evaluation = x.with_inputs(|x| {
        let mut methods = x.methods.clone();
        for spec in &a.external {
            methods.push(external_method(x, spec, a.external_base)?);
        }
        evaluate_executed(x, &methods)
    })?;
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| x.pipeline.export_dir().join("eval"));
    let mut doc = EvalDocument {
        pipeline: pipeline_label(&x),
        collection: &x.collection.source,
        shapes: x.collection.shapes.len(),
        edges: x.edges.len(),
        output: out.display().to_string(),
        stages: x.engine.counts.snapshot(),
        repaired: x.engine.repairs.snapshot(),
        store_access: x.engine.store.access().clone(),
        verified: None,
        evaluation: &evaluation,
    };
    let written = write_files(&out, &doc)?;
    x.engine.record_run(&x.pipeline.name)?;
    doc.verified = Some(x.engine.store.read_verification());
    if a.json {
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        println!(
            "{} on {} ({} shapes, {} directed edges)",
            doc.pipeline, doc.collection, doc.shapes, doc.edges
        );
        print!("{}", table::methods_table(&evaluation));
        println!(
            "wrote {} files to {} ({})",
            written.len(),
            out.display(),
            written
                .iter()
                .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    Ok(ExitCode::SUCCESS)
}
