//! The local backend's own tests: each operation against the files it leaves on disk, in a fresh
//! temporary directory. (The crate's `tests/` exercise the same code through `Store`.)

use std::fs;
use std::os::unix::fs::PermissionsExt;
use std::path::Path;

use super::LocalBackend;
use crate::backend::{Backend, Namespace};
use crate::digest::{ActionKey, Digest};
use crate::error::CacheError;
use crate::process;
use crate::store::{Store, StoreOptions};
use crate::verify::VerifyIssue;

fn open(dir: &Path) -> LocalBackend {
    LocalBackend::open(dir).unwrap()
}

fn put(b: &LocalBackend, bytes: &[u8]) -> Digest {
    let (digest, size) = b.put_blob(&mut |w| w.write_all(bytes)).unwrap();
    assert_eq!(size, bytes.len() as u64);
    digest
}

/// Overwrite a committed (read-only) file in place, as a disk fault or a careless user would.
fn scribble(path: &Path, bytes: &[u8]) {
    fs::set_permissions(path, fs::Permissions::from_mode(0o644)).unwrap();
    fs::write(path, bytes).unwrap();
}

/// The pid of a process that was killed and reaped: certainly not alive (barring pid reuse
/// within the test, which `is_alive` itself cannot rule out without a start time either).
fn killed_pid() -> u32 {
    let mut child = std::process::Command::new("sleep")
        .arg("30")
        .spawn()
        .unwrap();
    let pid = child.id();
    child.kill().unwrap();
    child.wait().unwrap();
    pid
}

#[test]
fn open_writes_the_layout_and_refuses_another_version() {
    let dir = tempfile::tempdir().unwrap();
    drop(open(dir.path()));
    assert_eq!(
        fs::read_to_string(dir.path().join("LAYOUT")).unwrap(),
        "cycomatch-cache 1\n"
    );
    for sub in [
        "cas/blake3",
        "ac",
        "labels",
        "runs",
        "pins",
        "leases",
        "tmp",
        "quarantine",
    ] {
        assert!(dir.path().join(sub).is_dir(), "{sub} not created");
    }
    drop(open(dir.path())); // reopening the same layout is fine
    fs::write(dir.path().join("LAYOUT"), "cycomatch-cache 2\n").unwrap();
    match LocalBackend::open(dir.path()) {
        Err(CacheError::LayoutVersion { found, .. }) => assert_eq!(found, "cycomatch-cache 2"),
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("opened a store of another layout version"),
    }
}

#[test]
fn blobs_put_open_exist_list_and_delete() {
    let dir = tempfile::tempdir().unwrap();
    let b = open(dir.path());
    let bytes = b"some blob bytes".to_vec();
    let d = put(&b, &bytes);
    assert_eq!(
        d,
        Digest::of_bytes(&bytes),
        "named by the blake3 of its bytes"
    );

    // Where it lives: cas/blake3/ab/cd/<hex>, read-only.
    let hex = d.to_hex();
    let path = dir
        .path()
        .join("cas/blake3")
        .join(&hex[0..2])
        .join(&hex[2..4])
        .join(&hex);
    assert_eq!(b.blob_location(&d), path);
    assert_eq!(fs::read(&path).unwrap(), bytes);
    assert!(fs::metadata(&path).unwrap().permissions().readonly());

    let file = b.open_blob(&d).unwrap().expect("just put");
    assert_eq!(file.size, bytes.len() as u64);
    assert_eq!(file.map.as_deref(), Some(&bytes[..]));
    assert_eq!(file.location, path);
    assert_eq!(b.blob_size(&d).unwrap(), Some(bytes.len() as u64));
    assert_eq!(b.hash_blob(&d).unwrap(), Some(d));

    // Writing the same bytes again is harmless and gives the same name.
    assert_eq!(put(&b, &bytes), d);
    let other = put(&b, b"other bytes");
    let empty = put(&b, b"");
    let empty_file = b
        .open_blob(&empty)
        .unwrap()
        .expect("an empty blob is a blob");
    assert!(empty_file.map.is_none());
    assert_eq!(empty_file.size, 0);

    // A stray file in cas/ that is not named by a digest is not listed as a blob.
    fs::write(path.with_file_name("not-a-digest"), b"x").unwrap();
    let mut listed: Vec<(String, u64)> = b
        .list_blobs()
        .unwrap()
        .into_iter()
        .map(|i| (i.name, i.size))
        .collect();
    listed.sort();
    let mut want = vec![
        (d.to_hex(), bytes.len() as u64),
        (other.to_hex(), 11),
        (empty.to_hex(), 0),
    ];
    want.sort();
    assert_eq!(listed, want);

    b.delete_blob(&d).unwrap();
    assert!(!path.exists());
    assert!(b.open_blob(&d).unwrap().is_none());
    assert_eq!(b.blob_size(&d).unwrap(), None);
    assert_eq!(b.hash_blob(&d).unwrap(), None);
    b.delete_blob(&d).unwrap(); // deleting a missing blob is not an error
    assert_eq!(b.list_blobs().unwrap().len(), 2);
    // Nothing was left in tmp/.
    assert!(b.temp_files().unwrap().is_empty());
}

#[test]
fn a_failed_blob_write_leaves_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let b = open(dir.path());
    let err = b
        .put_blob(&mut |w| {
            w.write_all(b"half of it")?;
            Err(std::io::Error::other("writer gave up"))
        })
        .unwrap_err();
    assert!(matches!(err, CacheError::Io { .. }), "{err}");
    assert!(b.list_blobs().unwrap().is_empty());
    assert!(b.temp_files().unwrap().is_empty());
    assert_eq!(fs::read_dir(dir.path().join("tmp")).unwrap().count(), 0);
}

#[test]
fn a_blob_corrupted_on_disk_is_detected_by_hash_and_by_verify() {
    let dir = tempfile::tempdir().unwrap();
    let good = put(&open(dir.path()), b"bytes that will not change");
    let bad = put(&open(dir.path()), b"bytes that will be changed");

    let b = open(dir.path());
    // Same length, other bytes: the size check cannot see it, only the hash can.
    scribble(&b.blob_location(&bad), b"BYTES that will be changed");
    assert_eq!(b.blob_size(&bad).unwrap(), Some(26));
    let actual = b.hash_blob(&bad).unwrap().unwrap();
    assert_ne!(actual, bad);
    assert_eq!(actual, Digest::of_bytes(b"BYTES that will be changed"));
    assert_eq!(b.hash_blob(&good).unwrap(), Some(good));

    let store = Store::from_backend(b, StoreOptions::default());
    let report = store.verify(false).unwrap();
    assert_eq!(report.blobs_checked, 2);
    assert_eq!(
        report.issues,
        vec![VerifyIssue::CorruptBlob {
            digest: bad,
            detail: format!("content hashes to {actual}"),
        }]
    );
    // Without repair the file stays where it is.
    assert!(store.backend().blob_location(&bad).exists());
}

#[test]
fn quarantine_moves_a_blob_aside_and_it_becomes_a_miss() {
    let dir = tempfile::tempdir().unwrap();
    let b = open(dir.path());
    let d = put(&b, b"doomed");
    let kept = put(&b, b"kept");
    assert_eq!(b.quarantine_usage().unwrap(), (0, 0));

    b.quarantine_blob(&d, "size 6 bytes, manifest says 7")
        .unwrap();
    assert!(b.open_blob(&d).unwrap().is_none());
    assert_eq!(b.blob_size(&d).unwrap(), None);
    assert_eq!(b.hash_blob(&d).unwrap(), None);
    let names: Vec<String> = b
        .list_blobs()
        .unwrap()
        .into_iter()
        .map(|i| i.name)
        .collect();
    assert_eq!(names, vec![kept.to_hex()]);

    // The bytes and a note saying why are kept in quarantine/.
    let mut moved: Vec<_> = fs::read_dir(dir.path().join("quarantine"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    moved.sort();
    assert_eq!(moved.len(), 2, "{moved:?}");
    let why = moved
        .iter()
        .find(|p| p.extension().is_some_and(|e| e == "why"));
    let copy = moved
        .iter()
        .find(|p| p.extension().is_none_or(|e| e != "why"));
    let (why, copy) = (why.unwrap(), copy.unwrap());
    assert!(copy
        .file_name()
        .unwrap()
        .to_str()
        .unwrap()
        .starts_with(&format!("blob-{}-", d.to_hex())));
    assert_eq!(fs::read(copy).unwrap(), b"doomed");
    let note = fs::read_to_string(why).unwrap();
    assert!(note.contains("size 6 bytes, manifest says 7"), "{note}");
    let (files, bytes) = b.quarantine_usage().unwrap();
    assert_eq!(files, 2);
    assert_eq!(bytes, 6 + note.len() as u64);

    // Quarantining what is already gone (another process got there first) is not an error.
    b.quarantine_blob(&d, "again").unwrap();
    assert_eq!(b.quarantine_usage().unwrap().0, 2);

    // The same for a record.
    b.put_record(Namespace::Label, "lbl", b"sealed?", true)
        .unwrap();
    b.quarantine_record(Namespace::Label, "lbl", "bad checksum")
        .unwrap();
    assert_eq!(b.get_record(Namespace::Label, "lbl").unwrap(), None);
    assert_eq!(b.quarantine_usage().unwrap().0, 4);
}

#[test]
fn records_put_get_list_and_delete_in_every_namespace() {
    let dir = tempfile::tempdir().unwrap();
    let b = open(dir.path());
    let key = ActionKey([7; 32]).to_hex();
    for ns in Namespace::ALL {
        let name = if ns == Namespace::Action {
            key.as_str()
        } else {
            "abcdef"
        };
        assert_eq!(b.get_record(ns, name).unwrap(), None);
        assert!(b.put_record(ns, name, b"first", true).unwrap());
        assert_eq!(
            b.get_record(ns, name).unwrap().as_deref(),
            Some(&b"first"[..])
        );
        let listed = b.list_records(ns).unwrap();
        assert_eq!(listed.len(), 1);
        assert_eq!((listed[0].name.as_str(), listed[0].size), (name, 5));
        // overwrite = true replaces.
        assert!(b.put_record(ns, name, b"second", true).unwrap());
        assert_eq!(
            b.get_record(ns, name).unwrap().as_deref(),
            Some(&b"second"[..])
        );
        b.delete_record(ns, name).unwrap();
        assert_eq!(b.get_record(ns, name).unwrap(), None);
        assert!(b.list_records(ns).unwrap().is_empty());
        b.delete_record(ns, name).unwrap(); // already gone: fine
    }
    // Action manifests are spread by the first two hex digits of the key; the rest are flat.
    b.put_record(Namespace::Action, &key, b"m", false).unwrap();
    let at = dir.path().join("ac").join(&key[0..2]).join(&key);
    assert_eq!(b.record_location(Namespace::Action, &key), at);
    assert_eq!(fs::read(&at).unwrap(), b"m");
    assert!(fs::metadata(&at).unwrap().permissions().readonly());
    assert_eq!(
        b.record_location(Namespace::Pin, "abcdef"),
        dir.path().join("pins/abcdef")
    );
    assert!(b.temp_files().unwrap().is_empty());
}

#[test]
fn put_record_without_overwrite_keeps_the_existing_one() {
    let dir = tempfile::tempdir().unwrap();
    let first = open(dir.path());
    let second = open(dir.path());
    let name = ActionKey([1; 32]).to_hex();
    assert!(first
        .put_record(Namespace::Action, &name, b"first writer", false)
        .unwrap());
    assert!(!second
        .put_record(Namespace::Action, &name, b"second writer", false)
        .unwrap());
    assert_eq!(
        first
            .get_record(Namespace::Action, &name)
            .unwrap()
            .as_deref(),
        Some(&b"first writer"[..])
    );
    // The loser's temporary file is gone too.
    assert!(first.temp_files().unwrap().is_empty());
    // With overwrite it is replaced.
    assert!(second
        .put_record(Namespace::Action, &name, b"second writer", true)
        .unwrap());
    assert_eq!(
        first
            .get_record(Namespace::Action, &name)
            .unwrap()
            .as_deref(),
        Some(&b"second writer"[..])
    );
}

#[test]
fn touch_record_sets_the_last_use_time() {
    let dir = tempfile::tempdir().unwrap();
    let b = open(dir.path());
    b.put_record(Namespace::Run, "r", b"x", true).unwrap();
    let path = b.record_location(Namespace::Run, "r");
    let long_ago = std::time::UNIX_EPOCH + std::time::Duration::from_secs(1_000_000);
    fs::File::open(&path)
        .unwrap()
        .set_modified(long_ago)
        .unwrap();
    assert_eq!(
        b.list_records(Namespace::Run).unwrap()[0].modified,
        1_000_000
    );
    b.touch_record(Namespace::Run, "r").unwrap();
    let modified = b.list_records(Namespace::Run).unwrap()[0].modified;
    assert!(
        modified >= super::secs(std::time::SystemTime::now()) - 60,
        "{modified}"
    );
    // Touching a missing record is an error (the caller ignores it as best effort).
    assert!(b.touch_record(Namespace::Run, "missing").is_err());
}

#[test]
fn leases_of_live_and_dead_processes() {
    let dir = tempfile::tempdir().unwrap();
    let b = open(dir.path());
    let me = process::current();
    let key = ActionKey([3; 32]);
    let blob = put(&b, b"leased on put");
    b.lease(&[key], &[]).unwrap();
    b.lease(&[key], &[blob]).unwrap(); // already held: not written twice

    // A lease left behind by a writer that was killed, on this host.
    let dead = killed_pid();
    let dead_key = ActionKey([4; 32]);
    fs::write(
        dir.path().join("leases/dead.lease"),
        format!(
            "cycomatch-lease 1 host={} pid={dead} start=0\na {}\nb {}\nb 12",
            me.host,
            dead_key.to_hex(),
            blob.to_hex()
        ),
    )
    .unwrap();
    // One of another host (cannot be checked: live while young), and one cut off in its header.
    fs::write(
        dir.path().join("leases/far.lease"),
        "cycomatch-lease 1 host=some-other-host pid=1 start=0\n",
    )
    .unwrap();
    fs::write(dir.path().join("leases/torn.lease"), "cycomatch-le").unwrap();

    let mut leases = b.leases().unwrap();
    leases.sort_by(|x, y| x.id.cmp(&y.id));
    assert_eq!(leases.len(), 4, "{leases:?}");
    let by_id = |id: &str| leases.iter().find(|l| l.id == id).unwrap();

    let d = by_id("dead.lease");
    assert!(!d.live, "a killed process's lease must not count as live");
    assert_eq!((d.host.as_str(), d.pid), (me.host.as_str(), dead));
    assert_eq!(d.keys, vec![dead_key]);
    assert_eq!(d.blobs, vec![blob], "the torn last line is skipped");

    assert!(by_id("far.lease").live);
    let torn = by_id("torn.lease");
    assert!(!torn.live && torn.pid == 0);

    let mine = leases
        .iter()
        .find(|l| l.id.ends_with(".lease") && l.pid == me.pid)
        .expect("this process's lease");
    assert!(mine.live);
    assert!(mine.id.starts_with(&format!("{}-{}-", me.host, me.pid)));
    assert_eq!(mine.keys, vec![key]);
    assert_eq!(mine.blobs, vec![blob], "held once, listed once");

    b.delete_lease("dead.lease").unwrap();
    b.delete_lease("dead.lease").unwrap();
    assert_eq!(b.leases().unwrap().len(), 3);

    // Releasing removes this process's lease file; a new lease starts a new one.
    b.release_leases().unwrap();
    assert!(b.leases().unwrap().iter().all(|l| l.pid != me.pid));
    b.lease(&[key], &[]).unwrap();
    assert_eq!(
        b.leases()
            .unwrap()
            .iter()
            .filter(|l| l.pid == me.pid)
            .map(|l| l.keys.clone())
            .collect::<Vec<_>>(),
        vec![vec![key]]
    );
    // Dropping the store releases too.
    drop(b);
    let after = open(dir.path()).leases().unwrap();
    assert!(after.iter().all(|l| l.pid != me.pid), "{after:?}");
}

#[test]
fn temp_files_of_a_killed_writer_are_stale_and_deletable() {
    let dir = tempfile::tempdir().unwrap();
    let b = open(dir.path());
    let me = process::current();
    let dead = killed_pid();
    let left = format!("{dead}-{}-0-123.tmp", me.host);
    fs::write(dir.path().join("tmp").join(&left), b"half a blob").unwrap();
    // A write of this (live) process in progress, and one of a process on another host.
    let mine = format!("{}-{}-0-456.tmp", me.pid, me.host);
    fs::write(dir.path().join("tmp").join(&mine), b"in progress").unwrap();
    let far = format!("{dead}-some_other_host-0-789.tmp");
    fs::write(dir.path().join("tmp").join(&far), b"?").unwrap();

    let mut temps = b.temp_files().unwrap();
    temps.sort_by(|x, y| x.name.cmp(&y.name));
    let stale = |name: &str| temps.iter().find(|t| t.name == name).unwrap().stale;
    assert_eq!(temps.len(), 3, "{temps:?}");
    assert!(stale(&left), "the killed writer's file is stale");
    assert!(!stale(&mine), "a live writer's file is not");
    assert!(!stale(&far), "another host's young file is not");
    assert_eq!(temps.iter().find(|t| t.name == left).unwrap().size, 11);

    b.delete_temp(&left).unwrap();
    assert!(!dir.path().join("tmp").join(&left).exists());
    b.delete_temp(&left).unwrap(); // already gone: fine
    let names: Vec<String> = b
        .temp_files()
        .unwrap()
        .into_iter()
        .map(|t| t.name)
        .collect();
    assert_eq!(names.len(), 2);
    assert!(!names.contains(&left));
}
