//! Incremental behaviour on a real 10-shape collection (FAUST_r subject 0), with counted stage
//! executions: a second run computes nothing and is fast; adding a shape computes its shape
//! stages and its 2n new edges only; a refinement parameter reruns no per-shape stage; a run
//! killed with SIGKILL and resumed gives bit-identical maps; an eigenbasis parameter of one
//! shape reruns only that shape's eigenbasis, its edges and the collection stage. The eigenbasis is cut to k = 40
//! to keep the test to a few minutes on 2 cores; the stages are the same.

mod common;

use common::{computed, read_maps as maps, run_json, total_computed};
use cycomatch::data::shared_data_or_skip;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn pipeline_file(dir: &Path, data: &Path, shapes: usize) -> PathBuf {
    let names: Vec<String> = (0..shapes).map(|i| format!("\"tr_reg_{i:03}\"")).collect();
    let p = dir.join(format!("faust_{shapes}.toml"));
    let text = format!(
        "name = \"faust_subject0\"\n[collection]\ndir = \"{}\"\nshapes = [{}]\nground_truth = \"vts\"\n\
         [eigenbasis]\nk = 40\n[refine]\nk = 40\n[cache]\ndir = \"store\"\n[export]\ndir = \"out\"\n",
        data.join("FAUST_r").display(),
        names.join(", ")
    );
    std::fs::write(&p, text).unwrap();
    p
}

fn run(pipeline: &Path, extra: &[&str]) -> Value {
    let p = pipeline.display().to_string();
    let args: Vec<&str> = std::iter::once(p.as_str())
        .chain(extra.iter().copied())
        .collect();
    run_json(Path::new("."), &args)
}

/// Stage instances in a store so far: its label index holds one file per instance.
fn stored_instances(store: &Path) -> usize {
    std::fs::read_dir(store.join("labels")).map_or(0, |d| d.count())
}

#[test]
fn faust_r_subject_incremental() {
    let Some(data) = shared_data_or_skip("faust_r_subject_incremental") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let (one, two) = (tmp.path().join("one"), tmp.path().join("two"));
    std::fs::create_dir_all(&one).unwrap();
    std::fs::create_dir_all(&two).unwrap();

    let nine = pipeline_file(&one, &data, 9);
    let cold = run(&nine, &[]);
    assert_eq!(computed(&cold, "eigenbasis"), 9);
    assert_eq!(computed(&cold, "algorithm1"), 72);
    let methods = &cold["evaluation"]["methods"];
    let (init, refined) = (
        methods["initial"]["mean_error_diameter"].as_f64().unwrap(),
        methods["pairwise"]["mean_error_diameter"].as_f64().unwrap(),
    );
    assert!(
        refined < 0.5 * init,
        "Algorithm 1 improves the SHOT maps: {init} -> {refined}"
    );

    // A second store sharing the first one's blobs (hard links: blobs are immutable).
    let st = Command::new("cp")
        .arg("-al")
        .arg(one.join("store"))
        .arg(two.join("store"))
        .status()
        .unwrap();
    assert!(st.success());

    // One more shape: its three shape stages and 2n new edges, nothing else.
    let ten = pipeline_file(&one, &data, 10);
    let added = run(&ten, &[]);
    for s in ["eigenbasis", "geodesics", "shot"] {
        assert_eq!(computed(&added, s), 1, "{s}: {}", added["stages"]);
    }
    assert_eq!(
        computed(&added, "initial_map"),
        18,
        "2n new edges for n = 9 existing shapes"
    );
    assert_eq!(computed(&added, "algorithm1"), 18);

    let started = std::time::Instant::now();
    let warm = run(&ten, &[]);
    let wall = started.elapsed().as_secs_f64();
    assert_eq!(total_computed(&warm), 0, "{}", warm["stages"]);
    eprintln!(
        "warm run of 10 shapes, 90 edges: {wall:.2} s (reported {:.2} s)",
        warm["seconds"].as_f64().unwrap()
    );
    assert!(
        wall < 10.0,
        "a fully cached run must not take long ({wall:.1} s)"
    );

    // The same addition in the second store, killed with SIGKILL on the way, then resumed.
    let ten_b = pipeline_file(&two, &data, 10);
    let mut kills = 0;
    // Each kill lands as soon as the run has stored a new stage instance, not after a fixed
    // delay: on a loaded machine a few seconds may not reach the first one.
    let store_b = two.join("store");
    for _ in 0..2 {
        let before = stored_instances(&store_b);
        let mut child = Command::new(env!("CARGO_BIN_EXE_cycomatch"))
            .args(["run", "--quiet"])
            .arg(&ten_b)
            .env_remove("CYCOMATCH_CACHE")
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(600);
        while child.try_wait().unwrap().is_none()
            && stored_instances(&store_b) == before
            && std::time::Instant::now() < deadline
        {
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap();
            kills += 1;
        }
        let _ = child.wait();
    }
    assert!(kills > 0, "at least one kill landed mid-run");
    let resumed = run(&ten_b, &[]);
    assert!(
        total_computed(&resumed) < total_computed(&added),
        "the resumed run reuses what the killed runs finished"
    );
    assert_eq!(resumed["evaluation"], added["evaluation"]);
    assert_eq!(
        maps(&one.join("out/maps")),
        maps(&two.join("out/maps")),
        "bit-identical maps"
    );

    // A refinement parameter: only the refiner reruns.
    let alpha = run(&ten, &["--set", "refine.alpha=0.4"]);
    assert_eq!(computed(&alpha, "algorithm1"), 90);
    assert_eq!(computed(&alpha, "evaluation"), 2, "pairwise and refined");
    assert_eq!(
        total_computed(&alpha),
        94,
        "the refiner, the collection stage and their evaluation only: {}",
        alpha["stages"]
    );

    // A consistency parameter: no per-shape and no per-edge stage reruns.
    let mu = run(
        &ten,
        &["--set", "refine.alpha=0.4", "--set", "consistency.mu=2.0"],
    );
    assert_eq!(total_computed(&mu), 3, "{}", mu["stages"]);
    assert_eq!(computed(&mu, "consistency"), 1);
    assert_eq!(computed(&mu, "consistent_pointmaps"), 1);
    assert_eq!(computed(&mu, "evaluation"), 1, "refined only");

    // An eigenbasis parameter of one shape (a per-shape override): that shape's eigenbasis,
    // its 2(n − 1) = 18 refined edges, the collection stage and the evaluation of the two
    // methods whose maps changed; nothing else (the SHOT
    // initial maps do not use the eigenbases).
    let started = std::time::Instant::now();
    let one = run(
        &ten,
        &[
            "--set",
            "refine.alpha=0.4",
            "--set",
            "consistency.mu=2.0",
            "--set",
            "shapes.tr_reg_003.eigenbasis.k=41",
        ],
    );
    eprintln!(
        "one shape's eigenbasis override: {:.1} s",
        started.elapsed().as_secs_f64()
    );
    assert_eq!(computed(&one, "eigenbasis"), 1, "{}", one["stages"]);
    assert_eq!(computed(&one, "algorithm1"), 18);
    assert_eq!(computed(&one, "consistency"), 1);
    assert_eq!(computed(&one, "evaluation"), 2, "pairwise and refined");
    assert_eq!(total_computed(&one), 23, "{}", one["stages"]);

    // The report of this collection, from the cache: opens in Chromium with its tables,
    // CQC plot and colour-transfer pictures of real shapes.
    let page = tmp.path().join("faust_r_report.html");
    let o = Command::new(env!("CARGO_BIN_EXE_cycomatch"))
        .args(["report", "--quiet", "-o"])
        .arg(&page)
        .arg(&ten)
        .args([
            "--set",
            "refine.alpha=0.4",
            "--set",
            "consistency.mu=2.0",
            "--set",
            "shapes.tr_reg_003.eigenbasis.k=41",
        ])
        .env_remove("CYCOMATCH_CACHE")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let html = std::fs::read_to_string(&page).unwrap();
    for name in (0..10).map(|i| format!("tr_reg_{i:03}")) {
        assert!(html.contains(&name), "the report does not name {name}");
    }
    for row in ["<td>initial</td>", "<td>pairwise</td>", "<td>refined</td>"] {
        assert!(html.contains(row), "no {row} row");
    }
    // Everything came from the cache: every stage shows its recorded compute time.
    assert!(html.contains("<table id=\"stages\">") && html.contains("<td>algorithm1</td>"));
    if let Some(exe) = common::browser::chromium("faust_r_subject_incremental (report)") {
        let dom = common::browser::dump_dom(&exe, tmp.path(), &page);
        assert!(dom.contains("<table id=\"methods\">"));
        assert_eq!(dom.matches("<img ").count(), 12);
        common::browser::screenshot(&exe, tmp.path(), &page, 1280, 3000).assert_has_content();
    }
}
