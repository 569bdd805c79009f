//! Sharing work with other processes on the same store: what this process waited for and what
//! it took over (`run --json` reports it as `claims`; stderr says it once per take-over).
//!
//! Before computing a missing entry the engine claims its key (`cycomatch_cache::Claim`). When
//! another live process holds the claim, the entry is being computed there: under the scheduler
//! the task is put aside and the workers go on with other tasks ([`ClaimMode::Defer`]); a
//! caller with nothing else to do (`match`) polls the store until the result is there or the claim
//! goes stale ([`ClaimMode::Wait`]). A claim whose holder died or fell silent is taken over.

use cycomatch_cache::ClaimHolder;
use serde::Serialize;
use std::collections::BTreeSet;
use std::sync::Mutex;
use std::time::Duration;

/// How often a deferred task or a waiting caller looks again for an entry another process is
/// computing: a lookup is a small file read, so this costs nothing noticeable.
pub const CLAIM_POLL: Duration = Duration::from_millis(250);

/// What the engine does with an entry another process is computing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ClaimMode {
    /// Poll until its result is stored (or the claim goes stale, and this process computes it).
    Wait,
    /// Return [`super::EngineError::Busy`], so the scheduler runs other tasks meanwhile.
    Defer,
}

/// A stale claim this process took over.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct TakeOver {
    pub label: String,
    /// The process that held it (dead, or silent for `holder.silent_for` seconds).
    pub holder: ClaimHolder,
}

/// This process's dealings with other processes' claims.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct ClaimActivity {
    /// Entries another process was computing when this one needed them: their results were
    /// taken from the store, unless the claim went stale (then they are in `taken_over` too).
    pub waited_for: BTreeSet<String>,
    pub taken_over: Vec<TakeOver>,
}

#[derive(Debug, Default)]
pub struct Sharing {
    activity: Mutex<ClaimActivity>,
}

impl Sharing {
    pub fn waited(&self, label: &str) {
        let mut a = self.activity.lock().unwrap_or_else(|p| p.into_inner());
        if !a.waited_for.contains(label) {
            a.waited_for.insert(label.to_string());
        }
    }

    pub fn took_over(&self, label: &str, holder: &ClaimHolder) {
        let why = if holder.silent_for > cycomatch_cache::stale_after().as_secs() {
            format!("silent for {} s", holder.silent_for)
        } else {
            "no longer running".to_string()
        };
        eprintln!("note: {label}: took over the claim of {holder} ({why}); computing it here");
        let mut a = self.activity.lock().unwrap_or_else(|p| p.into_inner());
        a.taken_over.push(TakeOver {
            label: label.to_string(),
            holder: holder.clone(),
        });
    }

    pub fn snapshot(&self) -> ClaimActivity {
        self.activity
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }
}

/// What a stage call does when its entry is not in the store, for the task being run on this
/// thread: compute it (the default), or — for a task another shard of a sharded run is assigned
/// (`scheduler/shard.rs`) — leave it to that shard.
///
/// This is per task, and a task's stage calls all run on the thread that runs the task, so the
/// scheduler sets it around each task ([`with_miss_policy`]) instead of threading a parameter
/// through every stage method.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MissPolicy {
    Compute,
    /// Another shard computes it: wait for it ([`super::EngineError::Elsewhere`], deferred like a
    /// claimed entry).
    AwaitOtherShard,
    /// An earlier phase should have stored it: a miss is an error naming the phase to run.
    RequireEarlierPhase(&'static str),
}

thread_local! {
    static MISS_POLICY: std::cell::Cell<MissPolicy> = const { std::cell::Cell::new(MissPolicy::Compute) };
}

/// Runs `f` with `policy` for the stage calls it makes on this thread.
pub fn with_miss_policy<R>(policy: MissPolicy, f: impl FnOnce() -> R) -> R {
    let before = MISS_POLICY.with(|p| p.replace(policy));
    let r = f();
    MISS_POLICY.with(|p| p.set(before));
    r
}

pub fn miss_policy() -> MissPolicy {
    MISS_POLICY.with(|p| p.get())
}
