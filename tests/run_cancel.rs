//! Cancelling a run through the run service (`run::RunOptions::cancel`): the run stops with
//! `EngineError::Cancelled` soon after the token is set, the store stays valid, and the next
//! run completes from what was stored, with the same evaluation as a run never interrupted.

mod common;

use cycomatch::run::{execute, is_cancelled, CancelToken, RunOptions};
use std::path::Path;
use std::time::{Duration, Instant};

/// The small demo's `--set` values, with the store and the export folder under `dir`.
fn args(dir: &Path) -> Vec<String> {
    let mut args: Vec<String> = common::SMALL_DEMO
        .iter()
        .filter(|s| **s != "--set")
        .map(|s| s.to_string())
        .collect();
    args.extend([
        format!("cache.dir={}", dir.join("store").display()),
        format!("export.dir={}", dir.join("out").display()),
    ]);
    args
}

/// How many entries the store under `dir` holds so far.
fn entries(dir: &Path) -> usize {
    let ac = dir.join("store").join("ac");
    let Ok(shards) = std::fs::read_dir(ac) else {
        return 0;
    };
    shards
        .flatten()
        .map(|d| std::fs::read_dir(d.path()).map_or(0, |f| f.count()))
        .sum()
}

fn computed(x: &cycomatch::run::Executed) -> usize {
    x.engine
        .counts
        .snapshot()
        .values()
        .map(|c| c.computed)
        .sum()
}

#[test]
fn a_cancelled_run_stops_and_the_next_run_completes_it() {
    let tmp = tempfile::tempdir().unwrap();
    let (interrupted, whole) = (tmp.path().join("interrupted"), tmp.path().join("whole"));
    let token = CancelToken::new();
    let watcher = {
        let (token, dir) = (token.clone(), interrupted.clone());
        std::thread::spawn(move || {
            // Cancel once the run has stored something, so that it stops half-way.
            let started = Instant::now();
            while entries(&dir) == 0 && started.elapsed() < Duration::from_secs(120) {
                std::thread::sleep(Duration::from_millis(5));
            }
            token.cancel();
            Instant::now()
        })
    };
    let options = RunOptions {
        cancel: Some(token.clone()),
        ..RunOptions::default()
    };
    let r = execute(None, &args(&interrupted), &options);
    let cancelled_at = watcher.join().unwrap();
    let stopped_after = cancelled_at.elapsed();
    let e = match r {
        Err(e) => e,
        Ok(_) => panic!("the run finished before it was cancelled"),
    };
    assert!(is_cancelled(&e), "a clear Cancelled error: {e:#}");
    assert!(e.to_string().contains("cancelled"), "{e}");
    assert!(
        stopped_after < Duration::from_secs(60),
        "the running stages finish, no new one starts: {stopped_after:?}"
    );
    let stored = entries(&interrupted);
    assert!(stored > 0, "what finished is stored");

    // The store is valid: every blob and record checks.
    let store =
        cycomatch::run::store::open_for_inspection(&interrupted.join("store"), None).unwrap();
    let report = store.verify(false).unwrap();
    assert!(report.issues.is_empty(), "{:?}", report.issues);
    drop(store);

    let resumed = execute(None, &args(&interrupted), &RunOptions::default()).unwrap();
    let uninterrupted = execute(None, &args(&whole), &RunOptions::default()).unwrap();
    assert!(
        computed(&resumed) < computed(&uninterrupted),
        "the resumed run reuses what the cancelled one stored: {} of {}",
        computed(&resumed),
        computed(&uninterrupted)
    );
    assert_eq!(
        resumed.evaluate().unwrap(),
        uninterrupted.evaluate().unwrap(),
        "the same evaluation as an uninterrupted run"
    );
    // And the same maps, bit for bit.
    for (m, n) in resumed.methods.iter().zip(&uninterrupted.methods) {
        assert_eq!(m.name, n.name);
        for (a, b) in m.maps.iter().zip(&n.maps) {
            assert_eq!(a.map(), b.map(), "{}", m.name);
        }
    }
}
