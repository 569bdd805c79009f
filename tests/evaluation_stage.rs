//! The evaluation as a cached stage (`Engine::evaluate`, one `evaluation/{method}` entry per
//! method) gives exactly the figures of the uncached evaluation (`evaluation::evaluate`), both
//! when it computes them and when a later command reads them back from the store, and a warm
//! evaluation reads no geodesic matrix.

mod common;

use cycomatch::evaluation::evaluate;
use cycomatch::run::{execute, RunOptions};

#[test]
fn the_cached_evaluation_equals_the_uncached_one_cold_and_warm() {
    let dir = tempfile::tempdir().unwrap();
    // `execute` takes the `--set` values alone.
    let mut args: Vec<String> = common::SMALL_DEMO
        .iter()
        .filter(|s| **s != "--set")
        .map(|s| s.to_string())
        .collect();
    args.extend([
        format!("cache.dir={}", dir.path().join("store").display()),
        format!("export.dir={}", dir.path().join("out").display()),
    ]);
    let x = execute(None, &args, &RunOptions::default()).unwrap();
    assert!(
        x.store_dir.starts_with(dir.path()),
        "the store is the test's own (CYCOMATCH_CACHE unset): {}",
        x.store_dir.display()
    );
    assert!(x.collection.truth.is_known(), "the demo has ground truth");
    let uncached = evaluate(&x.collection, &x.edges, &x.methods, &x.outputs.geodesics).unwrap();
    let cold = x.evaluate().unwrap();
    let computed = x.engine.counts.snapshot()["evaluation"].clone();
    assert_eq!(computed.computed, x.methods.len(), "{computed:?}");
    assert_eq!(cold, uncached);
    assert!(uncached.methods.len() >= 3, "{:?}", uncached.methods.keys());
    assert!(uncached
        .methods
        .values()
        .all(|m| m.cqc.is_some() && !m.edges.is_empty()));
    drop(x);

    // A later command: every evaluation is read back from the store, bit for bit, without
    // hashing a geodesic matrix.
    let x = execute(None, &args, &RunOptions::default()).unwrap();
    let warm = x.evaluate().unwrap();
    let counts = x.engine.counts.snapshot()["evaluation"].clone();
    assert_eq!((counts.computed, counts.cached), (0, x.methods.len()));
    assert_eq!(warm, uncached);
    let bits = |e: &cycomatch::evaluation::RunEvaluation| serde_json::to_string(e).unwrap();
    assert_eq!(bits(&warm), bits(&uncached));
    let geodesic_bytes: u64 = x
        .outputs
        .geodesics
        .iter()
        .filter_map(|g| g.get())
        .flat_map(|g| g.provenance.blobs.iter().map(|(_, r)| r.size))
        .sum();
    assert!(geodesic_bytes > 0);
    let verified = x.engine.store.read_verification();
    assert_eq!(verified.corrupt, 0);
    assert!(
        verified.bytes < geodesic_bytes,
        "a warm evaluation hashed {} bytes, the geodesic matrices are {geodesic_bytes}",
        verified.bytes
    );
    // And the uncached evaluation of the reopened maps is the same again.
    let again = evaluate(&x.collection, &x.edges, &x.methods, &x.outputs.geodesics).unwrap();
    assert_eq!(again, uncached);
}
