//! The cache commands on a small real store: ls, show, why (names the changed parameter with
//! old and new value), verify, du, gc; and a corrupted blob is detected, quarantined and
//! recomputed by the next run.

use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

fn cycomatch(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cycomatch"))
        .current_dir(dir)
        .args(args)
        .env_remove("CYCOMATCH_CACHE")
        .output()
        .unwrap()
}

fn json(o: &Output) -> Value {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn cache_commands() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    std::fs::write(d.join("p.toml"), "[collection]\nsynthetic = { shapes = 3, subdivisions = 3 }\n[eigenbasis]\nk = 20\n[refine]\nk = 20\n").unwrap();
    let run = json(&cycomatch(d, &["run", "p.toml", "--json"]));
    assert_eq!(run["stages"]["algorithm1"]["computed"], 6);

    let ls = json(&cycomatch(
        d,
        &["cache", "ls", "--json", "--store", ".cycomatch-cache"],
    ));
    let entries = ls.as_array().unwrap();
    assert_eq!(
        entries.len(),
        3 * 3 + 6 * 2 + 4 + 3,
        "3 shapes x 3 stages + 6 edges x 2 stages + the consistency refinement's 4 stages (cycle \
         basis, cycle weights, solve, point maps) + the evaluation of 3 methods (initial, pairwise, refined)"
    );
    let eigen = entries.iter().find(|e| e["stage"] == "eigenbasis").unwrap();
    let key = eigen["key"].as_str().unwrap();
    let show = json(&cycomatch(d, &["cache", "show", &key[..12], "--json"]));
    assert!(show.to_string().contains("vectors"), "{show}");

    let why = cycomatch(
        d,
        &[
            "cache",
            "why",
            "p.toml",
            "algorithm1",
            "synth_00->synth_01",
            "--set",
            "refine.alpha=0.45",
        ],
    );
    let text = String::from_utf8_lossy(&why.stdout);
    assert!(
        why.status.success()
            && text.contains("refine.alpha")
            && text.contains("0.3")
            && text.contains("0.45"),
        "{text}"
    );
    let why = cycomatch(d, &["cache", "why", "p.toml", "eigenbasis", "synth_02"]);
    assert!(String::from_utf8_lossy(&why.stdout).contains("fresh"));
    let status = json(&cycomatch(
        d,
        &["status", "p.toml", "--json", "--set", "eigenbasis.k=21"],
    ));
    let stale: Vec<&Value> = status
        .as_array()
        .unwrap()
        .iter()
        .filter(|t| t["state"] != "fresh")
        .collect();
    assert!(
        stale
            .iter()
            .any(|t| t["reasons"].to_string().contains("eigenbasis.k")),
        "{status}"
    );
    assert!(
        stale
            .iter()
            .all(|t| t["stage"] != "shot" && t["stage"] != "geodesics"),
        "SHOT and geodesics do not depend on k"
    );

    assert!(cycomatch(d, &["cache", "verify"]).status.success());
    let du = json(&cycomatch(d, &["cache", "du", "--json"]));
    assert!(du["total"].as_u64().unwrap() > 0);
    let gc = json(&cycomatch(d, &["cache", "gc", "--dry-run", "--json"]));
    assert_eq!(
        gc["deleted_entries"].as_array().unwrap().len(),
        0,
        "everything is reachable from the last run: {gc}"
    );

    // Corrupt the header of every eigenbasis output: the next run must notice and recompute.
    let cas = d.join(".cycomatch-cache/cas");
    let mut corrupted = 0;
    for r in show["outputs"].as_array().unwrap() {
        let digest = r["digest"].as_str().unwrap();
        let path = find_blob(&cas, digest).expect("blob on disk");
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[8] ^= 0xff;
        let mut perms = std::fs::metadata(&path).unwrap().permissions();
        #[allow(clippy::permissions_set_readonly_false)]
        perms.set_readonly(false);
        std::fs::set_permissions(&path, perms).unwrap();
        std::fs::write(&path, bytes).unwrap();
        corrupted += 1;
    }
    assert!(corrupted > 0);
    let verify = cycomatch(d, &["cache", "verify"]);
    assert!(!verify.status.success(), "verify reports the corruption");
    let rerun = json(&cycomatch(d, &["run", "p.toml", "--json"]));
    assert_eq!(
        rerun["stages"]["eigenbasis"]["computed"], 1,
        "the corrupted entry is recomputed: {}",
        rerun["stages"]
    );
    assert_eq!(
        rerun["evaluation"], run["evaluation"],
        "with the same results"
    );
}

fn find_blob(dir: &Path, digest: &str) -> Option<std::path::PathBuf> {
    for e in std::fs::read_dir(dir).ok()? {
        let p = e.ok()?.path();
        if p.is_dir() {
            if let Some(f) = find_blob(&p, digest) {
                return Some(f);
            }
        } else if p.file_name()?.to_str()? == digest {
            return Some(p);
        }
    }
    None
}
