//! `cycomatch run --shard I/N`: N processes on one store compute each stage instance exactly once
//! between them, and a plain run afterwards computes nothing and reports what a run alone does.
//! With `--phase`, the phases run one after another (as a cluster's chained job arrays do), and a
//! phase started before the one it needs fails naming it.

use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Output, Stdio};

mod common;

use common::SMALL_DEMO as SMALL;

fn cycomatch(dir: &Path, store: &Path, args: &[&str]) -> Command {
    std::fs::create_dir_all(dir).unwrap();
    let mut c = Command::new(env!("CARGO_BIN_EXE_cycomatch"));
    c.current_dir(dir)
        .arg("run")
        .args(args)
        .args(SMALL)
        .env("CYCOMATCH_CACHE", store)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    c
}

fn json(o: Output) -> Value {
    assert!(
        o.status.success(),
        "run failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap()
}

/// The stage instances a run used, apart from the evaluation (which shards leave to the plain
/// run that follows them).
fn instances(v: &Value) -> u64 {
    v["stages"]
        .as_object()
        .unwrap()
        .iter()
        .filter(|(stage, _)| *stage != "evaluation")
        .map(|(_, c)| c["computed"].as_u64().unwrap() + c["cached"].as_u64().unwrap())
        .sum()
}

/// What a plain run after the shards computed: the evaluation of each method, nothing else.
fn only_the_evaluation(after: &Value) {
    assert_eq!(
        common::total_computed(after),
        common::computed(after, "evaluation"),
        "{}",
        after["stages"]
    );
}

/// How often each label was computed over the shards' summaries.
fn computed_labels(shards: &[Value]) -> BTreeMap<String, usize> {
    let mut n = BTreeMap::new();
    for s in shards {
        for l in s["computed"].as_array().unwrap() {
            *n.entry(l.as_str().unwrap().to_string()).or_default() += 1;
        }
    }
    n
}

/// Per shard, the instances `status --shards N` says it would compute on `store`.
fn planned_per_shard(dir: &Path, store: &Path, n: usize) -> Vec<usize> {
    let out = Command::new(env!("CARGO_BIN_EXE_cycomatch"))
        .current_dir(dir)
        .args(["status", "--json", "--shards", &n.to_string()])
        .args(SMALL)
        .env("CYCOMATCH_CACHE", store)
        .output()
        .unwrap();
    let v = json(out);
    let mut per = vec![0; n];
    for row in v["shards"].as_array().unwrap() {
        per[row["shard"].as_u64().unwrap() as usize] +=
            row["to_compute"].as_u64().unwrap() as usize;
    }
    assert!(v["instances"].as_array().is_some_and(|a| !a.is_empty()));
    per
}

#[test]
fn concurrent_shards_compute_each_instance_once() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let alone = json(
        cycomatch(&d.join("alone"), &d.join("store-alone"), &["--json"])
            .output()
            .unwrap(),
    );
    let store = d.join("shared");
    let plan = planned_per_shard(d, &store, 3);
    let children: Vec<_> = (0..3)
        .map(|i| {
            let shard = format!("{i}/3");
            cycomatch(
                &d.join(format!("s{i}")),
                &store,
                &["--json", "--shard", &shard],
            )
            .spawn()
            .unwrap()
        })
        .collect();
    let shards: Vec<Value> = children
        .into_iter()
        .map(|c| json(c.wait_with_output().unwrap()))
        .collect();
    let labels = computed_labels(&shards);
    assert_eq!(labels.len() as u64, instances(&alone), "{labels:?}");
    assert!(labels.values().all(|&n| n == 1), "{labels:?}");
    for (i, s) in shards.iter().enumerate() {
        let computed = s["computed"].as_array().unwrap();
        assert!(!computed.is_empty(), "a shard got no work");
        // `status --shards 3` said beforehand what each shard would compute.
        assert_eq!(computed.len(), plan[i], "shard {i}/3: {computed:?}");
    }
    let after = json(
        cycomatch(&d.join("after"), &store, &["--json"])
            .output()
            .unwrap(),
    );
    only_the_evaluation(&after);
    assert_eq!(after["evaluation"], alone["evaluation"]);
}

#[test]
fn phases_run_in_order_and_a_phase_too_early_names_the_one_it_needs() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let store = d.join("store");
    let early = cycomatch(d, &store, &["--shard", "1/2", "--phase", "edges"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&early.stderr);
    assert!(!early.status.success());
    assert!(
        err.contains("is not in the cache: run the shapes phase first"),
        "{err}"
    );
    let mut shards = Vec::new();
    for phase in ["shapes", "edges", "collection"] {
        // One phase's shards one after another: within a phase no shard waits for another.
        for i in 0..2 {
            let shard = format!("{i}/2");
            shards.push(json(
                cycomatch(d, &store, &["--json", "--shard", &shard, "--phase", phase])
                    .output()
                    .unwrap(),
            ));
        }
    }
    let labels = computed_labels(&shards);
    assert!(labels.values().all(|&n| n == 1), "{labels:?}");
    let after = json(
        cycomatch(&d.join("after"), &store, &["--json"])
            .output()
            .unwrap(),
    );
    only_the_evaluation(&after);
    assert_eq!(labels.len() as u64, instances(&after));
}
