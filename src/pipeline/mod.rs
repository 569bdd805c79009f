//! Pipelines: TOML definitions, overrides, and the collection they name.

pub mod config;
pub mod load;
pub mod overrides;

pub use config::PipelineConfig;
pub use load::{Pipeline, PipelineError, BUILTIN_DEMO};
pub use overrides::ShapeParams;
