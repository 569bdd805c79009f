//! A whole `cycomatch run`: the pipeline executed through the cache, every method evaluated
//! (when there is ground truth or geodesics), the maps exported (`[export] maps`), the run
//! recorded for gc, and the summary written beside the maps. `cycomatch run` prints it; the
//! Python bindings' `Pipeline.run()` returns it.

use super::{execute, Executed, RunOptions};
use crate::evaluation::RunEvaluation;
use crate::io;
use serde::Serialize;
use std::path::Path;

/// What `cycomatch run` reports (`--json`, `summary.json`).
#[derive(Serialize)]
pub struct RunSummary {
    pub pipeline: String,
    pub collection: String,
    pub shapes: usize,
    pub edges: usize,
    pub store: String,
    pub output: String,
    pub seconds: f64,
    pub stages: std::collections::BTreeMap<String, crate::engine::counters::StageCount>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub evaluation: Option<RunEvaluation>,
    /// Entries found damaged (a blob that failed its hash, size, header or range check, a
    /// corrupt manifest, a missing blob), quarantined and recomputed by this run.
    pub repaired: Vec<crate::engine::Repair>,
    /// What full verification of blobs hashed (`CYCOMATCH_VERIFY_BLOBS=0` turns it off).
    pub verified: cycomatch_cache::ReadVerification,
    /// Entries other processes on the store were computing (taken from the store when they
    /// were done), and stale claims of dead or silent processes taken over.
    pub claims: crate::engine::ClaimActivity,
    /// How the store was opened: `read_write`, `read_only` (hits only, nothing written) or
    /// `overlay` (a read-only store with new entries in a writable overlay).
    pub store_access: cycomatch_cache::StoreAccess,
    /// One line per shape whose mesh is not one manifold component (`mesh_checks`).
    pub warnings: Vec<String>,
}

/// Runs the pipeline (see the module doc); the executed run is returned for what a caller reads
/// afterwards (its maps).
pub fn run_pipeline(
    pipeline: Option<&Path>,
    set: &[String],
    options: &RunOptions,
) -> anyhow::Result<(Executed, RunSummary)> {
    let started = std::time::Instant::now();
    let x = execute(pipeline, set, options)?;
    complete(x, started)
}

/// Evaluates, exports, records and summarises an executed run (`started`: when it began).
pub fn complete(
    mut x: Executed,
    started: std::time::Instant,
) -> anyhow::Result<(Executed, RunSummary)> {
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
    Ok((x, summary))
}
