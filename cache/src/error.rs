//! The one error type of the cache. Every variant names the path (or key) and what was wrong,
//! so a user can find the file, delete it, or point `CYCOMATCH_CACHE` elsewhere.

use std::path::PathBuf;

use crate::digest::Digest;

/// Everything that can go wrong in the store.
#[derive(Debug, thiserror::Error)]
pub enum CacheError {
    /// A file-system operation failed.
    #[error("cache I/O error on {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A blob's bytes do not match its name or its recorded size/header. It has been (or should be)
    /// moved to `quarantine/`; the stage that produced it must recompute.
    #[error("corrupt blob {digest} at {path}: {detail}")]
    CorruptBlob {
        digest: Digest,
        path: PathBuf,
        detail: String,
    },
    /// A blob named by a manifest is not in the store (deleted by gc or by hand).
    #[error("blob {digest} is missing (expected at {path})")]
    MissingBlob { digest: Digest, path: PathBuf },
    /// A metadata record (action manifest, label, run, pin) failed its checksum or did not decode.
    #[error("corrupt cache record at {path}: {detail}")]
    CorruptRecord { path: PathBuf, detail: String },
    /// An array blob was opened with the wrong element type.
    #[error("array blob {digest} holds {found} elements, but {requested} were requested")]
    DtypeMismatch {
        digest: Digest,
        found: &'static str,
        requested: &'static str,
    },
    /// A shape that cannot describe the data given (rank above 4, or element count mismatch).
    #[error("invalid array shape {shape:?} for {len} elements: {detail}")]
    InvalidShape {
        shape: Vec<usize>,
        len: usize,
        detail: String,
    },
    /// The caller's parameters could not be turned into canonical `Params`.
    #[error("parameters cannot be canonicalised: {0}")]
    Params(#[from] crate::params::ParamsError),
    /// Serialising a record or value with bincode failed.
    #[error("cannot encode {what}: {detail}")]
    Encode { what: String, detail: String },
    /// Deserialising a caller's value from an opaque blob failed.
    #[error("cannot decode blob {digest} as {what}: {detail}")]
    Decode {
        digest: Digest,
        what: String,
        detail: String,
    },
    /// `show` was given a key prefix that matches no entry.
    #[error("no cache entry has a key starting with `{prefix}` (see `cycomatch cache list`)")]
    NoSuchEntry { prefix: String },
    /// `show` was given a key prefix shared by several entries.
    #[error("key prefix `{prefix}` is ambiguous: {count} entries match; give more hex digits")]
    AmbiguousPrefix { prefix: String, count: usize },
    /// A hex string that is not a 64-digit blake3 digest (or a prefix of one).
    #[error("`{text}` is not a hexadecimal digest: {detail}")]
    BadHex { text: String, detail: String },
    /// The directory holds a store of a layout this build does not understand.
    #[error(
        "store at {path} has layout `{found}`, this build understands `{expected}`; \
         point CYCOMATCH_CACHE at another directory or delete this one"
    )]
    LayoutVersion {
        path: PathBuf,
        found: String,
        expected: String,
    },
    /// A write (or a command that writes: gc, verify --repair, a pin) was asked of a store
    /// opened read-only (see overlay.rs): refused up front, so a shared store is never half
    /// modified and the user gets the reason rather than an I/O error about leases.
    #[error(
        "cannot {operation}: the cache at {path} is read-only ({reason}); this needs a \
         writable store"
    )]
    ReadOnly {
        path: PathBuf,
        operation: String,
        reason: String,
    },
    /// A store opened read-only must already exist: there is nothing to create it with.
    #[error("there is no cache at {path} to read (no LAYOUT file); a read-only store must exist")]
    NoStore { path: PathBuf },
    /// The overlay given for a read-only store is that store itself.
    #[error("the overlay store {path} is the read-only cache itself; give another directory")]
    OverlayIsBase { path: PathBuf },
    /// The host is big-endian; array blobs are little-endian and are only mapped in place.
    #[error(
        "array blobs are little-endian and viewed in place; this big-endian host is not supported"
    )]
    BigEndianHost,
}

/// Shorthand used across the crate.
pub type Result<T, E = CacheError> = std::result::Result<T, E>;

/// Attach a path to an `io::Error`.
pub(crate) fn io_err(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> CacheError {
    let path = path.into();
    move |source| CacheError::Io { path, source }
}
