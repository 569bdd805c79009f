//! Opening a store for the commands that look into it without computing (`status`, `cache
//! ls / show / why / verify / gc / du`): no full verification of blobs (they read manifests and
//! sizes, or hash everything themselves), read-only when it must be. Commands that compute open
//! their store through [`super::prepare`] or [`super::pair::match_pair`].

use anyhow::Context;
use cycomatch_cache::{Store, StoreOptions};
use std::path::{Path, PathBuf};

/// The store at `dir` (over `overlay` when given) for looking, not computing.
pub fn open_for_inspection(dir: &Path, overlay: Option<&Path>) -> anyhow::Result<Store> {
    crate::engine::open_store_with(dir, overlay, StoreOptions::default())
        .with_context(|| format!("opening the cache at {}", dir.display()))
}

/// The store folder `given` names (default `.cycomatch-cache` here), `CYCOMATCH_CACHE`
/// overriding it, as `cache` and `match` resolve it.
pub fn store_dir(given: Option<&Path>) -> PathBuf {
    cycomatch_cache::resolve_store_dir(given.unwrap_or(Path::new(".cycomatch-cache")))
}

/// The store at `dir` for computing through (full verification of blobs before use), over
/// `overlay` when given.
pub(crate) fn open_for_compute(dir: &Path, overlay: Option<&Path>) -> anyhow::Result<Store> {
    crate::engine::open_store(dir, overlay)
        .with_context(|| format!("opening the cache at {}", dir.display()))
}
