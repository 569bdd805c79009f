//! cycomatch: dense, cycle-consistent correspondences across collections of non-rigid shapes.
//!
//! This crate joins the numerical stages (`cycomatch-stages`, which know no files) and the
//! content-addressed store (`cycomatch-cache`, which knows no geometry): it reads and writes
//! files, builds pipelines and runs them.

pub mod cli;
pub mod collection;
pub mod data;
pub mod engine;
pub mod evaluation;
pub mod instances;
pub mod io;
pub mod mesh_checks;
pub mod pipeline;
pub mod report;
pub mod run;
pub mod scheduler;
pub mod status;

pub use cycomatch_stages as stages;

/// An error and its causes joined by ": ", as the command line prints them, leaving out a cause
/// whose text the message before it already ends with: the library errors name their source in
/// their own message (`"mesh.off: No such file or directory"`), so `{:#}` would print it twice.
pub fn error_chain(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let part = cause.to_string();
        if !text.ends_with(&part) {
            if !text.is_empty() {
                text.push_str(": ");
            }
            text.push_str(&part);
        }
    }
    text
}
