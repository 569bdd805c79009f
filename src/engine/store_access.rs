//! Opening the store a command computes through, and what a read-only store means for a run.
//!
//! A store may be read-only (a lab's shared store on a read-only mount, or
//! `CYCOMATCH_CACHE_READ_ONLY=1`): then hits are served without leases or last-use updates,
//! and what the store lacks is computed into the writable overlay given by `--cache-overlay
//! DIR` or `CYCOMATCH_CACHE_OVERLAY` (the cache crate's overlay.rs decides all that). Without
//! an overlay a miss cannot be filled, and the command fails naming the stage instances that
//! are missing and the flag that fixes it, instead of an I/O error about leases.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use cycomatch_cache::{CacheError, Store, StoreAccess, StoreOptions};

use super::repairs::verify_blobs;

/// Open the store at `dir` as a command that computes through it: with full verification of
/// every blob before its bytes are first used in this process (see [`verify_blobs`]), read-only
/// when it must be, over `overlay` when one is given (see the module doc).
pub fn open_store(dir: &Path, overlay: Option<&Path>) -> Result<Store, CacheError> {
    open_store_with(
        dir,
        overlay,
        StoreOptions {
            verify_on_read: verify_blobs(),
        },
    )
}

/// [`open_store`] with the caller's reading options (`status` and `cache` only look at
/// manifests and sizes, so they do not hash blobs).
pub fn open_store_with(
    dir: &Path,
    overlay: Option<&Path>,
    options: StoreOptions,
) -> Result<Store, CacheError> {
    let store = Store::open_layered(
        dir,
        overlay,
        cycomatch_cache::read_only_requested(),
        options,
    )?;
    note_access(store.access());
    Ok(store)
}

/// Says once per process on stderr that the store is read-only (a command may open the store
/// twice: a k-nearest graph reads the eigenvalues before the run opens it).
fn note_access(access: &StoreAccess) {
    static SAID: AtomicBool = AtomicBool::new(false);
    let line = match access {
        StoreAccess::ReadWrite => return,
        StoreAccess::ReadOnly { store, reason } => format!(
            "note: the cache at {} is read-only ({reason}): serving hits without leases; \
             what it lacks cannot be computed without --cache-overlay DIR",
            store.display()
        ),
        StoreAccess::Overlay {
            store,
            overlay,
            reason,
        } => format!(
            "note: the cache at {} is read-only ({reason}): serving hits without leases; \
             new entries go to the overlay {}",
            store.display(),
            overlay.display()
        ),
    };
    if !SAID.swap(true, Ordering::Relaxed) {
        eprintln!("{line}");
    }
}

/// The stage instances a read-only store lacks, as one error message: which, why (the reason
/// `status` gives, or the damage found), and how to compute them.
pub fn read_only_miss_message(store: &Path, missing: &[String], waiting: usize) -> String {
    let mut text = format!(
        "the read-only cache at {} lacks {} stage instance{} this command needs:",
        store.display(),
        missing.len(),
        if missing.len() == 1 { "" } else { "s" }
    );
    const SHOWN: usize = 20;
    for m in missing.iter().take(SHOWN) {
        text.push_str("\n  ");
        text.push_str(m);
    }
    if missing.len() > SHOWN {
        text.push_str(&format!("\n  ... and {} more", missing.len() - SHOWN));
    }
    if waiting > 0 {
        text.push_str(&format!(
            "\n  (and {waiting} that depend on them, which may need computing too)"
        ));
    }
    text.push_str(&format!(
        "\nto compute them into a writable store, leaving this one as it is, pass --cache-overlay DIR \
         (or set {}=DIR); lookups try the overlay first, then this cache",
        cycomatch_cache::OVERLAY_ENV
    ));
    text
}

/// The read-only store of `access` when new entries cannot be stored anywhere.
pub fn unwritable_store(access: &StoreAccess) -> Option<PathBuf> {
    match access {
        StoreAccess::ReadOnly { store, .. } => Some(store.clone()),
        _ => None,
    }
}
