//! `cas/blake3/ab/cd/<hex>`: immutable blobs named by the blake3 of their bytes.
//!
//! A blob is hashed while it is written to `tmp/` (one pass over the bytes), leased, and renamed
//! into place; renaming over an existing blob is harmless because equal names mean equal bytes.
//! After the rename nothing ever writes the file again, which is what makes the read-only memory
//! maps handed out by `open` safe: quarantine and gc only rename or unlink.

use std::fs::{self, File};
use std::io::{self, Read, Write};
use std::path::PathBuf;

use memmap2::Mmap;

use super::{mtime, not_found, remove_if_present, sync_dir, temp, LocalBackend};
use crate::backend::{Backend, BlobFile, ObjectInfo};
use crate::digest::Digest;
use crate::error::{io_err, Result};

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

/// `cas/blake3/<hex[0..2]>/<hex[2..4]>/<hex>`.
pub(super) fn path(b: &LocalBackend, d: &Digest) -> PathBuf {
    let hex = d.to_hex();
    b.root
        .join("cas/blake3")
        .join(&hex[0..2])
        .join(&hex[2..4])
        .join(hex)
}

pub(super) fn put(
    b: &LocalBackend,
    write: &mut dyn FnMut(&mut dyn io::Write) -> io::Result<()>,
) -> Result<(Digest, u64)> {
    let mut result = None;
    let tmp = temp::write(b, &mut |file| {
        let mut w = HashingWriter {
            file,
            hasher: blake3::Hasher::new(),
            len: 0,
        };
        write(&mut w).map_err(io_err(b.root.join("tmp")))?;
        result = Some((Digest(*w.hasher.finalize().as_bytes()), w.len));
        Ok(())
    })?;
    let Some((digest, len)) = result else {
        unreachable!("temp::write returns Ok only after fill ran")
    };
    let commit = (|| {
        // Lease before the blob becomes visible, so a concurrent gc that lists it also sees the lease.
        b.lease(&[], &[digest])?;
        let dest = path(b, &digest);
        let parent = dest.parent().unwrap_or(&b.root).to_path_buf();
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

pub(super) fn open(b: &LocalBackend, digest: &Digest) -> Result<Option<BlobFile>> {
    let path = path(b, digest);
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

pub(super) fn size(b: &LocalBackend, digest: &Digest) -> Result<Option<u64>> {
    let path = path(b, digest);
    match fs::metadata(&path) {
        Ok(m) => Ok(Some(m.len())),
        Err(e) if not_found(&e) => Ok(None),
        Err(e) => Err(io_err(&path)(e)),
    }
}

/// The blake3 of the bytes on disk now (which a corrupted file no longer matches).
pub(super) fn hash(b: &LocalBackend, digest: &Digest) -> Result<Option<Digest>> {
    let path = path(b, digest);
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

pub(super) fn delete(b: &LocalBackend, digest: &Digest) -> Result<()> {
    remove_if_present(&path(b, digest))
}

/// Every committed blob; files in `cas/` whose name is not a digest are not blobs and are skipped.
pub(super) fn list(b: &LocalBackend) -> Result<Vec<ObjectInfo>> {
    let mut files = Vec::new();
    LocalBackend::list_dir_files(&b.root.join("cas/blake3"), 2, &mut files)?;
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
