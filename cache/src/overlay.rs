//! Read-only stores, and a writable overlay on top of one.
//!
//! A lab keeps one store of eigenbases and geodesic matrices that everyone reads and nobody
//! but its owner writes (a read-only mount, or files the user may not write). A normal
//! lookup writes even on a hit — a lease so that a concurrent gc spares the entry, the last-use
//! time for gc's LRU — so such a store used to fail on its first hit. Here it is served by two
//! small backends instead of conditionals in the store:
//!
//! * [`ReadOnlyBackend`] serves every read of the store it wraps and writes nothing: leases and
//!   last-use updates become no-ops, a quarantine leaves the bad file where it is (the entry
//!   still misses, here), and every other write is refused with [`CacheError::ReadOnly`]. Without
//!   leases, the owner's gc could delete an entry while it is read; a blob already mapped stays
//!   valid (unlinking keeps the mapping), one not yet opened becomes a miss.
//! * [`OverlayBackend`] layers a writable store over a read-only one: lookups try the overlay
//!   first, then the base; every write (blobs, manifests, labels, runs, pins, leases, temporary
//!   files, quarantine of what the overlay holds) goes to the overlay. The base is never written.
//!
//! [`Store::open_layered`] picks between them: the store is read-only when
//! `CYCOMATCH_CACHE_READ_ONLY` asks for it, when a probe file cannot be created in it (EROFS,
//! EACCES, EPERM), or when an overlay is given (a user who names an overlay means the base
//! must stay as it is). [`Store::access`] says which way a store was opened, for the notes
//! and `--json` of the commands.

use std::collections::BTreeMap;
use std::io;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::backend::{
    Backend, BackendConfig, BlobFile, LeaseInfo, Namespace, ObjectInfo, TempInfo,
};
use crate::claim::{ClaimInfo, ClaimOutcome};
use crate::digest::{ActionKey, Digest};
use crate::error::{CacheError, Result};
use crate::store::{Store, StoreOptions};

#[cfg(test)]
mod tests;

/// Set to `1` to treat the store as read-only even when it is writable: to guarantee that a
/// shared store is never modified (hits only, no leases, no last-use updates).
pub const READ_ONLY_ENV: &str = "CYCOMATCH_CACHE_READ_ONLY";
/// A writable store for the entries a read-only store lacks (the `--cache-overlay` flag wins).
pub const OVERLAY_ENV: &str = "CYCOMATCH_CACHE_OVERLAY";

/// Whether `CYCOMATCH_CACHE_READ_ONLY` asks for a read-only store: set, not empty, and not
/// `0`, `false`, `no` or `off`.
pub fn read_only_requested() -> bool {
    match std::env::var(READ_ONLY_ENV) {
        Ok(v) => !matches!(
            v.trim().to_ascii_lowercase().as_str(),
            "" | "0" | "false" | "no" | "off"
        ),
        Err(_) => false,
    }
}

/// The overlay store: the command line's `flag` if given, else `$CYCOMATCH_CACHE_OVERLAY` if set
/// and not empty.
pub fn resolve_overlay_dir(flag: Option<&Path>) -> Option<PathBuf> {
    match (flag, std::env::var_os(OVERLAY_ENV)) {
        (Some(f), _) => Some(f.to_path_buf()),
        (None, Some(v)) if !v.is_empty() => Some(PathBuf::from(v)),
        _ => None,
    }
}

/// Why a store is served read-only.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ReadOnlyReason {
    /// `CYCOMATCH_CACHE_READ_ONLY` is set.
    Requested,
    /// A probe file could not be created in it (the OS error).
    NotWritable { detail: String },
    /// It is writable, but an overlay was given: this process leaves it as it is.
    OverlayGiven,
}

impl std::fmt::Display for ReadOnlyReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ReadOnlyReason::Requested => write!(f, "{READ_ONLY_ENV} is set"),
            ReadOnlyReason::NotWritable { detail } => write!(f, "not writable: {detail}"),
            ReadOnlyReason::OverlayGiven => write!(f, "an overlay store was given"),
        }
    }
}

/// How a [`Store`] was opened.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case", tag = "mode")]
pub enum StoreAccess {
    /// The usual: reads and writes go to the store.
    ReadWrite,
    /// Hits only: nothing is written to `store`, and a miss cannot be filled.
    ReadOnly {
        store: PathBuf,
        reason: ReadOnlyReason,
    },
    /// `store` is read-only; lookups try `overlay` first and every write goes there.
    Overlay {
        store: PathBuf,
        overlay: PathBuf,
        reason: ReadOnlyReason,
    },
}

impl StoreAccess {
    /// Whether new entries can be stored (into the store itself or into the overlay).
    pub fn can_write(&self) -> bool {
        !matches!(self, StoreAccess::ReadOnly { .. })
    }

    /// The read-only store and why, unless the store is read-write.
    pub fn read_only_store(&self) -> Option<(&Path, &ReadOnlyReason)> {
        match self {
            StoreAccess::ReadWrite => None,
            StoreAccess::ReadOnly { store, reason }
            | StoreAccess::Overlay { store, reason, .. } => Some((store, reason)),
        }
    }
}

impl Store {
    /// Open the store at `dir` read-write, or read-only (with `overlay`, if given, taking every
    /// write and answering lookups first) when `force_read_only`, when `dir` is not writable,
    /// or when an overlay is given; see the module doc. A read-only store must exist already.
    pub fn open_layered(
        dir: &Path,
        overlay: Option<&Path>,
        force_read_only: bool,
        options: StoreOptions,
    ) -> Result<Store> {
        let config = BackendConfig::for_location(dir);
        let reason = if force_read_only {
            Some(ReadOnlyReason::Requested)
        } else if let Some(detail) = config.probe_writable()? {
            Some(ReadOnlyReason::NotWritable { detail })
        } else if overlay.is_some() {
            Some(ReadOnlyReason::OverlayGiven)
        } else {
            None
        };
        let Some(reason) = reason else {
            return Store::open_config(&config, options);
        };
        let base = ReadOnlyBackend::new(config.open_existing()?, dir, reason.to_string());
        let store = dir.to_path_buf();
        let (backend, access): (Box<dyn Backend>, _) = match overlay {
            None => (Box::new(base), StoreAccess::ReadOnly { store, reason }),
            Some(o) => {
                if same_dir(o, dir) {
                    return Err(CacheError::OverlayIsBase {
                        path: o.to_path_buf(),
                    });
                }
                let top = BackendConfig::for_location(o).open()?;
                let access = StoreAccess::Overlay {
                    store,
                    overlay: o.to_path_buf(),
                    reason,
                };
                (Box::new(OverlayBackend::new(top, base)), access)
            }
        };
        let mut opened = Store::from_backend(backend, options);
        opened.access = access;
        Ok(opened)
    }
}

fn same_dir(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => a == b,
    }
}

impl<B: Backend> Store<B> {
    /// How this store was opened (read-write unless [`Store::open_layered`] said otherwise).
    pub fn access(&self) -> &StoreAccess {
        &self.access
    }

    /// `Err(ReadOnly)` naming `operation` unless the store itself may be modified: gc and
    /// repairs delete and move files, which neither a read-only store nor one layered under
    /// an overlay allows (run them on the overlay's own directory instead).
    pub(crate) fn require_writable(&self, operation: &str) -> Result<()> {
        match self.access.read_only_store() {
            None => Ok(()),
            Some((store, reason)) => Err(CacheError::ReadOnly {
                path: store.to_path_buf(),
                operation: operation.to_string(),
                reason: reason.to_string(),
            }),
        }
    }
}

/// Every read of `inner`, no write: see the module doc.
pub struct ReadOnlyBackend<B: Backend = Box<dyn Backend>> {
    inner: B,
    root: PathBuf,
    reason: String,
}

impl<B: Backend> ReadOnlyBackend<B> {
    /// `root` and `reason` are for the errors of refused writes.
    pub fn new(inner: B, root: &Path, reason: String) -> Self {
        ReadOnlyBackend {
            inner,
            root: root.to_path_buf(),
            reason,
        }
    }

    fn refuse<T>(&self, operation: &str) -> Result<T> {
        Err(CacheError::ReadOnly {
            path: self.root.clone(),
            operation: operation.to_string(),
            reason: self.reason.clone(),
        })
    }
}

impl<B: Backend> Backend for ReadOnlyBackend<B> {
    fn put_blob(
        &self,
        _: &mut dyn FnMut(&mut dyn io::Write) -> io::Result<()>,
    ) -> Result<(Digest, u64)> {
        self.refuse("store a new blob")
    }
    fn open_blob(&self, digest: &Digest) -> Result<Option<BlobFile>> {
        self.inner.open_blob(digest)
    }
    fn blob_size(&self, digest: &Digest) -> Result<Option<u64>> {
        self.inner.blob_size(digest)
    }
    fn hash_blob(&self, digest: &Digest) -> Result<Option<Digest>> {
        self.inner.hash_blob(digest)
    }
    /// The bad file stays; the lookup that found it misses all the same.
    fn quarantine_blob(&self, _: &Digest, _: &str) -> Result<()> {
        Ok(())
    }
    fn delete_blob(&self, _: &Digest) -> Result<()> {
        self.refuse("delete a blob")
    }
    fn list_blobs(&self) -> Result<Vec<ObjectInfo>> {
        self.inner.list_blobs()
    }
    fn blob_location(&self, digest: &Digest) -> PathBuf {
        self.inner.blob_location(digest)
    }
    fn get_record(&self, ns: Namespace, name: &str) -> Result<Option<Vec<u8>>> {
        self.inner.get_record(ns, name)
    }
    fn put_record(&self, ns: Namespace, _: &str, _: &[u8], _: bool) -> Result<bool> {
        self.refuse(&format!("write a record in {}/", ns.dir_name()))
    }
    fn delete_record(&self, ns: Namespace, _: &str) -> Result<()> {
        self.refuse(&format!("delete a record in {}/", ns.dir_name()))
    }
    /// As for blobs: the record stays, the read that found it treats it as absent.
    fn quarantine_record(&self, _: Namespace, _: &str, _: &str) -> Result<()> {
        Ok(())
    }
    fn list_records(&self, ns: Namespace) -> Result<Vec<ObjectInfo>> {
        self.inner.list_records(ns)
    }
    /// No last-use time: gc's LRU of a shared store is its owner's business.
    fn touch_record(&self, _: Namespace, _: &str) -> Result<()> {
        Ok(())
    }
    fn record_location(&self, ns: Namespace, name: &str) -> PathBuf {
        self.inner.record_location(ns, name)
    }
    /// No lease file (see the module doc for what that risks).
    fn lease(&self, _: &[ActionKey], _: &[Digest]) -> Result<()> {
        Ok(())
    }
    fn release_leases(&self) -> Result<()> {
        Ok(())
    }
    fn leases(&self) -> Result<Vec<LeaseInfo>> {
        self.inner.leases()
    }
    fn delete_lease(&self, _: &str) -> Result<()> {
        self.refuse("delete a lease")
    }
    /// Nothing is computed into a read-only store (a miss fails, or goes to an overlay), so
    /// there is nothing to claim and nothing is written.
    fn claim(&self, _: &ActionKey) -> Result<ClaimOutcome> {
        Ok(ClaimOutcome::Acquired { taken_over: None })
    }
    fn release_claim(&self, _: &ActionKey) -> Result<()> {
        Ok(())
    }
    fn claims(&self) -> Result<Vec<ClaimInfo>> {
        self.inner.claims()
    }
    fn delete_stale_claim(&self, _: &str) -> Result<()> {
        self.refuse("delete a claim")
    }
    fn temp_files(&self) -> Result<Vec<TempInfo>> {
        self.inner.temp_files()
    }
    fn delete_temp(&self, _: &str) -> Result<()> {
        self.refuse("delete a temporary file")
    }
    fn quarantine_usage(&self) -> Result<(u64, u64)> {
        self.inner.quarantine_usage()
    }
}

/// A writable `overlay` over a read-only `base`: see the module doc.
pub struct OverlayBackend<O: Backend = Box<dyn Backend>, B: Backend = Box<dyn Backend>> {
    overlay: O,
    base: ReadOnlyBackend<B>,
}

impl<O: Backend, B: Backend> OverlayBackend<O, B> {
    pub fn new(overlay: O, base: ReadOnlyBackend<B>) -> Self {
        OverlayBackend { overlay, base }
    }

    fn in_overlay(&self, digest: &Digest) -> Result<bool> {
        Ok(self.overlay.blob_size(digest)?.is_some())
    }

    fn record_in_overlay(&self, ns: Namespace, name: &str) -> Result<bool> {
        Ok(self.overlay.get_record(ns, name)?.is_some())
    }
}

/// `top`'s listing plus `bottom`'s names that `top` lacks (the overlay's copy wins).
fn union(top: Vec<ObjectInfo>, bottom: Vec<ObjectInfo>) -> Vec<ObjectInfo> {
    let mut by_name: BTreeMap<String, ObjectInfo> = BTreeMap::new();
    for info in bottom.into_iter().chain(top) {
        by_name.insert(info.name.clone(), info);
    }
    by_name.into_values().collect()
}

impl<O: Backend, B: Backend> Backend for OverlayBackend<O, B> {
    fn put_blob(
        &self,
        write: &mut dyn FnMut(&mut dyn io::Write) -> io::Result<()>,
    ) -> Result<(Digest, u64)> {
        self.overlay.put_blob(write)
    }
    fn open_blob(&self, digest: &Digest) -> Result<Option<BlobFile>> {
        match self.overlay.open_blob(digest)? {
            Some(f) => Ok(Some(f)),
            None => self.base.open_blob(digest),
        }
    }
    fn blob_size(&self, digest: &Digest) -> Result<Option<u64>> {
        match self.overlay.blob_size(digest)? {
            Some(s) => Ok(Some(s)),
            None => self.base.blob_size(digest),
        }
    }
    fn hash_blob(&self, digest: &Digest) -> Result<Option<Digest>> {
        match self.overlay.hash_blob(digest)? {
            Some(h) => Ok(Some(h)),
            None => self.base.hash_blob(digest),
        }
    }
    /// The copy that was read is the overlay's when it has one; the base's stays in place.
    fn quarantine_blob(&self, digest: &Digest, reason: &str) -> Result<()> {
        match self.in_overlay(digest)? {
            true => self.overlay.quarantine_blob(digest, reason),
            false => self.base.quarantine_blob(digest, reason),
        }
    }
    fn delete_blob(&self, digest: &Digest) -> Result<()> {
        self.overlay.delete_blob(digest)?;
        match self.base.blob_size(digest)? {
            Some(_) => self.base.delete_blob(digest),
            None => Ok(()),
        }
    }
    fn list_blobs(&self) -> Result<Vec<ObjectInfo>> {
        Ok(union(self.overlay.list_blobs()?, self.base.list_blobs()?))
    }
    fn blob_location(&self, digest: &Digest) -> PathBuf {
        let in_base = || matches!(self.base.blob_size(digest), Ok(Some(_)));
        match self.in_overlay(digest) {
            Ok(false) if in_base() => self.base.blob_location(digest),
            _ => self.overlay.blob_location(digest),
        }
    }
    fn get_record(&self, ns: Namespace, name: &str) -> Result<Option<Vec<u8>>> {
        match self.overlay.get_record(ns, name)? {
            Some(r) => Ok(Some(r)),
            None => self.base.get_record(ns, name),
        }
    }
    fn put_record(&self, ns: Namespace, name: &str, bytes: &[u8], overwrite: bool) -> Result<bool> {
        self.overlay.put_record(ns, name, bytes, overwrite)
    }
    fn delete_record(&self, ns: Namespace, name: &str) -> Result<()> {
        self.overlay.delete_record(ns, name)?;
        match self.base.get_record(ns, name)? {
            Some(_) => self.base.delete_record(ns, name),
            None => Ok(()),
        }
    }
    fn quarantine_record(&self, ns: Namespace, name: &str, reason: &str) -> Result<()> {
        match self.record_in_overlay(ns, name)? {
            true => self.overlay.quarantine_record(ns, name, reason),
            false => self.base.quarantine_record(ns, name, reason),
        }
    }
    fn list_records(&self, ns: Namespace) -> Result<Vec<ObjectInfo>> {
        Ok(union(
            self.overlay.list_records(ns)?,
            self.base.list_records(ns)?,
        ))
    }
    fn touch_record(&self, ns: Namespace, name: &str) -> Result<()> {
        match self.record_in_overlay(ns, name)? {
            true => self.overlay.touch_record(ns, name),
            false => self.base.touch_record(ns, name),
        }
    }
    fn record_location(&self, ns: Namespace, name: &str) -> PathBuf {
        let in_base = || matches!(self.base.get_record(ns, name), Ok(Some(_)));
        match self.record_in_overlay(ns, name) {
            Ok(false) if in_base() => self.base.record_location(ns, name),
            _ => self.overlay.record_location(ns, name),
        }
    }
    /// Leases live in the overlay, the only store a gc of ours could collect.
    fn lease(&self, keys: &[ActionKey], blobs: &[Digest]) -> Result<()> {
        self.overlay.lease(keys, blobs)
    }
    fn release_leases(&self) -> Result<()> {
        self.overlay.release_leases()
    }
    fn leases(&self) -> Result<Vec<LeaseInfo>> {
        self.overlay.leases()
    }
    fn delete_lease(&self, id: &str) -> Result<()> {
        self.overlay.delete_lease(id)
    }
    /// Computing happens in the overlay, so claims live there too.
    fn claim(&self, key: &ActionKey) -> Result<ClaimOutcome> {
        self.overlay.claim(key)
    }
    fn release_claim(&self, key: &ActionKey) -> Result<()> {
        self.overlay.release_claim(key)
    }
    fn claims(&self) -> Result<Vec<ClaimInfo>> {
        self.overlay.claims()
    }
    fn delete_stale_claim(&self, key_hex: &str) -> Result<()> {
        self.overlay.delete_stale_claim(key_hex)
    }
    fn temp_files(&self) -> Result<Vec<TempInfo>> {
        self.overlay.temp_files()
    }
    fn delete_temp(&self, name: &str) -> Result<()> {
        self.overlay.delete_temp(name)
    }
    fn quarantine_usage(&self) -> Result<(u64, u64)> {
        let (a, b) = self.overlay.quarantine_usage()?;
        let (c, d) = self.base.quarantine_usage()?;
        Ok((a + c, b + d))
    }
}
