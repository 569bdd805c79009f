//! No corrupt blob is used (issue 17, part 1): for every kind of blob the pipeline stores, one
//! byte flipped inside its data is found by `run`, `eval`, `export` and `report` before its bytes
//! are read, the entry recomputed, the repair reported (stderr, and `repaired` in `--json`), and
//! the results are those of a clean run. Blobs are hashed on first use, not when a hit is
//! opened: a command reads a blob when a stage that misses reads it as an input (here made to
//! miss by forgetting that entry, as a changed parameter would), when it writes or evaluates
//! maps, or when it decodes a small value; a blob nothing reads is not hashed, and its damage
//! changes nothing. With full verification turned off the same flips change the results (so
//! these comparisons can fail), except that a point map naming a vertex the target lacks is
//! still caught by the range check on open.
//!
//! One small synthetic collection (4 shapes, 12 edges) with every stage on: both initial maps
//! (two Algorithm 1 runs per edge and the choice between them), both refiners, both collection
//! stages. The clean store is made once and copied per test.

mod common;

use common::{read_maps, total_computed};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

const ARGS: &[&str] = &[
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
    "descriptor_fit.descriptor_k=40",
    "--set",
    "pairwise.init=fit_and_shot",
    "--set",
    "pairwise.refiners=[\"algorithm1\",\"zoomout\"]",
    "--set",
    "consistent_zoomout.enabled=true",
    "--set",
    "consistent_zoomout.k_init=10",
    "--set",
    "consistent_zoomout.k_final=30",
    "--set",
    "consistent_zoomout.step=5",
];

/// Who reads a kind of blob.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Readers {
    /// Every command (`run`, `eval`, `export`, `report`), once the entry `Kind::forget` names
    /// (a stage reading it on its miss path) is forgotten, or directly.
    All,
    /// Only `export --what fmaps` (a functional map no stage reads on a miss).
    Export,
    /// Nothing (a stage's summary, kept for `cache show`).
    Nobody,
}

/// One kind of blob: the entry (label; lacking output `without`) and output holding it, who
/// reads it, and the entry whose recomputation reads it (forgotten before the command).
struct Kind {
    label: &'static str,
    output: &'static str,
    without: Option<&'static str>,
    readers: Readers,
    forget: Option<&'static str>,
}

const fn kind(
    label: &'static str,
    output: &'static str,
    readers: Readers,
    forget: Option<&'static str>,
) -> Kind {
    Kind {
        label,
        output,
        without: None,
        readers,
        forget,
    }
}

/// One of each kind of blob the pipeline stores. The two initial maps of an edge share a
/// label; the SHOT one has no `fmap`, and only its own Algorithm 1 run reads it.
const KINDS: &[Kind] = &[
    kind(
        "eigenbasis/synth_01",
        "values",
        Readers::All,
        Some(ZOOMOUT_01_02),
    ),
    kind(
        "eigenbasis/synth_01",
        "vectors",
        Readers::All,
        Some(ZOOMOUT_01_02),
    ),
    kind(
        "eigenbasis/synth_01",
        "mass",
        Readers::All,
        Some(ZOOMOUT_01_02),
    ),
    kind(
        "geodesics/synth_02",
        "distances",
        Readers::All,
        Some(ALGORITHM1_01_02),
    ),
    kind(
        "geodesics/synth_02",
        "diameter",
        Readers::All,
        Some(ALGORITHM1_01_02),
    ),
    kind(
        "shot/synth_03",
        "descriptors",
        Readers::All,
        Some("initial_map/synth_03->synth_00"),
    ),
    Kind {
        label: "initial_map/synth_00->synth_01",
        output: "map",
        without: Some("fmap"),
        readers: Readers::All,
        forget: Some("algorithm1/synth_00->synth_01 (shot)"),
    },
    kind(
        "initial_map/synth_00->synth_01",
        "fmap",
        Readers::Export,
        None,
    ),
    // An Algorithm 1 map may be the start `start_selection` did not keep: the choice reads both.
    kind(ALGORITHM1_01_02, "map", Readers::All, Some(SELECTION_01_02)),
    kind(
        ALGORITHM1_01_02,
        "fmap",
        Readers::All,
        Some(SELECTION_01_02),
    ),
    kind(ALGORITHM1_01_02, "iterations", Readers::All, None),
    // The choice between the two refinements: its `map`, `fmap` and `iterations` are the kept
    // refinement's own blobs (content-addressed, shared), so its own kind is the choice.
    kind(SELECTION_01_02, "start", Readers::All, None),
    kind(ZOOMOUT_23, "map", Readers::All, Some("evaluation/zoomout")),
    kind(ZOOMOUT_23, "fmap", Readers::Export, None),
    // The consistency refinement's four entries: the basis, the cycle set and the solve's
    // report are decoded (so verified) whenever their entries are opened; the refined
    // functional maps are the same blobs in the solve's entry and the point maps'
    // (content-addressed).
    kind("cycle_basis/collection", "basis", Readers::All, None),
    kind("cycle_weights/collection", "cycles", Readers::All, None),
    kind("consistency/collection", "solve", Readers::All, None),
    kind(
        "consistent_pointmaps/collection",
        "map/3",
        Readers::All,
        Some("evaluation/refined"),
    ),
    kind(
        "consistent_pointmaps/collection",
        "fmap/3",
        Readers::Export,
        None,
    ),
    kind(
        "consistent_pointmaps/collection",
        "summary",
        Readers::Nobody,
        None,
    ),
    kind(
        "consistent_zoomout/collection",
        "map/5",
        Readers::All,
        Some("evaluation/consistent_zoomout"),
    ),
    kind(
        "consistent_zoomout/collection",
        "fmap/5",
        Readers::Export,
        None,
    ),
    kind(
        "consistent_zoomout/collection",
        "summary",
        Readers::Nobody,
        None,
    ),
];

const ZOOMOUT_01_02: &str = "zoomout/synth_01->synth_02";
const ZOOMOUT_23: &str = "zoomout/synth_02->synth_03";
const ALGORITHM1_01_02: &str = "algorithm1/synth_01->synth_02";
const SELECTION_01_02: &str = "start_selection/synth_01->synth_02";

/// The methods the pipeline evaluates.
const METHODS: u64 = 5;

/// `cycomatch ARGS` on the store `store`, in `cwd`; full verification unless `verify` is false.
fn cycomatch(store: &Path, cwd: &Path, args: &[&str], verify: bool) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_cycomatch"));
    c.current_dir(cwd).args(args).env("CYCOMATCH_CACHE", store);
    if verify {
        c.env_remove("CYCOMATCH_VERIFY_BLOBS");
    } else {
        c.env("CYCOMATCH_VERIFY_BLOBS", "0");
    }
    let out = c.output().unwrap();
    assert!(
        out.status.success(),
        "cycomatch {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn with_args<'a>(head: &[&'a str], tail: &[&'a str]) -> Vec<&'a str> {
    head.iter().chain(ARGS).chain(tail).copied().collect()
}

fn json(o: &Output) -> Value {
    serde_json::from_slice(&o.stdout).unwrap()
}

/// An eval document without what differs between invocations by design.
fn eval_results(mut v: Value) -> Value {
    for k in ["stages", "repaired", "output", "verified"] {
        v.as_object_mut().unwrap().remove(k);
    }
    v
}

/// Every file under `dir` (relative path, bytes), sorted.
fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().display().to_string();
                out.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

/// A clean store and what a clean run, eval and export give on it.
struct Clean {
    _dir: tempfile::TempDir,
    store: PathBuf,
    run: Value,
    maps: Vec<(String, Vec<u8>)>,
    eval: Value,
    export: Vec<(String, Vec<u8>)>,
}

fn clean() -> &'static Clean {
    static CLEAN: OnceLock<Clean> = OnceLock::new();
    CLEAN.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let store = d.join("store");
        let out = d.join("out");
        let out_set = format!("export.dir={}", out.display());
        let run = json(&cycomatch(
            &store,
            d,
            &with_args(&["run", "--json"], &["--set", &out_set]),
            true,
        ));
        assert_eq!(
            total_computed(&run),
            // per shape 3; per edge 2 initial maps, 2 Algorithm 1 runs, the choice, ZoomOut;
            // the collection stages (the cycle basis, its weights, the solve and its point maps;
            // Consistent ZoomOut); the evaluation of each method
            4 * 3 + 12 * 6 + 5 + METHODS,
            "{}",
            run["stages"]
        );
        let maps = read_maps(&out.join("maps"));
        let ev = d.join("eval");
        let eval = json(&cycomatch(
            &store,
            d,
            &with_args(
                &["eval", "--json", "--quiet", "--out", ev.to_str().unwrap()],
                &[],
            ),
            true,
        ));
        let ex = d.join("export");
        cycomatch(
            &store,
            d,
            &with_args(
                &[
                    "export",
                    "--quiet",
                    "--what",
                    "maps,fmaps",
                    "--out",
                    ex.to_str().unwrap(),
                ],
                &[],
            ),
            true,
        );
        let export = files(&ex);
        assert!(export.len() > 5 * 12, "{} files", export.len());
        Clean {
            _dir: dir,
            store,
            run,
            maps,
            eval: eval_results(eval),
            export,
        }
    })
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), &target).unwrap();
        }
    }
}

/// A private copy of the clean store (and a working folder beside it).
fn copy_of_clean() -> (tempfile::TempDir, PathBuf) {
    let c = clean();
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    copy_dir(&c.store, &store);
    (dir, store)
}

/// The blob of output `output` of the entry labelled `label` (lacking output `without`):
/// its digest, dtype (None for opaque bytes) and size.
fn find_blob(
    store: &Path,
    label: &str,
    output: &str,
    without: Option<&str>,
) -> (String, Option<String>, u64) {
    let ls = json(&cycomatch(store, store, &["cache", "ls", "--json"], true));
    for e in ls
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["label"] == label)
    {
        let show = json(&cycomatch(
            store,
            store,
            &["cache", "show", e["key"].as_str().unwrap(), "--json"],
            true,
        ));
        let outputs = show["outputs"].as_array().unwrap();
        if without.is_some_and(|w| outputs.iter().any(|o| o["name"] == w)) {
            continue;
        }
        if let Some(o) = outputs.iter().find(|o| o["name"] == output) {
            return (
                o["digest"].as_str().unwrap().to_string(),
                o["dtype"].as_str().map(str::to_string),
                o["size"].as_u64().unwrap(),
            );
        }
    }
    panic!("no entry {label} with output {output}");
}

fn blob_path(store: &Path, digest: &str) -> PathBuf {
    store
        .join("cas/blake3")
        .join(&digest[0..2])
        .join(&digest[2..4])
        .join(digest)
}

/// XOR `mask` into byte `at` of a committed (read-only) blob, as a disk fault would.
fn flip(path: &Path, at: usize, mask: u8) {
    use std::os::unix::fs::PermissionsExt;
    let mut bytes = std::fs::read(path).unwrap();
    bytes[at] ^= mask;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o644)).unwrap();
    std::fs::write(path, &bytes).unwrap();
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o444)).unwrap();
}

/// Flip the lowest bit of the middle element's least significant byte (inside the data, past
/// the 64-byte array header), or of the middle byte of an opaque blob. Returns the blob's digest.
fn flip_data(store: &Path, kind: &Kind) -> String {
    let (digest, dtype, size) = find_blob(store, kind.label, kind.output, kind.without);
    let at = match dtype.as_deref() {
        Some(t) => {
            let elem = if t == "f64" || t == "i64" { 8 } else { 4 };
            let n = (size as usize - 64) / elem;
            64 + (n / 2) * elem
        }
        None => size as usize / 2,
    };
    flip(&blob_path(store, &digest), at, 0x01);
    digest
}

/// Deletes the manifests of every entry labelled `label` (as if it had never been computed):
/// the next command computes it, reading its inputs. Returns how many there were.
fn forget(store: &Path, label: &str) -> u64 {
    let ls = json(&cycomatch(store, store, &["cache", "ls", "--json"], true));
    let mut n = 0;
    for e in ls
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["label"] == label)
    {
        let key = e["key"].as_str().unwrap();
        std::fs::remove_file(store.join("ac").join(&key[0..2]).join(key)).unwrap();
        n += 1;
    }
    assert!(n > 0, "no entry labelled {label}");
    n
}

/// Damages `kind`'s blob and forgets the entry that reads it on a miss (when the command at
/// hand runs that stage: `export` evaluates nothing). Returns how many entries the command
/// will compute: the damaged one and the forgotten ones.
fn damage(store: &Path, kind: &Kind, evaluates: bool) -> u64 {
    flip_data(store, kind);
    1 + match kind.forget {
        Some(label) if evaluates || !label.starts_with("evaluation/") => forget(store, label),
        _ => 0,
    }
}

/// The command reported the repair of `kind` on stderr, and in `json` (with `computed`
/// entries computed) when given.
fn assert_repaired(kind: &Kind, out: &Output, json: Option<(&Value, u64)>) {
    let (label, output) = (kind.label, kind.output);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(&format!("repaired {label}, output \"{output}\"")),
        "{label} {output}: no repair on stderr: {stderr}"
    );
    if let Some((v, computed)) = json {
        let repaired = v["repaired"].as_array().unwrap();
        assert!(
            repaired
                .iter()
                .any(|r| r["label"] == *label && r["output"] == *output),
            "{label} {output}: not in repaired: {repaired:?}"
        );
        assert_eq!(repaired.len(), 1, "{repaired:?}");
        // Only the damaged entry (and the forgotten reader) recomputes: the same bytes come
        // back, so every entry computed from it stays a hit.
        assert_eq!(
            total_computed(v),
            computed,
            "{label} {output}: {}",
            v["stages"]
        );
    }
}

fn read_by_all() -> impl Iterator<Item = &'static Kind> {
    KINDS.iter().filter(|k| k.readers == Readers::All)
}

#[test]
fn run_repairs_every_kind_of_blob_it_reads() {
    let c = clean();
    let (dir, store) = copy_of_clean();
    let out = dir.path().join("out");
    let out_set = format!("export.dir={}", out.display());
    for kind in read_by_all() {
        let computed = damage(&store, kind, true);
        let o = cycomatch(
            &store,
            dir.path(),
            &with_args(&["run", "--json"], &["--set", &out_set]),
            true,
        );
        let v = json(&o);
        assert_repaired(kind, &o, Some((&v, computed)));
        assert_eq!(v["evaluation"], c.run["evaluation"], "{}", kind.label);
        assert_eq!(read_maps(&out.join("maps")), c.maps, "{}", kind.label);
    }
    // The store is whole again: a further run computes nothing and repairs nothing.
    let v = json(&cycomatch(
        &store,
        dir.path(),
        &with_args(&["run", "--json"], &["--set", &out_set]),
        true,
    ));
    assert_eq!(total_computed(&v), 0, "{}", v["stages"]);
    assert_eq!(v["repaired"], serde_json::json!([]));
    assert!(
        v["verified"]["bytes"].as_u64().unwrap() > 0,
        "{}",
        v["verified"]
    );
}

#[test]
fn eval_repairs_every_kind_of_blob_it_reads() {
    let c = clean();
    let (dir, store) = copy_of_clean();
    let ev = dir.path().join("eval");
    for kind in read_by_all() {
        let computed = damage(&store, kind, true);
        let o = cycomatch(
            &store,
            dir.path(),
            &with_args(
                &["eval", "--json", "--quiet", "--out", ev.to_str().unwrap()],
                &[],
            ),
            true,
        );
        let v = json(&o);
        assert_repaired(kind, &o, Some((&v, computed)));
        assert_eq!(eval_results(v), c.eval, "{}", kind.label);
    }
}

fn export(store: &Path, cwd: &Path, to: &Path, verify: bool) -> Output {
    cycomatch(
        store,
        cwd,
        &with_args(
            &[
                "export",
                "--quiet",
                "--what",
                "maps,fmaps",
                "--out",
                to.to_str().unwrap(),
            ],
            &[],
        ),
        verify,
    )
}

#[test]
fn export_repairs_every_kind_of_blob_it_reads() {
    let c = clean();
    let (dir, store) = copy_of_clean();
    for (k, kind) in KINDS
        .iter()
        .filter(|k| k.readers != Readers::Nobody)
        .enumerate()
    {
        damage(&store, kind, false);
        let ex = dir.path().join(format!("export{k}"));
        let o = export(&store, dir.path(), &ex, true);
        assert_repaired(kind, &o, None);
        assert!(files(&ex) == c.export, "{}: the export differs", kind.label);
    }
}

/// The report's HTML carries the time and the cache counts, so it is compared through what it
/// is made of: after each repairing report, a run is a full hit giving the clean results.
#[test]
fn report_repairs_every_kind_of_blob_it_reads() {
    let c = clean();
    let (dir, store) = copy_of_clean();
    let html = dir.path().join("report.html");
    let out_set = format!("export.dir={}", dir.path().join("out").display());
    for kind in read_by_all() {
        damage(&store, kind, true);
        let o = cycomatch(
            &store,
            dir.path(),
            &with_args(&["report", "--quiet", "-o", html.to_str().unwrap()], &[]),
            true,
        );
        assert_repaired(kind, &o, None);
        assert!(std::fs::metadata(&html).unwrap().len() > 10_000);
        let v = json(&cycomatch(
            &store,
            dir.path(),
            &with_args(&["run", "--json"], &["--set", &out_set]),
            true,
        ));
        assert_eq!(total_computed(&v), 0, "{}: {}", kind.label, v["stages"]);
        assert_eq!(v["evaluation"], c.run["evaluation"], "{}", kind.label);
    }
}

/// A damaged blob that nothing reads (a summary; a functional map only `export --what fmaps`
/// writes) is not hashed by `run`, `eval` or `report`, and changes none of their results; the
/// export that reads them finds every one.
#[test]
fn damage_nothing_reads_changes_no_result() {
    let c = clean();
    let (dir, store) = copy_of_clean();
    let unread: Vec<&Kind> = KINDS.iter().filter(|k| k.readers != Readers::All).collect();
    for kind in &unread {
        flip_data(&store, kind);
    }
    let out = dir.path().join("out");
    let out_set = format!("export.dir={}", out.display());
    let v = json(&cycomatch(
        &store,
        dir.path(),
        &with_args(&["run", "--json"], &["--set", &out_set]),
        true,
    ));
    assert_eq!(v["repaired"], serde_json::json!([]));
    assert_eq!(total_computed(&v), 0, "{}", v["stages"]);
    assert_eq!(v["verified"]["corrupt"], 0);
    assert_eq!(v["evaluation"], c.run["evaluation"]);
    assert_eq!(read_maps(&out.join("maps")), c.maps);
    let ev = dir.path().join("eval");
    let v = json(&cycomatch(
        &store,
        dir.path(),
        &with_args(
            &["eval", "--json", "--quiet", "--out", ev.to_str().unwrap()],
            &[],
        ),
        true,
    ));
    assert_eq!(v["repaired"], serde_json::json!([]));
    assert_eq!(eval_results(v), c.eval);
    let html = dir.path().join("report.html");
    let o = cycomatch(
        &store,
        dir.path(),
        &with_args(&["report", "--quiet", "-o", html.to_str().unwrap()], &[]),
        true,
    );
    assert!(!String::from_utf8_lossy(&o.stderr).contains("repaired"));
    // The export reads the functional maps: each damaged one is found and recomputed.
    let ex = dir.path().join("export");
    let o = export(&store, dir.path(), &ex, true);
    for kind in unread.iter().filter(|k| k.readers == Readers::Export) {
        assert_repaired(kind, &o, None);
    }
    assert!(files(&ex) == c.export, "the export differs");
}

/// A no-op run and a warm eval read no geodesic matrix: what they hash (the maps they write,
/// the small values they decode) is far less than those matrices.
#[test]
fn warm_commands_hash_only_the_small_blobs_they_read() {
    let c = clean();
    let (dir, store) = copy_of_clean();
    let geodesic_bytes: u64 = (0..4)
        .map(|i| find_blob(&store, &format!("geodesics/synth_0{i}"), "distances", None).2)
        .sum();
    let out_set = format!("export.dir={}", dir.path().join("out").display());
    let run = json(&cycomatch(
        &store,
        dir.path(),
        &with_args(&["run", "--json"], &["--set", &out_set]),
        true,
    ));
    assert_eq!(total_computed(&run), 0);
    let ev = dir.path().join("eval");
    let eval = json(&cycomatch(
        &store,
        dir.path(),
        &with_args(
            &["eval", "--json", "--quiet", "--out", ev.to_str().unwrap()],
            &[],
        ),
        true,
    ));
    assert_eq!(eval_results(eval.clone()), c.eval);
    for (what, v) in [("run", &run), ("eval", &eval)] {
        let bytes = v["verified"]["bytes"].as_u64().unwrap();
        assert!(
            v["verified"]["blobs"].as_u64().unwrap() > 0,
            "{what}: {}",
            v["verified"]
        );
        assert!(
            bytes < geodesic_bytes,
            "{what} hashed {bytes} bytes; the geodesic matrices are {geodesic_bytes}"
        );
    }
}

/// Without full verification a flipped low bit is served: the results change. (This is what
/// the tests above would see if the hash were not checked.) A point map pointing past the
/// target is still caught, by the range check, in `run` and in `export`.
#[test]
fn without_verification_flips_change_results_but_index_ranges_are_still_checked() {
    let c = clean();
    let (dir, store) = copy_of_clean();
    let out = dir.path().join("out");
    let out_set = format!("export.dir={}", out.display());
    let run = |verify: bool| {
        let o = cycomatch(
            &store,
            dir.path(),
            &with_args(&["run", "--json"], &["--set", &out_set]),
            verify,
        );
        (json(&o), o)
    };
    let kind_of = |label: &str, output: &str| {
        KINDS
            .iter()
            .find(|k| k.label == label && k.output == output)
            .unwrap()
    };
    // An in-range point-map change: served silently. The point map is a refined (collection)
    // map, which is always exported; an Algorithm 1 map may be the start that
    // `start_selection` did not keep.
    let served = kind_of("consistent_pointmaps/collection", "map/3");
    flip_data(&store, served);
    let (v, _) = run(false);
    assert_eq!(v["repaired"], serde_json::json!([]));
    assert_eq!(total_computed(&v), 0);
    assert_ne!(
        read_maps(&out.join("maps")),
        c.maps,
        "the flipped map is served"
    );
    // Verification on again finds and repairs it (the run writes the maps, so reads them).
    let (v, o) = run(true);
    assert_repaired(served, &o, Some((&v, 1)));
    assert_eq!(read_maps(&out.join("maps")), c.maps);

    // A changed diameter, read by an evaluation that recomputes: served, and the wrong figures
    // are stored under the evaluation's key (that is what turning verification off risks).
    let diameter = kind_of("geodesics/synth_02", "diameter");
    flip_data(&store, diameter);
    forget(&store, "evaluation/pairwise");
    let (v, _) = run(false);
    assert_ne!(
        v["evaluation"], c.run["evaluation"],
        "the flipped diameter is served"
    );
    // With verification, the evaluation that recomputes checks the diameter first.
    forget(&store, "evaluation/pairwise");
    let (v, o) = run(true);
    assert_repaired(diameter, &o, Some((&v, 2)));
    assert_eq!(v["evaluation"], c.run["evaluation"]);

    // A vertex index past the target (the high byte of the middle entry): the range check
    // quarantines it and the stage recomputes, even without the hash.
    let algorithm1_map = kind_of(ALGORITHM1_01_02, "map");
    for command in ["run", "export"] {
        let (digest, _, size) = find_blob(&store, algorithm1_map.label, "map", None);
        let n = (size as usize - 64) / 4;
        flip(&blob_path(&store, &digest), 64 + (n / 2) * 4 + 2, 0x40);
        if command == "run" {
            let (v, o) = run(false);
            assert_repaired(algorithm1_map, &o, Some((&v, 1)));
            let problem = v["repaired"][0]["problem"].as_str().unwrap();
            assert!(problem.contains("but the target has"), "{problem}");
            assert_eq!(v["evaluation"], c.run["evaluation"]);
            assert_eq!(read_maps(&out.join("maps")), c.maps);
        } else {
            let ex = dir.path().join("export");
            let o = export(&store, dir.path(), &ex, false);
            assert_repaired(algorithm1_map, &o, None);
            assert!(files(&ex) == c.export, "the export differs");
        }
    }
}
