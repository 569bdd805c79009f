//! Read-only inspection for the CLI: `list`, `show`, `du`. Plain serialisable data, no printing.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::backend::{Backend, Namespace, ObjectInfo};
use crate::blob::{BlobKind, DType};
use crate::digest::{ActionKey, Digest};
use crate::error::{CacheError, Result};
use crate::key::KeyDescription;
use crate::record::{unseal, Manifest};
use crate::store::Store;

/// One action entry, as `list` shows it.
#[derive(Clone, Debug, Serialize)]
pub struct EntrySummary {
    pub key: ActionKey,
    pub stage: String,
    pub version: u32,
    pub label: String,
    /// Bytes of all outputs.
    pub total_size: u64,
    /// Seconds since the Unix epoch.
    pub created: u64,
    pub last_used: u64,
}

/// One output of an entry, as `show` shows it.
#[derive(Clone, Debug, Serialize)]
pub struct OutputDetail {
    pub name: String,
    pub digest: Digest,
    pub size: u64,
    /// For array blobs.
    pub dtype: Option<DType>,
    pub shape: Option<Vec<u64>>,
    /// Whether the blob is in the store with the recorded size.
    pub present: bool,
}

/// Everything about one entry.
#[derive(Clone, Debug, Serialize)]
pub struct EntryDetail {
    pub key: ActionKey,
    pub description: KeyDescription,
    pub label: String,
    pub created: u64,
    pub last_used: u64,
    /// Wall seconds the computation took, when its writer recorded it.
    pub compute_seconds: Option<f64>,
    pub outputs: Vec<OutputDetail>,
}

/// Disk use by part of the store.
#[derive(Clone, Debug, Default, Serialize)]
pub struct DuReport {
    /// Output bytes referenced by each stage's entries (a blob shared between entries or stages
    /// counts in each: what each stage would need on its own).
    pub by_stage: BTreeMap<String, u64>,
    /// Bytes each stage's entries put in the store: every blob counted once, for the oldest entry
    /// that refers to it (ties: the smaller key), so the stages add up to the referenced blobs'
    /// bytes and a stage that only re-references another's outputs (a point-map stage storing the
    /// solve's maps again) adds nothing.
    pub stored_by_stage: BTreeMap<String, u64>,
    pub blobs: u64,
    pub blob_count: u64,
    pub manifests: u64,
    pub manifest_count: u64,
    /// Labels, runs and pins.
    pub metadata: u64,
    pub quarantine: u64,
    pub quarantine_count: u64,
    pub temp: u64,
    pub temp_count: u64,
    /// Everything above except `by_stage`.
    pub total: u64,
}

/// Every manifest in the store, decoded, and those that do not decode (with why). Read-only.
pub(crate) struct Scan {
    pub good: Vec<(ObjectInfo, Manifest)>,
    pub corrupt: Vec<(ObjectInfo, String)>,
}

impl<B: Backend> Store<B> {
    pub(crate) fn scan_entries(&self) -> Result<Scan> {
        let mut scan = Scan {
            good: Vec::new(),
            corrupt: Vec::new(),
        };
        for info in self.backend().list_records(Namespace::Action)? {
            let Some(bytes) = self.backend().get_record(Namespace::Action, &info.name)? else {
                continue; // deleted meanwhile
            };
            let checked = unseal::<Manifest>(&bytes).and_then(|m| {
                if m.key.to_hex() != info.name || m.description.key() != m.key {
                    Err("manifest's key does not match its name or its description".to_string())
                } else {
                    Ok(m)
                }
            });
            match checked {
                Ok(m) => scan.good.push((info, m)),
                Err(detail) => scan.corrupt.push((info, detail)),
            }
        }
        Ok(scan)
    }

    /// Every readable entry, sorted by stage, then label.
    pub fn list(&self) -> Result<Vec<EntrySummary>> {
        let mut out: Vec<EntrySummary> = self
            .scan_entries()?
            .good
            .into_iter()
            .map(|(info, m)| EntrySummary {
                key: m.key,
                stage: m.description.stage.clone(),
                version: m.description.version,
                label: m.label.clone(),
                total_size: m.total_size(),
                created: m.created,
                last_used: info.modified,
            })
            .collect();
        out.sort_by(|a, b| (&a.stage, &a.label, a.key).cmp(&(&b.stage, &b.label, b.key)));
        Ok(out)
    }

    /// One entry by key or unique key prefix (hex).
    pub fn show(&self, key_or_prefix: &str) -> Result<EntryDetail> {
        let prefix = key_or_prefix.trim().to_ascii_lowercase();
        if prefix.is_empty() || !prefix.chars().all(|c| c.is_ascii_hexdigit()) {
            return Err(CacheError::BadHex {
                text: key_or_prefix.to_string(),
                detail: "a key or key prefix is made of hexadecimal digits".into(),
            });
        }
        let matches: Vec<ObjectInfo> = self
            .backend()
            .list_records(Namespace::Action)?
            .into_iter()
            .filter(|i| i.name.starts_with(&prefix))
            .collect();
        let info = match matches.len() {
            0 => return Err(CacheError::NoSuchEntry { prefix }),
            1 => &matches[0],
            count => return Err(CacheError::AmbiguousPrefix { prefix, count }),
        };
        let key = ActionKey::from_hex(&info.name)?;
        let m = match self.read_manifest(&key)? {
            Some(Ok(m)) => m,
            Some(Err(detail)) => {
                return Err(CacheError::CorruptRecord {
                    path: self
                        .backend()
                        .record_location(Namespace::Action, &info.name),
                    detail: format!("{detail} (moved to quarantine)"),
                })
            }
            None => return Err(CacheError::NoSuchEntry { prefix }),
        };
        let mut outputs = Vec::new();
        for (name, r) in &m.outputs {
            let (dtype, shape) = match &r.kind {
                BlobKind::Bytes => (None, None),
                BlobKind::Array { dtype, shape } => (Some(*dtype), Some(shape.clone())),
            };
            outputs.push(OutputDetail {
                name: name.clone(),
                digest: r.digest,
                size: r.size,
                dtype,
                shape,
                present: self.backend().blob_size(&r.digest)? == Some(r.size),
            });
        }
        Ok(EntryDetail {
            key: m.key,
            description: m.description,
            label: m.label,
            created: m.created,
            last_used: info.modified,
            compute_seconds: m.compute_seconds,
            outputs,
        })
    }

    /// Bytes by stage and by part of the store.
    pub fn du(&self) -> Result<DuReport> {
        let b = self.backend();
        let mut r = DuReport::default();
        for blob in b.list_blobs()? {
            r.blobs += blob.size;
            r.blob_count += 1;
        }
        let scan = self.scan_entries()?;
        for (info, m) in &scan.good {
            r.manifests += info.size;
            r.manifest_count += 1;
            *r.by_stage.entry(m.description.stage.clone()).or_default() += m.total_size();
            r.stored_by_stage
                .entry(m.description.stage.clone())
                .or_default();
        }
        let mut oldest: Vec<&Manifest> = scan.good.iter().map(|(_, m)| m).collect();
        oldest.sort_by_key(|m| (m.created, m.key));
        let mut counted = std::collections::HashSet::new();
        for m in oldest {
            for b in m.outputs.values() {
                if counted.insert(b.digest) {
                    *r.stored_by_stage
                        .entry(m.description.stage.clone())
                        .or_default() += b.size;
                }
            }
        }
        for (info, _) in &scan.corrupt {
            r.manifests += info.size;
            r.manifest_count += 1;
        }
        for ns in [Namespace::Label, Namespace::Run, Namespace::Pin] {
            r.metadata += b.list_records(ns)?.iter().map(|i| i.size).sum::<u64>();
        }
        (r.quarantine_count, r.quarantine) = b.quarantine_usage()?;
        for t in b.temp_files()? {
            r.temp += t.size;
            r.temp_count += 1;
        }
        r.total = r.blobs + r.manifests + r.metadata + r.quarantine + r.temp;
        Ok(r)
    }
}
