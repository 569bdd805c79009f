//! Content-addressed blob store with action keys, in the manner of Bazel's remote cache.
//! Knows nothing of geometry: it stores bytes and typed arrays.
//!
//! Two levels:
//! * **blobs**: immutable files named by the blake3 of their bytes. Arrays (f32/f64/u32/i64, rank ≤ 4)
//!   carry a 64-byte header and are viewed in place (`ArrayBlob<T>` derefs to `&[T]` inside a read-only
//!   memory map; no copy, no parse). Opaque bytes (small bincode structs) go through the same store.
//! * **action entries**: `ActionKey` = blake3 of (stage, version, canonical params, input digests)
//!   → `Manifest` (named outputs with digest, size, kind; the decoded key). See key.rs for exactly what
//!   enters a key. Keys derive from input digests, so a recomputed output with unchanged bytes leaves
//!   every downstream key, and thus every downstream hit, as it was.
//!
//! Every entry is also recorded under a caller's label (`eigenbasis/tr_reg_000`), so `Store::why`
//! can say what changed since last time. gc keeps what the latest run of each pipeline, the pins,
//! and the leases of live processes reach. Writes are atomic and first-writer-wins with no global
//! lock (local/), a store that may not be written is served read-only, with an optional
//! writable overlay taking the misses (overlay.rs), corrupt things are quarantined and become misses (verify.rs), and the storage
//! itself sits behind the `Backend` trait (backend.rs) so an object store can be added later.
//!
//! ```no_run
//! # fn main() -> Result<(), cycomatch_cache::CacheError> {
//! use cycomatch_cache::*;
//! let store = Store::open(&resolve_store_dir(std::path::Path::new("pipeline-dir/.cycomatch-cache")))?;
//! let mesh = Digest::of_bytes(b"...mesh file bytes...");
//! #[derive(serde::Serialize)] struct P { k: u32 }
//! let desc = KeyDescription::from_serialize("eigenbasis", 1, &P { k: 30 })?.input("mesh", mesh);
//! let manifest = match store.lookup(&desc.key())? {
//!     Lookup::Hit(m) => m,
//!     Lookup::Miss(_) => {
//!         let evals = store.put_array(&[0.0f64, 1.5, 2.5], &[3])?;
//!         store.put_action(&desc, "eigenbasis/shape_0", [("evals".to_string(), evals)].into())?
//!     }
//! };
//! let evals = store.open_array::<f64>(&manifest.outputs["evals"])?;
//! assert_eq!(evals.len(), 3);
//! # Ok(()) }
//! ```

mod backend;
mod blob;
mod claim;
mod digest;
mod error;
mod gc;
mod inspect;
mod key;
mod local;
mod overlay;
mod params;
mod params_ser;
mod process;
mod record;
mod store;
mod verified;
mod verify;
mod why;

use std::path::{Path, PathBuf};

pub use backend::{Backend, BackendConfig, BlobFile, LeaseInfo, Namespace, ObjectInfo, TempInfo};
pub use blob::{ArrayBlob, BlobKind, BlobRef, BytesBlob, DType, Element, HEADER_LEN};
pub use claim::{
    stale_after, Claim, ClaimGuard, ClaimHolder, ClaimInfo, ClaimOutcome, CLAIM_STALE_ENV,
};
pub use digest::{ActionKey, Digest};
pub use error::{CacheError, Result};
pub use gc::{GcEntry, GcOptions, GcReport};
pub use inspect::{DuReport, EntryDetail, EntrySummary, OutputDetail};
pub use key::{KeyDescription, KEY_CONTEXT};
pub use local::LocalBackend;
pub use overlay::{
    read_only_requested, resolve_overlay_dir, OverlayBackend, ReadOnlyBackend, ReadOnlyReason,
    StoreAccess, OVERLAY_ENV, READ_ONLY_ENV,
};
pub use params::{canonical_f64_bits, params_from, ParamValue, Params, ParamsError};
pub use process::{current as process_id, ProcessId};
pub use record::{LabelRecord, Manifest, PinRecord, RunRecord};
pub use store::{Lookup, MissReason, ReadVerification, Store, StoreOptions};
pub use verify::{VerifyIssue, VerifyReport};
pub use why::{diff, DirtyReason};

/// The environment variable that overrides the store location.
pub const STORE_ENV: &str = "CYCOMATCH_CACHE";

/// Where the store lives: `$CYCOMATCH_CACHE` if set and not empty, else `default` (the caller's
/// directory beside the pipeline).
pub fn resolve_store_dir(default: &Path) -> PathBuf {
    match std::env::var_os(STORE_ENV) {
        Some(v) if !v.is_empty() => PathBuf::from(v),
        _ => default.to_path_buf(),
    }
}
