//! `quarantine/`: where blobs and records that failed a check go.
//!
//! Moving a bad file aside (rather than deleting it) makes it a miss at once — the stage that
//! made it recomputes — while keeping the evidence, with a `.why` note beside it saying where it
//! came from and what was wrong, for a human to look at. `cache verify` and `du` report the space.

use std::fs;
use std::path::{Path, PathBuf};

use super::{blobs, not_found, records, unique_suffix, LocalBackend};
use crate::backend::Namespace;
use crate::digest::Digest;
use crate::error::{io_err, Result};

/// `quarantine/<what>-<name>-<unique>`: never overwrites an earlier quarantined copy.
fn target(b: &LocalBackend, what: &str, name: &str) -> PathBuf {
    b.root
        .join("quarantine")
        .join(format!("{what}-{name}-{}", unique_suffix()))
}

fn move_aside(b: &LocalBackend, from: &Path, what: &str, name: &str, reason: &str) -> Result<()> {
    let to = target(b, what, name);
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

pub(super) fn blob(b: &LocalBackend, digest: &Digest, reason: &str) -> Result<()> {
    move_aside(b, &blobs::path(b, digest), "blob", &digest.to_hex(), reason)
}

pub(super) fn record(b: &LocalBackend, ns: Namespace, name: &str, reason: &str) -> Result<()> {
    move_aside(b, &records::path(b, ns, name), ns.dir_name(), name, reason)
}

/// (number of files, bytes) in quarantine, `.why` notes included.
pub(super) fn usage(b: &LocalBackend) -> Result<(u64, u64)> {
    let mut files = Vec::new();
    LocalBackend::list_dir_files(&b.root.join("quarantine"), 0, &mut files)?;
    Ok((files.len() as u64, files.iter().map(|(_, m)| m.len()).sum()))
}
