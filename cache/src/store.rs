//! The typed store: arrays and opaque blobs in, zero-copy views out; action entries with
//! first-writer-wins; lookups that are hits only when every output passes the cheap check;
//! labels, runs and pins for `why` and gc.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::SystemTime;

use serde::{de::DeserializeOwned, Serialize};

use crate::backend::{Backend, BackendConfig, Namespace};
use crate::blob::{encode_header, parse_header, ArrayBlob, BlobKind, BlobRef, BytesBlob, Element};
use crate::digest::{ActionKey, Digest};
use crate::error::{CacheError, Result};
use crate::key::KeyDescription;
use crate::local::secs;
use crate::record::{seal, unseal, LabelRecord, Manifest, PinRecord, RunRecord};
pub use crate::verified::ReadVerification;
use crate::verified::Verified;
use crate::why::{diff, DirtyReason};

/// Reading options.
#[derive(Clone, Copy, Debug, Default)]
pub struct StoreOptions {
    /// Check the full blake3 of a blob before its bytes are first used in this process (not
    /// only its size and header): [`Store::verify_blob`] hashes, and [`Store::get_value`]
    /// verifies before it decodes. Lookups and opening a blob check only sizes and headers, so
    /// a hit whose outputs nothing reads is never hashed; whoever reads a blob's bytes calls
    /// `verify_blob` first. The mapped bytes are hashed in place (in parallel for large blobs);
    /// a blob that passed is remembered for the life of the `Store` (in memory, never on disk),
    /// and so is every blob this `Store` wrote, so each is hashed at most once per process. A
    /// blob that failed is remembered too: lookups then miss on the entries that name it.
    pub verify_on_read: bool,
}

/// The result of looking up an action key.
#[derive(Debug)]
pub enum Lookup {
    /// Every output is present and passed the cheap check; keys and blobs are now leased.
    Hit(Manifest),
    Miss(MissReason),
}

/// Why a lookup missed. Corrupt things have already been quarantined.
#[derive(Clone, Debug, PartialEq)]
pub enum MissReason {
    NotFound,
    ManifestCorrupt {
        detail: String,
    },
    OutputMissing {
        output: String,
        digest: Digest,
    },
    OutputCorrupt {
        output: String,
        digest: Digest,
        detail: String,
    },
}

impl Lookup {
    pub fn hit(self) -> Option<Manifest> {
        match self {
            Lookup::Hit(m) => Some(m),
            Lookup::Miss(_) => None,
        }
    }
}

/// The content-addressed store over a backend: by default the one [`BackendConfig`] picks for
/// the location given to [`Store::open`] (today always the local file system).
pub struct Store<B: Backend = Box<dyn Backend>> {
    backend: B,
    options: StoreOptions,
    verified: Verified,
    /// Read-write, read-only or layered over a read-only base (overlay.rs).
    pub(crate) access: crate::overlay::StoreAccess,
}

pub(crate) fn now_secs() -> u64 {
    secs(SystemTime::now())
}

pub(crate) fn name_hash(name: &str) -> String {
    blake3::hash(name.as_bytes()).to_hex().to_string()
}

fn encode_err(what: &str) -> impl FnOnce(String) -> CacheError + '_ {
    move |detail| CacheError::Encode {
        what: what.to_string(),
        detail,
    }
}

impl Store {
    /// Open (creating if needed) the store at `dir`. See `resolve_store_dir` for the default.
    pub fn open(dir: &Path) -> Result<Store> {
        Self::open_with(dir, StoreOptions::default())
    }

    pub fn open_with(dir: &Path, options: StoreOptions) -> Result<Store> {
        Self::open_config(&BackendConfig::for_location(dir), options)
    }

    /// Open the store served by the backend `config` names.
    pub fn open_config(config: &BackendConfig, options: StoreOptions) -> Result<Store> {
        Ok(Store::from_backend(config.open()?, options))
    }
}

impl<B: Backend> Store<B> {
    pub fn from_backend(backend: B, options: StoreOptions) -> Store<B> {
        Store {
            backend,
            options,
            verified: Verified::default(),
            access: crate::overlay::StoreAccess::ReadWrite,
        }
    }

    pub fn options(&self) -> StoreOptions {
        self.options
    }

    /// What full verification has hashed so far (all zero without `verify_on_read`).
    pub fn read_verification(&self) -> ReadVerification {
        self.verified.report()
    }

    fn remember_good(&self, digest: Digest) {
        self.verified.mark_good(digest);
    }

    /// With `verify_on_read`, the full check of blob `r` against its name, once per process:
    /// call it before reading a blob's bytes (opening a blob checks only its size and header).
    /// A blob that fails is quarantined, remembered as bad (later lookups of entries naming it
    /// miss, even where the store cannot quarantine) and reported as
    /// [`CacheError::CorruptBlob`]. Without `verify_on_read`, nothing.
    pub fn verify_blob(&self, r: &BlobRef) -> Result<()> {
        if !self.options.verify_on_read || self.verified.is_good(&r.digest) {
            return Ok(());
        }
        if let Some(detail) = self.verified.bad(&r.digest) {
            return Err(self.corrupt(r, detail));
        }
        let file = self.open_cheap(r)?;
        let bytes: &[u8] = file.map.as_deref().unwrap_or(&[]);
        self.verified
            .hash(&r.digest, bytes)
            .map_err(|detail| self.corrupt(r, detail))
    }

    pub fn backend(&self) -> &B {
        &self.backend
    }

    // ----- blobs -----

    /// Store a typed array (row-major `data` of the given `shape`, rank ≤ 4).
    pub fn put_array<T: Element>(&self, data: &[T], shape: &[usize]) -> Result<BlobRef> {
        let header = encode_header(T::DTYPE, shape, data.len())?;
        let bytes: &[u8] = bytemuck::cast_slice(data);
        let (digest, size) = self.backend.put_blob(&mut |w| {
            w.write_all(&header)?;
            w.write_all(bytes)
        })?;
        // Hashed while written and renamed into place: this process knows these bytes.
        self.remember_good(digest);
        Ok(BlobRef {
            digest,
            size,
            kind: BlobKind::Array {
                dtype: T::DTYPE,
                shape: shape.iter().map(|&d| d as u64).collect(),
            },
        })
    }

    /// Store opaque bytes.
    pub fn put_bytes(&self, bytes: &[u8]) -> Result<BlobRef> {
        let (digest, size) = self.backend.put_blob(&mut |w| w.write_all(bytes))?;
        self.remember_good(digest);
        Ok(BlobRef {
            digest,
            size,
            kind: BlobKind::Bytes,
        })
    }

    /// Store a small serde value as bincode (standard configuration).
    pub fn put_value<T: Serialize>(&self, value: &T) -> Result<BlobRef> {
        let bytes = bincode::serde::encode_to_vec(value, bincode::config::standard())
            .map_err(|e| encode_err(std::any::type_name::<T>())(e.to_string()))?;
        self.put_bytes(&bytes)
    }

    fn corrupt(&self, r: &BlobRef, detail: String) -> CacheError {
        let _ = self.backend.quarantine_blob(&r.digest, &detail);
        CacheError::CorruptBlob {
            digest: r.digest,
            path: self.backend.blob_location(&r.digest),
            detail,
        }
    }

    /// Open a blob after the cheap check (size, and header for arrays): the full hash is
    /// [`Store::verify_blob`]'s, before the bytes are read. A blob that fails is quarantined and
    /// the error returned (recompute it).
    fn open_cheap(&self, r: &BlobRef) -> Result<crate::backend::BlobFile> {
        let file = self
            .backend
            .open_blob(&r.digest)?
            .ok_or_else(|| CacheError::MissingBlob {
                digest: r.digest,
                path: self.backend.blob_location(&r.digest),
            })?;
        if file.size != r.size {
            return Err(self.corrupt(
                r,
                format!("size {} bytes, manifest says {}", file.size, r.size),
            ));
        }
        let bytes: &[u8] = file.map.as_deref().unwrap_or(&[]);
        if let BlobKind::Array { dtype, shape } = &r.kind {
            match parse_header(bytes, file.size) {
                Ok(h) if h.dtype == *dtype && &h.shape == shape => {}
                Ok(h) => {
                    return Err(self.corrupt(
                        r,
                        format!(
                            "header says {} {:?}, manifest says {} {shape:?}",
                            h.dtype.name(),
                            h.shape,
                            dtype.name()
                        ),
                    ))
                }
                Err(detail) => return Err(self.corrupt(r, detail)),
            }
        }
        Ok(file)
    }

    /// Open an array blob as a zero-copy view of its read-only map.
    pub fn open_array<T: Element>(&self, r: &BlobRef) -> Result<ArrayBlob<T>> {
        let file = self.open_cheap(r)?;
        let location = file.location.clone();
        let map = file.map.ok_or_else(|| CacheError::CorruptBlob {
            digest: r.digest,
            path: location.clone(),
            detail: "an array blob cannot be empty".into(),
        })?;
        ArrayBlob::new(map, r.digest, &location)
    }

    /// Open an opaque blob's bytes (mapped, no copy).
    pub fn open_bytes(&self, r: &BlobRef) -> Result<BytesBlob> {
        let file = self.open_cheap(r)?;
        Ok(BytesBlob {
            map: file.map,
            digest: r.digest,
        })
    }

    /// Decode a value stored with `put_value`, after [`Store::verify_blob`] (decoding reads
    /// every byte).
    pub fn get_value<T: DeserializeOwned>(&self, r: &BlobRef) -> Result<T> {
        let blob = self.open_bytes(r)?;
        self.verify_blob(r)?;
        let decode_err = |detail: String| CacheError::Decode {
            digest: r.digest,
            what: std::any::type_name::<T>().to_string(),
            detail,
        };
        let (value, used) =
            bincode::serde::decode_from_slice::<T, _>(blob.bytes(), bincode::config::standard())
                .map_err(|e| decode_err(e.to_string()))?;
        if used != blob.bytes().len() {
            return Err(decode_err(format!(
                "{} trailing bytes",
                blob.bytes().len() - used
            )));
        }
        Ok(value)
    }

    // ----- action entries -----

    /// Read and check a manifest. Corrupt → quarantined, reported as `Err(detail)`.
    pub(crate) fn read_manifest(
        &self,
        key: &ActionKey,
    ) -> Result<Option<std::result::Result<Manifest, String>>> {
        let name = key.to_hex();
        let Some(bytes) = self.backend.get_record(Namespace::Action, &name)? else {
            return Ok(None);
        };
        let checked = unseal::<Manifest>(&bytes).and_then(|m| {
            if m.key != *key || m.description.key() != *key {
                Err("manifest's key does not match its name or its description".to_string())
            } else {
                Ok(m)
            }
        });
        if let Err(detail) = &checked {
            self.backend
                .quarantine_record(Namespace::Action, &name, detail)?;
        }
        Ok(Some(checked))
    }

    /// Cheap check of every output of `m` (size, array header; the full hash is left to whoever
    /// reads the bytes, [`Store::verify_blob`]), and none may have failed its full check in this
    /// process. Corrupt blobs are quarantined.
    fn check_outputs(&self, m: &Manifest) -> Result<Option<MissReason>> {
        for (output, r) in &m.outputs {
            if let Some(detail) = self.verified.bad(&r.digest) {
                return Ok(Some(MissReason::OutputCorrupt {
                    output: output.clone(),
                    digest: r.digest,
                    detail,
                }));
            }
            let cheap_only = matches!(r.kind, BlobKind::Bytes);
            let bad = match cheap_only {
                true => match self.backend.blob_size(&r.digest)? {
                    None => None,
                    Some(s) if s == r.size => continue,
                    Some(s) => Some(format!("size {s} bytes, manifest says {}", r.size)),
                },
                false => match self.open_cheap(r) {
                    Ok(_) => continue,
                    Err(CacheError::MissingBlob { .. }) => None,
                    Err(CacheError::CorruptBlob { detail, .. }) => Some(detail),
                    Err(e) => return Err(e),
                },
            };
            return Ok(Some(match bad {
                None => MissReason::OutputMissing {
                    output: output.clone(),
                    digest: r.digest,
                },
                Some(detail) => {
                    let _ = self.backend.quarantine_blob(&r.digest, &detail);
                    MissReason::OutputCorrupt {
                        output: output.clone(),
                        digest: r.digest,
                        detail,
                    }
                }
            }));
        }
        Ok(None)
    }

    fn probe(&self, key: &ActionKey, for_use: bool) -> Result<Lookup> {
        if for_use {
            self.backend.lease(&[*key], &[])?;
        }
        let m = match self.read_manifest(key)? {
            None => return Ok(Lookup::Miss(MissReason::NotFound)),
            Some(Err(detail)) => return Ok(Lookup::Miss(MissReason::ManifestCorrupt { detail })),
            Some(Ok(m)) => m,
        };
        if for_use {
            let blobs: Vec<Digest> = m.outputs.values().map(|r| r.digest).collect();
            self.backend.lease(&[], &blobs)?;
        }
        if let Some(miss) = self.check_outputs(&m)? {
            return Ok(Lookup::Miss(miss));
        }
        if for_use {
            // Last-use time for LRU; best effort (a store shared between users may not allow it).
            let _ = self.backend.touch_record(Namespace::Action, &key.to_hex());
        }
        Ok(Lookup::Hit(m))
    }

    /// Look up an action. A hit records the use (LRU) and leases the entry and its blobs.
    pub fn lookup(&self, key: &ActionKey) -> Result<Lookup> {
        self.probe(key, true)
    }

    /// Record an action's outputs under its key and `label`. If a valid entry already exists
    /// (another process got there first) it is kept and returned; an existing entry whose outputs
    /// are missing or corrupt is replaced.
    pub fn put_action(
        &self,
        description: &KeyDescription,
        label: &str,
        outputs: BTreeMap<String, BlobRef>,
    ) -> Result<Manifest> {
        self.put_action_timed(description, label, outputs, None)
    }

    /// [`Store::put_action`], recording how long the computation took (see
    /// [`Manifest::compute_seconds`]). First writer wins here too: a concurrent writer's manifest,
    /// with its own timing, is the one kept.
    pub fn put_action_timed(
        &self,
        description: &KeyDescription,
        label: &str,
        outputs: BTreeMap<String, BlobRef>,
        compute_seconds: Option<f64>,
    ) -> Result<Manifest> {
        let key = description.key();
        let manifest = Manifest {
            key,
            description: description.clone(),
            label: label.to_string(),
            outputs,
            created: now_secs(),
            compute_seconds,
        };
        let bytes = seal(&manifest).map_err(encode_err("manifest"))?;
        self.backend.lease(&[key], &[])?;
        let name = key.to_hex();
        let stored = if self
            .backend
            .put_record(Namespace::Action, &name, &bytes, false)?
        {
            manifest
        } else {
            match self.probe(&key, false)? {
                Lookup::Hit(existing) => existing,
                Lookup::Miss(_) => {
                    self.backend
                        .put_record(Namespace::Action, &name, &bytes, true)?;
                    manifest
                }
            }
        };
        self.set_label(label, &key, description)?;
        Ok(stored)
    }

    fn set_label(&self, label: &str, key: &ActionKey, description: &KeyDescription) -> Result<()> {
        let rec = LabelRecord {
            label: label.to_string(),
            key: *key,
            description: description.clone(),
            recorded: now_secs(),
        };
        let bytes = seal(&rec).map_err(encode_err("label record"))?;
        self.backend
            .put_record(Namespace::Label, &name_hash(label), &bytes, true)?;
        Ok(())
    }

    /// What was last recorded under `label`, if anything readable.
    pub fn label(&self, label: &str) -> Result<Option<LabelRecord>> {
        let name = name_hash(label);
        let Some(bytes) = self.backend.get_record(Namespace::Label, &name)? else {
            return Ok(None);
        };
        match unseal::<LabelRecord>(&bytes) {
            Ok(r) if r.label == label => Ok(Some(r)),
            Ok(_) => Ok(None),
            Err(detail) => {
                self.backend
                    .quarantine_record(Namespace::Label, &name, &detail)?;
                Ok(None)
            }
        }
    }

    /// Why `label` would (re)run with description `new`. Empty: up to date.
    pub fn why(&self, label: &str, new: &KeyDescription) -> Result<Vec<DirtyReason>> {
        let Some(rec) = self.label(label)? else {
            return Ok(vec![DirtyReason::NeverComputed {
                label: label.to_string(),
            }]);
        };
        let reasons = diff(&rec.description, new);
        if !reasons.is_empty() {
            return Ok(reasons);
        }
        let key = new.key();
        Ok(match self.probe(&key, false)? {
            Lookup::Hit(_) => Vec::new(),
            Lookup::Miss(MissReason::NotFound) => vec![DirtyReason::EntryMissing { key }],
            Lookup::Miss(MissReason::ManifestCorrupt { detail }) => {
                vec![DirtyReason::ManifestCorrupt { key, detail }]
            }
            Lookup::Miss(MissReason::OutputMissing { output, digest }) => {
                vec![DirtyReason::OutputMissing { output, digest }]
            }
            Lookup::Miss(MissReason::OutputCorrupt {
                output,
                digest,
                detail,
            }) => {
                vec![DirtyReason::OutputCorrupt {
                    output,
                    digest,
                    detail,
                }]
            }
        })
    }

    // ----- gc roots -----

    /// Record the keys of a pipeline's successful run: gc keeps what the latest run of each
    /// pipeline reaches. Replaces that pipeline's previous run.
    pub fn record_run(&self, pipeline_id: &str, keys: &[ActionKey]) -> Result<()> {
        let rec = RunRecord {
            pipeline_id: pipeline_id.to_string(),
            keys: keys.to_vec(),
            recorded: now_secs(),
        };
        let bytes = seal(&rec).map_err(encode_err("run record"))?;
        self.backend
            .put_record(Namespace::Run, &name_hash(pipeline_id), &bytes, true)?;
        Ok(())
    }

    /// The last recorded run of a pipeline.
    pub fn last_run(&self, pipeline_id: &str) -> Result<Option<RunRecord>> {
        let name = name_hash(pipeline_id);
        let Some(bytes) = self.backend.get_record(Namespace::Run, &name)? else {
            return Ok(None);
        };
        match unseal::<RunRecord>(&bytes) {
            Ok(r) => Ok(Some(r)),
            Err(detail) => Err(CacheError::CorruptRecord {
                path: self.backend.record_location(Namespace::Run, &name),
                detail,
            }),
        }
    }

    /// Pin `keys` under `name` (replacing a pin of that name): gc never deletes them.
    pub fn pin(&self, name: &str, keys: &[ActionKey]) -> Result<()> {
        let rec = PinRecord {
            name: name.to_string(),
            keys: keys.to_vec(),
            recorded: now_secs(),
        };
        let bytes = seal(&rec).map_err(encode_err("pin record"))?;
        self.backend
            .put_record(Namespace::Pin, &name_hash(name), &bytes, true)?;
        Ok(())
    }

    /// Pin the last run of `pipeline_id` under `name`, so a later run does not release it.
    pub fn pin_last_run(&self, pipeline_id: &str, name: &str) -> Result<Option<usize>> {
        match self.last_run(pipeline_id)? {
            Some(run) => {
                self.pin(name, &run.keys)?;
                Ok(Some(run.keys.len()))
            }
            None => Ok(None),
        }
    }

    /// Remove a pin. Returns whether it existed.
    pub fn unpin(&self, name: &str) -> Result<bool> {
        let rec = name_hash(name);
        let existed = self.backend.get_record(Namespace::Pin, &rec)?.is_some();
        self.backend.delete_record(Namespace::Pin, &rec)?;
        Ok(existed)
    }

    /// Drop this process's leases (for example at the end of a run, after `record_run`).
    pub fn release_leases(&self) -> Result<()> {
        self.backend.release_leases()
    }
}
