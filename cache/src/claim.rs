//! Claims: which process is computing an action right now, so that concurrent runs on one store
//! share work instead of repeating it.
//!
//! Before computing a missing entry, a process claims its action key. A claim names its holder
//! (host, pid, process start time) and is kept fresh by a heartbeat while the holder computes.
//! Another process that needs the same key sees the claim, works on something else, and takes the
//! result from the store once the holder has written it. A claim is *stale* — and the next process
//! that needs the key takes it over — when its holder is a dead process of this host, or when its
//! heartbeat has been silent for longer than [`stale_after`] (a holder on another host, or one that
//! hangs). There is no global lock, and claims are advisory: the store's first-writer-wins commit
//! stays what makes results correct; a claim only saves the duplicated work (at worst, two
//! processes that take over the same stale claim at the same instant both compute it).

use std::time::Duration;

use serde::Serialize;

use crate::backend::Backend;
use crate::digest::ActionKey;
use crate::error::Result;
use crate::store::Store;

/// Seconds of heartbeat silence after which a claim counts as abandoned (`CYCOMATCH_CLAIM_STALE_SECS`
/// overrides the default).
pub const CLAIM_STALE_ENV: &str = "CYCOMATCH_CLAIM_STALE_SECS";
const DEFAULT_STALE_SECS: u64 = 30;

/// How long a claim may go without a heartbeat before another process takes it over: 30 s unless
/// `CYCOMATCH_CLAIM_STALE_SECS` gives a positive number of seconds.
pub fn stale_after() -> Duration {
    let secs = std::env::var(CLAIM_STALE_ENV)
        .ok()
        .and_then(|v| v.trim().parse::<u64>().ok())
        .filter(|&s| s > 0)
        .unwrap_or(DEFAULT_STALE_SECS);
    Duration::from_secs(secs)
}

/// How often a holder refreshes its claims: often enough that a live holder is never mistaken
/// for a silent one.
pub fn heartbeat_period() -> Duration {
    (stale_after() / 6).max(Duration::from_millis(200))
}

/// The process named in a claim.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct ClaimHolder {
    pub host: String,
    pub pid: u32,
    /// Seconds since the Unix epoch when the claim was made.
    pub since: u64,
    /// Seconds since its last heartbeat.
    pub silent_for: u64,
}

impl std::fmt::Display for ClaimHolder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "process {} on {}", self.pid, self.host)
    }
}

/// A claim as listed (for `status` and gc).
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct ClaimInfo {
    /// The claimed action key, hex.
    pub key: String,
    pub holder: ClaimHolder,
    /// Abandoned: the next process that needs the key takes it over, gc removes it.
    pub stale: bool,
}

/// The answer to a claim.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ClaimOutcome {
    /// This process holds the key now; `taken_over` names the stale holder it replaced.
    Acquired { taken_over: Option<ClaimHolder> },
    /// A live process holds it: its result will appear in the store.
    HeldBy(ClaimHolder),
}

/// [`Store::claim`]'s answer: a held claim (released when dropped) or the process holding it.
pub enum Claim<'a, B: Backend> {
    Mine(ClaimGuard<'a, B>),
    Theirs(ClaimHolder),
}

/// A claim this process holds; dropping it releases the claim (after the entry is committed, or
/// on a failure, so that another process may try).
pub struct ClaimGuard<'a, B: Backend> {
    store: &'a Store<B>,
    key: ActionKey,
    taken_over: Option<ClaimHolder>,
}

impl<B: Backend> ClaimGuard<'_, B> {
    /// The stale holder this claim replaced, if any.
    pub fn taken_over(&self) -> Option<&ClaimHolder> {
        self.taken_over.as_ref()
    }
}

impl<B: Backend> Drop for ClaimGuard<'_, B> {
    fn drop(&mut self) {
        // Best effort: a claim left behind is stale once this process is gone.
        let _ = self.store.backend().release_claim(&self.key);
    }
}

impl<B: Backend> Store<B> {
    /// Claim `key` before computing it (see the module doc). Stores that cannot be written
    /// never compute, so theirs always acquire without writing anything.
    pub fn claim(&self, key: &ActionKey) -> Result<Claim<'_, B>> {
        Ok(match self.backend().claim(key)? {
            ClaimOutcome::Acquired { taken_over } => Claim::Mine(ClaimGuard {
                store: self,
                key: *key,
                taken_over,
            }),
            ClaimOutcome::HeldBy(holder) => Claim::Theirs(holder),
        })
    }
}
