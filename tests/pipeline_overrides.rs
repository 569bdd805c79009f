//! Per-shape parameter overrides (`[shapes.<name>.eigenbasis]` ...): each mistake is a clear
//! error naming the key and where it was written, and an override of one shape's eigenbasis
//! reruns exactly what depends on that shape's eigenbasis, counted from `run --json`, with
//! `status` (the dry run) predicting the same instances. Synthetic collection, seconds.

mod common;

use common::{computed, run_json, total_computed};
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

/// A small synthetic pipeline (as in `pipeline_incremental.rs`) with `extra` appended.
fn pipeline(dir: &Path, extra: &str) -> std::path::PathBuf {
    let p = dir.join("p.toml");
    let text = format!(
        "[collection]\nsynthetic = {{ shapes = 4, subdivisions = 3 }}\n\
         [eigenbasis]\nk = 40\n[refine]\nk = 40\n[zoomout]\nk_end = 30\n\
         [descriptor_fit]\ndescriptor_k = 40\n{extra}"
    );
    std::fs::write(&p, text).unwrap();
    p
}

fn cycomatch(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cycomatch"))
        .current_dir(dir)
        .args(args)
        .env_remove("CYCOMATCH_CACHE")
        .output()
        .unwrap()
}

/// The error a dry run of `extra` (and `set`) fails with.
fn error_of(extra: &str, set: &[&str]) -> String {
    let tmp = tempfile::tempdir().unwrap();
    pipeline(tmp.path(), extra);
    let mut args = vec!["status", "p.toml"];
    for s in set {
        args.extend(["--set", s]);
    }
    let out = cycomatch(tmp.path(), &args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "{extra} {set:?} must fail: {err}");
    err
}

#[test]
fn override_mistakes_are_clear_errors() {
    // Line 12 of the file: the key under [shapes.synth_01.eigenbasis].
    let e = error_of("[shapes.synth_01.eigenbasis]\ntolernce = 1e-9\n", &[]);
    assert!(
        e.contains("shapes.synth_01.eigenbasis.tolernce")
            && e.contains("line 12")
            && e.contains("`tolerance`")
            && e.contains("`block_size`"),
        "unknown key: {e}"
    );

    let e = error_of("[shapes.synth_01.eigenbasis]\ntolerance = \"tight\"\n", &[]);
    assert!(
        e.contains("shapes.synth_01.eigenbasis.tolerance")
            && e.contains("line 12")
            && e.contains("expected f64"),
        "bad value: {e}"
    );
    let e = error_of("[shapes.synth_01.geodesics]\nmethod = \"exact\"\n", &[]);
    assert!(
        e.contains("shapes.synth_01.geodesics.method") && e.contains("fast_marching"),
        "bad value lists the allowed values: {e}"
    );

    let e = error_of("[shapes.synth_1.eigenbasis]\nk = 50\n", &[]);
    assert!(
        e.contains("\"synth_1\"") && e.contains("did you mean") && e.contains("\"synth_01\""),
        "unknown shape, with the near names: {e}"
    );

    let e = error_of("[shapes.synth_01.refine]\nalpha = 0.4\n", &[]);
    assert!(
        e.contains("shapes.synth_01.refine") && e.contains("only the per-shape stages"),
        "not a per-shape section: {e}"
    );

    // The same through --set: the error names the argument.
    let e = error_of("", &["shapes.synth_01.eigenbasis.tolernce=1e-9"]);
    assert!(
        e.contains("--set \"shapes.synth_01.eigenbasis.tolernce=1e-9\"") && e.contains("`k`"),
        "{e}"
    );

    // A value or key of an ordinary section given by --set: the argument is named, not a line
    // of the text the overrides were merged into.
    let e = error_of("", &["refine.alpha=abc"]);
    assert!(
        e.contains("--set \"refine.alpha=abc\"")
            && e.contains("expected f64")
            && !e.contains("line "),
        "{e}"
    );
    let e = error_of("", &["consistency.beta=1", "refine.bogus=1"]);
    assert!(
        e.contains("--set \"refine.bogus=1\"") && e.contains("`alpha`") && !e.contains("line "),
        "{e}"
    );

    // `match` has no file: its settings are generated text, whose lines mean nothing to a user.
    let tmp = tempfile::tempdir().unwrap();
    let out = cycomatch(
        tmp.path(),
        &["match", "a.off", "b.off", "--set", "refine.alpha=abc"],
    );
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success()
            && e.contains("--set \"refine.alpha=abc\"")
            && e.contains("expected f64")
            && !e.contains("line "),
        "{e}"
    );

    // Too few eigenpairs for the edge stages: names the shape, the override and the stage.
    let e = error_of("[shapes.synth_02.eigenbasis]\nk = 30\n", &[]);
    assert!(
        e.contains("shapes.synth_02.eigenbasis.k")
            && e.contains("\"synth_02\"")
            && e.contains("algorithm1")
            && e.contains("refine.k = 40"),
        "{e}"
    );
    let e = error_of(
        "",
        &[
            "pairwise.refiners=[\"zoomout\"]",
            "shapes.synth_02.eigenbasis.k=20",
        ],
    );
    assert!(
        e.contains("zoomout") && e.contains("zoomout.k_end = 30"),
        "{e}"
    );

    // With the descriptor fit, both sides of an edge need descriptors from as many eigenpairs.
    let e = error_of(
        "",
        &[
            "pairwise.init=descriptor_fit",
            "descriptor_fit.descriptor_k=50",
            "shapes.synth_02.eigenbasis.k=45",
        ],
    );
    assert!(
        e.contains("descriptor_fit.descriptor_k") && e.contains("at most 40"),
        "{e}"
    );

    // The global sections are checked the same way (unknown keys were once ignored there).
    let e = error_of("", &["eigenbasis.tolernce=1e-9"]);
    assert!(e.contains("tolernce"), "{e}");
}

#[test]
fn accepted_overrides_and_filtered_shapes() {
    let tmp = tempfile::tempdir().unwrap();
    // A partial [shot] section is valid, globally and per shape; --set takes quoted names.
    pipeline(
        tmp.path(),
        "[shot]\nradius_factor = 0.06\n[shapes.synth_01.shot]\ncosine_bins = 8\n",
    );
    let out = cycomatch(
        tmp.path(),
        &[
            "graph",
            "p.toml",
            "--set",
            "shapes.\"synth_02\".eigenbasis.k=300",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let dot = String::from_utf8_lossy(&out.stdout);
    assert!(
        dot.contains("\"shot/synth_01\" [label=\"shot/synth_01\\ncosine_bins = 8\""),
        "{dot}"
    );
    assert!(dot.contains("eigenbasis/synth_02\\nk = 300"), "{dot}");
    assert!(
        dot.contains("\"eigenbasis/synth_00\";"),
        "no label without an override"
    );

    // A shape the filter leaves out: a warning, and the command goes on.
    let out = cycomatch(
        tmp.path(),
        &[
            "graph",
            "p.toml",
            "--set",
            "collection.shapes=[\"synth_00\", \"synth_02\", \"synth_03\"]",
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("warning") && err.contains("synth_01") && err.contains("leaves out"),
        "{err}"
    );
}

fn stage_states(status: &Value, stage: &str, state: &str) -> usize {
    status
        .as_array()
        .unwrap()
        .iter()
        .filter(|t| t["stage"] == stage && t["state"] == state)
        .count()
}

#[test]
fn one_shapes_eigenbasis_override_reruns_only_what_depends_on_it() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    pipeline(d, "");
    let run = |set: &[&str]| {
        let mut args = vec!["p.toml"];
        for s in set {
            args.extend(["--set", s]);
        }
        run_json(d, &args)
    };
    let cold = run(&[]);
    assert_eq!(computed(&cold, "eigenbasis"), 4);
    assert_eq!(computed(&cold, "algorithm1"), 12);

    // The dry run predicts the rerun: one eigenbasis stale, its 2(n − 1) = 6 edges waiting.
    let over = "shapes.synth_01.eigenbasis.k=41";
    let out = cycomatch(d, &["status", "p.toml", "--json", "--set", over]);
    assert!(out.status.success());
    let st: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(stage_states(&st, "eigenbasis", "stale"), 1, "{st}");
    assert_eq!(stage_states(&st, "algorithm1", "waiting"), 6);
    assert_eq!(stage_states(&st, "algorithm1", "fresh"), 6);
    assert_eq!(
        stage_states(&st, "initial_map", "fresh"),
        12,
        "SHOT init: untouched"
    );
    let reason = st
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["state"] == "stale")
        .unwrap()["reasons"][0]
        .as_str()
        .unwrap()
        .to_string();
    assert!(
        reason.contains("shapes.synth_01.eigenbasis.k") && reason.contains("40 → 41"),
        "{reason}"
    );

    let one = run(&[over]);
    assert_eq!(computed(&one, "eigenbasis"), 1, "{}", one["stages"]);
    assert_eq!(computed(&one, "algorithm1"), 6, "its 2(n − 1) edges");
    assert_eq!(computed(&one, "consistency"), 1);
    assert_eq!(computed(&one, "consistent_pointmaps"), 1);
    assert_eq!(total_computed(&one), 9, "nothing else: {}", one["stages"]);

    // An override equal to the global value is the same key: nothing reruns.
    let same = run(&["shapes.synth_01.eigenbasis.k=40"]);
    assert_eq!(total_computed(&same), 0, "{}", same["stages"]);

    // With the descriptor fit, the initial maps use the eigenbases too.
    let fit = "pairwise.init=descriptor_fit";
    let cold_fit = run(&[fit]);
    assert_eq!(computed(&cold_fit, "initial_map"), 12);
    assert_eq!(
        computed(&cold_fit, "eigenbasis"),
        0,
        "shared with the SHOT runs"
    );
    let one_fit = run(&[fit, "shapes.synth_02.eigenbasis.k=42"]);
    assert_eq!(computed(&one_fit, "eigenbasis"), 1, "{}", one_fit["stages"]);
    assert_eq!(computed(&one_fit, "initial_map"), 6);
    assert_eq!(computed(&one_fit, "algorithm1"), 6);
    assert_eq!(computed(&one_fit, "consistency"), 1);
    assert_eq!(computed(&one_fit, "consistent_pointmaps"), 1);
    assert_eq!(total_computed(&one_fit), 15, "{}", one_fit["stages"]);
}
