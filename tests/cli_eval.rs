//! `cycomatch eval`: the JSON document's `methods` object, the CSV files, and that evaluating
//! after `run` reads everything from the cache.

mod common;

use common::{run_json, total_computed};
use serde_json::Value;
use std::path::Path;
use std::process::Command;

const SMALL: &[&str] = &[
    "--set",
    "collection.synthetic.shapes=4",
    "--set",
    "collection.synthetic.subdivisions=3",
    "--set",
    "eigenbasis.k=40",
    "--set",
    "refine.k=40",
    "--set",
    "zoomout.k_end=30",
    "--set",
    "pairwise.refiners=[\"algorithm1\", \"zoomout\"]",
];

fn eval_json(dir: &Path, out: &Path) -> Value {
    let o = Command::new(env!("CARGO_BIN_EXE_cycomatch"))
        .current_dir(dir)
        .args(["eval", "--json", "--out"])
        .arg(out)
        .args(SMALL)
        .env_remove("CYCOMATCH_CACHE")
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "eval failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn eval_reports_every_method_and_writes_csv_and_json() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let run = run_json(d, SMALL);
    assert!(total_computed(&run) > 0);
    let out = d.join("eval");
    let v = eval_json(d, &out);

    let methods = v["methods"].as_object().expect("a methods object");
    for name in ["initial", "pairwise", "zoomout", "refined"] {
        let m = &methods[name];
        for key in [
            "mean_error_diameter",
            "mean_error_sqrt_area",
            "flip_rate",
            "cycle_error",
            "edges",
        ] {
            assert!(m.get(key).is_some(), "{name} lacks {key}");
        }
        assert_eq!(m["edges"].as_array().unwrap().len(), 12);
        assert_eq!(m["cycle_errors"].as_array().unwrap().len(), 24);
        // The basis spans at least K4's undirected cycle space (6 − 4 + 1 = 3 cycles), and each
        // of its cycles visits ≥ 3 distinct shapes.
        let basis = m["basis_cycle_errors"].as_array().unwrap();
        assert!(basis.len() >= 3, "{} basis cycles", basis.len());
        for c in basis {
            let shapes: std::collections::BTreeSet<&str> = c["shapes"]
                .as_array()
                .unwrap()
                .iter()
                .map(|s| s.as_str().unwrap())
                .collect();
            assert!(shapes.len() >= 3 && shapes.len() == c["shapes"].as_array().unwrap().len());
        }
        assert!(m["basis_cycle_error"].as_f64().unwrap() >= 0.0);
        let err = m["mean_error_diameter"].as_f64().unwrap();
        assert!(err.is_finite() && err >= 0.0);
        let cqc = m["cqc"].as_array().unwrap();
        assert_eq!(cqc.len(), v["cqc_thresholds"].as_array().unwrap().len());
        // A CQC curve is a cumulative fraction: non-decreasing within [0, 1].
        let f: Vec<f64> = cqc.iter().map(|x| x.as_f64().unwrap()).collect();
        assert!(f.windows(2).all(|w| w[0] <= w[1]) && f.iter().all(|x| (0.0..=1.0).contains(x)));
    }
    // The refiners improve on the SHOT initial map of this collection.
    let e = |n: &str| methods[n]["mean_error_diameter"].as_f64().unwrap();
    assert!(e("pairwise") < e("initial") && e("zoomout") < e("initial"));
    // Mean of the per-edge values is the method's value.
    let per_edge: Vec<f64> = methods["pairwise"]["edges"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["mean_error_diameter"].as_f64().unwrap())
        .collect();
    let mean = per_edge.iter().sum::<f64>() / per_edge.len() as f64;
    assert!((mean - e("pairwise")).abs() < 1e-12);
    // Edge by edge against pairwise: the counts are those of the per-edge errors.
    assert!(methods["pairwise"]["versus_pairwise"].is_null());
    for name in ["initial", "zoomout", "refined"] {
        let v = &methods[name]["versus_pairwise"];
        let errs: Vec<f64> = methods[name]["edges"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x["mean_error_diameter"].as_f64().unwrap())
            .collect();
        let d: Vec<f64> = errs.iter().zip(&per_edge).map(|(m, p)| m - p).collect();
        let count = |f: &dyn Fn(f64) -> bool| d.iter().filter(|&&x| f(x)).count() as u64;
        assert_eq!(
            v["better"].as_u64().unwrap(),
            count(&|x| x < -1e-5),
            "{name}"
        );
        assert_eq!(v["worse"].as_u64().unwrap(), count(&|x| x > 1e-5), "{name}");
        assert_eq!(
            v["same"].as_u64().unwrap(),
            count(&|x| x.abs() <= 1e-5),
            "{name}"
        );
        let worst = d.iter().cloned().fold(0.0, f64::max);
        assert!((v["worst_increase"].as_f64().unwrap() - worst).abs() < 1e-12);
    }
    // The SHOT initial maps are worse than their refinements on most edges.
    assert!(
        methods["initial"]["versus_pairwise"]["worse"]
            .as_u64()
            .unwrap()
            > 6
    );

    // The files: a header plus one row per method / edge / cycle / radius.
    let lines = |f: &str| {
        std::fs::read_to_string(out.join(f))
            .unwrap()
            .lines()
            .count()
    };
    assert_eq!(lines("methods.csv"), 1 + 4);
    assert_eq!(lines("edges.csv"), 1 + 4 * 12);
    assert_eq!(lines("cycles.csv"), 1 + 4 * 24);
    assert_eq!(lines("cqc.csv"), 1 + 101);
    let svg = std::fs::read_to_string(out.join("cqc.svg")).unwrap();
    for name in ["initial", "pairwise", "zoomout", "refined"] {
        assert!(svg.contains(name), "the CQC plot lacks {name}");
    }
    let png = std::fs::read(out.join("cqc.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let file: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("evaluation.json")).unwrap())
            .unwrap();
    assert_eq!(file["methods"], v["methods"]);
    let csv = std::fs::read_to_string(out.join("methods.csv")).unwrap();
    let pairwise_row = csv.lines().find(|l| l.starts_with("pairwise,")).unwrap();
    let value: f64 = pairwise_row.split(',').nth(1).unwrap().parse().unwrap();
    assert!((value - e("pairwise")).abs() < 1e-12);
}

#[test]
fn eval_after_run_computes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    run_json(d, SMALL);
    let v = eval_json(d, &d.join("eval"));
    assert_eq!(total_computed(&v), 0, "{}", v["stages"]);
    assert!(v["stages"]["algorithm1"]["cached"].as_u64().unwrap() == 12);
    let o = Command::new(env!("CARGO_BIN_EXE_cycomatch"))
        .current_dir(d)
        .args(["eval", "--quiet"])
        .args(SMALL)
        .env_remove("CYCOMATCH_CACHE")
        .output()
        .unwrap();
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("err/diam") && text.contains("refined") && text.contains("methods.csv"),
        "{text}"
    );
}

#[test]
fn eval_without_anything_to_measure_says_why() {
    let tmp = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_cycomatch"))
        .current_dir(tmp.path())
        .args(["eval", "--quiet"])
        .args(SMALL)
        .args([
            "--set",
            "collection.ground_truth=\"none\"",
            "--set",
            "pairwise.refiners=[\"zoomout\"]",
        ])
        .env_remove("CYCOMATCH_CACHE")
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("nothing to evaluate"), "{err}");
}

#[test]
fn external_maps_are_evaluated_like_the_pipelines_own() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    run_json(d, SMALL);
    let exported = d.join("exported");
    let o = Command::new(env!("CARGO_BIN_EXE_cycomatch"))
        .current_dir(d)
        .args([
            "export", "--quiet", "--what", "maps", "--method", "pairwise", "--out",
        ])
        .arg(&exported)
        .args(SMALL)
        .env_remove("CYCOMATCH_CACHE")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let dir = exported.join("maps").join("pairwise");
    let spec = format!("copy={}", dir.display());
    let eval = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_cycomatch"))
            .current_dir(d)
            .args(["eval", "--json", "--external", &spec])
            .args(extra)
            .args(SMALL)
            .env_remove("CYCOMATCH_CACHE")
            .output()
            .unwrap()
    };
    let o = eval(&[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let m = &v["methods"];
    for key in ["mean_error_diameter", "cycle_error", "cqc", "edges"] {
        assert_eq!(m["copy"][key], m["pairwise"][key], "{key}");
    }
    // One map missing: the error names the edge and the file.
    let gone = dir.join("synth_01-to-synth_02.map.txt");
    std::fs::remove_file(&gone).unwrap();
    let o = eval(&[]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("synth_01 → synth_02") && err.contains("synth_01-to-synth_02.map.txt"),
        "{err}"
    );
}
