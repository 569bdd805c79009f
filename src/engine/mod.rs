//! Cached execution of stages: each stage instance's key is derived from its name, version,
//! parameters and the digests of its inputs; a hit opens the stored outputs in place, a miss
//! computes them, stores them and records the entry under a readable label.
//!
//! | what | file |
//! |---|---|
//! | typed views of stored outputs | `artifacts.rs` |
//! | per-shape stages (eigenbasis, geodesics, SHOT) | `shape_stages.rs` |
//! | per-edge stages (initial map, Algorithm 1, ZoomOut) | `edge_stages.rs` |
//! | counting what ran and what was reused | `counters.rs` |
//! | entries found damaged and recomputed; opening the store with full verification | `repairs.rs` |

pub mod artifacts;
pub mod collection_stages;
pub mod counters;
pub mod edge_stages;
pub mod keys;
pub mod repairs;
pub mod shape_stages;

pub use artifacts::{ArtifactError, EigenArtifact, GeodesicArtifact, MapArtifact, ShotArtifact};
pub use counters::{StageCounts, StageEvent};
pub use repairs::{open_store, Repair, Repairs};

use cycomatch_cache::{Backend, BlobRef, Digest, KeyDescription, Lookup, Manifest, Store};
use cycomatch_stages::Mesh;
use std::collections::BTreeMap;
use std::sync::Arc;

/// A failed stage: which one, on what, and why.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    #[error("{stage} on {target}: {message}")]
    Stage {
        stage: &'static str,
        target: String,
        message: String,
    },
    #[error("{0}")]
    Artifact(#[from] ArtifactError),
    #[error("cache: {0}")]
    Cache(#[from] cycomatch_cache::CacheError),
}

impl EngineError {
    pub fn stage(stage: &'static str, target: &str, e: impl std::fmt::Display) -> Self {
        EngineError::Stage {
            stage,
            target: target.to_string(),
            message: e.to_string(),
        }
    }
}

/// A shape as the stages see it: its name, its mesh, and the digest of the mesh's content
/// (not of the file: reformatting a file does not invalidate anything).
#[derive(Debug, Clone)]
pub struct ShapeInput {
    pub name: String,
    pub mesh: Arc<Mesh>,
    pub digest: Digest,
}

impl ShapeInput {
    pub fn new(name: impl Into<String>, mesh: Mesh) -> Self {
        let digest = mesh_digest(&mesh);
        ShapeInput {
            name: name.into(),
            mesh: Arc::new(mesh),
            digest,
        }
    }
}

/// Canonical bytes of a mesh: counts, coordinates (f64 LE), triangles (u32 LE).
pub fn mesh_digest(mesh: &Mesh) -> Digest {
    let mut bytes = Vec::with_capacity(16 + mesh.n_vertices() * 24 + mesh.n_faces() * 12);
    bytes.extend_from_slice(&(mesh.n_vertices() as u64).to_le_bytes());
    bytes.extend_from_slice(&(mesh.n_faces() as u64).to_le_bytes());
    for p in mesh.vertices() {
        for c in p {
            bytes.extend_from_slice(&c.to_le_bytes());
        }
    }
    for f in mesh.faces() {
        for i in f {
            bytes.extend_from_slice(&i.to_le_bytes());
        }
    }
    Digest::of_bytes(&bytes)
}

/// The store plus the bookkeeping every stage call shares.
pub struct Engine {
    pub store: Store,
    pub counts: StageCounts,
    /// Entries found damaged on the way to use, quarantined and recomputed.
    pub repairs: Repairs,
    /// Every entry this engine used or made: the run's roots for garbage collection.
    used: std::sync::Mutex<Vec<cycomatch_cache::ActionKey>>,
}

impl Engine {
    pub fn new(store: Store) -> Self {
        Engine {
            store,
            counts: StageCounts::default(),
            repairs: Repairs::default(),
            used: Default::default(),
        }
    }

    /// Looks `description` up and opens the hit's outputs with `open`; on a miss runs `compute`
    /// (which stores its outputs and returns their references), records the entry under
    /// `label`, and opens what it stored.
    ///
    /// A hit that fails on the way to use — a corrupt manifest, a missing blob, one that fails
    /// its size, header or full hash (the store quarantines it and misses), or one that `open`
    /// finds unusable (a point map naming a vertex the target lacks, a value that does not
    /// decode: quarantined here) — is recomputed like a miss and recorded in `repairs`. If the
    /// recomputed outputs fail `open` as well, that is an error naming the blob, never a panic.
    pub fn cached<T>(
        &self,
        stage: &'static str,
        label: &str,
        description: &KeyDescription,
        compute: impl FnOnce(&Store) -> Result<BTreeMap<String, BlobRef>, EngineError>,
        open: impl Fn(&Store, &Manifest) -> Result<T, ArtifactError>,
    ) -> Result<T, EngineError> {
        let key = description.key();
        self.used
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(key);
        let damage = match self.store.lookup(&key)? {
            Lookup::Hit(m) => match open(&self.store, &m) {
                Ok(t) => {
                    self.counts.record(stage, StageEvent::Cached);
                    return Ok(t);
                }
                Err(e) => match repairs::from_open(&e) {
                    Some(d) => {
                        // The store quarantines what fails its own checks; what only the engine
                        // can judge (index ranges, decoding) is quarantined here.
                        let judged_here = matches!(
                            &e,
                            ArtifactError::Corrupt { .. }
                                | ArtifactError::Cache(cycomatch_cache::CacheError::Decode { .. })
                        );
                        if let (true, Some(hex)) = (judged_here, &d.1) {
                            if let Ok(digest) = Digest::from_hex(hex) {
                                let _ = self.store.backend().quarantine_blob(&digest, &d.2);
                            }
                        }
                        Some(d)
                    }
                    None => return Err(e.into()),
                },
            },
            Lookup::Miss(reason) => repairs::from_miss(&reason),
        };
        if let Some((output, blob, problem)) = damage {
            self.repairs.push(Repair {
                label: label.to_string(),
                stage: stage.to_string(),
                key: key.to_hex(),
                output,
                blob,
                problem,
            });
        }
        let started = std::time::Instant::now();
        let outputs = compute(&self.store)?;
        let elapsed = started.elapsed();
        let manifest = self.store.put_action_timed(
            description,
            label,
            outputs,
            Some(elapsed.as_secs_f64()),
        )?;
        self.counts.record(stage, StageEvent::Computed(elapsed));
        Ok(open(&self.store, &manifest)?)
    }
}

impl Engine {
    /// The keys of every entry used so far, deduplicated.
    pub fn used_keys(&self) -> Vec<cycomatch_cache::ActionKey> {
        let mut keys = self.used.lock().unwrap_or_else(|p| p.into_inner()).clone();
        keys.sort_by_key(|k| k.to_hex());
        keys.dedup();
        keys
    }
}

/// The key description of a stage from its static identity and typed parameters.
pub fn describe<S: cycomatch_stages::Stage>(
    params: &S::Params,
) -> Result<KeyDescription, EngineError> {
    KeyDescription::from_serialize(S::NAME, S::VERSION, params)
        .map_err(|e| EngineError::stage(S::NAME, "parameters", e))
}
