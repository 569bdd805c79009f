//! Cached execution of stages: each stage instance's key is derived from its name, version,
//! parameters and the digests of its inputs; a hit opens the stored outputs in place, a miss
//! computes them, stores them and records the entry under a readable label.
//!
//! | what | file |
//! |---|---|
//! | typed views of stored outputs | `artifacts.rs` |
//! | one file per stage, the table of all stages, the one cached path they run by | `stages/` |
//! | what enters each key | `keys.rs` |
//! | an edge's name in labels and messages | `edge_name.rs` |
//! | counting what ran and what was reused | `counters.rs` |
//! | entries found damaged and recomputed | `repairs.rs` |
//! | opening the store (full verification, read-only stores, overlays) | `store_access.rs` |
//! | claims: sharing work with other processes on the store | `sharing.rs` |
//! | cancelling a run at a stage boundary | `cancel.rs` |
//!
//! Which instances a pipeline has, and what each reads, is derived once in `crate::instances`;
//! running a pipeline or a pair (the preamble, the repair passes) is `crate::run`.
//!
//! A hit is opened with cheap checks only (sizes, headers, index ranges). A stage that misses
//! verifies the blobs of the inputs it reads (full hash, once per process: `verify_inputs`)
//! before it computes; so do the commands before they read maps. A blob that fails is
//! quarantined, the repair recorded, and `EngineError::InputDamaged` returned: the caller runs
//! the plan again, where the damaged entry misses and recomputes.

pub mod artifacts;
pub mod cancel;
pub mod counters;
mod edge_name;
pub mod keys;
pub mod repairs;
pub mod sharing;
pub mod stages;
pub mod store_access;

pub use edge_name::EdgeName;

/// The edge stages' shared types where they were before each stage had its own file
/// (`bench/` and the integration tests import them from here).
pub mod edge_stages {
    pub use super::stages::start_selection::{Selection, SelectionInputs, StartChoice};
    pub use super::EdgeName;
}

pub use artifacts::{
    ArtifactError, EigenArtifact, GeodesicArtifact, MapArtifact, Provenance, ShotArtifact,
};
pub use cancel::CancelToken;
pub use counters::{StageCounts, StageEvent};
pub use repairs::{Repair, Repairs};
pub use sharing::{ClaimActivity, ClaimMode, MissPolicy};
pub use store_access::{open_store, open_store_with};

use cycomatch_cache::{
    Backend, BlobRef, Claim, ClaimHolder, Digest, KeyDescription, Lookup, Manifest, Store,
};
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
    /// The store is read-only and no overlay was given, so these entries (labels with what
    /// is wrong) cannot be computed; `waiting` more depend on them.
    #[error("{}", store_access::read_only_miss_message(store, missing, *waiting))]
    ReadOnlyMiss {
        store: std::path::PathBuf,
        missing: Vec<String>,
        waiting: usize,
    },
    /// Another live process is computing this entry (only in [`ClaimMode::Defer`]): the
    /// scheduler runs other tasks and tries again.
    #[error("{label}: being computed by {holder}")]
    Busy { label: String, holder: ClaimHolder },
    /// Another shard of a sharded run is assigned this entry and has not stored it yet (only
    /// in [`ClaimMode::Defer`]): deferred like `Busy`.
    #[error("{label}: assigned to another shard, not stored yet")]
    Elsewhere { label: String },
    /// A sharded run of one phase needs an entry an earlier phase should have stored.
    #[error("{label} is not in the cache: run the {phase} phase first (cycomatch run --shard I/N --phase {phase}, every shard)")]
    EarlierPhaseMissing { label: String, phase: &'static str },
    /// A blob about to be read failed its full check: it is quarantined and the repair recorded;
    /// running the plan again recomputes the entry that made it (`Executed::with_inputs`).
    #[error("{0}; it is recomputed when the plan runs again")]
    InputDamaged(Box<Repair>),
    /// The run's [`CancelToken`] was set: no stage was started after that, the ones running
    /// finished and were stored, and a rerun resumes from the store.
    #[error("cancelled: the stages that had finished are stored, and a rerun resumes from them")]
    Cancelled,
}

impl EngineError {
    /// Whether the task should be tried again later (another process or shard is on it).
    pub fn is_deferred(&self) -> bool {
        matches!(
            self,
            EngineError::Busy { .. } | EngineError::Elsewhere { .. }
        )
    }

    pub fn stage(stage: &'static str, target: &str, e: impl std::fmt::Display) -> Self {
        EngineError::Stage {
            stage,
            target: target.to_string(),
            message: e.to_string(),
        }
    }
}

/// A shape as the stages see it: its name, its mesh in canonical vertex order, and the digest of
/// that mesh's content (not of the file: reformatting a file does not invalidate anything).
///
/// Every stage computes on `mesh`, the input renumbered by `Mesh::canonical_order` (vertices
/// sorted by position, faces rotated and sorted), so the results — to the last bit — do not
/// depend on how the file numbers its vertices or orders its faces, and a shuffled copy of a
/// mesh hits the same cache entries. Vertex indices in `mesh` are *canonical*; indices in files
/// (ground truth, maps read or written, meshes written) are the *input* numbering, and are
/// converted at those boundaries with the methods below.
#[derive(Debug, Clone)]
pub struct ShapeInput {
    pub name: String,
    /// The canonical mesh: what every stage sees.
    pub mesh: Arc<Mesh>,
    pub digest: Digest,
    /// The mesh as it was given (input numbering and face list), for writing meshes back out.
    pub input: Arc<Mesh>,
    /// `to_canonical[input vertex]` and its inverse `to_input[canonical vertex]`.
    to_canonical: Arc<Vec<u32>>,
    to_input: Arc<Vec<u32>>,
}

impl ShapeInput {
    pub fn new(name: impl Into<String>, mesh: Mesh) -> Self {
        let (canonical, to_canonical) = mesh.canonical_order();
        let mut to_input = vec![0u32; to_canonical.len()];
        for (v, &c) in to_canonical.iter().enumerate() {
            to_input[c as usize] = v as u32;
        }
        let digest = mesh_digest(&canonical);
        ShapeInput {
            name: name.into(),
            mesh: Arc::new(canonical),
            digest,
            input: Arc::new(mesh),
            to_canonical: Arc::new(to_canonical),
            to_input: Arc::new(to_input),
        }
    }

    /// The canonical index of input vertex `v` (which must be in range).
    pub fn to_canonical(&self, v: u32) -> u32 {
        self.to_canonical[v as usize]
    }

    /// The input index of canonical vertex `c` (which must be in range).
    pub fn to_input(&self, c: u32) -> u32 {
        self.to_input[c as usize]
    }

    /// A point map from this shape to `target` in canonical indices (entry per canonical source
    /// vertex, naming a canonical target vertex) written in input indices, as files hold it.
    pub fn map_to_input(&self, target: &ShapeInput, map: &[u32]) -> Vec<u32> {
        assert_eq!(map.len(), self.to_canonical.len(), "one entry per vertex");
        self.to_canonical
            .iter()
            .map(|&c| target.to_input(map[c as usize]))
            .collect()
    }

    /// A point map from this shape to `target` in input indices (as read from a file, already
    /// range-checked) in canonical indices.
    pub fn map_from_input(&self, target: &ShapeInput, map: &[u32]) -> Vec<u32> {
        assert_eq!(map.len(), self.to_input.len(), "one entry per vertex");
        self.to_input
            .iter()
            .map(|&v| target.to_canonical(map[v as usize]))
            .collect()
    }

    /// Ground-truth pairs (source vertex of this shape, target vertex of `target`) in input
    /// indices, in canonical indices (same order).
    pub fn pairs_from_input(&self, target: &ShapeInput, pairs: &[(u32, u32)]) -> Vec<(u32, u32)> {
        pairs
            .iter()
            .map(|&(a, b)| (self.to_canonical(a), target.to_canonical(b)))
            .collect()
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
    /// Entries other processes were computing, and stale claims taken over.
    pub sharing: sharing::Sharing,
    /// The labels of the entries this engine computed, in order (a sharded run reports them).
    pub computed: std::sync::Mutex<Vec<String>>,
    /// Where each computed entry is also appended as a line, if anywhere (`run --log-computed`).
    computed_log: std::sync::Mutex<Option<(std::path::PathBuf, std::fs::File)>>,
    /// `true` while a scheduler runs the stages ([`ClaimMode::Defer`]), else [`ClaimMode::Wait`].
    defer_claimed: std::sync::atomic::AtomicBool,
    /// Set from outside to stop the run at the next stage boundary (`cancel.rs`).
    cancel: CancelToken,
}

impl Engine {
    pub fn new(store: Store) -> Self {
        Engine {
            store,
            counts: StageCounts::default(),
            repairs: Repairs::default(),
            used: Default::default(),
            sharing: Default::default(),
            computed: Default::default(),
            computed_log: Default::default(),
            defer_claimed: Default::default(),
            cancel: CancelToken::default(),
        }
    }

    /// This engine stops at the next stage boundary once `cancel` is set: a stage that misses
    /// the cache returns [`EngineError::Cancelled`] instead of computing, and the scheduler
    /// dispatches no new task.
    pub fn with_cancel(mut self, cancel: CancelToken) -> Self {
        self.cancel = cancel;
        self
    }

    /// Whether this engine's run was cancelled.
    pub fn is_cancelled(&self) -> bool {
        self.cancel.is_cancelled()
    }

    /// What a stage call does with an entry another process is computing: the scheduler sets
    /// [`ClaimMode::Defer`] while it runs; direct callers get [`ClaimMode::Wait`].
    pub fn set_claim_mode(&self, mode: ClaimMode) {
        self.defer_claimed.store(
            mode == ClaimMode::Defer,
            std::sync::atomic::Ordering::Relaxed,
        );
    }

    /// Appends a line `label<TAB>key hex<TAB>host<TAB>pid` to `path` for every entry this engine
    /// computes from now on, as soon as it is stored: a record of who computed what that
    /// survives the process being killed (the cluster scripts give each shard one).
    pub fn log_computed_to(&self, path: &std::path::Path) -> std::io::Result<()> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)?;
        *self.computed_log.lock().unwrap_or_else(|p| p.into_inner()) =
            Some((path.to_path_buf(), file));
        Ok(())
    }

    fn log_computed(&self, label: &str, key: &cycomatch_cache::ActionKey) {
        use std::io::Write;
        let mut log = self.computed_log.lock().unwrap_or_else(|p| p.into_inner());
        if let Some((path, file)) = log.as_mut() {
            let me = cycomatch_cache::process_id();
            let line = format!("{label}\t{}\t{}\t{}\n", key.to_hex(), me.host, me.pid);
            // One write per line, in append mode: lines of concurrent writers do not interleave.
            if let Err(e) = file.write_all(line.as_bytes()) {
                eprintln!("warning: cannot append to {}: {e}", path.display());
            }
        }
    }

    fn claim_mode(&self) -> ClaimMode {
        match self
            .defer_claimed
            .load(std::sync::atomic::Ordering::Relaxed)
        {
            true => ClaimMode::Defer,
            false => ClaimMode::Wait,
        }
    }

    /// Looks `description` up and opens the hit's outputs with `open`; on a miss runs `compute`
    /// (which stores its outputs and returns their references), records the entry under
    /// `label`, and opens what it stored.
    ///
    /// A hit that fails on the way to use — a corrupt manifest, a missing blob, one that fails
    /// its size or header or has failed its full hash in this process (the store quarantines it
    /// and misses), or one that `open` finds unusable (a point map naming a vertex the target
    /// lacks, a decoded value that fails its hash or does not decode: quarantined here) — is
    /// recomputed like a miss and recorded in `repairs`. If the recomputed outputs fail `open` as
    /// well, that is an error naming the blob, never a panic. `open` does not hash array blobs:
    /// `compute` verifies the inputs it reads first (`verify_inputs`), and whoever reads the
    /// returned artifact's bytes outside a stage does too.
    ///
    /// A miss is claimed before it is computed (`sharing.rs`): when another live process holds
    /// the claim, this waits for its result ([`ClaimMode::Wait`]) or returns
    /// [`EngineError::Busy`] ([`ClaimMode::Defer`]); a stale claim is taken over.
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
        let mut compute = Some(compute);
        loop {
            match self.cached_once(stage, label, description, &mut compute, &open)? {
                Some(t) => return Ok(t),
                // Another process computes it (ClaimMode::Wait): look again shortly.
                None => std::thread::sleep(sharing::CLAIM_POLL),
            }
        }
    }

    /// One attempt of [`Engine::cached`]: the opened outputs, or `None` when another process
    /// holds the entry's claim (in [`ClaimMode::Wait`]; [`ClaimMode::Defer`] returns `Busy`).
    /// `compute` is taken only when this attempt computes, which ends the loop.
    fn cached_once<T, C>(
        &self,
        stage: &'static str,
        label: &str,
        description: &KeyDescription,
        compute: &mut Option<C>,
        open: &impl Fn(&Store, &Manifest) -> Result<T, ArtifactError>,
    ) -> Result<Option<T>, EngineError>
    where
        C: FnOnce(&Store) -> Result<BTreeMap<String, BlobRef>, EngineError>,
    {
        let key = description.key();
        let damage = match self.store.lookup(&key)? {
            Lookup::Hit(m) => match open(&self.store, &m) {
                Ok(t) => {
                    self.counts.record(stage, &key, StageEvent::Cached);
                    return Ok(Some(t));
                }
                Err(e) => match repairs::from_open(&e).map(|d| repairs::name_output(d, &m)) {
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
        // A cancelled run starts no computation (a hit above is still opened: it costs nothing).
        if self.cancel.is_cancelled() {
            return Err(EngineError::Cancelled);
        }
        // A damaged entry is repaired where it is met: the shard that computed it may be done.
        match sharing::miss_policy() {
            _ if damage.is_some() => {}
            MissPolicy::Compute => {}
            MissPolicy::AwaitOtherShard => {
                return match self.claim_mode() {
                    ClaimMode::Wait => Ok(None),
                    ClaimMode::Defer => Err(EngineError::Elsewhere {
                        label: label.to_string(),
                    }),
                }
            }
            MissPolicy::RequireEarlierPhase(phase) => {
                return Err(EngineError::EarlierPhaseMissing {
                    label: label.to_string(),
                    phase,
                })
            }
        }
        if let Some(store) = store_access::unwritable_store(self.store.access()) {
            let what = match &damage {
                Some((_, _, problem)) => format!("{label}: damaged ({problem})"),
                None => format!("{label}: not in the cache"),
            };
            return Err(EngineError::ReadOnlyMiss {
                store,
                missing: vec![what],
                waiting: 0,
            });
        }
        let claim = match self.store.claim(&key)? {
            Claim::Mine(claim) => claim,
            Claim::Theirs(holder) => {
                self.sharing.waited(label);
                return match self.claim_mode() {
                    ClaimMode::Wait => Ok(None),
                    ClaimMode::Defer => Err(EngineError::Busy {
                        label: label.to_string(),
                        holder,
                    }),
                };
            }
        };
        if let Some(holder) = claim.taken_over() {
            self.sharing.took_over(label, holder);
        }
        // The last holder may have committed between our lookup and our claim.
        if damage.is_none() {
            if let Lookup::Hit(m) = self.store.lookup(&key)? {
                if let Ok(t) = open(&self.store, &m) {
                    self.counts.record(stage, &key, StageEvent::Cached);
                    return Ok(Some(t));
                }
            }
        }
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
        let compute = compute
            .take()
            .expect("an attempt that computes ends the loop");
        let started = std::time::Instant::now();
        let outputs = compute(&self.store)?;
        let elapsed = started.elapsed();
        let manifest = self.store.put_action_timed(
            description,
            label,
            outputs,
            Some(elapsed.as_secs_f64()),
        )?;
        self.counts
            .record(stage, &key, StageEvent::Computed(elapsed));
        self.computed
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(label.to_string());
        self.log_computed(label, &key);
        drop(claim);
        Ok(Some(open(&self.store, &manifest)?))
    }
}

impl Engine {
    /// Full verification (once per process) of every blob `inputs` name, before they are read.
    /// Each that fails is quarantined and recorded in `repairs` as the entry that made it; the
    /// first is returned as [`EngineError::InputDamaged`].
    pub fn verify_inputs(&self, inputs: &[&Provenance]) -> Result<(), EngineError> {
        let mut first = None;
        for p in inputs {
            for (output, r) in &p.blobs {
                match self.store.verify_blob(r) {
                    Ok(()) => {}
                    Err(e @ cycomatch_cache::CacheError::CorruptBlob { .. })
                    | Err(e @ cycomatch_cache::CacheError::MissingBlob { .. }) => {
                        let problem = match &e {
                            cycomatch_cache::CacheError::CorruptBlob { detail, .. } => {
                                detail.clone()
                            }
                            _ => "blob missing".to_string(),
                        };
                        let repair = Repair {
                            label: p.label.clone(),
                            stage: p.stage.clone(),
                            key: p.key.to_hex(),
                            output: Some(output.clone()),
                            blob: Some(r.digest.to_hex()),
                            problem,
                        };
                        self.repairs.push(repair.clone());
                        first.get_or_insert(repair);
                    }
                    Err(e) => return Err(e.into()),
                }
            }
        }
        match first {
            Some(repair) => Err(EngineError::InputDamaged(Box::new(repair))),
            None => Ok(()),
        }
    }

    /// Records this run's entries as the pipeline's gc roots, unless the store is read-only
    /// (nothing may be written to it; with an overlay the record goes to the overlay).
    pub fn record_run(&self, pipeline: &str) -> Result<(), EngineError> {
        if self.store.access().can_write() {
            self.store.record_run(pipeline, &self.used_keys())?;
        }
        Ok(())
    }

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

#[cfg(test)]
mod tests {
    use super::*;
    use cycomatch_stages::primitives::icosphere;
    use cycomatch_stages::synth::SplitMix64;

    /// A mesh and a shuffled copy: the true map between their input numberings is v ↦ p[v],
    /// and, since both have the same canonical mesh, the identity between canonical ones.
    #[test]
    fn boundaries_convert_between_input_and_canonical_numbering() {
        let mesh = icosphere(2);
        let n = mesh.n_vertices();
        let p = SplitMix64::new(5).permutation(n);
        let (a, b) = (
            ShapeInput::new("a", mesh.clone()),
            ShapeInput::new("b", mesh.permuted(&p)),
        );
        assert_eq!(a.digest, b.digest, "one canonical mesh, one digest");
        assert_eq!(*a.input, mesh);
        assert_eq!(a.mesh.vertices(), b.mesh.vertices());
        let identity: Vec<u32> = (0..n as u32).collect();
        assert_eq!(a.map_to_input(&b, &identity), p);
        assert_eq!(a.map_from_input(&b, &p), identity);
        let truth: Vec<(u32, u32)> = (0..n).map(|v| (v as u32, p[v])).collect();
        assert!(a.pairs_from_input(&b, &truth).iter().all(|&(x, y)| x == y));
        for v in 0..n as u32 {
            assert_eq!(a.to_input(a.to_canonical(v)), v);
            assert_eq!(
                a.mesh.vertices()[a.to_canonical(v) as usize],
                mesh.vertices()[v as usize]
            );
        }
    }
}
