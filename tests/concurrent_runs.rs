//! Two runs on one store share the work: each stage instance is computed once in total (one more
//! at most, where two processes raced for the same entry), and both get the results a run alone
//! gets. A run killed with SIGKILL leaves claims behind that the next run takes over at once (its
//! holder is a dead process of this host), without waiting for the heartbeat timeout.

use serde_json::Value;
use std::path::Path;
use std::process::{Child, Command, Stdio};

mod common;

use common::SMALL_DEMO as SMALL;

fn run_command(dir: &Path, store: &Path) -> Command {
    std::fs::create_dir_all(dir).unwrap();
    let mut c = Command::new(env!("CARGO_BIN_EXE_cycomatch"));
    c.current_dir(dir)
        .args(["run", "--quiet", "--json"])
        .args(SMALL)
        .env("CYCOMATCH_CACHE", store)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    c
}

fn finish(child: Child) -> Value {
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "run failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Per stage: (computed, computed + cached).
fn counts(v: &Value) -> Vec<(String, u64, u64)> {
    v["stages"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(stage, c)| {
            let computed = c["computed"].as_u64().unwrap();
            (
                stage.clone(),
                computed,
                computed + c["cached"].as_u64().unwrap(),
            )
        })
        .collect()
}

#[test]
fn two_concurrent_cold_runs_compute_each_instance_once() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let alone = finish(
        run_command(&d.join("alone"), &d.join("store-alone"))
            .spawn()
            .unwrap(),
    );
    let store = d.join("shared");
    let a = run_command(&d.join("a"), &store).spawn().unwrap();
    let b = run_command(&d.join("b"), &store).spawn().unwrap();
    let (a, b) = (finish(a), finish(b));
    let (ca, cb) = (counts(&a), counts(&b));
    // A task retried while another process computed one of its entries counts each hit once.
    let needed: Vec<(String, u64)> = counts(&alone).into_iter().map(|(s, _, n)| (s, n)).collect();
    for c in [&ca, &cb] {
        let seen: Vec<(String, u64)> = c.iter().map(|(s, _, n)| (s.clone(), *n)).collect();
        assert_eq!(seen, needed, "each run uses each instance once");
    }
    let mut instances = 0;
    let mut computed = 0;
    for ((stage, computed_a, n_a), (stage_b, computed_b, n_b)) in ca.iter().zip(&cb) {
        assert_eq!(
            (stage, n_a),
            (stage_b, n_b),
            "both runs need the same instances"
        );
        instances += n_a;
        computed += computed_a + computed_b;
    }
    assert!(
        computed >= instances && computed <= instances + 1,
        "{computed} instances computed for {instances} needed: a {ca:?}, b {cb:?}"
    );
    // Both computed some of it, and each took the other's share from the store.
    let waited = |v: &Value| v["claims"]["waited_for"].as_array().unwrap().len();
    assert!(
        waited(&a) + waited(&b) > 0,
        "neither run met the other's claims"
    );
    for v in [&a, &b] {
        assert_eq!(v["evaluation"], alone["evaluation"]);
        assert!(v["claims"]["taken_over"].as_array().unwrap().is_empty());
    }
    let claims = std::fs::read_dir(store.join("claims")).unwrap().count();
    assert_eq!(
        claims, 0,
        "claims are released when their entries are stored"
    );
}

#[test]
fn a_killed_runs_claims_are_taken_over_without_waiting_for_the_timeout() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let alone = finish(
        run_command(&d.join("alone"), &d.join("store-alone"))
            .spawn()
            .unwrap(),
    );
    // Kill a cold run while it holds a claim; the kill may land between two entries, so try a
    // few fresh stores until one is left with a claim.
    for attempt in 0..8 {
        let store = d.join(format!("store-{attempt}"));
        let claims = store.join("claims");
        let mut victim = run_command(&d.join(format!("victim-{attempt}")), &store)
            .spawn()
            .unwrap();
        let victim_pid = victim.id();
        let started = std::time::Instant::now();
        while started.elapsed().as_secs() < 60 {
            let held = std::fs::read_dir(&claims).map_or(0, |r| r.count());
            if held > 0 {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        victim.kill().unwrap();
        victim.wait().unwrap();
        let left = std::fs::read_dir(&claims).map_or(0, |r| r.count());
        if left == 0 {
            continue;
        }
        // The stale timeout is an hour here: only the dead holder's pid can free its claims.
        let after = finish(
            run_command(&d.join(format!("after-{attempt}")), &store)
                .env("CYCOMATCH_CLAIM_STALE_SECS", "3600")
                .spawn()
                .unwrap(),
        );
        assert_eq!(after["evaluation"], alone["evaluation"]);
        let taken = after["claims"]["taken_over"].as_array().unwrap();
        if taken.is_empty() {
            // Killed between committing an entry and releasing its claim: nothing to take over.
            continue;
        }
        for t in taken {
            assert_eq!(t["holder"]["pid"].as_u64(), Some(victim_pid as u64));
        }
        return;
    }
    panic!("in 8 attempts, no claim left by a killed run was taken over");
}
