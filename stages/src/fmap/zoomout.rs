//! ZoomOut (Melzi, Ren, Rodolà, Sharma, Wonka, Ovsjanikov; SIGGRAPH Asia 2019): spectral
//! upsampling. From a small map, alternate point map ← functional map and functional map ←
//! point map while the dimension grows by `step` from `k_start` to `k_end`. The point maps are
//! exact nearest neighbours among f32 embeddings (`convert::PointMapSearch`).

use super::convert::{pointmap_to_fmap, PointMapSearch, Spectrum};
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

/// Version 3: the scale-aware point-map extraction (`convert::adjoint_scale`). Version 2: point
/// maps from the f32 search ([`PointMapSearch`]), as Algorithm 1's.
impl Stage for ZoomOut {
    const NAME: &'static str = "zoomout";
    const VERSION: u32 = 3;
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
    let c = pointmap_to_fmap(source, target, initial, params.k_start, params.k_start)?;
    upsample(source, target, c, params.k_end, params.step)
}

/// ZoomOut from a functional map (`k × k`) instead of a point map: the point map of `c`, then
/// maps of growing size `k + step, …, k_end` alternating with their point maps (pyFM's
/// `zoomout_refine`). Returns the last map and its point map.
pub fn upsample(
    source: &Spectrum,
    target: &Spectrum,
    mut c: Mat<f64>,
    k_end: usize,
    step: usize,
) -> Result<(Mat<f64>, Vec<u32>), FmapError> {
    let mut k = c.nrows();
    if step == 0 && k < k_end {
        return Err(FmapError::Parameter {
            name: "zoomout.step",
            value: "0".into(),
            expected: "at least 1",
        });
    }
    // One f32 search of the final width for every round: smaller maps are zero-padded (same
    // nearest targets), and its bounds carry over from round to round.
    let mut search = PointMapSearch::new(source, target, k_end.max(k))?;
    let mut map;
    loop {
        map = search.point_map(c.as_ref())?;
        if k >= k_end {
            break;
        }
        k = (k + step).min(k_end);
        c = pointmap_to_fmap(source, target, &map, k, k)?;
    }
    Ok((c, map))
}
