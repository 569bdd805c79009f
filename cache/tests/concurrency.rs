//! Two processes share one store at once: writing the same keys (racing on every one) and their own
//! keys. Both finish, they agree on every shared entry, and the store verifies clean.

mod common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use cycomatch_cache::{ActionKey, Store};

const MAX_LEN: i64 = 60_000;
const SHARED: i64 = 24;
const OWN: i64 = 8;

#[test]
#[ignore = "helper: run by `two_processes_share_one_store` in a child process"]
fn child_sharer() {
    let (Some(dir), Ok(who)) = (
        std::env::var_os("CYCO_TEST_SHARE"),
        std::env::var("CYCO_TEST_WHO"),
    ) else {
        eprintln!("child_sharer is a helper for the concurrency test; nothing to do");
        return;
    };
    let dir = std::path::PathBuf::from(dir);
    let store = Store::open(&dir).unwrap();
    // Start together: wait for the parent's go file.
    let t0 = Instant::now();
    while !dir.join("go").exists() {
        assert!(t0.elapsed() < Duration::from_secs(30), "no go signal");
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut out = String::new();
    for i in 0..SHARED {
        let m = common::ensure_entry(&store, i, 0, "shared", MAX_LEN);
        common::check_entry(&store, &m, MAX_LEN);
        out.push_str(&format!("{} {}\n", m.key, m.outputs["data"].digest));
    }
    for i in 0..OWN {
        let m = common::ensure_entry(&store, i, 7, &who, MAX_LEN);
        common::check_entry(&store, &m, MAX_LEN);
    }
    std::fs::write(dir.join(format!("result-{who}")), out).unwrap();
}

#[test]
fn two_processes_share_one_store() {
    let dir = common::scratch();
    let children: Vec<_> = ["p", "q"]
        .iter()
        .map(|who| {
            Command::new(std::env::current_exe().unwrap())
                .args(["--ignored", "--exact", "child_sharer", "--test-threads=1"])
                .env("CYCO_TEST_SHARE", dir.path())
                .env("CYCO_TEST_WHO", who)
                .stdout(Stdio::null())
                .spawn()
                .unwrap()
        })
        .collect();
    std::thread::sleep(Duration::from_millis(200));
    std::fs::write(dir.path().join("go"), b"").unwrap();
    for mut c in children {
        assert!(c.wait().unwrap().success(), "a writer failed");
    }
    let p = std::fs::read_to_string(dir.path().join("result-p")).unwrap();
    let q = std::fs::read_to_string(dir.path().join("result-q")).unwrap();
    assert_eq!(p, q, "the processes disagree on shared entries");
    assert_eq!(p.lines().count(), SHARED as usize);

    let store = Store::open(dir.path()).unwrap();
    assert!(store.verify(false).unwrap().is_clean());
    let entries = store.list().unwrap();
    assert_eq!(entries.len(), (SHARED + 2 * OWN) as usize);
    for e in entries {
        let m = store.lookup(&e.key).unwrap().hit().unwrap();
        common::check_entry(&store, &m, MAX_LEN);
    }
    for line in p.lines() {
        let key = ActionKey::from_hex(line.split(' ').next().unwrap()).unwrap();
        assert!(store.lookup(&key).unwrap().hit().is_some());
    }
    assert_eq!(
        store.du().unwrap().temp_count,
        0,
        "a finished writer left a temp file"
    );
}
