//! `cycomatch report PIPELINE [-o FILE]`: one self-contained HTML file with what a researcher
//! looks at after a run — the evaluation tables, the CQC curves, colour-transfer pictures of a
//! few edges and of a 3-cycle, the compute time per stage and the cache hits.

use super::eval::{can_evaluate, evaluate_executed, pipeline_label};
use crate::evaluation::{directed_triangles, RunEvaluation};
use crate::io;
use crate::report::colour::{position_colours, pull_back};
use crate::report::html::{self, Picture, Section, Table};
use crate::report::{cqc_svg, render, side_by_side, Image, View};
use crate::run::{execute, Executed, RunOptions};
use anyhow::Context;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
#[command(
    long_about = "Write one self-contained HTML report of a pipeline's results (it opens offline: \
plots are inline SVG, pictures are embedded PNG): the evaluation of every method (errors, flip \
rates, cycle errors), CQC curves, colour-transfer pictures (each source shape shown with its \
target's colours pulled back through the map, beside the target; and a shape's colours carried \
around a 3-cycle), compute time per stage and cache hits. The pipeline is run first through the \
cache, so after `run` this only reads.\n\n\
Examples:\n  cycomatch report pipelines/faust_r_subject.toml -o faust.html\n  cycomatch report   (the built-in demo)"
)]
pub struct Args {
    /// Pipeline file (TOML). Default: the built-in demo.
    pub pipeline: Option<PathBuf>,
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Output file (default: `report.html` in the pipeline's export folder).
    #[arg(long, short)]
    pub out: Option<PathBuf>,
    /// Edges shown as colour-transfer pictures (the first shape to the next ones).
    #[arg(long, default_value_t = 3)]
    pub pictures: usize,
    /// Camera azimuth about the up (+y) axis, degrees.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub azimuth: f64,
    /// Camera elevation, degrees.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub elevation: f64,
    #[arg(long, short)]
    pub quiet: bool,
    #[command(flatten)]
    pub overlay: super::OverlayArg,
}

fn num(v: Option<f64>) -> String {
    v.map_or("–".to_string(), |v| format!("{v:.5}"))
}

fn methods_table(e: &RunEvaluation) -> Table {
    Table {
        id: "methods".into(),
        caption: "Mean over edges; errors are geodesic, normalised by the target's diameter and by √area; cycle error over every directed 3-cycle".into(),
        head: ["method", "error / diameter", "error / √area", "flip rate", "cycle error", "3-cycles", "edges", "edges better / worse than pairwise"]
            .map(String::from)
            .to_vec(),
        rows: e
            .methods
            .iter()
            .map(|(name, m)| {
                vec![
                    name.clone(),
                    num(m.mean_error_diameter),
                    num(m.mean_error_sqrt_area),
                    num(m.flip_rate),
                    num(m.cycle_error),
                    m.cycles.to_string(),
                    m.edges.len().to_string(),
                    m.versus_pairwise
                        .as_ref()
                        .map_or(String::new(), |c| format!("{} / {}", c.better, c.worse)),
                ]
            })
            .collect(),
    }
}

fn edges_table(e: &RunEvaluation) -> Table {
    let names: Vec<&String> = e.methods.keys().collect();
    let first = e.methods.values().next();
    let mut head = vec!["source".to_string(), "target".to_string()];
    head.extend(names.iter().map(|n| format!("{n} error / diameter")));
    let rows = first.map_or(Vec::new(), |f| {
        (0..f.edges.len())
            .map(|i| {
                let mut row = vec![f.edges[i].source.clone(), f.edges[i].target.clone()];
                row.extend(
                    e.methods
                        .values()
                        .map(|m| num(m.edges[i].mean_error_diameter)),
                );
                row
            })
            .collect()
    });
    Table {
        id: "edges".into(),
        caption: format!("Per edge ({} edges)", rows.len()),
        head,
        rows,
    }
}

fn worst_cycles_table(e: &RunEvaluation, method: &str, count: usize) -> Option<Table> {
    let m = e.methods.get(method)?;
    let mut cycles: Vec<_> = m.cycle_errors.iter().collect();
    cycles.sort_by(|a, b| b.error.total_cmp(&a.error));
    (!cycles.is_empty()).then(|| Table {
        id: format!("cycles-{method}"),
        caption: format!(
            "The {count} worst 3-cycles of {method} (of {})",
            cycles.len()
        ),
        head: ["cycle", "cycle error"].map(String::from).to_vec(),
        rows: cycles
            .iter()
            .take(count)
            .map(|c| {
                vec![
                    format!(
                        "{} → {} → {} → {}",
                        c.shapes[0], c.shapes[1], c.shapes[2], c.shapes[0]
                    ),
                    format!("{:.5}", c.error),
                ]
            })
            .collect(),
    })
}

/// Compute time per stage from the manifests of every entry this run used (recorded when each
/// was computed, so it is there even when everything is a hit now), and this invocation's hits.
fn stages_table(x: &Executed) -> Table {
    #[derive(Default)]
    struct Row {
        entries: usize,
        timed: usize,
        seconds: f64,
    }
    let mut rows: BTreeMap<String, Row> = BTreeMap::new();
    for key in x.engine.used_keys() {
        if let Ok(cycomatch_cache::Lookup::Hit(m)) = x.engine.store.lookup(&key) {
            let r = rows.entry(m.description.stage.clone()).or_default();
            r.entries += 1;
            if let Some(s) = m.compute_seconds {
                r.timed += 1;
                r.seconds += s;
            }
        }
    }
    let counts = x.engine.counts.snapshot();
    let total: f64 = rows.values().map(|r| r.seconds).sum();
    let mut out: Vec<Vec<String>> = rows
        .iter()
        .map(|(stage, r)| {
            let now = counts.get(stage.as_str());
            vec![
                stage.clone(),
                r.entries.to_string(),
                format!("{:.2}", r.seconds),
                if r.timed > 0 {
                    format!("{:.3}", r.seconds / r.timed as f64)
                } else {
                    "–".into()
                },
                now.map_or("0".into(), |c| c.computed.to_string()),
                now.map_or("0".into(), |c| c.cached.to_string()),
            ]
        })
        .collect();
    out.push(vec![
        "all".into(),
        rows.values().map(|r| r.entries).sum::<usize>().to_string(),
        format!("{total:.2}"),
        String::new(),
        counts
            .values()
            .map(|c| c.computed)
            .sum::<usize>()
            .to_string(),
        counts.values().map(|c| c.cached).sum::<usize>().to_string(),
    ]);
    Table {
        id: "stages".into(),
        caption: "Compute time per stage (wall seconds when each entry was computed, with both cores shared between concurrent stages) and this report's cache use".into(),
        head: ["stage", "entries", "compute s", "s per entry", "computed now", "cache hits now"]
            .map(String::from)
            .to_vec(),
        rows: out,
    }
}

/// Source (colours pulled back from the target) beside the target (coloured by position).
fn transfer_picture(
    x: &Executed,
    view: &View,
    method: &str,
    edge: usize,
    map: &[u32],
) -> anyhow::Result<Picture> {
    let (i, j) = x.edges[edge];
    let (s, t) = (&x.collection.shapes[i], &x.collection.shapes[j]);
    let target_colours = position_colours(&t.mesh);
    let pulled = pull_back(&target_colours, map)?;
    let left = render(&t.mesh, &target_colours, view)?;
    let right = render(&s.mesh, &pulled, view)?;
    Ok(Picture {
        caption: format!(
            "{method}: {} → {}. Left: the target {} coloured by position. Right: the source {} with the target's colours pulled back through the map (a correct map shows the same colours on the same parts).",
            s.name, t.name, t.name, s.name
        ),
        png: side_by_side(&[left, right], 8)?.to_png(),
    })
}

/// A shape's colours carried around the 3-cycle (first → second → third → first): identity on
/// the left, the composite map on the right (as the paper's Figure 7).
fn cycle_picture(
    x: &Executed,
    view: &View,
    method: &str,
    cycle: [usize; 3],
    maps: &[&[u32]; 3],
) -> anyhow::Result<Picture> {
    let first = x.edges[cycle[0]].0;
    let shape = &x.collection.shapes[first];
    let colours = position_colours(&shape.mesh);
    let composite: Vec<u32> = (0..shape.mesh.n_vertices() as u32)
        .map(|v| maps[2][maps[1][maps[0][v as usize] as usize] as usize])
        .collect();
    let carried = pull_back(&colours, &composite)?;
    let names: Vec<&str> = cycle
        .iter()
        .map(|&e| x.collection.shapes[x.edges[e].0].name.as_str())
        .collect();
    let left: Image = render(&shape.mesh, &colours, view)?;
    let right = render(&shape.mesh, &carried, view)?;
    Ok(Picture {
        caption: format!(
            "{method}: {} → {} → {} → {}. Left: identity. Right: colours carried around the cycle (a consistent collection shows the same picture).",
            names[0], names[1], names[2], names[0]
        ),
        png: side_by_side(&[left, right], 8)?.to_png(),
    })
}

/// The methods worth a picture: the final one of each kind that ran.
fn pictured_methods(x: &Executed) -> Vec<usize> {
    use crate::evaluation::{CONSISTENT_ZOOMOUT, INITIAL, PAIRWISE, REFINED};
    let order = [INITIAL, PAIRWISE, REFINED, CONSISTENT_ZOOMOUT];
    let mut out: Vec<usize> = order
        .iter()
        .filter_map(|n| x.methods.iter().position(|m| m.name == *n))
        .collect();
    if out.is_empty() {
        out = (0..x.methods.len()).collect();
    }
    out
}

/// The maps the report's pictures read: of the pictured methods, those of the first edges
/// (colour transfer) and of the first 3-cycle.
fn pictured_maps(x: &Executed, a: &Args) -> Vec<crate::engine::Provenance> {
    let mut edges: Vec<usize> = first_edges(x, a);
    if let Some(cycle) = directed_triangles(&x.edges).first() {
        edges.extend(cycle);
    }
    pictured_methods(x)
        .into_iter()
        .flat_map(|m| {
            edges
                .iter()
                .map(move |&e| x.methods[m].maps[e].map_provenance.clone())
        })
        .collect()
}

fn first_edges(x: &Executed, a: &Args) -> Vec<usize> {
    (0..x.edges.len())
        .filter(|&e| x.edges[e].0 == x.edges[0].0)
        .take(a.pictures)
        .collect()
}

/// The report of an executed pipeline; the blobs it reads are verified first (a damaged one
/// is an `EngineError::InputDamaged`: run the plan again, `Executed::with_inputs`).
pub fn build(x: &Executed, a: &Args) -> anyhow::Result<html::Report> {
    let evaluation = match can_evaluate(x) {
        true => Some(evaluate_executed(x, &x.methods)?),
        false => None,
    };
    let read = pictured_maps(x, a);
    x.engine.verify_inputs(&read.iter().collect::<Vec<_>>())?;
    let view = View::orbit(300, 380, a.azimuth, a.elevation);
    let mut sections = Vec::new();

    if let Some(e) = &evaluation {
        let mut tables = vec![methods_table(e)];
        use crate::evaluation::{CONSISTENT_ZOOMOUT, PAIRWISE, REFINED};
        let last = [REFINED, CONSISTENT_ZOOMOUT, PAIRWISE]
            .iter()
            .find(|m| e.methods.contains_key(**m));
        if let Some(t) = last.and_then(|m| worst_cycles_table(e, m, 10)) {
            tables.push(t);
        }
        sections.push(Section {
            id: "evaluation".into(),
            title: "Evaluation".into(),
            text: "The per-edge maps (initial, pairwise and each refiner) against the collection-level results (refined: the consistency refinement; consistent_zoomout when it ran).".into(),
            tables,
            details: vec![edges_table(e)],
            ..Default::default()
        });
        let series = super::eval::cqc_series(e);
        if !series.is_empty() {
            let opts = super::eval::cqc_options(e);
            sections.push(Section {
                id: "cqc".into(),
                title: "CQC curves".into(),
                text: "Fraction of ground-truth correspondences whose geodesic error is at most r (pooled over every edge).".into(),
                svg: Some(cqc_svg(&series, &opts)?),
                ..Default::default()
            });
        }
    }

    let methods = pictured_methods(x);
    let mut pictures = Vec::new();
    let first_edges = first_edges(x, a);
    for &e in &first_edges {
        for &m in &methods {
            let method = &x.methods[m];
            pictures.push(transfer_picture(
                x,
                &view,
                &method.name,
                e,
                method.maps[e].map(),
            )?);
        }
    }
    if !pictures.is_empty() {
        sections.push(Section {
            id: "colour-transfer".into(),
            title: "Colour transfer".into(),
            text: "Each picture: the target coloured by position, and the source wearing the target's colours through the map.".into(),
            pictures,
            ..Default::default()
        });
    }
    if let Some(cycle) = directed_triangles(&x.edges).first().copied() {
        let mut pictures = Vec::new();
        for &m in &methods {
            let method = &x.methods[m];
            let maps = cycle.map(|e| method.maps[e].map());
            pictures.push(cycle_picture(x, &view, &method.name, cycle, &maps)?);
        }
        sections.push(Section {
            id: "cycle".into(),
            title: "Around a cycle".into(),
            text: "A shape's colours carried through three maps back to itself: the composite map should be the identity.".into(),
            pictures,
            ..Default::default()
        });
    }
    sections.push(Section {
        id: "run".into(),
        title: "Stages and cache".into(),
        tables: vec![stages_table(x)],
        ..Default::default()
    });

    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    Ok(html::Report {
        title: format!("cycomatch report: {}", x.pipeline.name),
        facts: vec![
            ("pipeline".into(), pipeline_label(x)),
            ("collection".into(), x.collection.source.clone()),
            (
                "shapes".into(),
                format!(
                    "{} ({})",
                    x.collection.shapes.len(),
                    x.collection
                        .shapes
                        .iter()
                        .map(|s| s.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ),
            ("directed edges".into(), x.edges.len().to_string()),
            ("cache".into(), x.store_dir.display().to_string()),
            ("generated".into(), utc_date_time(secs)),
            ("cycomatch".into(), env!("CARGO_PKG_VERSION").to_string()),
        ],
        sections,
    })
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let overlay = a.overlay.dir();
    let mut x = execute(
        a.pipeline.as_deref(),
        &a.set,
        &RunOptions {
            show_progress: !a.quiet,
            overlay,
            cancel: None,
        },
    )?;
    let report = x.with_inputs(|x| build(x, &a))?;
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| x.pipeline.export_dir().join("report.html"));
    io::write_atomically(&out, html::render(&report).as_bytes())
        .with_context(|| format!("writing {}", out.display()))?;
    x.engine.record_run(&x.pipeline.name)?;
    if !a.quiet {
        println!("wrote {}", out.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// `YYYY-MM-DD HH:MM UTC` of Unix seconds (the civil-from-days conversion of the proleptic
/// Gregorian calendar, so the report needs no date crate).
pub fn utc_date_time(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let (h, m) = ((secs % 86_400) / 3600, (secs % 3600) / 60);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{d:02} {h:02}:{m:02} UTC")
}

#[cfg(test)]
mod tests {
    use super::utc_date_time;

    #[test]
    fn civil_dates() {
        assert_eq!(utc_date_time(0), "1970-01-01 00:00 UTC");
        // 2000-02-29 12:34 (a leap day of a century leap year)
        assert_eq!(utc_date_time(951_827_640), "2000-02-29 12:34 UTC");
        // 2026-12-14 23:59
        assert_eq!(utc_date_time(1_797_292_740), "2026-12-14 23:59 UTC");
    }
}
