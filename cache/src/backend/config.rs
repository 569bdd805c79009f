//! Which backend serves a store: the one place that names backends.

use std::path::{Path, PathBuf};

use super::Backend;
use crate::error::Result;
use crate::local::LocalBackend;

/// Which backend serves a store, and where: the one place that names backends, so that a new one
/// is its own file implementing [`Backend`] plus one variant and one match arm here.
/// `Store::open` goes through it.
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum BackendConfig {
    /// A directory on a local (or shared POSIX) file system: [`LocalBackend`].
    Local { root: PathBuf },
}

impl BackendConfig {
    /// The backend for a store location as the CLI, the pipeline files and `CYCOMATCH_CACHE`
    /// give it (see `resolve_store_dir`). Every location is a directory today; a remote backend
    /// would be told apart here (by a URL scheme, say) without its callers changing.
    pub fn for_location(location: &Path) -> BackendConfig {
        BackendConfig::Local {
            root: location.to_path_buf(),
        }
    }

    /// Open (creating if needed) the configured backend.
    pub fn open(&self) -> Result<Box<dyn Backend>> {
        match self {
            BackendConfig::Local { root } => Ok(Box::new(LocalBackend::open(root)?)),
        }
    }

    /// Open an existing store without writing anything, to be served read-only (overlay.rs).
    pub fn open_existing(&self) -> Result<Box<dyn Backend>> {
        match self {
            BackendConfig::Local { root } => Ok(Box::new(LocalBackend::open_existing(root)?)),
        }
    }

    /// `None` when this process may write to the store, else why not (see
    /// [`LocalBackend::probe_writable`]).
    pub fn probe_writable(&self) -> Result<Option<String>> {
        match self {
            BackendConfig::Local { root } => LocalBackend::probe_writable(root),
        }
    }

    /// Where the store is, for messages.
    pub fn location(&self) -> &Path {
        match self {
            BackendConfig::Local { root } => root,
        }
    }
}
