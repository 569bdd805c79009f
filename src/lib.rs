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
