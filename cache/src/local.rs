//! The local file-system backend.
//!
//! ```text
//! <root>/LAYOUT                      "cycomatch-cache 1"
//!        cas/blake3/ab/cd/<hex>      blobs, read-only, named by blake3 of their bytes
//!        ac/ab/<key hex>             action manifests (sealed records)
//!        labels/ runs/ pins/         label, run and pin records, named by blake3 of their name
//!        leases/<host>-<pid>-<n>.lease  one per open store per process: held keys and blobs
//!        tmp/<pid>-<host>-<n>.tmp    writes in progress (same file system, so rename is atomic)
//!        quarantine/                 blobs and records that failed a check, with a `.why` note
//! ```
//!
//! Every write goes to `tmp/`, is hashed while written, fsynced, made read-only, and only then renamed
//! (blobs, replaced records) or hard-linked (put-if-absent records) into place, after which the parent
//! directory is fsynced. A process killed at any instant therefore leaves a complete file or a stale
//! temporary file that nothing reads and gc removes.

use std::collections::HashSet;
use std::fs::{self, File, OpenOptions};
use std::io::{self, Read, Write};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use memmap2::Mmap;

use crate::backend::{Backend, BlobFile, LeaseInfo, Namespace, ObjectInfo, TempInfo};
use crate::digest::{ActionKey, Digest};
use crate::error::{io_err, CacheError, Result};
use crate::process;

const LAYOUT: &str = "cycomatch-cache 1";
/// Temporary files and foreign leases older than this are considered abandoned.
const STALE_AFTER: Duration = Duration::from_secs(24 * 3600);

static COUNTER: AtomicU64 = AtomicU64::new(0);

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

struct LeaseState {
    file: Option<(PathBuf, File)>,
    keys: HashSet<ActionKey>,
    blobs: HashSet<Digest>,
}

/// A store directory on a local (or shared POSIX) file system.
pub struct LocalBackend {
    root: PathBuf,
    lease: Mutex<LeaseState>,
}

/// Hashes every byte on its way to the file.
struct HashingWriter<'a> {
    file: &'a mut File,
    hasher: blake3::Hasher,
    len: u64,
}

impl Write for HashingWriter<'_> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.file.write(buf)?;
        self.hash(&buf[..n]);
        Ok(n)
    }
    fn write_all(&mut self, buf: &[u8]) -> io::Result<()> {
        // Hash and write in chunks so each chunk is still in cache for the second pass.
        for chunk in buf.chunks(4 << 20) {
            self.hash(chunk);
            self.file.write_all(chunk)?;
        }
        Ok(())
    }
    fn flush(&mut self) -> io::Result<()> {
        self.file.flush()
    }
}

impl HashingWriter<'_> {
    fn hash(&mut self, bytes: &[u8]) {
        if bytes.len() >= 1 << 20 {
            self.hasher.update_rayon(bytes);
        } else {
            self.hasher.update(bytes);
        }
        self.len += bytes.len() as u64;
    }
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

fn make_read_only(file: &File, path: &Path) -> Result<()> {
    file.set_permissions(fs::Permissions::from_mode(0o444))
        .map_err(io_err(path))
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
            "tmp",
            "quarantine",
        ] {
            let d = root.join(sub);
            fs::create_dir_all(&d).map_err(io_err(&d))?;
        }
        let layout = root.join("LAYOUT");
        match fs::read_to_string(&layout) {
            Ok(found) if found.trim() == LAYOUT => {}
            Ok(found) => {
                return Err(CacheError::LayoutVersion {
                    path: root.to_path_buf(),
                    found: found.trim().to_string(),
                    expected: LAYOUT.into(),
                })
            }
            Err(e) if not_found(&e) => {
                // Several processes may race here; each writes the same text atomically.
                let tmp = root.join("tmp").join(format!("LAYOUT-{}", unique_suffix()));
                fs::write(&tmp, format!("{LAYOUT}\n")).map_err(io_err(&tmp))?;
                fs::rename(&tmp, &layout).map_err(io_err(&layout))?;
            }
            Err(e) => return Err(io_err(&layout)(e)),
        }
        Ok(LocalBackend {
            root: root.to_path_buf(),
            lease: Mutex::new(LeaseState {
                file: None,
                keys: HashSet::new(),
                blobs: HashSet::new(),
            }),
        })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    fn blob_path(&self, d: &Digest) -> PathBuf {
        let hex = d.to_hex();
        self.root
            .join("cas/blake3")
            .join(&hex[0..2])
            .join(&hex[2..4])
            .join(hex)
    }

    fn record_path(&self, ns: Namespace, name: &str) -> PathBuf {
        let dir = self.root.join(ns.dir_name());
        if ns == Namespace::Action && name.len() > 2 {
            dir.join(&name[0..2]).join(name)
        } else {
            dir.join(name)
        }
    }

    /// A fresh temporary file in `tmp/`: `<pid>-<host>-<unique>.tmp`.
    fn temp_file(&self) -> Result<(PathBuf, File)> {
        let me = process::current();
        let path =
            self.root
                .join("tmp")
                .join(format!("{}-{}-{}.tmp", me.pid, me.host, unique_suffix()));
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(io_err(&path))?;
        Ok((path, file))
    }

    fn quarantine_path(&self, what: &str, name: &str) -> PathBuf {
        self.root
            .join("quarantine")
            .join(format!("{what}-{name}-{}", unique_suffix()))
    }

    fn quarantine(&self, from: &Path, what: &str, name: &str, reason: &str) -> Result<()> {
        let to = self.quarantine_path(what, name);
        match fs::rename(from, &to) {
            Ok(()) => {
                let note = to.with_extension("why");
                // The note is advice for a human; failing to write it must not fail the read.
                let _ = fs::write(note, format!("{}\n{reason}\n", from.display()));
                Ok(())
            }
            // Someone else (another process) already moved or deleted it.
            Err(e) if not_found(&e) => Ok(()),
            Err(e) => Err(io_err(from)(e)),
        }
    }

    /// Write `fill` into a temporary file, fsync it and make it read-only.
    fn write_temp(&self, fill: &mut dyn FnMut(&mut File) -> Result<()>) -> Result<PathBuf> {
        let (path, mut file) = self.temp_file()?;
        let res = (|| {
            fill(&mut file)?;
            file.sync_all().map_err(io_err(&path))?;
            make_read_only(&file, &path)
        })();
        match res {
            Ok(()) => Ok(path),
            Err(e) => {
                let _ = fs::remove_file(&path);
                Err(e)
            }
        }
    }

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

    fn lease_line(keys: &[ActionKey], blobs: &[Digest], st: &mut LeaseState) -> String {
        let mut text = String::new();
        for k in keys {
            if st.keys.insert(*k) {
                text.push_str("a ");
                text.push_str(&k.to_hex());
                text.push('\n');
            }
        }
        for b in blobs {
            if st.blobs.insert(*b) {
                text.push_str("b ");
                text.push_str(&b.to_hex());
                text.push('\n');
            }
        }
        text
    }
}

impl Drop for LocalBackend {
    fn drop(&mut self) {
        // Best effort: a lease left behind by a crash is ignored by gc once the pid is dead.
        let _ = self.release_leases();
    }
}

/// A lease file's header fields and held items.
struct ParsedLease {
    host: String,
    pid: u32,
    start: u64,
    keys: Vec<ActionKey>,
    blobs: Vec<Digest>,
}

fn parse_lease(text: &str) -> Option<ParsedLease> {
    let mut lines = text.lines();
    let head = lines.next()?;
    let mut fields = head.split_whitespace();
    if fields.next()? != "cycomatch-lease" || fields.next()? != "1" {
        return None;
    }
    let (mut host, mut pid, mut start) = (None, None, 0u64);
    for f in fields {
        if let Some(v) = f.strip_prefix("host=") {
            host = Some(v.to_string());
        } else if let Some(v) = f.strip_prefix("pid=") {
            pid = v.parse().ok();
        } else if let Some(v) = f.strip_prefix("start=") {
            start = v.parse().ok()?;
        }
    }
    let (mut keys, mut blobs) = (Vec::new(), Vec::new());
    for line in lines {
        // A line cut short by a crash is simply skipped.
        if let Some(h) = line.strip_prefix("a ") {
            if let Ok(k) = ActionKey::from_hex(h) {
                keys.push(k);
            }
        } else if let Some(h) = line.strip_prefix("b ") {
            if let Ok(d) = Digest::from_hex(h) {
                blobs.push(d);
            }
        }
    }
    Some(ParsedLease {
        host: host?,
        pid: pid?,
        start,
        keys,
        blobs,
    })
}

impl Backend for LocalBackend {
    fn put_blob(
        &self,
        write: &mut dyn FnMut(&mut dyn io::Write) -> io::Result<()>,
    ) -> Result<(Digest, u64)> {
        let mut result = None;
        let tmp = self.write_temp(&mut |file| {
            let mut w = HashingWriter {
                file,
                hasher: blake3::Hasher::new(),
                len: 0,
            };
            write(&mut w).map_err(io_err(self.root.join("tmp")))?;
            result = Some((Digest(*w.hasher.finalize().as_bytes()), w.len));
            Ok(())
        })?;
        let Some((digest, len)) = result else {
            unreachable!("write_temp returns Ok only after fill ran")
        };
        let commit = (|| {
            // Lease before the blob becomes visible, so a concurrent gc that lists it also sees the lease.
            self.lease(&[], &[digest])?;
            let dest = self.blob_path(&digest);
            let parent = dest.parent().unwrap_or(&self.root).to_path_buf();
            fs::create_dir_all(&parent).map_err(io_err(&parent))?;
            // Renaming over an existing blob is harmless: same digest, same bytes.
            fs::rename(&tmp, &dest).map_err(io_err(&dest))?;
            sync_dir(&parent)
        })();
        if commit.is_err() {
            let _ = fs::remove_file(&tmp);
        }
        commit.map(|()| (digest, len))
    }

    fn open_blob(&self, digest: &Digest) -> Result<Option<BlobFile>> {
        let path = self.blob_path(digest);
        let file = match File::open(&path) {
            Ok(f) => f,
            Err(e) if not_found(&e) => return Ok(None),
            Err(e) => return Err(io_err(&path)(e)),
        };
        let size = file.metadata().map_err(io_err(&path))?.len();
        let map = if size == 0 {
            None
        } else {
            // SAFETY: committed blobs are immutable (see blob.rs): never written after the rename
            // that made them visible; quarantine and gc rename or unlink, which keeps this mapping valid.
            Some(unsafe { Mmap::map(&file) }.map_err(io_err(&path))?)
        };
        Ok(Some(BlobFile {
            map,
            size,
            location: path,
        }))
    }

    fn blob_size(&self, digest: &Digest) -> Result<Option<u64>> {
        let path = self.blob_path(digest);
        match fs::metadata(&path) {
            Ok(m) => Ok(Some(m.len())),
            Err(e) if not_found(&e) => Ok(None),
            Err(e) => Err(io_err(&path)(e)),
        }
    }

    fn hash_blob(&self, digest: &Digest) -> Result<Option<Digest>> {
        let path = self.blob_path(digest);
        let mut file = match File::open(&path) {
            Ok(f) => f,
            Err(e) if not_found(&e) => return Ok(None),
            Err(e) => return Err(io_err(&path)(e)),
        };
        let size = file.metadata().map_err(io_err(&path))?.len();
        let mut h = blake3::Hasher::new();
        if size >= 1 << 20 {
            h.update_mmap_rayon(&path).map_err(io_err(&path))?;
        } else {
            let mut buf = Vec::with_capacity(size as usize);
            file.read_to_end(&mut buf).map_err(io_err(&path))?;
            h.update(&buf);
        }
        Ok(Some(Digest(*h.finalize().as_bytes())))
    }

    fn quarantine_blob(&self, digest: &Digest, reason: &str) -> Result<()> {
        self.quarantine(&self.blob_path(digest), "blob", &digest.to_hex(), reason)
    }

    fn delete_blob(&self, digest: &Digest) -> Result<()> {
        let path = self.blob_path(digest);
        match fs::remove_file(&path) {
            Ok(()) => Ok(()),
            Err(e) if not_found(&e) => Ok(()),
            Err(e) => Err(io_err(&path)(e)),
        }
    }

    fn list_blobs(&self) -> Result<Vec<ObjectInfo>> {
        let mut files = Vec::new();
        Self::list_dir_files(&self.root.join("cas/blake3"), 2, &mut files)?;
        Ok(files
            .into_iter()
            .filter_map(|(path, meta)| {
                let name = path.file_name()?.to_str()?.to_string();
                Digest::from_hex(&name).ok()?;
                Some(ObjectInfo {
                    name,
                    size: meta.len(),
                    modified: mtime(&meta),
                })
            })
            .collect())
    }

    fn blob_location(&self, digest: &Digest) -> PathBuf {
        self.blob_path(digest)
    }

    fn get_record(&self, ns: Namespace, name: &str) -> Result<Option<Vec<u8>>> {
        let path = self.record_path(ns, name);
        match fs::read(&path) {
            Ok(b) => Ok(Some(b)),
            Err(e) if not_found(&e) => Ok(None),
            Err(e) => Err(io_err(&path)(e)),
        }
    }

    fn put_record(&self, ns: Namespace, name: &str, bytes: &[u8], overwrite: bool) -> Result<bool> {
        let dest = self.record_path(ns, name);
        let parent = dest.parent().unwrap_or(&self.root).to_path_buf();
        fs::create_dir_all(&parent).map_err(io_err(&parent))?;
        let tmp = self
            .write_temp(&mut |file| file.write_all(bytes).map_err(io_err(self.root.join("tmp"))))?;
        let created = if overwrite {
            fs::rename(&tmp, &dest)
                .map_err(io_err(&dest))
                .map(|()| true)
        } else {
            // link(2) fails if the name exists: an atomic put-if-absent, first writer wins.
            let r = match fs::hard_link(&tmp, &dest) {
                Ok(()) => Ok(true),
                Err(e) if e.kind() == io::ErrorKind::AlreadyExists => Ok(false),
                Err(e) => Err(io_err(&dest)(e)),
            };
            let _ = fs::remove_file(&tmp);
            r
        };
        if created.is_err() {
            let _ = fs::remove_file(&tmp);
        }
        let created = created?;
        if created {
            sync_dir(&parent)?;
        }
        Ok(created)
    }

    fn delete_record(&self, ns: Namespace, name: &str) -> Result<()> {
        let path = self.record_path(ns, name);
        match fs::remove_file(&path) {
            Ok(()) => Ok(()),
            Err(e) if not_found(&e) => Ok(()),
            Err(e) => Err(io_err(&path)(e)),
        }
    }

    fn quarantine_record(&self, ns: Namespace, name: &str, reason: &str) -> Result<()> {
        self.quarantine(&self.record_path(ns, name), ns.dir_name(), name, reason)
    }

    fn list_records(&self, ns: Namespace) -> Result<Vec<ObjectInfo>> {
        let mut files = Vec::new();
        let depth = if ns == Namespace::Action { 1 } else { 0 };
        Self::list_dir_files(&self.root.join(ns.dir_name()), depth, &mut files)?;
        Ok(files
            .into_iter()
            .filter_map(|(path, meta)| {
                Some(ObjectInfo {
                    name: path.file_name()?.to_str()?.to_string(),
                    size: meta.len(),
                    modified: mtime(&meta),
                })
            })
            .collect())
    }

    fn touch_record(&self, ns: Namespace, name: &str) -> Result<()> {
        let path = self.record_path(ns, name);
        // futimens needs ownership, not write permission, so a read-only file opened for reading
        // can still have its modification time set.
        File::open(&path)
            .and_then(|f| f.set_modified(SystemTime::now()))
            .map_err(io_err(&path))
    }

    fn record_location(&self, ns: Namespace, name: &str) -> PathBuf {
        self.record_path(ns, name)
    }

    fn lease(&self, keys: &[ActionKey], blobs: &[Digest]) -> Result<()> {
        let mut st = self.lease.lock().unwrap_or_else(|p| p.into_inner());
        let text = Self::lease_line(keys, blobs, &mut st);
        if text.is_empty() {
            return Ok(());
        }
        if st.file.is_none() {
            let me = process::current();
            let path = self.root.join("leases").join(format!(
                "{}-{}-{}.lease",
                me.host,
                me.pid,
                unique_suffix()
            ));
            let mut file = OpenOptions::new()
                .append(true)
                .create_new(true)
                .open(&path)
                .map_err(io_err(&path))?;
            writeln!(
                file,
                "cycomatch-lease 1 host={} pid={} start={}",
                me.host, me.pid, me.start
            )
            .map_err(io_err(&path))?;
            st.file = Some((path, file));
        }
        if let Some((path, file)) = st.file.as_mut() {
            // One append per call; gc reads whole lines and skips a torn last line.
            file.write_all(text.as_bytes())
                .map_err(io_err(path.clone()))?;
        }
        Ok(())
    }

    fn release_leases(&self) -> Result<()> {
        let mut st = self.lease.lock().unwrap_or_else(|p| p.into_inner());
        st.keys.clear();
        st.blobs.clear();
        if let Some((path, file)) = st.file.take() {
            drop(file);
            match fs::remove_file(&path) {
                Ok(()) => {}
                Err(e) if not_found(&e) => {}
                Err(e) => return Err(io_err(&path)(e)),
            }
        }
        Ok(())
    }

    fn leases(&self) -> Result<Vec<LeaseInfo>> {
        let mut files = Vec::new();
        Self::list_dir_files(&self.root.join("leases"), 0, &mut files)?;
        let now = SystemTime::now();
        let mut out = Vec::new();
        for (path, meta) in files {
            let Some(id) = path
                .file_name()
                .and_then(|n| n.to_str())
                .map(str::to_string)
            else {
                continue;
            };
            let text = match fs::read_to_string(&path) {
                Ok(t) => t,
                Err(e) if not_found(&e) => continue,
                Err(e) => return Err(io_err(&path)(e)),
            };
            let old = meta
                .modified()
                .ok()
                .and_then(|m| now.duration_since(m).ok())
                .is_some_and(|age| age > STALE_AFTER);
            match parse_lease(&text) {
                Some(ParsedLease {
                    host,
                    pid,
                    start,
                    keys,
                    blobs,
                }) => {
                    let same_host = host == process::current().host;
                    let live = process::is_alive(&host, pid, start) && (same_host || !old);
                    out.push(LeaseInfo {
                        id,
                        host,
                        pid,
                        live,
                        keys,
                        blobs,
                    });
                }
                // Header not written completely: the writer died at creation (or is creating it now).
                None => out.push(LeaseInfo {
                    id,
                    host: String::new(),
                    pid: 0,
                    live: !old && text.is_empty(),
                    keys: Vec::new(),
                    blobs: Vec::new(),
                }),
            }
        }
        Ok(out)
    }

    fn delete_lease(&self, id: &str) -> Result<()> {
        let path = self.root.join("leases").join(id);
        match fs::remove_file(&path) {
            Ok(()) => Ok(()),
            Err(e) if not_found(&e) => Ok(()),
            Err(e) => Err(io_err(&path)(e)),
        }
    }

    fn temp_files(&self) -> Result<Vec<TempInfo>> {
        let mut files = Vec::new();
        Self::list_dir_files(&self.root.join("tmp"), 0, &mut files)?;
        let now = SystemTime::now();
        let me = process::current();
        Ok(files
            .into_iter()
            .filter_map(|(path, meta)| {
                let name = path.file_name()?.to_str()?.to_string();
                let old = meta
                    .modified()
                    .ok()
                    .and_then(|m| now.duration_since(m).ok())
                    .is_some_and(|age| age > STALE_AFTER);
                let mut parts = name.splitn(3, '-');
                let pid: Option<u32> = parts.next().and_then(|p| p.parse().ok());
                let host = parts.next().unwrap_or("");
                let dead = match pid {
                    // Without a start time the pid check alone decides (tmp files are short-lived).
                    Some(pid) => host == me.host && !process::is_alive(host, pid, 0),
                    None => false,
                };
                Some(TempInfo {
                    name,
                    size: meta.len(),
                    stale: old || dead,
                })
            })
            .collect())
    }

    fn delete_temp(&self, name: &str) -> Result<()> {
        let path = self.root.join("tmp").join(name);
        match fs::remove_file(&path) {
            Ok(()) => Ok(()),
            Err(e) if not_found(&e) => Ok(()),
            Err(e) => Err(io_err(&path)(e)),
        }
    }

    fn quarantine_usage(&self) -> Result<(u64, u64)> {
        let mut files = Vec::new();
        Self::list_dir_files(&self.root.join("quarantine"), 0, &mut files)?;
        Ok((files.len() as u64, files.iter().map(|(_, m)| m.len()).sum()))
    }
}
