//! The per-process memory of full verification (`StoreOptions::verify_on_read`): which blobs
//! hashed to their names here (or were written here), which did not, and what hashing cost.
//! Never stored on disk: another process, or a later one, hashes again.

use std::collections::{BTreeMap, HashSet};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use crate::digest::Digest;

/// What full verification (`verify_on_read`) has done so far in this `Store`.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct ReadVerification {
    /// Blobs hashed (each at most once).
    pub blobs: u64,
    /// Their bytes.
    pub bytes: u64,
    /// Wall time spent hashing, summed over threads.
    pub seconds: f64,
    /// Blobs that did not hash to their name (quarantined).
    pub corrupt: u64,
}

#[derive(Default)]
pub(crate) struct Verified {
    /// Digests known good: hashed here, or written by this store.
    good: Mutex<HashSet<Digest>>,
    /// Digests that failed here, with what was wrong (until this store writes them again).
    bad: Mutex<BTreeMap<Digest, String>>,
    blobs: AtomicU64,
    bytes: AtomicU64,
    nanos: AtomicU64,
    corrupt: AtomicU64,
}

impl Verified {
    pub(crate) fn report(&self) -> ReadVerification {
        ReadVerification {
            blobs: self.blobs.load(Ordering::Relaxed),
            bytes: self.bytes.load(Ordering::Relaxed),
            seconds: self.nanos.load(Ordering::Relaxed) as f64 * 1e-9,
            corrupt: self.corrupt.load(Ordering::Relaxed),
        }
    }

    pub(crate) fn is_good(&self, digest: &Digest) -> bool {
        self.good
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .contains(digest)
    }

    /// These bytes are known (hashed here, or written and renamed into place by this store).
    pub(crate) fn mark_good(&self, digest: Digest) {
        self.bad
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .remove(&digest);
        self.good
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(digest);
    }

    /// What was wrong with `digest` when it failed its full check here, if it did.
    pub(crate) fn bad(&self, digest: &Digest) -> Option<String> {
        self.bad
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get(digest)
            .cloned()
    }

    /// Full check of mapped bytes against their name `digest`, once per digest: a failure is
    /// remembered as bad and returned as its detail.
    pub(crate) fn hash(&self, digest: &Digest, bytes: &[u8]) -> Result<(), String> {
        if self.is_good(digest) {
            return Ok(());
        }
        let started = Instant::now();
        let actual = Digest::of_bytes(bytes);
        self.nanos
            .fetch_add(started.elapsed().as_nanos() as u64, Ordering::Relaxed);
        self.blobs.fetch_add(1, Ordering::Relaxed);
        self.bytes.fetch_add(bytes.len() as u64, Ordering::Relaxed);
        if actual != *digest {
            self.corrupt.fetch_add(1, Ordering::Relaxed);
            let detail = format!("content hashes to {actual}, not to its name");
            self.bad
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .insert(*digest, detail.clone());
            return Err(detail);
        }
        self.mark_good(*digest);
        Ok(())
    }
}
