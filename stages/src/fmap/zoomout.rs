//! ZoomOut (Melzi, Ren, Rodolà, Sharma, Wonka, Ovsjanikov; SIGGRAPH Asia 2019): spectral
//! upsampling. From a small map, alternate point map ← functional map and functional map ←
//! point map while the dimension grows by `step` from `k_start` to `k_end`.

use super::convert::{fmap_to_pointmap, pointmap_to_fmap, Spectrum};
use super::FmapError;
use crate::stage::Stage;
use faer::Mat;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZoomOutParams {
    pub k_start: usize,
    pub k_end: usize,
    pub step: usize,
}

impl Default for ZoomOutParams {
    fn default() -> Self {
        // pyFM's defaults for refinement from a point map.
        ZoomOutParams {
            k_start: 20,
            k_end: 100,
            step: 1,
        }
    }
}

pub struct ZoomOut;

impl Stage for ZoomOut {
    const NAME: &'static str = "zoomout";
    const VERSION: u32 = 1;
    type Params = ZoomOutParams;
}

/// Refines `initial` (source → target); returns the `k_end × k_end` map and the point map.
pub fn zoomout(
    source: &Spectrum,
    target: &Spectrum,
    initial: &[u32],
    params: &ZoomOutParams,
) -> Result<(Mat<f64>, Vec<u32>), FmapError> {
    if params.k_start == 0 || params.k_end < params.k_start || params.step == 0 {
        return Err(FmapError::Parameter {
            name: "zoomout",
            value: format!(
                "k_start = {}, k_end = {}, step = {}",
                params.k_start, params.k_end, params.step
            ),
            expected: "0 < k_start <= k_end and step >= 1",
        });
    }
    let mut k = params.k_start;
    let mut c = pointmap_to_fmap(source, target, initial, k, k)?;
    let mut map;
    loop {
        map = fmap_to_pointmap(source, target, c.as_ref(), None)?;
        if k >= params.k_end {
            break;
        }
        k = (k + params.step).min(params.k_end);
        c = pointmap_to_fmap(source, target, &map, k, k)?;
    }
    Ok((c, map))
}
