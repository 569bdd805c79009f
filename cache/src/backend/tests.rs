//! The factory, and a backend that implements only the required methods.
use std::collections::BTreeMap;

use super::*;
use crate::key::KeyDescription;
use crate::local::LocalBackend;
use crate::store::{Lookup, Store, StoreOptions};

/// The factory opens the same local layout the local backend writes directly: an entry
/// written through one is a hit, at the same path, through the other.
#[test]
fn the_factory_opens_the_local_store_written_directly() {
    let dir = tempfile::tempdir().unwrap();
    let config = BackendConfig::for_location(dir.path());
    assert_eq!(
        config,
        BackendConfig::Local {
            root: dir.path().to_path_buf()
        }
    );
    let desc = KeyDescription::from_serialize("stage", 1, &()).unwrap();
    let (r, path) = {
        let direct = Store::from_backend(
            LocalBackend::open(dir.path()).unwrap(),
            StoreOptions::default(),
        );
        let r = direct.put_bytes(b"output").unwrap();
        let outputs = BTreeMap::from([("x".to_string(), r.clone())]);
        direct.put_action(&desc, "stage/one", outputs).unwrap();
        (r.clone(), direct.backend().blob_location(&r.digest))
    };
    let via = Store::open_config(&config, StoreOptions::default()).unwrap();
    let Lookup::Hit(m) = via.lookup(&desc.key()).unwrap() else {
        panic!("an entry written by the local backend is not a hit through the factory")
    };
    assert_eq!(m.outputs["x"], r);
    assert_eq!(via.backend().blob_location(&r.digest), path);
    assert_eq!(via.open_bytes(&r).unwrap().bytes(), b"output");
    assert_eq!(via.backend().list_blobs().unwrap().len(), 1);
    drop(via);
    let reopened = Store::open(dir.path()).unwrap();
    assert!(reopened.lookup(&desc.key()).unwrap().hit().is_some());
}

/// A backend with only the sixteen required methods (memory.rs) serves the whole store: entries
/// hit and read back, `verify` finds a flipped byte through the provided `hash_blob` and repairs
/// it through the provided `quarantine_blob`, gc deletes what nothing roots, and the provided
/// `touch_record`, `blob_size` and locations work.
#[test]
fn a_backend_of_only_the_required_methods_serves_the_store() {
    use super::memory::MemoryBackend;
    use crate::gc::GcOptions;

    let store = Store::from_backend(MemoryBackend::default(), StoreOptions::default());
    let kept = store.put_array(&[1.0f32, 2.0, 3.0], &[3]).unwrap();
    let desc = KeyDescription::from_serialize("stage", 1, &()).unwrap();
    let outputs = BTreeMap::from([("x".to_string(), kept.clone())]);
    store.put_action(&desc, "stage/one", outputs).unwrap();
    let Lookup::Hit(m) = store.lookup(&desc.key()).unwrap() else {
        panic!("the entry just written is not a hit")
    };
    assert_eq!(
        store.open_array::<f32>(&m.outputs["x"]).unwrap().as_slice(),
        &[1.0, 2.0, 3.0]
    );
    assert_eq!(
        store.backend().blob_size(&kept.digest).unwrap(),
        Some(kept.size)
    );
    assert_eq!(
        store.backend().blob_location(&kept.digest),
        PathBuf::from(format!("cas/blake3/{}", kept.digest.to_hex()))
    );
    store.record_run("pipeline", &[desc.key()]).unwrap();
    assert!(store.verify(false).unwrap().is_clean());

    // A blob nothing names: gc deletes it once no lease holds it.
    let loose = store.put_bytes(b"nothing names this").unwrap();
    store.release_leases().unwrap();
    let report = store.gc(GcOptions::default()).unwrap();
    assert_eq!(
        store.backend().blob_size(&loose.digest).unwrap(),
        None,
        "{report:?}"
    );
    assert!(
        store.lookup(&desc.key()).unwrap().hit().is_some(),
        "gc deleted a rooted entry"
    );

    // A flipped byte: found by the default hash, repaired by the default quarantine.
    store.backend().corrupt(&kept.digest);
    let report = store.verify(true).unwrap();
    assert!(!report.is_clean());
    assert_eq!(report.dropped_entries, vec![desc.key()]);
    assert!(store.lookup(&desc.key()).unwrap().hit().is_none());
    assert_eq!(store.backend().blob_size(&kept.digest).unwrap(), None);
}
