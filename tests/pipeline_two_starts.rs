//! `init = "fit_and_shot"` (what the shipped real-data pipelines use): per edge two initial maps,
//! two Algorithm 1 refinements and the `start_selection` stage. `run`, `status` (the dry run)
//! and `graph` must name the same instances, a refinement shared with a one-start run is a cache
//! hit, and `match --json` says which start it kept and why. Synthetic collection, seconds.

mod common;

use common::{computed, run_json, total_computed};
use serde_json::Value;
use std::collections::BTreeSet;
use std::path::Path;
use std::process::{Command, Output};

fn pipeline(dir: &Path) {
    let text = "[collection]\nsynthetic = { shapes = 4, subdivisions = 3 }\n\
                [eigenbasis]\nk = 40\n[refine]\nk = 40\n\
                [descriptor_fit]\ndescriptor_k = 40\n\
                [pairwise]\ninit = \"fit_and_shot\"\n";
    std::fs::write(dir.join("p.toml"), text).unwrap();
}

fn cycomatch(dir: &Path, args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_cycomatch"))
        .current_dir(dir)
        .args(args)
        .env_remove("CYCOMATCH_CACHE")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn status(dir: &Path, set: &[&str]) -> Vec<Value> {
    let mut args = vec!["status", "p.toml", "--json"];
    for s in set {
        args.extend(["--set", s]);
    }
    let v: Value = serde_json::from_slice(&cycomatch(dir, &args).stdout).unwrap();
    v.as_array().unwrap().clone()
}

/// `stage/instance` labels of the status entries (in `state`, or all).
fn labels(st: &[Value], state: Option<&str>) -> BTreeSet<String> {
    st.iter()
        .filter(|t| state.is_none_or(|s| t["state"] == s))
        .map(|t| t["label"].as_str().unwrap().to_string())
        .collect()
}

fn count(st: &[Value], stage: &str) -> usize {
    st.iter().filter(|t| t["stage"] == stage).count()
}

#[test]
fn run_status_and_graph_agree_on_the_two_start_instances() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    pipeline(d);
    let edges = 12;

    // Before anything ran: every instance, two initial maps and two refinements per edge.
    let before = status(d, &[]);
    assert_eq!(count(&before, "initial_map"), 2 * edges);
    assert_eq!(count(&before, "algorithm1"), 2 * edges);
    assert_eq!(count(&before, "start_selection"), edges);
    assert!(labels(&before, None).contains("algorithm1/synth_00->synth_01 (shot)"));
    assert!(labels(&before, None).contains("start_selection/synth_00->synth_01"));
    let waiting = before
        .iter()
        .find(|t| t["label"] == "consistency/collection")
        .unwrap()["reasons"]
        .to_string();
    assert!(
        waiting.contains("start_selection/synth_00->synth_01"),
        "the collection stage waits on the selected maps: {waiting}"
    );

    // The graph has the same nodes (each named in an edge line `"a" -> "b";`).
    let dot = String::from_utf8_lossy(&cycomatch(d, &["graph", "p.toml"]).stdout).into_owned();
    let mut nodes = BTreeSet::new();
    for line in dot.lines().filter(|l| l.contains("->") && l.ends_with(';')) {
        for part in line.trim().trim_end_matches(';').split(" -> ") {
            nodes.insert(part.trim_matches('"').to_string());
        }
    }
    let per_edge: BTreeSet<String> = labels(&before, None)
        .into_iter()
        .filter(|l| !l.starts_with("eigenbasis/") && !l.starts_with("geodesics/"))
        .filter(|l| !l.starts_with("shot/"))
        .collect();
    for l in &per_edge {
        assert!(nodes.contains(l), "graph lacks {l}:\n{dot}");
    }
    assert!(dot.contains("\"start_selection/synth_00->synth_01\" -> \"consistency/collection\""));

    // The run computes exactly what status listed.
    let cold = run_json(d, &["p.toml"]);
    assert_eq!(computed(&cold, "initial_map"), 2 * edges as u64);
    assert_eq!(computed(&cold, "algorithm1"), 2 * edges as u64);
    assert_eq!(computed(&cold, "start_selection"), edges as u64);
    let after = status(d, &[]);
    assert_eq!(
        labels(&after, Some("fresh")),
        labels(&before, None),
        "everything fresh after the run"
    );
    assert_eq!(total_computed(&run_json(d, &["p.toml"])), 0);

    // The refinement from the fit's map is the one-start run's: only SHOT-free stages are hits.
    let fit = run_json(d, &["p.toml", "--set", "pairwise.init=descriptor_fit"]);
    assert_eq!(computed(&fit, "initial_map"), 0, "{}", fit["stages"]);
    assert_eq!(computed(&fit, "algorithm1"), 0, "{}", fit["stages"]);
    assert_eq!(computed(&fit, "consistency"), 1);

    // A refinement parameter: both refinements of every edge, the choices, the collection.
    let alpha = ["refine.alpha=0.4"];
    let st = status(d, &alpha);
    let stale = |stage: &str| {
        st.iter()
            .filter(|t| t["stage"] == stage && t["state"] != "fresh")
            .count()
    };
    assert_eq!(stale("algorithm1"), 2 * edges);
    assert_eq!(stale("start_selection"), edges);
    assert_eq!(stale("initial_map"), 0);
    let rerun = run_json(d, &["p.toml", "--set", alpha[0]]);
    assert_eq!(computed(&rerun, "algorithm1"), 2 * edges as u64);
    assert_eq!(computed(&rerun, "start_selection"), edges as u64);
    assert_eq!(computed(&rerun, "initial_map"), 0);
}

#[test]
fn match_reports_the_start_it_kept() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    cycomatch(
        d,
        &[
            "synth",
            "--shapes",
            "2",
            "--seed",
            "4",
            "--subdivisions",
            "3",
            "--out",
            "c",
        ],
    );
    let off = |n: &str| format!("c/off/{n}.off");
    let vts = |n: &str| format!("c/corres/{n}.vts");
    let names: Vec<String> = std::fs::read_dir(d.join("c/off"))
        .unwrap()
        .map(|e| {
            e.unwrap()
                .path()
                .file_stem()
                .unwrap()
                .to_string_lossy()
                .into_owned()
        })
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    let (a, b) = (&names[0], &names[1]);
    let args = |init: &str| -> Vec<String> {
        [
            "match",
            &off(a),
            &off(b),
            "--gt-vts",
            &vts(a),
            &vts(b),
            "--init",
            init,
            "--cache",
            "store",
            "--json",
            "--set",
            "eigenbasis.k=40",
            "--set",
            "refine.k=40",
            "--set",
            "descriptor_fit.descriptor_k=40",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    };
    let json = |init: &str| -> Value {
        let a = args(init);
        let a: Vec<&str> = a.iter().map(|s| s.as_str()).collect();
        serde_json::from_slice(&cycomatch(d, &a).stdout).unwrap()
    };
    let fit = json("descriptor-fit");
    let shot = json("shot");
    let both = json("fit-and-shot");
    assert!(fit.get("start_choice").is_none());
    let choice = &both["start_choice"];
    let cov: Vec<f64> = choice["coverages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_f64().unwrap())
        .collect();
    assert_eq!(cov.len(), 2);
    assert!(cov.iter().all(|c| (0.0..=1.0).contains(c)), "{cov:?}");
    let chosen = choice["chosen"].as_u64().unwrap() as usize;
    assert_eq!(choice["criterion"], "combined", "the default");
    let scores: Vec<f64> = choice["scores"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_f64().unwrap())
        .collect();
    assert!(scores[chosen] <= scores[1 - chosen], "{scores:?}");
    // Another criterion reruns only the choice, and keeps the start it scores best.
    let mut by_coverage = args("fit-and-shot");
    by_coverage.extend(["--set".into(), "pairwise.start_selection=coverage".into()]);
    let a: Vec<&str> = by_coverage.iter().map(|s| s.as_str()).collect();
    let cov_run: Value = serde_json::from_slice(&cycomatch(d, &a).stdout).unwrap();
    assert_eq!(cov_run["stages"]["start_selection"]["computed"], 1);
    assert_eq!(cov_run["stages"]["algorithm1"]["computed"], 0);
    let kept = cov_run["start_choice"]["chosen"].as_u64().unwrap() as usize;
    assert!(cov[kept] >= cov[1 - kept], "{cov:?}");
    // The kept map is that start's own refinement.
    let err = |v: &Value| v["mean_error_diameter"].as_f64().unwrap();
    let kept = if chosen == 0 { &fit } else { &shot };
    assert_eq!(err(&both), err(kept), "{both}");
    // Only the choice was computed: both refinements were cache hits.
    assert_eq!(both["stages"]["algorithm1"]["computed"], 0, "{both}");
    assert_eq!(both["stages"]["start_selection"]["computed"], 1);
}

#[test]
fn match_with_shot_alone_asks_no_eigenpairs_for_the_fit() {
    // A 42-vertex pair: the fit's defaults (descriptor_k = 128, upsample_to = 110) exceed the
    // mesh; with `--init shot` they must not raise the eigenbasis size.
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    cycomatch(
        d,
        &[
            "synth",
            "--shapes",
            "2",
            "--seed",
            "5",
            "--subdivisions",
            "1",
            "--out",
            "c",
        ],
    );
    let run = |init: &str| {
        Command::new(env!("CARGO_BIN_EXE_cycomatch"))
            .current_dir(d)
            .args([
                "match",
                "c/off/synth_00.off",
                "c/off/synth_01.off",
                "--gt-vts",
                "c/corres/synth_00.vts",
                "c/corres/synth_01.vts",
                "--init",
                init,
                "--cache",
                "store",
                "--json",
                "--set",
                "eigenbasis.k=20",
                "--set",
                "refine.k=20",
            ])
            .env_remove("CYCOMATCH_CACHE")
            .output()
            .unwrap()
    };
    let shot = run("shot");
    assert!(
        shot.status.success(),
        "{}",
        String::from_utf8_lossy(&shot.stderr)
    );
    let v: Value = serde_json::from_slice(&shot.stdout).unwrap();
    assert!(v["mean_error_diameter"].as_f64().unwrap().is_finite());
}
