//! The collection stages in the pipeline: Consistent ZoomOut is computed once, cached, and
//! rerun alone when one of its parameters changes; the k-nearest shape graph runs end to end.
//! On a small synthetic collection so that it runs in seconds.

mod common;

use common::{computed, run_json, total_computed};
use serde_json::Value;
use std::path::Path;

const SMALL: &[&str] = &[
    "--set",
    "collection.synthetic.subdivisions=3",
    "--set",
    "eigenbasis.k=40",
    "--set",
    "refine.k=40",
    "--set",
    "descriptor_fit.descriptor_k=40",
    "--set",
    "consistent_zoomout.enabled=true",
    "--set",
    "consistent_zoomout.k_init=10",
    "--set",
    "consistent_zoomout.k_final=30",
    "--set",
    "consistent_zoomout.subsample=300",
];

fn run(dir: &Path, extra: &[&str]) -> Value {
    let args: Vec<&str> = SMALL.iter().chain(extra).copied().collect();
    run_json(dir, &args)
}

fn method(v: &Value, name: &str, what: &str) -> f64 {
    v["evaluation"]["methods"][name][what]
        .as_f64()
        .unwrap_or_else(|| panic!("{name}.{what} missing: {}", v["evaluation"]))
}

#[test]
fn consistent_zoomout_is_cached_and_reruns_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let four = ["--set", "collection.synthetic.shapes=4"];
    let cold = run(d, &four);
    assert_eq!(
        computed(&cold, "consistent_zoomout"),
        1,
        "{}",
        cold["stages"]
    );
    assert_eq!(computed(&cold, "consistency"), 1);
    for m in ["pairwise", "refined", "consistent_zoomout"] {
        let (e, c) = (
            method(&cold, m, "mean_error_diameter"),
            method(&cold, m, "cycle_error"),
        );
        eprintln!("{m}: error {e:.4}, cycle error {c:.4}");
        assert!(e.is_finite() && c.is_finite());
    }
    assert!(
        method(&cold, "consistent_zoomout", "cycle_error")
            <= method(&cold, "pairwise", "cycle_error"),
        "{}",
        cold["evaluation"]["methods"]
    );

    let warm = run(d, &four);
    assert_eq!(total_computed(&warm), 0, "{}", warm["stages"]);
    assert_eq!(warm["evaluation"], cold["evaluation"]);

    // One of its parameters: only Consistent ZoomOut reruns.
    let changed = run(
        d,
        &[&four[..], &["--set", "consistent_zoomout.step=2"]].concat(),
    );
    assert_eq!(computed(&changed, "consistent_zoomout"), 1);
    // and the evaluation of its maps.
    assert_eq!(computed(&changed, "evaluation"), 1, "{}", changed["stages"]);
    assert_eq!(total_computed(&changed), 2, "{}", changed["stages"]);

    // A point-map parameter of the consistency refinement reruns its point maps only (not the
    // solve, not the other collection stage).
    let pairwise = run(
        d,
        &[&four[..], &["--set", "consistency.point_maps=\"pairwise\""]].concat(),
    );
    assert_eq!(
        (
            computed(&pairwise, "consistency"),
            computed(&pairwise, "consistent_pointmaps")
        ),
        (0, 1),
        "{}",
        pairwise["stages"]
    );
    assert_eq!(
        computed(&pairwise, "evaluation"),
        1,
        "{}",
        pairwise["stages"]
    );
    assert_eq!(total_computed(&pairwise), 2, "{}", pairwise["stages"]);
}

#[test]
fn k_nearest_graph_runs_end_to_end() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    // Before any eigenbasis exists, `status` plans the shapes' stages and says why no edge yet.
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_cycomatch"))
        .current_dir(d)
        .args(["status", "--json", "--set", "collection.synthetic.shapes=5"])
        .args(["--set", "graph.kind=\"knn\"", "--set", "graph.k=2"])
        .env_remove("CYCOMATCH_CACHE")
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let planned: serde_json::Value = serde_json::from_slice(&st.stdout).unwrap();
    let stages: Vec<&str> = planned
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["stage"].as_str().unwrap())
        .collect();
    assert_eq!(stages.iter().filter(|&&s| s == "eigenbasis").count(), 5);
    assert!(stages
        .iter()
        .all(|s| ["eigenbasis", "geodesics", "shot"].contains(s)));
    assert!(String::from_utf8_lossy(&st.stderr)
        .contains("chooses the edges from the shapes' eigenvalues"));
    let v = run(
        d,
        &[
            "--set",
            "collection.synthetic.shapes=5",
            "--set",
            "graph.kind=\"knn\"",
            "--set",
            "graph.k=2",
        ],
    );
    let edges = v["edges"].as_u64().unwrap();
    assert!((10..20).contains(&edges), "{edges} edges");
    assert_eq!(computed(&v, "algorithm1"), edges);
    assert_eq!(computed(&v, "consistency"), 1);
    assert_eq!(computed(&v, "consistent_zoomout"), 1);
    // The eigenbases computed before the graph are the ones the stages use: a rerun is cached.
    let again = run(
        d,
        &[
            "--set",
            "collection.synthetic.shapes=5",
            "--set",
            "graph.kind=\"knn\"",
            "--set",
            "graph.k=2",
        ],
    );
    assert_eq!(total_computed(&again), 0, "{}", again["stages"]);
}
