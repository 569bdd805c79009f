//! gc keeps exactly what runs, pins and live leases reach; honours age and size limits;
//! `dry_run` plans without deleting; stale temporary files and dead leases go.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::path::Path;
use std::time::{Duration, SystemTime};

use cycomatch_cache::{
    ActionKey, Backend, BlobRef, Digest, GcOptions, KeyDescription, Manifest, Namespace,
    ParamValue, Store,
};

fn entry(store: &Store, name: &str, blobs: &[&[f32]]) -> Manifest {
    let d = KeyDescription::new(
        "s",
        1,
        [("n".to_string(), ParamValue::Str(name.into()))].into(),
    );
    let outputs: BTreeMap<String, BlobRef> = blobs
        .iter()
        .enumerate()
        .map(|(i, b)| (format!("o{i}"), store.put_array(b, &[b.len()]).unwrap()))
        .collect();
    store.put_action(&d, &format!("s/{name}"), outputs).unwrap()
}

fn blobs_on_disk(store: &Store) -> BTreeSet<Digest> {
    store
        .backend()
        .list_blobs()
        .unwrap()
        .iter()
        .map(|i| Digest::from_hex(&i.name).unwrap())
        .collect()
}

fn keys(store: &Store) -> BTreeSet<ActionKey> {
    store.list().unwrap().into_iter().map(|e| e.key).collect()
}

fn outputs_of(ms: &[&Manifest]) -> BTreeSet<Digest> {
    ms.iter()
        .flat_map(|m| m.outputs.values().map(|r| r.digest))
        .collect()
}

fn set_last_use(store: &Store, key: &ActionKey, ago: Duration) {
    let path = store
        .backend()
        .record_location(Namespace::Action, &key.to_hex());
    File::open(path)
        .unwrap()
        .set_modified(SystemTime::now() - ago)
        .unwrap();
}

fn fake_dead_lease(dir: &Path, host: &str, keys: &[ActionKey]) -> String {
    let pid = common::dead_pid();
    let id = format!("{host}-{pid}-0-0.lease");
    let mut text = format!("cycomatch-lease 1 host={host} pid={pid} start=0\n");
    for k in keys {
        text.push_str(&format!("a {}\n", k.to_hex()));
    }
    std::fs::write(dir.join("leases").join(&id), text).unwrap();
    id
}

#[test]
fn keeps_exactly_runs_pins_and_live_leases() {
    let dir = common::scratch();
    let shared: Vec<f32> = vec![1.0; 1000];
    let (a, b, c, d, e);
    {
        let w = Store::open(dir.path()).unwrap();
        a = entry(&w, "a", &[&shared, &[2.0; 10]]);
        b = entry(&w, "b", &[&[3.0; 10]]);
        c = entry(&w, "c", &[&[4.0; 10]]);
        d = entry(&w, "d", &[&shared, &[5.0; 10]]); // shares a blob with a
        e = entry(&w, "e", &[&[6.0; 10]]);
        w.record_run("pipeline-1", &[a.key]).unwrap();
        w.pin("keep-b", &[b.key]).unwrap();
        // A pin of a run that is later replaced: it survives the replacement.
        w.record_run("pipeline-2", &[e.key]).unwrap();
    } // the writer's leases are released here
    let holder = Store::open(dir.path()).unwrap();
    assert!(holder.lookup(&c.key).unwrap().hit().is_some()); // live lease on c
    let host = common::lease_host(dir.path());
    let dead_lease = fake_dead_lease(dir.path(), &host, &[d.key]);
    let stale_tmp = format!("{}-{host}-0-0.tmp", common::dead_pid());
    std::fs::write(dir.path().join("tmp").join(&stale_tmp), b"half a blob").unwrap();
    let live_tmp = format!("{}-{host}-1-1.tmp", std::process::id());
    std::fs::write(dir.path().join("tmp").join(&live_tmp), b"being written").unwrap();
    let gc = Store::open(dir.path()).unwrap();
    gc.record_run("pipeline-2", &[]).unwrap(); // pipeline-2's latest run no longer needs e

    let before_blobs = blobs_on_disk(&gc);
    let plan = gc
        .gc(GcOptions {
            dry_run: true,
            ..Default::default()
        })
        .unwrap();
    let planned: BTreeSet<String> = plan.deleted_entries.iter().map(|x| x.key.clone()).collect();
    assert_eq!(planned, BTreeSet::from([d.key.to_hex(), e.key.to_hex()]));
    assert_eq!(keys(&gc).len(), 5, "dry run deleted entries");
    assert_eq!(blobs_on_disk(&gc), before_blobs, "dry run deleted blobs");
    assert!(dir.path().join("tmp").join(&stale_tmp).exists());
    assert_eq!(plan.deleted_temp, vec![stale_tmp.clone()]);
    assert_eq!(plan.deleted_leases, vec![dead_lease.clone()]);

    let done = gc.gc(GcOptions::default()).unwrap();
    assert_eq!(done.deleted_blobs, plan.deleted_blobs);
    assert_eq!(done.bytes_freed, plan.bytes_freed);
    assert!(done.bytes_freed > 0);
    assert_eq!(keys(&gc), BTreeSet::from([a.key, b.key, c.key]));
    assert_eq!(
        blobs_on_disk(&gc),
        outputs_of(&[&a, &b, &c]),
        "exactly the reachable blobs"
    );
    assert!(!dir.path().join("tmp").join(&stale_tmp).exists());
    assert!(
        dir.path().join("tmp").join(&live_tmp).exists(),
        "a live writer's temp file was deleted"
    );
    assert!(!dir.path().join("leases").join(&dead_lease).exists());
    for m in [&a, &b, &c] {
        assert!(gc.lookup(&m.key).unwrap().hit().is_some());
    }
    assert!(gc.verify(false).unwrap().is_clean());

    // Once the holder lets go, c is unreachable too.
    drop(holder);
    gc.release_leases().unwrap();
    let done = gc.gc(GcOptions::default()).unwrap();
    assert_eq!(done.deleted_entries.len(), 1);
    assert_eq!(keys(&gc), BTreeSet::from([a.key, b.key]));
    assert!(gc.unpin("keep-b").unwrap());
    gc.gc(GcOptions::default()).unwrap();
    assert_eq!(keys(&gc), BTreeSet::from([a.key]));
    assert_eq!(blobs_on_disk(&gc), outputs_of(&[&a]));
}

#[test]
fn age_limit_evicts_old_run_entries_but_not_pins() {
    let dir = common::scratch();
    let (old, fresh, pinned_old);
    {
        let w = Store::open(dir.path()).unwrap();
        old = entry(&w, "old", &[&[1.0; 10]]);
        fresh = entry(&w, "fresh", &[&[2.0; 10]]);
        pinned_old = entry(&w, "pinned", &[&[3.0; 10]]);
        w.record_run("p", &[old.key, fresh.key, pinned_old.key])
            .unwrap();
        w.pin_last_run("p", "release-1").unwrap();
        w.pin("just-one", &[pinned_old.key]).unwrap();
        w.unpin("release-1").unwrap();
        let day = Duration::from_secs(86400);
        set_last_use(&w, &old.key, 10 * day);
        set_last_use(&w, &pinned_old.key, 10 * day);
        set_last_use(&w, &fresh.key, day / 2);
    }
    let gc = Store::open(dir.path()).unwrap();
    let r = gc
        .gc(GcOptions {
            max_age: Some(Duration::from_secs(86400)),
            ..Default::default()
        })
        .unwrap();
    assert_eq!(r.deleted_entries.len(), 1);
    assert_eq!(r.deleted_entries[0].key, old.key.to_hex());
    assert_eq!(r.deleted_entries[0].why, "max_age");
    assert_eq!(keys(&gc), BTreeSet::from([fresh.key, pinned_old.key]));
    assert_eq!(blobs_on_disk(&gc), outputs_of(&[&fresh, &pinned_old]));
    // A hit refreshes the last use: nothing more goes.
    set_last_use(&gc, &fresh.key, Duration::from_secs(3 * 86400));
    assert!(gc.lookup(&fresh.key).unwrap().hit().is_some());
    gc.release_leases().unwrap();
    let r = gc
        .gc(GcOptions {
            max_age: Some(Duration::from_secs(86400)),
            ..Default::default()
        })
        .unwrap();
    assert!(r.deleted_entries.is_empty(), "{:?}", r.deleted_entries);
}

#[test]
fn size_limit_evicts_least_recently_used_first() {
    let dir = common::scratch();
    let n = 25_000; // 100 064-byte blobs
    let ms: Vec<Manifest>;
    let pinned;
    {
        let w = Store::open(dir.path()).unwrap();
        ms = (0..4)
            .map(|i| entry(&w, &format!("r{i}"), &[&vec![i as f32; n]]))
            .collect();
        pinned = entry(&w, "pinned", &[&[9.0; 10]]);
        w.record_run("p", &ms.iter().map(|m| m.key).collect::<Vec<_>>())
            .unwrap();
        w.pin("pin", &[pinned.key]).unwrap();
        // r0 least recently used ... r3 most.
        for (i, m) in ms.iter().enumerate() {
            set_last_use(&w, &m.key, Duration::from_secs(3600 * (5 - i as u64)));
        }
        // The pinned one is the oldest of all, and still stays.
        set_last_use(&w, &pinned.key, Duration::from_secs(3600 * 100));
    }
    let gc = Store::open(dir.path()).unwrap();
    let blob = (64 + 4 * n) as u64;
    let limit = 2 * blob + 4000;
    let plan = gc
        .gc(GcOptions {
            max_size: Some(limit),
            dry_run: true,
            ..Default::default()
        })
        .unwrap();
    let r = gc
        .gc(GcOptions {
            max_size: Some(limit),
            ..Default::default()
        })
        .unwrap();
    assert_eq!(plan.deleted_entries.len(), r.deleted_entries.len());
    let gone: Vec<String> = r.deleted_entries.iter().map(|x| x.key.clone()).collect();
    assert_eq!(gone, vec![ms[0].key.to_hex(), ms[1].key.to_hex()]);
    assert!(r.deleted_entries.iter().all(|x| x.why == "max_size"));
    assert!(!r.over_limit);
    assert!(r.kept_bytes <= limit, "{} > {limit}", r.kept_bytes);
    let du = gc.du().unwrap();
    assert!(du.blobs + du.manifests <= limit);
    assert_eq!(
        keys(&gc),
        BTreeSet::from([ms[2].key, ms[3].key, pinned.key])
    );

    // A limit below what pins hold: everything evictable goes, pins stay, and gc says so.
    let r = gc
        .gc(GcOptions {
            max_size: Some(10),
            ..Default::default()
        })
        .unwrap();
    assert!(r.over_limit);
    assert_eq!(keys(&gc), BTreeSet::from([pinned.key]));
}
