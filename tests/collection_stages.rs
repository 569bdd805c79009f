//! The consistency refinement runs as four cached stages — the cycle basis, the cycle weights
//! (with the sampling), the Eq. 12 solve, the point maps — so a parameter reruns the stage that
//! reads it and what follows, never what precedes it. Counted per stage from `run --json`
//! (`stages.<name>.computed` / `.cached`) on the small built-in demo.

mod common;

use common::{computed, run_json, total_computed, SMALL_DEMO};
use serde_json::Value;
use std::path::Path;

fn run(dir: &Path, extra: &[&str]) -> Value {
    let args: Vec<&str> = ["--quiet"]
        .iter()
        .chain(SMALL_DEMO)
        .chain(extra)
        .copied()
        .collect();
    run_json(dir, &args)
}

fn cached(v: &Value, stage: &str) -> u64 {
    v["stages"][stage]["cached"].as_u64().unwrap_or(0)
}

/// Per collection stage of the consistency refinement, (computed, cached).
fn collection(v: &Value) -> Vec<(&'static str, u64, u64)> {
    [
        "cycle_basis",
        "cycle_weights",
        "consistency",
        "consistent_pointmaps",
    ]
    .into_iter()
    .map(|s| (s, computed(v, s), cached(v, s)))
    .collect()
}

/// A cold run into `dir`, which computes each of the four stages once.
fn cold(dir: &Path) {
    let v = run(dir, &[]);
    assert_eq!(
        collection(&v),
        [
            ("cycle_basis", 1, 0),
            ("cycle_weights", 1, 0),
            ("consistency", 1, 0),
            ("consistent_pointmaps", 1, 0),
        ],
        "{}",
        v["stages"]
    );
}

#[test]
fn a_solve_parameter_reruns_the_solve_and_what_follows() {
    let tmp = tempfile::tempdir().unwrap();
    cold(tmp.path());
    let beta = run(tmp.path(), &["--set", "consistency.beta=2.0"]);
    assert_eq!(
        collection(&beta),
        [
            ("cycle_basis", 0, 1),
            ("cycle_weights", 0, 1),
            ("consistency", 1, 0),
            ("consistent_pointmaps", 1, 0),
        ],
        "{}",
        beta["stages"]
    );
    // The refined maps changed, so their evaluation reruns; no per-shape or per-edge stage does.
    assert_eq!(computed(&beta, "evaluation"), 1, "{}", beta["stages"]);
    assert_eq!(total_computed(&beta), 3, "{}", beta["stages"]);
}

#[test]
fn a_weights_parameter_reruns_the_weights_and_what_follows_but_not_the_basis() {
    let tmp = tempfile::tempdir().unwrap();
    cold(tmp.path());
    let weights = run(tmp.path(), &["--set", WEIGHTS_PARAMETER]);
    assert_eq!(
        collection(&weights),
        [
            ("cycle_basis", 0, 1),
            ("cycle_weights", 1, 0),
            ("consistency", 1, 0),
            ("consistent_pointmaps", 1, 0),
        ],
        "{}",
        weights["stages"]
    );
    assert_eq!(computed(&weights, "evaluation"), 1, "{}", weights["stages"]);
    assert_eq!(total_computed(&weights), 4, "{}", weights["stages"]);
}

/// A parameter only the weights stage reads, at a value that changes the weighted cycles (so
/// the solve's input changes: a value giving byte-identical cycles would leave it a hit).
const WEIGHTS_PARAMETER: &str = "cycles.weights.tolerance=1e-4";
