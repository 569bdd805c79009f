//! `ac/ab/<key hex>`, `labels/`, `runs/`, `pins/`: small sealed records.
//!
//! A record is written to `tmp/` first, then either renamed over the old one (an atomic replace:
//! labels, runs, pins, a manifest that failed its check) or hard-linked into place (put-if-absent:
//! link(2) fails when the name exists, so of two processes computing the same action the first
//! writer wins and the second reads its manifest). Action manifests are spread over 256
//! subdirectories by the first two hex digits of their key; the other namespaces are flat.

use std::fs::{self, File};
use std::io::{self, Write};
use std::path::PathBuf;
use std::time::SystemTime;

use super::{mtime, not_found, remove_if_present, sync_dir, temp, LocalBackend};
use crate::backend::{Namespace, ObjectInfo};
use crate::error::{io_err, Result};

pub(super) fn path(b: &LocalBackend, ns: Namespace, name: &str) -> PathBuf {
    let dir = b.root.join(ns.dir_name());
    if ns == Namespace::Action && name.len() > 2 {
        dir.join(&name[0..2]).join(name)
    } else {
        dir.join(name)
    }
}

pub(super) fn get(b: &LocalBackend, ns: Namespace, name: &str) -> Result<Option<Vec<u8>>> {
    let path = path(b, ns, name);
    match fs::read(&path) {
        Ok(bytes) => Ok(Some(bytes)),
        Err(e) if not_found(&e) => Ok(None),
        Err(e) => Err(io_err(&path)(e)),
    }
}

/// Returns false when `overwrite` is false and the record already existed (it is kept).
pub(super) fn put(
    b: &LocalBackend,
    ns: Namespace,
    name: &str,
    bytes: &[u8],
    overwrite: bool,
) -> Result<bool> {
    let dest = path(b, ns, name);
    let parent = dest.parent().unwrap_or(&b.root).to_path_buf();
    fs::create_dir_all(&parent).map_err(io_err(&parent))?;
    let tmp = temp::write(b, &mut |file| {
        file.write_all(bytes).map_err(io_err(b.root.join("tmp")))
    })?;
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

pub(super) fn delete(b: &LocalBackend, ns: Namespace, name: &str) -> Result<()> {
    remove_if_present(&path(b, ns, name))
}

pub(super) fn list(b: &LocalBackend, ns: Namespace) -> Result<Vec<ObjectInfo>> {
    let mut files = Vec::new();
    let depth = if ns == Namespace::Action { 1 } else { 0 };
    LocalBackend::list_dir_files(&b.root.join(ns.dir_name()), depth, &mut files)?;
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

/// Set the modification time to now: the last-use time gc's LRU reads back as `modified`.
pub(super) fn touch(b: &LocalBackend, ns: Namespace, name: &str) -> Result<()> {
    let path = path(b, ns, name);
    // futimens needs ownership, not write permission, so a read-only file opened for reading
    // can still have its modification time set.
    File::open(&path)
        .and_then(|f| f.set_modified(SystemTime::now()))
        .map_err(io_err(&path))
}
