//! The contract every numerical stage follows, so the pipeline can cache it.
//!
//! A stage is a pure function from typed inputs to typed outputs. Its identity in the cache
//! is `(NAME, VERSION, canonical encoding of Params, digests of inputs)`: change `VERSION`
//! whenever the output for the same inputs and parameters may change (a bug fix, a new
//! algorithm, a different default that is not a parameter).

use serde::{de::DeserializeOwned, Serialize};

/// Static description of a stage.
pub trait Stage {
    /// Stable name, used in cache keys and in pipeline files (`eigenbasis`, `geodesics`, ...).
    const NAME: &'static str;
    /// Bumped whenever the same inputs and parameters may give different outputs.
    const VERSION: u32;
    /// The stage's parameters, with the defaults of docs/algorithm.md as `Default`.
    type Params: Serialize + DeserializeOwned + Default + Clone + PartialEq + std::fmt::Debug;
}
