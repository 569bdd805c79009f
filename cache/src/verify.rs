//! Full integrity check: the blake3 of every blob against its name, every manifest's checksum and
//! key, every output's presence, size and header; labels, runs and pins decode. With `repair`,
//! corrupt blobs and records go to quarantine and the entries that reference a bad or missing blob
//! are dropped, so the stages that made them recompute.

use std::collections::{BTreeMap, BTreeSet};

use serde::Serialize;

use crate::backend::{Backend, Namespace};
use crate::blob::{parse_header, BlobKind};
use crate::digest::{ActionKey, Digest};
use crate::error::Result;
use crate::record::{unseal, LabelRecord, PinRecord, RunRecord};
use crate::store::Store;

/// One problem found.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "issue", rename_all = "snake_case")]
pub enum VerifyIssue {
    /// A blob whose bytes do not hash to its name.
    CorruptBlob { digest: Digest, detail: String },
    /// A manifest or other record that fails its checksum or does not decode.
    CorruptRecord {
        namespace: String,
        name: String,
        detail: String,
    },
    /// An entry whose output blob is not in the store.
    MissingBlob {
        key: ActionKey,
        output: String,
        digest: Digest,
    },
    /// An entry whose output blob has the wrong size or header for the manifest.
    MismatchedBlob {
        key: ActionKey,
        output: String,
        digest: Digest,
        detail: String,
    },
}

/// What `verify` found (and, with repair, did).
#[derive(Clone, Debug, Default, Serialize)]
pub struct VerifyReport {
    pub blobs_checked: u64,
    pub bytes_checked: u64,
    pub records_checked: u64,
    pub issues: Vec<VerifyIssue>,
    pub repaired: bool,
    /// Entries removed because they referenced a bad or missing blob (repair only).
    pub dropped_entries: Vec<ActionKey>,
    /// Their labels (`eigenbasis/tr_reg_000`), in the same order.
    pub dropped_labels: Vec<String>,
}

impl VerifyReport {
    pub fn is_clean(&self) -> bool {
        self.issues.is_empty()
    }
}

fn check_record<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> std::result::Result<(), String> {
    unseal::<T>(bytes).map(|_| ())
}

impl<B: Backend> Store<B> {
    /// Check everything; with `repair`, quarantine what is corrupt and drop entries that need it.
    pub fn verify(&self, repair: bool) -> Result<VerifyReport> {
        if repair {
            self.require_writable("repair (`cache verify --repair` moves files to quarantine)")?;
        }
        let b = self.backend();
        let mut report = VerifyReport {
            repaired: repair,
            ..Default::default()
        };
        let mut bad_blobs: BTreeSet<Digest> = BTreeSet::new();
        for info in b.list_blobs()? {
            let digest = Digest::from_hex(&info.name)?;
            let Some(actual) = b.hash_blob(&digest)? else {
                continue; // deleted meanwhile
            };
            report.blobs_checked += 1;
            report.bytes_checked += info.size;
            if actual != digest {
                let detail = format!("content hashes to {actual}");
                if repair {
                    b.quarantine_blob(&digest, &detail)?;
                }
                bad_blobs.insert(digest);
                report
                    .issues
                    .push(VerifyIssue::CorruptBlob { digest, detail });
            }
        }

        let scan = self.scan_entries()?;
        report.records_checked += (scan.good.len() + scan.corrupt.len()) as u64;
        for (info, detail) in &scan.corrupt {
            if repair {
                b.quarantine_record(Namespace::Action, &info.name, detail)?;
            }
            report.issues.push(VerifyIssue::CorruptRecord {
                namespace: Namespace::Action.dir_name().into(),
                name: info.name.clone(),
                detail: detail.clone(),
            });
        }
        let mut drop: BTreeMap<ActionKey, String> = BTreeMap::new();
        for (_, m) in &scan.good {
            for (output, r) in &m.outputs {
                let issue = if bad_blobs.contains(&r.digest) {
                    Some(None)
                } else {
                    match b.open_blob(&r.digest)? {
                        None => {
                            report.issues.push(VerifyIssue::MissingBlob {
                                key: m.key,
                                output: output.clone(),
                                digest: r.digest,
                            });
                            Some(None)
                        }
                        Some(f) if f.size != r.size => Some(Some(format!(
                            "size {} bytes, manifest says {}",
                            f.size, r.size
                        ))),
                        Some(f) => match &r.kind {
                            BlobKind::Bytes => None,
                            BlobKind::Array { dtype, shape } => {
                                match parse_header(f.map.as_deref().unwrap_or(&[]), f.size) {
                                    Ok(h) if h.dtype == *dtype && &h.shape == shape => None,
                                    Ok(_) => {
                                        Some(Some("header does not match the manifest".into()))
                                    }
                                    Err(d) => Some(Some(d)),
                                }
                            }
                        },
                    }
                };
                match issue {
                    None => {}
                    Some(detail) => {
                        if let Some(detail) = detail {
                            report.issues.push(VerifyIssue::MismatchedBlob {
                                key: m.key,
                                output: output.clone(),
                                digest: r.digest,
                                detail,
                            });
                        }
                        drop.insert(m.key, m.label.clone());
                    }
                }
            }
        }
        if repair {
            for (key, label) in &drop {
                b.delete_record(Namespace::Action, &key.to_hex())?;
                report.dropped_entries.push(*key);
                report.dropped_labels.push(label.clone());
            }
        }

        for ns in [Namespace::Label, Namespace::Run, Namespace::Pin] {
            for info in b.list_records(ns)? {
                let Some(bytes) = b.get_record(ns, &info.name)? else {
                    continue;
                };
                report.records_checked += 1;
                let checked = match ns {
                    Namespace::Label => check_record::<LabelRecord>(&bytes),
                    Namespace::Run => check_record::<RunRecord>(&bytes),
                    _ => check_record::<PinRecord>(&bytes),
                };
                if let Err(detail) = checked {
                    if repair {
                        b.quarantine_record(ns, &info.name, &detail)?;
                    }
                    report.issues.push(VerifyIssue::CorruptRecord {
                        namespace: ns.dir_name().into(),
                        name: info.name,
                        detail,
                    });
                }
            }
        }
        Ok(report)
    }
}
