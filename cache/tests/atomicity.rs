//! A writer process killed with SIGKILL at many instants never leaves anything that is served as
//! valid: after every kill the store verifies clean (apart from stale temporary files, which gc
//! removes), every entry it lists hits and holds exactly the bytes its parameters prescribe, and a
//! rerun completes.
//!
//! The writer is this test binary re-executed (`current_exe`) with `CYCO_TEST_WRITER` set, running
//! the ignored helper test `child_writer`.

mod common;

use std::process::{Command, Stdio};
use std::time::Duration;

use cycomatch_cache::{GcOptions, Store};

const MAX_LEN: i64 = 4_000_000; // up to 16 MB per array, so many kills land inside a write
const ENTRIES: i64 = 12;

/// Helper run in the child process: writes entries forever (rounds 1, 2, ...), or, with
/// `CYCO_TEST_FINISH`, writes round 0 completely and exits.
#[test]
#[ignore = "helper: run by `killed_writer_never_leaves_a_corrupt_entry` in a child process"]
fn child_writer() {
    let Some(dir) = std::env::var_os("CYCO_TEST_WRITER") else {
        eprintln!("child_writer is a helper for the atomicity test; nothing to do");
        return;
    };
    let store = Store::open(std::path::Path::new(&dir)).unwrap();
    if std::env::var_os("CYCO_TEST_FINISH").is_some() {
        for i in 0..ENTRIES {
            common::ensure_entry(&store, i, 0, "w", MAX_LEN);
        }
        return;
    }
    let start: i64 = std::env::var("CYCO_TEST_ROUND").unwrap().parse().unwrap();
    for round in start.. {
        for i in 0..ENTRIES {
            common::ensure_entry(&store, i, round, "w", MAX_LEN);
        }
    }
}

fn spawn_writer(dir: &std::path::Path, finish: bool, round: u32) -> std::process::Child {
    let mut cmd = Command::new(std::env::current_exe().unwrap());
    cmd.args(["--ignored", "--exact", "child_writer", "--test-threads=1"])
        .env("CYCO_TEST_WRITER", dir)
        .env("CYCO_TEST_ROUND", (1 + round * 1000).to_string())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit());
    if finish {
        cmd.env("CYCO_TEST_FINISH", "1");
    }
    cmd.spawn().unwrap()
}

/// Everything listed hits and holds what it must; full verification finds nothing.
fn check_store(dir: &std::path::Path) -> usize {
    let store = Store::open(dir).unwrap();
    let report = store.verify(false).unwrap();
    assert!(report.is_clean(), "after a kill: {:?}", report.issues);
    let entries = store.list().unwrap();
    for e in &entries {
        let m = store
            .lookup(&e.key)
            .unwrap()
            .hit()
            .unwrap_or_else(|| panic!("listed entry {} is not a hit", e.key));
        common::check_entry(&store, &m, MAX_LEN);
    }
    entries.len()
}

#[test]
fn killed_writer_never_leaves_a_corrupt_entry() {
    let dir = common::scratch();
    let kills = 24;
    let mut stale_temps_seen = 0;
    let mut temps_collected = 0;
    for k in 0..kills {
        let mut child = spawn_writer(dir.path(), false, k);
        // Delays from 15 to ~250 ms in an irregular order, so kills fall at many points of a write.
        let ms = 15 + (k as u64 * 37) % 240;
        std::thread::sleep(Duration::from_millis(ms));
        if let Ok(Some(status)) = child.try_wait() {
            panic!("writer exited on its own before the kill: {status}");
        }
        child.kill().unwrap(); // SIGKILL on Unix
        child.wait().unwrap();
        check_store(dir.path());
        let store = Store::open(dir.path()).unwrap();
        stale_temps_seen += store.du().unwrap().temp_count;
        // Keep the store small: nothing is rooted, the killed writer's lease is dead.
        if k % 4 == 3 {
            temps_collected += store.gc(GcOptions::default()).unwrap().deleted_temp.len();
            assert_eq!(
                store.list().unwrap().len(),
                0,
                "gc kept entries of a dead writer"
            );
        }
    }
    // The kills really did interrupt writes (otherwise this test proves nothing).
    assert!(
        stale_temps_seen >= kills as u64 / 4,
        "only {stale_temps_seen} interrupted writes"
    );

    assert!(
        temps_collected > 0,
        "gc must see the killed writers' temp files as stale"
    );
    let store = Store::open(dir.path()).unwrap();
    let status = spawn_writer(dir.path(), true, 0).wait().unwrap();
    assert!(status.success(), "rerun failed: {status}");
    for i in 0..ENTRIES {
        let m = store
            .lookup(&common::desc(i, 0, "w").key())
            .unwrap()
            .hit()
            .unwrap();
        common::check_entry(&store, &m, MAX_LEN);
    }
    store.record_run("writer", &[]).unwrap();
    store.gc(GcOptions::default()).unwrap();
    let du = store.du().unwrap();
    assert_eq!(du.temp_count, 0, "gc left stale temp files");
    assert!(check_store(dir.path()) >= ENTRIES as usize);
}
