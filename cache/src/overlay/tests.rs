//! Read-only stores and overlays against the files on disk: the base's listing, sizes, contents
//! and modification times (directories included, which change when a file is created or
//! removed in them) must be exactly as they were, whatever the store was asked.

use std::collections::BTreeMap;
use std::fs;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

use crate::backend::Backend;
use crate::error::CacheError;
use crate::gc::GcOptions;
use crate::key::KeyDescription;
use crate::overlay::{ReadOnlyReason, StoreAccess};
use crate::store::{Lookup, MissReason, Store, StoreOptions};

/// Every file and directory under `root`: (kind, size, mtime, contents of files).
type Snapshot = BTreeMap<PathBuf, (bool, u64, SystemTime, Vec<u8>)>;

fn snapshot(root: &Path) -> Snapshot {
    fn walk(root: &Path, dir: &Path, out: &mut Snapshot) {
        for entry in fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            let meta = fs::symlink_metadata(&path).unwrap();
            let rel = path.strip_prefix(root).unwrap().to_path_buf();
            let bytes = if meta.is_file() {
                fs::read(&path).unwrap()
            } else {
                Vec::new()
            };
            out.insert(
                rel,
                (meta.is_dir(), meta.len(), meta.modified().unwrap(), bytes),
            );
            if meta.is_dir() {
                walk(root, &path, out);
            }
        }
    }
    let mut out = Snapshot::new();
    let meta = fs::metadata(root).unwrap();
    out.insert(
        PathBuf::new(),
        (true, 0, meta.modified().unwrap(), Vec::new()),
    );
    walk(root, root, &mut out);
    out
}

fn desc(n: i64) -> KeyDescription {
    #[derive(serde::Serialize)]
    struct P {
        n: i64,
    }
    KeyDescription::from_serialize("stage", 1, &P { n }).unwrap()
}

fn data(n: i64) -> Vec<f32> {
    (0..100 + n).map(|i| (i * n) as f32).collect()
}

/// Stores entry `n` (one array output) under label `stage/<n>`.
fn put_entry(store: &Store, n: i64) {
    let d = data(n);
    let r = store.put_array(&d, &[d.len()]).unwrap();
    let outputs = BTreeMap::from([("x".to_string(), r)]);
    store
        .put_action(&desc(n), &format!("stage/{n}"), outputs)
        .unwrap();
}

/// Entry `n` is a hit holding `data(n)`.
fn assert_hit(store: &Store, n: i64) {
    let Lookup::Hit(m) = store.lookup(&desc(n).key()).unwrap() else {
        panic!("entry {n} is not a hit")
    };
    assert_eq!(
        &*store.open_array::<f32>(&m.outputs["x"]).unwrap(),
        &data(n)[..]
    );
}

/// A base store holding entries 1 and 2, a recorded run and a pin, written normally and
/// closed (its lease file removed), with its mtimes settled in the past so that any write
/// would show.
fn filled_base() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    put_entry(&store, 1);
    put_entry(&store, 2);
    store
        .record_run("pipeline", &[desc(1).key(), desc(2).key()])
        .unwrap();
    store.pin("keep", &[desc(1).key()]).unwrap();
    drop(store);
    // Make any later write visible in the mtimes even within the same second.
    let past = SystemTime::now() - std::time::Duration::from_secs(3600);
    for (rel, (is_dir, ..)) in snapshot(dir.path()) {
        let path = dir.path().join(rel);
        if !is_dir {
            fs::File::open(&path).unwrap().set_modified(past).unwrap();
        }
    }
    for (rel, (is_dir, ..)) in snapshot(dir.path()).into_iter().rev() {
        if is_dir {
            fs::File::open(dir.path().join(rel))
                .unwrap()
                .set_modified(past)
                .unwrap();
        }
    }
    dir
}

fn verifying() -> StoreOptions {
    StoreOptions {
        verify_on_read: true,
    }
}

#[test]
fn hits_come_from_the_base_misses_go_to_the_overlay_and_the_base_is_untouched() {
    let base = filled_base();
    let top = tempfile::tempdir().unwrap();
    let before = snapshot(base.path());
    {
        let store = Store::open_layered(base.path(), Some(top.path()), true, verifying()).unwrap();
        assert_eq!(
            store.access(),
            &StoreAccess::Overlay {
                store: base.path().to_path_buf(),
                overlay: top.path().to_path_buf(),
                reason: ReadOnlyReason::Requested
            }
        );
        assert_hit(&store, 1);
        assert_hit(&store, 2);
        assert!(matches!(
            store.lookup(&desc(3).key()).unwrap(),
            Lookup::Miss(MissReason::NotFound)
        ));
        put_entry(&store, 3);
        assert_hit(&store, 3);
        store
            .record_run("pipeline", &[desc(1).key(), desc(3).key()])
            .unwrap();
        assert_eq!(store.label("stage/3").unwrap().unwrap().key, desc(3).key());
        assert_eq!(store.label("stage/1").unwrap().unwrap().key, desc(1).key());
        assert_eq!(store.last_run("pipeline").unwrap().unwrap().keys.len(), 2);
        // Listings see both layers, each entry once.
        assert_eq!(store.list().unwrap().len(), 3);
        assert!(store.verify(false).unwrap().issues.is_empty());
    }
    assert_eq!(snapshot(base.path()), before, "the base store changed");

    // The overlay holds only what was new: entry 3 and its blob, the run record, no lease left.
    let overlay_alone = Store::open(top.path()).unwrap();
    assert_hit(&overlay_alone, 3);
    assert!(overlay_alone
        .lookup(&desc(1).key())
        .unwrap()
        .hit()
        .is_none());
    assert_eq!(overlay_alone.backend().list_blobs().unwrap().len(), 1);
    drop(overlay_alone);
    assert_eq!(fs::read_dir(top.path().join("leases")).unwrap().count(), 0);

    // Reopened, every entry is a hit, and the base is still as it was.
    let again = Store::open_layered(base.path(), Some(top.path()), true, verifying()).unwrap();
    for n in 1..=3 {
        assert_hit(&again, n);
    }
    drop(again);
    assert_eq!(snapshot(base.path()), before, "the base store changed");
}

#[test]
fn a_read_only_store_serves_hits_and_refuses_every_write() {
    let base = filled_base();
    let before = snapshot(base.path());
    let store = Store::open_layered(base.path(), None, true, verifying()).unwrap();
    assert!(!store.access().can_write());
    assert_hit(&store, 1);
    assert!(store.lookup(&desc(3).key()).unwrap().hit().is_none());
    assert!(store.why("stage/1", &desc(1)).unwrap().is_empty());
    let refused = |e: CacheError| match e {
        CacheError::ReadOnly { path, .. } => assert_eq!(path, base.path()),
        other => panic!("expected a read-only refusal, got {other}"),
    };
    refused(store.put_bytes(b"new").unwrap_err());
    refused(store.record_run("pipeline", &[]).unwrap_err());
    refused(store.pin("other", &[]).unwrap_err());
    refused(store.verify(true).unwrap_err());
    refused(store.gc(GcOptions::default()).unwrap_err());
    // What only reads works.
    assert!(store.verify(false).unwrap().issues.is_empty());
    let plan = store
        .gc(GcOptions {
            dry_run: true,
            ..Default::default()
        })
        .unwrap();
    assert!(plan.deleted_blobs.is_empty(), "{plan:?}");
    assert_eq!(store.du().unwrap().manifest_count, 2);
    store.release_leases().unwrap();
    drop(store);
    assert_eq!(snapshot(base.path()), before, "the read-only store changed");
}

/// A corrupt blob in the read-only base, once found, is a miss (not moved to quarantine: the
/// base is not touched); recomputed into the overlay, the entry is a hit from the overlay's good copy.
#[test]
fn a_corrupt_base_blob_is_recomputed_into_the_overlay_and_left_in_place() {
    let base = filled_base();
    let top = tempfile::tempdir().unwrap();
    let r = Store::open(base.path())
        .unwrap()
        .lookup(&desc(1).key())
        .unwrap();
    let blob = crate::local::LocalBackend::open_existing(base.path())
        .unwrap()
        .blob_location(&r.hit().unwrap().outputs["x"].digest);
    let mut bytes = fs::read(&blob).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0xff;
    fs::set_permissions(&blob, fs::Permissions::from_mode(0o644)).unwrap();
    fs::write(&blob, &bytes).unwrap();
    let before = snapshot(base.path());

    let store = Store::open_layered(base.path(), Some(top.path()), true, verifying()).unwrap();
    // A lookup checks sizes only; the full check before the bytes are read finds the damage,
    // and from then on the entry misses.
    let hit = store.lookup(&desc(1).key()).unwrap().hit().unwrap();
    assert!(store.verify_blob(&hit.outputs["x"]).is_err());
    assert!(matches!(
        store.lookup(&desc(1).key()).unwrap(),
        Lookup::Miss(MissReason::OutputCorrupt { .. })
    ));
    put_entry(&store, 1);
    assert_hit(&store, 1);
    drop(store);
    assert_eq!(snapshot(base.path()), before, "the base store changed");
    assert!(Store::open(top.path())
        .unwrap()
        .lookup(&desc(1).key())
        .unwrap()
        .hit()
        .is_some());
}

#[test]
fn a_writable_store_opens_read_write_and_an_overlay_makes_it_read_only() {
    let base = filled_base();
    let top = tempfile::tempdir().unwrap();
    let store = Store::open_layered(base.path(), None, false, verifying()).unwrap();
    assert_eq!(store.access(), &StoreAccess::ReadWrite);
    drop(store);
    // The writability probe leaves nothing behind.
    assert_eq!(fs::read_dir(base.path().join("tmp")).unwrap().count(), 0);
    let store = Store::open_layered(base.path(), Some(top.path()), false, verifying()).unwrap();
    assert!(matches!(
        store.access(),
        StoreAccess::Overlay {
            reason: ReadOnlyReason::OverlayGiven,
            ..
        }
    ));
    assert!(matches!(
        Store::open_layered(base.path(), Some(base.path()), true, verifying()),
        Err(CacheError::OverlayIsBase { .. })
    ));
}

#[test]
fn a_read_only_store_must_exist_and_opening_it_creates_nothing() {
    let parent = tempfile::tempdir().unwrap();
    let missing = parent.path().join("nothing-here");
    assert!(matches!(
        Store::open_layered(&missing, None, true, verifying()),
        Err(CacheError::NoStore { .. })
    ));
    assert!(!missing.exists());
}

/// The probe itself, on a directory this process may not write. Root may write anywhere, so
/// as root there is nothing to test (CYCOMATCH_CACHE_READ_ONLY is the way to test there).
#[test]
fn a_store_this_process_may_not_write_is_detected() {
    // SAFETY: geteuid has no preconditions and cannot fail.
    if unsafe { libc::geteuid() } == 0 {
        eprintln!("skipped: running as root, permissions do not stop writes");
        return;
    }
    let base = filled_base();
    let dirs = [base.path().to_path_buf(), base.path().join("tmp")];
    for d in &dirs {
        fs::set_permissions(d, fs::Permissions::from_mode(0o555)).unwrap();
    }
    let opened = Store::open_layered(base.path(), None, false, verifying());
    for d in &dirs {
        fs::set_permissions(d, fs::Permissions::from_mode(0o755)).unwrap();
    }
    let store = opened.unwrap();
    assert!(matches!(
        store.access(),
        StoreAccess::ReadOnly {
            reason: ReadOnlyReason::NotWritable { .. },
            ..
        }
    ));
    assert_hit(&store, 2);
}
