//! `claims/<key hex>.claim`: which process is computing which entry (claim.rs has the concept).
//!
//! ```text
//! cycomatch-claim 1 host=<host> pid=<pid> start=<ticks> since=<unix secs> nonce=<unique>
//! ```
//!
//! A claim is made complete in `tmp/` and hard-linked into place: link(2) fails when the name
//! exists, so of two processes claiming at once exactly one succeeds, and nobody ever reads a
//! half-written claim. Its modification time is the heartbeat: a thread of the holding process
//! touches every claim it holds each `heartbeat_period`. A stale claim is taken over by renaming
//! it aside (only one process can move a given file) and claiming afresh; if what was moved turns
//! out not to be the claim judged stale (its holder replaced it meanwhile), it is linked back.

use std::collections::HashMap;
use std::fs::{self, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, Weak};
use std::time::SystemTime;

use super::{not_found, remove_if_present, secs, unique_suffix, LocalBackend};
use crate::claim::{heartbeat_period, stale_after, ClaimHolder, ClaimInfo, ClaimOutcome};
use crate::digest::ActionKey;
use crate::error::{io_err, Result};
use crate::process;

/// The claims this backend holds, by key: the file and the nonce that makes it ours.
#[derive(Default)]
pub(super) struct HeldClaims {
    held: HashMap<ActionKey, (PathBuf, String)>,
    heartbeat_running: bool,
}

/// A claim file's fields.
#[derive(Clone, Debug, PartialEq, Eq)]
struct ParsedClaim {
    host: String,
    pid: u32,
    start: u64,
    since: u64,
    nonce: String,
}

fn parse(text: &str) -> Option<ParsedClaim> {
    let mut fields = text.lines().next()?.split_whitespace();
    if fields.next()? != "cycomatch-claim" || fields.next()? != "1" {
        return None;
    }
    let (mut host, mut pid, mut start, mut since, mut nonce) = (None, None, None, None, None);
    for f in fields {
        if let Some((name, value)) = f.split_once('=') {
            match name {
                "host" => host = Some(value.to_string()),
                "pid" => pid = value.parse().ok(),
                "start" => start = value.parse().ok(),
                "since" => since = value.parse().ok(),
                "nonce" => nonce = Some(value.to_string()),
                _ => {}
            }
        }
    }
    Some(ParsedClaim {
        host: host?,
        pid: pid?,
        start: start?,
        since: since?,
        nonce: nonce?,
    })
}

fn claim_path(b: &LocalBackend, key: &ActionKey) -> PathBuf {
    b.root
        .join("claims")
        .join(format!("{}.claim", key.to_hex()))
}

/// Write our claim in `tmp/` and link it into place; `Ok(false)` when a claim exists there.
fn try_link(b: &LocalBackend, path: &Path, nonce: &str) -> Result<bool> {
    let me = process::current();
    let text = format!(
        "cycomatch-claim 1 host={} pid={} start={} since={} nonce={nonce}\n",
        me.host,
        me.pid,
        me.start,
        secs(SystemTime::now())
    );
    let tmp = b
        .root
        .join("tmp")
        .join(format!("{}-{}-{}.tmp", me.pid, me.host, unique_suffix()));
    let written = OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .and_then(|mut f| f.write_all(text.as_bytes()));
    if let Err(e) = written {
        let _ = fs::remove_file(&tmp);
        return Err(io_err(&tmp)(e));
    }
    let linked = match fs::hard_link(&tmp, path) {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => Ok(false),
        Err(e) => Err(io_err(path)(e)),
    };
    remove_if_present(&tmp)?;
    linked
}

/// What is in the claim at `path` now: `None` when there is none (released meanwhile).
/// A file that does not parse is reported with empty fields and judged by its age alone.
fn read(path: &Path) -> Result<Option<(String, Option<ParsedClaim>, u64)>> {
    let text = match fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if not_found(&e) => return Ok(None),
        Err(e) => return Err(io_err(path)(e)),
    };
    let age = match fs::metadata(path) {
        Ok(meta) => meta
            .modified()
            .ok()
            .and_then(|m| SystemTime::now().duration_since(m).ok())
            .map(|d| d.as_secs())
            .unwrap_or(0),
        Err(e) if not_found(&e) => return Ok(None),
        Err(e) => return Err(io_err(path)(e)),
    };
    let parsed = parse(&text);
    Ok(Some((text, parsed, age)))
}

fn holder(parsed: &Option<ParsedClaim>, silent_for: u64) -> ClaimHolder {
    match parsed {
        Some(p) => ClaimHolder {
            host: p.host.clone(),
            pid: p.pid,
            since: p.since,
            silent_for,
        },
        None => ClaimHolder {
            host: "unknown".into(),
            pid: 0,
            since: 0,
            silent_for,
        },
    }
}

/// Whether a claim has been abandoned: its holder is a dead process of this host, or its
/// heartbeat is older than the stale timeout.
fn is_stale(parsed: &Option<ParsedClaim>, silent_for: u64) -> bool {
    if silent_for > stale_after().as_secs() {
        return true;
    }
    match parsed {
        Some(p) => p.host == process::current().host && !process::is_alive(&p.host, p.pid, p.start),
        None => false,
    }
}

pub(super) fn claim(b: &LocalBackend, key: &ActionKey) -> Result<ClaimOutcome> {
    let path = claim_path(b, key);
    let dir = b.root.join("claims");
    fs::create_dir_all(&dir).map_err(io_err(&dir))?;
    let nonce = unique_suffix();
    let mut taken_over = None;
    // Each pass either links our claim, finds a live holder, or moves a stale claim aside; a
    // few passes cover the races of several processes taking over at once.
    for _ in 0..4 {
        if try_link(b, &path, &nonce)? {
            hold(b, key, path, nonce);
            return Ok(ClaimOutcome::Acquired { taken_over });
        }
        let Some((text, parsed, silent_for)) = read(&path)? else {
            continue; // released between our link and our read: try again
        };
        if !is_stale(&parsed, silent_for) {
            return Ok(ClaimOutcome::HeldBy(holder(&parsed, silent_for)));
        }
        let aside = b
            .root
            .join("tmp")
            .join(format!("stale-claim-{}.tmp", unique_suffix()));
        match fs::rename(&path, &aside) {
            Ok(()) => {}
            Err(e) if not_found(&e) => continue, // another process moved it first
            Err(e) => return Err(io_err(&path)(e)),
        }
        let moved = fs::read_to_string(&aside).unwrap_or_default();
        if moved != text {
            // Not the claim judged stale: its holder (or a taker) replaced it. Put it back.
            let _ = fs::hard_link(&aside, &path);
            remove_if_present(&aside)?;
            continue;
        }
        remove_if_present(&aside)?;
        taken_over = Some(holder(&parsed, silent_for));
    }
    // Still contended after several passes: whoever holds it now is live.
    match read(&path)? {
        Some((_, parsed, silent_for)) => Ok(ClaimOutcome::HeldBy(holder(&parsed, silent_for))),
        None => Ok(ClaimOutcome::HeldBy(holder(&None, 0))),
    }
}

/// Record a claim as ours and make sure the heartbeat runs.
fn hold(b: &LocalBackend, key: &ActionKey, path: PathBuf, nonce: String) {
    let mut held = b.claims.lock().unwrap_or_else(|p| p.into_inner());
    held.held.insert(*key, (path, nonce));
    if !held.heartbeat_running {
        held.heartbeat_running = true;
        let weak = Arc::downgrade(&b.claims);
        std::thread::Builder::new()
            .name("cycomatch-claims".into())
            .spawn(move || heartbeat(weak))
            .map(|_| ())
            .unwrap_or_else(|_| held.heartbeat_running = false);
    }
}

/// Touch every held claim each period, until the backend is dropped.
fn heartbeat(claims: Weak<Mutex<HeldClaims>>) {
    loop {
        std::thread::sleep(heartbeat_period());
        let Some(claims) = claims.upgrade() else {
            return;
        };
        let held = claims.lock().unwrap_or_else(|p| p.into_inner());
        let now = SystemTime::now();
        for (path, _) in held.held.values() {
            // A claim taken over by another process (ours looked silent) is theirs now; touching
            // it does no harm, and our release leaves it alone (the nonce differs).
            if let Ok(f) = fs::File::options().append(true).open(path) {
                let _ = f.set_modified(now);
            }
        }
    }
}

/// Remove our claim on `key`, if the file there is still ours.
pub(super) fn release(b: &LocalBackend, key: &ActionKey) -> Result<()> {
    let entry = b
        .claims
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .held
        .remove(key);
    if let Some((path, nonce)) = entry {
        release_file(&path, &nonce)?;
    }
    Ok(())
}

fn release_file(path: &Path, nonce: &str) -> Result<()> {
    if let Some((_, Some(p), _)) = read(path)? {
        if p.nonce == nonce && p.pid == process::current().pid {
            remove_if_present(path)?;
        }
    }
    Ok(())
}

/// Release every claim this backend holds (when it is dropped).
pub(super) fn release_all(b: &LocalBackend) {
    let held: Vec<(PathBuf, String)> = b
        .claims
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .held
        .drain()
        .map(|(_, v)| v)
        .collect();
    for (path, nonce) in held {
        let _ = release_file(&path, &nonce);
    }
}

/// Every claim in the store, with whether it is stale (for `status` and gc).
pub(super) fn list(b: &LocalBackend) -> Result<Vec<ClaimInfo>> {
    let mut files = Vec::new();
    LocalBackend::list_dir_files(&b.root.join("claims"), 0, &mut files)?;
    let mut out = Vec::new();
    for (path, _) in files {
        let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
            continue;
        };
        let Some(key) = name.strip_suffix(".claim") else {
            continue;
        };
        if let Some((_, parsed, silent_for)) = read(&path)? {
            let stale = is_stale(&parsed, silent_for);
            out.push(ClaimInfo {
                key: key.to_string(),
                holder: holder(&parsed, silent_for),
                stale,
            });
        }
    }
    Ok(out)
}

/// Remove a stale claim named by key hex (gc), unless it was replaced by a live one meanwhile.
pub(super) fn delete_stale(b: &LocalBackend, key_hex: &str) -> Result<()> {
    let path = b.root.join("claims").join(format!("{key_hex}.claim"));
    if let Some((_, parsed, silent_for)) = read(&path)? {
        if is_stale(&parsed, silent_for) {
            remove_if_present(&path)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::Backend;

    fn key(n: u8) -> ActionKey {
        ActionKey::from_hex(&format!("{:064x}", n)).unwrap()
    }

    /// A claim file as another process would have written it.
    fn write_foreign(b: &LocalBackend, key: &ActionKey, host: &str, pid: u32) -> PathBuf {
        let path = claim_path(b, key);
        fs::create_dir_all(path.parent().unwrap()).unwrap();
        fs::write(
            &path,
            format!("cycomatch-claim 1 host={host} pid={pid} start=1 since=5 nonce=x\n"),
        )
        .unwrap();
        path
    }

    #[test]
    fn a_second_store_sees_the_first_ones_claim_until_it_is_released() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (
            LocalBackend::open(dir.path()).unwrap(),
            LocalBackend::open(dir.path()).unwrap(),
        );
        let k = key(1);
        assert_eq!(
            a.claim(&k).unwrap(),
            ClaimOutcome::Acquired { taken_over: None }
        );
        match b.claim(&k).unwrap() {
            // Our own process holds it: it is alive, so the claim is live.
            ClaimOutcome::HeldBy(h) => assert_eq!(h.pid, std::process::id()),
            other => panic!("a held claim was granted twice: {other:?}"),
        }
        // b holds nothing, so its release must not remove a's claim.
        b.release_claim(&k).unwrap();
        assert!(claim_path(&a, &k).exists());
        a.release_claim(&k).unwrap();
        assert!(!claim_path(&a, &k).exists());
        assert_eq!(
            b.claim(&k).unwrap(),
            ClaimOutcome::Acquired { taken_over: None }
        );
        drop(b);
        assert!(
            !claim_path(&a, &k).exists(),
            "a dropped store releases its claims"
        );
    }

    #[test]
    fn a_dead_processs_claim_is_taken_over_at_once() {
        let dir = tempfile::tempdir().unwrap();
        let b = LocalBackend::open(dir.path()).unwrap();
        let k = key(2);
        // A process that ran and exited: its pid is dead (or reused, with another start time).
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        child.wait().unwrap();
        write_foreign(&b, &k, &process::current().host, pid);
        match b.claim(&k).unwrap() {
            ClaimOutcome::Acquired {
                taken_over: Some(h),
            } => assert_eq!(h.pid, pid),
            other => panic!("a dead holder's claim was not taken over: {other:?}"),
        }
        let text = fs::read_to_string(claim_path(&b, &k)).unwrap();
        assert!(text.contains(&format!("pid={} ", std::process::id())));
    }

    #[test]
    fn another_hosts_claim_counts_until_its_heartbeat_is_silent_too_long() {
        let dir = tempfile::tempdir().unwrap();
        let b = LocalBackend::open(dir.path()).unwrap();
        let k = key(3);
        let path = write_foreign(&b, &k, "some-other-host", 4242);
        match b.claim(&k).unwrap() {
            ClaimOutcome::HeldBy(h) => {
                assert_eq!((h.host.as_str(), h.pid), ("some-other-host", 4242))
            }
            other => panic!("a fresh foreign claim was taken over: {other:?}"),
        }
        let silent = SystemTime::now() - stale_after() - std::time::Duration::from_secs(5);
        fs::File::options()
            .append(true)
            .open(&path)
            .unwrap()
            .set_modified(silent)
            .unwrap();
        match b.claim(&k).unwrap() {
            ClaimOutcome::Acquired {
                taken_over: Some(h),
            } => assert_eq!(h.host, "some-other-host"),
            other => panic!("a silent claim was not taken over: {other:?}"),
        }
    }

    #[test]
    fn the_heartbeat_keeps_a_held_claim_fresh() {
        let dir = tempfile::tempdir().unwrap();
        let b = LocalBackend::open(dir.path()).unwrap();
        let k = key(4);
        b.claim(&k).unwrap();
        let path = claim_path(&b, &k);
        let old = SystemTime::now() - std::time::Duration::from_secs(3600);
        fs::File::options()
            .append(true)
            .open(&path)
            .unwrap()
            .set_modified(old)
            .unwrap();
        std::thread::sleep(heartbeat_period() * 2);
        let age = SystemTime::now()
            .duration_since(fs::metadata(&path).unwrap().modified().unwrap())
            .unwrap();
        assert!(
            age < heartbeat_period() * 2,
            "the heartbeat did not touch the claim (age {age:?})"
        );
    }

    #[test]
    fn of_many_concurrent_claimants_exactly_one_acquires() {
        let dir = tempfile::tempdir().unwrap();
        let k = key(5);
        let stores: Vec<LocalBackend> = (0..8)
            .map(|_| LocalBackend::open(dir.path()).unwrap())
            .collect();
        let acquired = std::thread::scope(|s| {
            let handles: Vec<_> = stores
                .iter()
                .map(|b| s.spawn(move || b.claim(&k).unwrap()))
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap())
                .filter(|o| matches!(o, ClaimOutcome::Acquired { .. }))
                .count()
        });
        // Wait: every claimant is this live process, so nobody takes another's claim over.
        assert_eq!(acquired, 1);
    }

    #[test]
    fn gc_removes_only_stale_claims() {
        let dir = tempfile::tempdir().unwrap();
        let b = LocalBackend::open(dir.path()).unwrap();
        let (live, dead) = (key(6), key(7));
        b.claim(&live).unwrap();
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        child.wait().unwrap();
        write_foreign(&b, &dead, &process::current().host, pid);
        let listed = list(&b).unwrap();
        assert_eq!(listed.len(), 2);
        for c in &listed {
            delete_stale(&b, &c.key).unwrap();
            assert_eq!(c.stale, c.key == dead.to_hex());
        }
        assert!(claim_path(&b, &live).exists());
        assert!(!claim_path(&b, &dead).exists());
    }
}
