//! The local file-system backend.
//!
//! ```text
//! <root>/LAYOUT                      "cycomatch-cache 1"
//!        cas/blake3/ab/cd/<hex>      blobs, read-only, named by blake3 of their bytes
//!        ac/ab/<key hex>             action manifests (sealed records)
//!        labels/ runs/ pins/         label, run and pin records, named by blake3 of their name
//!        leases/<host>-<pid>-<n>.lease  one per open store per process: held keys and blobs
//!        claims/<key hex>.claim       entries being computed now, by whom (heartbeat: mtime)
//!        tmp/<pid>-<host>-<n>.tmp    writes in progress (same file system, so rename is atomic)
//!        quarantine/                 blobs and records that failed a check, with a `.why` note
//! ```
//!
//! Every write goes to `tmp/`, is hashed while written, fsynced, made read-only, and only then renamed
//! (blobs, replaced records) or hard-linked (put-if-absent records) into place, after which the parent
//! directory is fsynced. A process killed at any instant therefore leaves a complete file or a stale
//! temporary file that nothing reads and gc removes.
//!
//! One concept per file, so each can be read (and its guarantees checked) on its own:
//!
//! * this file: the struct, opening a store (the layout check) and the helpers every part shares;
//!   the `Backend` impl here only delegates;
//! * `temp.rs`: the write path every commit starts from (`tmp/`), and listing what killed writers
//!   left behind;
//! * `blobs.rs`: `cas/`, immutable blobs named by their hash;
//! * `records.rs`: `ac/ labels/ runs/ pins/`, small records replaced or put-if-absent;
//! * `leases.rs`: `leases/`, what live processes hold, so gc spares it;
//! * `claims.rs`: `claims/`, what live processes are computing, so others wait for it;
//! * `quarantine.rs`: `quarantine/`, where what failed a check is moved so it becomes a miss.

mod blobs;
mod claims;
mod leases;
mod quarantine;
mod records;
mod temp;
#[cfg(test)]
mod tests;

use std::fs::{self, File};
use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use crate::backend::{Backend, BlobFile, LeaseInfo, Namespace, ObjectInfo, TempInfo};
use crate::claim::{ClaimInfo, ClaimOutcome};
use crate::digest::{ActionKey, Digest};
use crate::error::{io_err, CacheError, Result};

use leases::LeaseState;

const LAYOUT: &str = "cycomatch-cache 1";
/// Temporary files and foreign leases older than this are considered abandoned.
const STALE_AFTER: Duration = Duration::from_secs(24 * 3600);

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// Unique within this process (counter) and across restarts (time): temp, lease and quarantine
/// names carry it so two writers never pick the same file.
fn unique_suffix() -> String {
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    format!("{n}-{nanos}")
}

pub(crate) fn secs(t: SystemTime) -> u64 {
    t.duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

/// A store directory on a local (or shared POSIX) file system.
pub struct LocalBackend {
    root: PathBuf,
    lease: Mutex<LeaseState>,
    /// Shared with this store's heartbeat thread, which stops once the store is dropped.
    claims: std::sync::Arc<Mutex<claims::HeldClaims>>,
}

fn mtime(meta: &fs::Metadata) -> u64 {
    meta.modified().map(secs).unwrap_or(0)
}

fn not_found(e: &io::Error) -> bool {
    e.kind() == io::ErrorKind::NotFound
}

fn sync_dir(dir: &Path) -> Result<()> {
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(io_err(dir))
}

/// Remove a file; one that is already gone is not an error (another process got there first).
fn remove_if_present(path: &Path) -> Result<()> {
    match fs::remove_file(path) {
        Ok(()) => Ok(()),
        Err(e) if not_found(&e) => Ok(()),
        Err(e) => Err(io_err(path)(e)),
    }
}

/// Whether a file was last modified more than `STALE_AFTER` before `now`.
fn is_old(meta: &fs::Metadata, now: SystemTime) -> bool {
    meta.modified()
        .ok()
        .and_then(|m| now.duration_since(m).ok())
        .is_some_and(|age| age > STALE_AFTER)
}

/// Whether `root/LAYOUT` names this layout (false: there is none yet); another layout's name is
/// an error, never silently reused.
fn has_layout(root: &Path) -> Result<bool> {
    let layout = root.join("LAYOUT");
    match fs::read_to_string(&layout) {
        Ok(found) if found.trim() == LAYOUT => Ok(true),
        Ok(found) => Err(CacheError::LayoutVersion {
            path: root.to_path_buf(),
            found: found.trim().to_string(),
            expected: LAYOUT.into(),
        }),
        Err(e) if not_found(&e) => Ok(false),
        Err(e) => Err(io_err(&layout)(e)),
    }
}

impl LocalBackend {
    /// Open (creating if needed) a store at `root`.
    pub fn open(root: &Path) -> Result<LocalBackend> {
        for sub in [
            "cas/blake3",
            "ac",
            "labels",
            "runs",
            "pins",
            "leases",
            "claims",
            "tmp",
            "quarantine",
        ] {
            let d = root.join(sub);
            fs::create_dir_all(&d).map_err(io_err(&d))?;
        }
        if !has_layout(root)? {
            // Several processes may race here; each writes the same text atomically.
            let layout = root.join("LAYOUT");
            let tmp = root.join("tmp").join(format!("LAYOUT-{}", unique_suffix()));
            fs::write(&tmp, format!("{LAYOUT}\n")).map_err(io_err(&tmp))?;
            fs::rename(&tmp, &layout).map_err(io_err(&layout))?;
        }
        Ok(LocalBackend {
            root: root.to_path_buf(),
            lease: Mutex::new(LeaseState::default()),
            claims: Default::default(),
        })
    }

    /// Open an existing store without creating or writing anything (no subdirectories, no
    /// `LAYOUT`): the base of a read-only store (overlay.rs), which may sit on a read-only mount
    /// or be one the caller must not modify.
    pub fn open_existing(root: &Path) -> Result<LocalBackend> {
        if !has_layout(root)? {
            return Err(CacheError::NoStore {
                path: root.to_path_buf(),
            });
        }
        Ok(LocalBackend {
            root: root.to_path_buf(),
            lease: Mutex::new(LeaseState::default()),
            claims: Default::default(),
        })
    }

    /// Whether this process may write in the store at `root`: `None` when it may (or when
    /// `root` does not exist yet, so that `open` creates it and reports its own error), else
    /// why not. Asked by creating (and at once removing) a probe file in `tmp/` (in `root`
    /// when that is missing), named like a temporary write so that gc removes one a crash left.
    /// Only EROFS, EACCES and EPERM mean "read-only"; any other failure is an error.
    pub fn probe_writable(root: &Path) -> Result<Option<String>> {
        let tmp = root.join("tmp");
        let dir = if tmp.is_dir() {
            tmp
        } else if root.is_dir() {
            root.to_path_buf()
        } else {
            return Ok(None);
        };
        let me = crate::process::current();
        let path = dir.join(format!("{}-{}-{}.tmp", me.pid, me.host, unique_suffix()));
        match fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
        {
            Ok(file) => {
                drop(file);
                remove_if_present(&path)?;
                Ok(None)
            }
            Err(e)
                if matches!(
                    e.raw_os_error(),
                    Some(libc::EROFS | libc::EACCES | libc::EPERM)
                ) =>
            {
                Ok(Some(e.to_string()))
            }
            Err(e) => Err(io_err(&path)(e)),
        }
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Every plain file under `dir`, descending at most `depth` levels of subdirectories.
    /// A missing `dir`, or a file deleted while listing, is skipped (gc may run meanwhile).
    fn list_dir_files(
        dir: &Path,
        depth: usize,
        out: &mut Vec<(PathBuf, fs::Metadata)>,
    ) -> Result<()> {
        let entries = match fs::read_dir(dir) {
            Ok(e) => e,
            Err(e) if not_found(&e) => return Ok(()),
            Err(e) => return Err(io_err(dir)(e)),
        };
        for entry in entries {
            let entry = entry.map_err(io_err(dir))?;
            let path = entry.path();
            let meta = match fs::symlink_metadata(&path) {
                Ok(m) => m,
                Err(e) if not_found(&e) => continue, // deleted meanwhile
                Err(e) => return Err(io_err(&path)(e)),
            };
            if meta.is_dir() {
                if depth > 0 {
                    Self::list_dir_files(&path, depth - 1, out)?;
                }
            } else if meta.is_file() {
                out.push((path, meta));
            }
        }
        Ok(())
    }
}

impl Drop for LocalBackend {
    fn drop(&mut self) {
        // Best effort: a lease left behind by a crash is ignored by gc once the pid is dead.
        let _ = self.release_leases();
        claims::release_all(self);
    }
}

/// The trait is implemented by delegation to the concept files, so each operation's code sits
/// beside the part of the layout it touches.
impl Backend for LocalBackend {
    fn put_blob(
        &self,
        write: &mut dyn FnMut(&mut dyn io::Write) -> io::Result<()>,
    ) -> Result<(Digest, u64)> {
        blobs::put(self, write)
    }

    fn open_blob(&self, digest: &Digest) -> Result<Option<BlobFile>> {
        blobs::open(self, digest)
    }

    fn blob_size(&self, digest: &Digest) -> Result<Option<u64>> {
        blobs::size(self, digest)
    }

    fn hash_blob(&self, digest: &Digest) -> Result<Option<Digest>> {
        blobs::hash(self, digest)
    }

    fn quarantine_blob(&self, digest: &Digest, reason: &str) -> Result<()> {
        quarantine::blob(self, digest, reason)
    }

    fn delete_blob(&self, digest: &Digest) -> Result<()> {
        blobs::delete(self, digest)
    }

    fn list_blobs(&self) -> Result<Vec<ObjectInfo>> {
        blobs::list(self)
    }

    fn blob_location(&self, digest: &Digest) -> PathBuf {
        blobs::path(self, digest)
    }

    fn get_record(&self, ns: Namespace, name: &str) -> Result<Option<Vec<u8>>> {
        records::get(self, ns, name)
    }

    fn put_record(&self, ns: Namespace, name: &str, bytes: &[u8], overwrite: bool) -> Result<bool> {
        records::put(self, ns, name, bytes, overwrite)
    }

    fn delete_record(&self, ns: Namespace, name: &str) -> Result<()> {
        records::delete(self, ns, name)
    }

    fn quarantine_record(&self, ns: Namespace, name: &str, reason: &str) -> Result<()> {
        quarantine::record(self, ns, name, reason)
    }

    fn list_records(&self, ns: Namespace) -> Result<Vec<ObjectInfo>> {
        records::list(self, ns)
    }

    fn touch_record(&self, ns: Namespace, name: &str) -> Result<()> {
        records::touch(self, ns, name)
    }

    fn record_location(&self, ns: Namespace, name: &str) -> PathBuf {
        records::path(self, ns, name)
    }

    fn lease(&self, keys: &[ActionKey], blobs: &[Digest]) -> Result<()> {
        leases::lease(self, keys, blobs)
    }

    fn release_leases(&self) -> Result<()> {
        leases::release(self)
    }

    fn leases(&self) -> Result<Vec<LeaseInfo>> {
        leases::list(self)
    }

    fn delete_lease(&self, id: &str) -> Result<()> {
        leases::delete(self, id)
    }

    fn claim(&self, key: &ActionKey) -> Result<ClaimOutcome> {
        claims::claim(self, key)
    }

    fn release_claim(&self, key: &ActionKey) -> Result<()> {
        claims::release(self, key)
    }

    fn claims(&self) -> Result<Vec<ClaimInfo>> {
        claims::list(self)
    }

    fn delete_stale_claim(&self, key_hex: &str) -> Result<()> {
        claims::delete_stale(self, key_hex)
    }

    fn temp_files(&self) -> Result<Vec<TempInfo>> {
        temp::list(self)
    }

    fn delete_temp(&self, name: &str) -> Result<()> {
        temp::delete(self, name)
    }

    fn quarantine_usage(&self) -> Result<(u64, u64)> {
        quarantine::usage(self)
    }
}
