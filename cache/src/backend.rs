//! The storage trait: the byte-level operations the store needs, nothing typed.
//!
//! `Store` (store.rs) builds everything else — array headers, manifests, `why`, gc, verify — on these
//! primitives, so another backend (an object store: S3, GCS, Azure through the `object_store` crate,
//! caching blobs on local disk to map them) implements only this trait. What a backend must guarantee:
//!
//! * `put_blob` is idempotent and atomic: the blob becomes visible under its digest complete or not
//!   at all, and writing an existing digest again is harmless.
//! * `put_record(.., overwrite = false)` is put-if-absent (first writer wins); with `overwrite` it is
//!   an atomic replace.
//! * no global lock: two processes may call anything at once.
//! * leases: what this process leased stays visible to `leases()` of every process until released.
//! * claims: of processes claiming one key at once, at most one acquires it while its holder lives
//!   and its heartbeat runs (claim.rs).
//!
//! Which backend a store uses is decided in one place, [`BackendConfig`] (`Store::open` goes
//! through it), so adding a backend is one file implementing this trait plus one match arm there.

use std::io;
use std::path::{Path, PathBuf};

use memmap2::Mmap;
use serde::Serialize;

use crate::claim::{ClaimInfo, ClaimOutcome};
use crate::digest::{ActionKey, Digest};
use crate::error::Result;
use crate::local::LocalBackend;

/// The kinds of small metadata records.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Namespace {
    /// Action manifests, named by key hex.
    Action,
    /// Label records, named by blake3(label) hex.
    Label,
    /// Run roots, named by blake3(pipeline id) hex.
    Run,
    /// Pin roots, named by blake3(pin name) hex.
    Pin,
}

impl Namespace {
    pub const ALL: [Namespace; 4] = [
        Namespace::Action,
        Namespace::Label,
        Namespace::Run,
        Namespace::Pin,
    ];
    pub fn dir_name(self) -> &'static str {
        match self {
            Namespace::Action => "ac",
            Namespace::Label => "labels",
            Namespace::Run => "runs",
            Namespace::Pin => "pins",
        }
    }
}

/// A stored object (blob or record) as listed.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct ObjectInfo {
    /// Digest hex for blobs, record name for records.
    pub name: String,
    pub size: u64,
    /// Seconds since the Unix epoch: creation for blobs, last use for action records.
    pub modified: u64,
}

/// A committed blob opened for reading.
pub struct BlobFile {
    /// `None` for an empty blob (empty files cannot be mapped).
    pub map: Option<Mmap>,
    pub size: u64,
    /// Where it lives, for messages.
    pub location: PathBuf,
}

/// One process's lease as seen by gc.
#[derive(Clone, Debug, Serialize)]
pub struct LeaseInfo {
    pub id: String,
    pub host: String,
    pub pid: u32,
    /// Whether its process still runs (leases of other hosts are assumed live).
    pub live: bool,
    pub keys: Vec<ActionKey>,
    pub blobs: Vec<Digest>,
}

/// A temporary (uncommitted) write.
#[derive(Clone, Debug, Serialize)]
pub struct TempInfo {
    pub name: String,
    pub size: u64,
    /// Its writer is gone (dead pid on this host, or older than a day): safe to delete.
    pub stale: bool,
}

/// The byte-level store operations. See the module doc for the guarantees.
pub trait Backend: Send + Sync {
    /// Stream a blob in through `write` (the backend hashes while writing), lease it for this process,
    /// and commit it under its digest. Returns digest and size.
    fn put_blob(
        &self,
        write: &mut dyn FnMut(&mut dyn io::Write) -> io::Result<()>,
    ) -> Result<(Digest, u64)>;
    /// Open a committed blob; `None` when it is not there.
    fn open_blob(&self, digest: &Digest) -> Result<Option<BlobFile>>;
    /// Size of a committed blob; `None` when it is not there.
    fn blob_size(&self, digest: &Digest) -> Result<Option<u64>>;
    /// Full blake3 of a committed blob's bytes; `None` when it is not there.
    fn hash_blob(&self, digest: &Digest) -> Result<Option<Digest>>;
    /// Move a blob out of the way (it becomes a miss); `reason` is kept beside it.
    fn quarantine_blob(&self, digest: &Digest, reason: &str) -> Result<()>;
    fn delete_blob(&self, digest: &Digest) -> Result<()>;
    fn list_blobs(&self) -> Result<Vec<ObjectInfo>>;
    fn blob_location(&self, digest: &Digest) -> PathBuf;

    fn get_record(&self, ns: Namespace, name: &str) -> Result<Option<Vec<u8>>>;
    /// Returns false when `overwrite` is false and the record already existed (it is kept).
    fn put_record(&self, ns: Namespace, name: &str, bytes: &[u8], overwrite: bool) -> Result<bool>;
    fn delete_record(&self, ns: Namespace, name: &str) -> Result<()>;
    fn quarantine_record(&self, ns: Namespace, name: &str, reason: &str) -> Result<()>;
    fn list_records(&self, ns: Namespace) -> Result<Vec<ObjectInfo>>;
    /// Record a use now (the last-use time gc's LRU reads back as `modified`).
    fn touch_record(&self, ns: Namespace, name: &str) -> Result<()>;
    fn record_location(&self, ns: Namespace, name: &str) -> PathBuf;

    /// Hold keys and blobs for this process until `release_leases` or the process ends.
    fn lease(&self, keys: &[ActionKey], blobs: &[Digest]) -> Result<()>;
    fn release_leases(&self) -> Result<()>;
    /// Every process's leases, with liveness.
    fn leases(&self) -> Result<Vec<LeaseInfo>>;
    fn delete_lease(&self, id: &str) -> Result<()>;

    /// Claim an action key before computing it (claim.rs): put-if-absent of a claim naming this
    /// process, kept fresh until released; a stale claim is taken over.
    fn claim(&self, key: &ActionKey) -> Result<ClaimOutcome>;
    /// Drop this process's claim on `key` (a claim another process took over is left alone).
    fn release_claim(&self, key: &ActionKey) -> Result<()>;
    /// Every claim, with whether it is stale.
    fn claims(&self) -> Result<Vec<ClaimInfo>>;
    /// Remove the claim on `key_hex` if it is still stale.
    fn delete_stale_claim(&self, key_hex: &str) -> Result<()>;

    fn temp_files(&self) -> Result<Vec<TempInfo>>;
    fn delete_temp(&self, name: &str) -> Result<()>;
    /// (number of files, bytes) in quarantine.
    fn quarantine_usage(&self) -> Result<(u64, u64)>;
}

/// Which backend serves a store, and where: the one place that names backends, so that a new one
/// is its own file implementing [`Backend`] plus one variant and one match arm here.
/// `Store::open` goes through it.
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum BackendConfig {
    /// A directory on a local (or shared POSIX) file system: [`LocalBackend`].
    Local { root: PathBuf },
}

impl BackendConfig {
    /// The backend for a store location as the CLI, the pipeline files and `CYCOMATCH_CACHE`
    /// give it (see `resolve_store_dir`). Every location is a directory today; a remote backend
    /// would be told apart here (by a URL scheme, say) without its callers changing.
    pub fn for_location(location: &Path) -> BackendConfig {
        BackendConfig::Local {
            root: location.to_path_buf(),
        }
    }

    /// Open (creating if needed) the configured backend.
    pub fn open(&self) -> Result<Box<dyn Backend>> {
        match self {
            BackendConfig::Local { root } => Ok(Box::new(LocalBackend::open(root)?)),
        }
    }

    /// Open an existing store without writing anything, to be served read-only (overlay.rs).
    pub fn open_existing(&self) -> Result<Box<dyn Backend>> {
        match self {
            BackendConfig::Local { root } => Ok(Box::new(LocalBackend::open_existing(root)?)),
        }
    }

    /// `None` when this process may write to the store, else why not (see
    /// [`LocalBackend::probe_writable`]).
    pub fn probe_writable(&self) -> Result<Option<String>> {
        match self {
            BackendConfig::Local { root } => LocalBackend::probe_writable(root),
        }
    }

    /// Where the store is, for messages.
    pub fn location(&self) -> &Path {
        match self {
            BackendConfig::Local { root } => root,
        }
    }
}

/// A boxed backend is a backend: what [`BackendConfig::open`] returns serves a `Store` as
/// it is (each call forwards to the box's contents).
impl<B: Backend + ?Sized> Backend for Box<B> {
    fn put_blob(
        &self,
        write: &mut dyn FnMut(&mut dyn io::Write) -> io::Result<()>,
    ) -> Result<(Digest, u64)> {
        (**self).put_blob(write)
    }
    fn open_blob(&self, digest: &Digest) -> Result<Option<BlobFile>> {
        (**self).open_blob(digest)
    }
    fn blob_size(&self, digest: &Digest) -> Result<Option<u64>> {
        (**self).blob_size(digest)
    }
    fn hash_blob(&self, digest: &Digest) -> Result<Option<Digest>> {
        (**self).hash_blob(digest)
    }
    fn quarantine_blob(&self, digest: &Digest, reason: &str) -> Result<()> {
        (**self).quarantine_blob(digest, reason)
    }
    fn delete_blob(&self, digest: &Digest) -> Result<()> {
        (**self).delete_blob(digest)
    }
    fn list_blobs(&self) -> Result<Vec<ObjectInfo>> {
        (**self).list_blobs()
    }
    fn blob_location(&self, digest: &Digest) -> PathBuf {
        (**self).blob_location(digest)
    }
    fn get_record(&self, ns: Namespace, name: &str) -> Result<Option<Vec<u8>>> {
        (**self).get_record(ns, name)
    }
    fn put_record(&self, ns: Namespace, name: &str, bytes: &[u8], overwrite: bool) -> Result<bool> {
        (**self).put_record(ns, name, bytes, overwrite)
    }
    fn delete_record(&self, ns: Namespace, name: &str) -> Result<()> {
        (**self).delete_record(ns, name)
    }
    fn quarantine_record(&self, ns: Namespace, name: &str, reason: &str) -> Result<()> {
        (**self).quarantine_record(ns, name, reason)
    }
    fn list_records(&self, ns: Namespace) -> Result<Vec<ObjectInfo>> {
        (**self).list_records(ns)
    }
    fn touch_record(&self, ns: Namespace, name: &str) -> Result<()> {
        (**self).touch_record(ns, name)
    }
    fn record_location(&self, ns: Namespace, name: &str) -> PathBuf {
        (**self).record_location(ns, name)
    }
    fn lease(&self, keys: &[ActionKey], blobs: &[Digest]) -> Result<()> {
        (**self).lease(keys, blobs)
    }
    fn release_leases(&self) -> Result<()> {
        (**self).release_leases()
    }
    fn leases(&self) -> Result<Vec<LeaseInfo>> {
        (**self).leases()
    }
    fn delete_lease(&self, id: &str) -> Result<()> {
        (**self).delete_lease(id)
    }
    fn claim(&self, key: &ActionKey) -> Result<ClaimOutcome> {
        (**self).claim(key)
    }
    fn release_claim(&self, key: &ActionKey) -> Result<()> {
        (**self).release_claim(key)
    }
    fn claims(&self) -> Result<Vec<ClaimInfo>> {
        (**self).claims()
    }
    fn delete_stale_claim(&self, key_hex: &str) -> Result<()> {
        (**self).delete_stale_claim(key_hex)
    }
    fn temp_files(&self) -> Result<Vec<TempInfo>> {
        (**self).temp_files()
    }
    fn delete_temp(&self, name: &str) -> Result<()> {
        (**self).delete_temp(name)
    }
    fn quarantine_usage(&self) -> Result<(u64, u64)> {
        (**self).quarantine_usage()
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;
    use crate::key::KeyDescription;
    use crate::store::{Lookup, Store, StoreOptions};

    /// The factory opens the same local layout the local backend writes directly: an entry
    /// written through one is a hit, at the same path, through the other.
    #[test]
    fn the_factory_opens_the_local_store_written_directly() {
        let dir = tempfile::tempdir().unwrap();
        let config = BackendConfig::for_location(dir.path());
        assert_eq!(
            config,
            BackendConfig::Local {
                root: dir.path().to_path_buf()
            }
        );
        let desc = KeyDescription::from_serialize("stage", 1, &()).unwrap();
        let (r, path) = {
            let direct = Store::from_backend(
                LocalBackend::open(dir.path()).unwrap(),
                StoreOptions::default(),
            );
            let r = direct.put_bytes(b"output").unwrap();
            let outputs = BTreeMap::from([("x".to_string(), r.clone())]);
            direct.put_action(&desc, "stage/one", outputs).unwrap();
            (r.clone(), direct.backend().blob_location(&r.digest))
        };
        let via = Store::open_config(&config, StoreOptions::default()).unwrap();
        let Lookup::Hit(m) = via.lookup(&desc.key()).unwrap() else {
            panic!("an entry written by the local backend is not a hit through the factory")
        };
        assert_eq!(m.outputs["x"], r);
        assert_eq!(via.backend().blob_location(&r.digest), path);
        assert_eq!(via.open_bytes(&r).unwrap().bytes(), b"output");
        assert_eq!(via.backend().list_blobs().unwrap().len(), 1);
        drop(via);
        let reopened = Store::open(dir.path()).unwrap();
        assert!(reopened.lookup(&desc.key()).unwrap().hit().is_some());
    }
}
