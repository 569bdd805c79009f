//! A read-only store can be read: with `CYCOMATCH_CACHE_READ_ONLY=1` (how a test can make a
//! store read-only when it runs as root, whom permissions do not stop) a fully cached `run`
//! and `eval` succeed with the same results and leave every file of the store, and every
//! directory's modification time, exactly as it was; a changed parameter fails naming the
//! missing instances and the flag; with `--cache-overlay` the new entries go to the overlay,
//! and a rerun is a full hit. gc and verify --repair refuse the store with the reason.

use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::SystemTime;

/// `cycomatch ARGS` in `dir`, the store taken from the pipeline file, `env` added.
fn cycomatch(dir: &Path, env: &[(&str, &str)], args: &[&str]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_cycomatch"));
    c.current_dir(dir)
        .args(args)
        .env_remove("CYCOMATCH_CACHE")
        .env_remove("CYCOMATCH_CACHE_READ_ONLY")
        .env_remove("CYCOMATCH_CACHE_OVERLAY");
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().unwrap()
}

fn json(o: &Output) -> Value {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn computed(v: &Value) -> BTreeMap<String, u64> {
    v["stages"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, s)| (k.clone(), s["computed"].as_u64().unwrap()))
        .collect()
}

fn total_computed(v: &Value) -> u64 {
    computed(v).values().sum()
}

/// Every file and directory under `root`: whether a directory, size, modification time, bytes.
type Snapshot = BTreeMap<PathBuf, (bool, u64, SystemTime, Vec<u8>)>;

fn snapshot(root: &Path) -> Snapshot {
    fn walk(root: &Path, dir: &Path, out: &mut Snapshot) {
        let meta = std::fs::metadata(dir).unwrap();
        out.insert(
            dir.strip_prefix(root).unwrap().to_path_buf(),
            (true, 0, meta.modified().unwrap(), Vec::new()),
        );
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            let meta = std::fs::symlink_metadata(&path).unwrap();
            if meta.is_dir() {
                walk(root, &path, out);
            } else {
                out.insert(
                    path.strip_prefix(root).unwrap().to_path_buf(),
                    (
                        false,
                        meta.len(),
                        meta.modified().unwrap(),
                        std::fs::read(&path).unwrap(),
                    ),
                );
            }
        }
    }
    let mut out = Snapshot::new();
    walk(root, root, &mut out);
    out
}

fn without(mut v: Value, key: &str) -> Value {
    v.as_object_mut().unwrap().remove(key);
    v
}

const RO: (&str, &str) = ("CYCOMATCH_CACHE_READ_ONLY", "1");

#[test]
fn a_read_only_store_serves_hits_and_an_overlay_takes_the_misses() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    std::fs::write(
        d.join("p.toml"),
        "[collection]\nsynthetic = { shapes = 3, subdivisions = 3 }\n[eigenbasis]\nk = 20\n[refine]\nk = 20\n",
    )
    .unwrap();
    let base = d.join(".cycomatch-cache");

    // Fill the store normally.
    let run = json(&cycomatch(d, &[], &["run", "p.toml", "--json"]));
    assert_eq!(run["store_access"]["mode"], "read_write");
    assert!(total_computed(&run) > 0);
    let eval = json(&cycomatch(d, &[], &["eval", "p.toml", "--json", "-q"]));
    assert_eq!(total_computed(&eval), 0);
    let before = snapshot(&base);

    // Read-only: every hit served, the same results, nothing written.
    let o = cycomatch(d, &[RO], &["run", "p.toml", "--json"]);
    let ro_run = json(&o);
    assert!(
        stderr(&o).contains("is read-only") && stderr(&o).contains("without leases"),
        "{}",
        stderr(&o)
    );
    assert_eq!(ro_run["store_access"]["mode"], "read_only");
    assert_eq!(ro_run["store_access"]["reason"], "requested");
    assert_eq!(total_computed(&ro_run), 0, "{ro_run}");
    assert_eq!(ro_run["evaluation"], run["evaluation"]);
    let ro_eval = json(&cycomatch(d, &[RO], &["eval", "p.toml", "--json", "-q"]));
    assert_eq!(ro_eval["store_access"]["mode"], "read_only");
    assert_eq!(
        without(ro_eval, "store_access"),
        without(eval, "store_access")
    );
    assert_eq!(snapshot(&base), before, "a read-only run changed the store");

    // A changed parameter without an overlay: an error naming what is missing and the fix.
    let alpha = ["--set", "refine.alpha=0.4"];
    let o = cycomatch(d, &[RO], &["run", "p.toml", "-q", alpha[0], alpha[1]]);
    let err = stderr(&o);
    assert!(!o.status.success());
    for edge in ["synth_00->synth_01", "synth_02->synth_01"] {
        assert!(err.contains(&format!("algorithm1/{edge}")), "{err}");
    }
    assert!(
        err.contains("refine.alpha") && err.contains("--cache-overlay DIR"),
        "{err}"
    );
    assert!(!err.contains("os error"), "{err}");
    assert_eq!(
        snapshot(&base),
        before,
        "a failed read-only run changed the store"
    );

    // With an overlay: the misses are computed into it, the base is untouched.
    let args = ["run", "p.toml", "--json", alpha[0], alpha[1]];
    let o = cycomatch(d, &[RO], &[&args[..], &["--cache-overlay", "ov"]].concat());
    let over = json(&o);
    assert_eq!(over["store_access"]["mode"], "overlay");
    assert_eq!(over["store_access"]["overlay"], "ov");
    let c = computed(&over);
    assert_eq!((c["algorithm1"], c["consistency"]), (6, 1), "{c:?}");
    assert_eq!(
        c["eigenbasis"] + c["geodesics"] + c["shot"] + c["initial_map"],
        0
    );
    assert_eq!(
        snapshot(&base),
        before,
        "an overlay run changed the base store"
    );
    let ls = json(&cycomatch(
        d,
        &[],
        &["cache", "ls", "--json", "--store", "ov"],
    ));
    let mut stages: Vec<&str> = ls
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["stage"].as_str().unwrap())
        .collect();
    stages.sort();
    assert_eq!(
        stages,
        [["algorithm1"; 6].as_slice(), &["consistency"]].concat()
    );

    // A rerun with the overlay (named by the environment this time) is a full hit.
    let again = json(&cycomatch(
        d,
        &[RO, ("CYCOMATCH_CACHE_OVERLAY", "ov")],
        &args,
    ));
    assert_eq!(total_computed(&again), 0, "{again}");
    assert_eq!(again["evaluation"], over["evaluation"]);
    assert_ne!(
        again["evaluation"], run["evaluation"],
        "alpha changed nothing"
    );
    assert_eq!(snapshot(&base), before);

    // Commands that modify a store refuse a read-only one with the reason.
    for args in [&["cache", "gc"][..], &["cache", "verify", "--repair"]] {
        let o = cycomatch(d, &[RO], args);
        let err = stderr(&o);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(
            err.contains("is read-only") && !err.contains("os error") && !err.contains("panick"),
            "{args:?}: {err}"
        );
    }
    let verify = cycomatch(d, &[RO], &["cache", "verify"]);
    assert!(verify.status.success(), "{}", stderr(&verify));
    assert_eq!(snapshot(&base), before);
}

/// `match` on a read-only store that lacks its entries names every missing per-shape entry
/// (both shapes' eigenbases, geodesics and SHOT descriptors), not only the first it met.
#[test]
fn match_on_a_read_only_store_names_every_missing_entry() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let synth = cycomatch(
        d,
        &[],
        &[
            "synth",
            "--shapes",
            "2",
            "--subdivisions",
            "2",
            "--out",
            "s",
        ],
    );
    assert!(synth.status.success(), "{}", stderr(&synth));
    // An empty store: made by a command that opens it writable, then served read-only.
    let base = d.join("store");
    let ls = cycomatch(d, &[("CYCOMATCH_CACHE", "store")], &["cache", "ls"]);
    assert!(ls.status.success(), "{}", stderr(&ls));
    let o = cycomatch(
        d,
        &[RO, ("CYCOMATCH_CACHE", "store")],
        &[
            "match",
            "s/off/synth_00.off",
            "s/off/synth_01.off",
            "--init",
            "shot",
            "--set",
            "eigenbasis.k=20",
            "--set",
            "refine.k=20",
        ],
    );
    let err = stderr(&o);
    assert!(!o.status.success());
    for stage in ["eigenbasis", "geodesics", "shot"] {
        for shape in ["synth_00", "synth_01"] {
            assert!(
                err.contains(&format!("{stage}/{shape}: not in the cache")),
                "{stage}/{shape} not named: {err}"
            );
        }
    }
    assert!(err.contains("lacks 6 stage instances"), "{err}");
    assert!(err.contains("--cache-overlay"), "{err}");
    assert!(base.join("LAYOUT").exists());
}
