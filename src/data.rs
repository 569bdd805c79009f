//! Where the real benchmark data lives: `../shared/data` beside the repository.
//!
//! Tests and benchmarks find it through `shared_data_dir()`, which tries, in order, the
//! `CYCOMATCH_DATA` environment variable, `../shared/data` relative to the repository this
//! crate was built from, and `../shared/data` relative to the working directory.

use std::path::PathBuf;

pub fn shared_data_dir() -> Option<PathBuf> {
    if let Some(dir) = std::env::var_os("CYCOMATCH_DATA") {
        let dir = PathBuf::from(dir);
        return dir.is_dir().then_some(dir);
    }
    let candidates = [
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"),
        PathBuf::from("../shared/data"),
    ];
    candidates.into_iter().find(|d| d.is_dir())
}

/// The data directory, or `None` after printing why the caller is skipping (for tests).
pub fn shared_data_or_skip(test: &str) -> Option<PathBuf> {
    let dir = shared_data_dir();
    if dir.is_none() {
        eprintln!("{test}: skipping: ../shared/data not found (set CYCOMATCH_DATA to point at it)");
    }
    dir
}
