//! Helpers shared by the integration tests that drive `cycomatch run --json`.
#![allow(dead_code)]

pub mod browser;

use serde_json::Value;
use std::path::Path;
use std::process::Command;

/// The built-in demo made small enough for a test to run it in seconds.
pub const SMALL_DEMO: &[&str] = &[
    "--set",
    "collection.synthetic.subdivisions=3",
    "--set",
    "eigenbasis.k=40",
    "--set",
    "refine.k=40",
    "--set",
    "descriptor_fit.descriptor_k=40",
];

/// `cycomatch ARGS` in `dir` with no store location, overlay or read-only flag from the
/// environment (the pipeline's `[cache] dir`, or the command's own flags, decide); panics with
/// its stderr unless it succeeds.
pub fn cycomatch(dir: &Path, args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_cycomatch"))
        .current_dir(dir)
        .args(args)
        .env_remove("CYCOMATCH_CACHE")
        .env_remove("CYCOMATCH_CACHE_OVERLAY")
        .env_remove("CYCOMATCH_CACHE_READ_ONLY")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "cycomatch {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// `cycomatch run --json ARGS` in `dir`, with the store location taken from the pipeline only.
pub fn run_json(dir: &Path, args: &[&str]) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_cycomatch"))
        .current_dir(dir)
        .arg("run")
        .arg("--json")
        .args(args)
        .env_remove("CYCOMATCH_CACHE")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "run failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// How many instances of `stage` the run computed (not taken from the cache).
pub fn computed(v: &Value, stage: &str) -> u64 {
    v["stages"][stage]["computed"].as_u64().unwrap_or(0)
}

pub fn total_computed(v: &Value) -> u64 {
    v["stages"]
        .as_object()
        .unwrap()
        .values()
        .map(|s| s["computed"].as_u64().unwrap())
        .sum()
}

/// Every exported map file under `dir` (method/file), with its bytes, sorted.
pub fn read_maps(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for method in std::fs::read_dir(dir).unwrap() {
        for f in std::fs::read_dir(method.unwrap().path()).unwrap() {
            let f = f.unwrap().path();
            out.push((
                f.strip_prefix(dir).unwrap().display().to_string(),
                std::fs::read(&f).unwrap(),
            ));
        }
    }
    out.sort();
    out
}
