//! Entries that failed a check on the way to being used and were recomputed in this process:
//! what `run`, `eval`, `export`, `report` and `match` print on stderr and report in `--json` as
//! `repaired`.
//!
//! A lookup that finds an entry whose manifest is corrupt, or one of whose outputs is missing
//! or has the wrong size or header, quarantines what was bad and misses; so does a hit whose
//! point map holds a vertex the target does not have (`artifacts.rs`). A blob that does not
//! hash to its name (full verification, the default) is found when something is about to read
//! it (`Engine::verify_inputs`): it is quarantined and recorded here, and the plan runs again,
//! where its entry misses. The stage then recomputes, and since stages are deterministic the
//! rewritten outputs have the digests the entry named, so nothing downstream changes key.

use cycomatch_cache::{CacheError, MissReason};
use serde::Serialize;
use std::sync::Mutex;

use super::ArtifactError;

/// The environment variable that turns full verification of blobs off (`0`, `off`, `false`,
/// `no`): then only sizes, headers and index ranges are checked before a blob is used.
pub const VERIFY_ENV: &str = "CYCOMATCH_VERIFY_BLOBS";

/// Whether blobs are fully verified before first use (on unless `CYCOMATCH_VERIFY_BLOBS` says
/// otherwise).
pub fn verify_blobs() -> bool {
    match std::env::var(VERIFY_ENV) {
        Ok(v) => !matches!(
            v.trim().to_ascii_lowercase().as_str(),
            "0" | "off" | "false" | "no"
        ),
        Err(_) => true,
    }
}

/// One entry found damaged and recomputed.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Repair {
    /// The entry's label, `eigenbasis/tr_reg_000`.
    pub label: String,
    pub stage: String,
    pub key: String,
    /// The damaged output, when it was an output (not the manifest).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub output: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub blob: Option<String>,
    /// What was wrong.
    pub problem: String,
}

impl std::fmt::Display for Repair {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.label)?;
        if let Some(o) = &self.output {
            write!(f, ", output {o:?}")?;
        }
        if let Some(b) = &self.blob {
            write!(f, " (blob {})", &b[..b.len().min(16)])?;
        }
        write!(f, ": {}; quarantined and recomputed", self.problem)
    }
}

/// What was wrong, from a lookup's miss; `None` for an entry that was simply not there.
pub(super) fn from_miss(reason: &MissReason) -> Option<(Option<String>, Option<String>, String)> {
    match reason {
        MissReason::NotFound => None,
        MissReason::ManifestCorrupt { detail } => {
            Some((None, None, format!("corrupt manifest: {detail}")))
        }
        MissReason::OutputMissing { output, digest } => Some((
            Some(output.clone()),
            Some(digest.to_hex()),
            "blob missing".into(),
        )),
        MissReason::OutputCorrupt {
            output,
            digest,
            detail,
        } => Some((Some(output.clone()), Some(digest.to_hex()), detail.clone())),
    }
}

/// What was wrong, from opening a hit's outputs, when it is something a recompute mends.
pub(super) fn from_open(e: &ArtifactError) -> Option<(Option<String>, Option<String>, String)> {
    match e {
        ArtifactError::Cache(CacheError::CorruptBlob { digest, detail, .. }) => {
            Some((None, Some(digest.to_hex()), detail.clone()))
        }
        ArtifactError::Cache(CacheError::MissingBlob { digest, .. }) => {
            Some((None, Some(digest.to_hex()), "blob missing".into()))
        }
        ArtifactError::Cache(CacheError::Decode { digest, detail, .. }) => Some((
            None,
            Some(digest.to_hex()),
            format!("does not decode: {detail}"),
        )),
        ArtifactError::Corrupt {
            output,
            digest,
            detail,
            ..
        } => Some((Some(output.clone()), Some(digest.to_hex()), detail.clone())),
        _ => None,
    }
}

/// Names the output of `m` that a damaged blob was, when opening only knew its digest.
pub(super) fn name_output(
    d: (Option<String>, Option<String>, String),
    m: &cycomatch_cache::Manifest,
) -> (Option<String>, Option<String>, String) {
    let output = d.0.or_else(|| {
        let hex = d.1.as_deref()?;
        m.outputs
            .iter()
            .find(|(_, r)| r.digest.to_hex() == hex)
            .map(|(name, _)| name.clone())
    });
    (output, d.1, d.2)
}

/// The repairs of one engine, in the order they happened.
#[derive(Debug, Default)]
pub struct Repairs {
    inner: Mutex<Vec<Repair>>,
    /// How many of them have been printed (`unprinted`).
    printed: Mutex<usize>,
}

impl Repairs {
    /// Records `r`, unless the same entry's same blob is already recorded: a blob found
    /// damaged on the way to being read is recorded then, and found missing (quarantined) when
    /// the plan runs again to recompute it.
    pub(super) fn push(&self, r: Repair) {
        let mut v = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        let seen = v
            .iter()
            .any(|o| o.key == r.key && o.blob.is_some() && o.blob == r.blob);
        if !seen {
            v.push(r);
        }
    }

    /// The repairs not yet returned by this method (for printing each once).
    pub fn unprinted(&self) -> Vec<Repair> {
        let all = self.snapshot();
        let mut printed = self.printed.lock().unwrap_or_else(|p| p.into_inner());
        let new = all[(*printed).min(all.len())..].to_vec();
        *printed = all.len();
        new
    }

    pub fn snapshot(&self) -> Vec<Repair> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }
}
