//! The pipeline recomputes only what a change invalidates, counted per stage from `run --json`,
//! and a run killed with SIGKILL resumes to bit-identical results. On a small synthetic
//! collection so that it runs in seconds; the real-data version is in `pipeline_real.rs`.

mod common;

use common::{computed, read_maps, run_json, total_computed};
use serde_json::Value;
use std::path::Path;
use std::process::Command;

const SMALL: &[&str] = &[
    "--set",
    "collection.synthetic.subdivisions=3",
    "--set",
    "eigenbasis.k=40",
    "--set",
    "refine.k=40",
    "--set",
    "zoomout.k_end=30",
    "--set",
    "descriptor_fit.descriptor_k=40",
];

fn run(dir: &Path, extra: &[&str]) -> Value {
    let args: Vec<&str> = SMALL.iter().chain(extra).copied().collect();
    run_json(dir, &args)
}

#[test]
fn reruns_only_what_changed() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let shapes = |n: usize| format!("collection.synthetic.shapes={n}");
    let four = shapes(4);
    let cold = run(d, &["--set", &four]);
    assert_eq!(computed(&cold, "eigenbasis"), 4);
    assert_eq!(computed(&cold, "algorithm1"), 12);
    let e = &cold["evaluation"]["methods"];
    assert!(
        e["pairwise"]["mean_error_diameter"].as_f64().unwrap()
            < e["initial"]["mean_error_diameter"].as_f64().unwrap()
    );

    let warm = run(d, &["--set", &four]);
    assert_eq!(
        total_computed(&warm),
        0,
        "a second run computes nothing: {}",
        warm["stages"]
    );
    assert_eq!(
        warm["evaluation"], cold["evaluation"],
        "and reports the same results"
    );

    // One more shape: its three shape stages and its 2n = 8 new edges.
    let five = run(d, &["--set", &shapes(5)]);
    for s in ["eigenbasis", "geodesics", "shot"] {
        assert_eq!(computed(&five, s), 1, "{s}: {}", five["stages"]);
    }
    assert_eq!(computed(&five, "initial_map"), 8);
    assert_eq!(computed(&five, "algorithm1"), 8);

    // A refinement parameter: no per-shape stage and no initial map reruns.
    let alpha = run(d, &["--set", &shapes(5), "--set", "refine.alpha=0.4"]);
    assert_eq!(computed(&alpha, "algorithm1"), 20);
    assert_eq!(
        computed(&alpha, "consistency"),
        1,
        "the collection stage depends on every edge"
    );
    // The evaluation of the two methods whose maps changed (pairwise, refined), not of the
    // initial maps.
    assert_eq!(computed(&alpha, "evaluation"), 2, "{}", alpha["stages"]);
    // The cycle basis depends on the graph alone; the solve and its point maps on every edge.
    assert_eq!(computed(&alpha, "cycle_basis"), 0);
    assert_eq!(computed(&alpha, "consistent_pointmaps"), 1);
    assert_eq!(total_computed(&alpha), 24, "{}", alpha["stages"]);

    // A consistency parameter: only the collection stage reruns.
    let mu = run(d, &["--set", &shapes(5), "--set", "consistency.mu=2.0"]);
    assert_eq!(computed(&mu, "consistency"), 1);
    assert_eq!(
        computed(&mu, "evaluation"),
        1,
        "refined only: {}",
        mu["stages"]
    );
    assert_eq!(
        (
            computed(&mu, "cycle_basis"),
            computed(&mu, "consistent_pointmaps")
        ),
        (0, 1),
        "the solve and what follows it, not the cycle basis: {}",
        mu["stages"]
    );
    assert_eq!(
        total_computed(&mu),
        3,
        "no per-shape or per-edge stage reruns: {}",
        mu["stages"]
    );
    // A point-map parameter: the point maps (and their evaluation), not the solve.
    let repair = run(
        d,
        &[
            "--set",
            &shapes(5),
            "--set",
            "consistency.mu=2.0",
            "--set",
            "consistency.repair_threshold=0.05",
        ],
    );
    assert_eq!(
        (
            computed(&repair, "cycle_basis"),
            computed(&repair, "consistency"),
            computed(&repair, "consistent_pointmaps"),
        ),
        (0, 0, 1),
        "{}",
        repair["stages"]
    );
    let m = &mu["evaluation"]["methods"];
    assert!(
        m["refined"]["cycle_error"].as_f64().unwrap()
            < m["pairwise"]["cycle_error"].as_f64().unwrap(),
        "{m}"
    );

    // An eigenbasis parameter: everything that depends on the eigenbasis, nothing else.
    let eig = run(d, &["--set", &shapes(5), "--set", "eigenbasis.k=41"]);
    assert_eq!(computed(&eig, "eigenbasis"), 5);
    assert_eq!(
        computed(&eig, "geodesics") + computed(&eig, "shot") + computed(&eig, "initial_map"),
        0,
        "{}",
        eig["stages"]
    );
    assert_eq!(computed(&eig, "algorithm1"), 20);
    assert_eq!(computed(&eig, "consistency"), 1);
}

#[test]
fn killed_run_resumes_bit_identical() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    std::fs::create_dir_all(&a).unwrap();
    std::fs::create_dir_all(&b).unwrap();
    let reference = run(&a, &[]);
    // Kill runs at increasing delays, then finish.
    let mut killed_midway = 0;
    for delay_ms in [300u64, 900, 1800, 3000] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_cycomatch"))
            .current_dir(&b)
            .args(["run", "--quiet"])
            .args(SMALL)
            .env_remove("CYCOMATCH_CACHE")
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(delay_ms));
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap(); // SIGKILL
            killed_midway += 1;
        }
        let _ = child.wait();
    }
    let resumed = run(&b, &[]);
    assert!(
        killed_midway > 0,
        "the kills must land while the run is working"
    );
    assert_eq!(resumed["evaluation"], reference["evaluation"]);
    assert_eq!(
        read_maps(&a.join("demo-out/maps")),
        read_maps(&b.join("demo-out/maps")),
        "bit-identical maps"
    );
    let verify = Command::new(env!("CARGO_BIN_EXE_cycomatch"))
        .current_dir(&b)
        .args(["cache", "verify"])
        .output()
        .unwrap();
    assert!(
        verify.status.success(),
        "the store verifies clean: {}",
        String::from_utf8_lossy(&verify.stdout)
    );
}
