//! The initial-map stage's identity: SHOT nearest neighbours or the descriptor fit, one cache
//! stage with the method among its parameters (the computations are `knn` and `fit`).

use super::fit::DescriptorFitParams;
use serde::{Deserialize, Serialize};

/// The initial-map stage: SHOT nearest neighbours, or the descriptor fit.
pub struct InitialMap;

/// How an initial map is made. Its serialised names (`shot`, `descriptor_fit`) enter the key,
/// so they must not change.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InitialMethod {
    /// SHOT nearest neighbours (the paper's).
    #[default]
    Shot,
    /// The descriptor fit with the orientation term, upsampled.
    DescriptorFit,
}

/// The initial-map stage's parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct InitialMapParams {
    pub method: InitialMethod,
    pub descriptor_fit: Option<DescriptorFitParams>,
    /// The fit's own stage version (`fmap::fit::DescriptorFit::VERSION`), so that bumping it
    /// invalidates fitted maps (absent for SHOT maps, whose keys it leaves as they were).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fit_version: Option<u32>,
}

impl crate::Stage for InitialMap {
    const NAME: &'static str = "initial_map";
    const VERSION: u32 = 1;
    type Params = InitialMapParams;
}

/// A point map given by the caller (`match --init-map`): nothing is computed, and the entry is
/// keyed by the map's content, so refiners downstream cache on it like on a computed one.
pub struct GivenMap;

impl crate::Stage for GivenMap {
    const NAME: &'static str = "given_map";
    const VERSION: u32 = 1;
    type Params = ();
}
