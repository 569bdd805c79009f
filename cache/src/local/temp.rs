//! `tmp/`: where every write starts.
//!
//! Blobs and records are written to a fresh temporary file in the store's own `tmp/` (same file
//! system, so the final rename or link is atomic), fsynced and made read-only before they are
//! committed. A writer killed before the commit leaves only its temporary file, which nothing
//! reads; its name `<pid>-<host>-<unique>.tmp` lets gc tell a dead writer's leftovers from a
//! write still in progress.

use std::fs::{self, File, OpenOptions};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

use super::{is_old, remove_if_present, unique_suffix, LocalBackend};
use crate::backend::TempInfo;
use crate::error::{io_err, Result};
use crate::process;

fn make_read_only(file: &File, path: &Path) -> Result<()> {
    file.set_permissions(fs::Permissions::from_mode(0o444))
        .map_err(io_err(path))
}

/// A fresh temporary file in `tmp/`: `<pid>-<host>-<unique>.tmp`.
fn create(b: &LocalBackend) -> Result<(PathBuf, File)> {
    let me = process::current();
    let path = b
        .root
        .join("tmp")
        .join(format!("{}-{}-{}.tmp", me.pid, me.host, unique_suffix()));
    let file = OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&path)
        .map_err(io_err(&path))?;
    Ok((path, file))
}

/// Write `fill` into a temporary file, fsync it and make it read-only. On failure the
/// temporary file is removed.
pub(super) fn write(
    b: &LocalBackend,
    fill: &mut dyn FnMut(&mut File) -> Result<()>,
) -> Result<PathBuf> {
    let (path, mut file) = create(b)?;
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

/// Every file in `tmp/`, marked stale when its writer is a dead process of this host or it is
/// older than a day.
pub(super) fn list(b: &LocalBackend) -> Result<Vec<TempInfo>> {
    let mut files = Vec::new();
    LocalBackend::list_dir_files(&b.root.join("tmp"), 0, &mut files)?;
    let now = SystemTime::now();
    let me = process::current();
    Ok(files
        .into_iter()
        .filter_map(|(path, meta)| {
            let name = path.file_name()?.to_str()?.to_string();
            let old = is_old(&meta, now);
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

pub(super) fn delete(b: &LocalBackend, name: &str) -> Result<()> {
    remove_if_present(&b.root.join("tmp").join(name))
}
