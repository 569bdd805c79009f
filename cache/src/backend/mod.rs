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
use std::path::PathBuf;

use memmap2::Mmap;
use serde::Serialize;

use crate::claim::{ClaimInfo, ClaimOutcome};
use crate::digest::{ActionKey, Digest};
use crate::error::Result;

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

impl BlobFile {
    /// The blob's bytes (empty for an empty blob).
    pub fn bytes(&self) -> &[u8] {
        self.map.as_deref().unwrap_or(&[])
    }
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
///
/// Sixteen methods are required: four for blobs (put, open as a mapped view, delete, list), four
/// for records (get, put, delete, list), four for leases and four for claims. The rest have
/// defaults built on those, which a backend overrides only where it can do better (the local one
/// moves damaged files aside instead of deleting them, and stats a file instead of mapping it).
pub trait Backend: Send + Sync {
    // --- blobs -------------------------------------------------------------------------------

    /// Stream a blob in through `write` (the backend hashes while writing), lease it for this process,
    /// and commit it under its digest. Returns digest and size.
    fn put_blob(
        &self,
        write: &mut dyn FnMut(&mut dyn io::Write) -> io::Result<()>,
    ) -> Result<(Digest, u64)>;
    /// Open a committed blob as a mapped local view; `None` when it is not there. (A remote
    /// backend keeps a local copy to map: arrays are read in place, never parsed.)
    fn open_blob(&self, digest: &Digest) -> Result<Option<BlobFile>>;
    fn delete_blob(&self, digest: &Digest) -> Result<()>;
    fn list_blobs(&self) -> Result<Vec<ObjectInfo>>;

    // --- records -----------------------------------------------------------------------------

    fn get_record(&self, ns: Namespace, name: &str) -> Result<Option<Vec<u8>>>;
    /// Returns false when `overwrite` is false and the record already existed (it is kept).
    fn put_record(&self, ns: Namespace, name: &str, bytes: &[u8], overwrite: bool) -> Result<bool>;
    fn delete_record(&self, ns: Namespace, name: &str) -> Result<()>;
    /// Every record of `ns`; `modified` is the time of its last put or touch.
    fn list_records(&self, ns: Namespace) -> Result<Vec<ObjectInfo>>;

    // --- leases: what live processes hold, so gc spares it ------------------------------------

    /// Hold keys and blobs for this process until `release_leases` or the process ends.
    fn lease(&self, keys: &[ActionKey], blobs: &[Digest]) -> Result<()>;
    fn release_leases(&self) -> Result<()>;
    /// Every process's leases, with liveness.
    fn leases(&self) -> Result<Vec<LeaseInfo>>;
    fn delete_lease(&self, id: &str) -> Result<()>;

    // --- claims: what live processes are computing, so others wait for it ---------------------

    /// Claim an action key before computing it (claim.rs): put-if-absent of a claim naming this
    /// process, kept fresh until released; a stale claim is taken over.
    fn claim(&self, key: &ActionKey) -> Result<ClaimOutcome>;
    /// Drop this process's claim on `key` (a claim another process took over is left alone).
    fn release_claim(&self, key: &ActionKey) -> Result<()>;
    /// Every claim, with whether it is stale.
    fn claims(&self) -> Result<Vec<ClaimInfo>>;
    /// Remove the claim on `key_hex` if it is still stale.
    fn delete_stale_claim(&self, key_hex: &str) -> Result<()>;

    // --- provided ----------------------------------------------------------------------------

    /// Size of a committed blob; `None` when it is not there. Default: open it.
    fn blob_size(&self, digest: &Digest) -> Result<Option<u64>> {
        Ok(self.open_blob(digest)?.map(|f| f.size))
    }
    /// Full blake3 of a committed blob's bytes; `None` when it is not there. Default: hash the
    /// mapped view.
    fn hash_blob(&self, digest: &Digest) -> Result<Option<Digest>> {
        Ok(self.open_blob(digest)?.map(|f| Digest::of_bytes(f.bytes())))
    }
    /// Move a blob out of the way (it becomes a miss); `reason` is kept beside it where the
    /// backend can keep it. Default: delete it (the caller reports the reason as a repair).
    fn quarantine_blob(&self, digest: &Digest, _reason: &str) -> Result<()> {
        self.delete_blob(digest)
    }
    /// The same for a record. Default: delete it.
    fn quarantine_record(&self, ns: Namespace, name: &str, _reason: &str) -> Result<()> {
        self.delete_record(ns, name)
    }
    /// Record a use now (the last-use time gc's LRU reads back as `modified`). Default: put the
    /// record's bytes again.
    fn touch_record(&self, ns: Namespace, name: &str) -> Result<()> {
        if let Some(bytes) = self.get_record(ns, name)? {
            self.put_record(ns, name, &bytes, true)?;
        }
        Ok(())
    }
    /// Where a blob lives, for messages. Default: its name inside the store.
    fn blob_location(&self, digest: &Digest) -> PathBuf {
        PathBuf::from(format!("cas/blake3/{}", digest.to_hex()))
    }
    /// Where a record lives, for messages. Default: its name inside the store.
    fn record_location(&self, ns: Namespace, name: &str) -> PathBuf {
        PathBuf::from(format!("{}/{name}", ns.dir_name()))
    }
    /// Writes in progress or abandoned. Default: none (a backend whose puts are atomic has none).
    fn temp_files(&self) -> Result<Vec<TempInfo>> {
        Ok(Vec::new())
    }
    fn delete_temp(&self, _name: &str) -> Result<()> {
        Ok(())
    }
    /// (number of files, bytes) in quarantine. Default: none kept.
    fn quarantine_usage(&self) -> Result<(u64, u64)> {
        Ok((0, 0))
    }
}

mod boxed;
mod config;
#[cfg(test)]
mod memory;
#[cfg(test)]
mod tests;

pub use config::BackendConfig;
