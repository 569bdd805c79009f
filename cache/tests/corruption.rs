//! Corruption: data flips are caught by full verification, header and size damage by the cheap check
//! on every read; damaged blobs are quarantined, become misses, and a recompute rewrites them.
//! Corrupt manifests are misses with a clear reason, never panics.

mod common;

use std::collections::BTreeMap;

use cycomatch_cache::{
    Backend, CacheError, KeyDescription, Lookup, Manifest, MissReason, ParamValue, Store,
    StoreOptions, VerifyIssue, HEADER_LEN,
};

/// Something done to a file's bytes.
type Damage = Box<dyn Fn(&mut Vec<u8>)>;

fn desc() -> KeyDescription {
    KeyDescription::new(
        "eigenbasis",
        1,
        [("k".to_string(), ParamValue::Int(30))].into(),
    )
}

fn data() -> Vec<f64> {
    (0..5000).map(|i| (i as f64 * 0.01).cos()).collect()
}

/// The stage: look up, else compute and store.
fn get_or_compute(store: &Store, computed: &mut u32) -> Manifest {
    if let Some(m) = store.lookup(&desc().key()).unwrap().hit() {
        return m;
    }
    *computed += 1;
    let d = data();
    let r = store.put_array(&d, &[50, 100]).unwrap();
    store
        .put_action(
            &desc(),
            "eigenbasis/s0",
            BTreeMap::from([("evecs".to_string(), r)]),
        )
        .unwrap()
}

fn quarantined(dir: &std::path::Path) -> usize {
    std::fs::read_dir(dir.join("quarantine"))
        .unwrap()
        .filter(|e| {
            !e.as_ref()
                .unwrap()
                .path()
                .to_string_lossy()
                .ends_with(".why")
        })
        .count()
}

#[test]
fn flipped_data_byte_is_found_by_verify_quarantined_and_recomputed() {
    let dir = common::scratch();
    let store = Store::open(dir.path()).unwrap();
    let mut computed = 0;
    let m = get_or_compute(&store, &mut computed);
    let r = &m.outputs["evecs"];
    let path = store.backend().blob_location(&r.digest);
    common::tamper(&path, |b| b[HEADER_LEN + 1234] ^= 0x40);

    // The cheap check cannot see a data flip (size and header are intact)...
    assert!(matches!(
        store.lookup(&desc().key()).unwrap(),
        Lookup::Hit(_)
    ));
    // ...but reading with full verification does, and so does verify.
    let strict = Store::open_with(
        dir.path(),
        StoreOptions {
            verify_on_read: true,
        },
    )
    .unwrap();
    let report = strict.verify(false).unwrap();
    assert_eq!(report.issues.len(), 1, "{:?}", report.issues);
    assert!(
        matches!(&report.issues[0], VerifyIssue::CorruptBlob { digest, .. } if *digest == r.digest)
    );
    assert!(path.exists(), "verify without repair changes nothing");
    // Opening checks sizes and headers only; the full check is asked for before reading.
    assert!(strict.open_array::<f64>(r).is_ok());
    match strict.verify_blob(r) {
        Err(CacheError::CorruptBlob { digest, .. }) => assert_eq!(digest, r.digest),
        other => panic!("expected CorruptBlob, got {other:?}"),
    }
    assert!(!path.exists(), "a blob failing on read is quarantined");
    assert_eq!(quarantined(dir.path()), 1);

    // Tamper again after a rewrite and let repair handle it.
    assert_eq!(get_or_compute(&store, &mut computed).key, m.key);
    assert_eq!(computed, 2, "the quarantined blob made the entry a miss");
    common::tamper(&path, |b| b[HEADER_LEN + 7] ^= 1);
    let report = store.verify(true).unwrap();
    assert_eq!(report.dropped_entries, vec![m.key]);
    assert!(!path.exists());
    assert!(matches!(
        store.lookup(&desc().key()).unwrap(),
        Lookup::Miss(MissReason::NotFound)
    ));
    let m3 = get_or_compute(&store, &mut computed);
    assert_eq!(computed, 3);
    assert_eq!(
        &store.open_array::<f64>(&m3.outputs["evecs"]).unwrap()[..],
        &data()[..]
    );
    assert!(store.verify(false).unwrap().is_clean());
}

#[test]
fn header_and_size_damage_is_caught_by_the_cheap_check() {
    let dir = common::scratch();
    let store = Store::open(dir.path()).unwrap();
    let mut computed = 0;
    // (what to do to the blob, expected miss)
    let damages: Vec<(&str, Damage)> = vec![
        ("dtype byte", Box::new(|b| b[12] = 2 + (b[12] % 3))),
        ("shape", Box::new(|b| b[16] ^= 1)),
        ("magic", Box::new(|b| b[0] = b'X')),
        ("truncated", Box::new(|b| b.truncate(b.len() - 8))),
        ("extended", Box::new(|b| b.extend_from_slice(&[0; 8]))),
    ];
    for (what, damage) in &damages {
        let m = get_or_compute(&store, &mut computed);
        let r = &m.outputs["evecs"];
        let path = store.backend().blob_location(&r.digest);
        common::tamper(&path, damage);
        match store.lookup(&desc().key()).unwrap() {
            Lookup::Miss(MissReason::OutputCorrupt {
                output,
                digest,
                detail,
            }) => {
                assert_eq!((output.as_str(), digest), ("evecs", r.digest), "{what}");
                assert!(!detail.is_empty());
            }
            other => panic!("{what}: expected OutputCorrupt, got {other:?}"),
        }
        assert!(!path.exists(), "{what}: not quarantined");
        let before = computed;
        let again = get_or_compute(&store, &mut computed);
        assert_eq!(computed, before + 1, "{what}: not recomputed");
        assert_eq!(
            &store.open_array::<f64>(&again.outputs["evecs"]).unwrap()[..],
            &data()[..]
        );
    }
    assert_eq!(quarantined(dir.path()), damages.len());
    assert!(store.verify(false).unwrap().is_clean());
}

#[test]
fn corrupt_manifests_are_misses_not_panics() {
    let dir = common::scratch();
    let store = Store::open(dir.path()).unwrap();
    let mut computed = 0;
    let m = get_or_compute(&store, &mut computed);
    let path = store
        .backend()
        .record_location(cycomatch_cache::Namespace::Action, &m.key.to_hex());
    let original = std::fs::read(&path).unwrap();
    let damages: Vec<Damage> = vec![
        Box::new(|b| b.truncate(b.len() / 2)),
        Box::new(|b| b.truncate(3)),
        Box::new(|b| b.clear()),
        Box::new(|b| {
            let n = b.len();
            b[n - 2] ^= 0xff
        }),
        Box::new(|b| *b = b"\x00\xffgarbage that is not bincode at all".repeat(3)),
    ];
    for (i, damage) in damages.iter().enumerate() {
        // Put the original back (as a recompute would) and damage it.
        if !path.exists() {
            assert_eq!(get_or_compute(&store, &mut computed).key, m.key);
        }
        assert_eq!(std::fs::read(&path).unwrap().len(), original.len());
        common::tamper(&path, damage);
        let v = store.verify(false).unwrap();
        assert!(
            v.issues
                .iter()
                .any(|x| matches!(x, VerifyIssue::CorruptRecord { .. })),
            "damage {i}: verify missed it"
        );
        assert!(
            store.show(&m.key.to_hex()[..10]).is_err(),
            "damage {i}: show served it"
        );
        assert!(!path.exists(), "damage {i}: show did not quarantine");
        // Damage it again for lookup.
        assert_eq!(get_or_compute(&store, &mut computed).key, m.key);
        common::tamper(&path, damage);
        match store.lookup(&m.key).unwrap() {
            Lookup::Miss(MissReason::ManifestCorrupt { detail }) => assert!(!detail.is_empty()),
            other => panic!("damage {i}: expected ManifestCorrupt, got {other:?}"),
        }
        assert!(!path.exists(), "damage {i}: lookup did not quarantine");
    }
    assert_eq!(get_or_compute(&store, &mut computed).key, m.key);
    assert!(store.verify(false).unwrap().is_clean());
}

fn strict(dir: &std::path::Path) -> Store {
    Store::open_with(
        dir,
        StoreOptions {
            verify_on_read: true,
        },
    )
    .unwrap()
}

/// With `verify_on_read`, a lookup and opening a blob check only sizes and headers: nothing is
/// hashed until `verify_blob` (or `get_value`) is asked before the bytes are read. A data flip
/// that the cheap check cannot see is then found (array and opaque outputs alike): the blob is
/// quarantined, the entry misses from then on, the stage recomputes and rewrites it, and each
/// blob is hashed at most once per `Store`.
#[test]
fn verify_on_read_finds_a_flipped_data_byte_before_use_and_hashes_each_blob_once() {
    let dir = common::scratch();
    let key = desc().key();
    let filled = {
        let store = Store::open(dir.path()).unwrap();
        let d = data();
        let array = store.put_array(&d, &[50, 100]).unwrap();
        let bytes = store.put_value(&("a summary", 42u32)).unwrap();
        store
            .put_action(
                &desc(),
                "eigenbasis/s0",
                BTreeMap::from([("evecs".to_string(), array), ("summary".to_string(), bytes)]),
            )
            .unwrap()
    };
    let damages: [(&str, usize); 2] = [("evecs", HEADER_LEN + 1234), ("summary", 3)];
    for (output, at) in damages {
        let r = &filled.outputs[output];
        let path = Store::open(dir.path())
            .unwrap()
            .backend()
            .blob_location(&r.digest);
        common::tamper(&path, |b| b[at] ^= 0x01);
        // The cheap check alone still serves it: this is what verify_on_read is for.
        assert!(
            Store::open(dir.path())
                .unwrap()
                .lookup(&key)
                .unwrap()
                .hit()
                .is_some(),
            "{output}: the cheap check saw a data flip"
        );
        let store = strict(dir.path());
        let hit = store
            .lookup(&key)
            .unwrap()
            .hit()
            .expect("a lookup does not hash");
        assert_eq!(store.read_verification().blobs, 0);
        match store.verify_blob(&hit.outputs[output]) {
            Err(cycomatch_cache::CacheError::CorruptBlob { digest, detail, .. }) => {
                assert_eq!(digest, r.digest);
                assert!(detail.contains("hashes to"), "{detail}");
            }
            other => panic!("{output}: expected CorruptBlob, got {other:?}"),
        }
        match store.lookup(&key).unwrap() {
            Lookup::Miss(MissReason::OutputCorrupt {
                output: o,
                digest,
                detail,
            }) => {
                assert_eq!((o.as_str(), digest), (output, r.digest));
                assert!(detail.contains("hashes to"), "{detail}");
            }
            other => panic!("{output}: expected OutputCorrupt, got {other:?}"),
        }
        assert!(!path.exists(), "{output}: not quarantined");
        assert_eq!(store.read_verification().corrupt, 1);
        // The stage recomputes the same bytes; the entry is a hit again and serves them.
        let d = data();
        let outputs = BTreeMap::from([
            (
                "evecs".to_string(),
                store.put_array(&d, &[50, 100]).unwrap(),
            ),
            (
                "summary".to_string(),
                store.put_value(&("a summary", 42u32)).unwrap(),
            ),
        ]);
        assert_eq!(outputs, filled.outputs);
        store.put_action(&desc(), "eigenbasis/s0", outputs).unwrap();
        assert!(path.exists());
        let m = store.lookup(&key).unwrap().hit().unwrap();
        assert_eq!(
            &store.open_array::<f64>(&m.outputs["evecs"]).unwrap()[..],
            &d[..]
        );
        let v: (String, u32) = store.get_value(&m.outputs["summary"]).unwrap();
        assert_eq!(v, ("a summary".to_string(), 42));
    }

    // A fresh process over a clean store hashes each blob once, however often it is used.
    let store = strict(dir.path());
    for round in 0..3 {
        let m = store.lookup(&key).unwrap().hit().unwrap();
        store.open_array::<f64>(&m.outputs["evecs"]).unwrap();
        if round == 0 {
            assert_eq!(store.read_verification().blobs, 0, "opening does not hash");
        }
        for r in m.outputs.values() {
            store.verify_blob(r).unwrap();
        }
    }
    let v = store.read_verification();
    assert_eq!((v.blobs, v.corrupt), (2, 0), "{v:?}");
    assert_eq!(
        v.bytes,
        filled.outputs.values().map(|r| r.size).sum::<u64>(),
        "{v:?}"
    );
    // Without the option nothing is hashed.
    let cheap = Store::open(dir.path()).unwrap();
    let m = cheap.lookup(&key).unwrap().hit().unwrap();
    cheap.verify_blob(&m.outputs["evecs"]).unwrap();
    assert_eq!(cheap.read_verification().blobs, 0);
}
