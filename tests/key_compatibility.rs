//! A store filled by an earlier version of the code is a full hit for this one: the action keys
//! a few small pipelines use are recorded in `tests/golden/*.keys` (key hex, stage, label, one
//! entry a line), and each pipeline, run here into a fresh store, must make exactly those
//! entries. A changed key fails the test. A key may change only on purpose, with the stage's
//! `VERSION` bumped and the golden file regenerated in the same commit
//! (`CYCOMATCH_BLESS=1 cargo test --release --test key_compatibility`), saying why in the
//! commit message.
//!
//! The keys of downstream stages name their inputs' output digests, so they also pin the bits
//! of every computed output (the stages are deterministic whatever the thread count,
//! numerics.md §4): a change in any output shows here as well.

mod common;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

fn cycomatch(dir: &Path, args: &[&str]) -> std::process::Output {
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

/// Every entry of the store at `store`, as `key stage label` lines.
fn entries(dir: &Path, store: &Path) -> BTreeSet<String> {
    let out = cycomatch(
        dir,
        &["cache", "ls", "--json", "--store", store.to_str().unwrap()],
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    v.as_array()
        .unwrap()
        .iter()
        .map(|e| {
            format!(
                "{} {} {}",
                e["key"].as_str().unwrap(),
                e["stage"].as_str().unwrap(),
                e["label"].as_str().unwrap()
            )
        })
        .collect()
}

fn golden_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(format!("{name}.keys"))
}

/// Compares the store's entries with the golden file `name` (or writes it, with
/// `CYCOMATCH_BLESS=1`).
fn check(name: &str, found: BTreeSet<String>) {
    let path = golden_path(name);
    if std::env::var_os("CYCOMATCH_BLESS").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        let mut text = String::new();
        for line in &found {
            text.push_str(line);
            text.push('\n');
        }
        std::fs::write(&path, text).unwrap();
        return;
    }
    let golden: BTreeSet<String> = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .filter(|l| !l.is_empty())
        .map(str::to_string)
        .collect();
    let missing: Vec<&String> = golden.difference(&found).collect();
    let new: Vec<&String> = found.difference(&golden).collect();
    assert!(
        missing.is_empty() && new.is_empty(),
        "{name}: the keys changed, so a store filled before this change misses.\n\
         golden entries no longer made ({}):\n  {}\nentries not in the golden file ({}):\n  {}\n\
         (a deliberate change needs the stage's VERSION bumped and the golden file regenerated \
         with CYCOMATCH_BLESS=1, in one commit)",
        missing.len(),
        missing
            .iter()
            .map(|s| s.as_str())
            .collect::<Vec<_>>()
            .join("\n  "),
        new.len(),
        new.iter()
            .map(|s| s.as_str())
            .collect::<Vec<_>>()
            .join("\n  ")
    );
}

/// The built-in demo (made small, as the other tests run it): SHOT initial maps, Algorithm 1,
/// the consistency stages and Consistent ZoomOut on the complete graph, the evaluation.
#[test]
fn demo_keys_are_unchanged() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let mut args = vec!["run", "--json", "--quiet"];
    args.extend(common::SMALL_DEMO);
    cycomatch(d, &args);
    check("demo", entries(d, &d.join(".cycomatch-cache")));
}

/// Per-shape overrides, a k-nearest graph, both initial maps with the start selection, and two
/// refiners: every stage the engine has but `given_map`.
#[test]
fn overrides_knn_two_starts_keys_are_unchanged() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    std::fs::write(
        d.join("p.toml"),
        "name = \"golden\"\n\
         [collection]\nsynthetic = { shapes = 5, subdivisions = 3 }\n\
         [graph]\nkind = \"knn\"\nk = 2\n\
         [pairwise]\ninit = \"fit_and_shot\"\nrefiners = [\"algorithm1\", \"zoomout\"]\n\
         [eigenbasis]\nk = 40\n[refine]\nk = 40\n[zoomout]\nk_end = 30\n\
         [descriptor_fit]\ndescriptor_k = 40\n\
         [shapes.synth_01.eigenbasis]\ntolerance = 1e-9\n\
         [shapes.synth_02.shot]\nradius_factor = 0.12\n\
         [shapes.synth_03.geodesics]\nmethod = \"edge_dijkstra\"\n",
    )
    .unwrap();
    cycomatch(d, &["run", "p.toml", "--json", "--quiet"]);
    check("overrides_knn", entries(d, &d.join(".cycomatch-cache")));
}

/// `match` on two synthetic meshes, with its defaults (both initial maps, Algorithm 1).
#[test]
fn match_keys_are_unchanged() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    cycomatch(
        d,
        &[
            "synth",
            "--shapes",
            "2",
            "--subdivisions",
            "3",
            "--out",
            "demo",
        ],
    );
    cycomatch(
        d,
        &[
            "match",
            "demo/off/synth_00.off",
            "demo/off/synth_01.off",
            "--gt-vts",
            "demo/corres/synth_00.vts",
            "demo/corres/synth_01.vts",
            "--set",
            "eigenbasis.k=40",
            "--set",
            "refine.k=40",
            "--set",
            "descriptor_fit.descriptor_k=40",
            "--cache",
            "store",
            "--json",
        ],
    );
    check("match", entries(d, &d.join("store")));
}
