//! Action entries: hits and misses, first writer wins, unchanged outputs keep downstream keys,
//! `why`, and the store location override.

mod common;

use std::cell::Cell;
use std::collections::BTreeMap;

use cycomatch_cache::{
    resolve_store_dir, BlobRef, Digest, DirtyReason, GcOptions, KeyDescription, Lookup, MissReason,
    ParamValue, Store,
};

#[derive(serde::Serialize)]
struct Refine {
    alpha: f64,
    iters: u32,
}
#[derive(serde::Serialize)]
struct RefineParams {
    refine: Refine,
    k: u32,
}

fn refine_desc(alpha: f64, version: u32, mesh: Digest) -> KeyDescription {
    let p = RefineParams {
        refine: Refine { alpha, iters: 5 },
        k: 30,
    };
    KeyDescription::from_serialize("refine", version, &p)
        .unwrap()
        .input("mesh", mesh)
}

fn one_output(store: &Store, name: &str, values: &[f64]) -> BTreeMap<String, BlobRef> {
    [(
        name.to_string(),
        store.put_array(values, &[values.len()]).unwrap(),
    )]
    .into()
}

#[test]
fn miss_then_hit_and_first_writer_wins() {
    let dir = common::scratch();
    let store = Store::open(dir.path()).unwrap();
    let d = refine_desc(0.3, 1, Digest::of_bytes(b"mesh"));
    assert!(matches!(
        store.lookup(&d.key()).unwrap(),
        Lookup::Miss(MissReason::NotFound)
    ));
    let first = store
        .put_action(&d, "refine/a", one_output(&store, "x", &[1.0, 2.0]))
        .unwrap();
    let hit = store.lookup(&d.key()).unwrap().hit().unwrap();
    assert_eq!(hit, first);
    // A second writer with (in a nondeterministic stage) other bytes: the first entry is kept.
    let second = store
        .put_action(&d, "refine/a", one_output(&store, "x", &[9.0]))
        .unwrap();
    assert_eq!(second.outputs, first.outputs);
    let again = store.lookup(&d.key()).unwrap().hit().unwrap();
    assert_eq!(
        &store.open_array::<f64>(&again.outputs["x"]).unwrap()[..],
        &[1.0, 2.0]
    );
}

#[test]
fn an_entry_with_a_lost_output_is_replaced_by_the_next_writer() {
    let dir = common::scratch();
    let store = Store::open(dir.path()).unwrap();
    let d = refine_desc(0.3, 1, Digest::of_bytes(b"mesh"));
    let m = store
        .put_action(&d, "refine/a", one_output(&store, "x", &[1.0]))
        .unwrap();
    std::fs::remove_file(store.backend_blob_path(&m.outputs["x"].digest)).unwrap();
    assert!(matches!(
        store.lookup(&d.key()).unwrap(),
        Lookup::Miss(MissReason::OutputMissing { .. })
    ));
    let m2 = store
        .put_action(&d, "refine/a", one_output(&store, "x", &[2.0]))
        .unwrap();
    assert_ne!(m2.outputs, m.outputs);
    let hit = store.lookup(&d.key()).unwrap().hit().unwrap();
    assert_eq!(
        &store.open_array::<f64>(&hit.outputs["x"]).unwrap()[..],
        &[2.0]
    );
}

trait BlobPath {
    fn backend_blob_path(&self, d: &Digest) -> std::path::PathBuf;
}
impl BlobPath for Store {
    fn backend_blob_path(&self, d: &Digest) -> std::path::PathBuf {
        use cycomatch_cache::Backend;
        self.backend().blob_location(d)
    }
}

/// A two-stage pipeline: `smooth` clamps its parameter at 1, so raising it from 2 to 3 changes its
/// key but not its output bytes; `count` downstream must then hit without rerunning.
#[test]
fn recomputed_output_with_same_digest_keeps_downstream_keys() {
    let dir = common::scratch();
    let store = Store::open(dir.path()).unwrap();
    let mesh = Digest::of_bytes(b"the mesh");
    let (smooth_runs, count_runs) = (Cell::new(0), Cell::new(0));
    let run = |strength: f64| {
        let d1 = KeyDescription::new(
            "smooth",
            1,
            [("strength".to_string(), ParamValue::Float(strength))].into(),
        )
        .input("mesh", mesh);
        let m1 = match store.lookup(&d1.key()).unwrap() {
            Lookup::Hit(m) => m,
            Lookup::Miss(_) => {
                smooth_runs.set(smooth_runs.get() + 1);
                let s = strength.min(1.0);
                store
                    .put_action(&d1, "smooth/m", one_output(&store, "field", &[s, 2.0 * s]))
                    .unwrap()
            }
        };
        let field = m1.outputs["field"].digest;
        let d2 = KeyDescription::new("count", 1, Default::default()).input("field", field);
        match store.lookup(&d2.key()).unwrap() {
            Lookup::Hit(m) => m,
            Lookup::Miss(_) => {
                count_runs.set(count_runs.get() + 1);
                let f = store.open_array::<f64>(&m1.outputs["field"]).unwrap();
                let total: f64 = f.iter().sum();
                store
                    .put_action(&d2, "count/m", one_output(&store, "n", &[total]))
                    .unwrap()
            }
        }
    };
    let a = run(2.0);
    assert_eq!((smooth_runs.get(), count_runs.get()), (1, 1));
    let b = run(3.0);
    assert_eq!(
        (smooth_runs.get(), count_runs.get()),
        (2, 1),
        "count must not rerun"
    );
    assert_eq!(a.key, b.key);
    run(0.5);
    assert_eq!(
        (smooth_runs.get(), count_runs.get()),
        (3, 2),
        "changed field reruns count"
    );
}

#[test]
fn why_names_what_changed() {
    let dir = common::scratch();
    let store = Store::open(dir.path()).unwrap();
    let mesh = Digest::of_bytes(b"mesh v1");
    let d = refine_desc(0.3, 1, mesh);
    assert_eq!(
        store.why("refine/a->b", &d).unwrap(),
        vec![DirtyReason::NeverComputed {
            label: "refine/a->b".into()
        }]
    );
    let m = store
        .put_action(&d, "refine/a->b", one_output(&store, "x", &[1.0]))
        .unwrap();
    assert!(
        store.why("refine/a->b", &d).unwrap().is_empty(),
        "up to date"
    );

    let r = store
        .why("refine/a->b", &refine_desc(0.4, 1, mesh))
        .unwrap();
    assert_eq!(
        r,
        vec![DirtyReason::ParamChanged {
            name: "refine.alpha".into(),
            old: ParamValue::Float(0.3),
            new: ParamValue::Float(0.4)
        }]
    );
    assert_eq!(
        r[0].to_string(),
        "parameter `refine.alpha` changed 0.3 → 0.4"
    );
    assert_eq!(
        store
            .why("refine/a->b", &refine_desc(0.3, 2, mesh))
            .unwrap(),
        vec![DirtyReason::VersionChanged { old: 1, new: 2 }]
    );
    let mesh2 = Digest::of_bytes(b"mesh v2");
    assert_eq!(
        store
            .why("refine/a->b", &refine_desc(0.3, 1, mesh2))
            .unwrap(),
        vec![DirtyReason::InputChanged {
            name: "mesh".into(),
            old: mesh,
            new: mesh2
        }]
    );
    let json = printed(
        &store
            .why("refine/a->b", &refine_desc(0.3, 1, mesh2))
            .unwrap(),
    );
    assert!(json.contains("input `mesh` changed"), "{json}");

    // Same key, output lost.
    std::fs::remove_file(store.backend_blob_path(&m.outputs["x"].digest)).unwrap();
    assert_eq!(
        store.why("refine/a->b", &d).unwrap(),
        vec![DirtyReason::OutputMissing {
            output: "x".into(),
            digest: m.outputs["x"].digest
        }]
    );
    // Same key, entry collected by gc (nothing roots it once this process's leases are released).
    store.release_leases().unwrap();
    store.gc(GcOptions::default()).unwrap();
    assert_eq!(
        store.why("refine/a->b", &d).unwrap(),
        vec![DirtyReason::EntryMissing { key: d.key() }]
    );
}

fn printed(r: &[DirtyReason]) -> String {
    r.iter()
        .map(|x| x.to_string())
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn store_dir_env_override() {
    // The only test that touches the variable, so no other test sees it change.
    let default = std::path::Path::new("/pipelines/x/.cycomatch-cache");
    std::env::remove_var(cycomatch_cache::STORE_ENV);
    assert_eq!(resolve_store_dir(default), default);
    std::env::set_var(cycomatch_cache::STORE_ENV, "/elsewhere/cache");
    assert_eq!(
        resolve_store_dir(default),
        std::path::Path::new("/elsewhere/cache")
    );
    std::env::set_var(cycomatch_cache::STORE_ENV, "");
    assert_eq!(resolve_store_dir(default), default);
    std::env::remove_var(cycomatch_cache::STORE_ENV);
}

#[test]
fn compute_time_is_recorded_and_survives_reopening() {
    let dir = common::scratch();
    let d = refine_desc(0.3, 1, Digest::of_bytes(b"mesh"));
    {
        let store = Store::open(dir.path()).unwrap();
        let m = store
            .put_action_timed(&d, "refine/a", one_output(&store, "x", &[1.0]), Some(2.25))
            .unwrap();
        assert_eq!(m.compute_seconds, Some(2.25));
        let untimed = refine_desc(0.4, 1, Digest::of_bytes(b"mesh"));
        let u = store
            .put_action(&untimed, "refine/b", one_output(&store, "x", &[2.0]))
            .unwrap();
        assert_eq!(u.compute_seconds, None);
    }
    let store = Store::open(dir.path()).unwrap();
    let hit = store.lookup(&d.key()).unwrap().hit().unwrap();
    assert_eq!(hit.compute_seconds, Some(2.25));
    assert_eq!(
        store.show(&d.key().to_hex()).unwrap().compute_seconds,
        Some(2.25)
    );
}
