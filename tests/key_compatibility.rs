//! A store filled by an earlier version of the code is a full hit for this one: what each action
//! key of a few small pipelines is derived from — the stage, its `VERSION`, the canonical
//! parameters and the names of the inputs — is recorded in `tests/golden/*.keys`, one entry a
//! line, and each pipeline, run here into a fresh store, must make exactly those entries. A
//! changed parameter, version or input list fails the test. A key may change only on purpose,
//! with the stage's `VERSION` bumped and the golden file regenerated in the same commit
//! (`CYCOMATCH_BLESS=1 cargo test --release --test key_compatibility`), saying why in the
//! commit message.
//!
//! The input digests are left out of the lines: they name upstream outputs, whose bits may
//! differ between CPUs (faer's SIMD paths sum in different orders), and this test must pass on
//! any machine CI gets. That the outputs themselves are unchanged is the business of the tests
//! that compare results (`outputs_killed`, `evaluation_stage`, `run_cancel`, the invariance and
//! incremental tests).

mod common;

use common::cycomatch;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Every entry of the store at `store`, as `stage label vVERSION params… inputs=…` lines.
fn entries(_dir: &Path, store: &Path) -> BTreeSet<String> {
    let store = cycomatch_cache::Store::open(store).unwrap();
    store
        .list()
        .unwrap()
        .into_iter()
        .map(|e| {
            let d = store.show(&e.key.to_hex()).unwrap().description;
            let params: Vec<String> = d.params.iter().map(|(k, v)| format!("{k}={v}")).collect();
            let inputs: Vec<&str> = d.inputs.keys().map(String::as_str).collect();
            format!(
                "{} {} v{} {} inputs={}",
                d.stage,
                e.label,
                d.version,
                params.join(" "),
                inputs.join(",")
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

/// The collection stages split at `cycle_basis` v3 (the basis alone) and `cycle_weights` v1 (the
/// weights, sampling and orientation, formerly part of `cycle_basis` v2). The weights' entry
/// stores exactly what the v2 entry stored (one output, `cycles`), and the solve and the point
/// maps still name it as their input `cycle_basis`: so their full keys, input digests included,
/// are those a store filled before the split holds, and only the two cheap cycle stages are
/// computed again there. The golden lines check their stage, version, parameters and input
/// names; this checks that the digest they name is the weights' output.
fn check_the_solve_reads_the_weighted_cycles(store: &Path) {
    let store = cycomatch_cache::Store::open(store).unwrap();
    let manifest = |label: &str| {
        let e = store
            .list()
            .unwrap()
            .into_iter()
            .find(|e| e.label == label)
            .unwrap_or_else(|| panic!("no entry {label}"));
        store.lookup(&e.key).unwrap().hit().unwrap()
    };
    let weights = manifest("cycle_weights/collection");
    let outputs: Vec<&str> = weights.outputs.keys().map(String::as_str).collect();
    assert_eq!(outputs, ["cycles"], "the output of cycle_basis v2");
    let digest = cycomatch::engine::artifacts::outputs_digest(&weights);
    for label in ["consistency/collection", "consistent_pointmaps/collection"] {
        let m = manifest(label);
        assert_eq!(
            m.description.inputs.get("cycle_basis"),
            Some(&digest),
            "{label} reads the weighted cycles under their v2 input name"
        );
    }
    let basis = manifest("cycle_basis/collection");
    assert!(
        basis.description.inputs.is_empty(),
        "the basis reads the graph alone"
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
    check_the_solve_reads_the_weighted_cycles(&d.join(".cycomatch-cache"));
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
    check_the_solve_reads_the_weighted_cycles(&d.join(".cycomatch-cache"));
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
