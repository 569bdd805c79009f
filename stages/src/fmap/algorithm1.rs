//! Algorithm 1 of the paper: pairwise refinement through landmarks (docs/algorithm.md §5–10).
//!
//! Each outer iteration: the local mapping distortion of the current map picks landmarks
//! (distortion below ε); their orthogonal Procrustes map `C^l` (all k functions) and its
//! singular values give the landmark space's dimension k*; non-landmarks are re-matched with
//! the k*-dimensional Procrustes map among the targets landmarks have not taken; the wavelet
//! reconstruction refines that at dimension k*; and the blend `α C^l + (1 − α) pad(C^r)` gives
//! the map for the next iteration. Nothing looks at vertex indices except through the map
//! itself, so the result is invariant to shuffling either mesh (tested).

use super::convert::{fmap_to_pointmap_rows, PointMapSearch, SearchWork, Spectrum};
use super::lmd::{local_mapping_distortion, DistanceMatrix, LmdVariant};
use super::{landmarks, mwp, FmapError};
use crate::stage::Stage;
use faer::Mat;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Algorithm1Params {
    /// Eigenfunctions used by the landmark map and the final map.
    pub k: usize,
    /// LMD thresholds, one per outer iteration (MaxIt = their number).
    pub epsilons: Vec<f64>,
    /// Weight of the landmark map in the blend (Eq. 8).
    pub alpha: f64,
    pub lmd: LmdVariant,
    /// Threshold on the windowed normalised singular values that ends the landmark space.
    pub dimension_threshold: f64,
    /// Floor on the extracted dimension (a safety net; the reference has none).
    pub min_dimension: usize,
    /// Rounds of wavelet reconstruction per outer iteration.
    pub wavelet_iterations: usize,
    /// Floor on the number of landmarks (the least distorted vertices make up the count).
    /// `None` means `k`: with fewer landmarks than basis functions the k × k landmark
    /// Procrustes problem is underdetermined, and on real data (FAUST_r, TOSCA_r from SHOT
    /// maps, whose distortion is mostly above the first ε) a handful of landmarks drives the
    /// map to the left/right mirror (BENCHMARKS.md, "Pairwise matching vs pyFM").
    pub min_landmarks: Option<usize>,
}

impl Default for Algorithm1Params {
    fn default() -> Self {
        Algorithm1Params {
            k: 500,
            epsilons: vec![0.12, 0.10],
            alpha: 0.3,
            lmd: LmdVariant::Whole,
            dimension_threshold: 0.1,
            min_dimension: 5,
            wavelet_iterations: 7,
            min_landmarks: None,
        }
    }
}

/// The stage: an initial point map in, the refined functional and point maps out.
pub struct Algorithm1;

/// Version 5: scale-aware: the landmark test compares distances at the two shapes' area scale
/// and the landmark map is `√(area_i/area_j) U Vᵀ` (`lmd::area_scale`), so a uniformly scaled
/// copy of a shape is matched as the shape itself is. Version 4: the point maps of the wavelet rounds and of the blend come from f32 embeddings
/// (`PointMapSearch`), which moves a vertex where two targets tie to f32 rounding. Version 3:
/// the wavelet least squares by the normal equations and the SVD on one thread (`dense.rs`),
/// so that the maps no longer depend on the number of threads. (Version 2 set the landmark
/// floor to k.)
impl Stage for Algorithm1 {
    const NAME: &'static str = "algorithm1";
    const VERSION: u32 = 5;
    type Params = Algorithm1Params;
}

/// What one outer iteration did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IterationReport {
    pub epsilon: f64,
    pub landmarks: usize,
    pub dimension: usize,
    pub mean_distortion: f64,
}

/// Wall-clock seconds spent in each phase of one [`refine`] call, summed over the outer
/// iterations: the benchmark's profile (`bench/algorithm1.rs`, BENCHMARKS.md). Not part of the
/// stage's cached output.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PhaseSeconds {
    /// Local mapping distortion.
    pub distortion: f64,
    /// Landmark Procrustes maps (k and k*) and the dimension.
    pub landmark_maps: f64,
    /// Nearest neighbours re-matching the non-landmarks.
    pub rematch: f64,
    /// Wavelet reconstruction: factorisation of `Φ_i[:, :k*]` and the kernel.
    pub wavelet_setup: f64,
    /// Wavelet reconstruction: the least-squares maps `C_f ∘ K`.
    pub wavelet_fit: f64,
    /// Wavelet reconstruction: the point maps (nearest neighbours in k* dimensions).
    pub wavelet_nn: f64,
    /// The blended map's point map (nearest neighbours in k dimensions).
    pub blend_nn: f64,
}

impl PhaseSeconds {
    pub fn total(&self) -> f64 {
        self.distortion
            + self.landmark_maps
            + self.rematch
            + self.wavelet_setup
            + self.wavelet_fit
            + self.wavelet_nn
            + self.blend_nn
    }
}

#[derive(Debug, Clone)]
pub struct RefineReport {
    /// `k × k`, source → target in the module's convention.
    pub fmap: Mat<f64>,
    pub map: Vec<u32>,
    pub iterations: Vec<IterationReport>,
    pub seconds: PhaseSeconds,
    /// What the point-map searches of the wavelet rounds and the blends cost.
    pub search_work: SearchWork,
}

fn check(params: &Algorithm1Params) -> Result<(), FmapError> {
    let bad = |name, value: String, expected| {
        Err(FmapError::Parameter {
            name,
            value,
            expected,
        })
    };
    if params.epsilons.is_empty() || params.epsilons.iter().any(|e| e.is_nan() || *e <= 0.0) {
        return bad(
            "refine.epsilons",
            format!("{:?}", params.epsilons),
            "a non-empty list of positive thresholds, e.g. [0.12, 0.1]",
        );
    }
    if !(0.0..=1.0).contains(&params.alpha) {
        return bad(
            "refine.alpha",
            params.alpha.to_string(),
            "a weight between 0 and 1",
        );
    }
    if params.k == 0 {
        return bad(
            "refine.k",
            "0".into(),
            "a positive number of eigenfunctions",
        );
    }
    Ok(())
}

/// The wavelet rounds search in the full k dimensions when k* ≥ k · 9/10: the padded
/// coordinates cost at most 11 % more per round, and a search started from scratch (no
/// bounds) costs about twice a repeated one.
const PAD_NUMERATOR: usize = 9;
const PAD_DENOMINATOR: usize = 10;

/// The point-map search for dimension `k`: `slot`'s if it has that dimension, else a new one
/// that takes over the old one's buffers and work count ([`PointMapSearch::recycle`]).
fn reuse_search<'s>(
    slot: &'s mut Option<PointMapSearch>,
    source: &Spectrum,
    target: &Spectrum,
    k: usize,
) -> Result<&'s mut PointMapSearch, FmapError> {
    if slot.as_ref().is_none_or(|s| s.k() != k) {
        let mut fresh = PointMapSearch::new(source, target, k)?;
        if let Some(old) = slot.take() {
            fresh.recycle(old);
        }
        *slot = Some(fresh);
    }
    Ok(slot.as_mut().expect("just filled"))
}

/// Refines `initial` (source → target).
pub fn refine(
    source: &Spectrum,
    target: &Spectrum,
    source_distances: DistanceMatrix,
    target_distances: DistanceMatrix,
    initial: &[u32],
    params: &Algorithm1Params,
) -> Result<RefineReport, FmapError> {
    check(params)?;
    let k = params.k;
    source.basis(k)?;
    target.basis(k)?;
    super::convert::check_map(initial, source.n_vertices(), target.n_vertices())?;
    let mut map = initial.to_vec();
    let mut fmap = Mat::zeros(k, k);
    let mut iterations = Vec::new();
    let mut seconds = PhaseSeconds::default();
    // One point-map search at a time (its bounds are n_i × n_j): the wavelet rounds at k* and
    // the blend at k share it when k* = k, as in late outer iterations.
    let mut search: Option<PointMapSearch> = None;
    let mut clock = std::time::Instant::now();
    let mut lap = |slot: &mut f64| {
        let now = std::time::Instant::now();
        *slot += (now - clock).as_secs_f64();
        clock = now;
    };
    for &epsilon in &params.epsilons {
        let lmd = local_mapping_distortion(
            source_distances,
            target_distances,
            source.mass,
            &map,
            params.lmd,
            super::lmd::area_scale(source.mass, target.mass),
        )?;
        lap(&mut seconds.distortion);
        let chosen = landmarks::select(&lmd, epsilon, params.min_landmarks.unwrap_or(k));
        let images: Vec<u32> = chosen.iter().map(|&v| map[v as usize]).collect();
        let (c_landmark, sigma) = landmarks::procrustes(source, target, &chosen, &images, k)?;
        let dim =
            landmarks::extract_dimension(&sigma, params.dimension_threshold, params.min_dimension);

        lap(&mut seconds.landmark_maps);

        // Re-match the non-landmarks among the targets the landmarks left free.
        let mut is_landmark = vec![false; source.n_vertices()];
        chosen.iter().for_each(|&v| is_landmark[v as usize] = true);
        let mut free = vec![true; target.n_vertices()];
        images.iter().for_each(|&t| free[t as usize] = false);
        let others: Vec<u32> = (0..source.n_vertices() as u32)
            .filter(|&v| !is_landmark[v as usize])
            .collect();
        // Close to k, the wavelet rounds search in k dimensions (their map zero-padded, same
        // answers: `PointMapSearch::point_map`), so that the blend's search and the next
        // iteration's rounds start from their bounds instead of from scratch.
        let search_dim = if dim * PAD_DENOMINATOR >= k * PAD_NUMERATOR {
            k
        } else {
            dim
        };
        // The k*-dimensional landmark map (the k-dimensional one when k* = k: same inputs)
        // and what the wavelet rounds need of k* alone, side by side: the map's SVD runs on
        // one thread (`dense.rs`), and the set-up's products take the other.
        let (c_dim, setup) = rayon::join(
            || {
                if others.is_empty() {
                    Ok(None)
                } else if dim == k {
                    Ok(Some(c_landmark.clone()))
                } else {
                    landmarks::procrustes(source, target, &chosen, &images, dim)
                        .map(|(c, _)| Some(c))
                }
            },
            || {
                let clock = std::time::Instant::now();
                let setup = reuse_search(&mut search, source, target, search_dim)
                    .and_then(|_| mwp::Reconstruction::new(source, target, dim));
                (setup, clock.elapsed().as_secs_f64())
            },
        );
        let (setup, setup_seconds) = setup;
        let (c_dim, setup) = (c_dim?, setup?);
        // What the pair took beyond the set-up counts as landmark maps.
        lap(&mut seconds.landmark_maps);
        seconds.landmark_maps -= setup_seconds;
        seconds.wavelet_setup += setup_seconds;
        if let Some(c_dim) = c_dim {
            let mask = free.iter().any(|&f| f).then_some(free.as_slice());
            let rematched =
                fmap_to_pointmap_rows(source, target, c_dim.as_ref(), Some(&others), mask)?;
            for (&v, t) in others.iter().zip(rematched) {
                map[v as usize] = t;
            }
        }
        lap(&mut seconds.rematch);

        let wavelet_search = search.as_mut().expect("made beside the set-up");
        let (c_wavelet, _, split) =
            setup.run(target, map, params.wavelet_iterations, wavelet_search)?;
        seconds.wavelet_fit += split.fit;
        seconds.wavelet_nn += split.nn;
        lap(&mut 0.0);
        fmap = Mat::from_fn(k, k, |a, b| {
            let r = if a < dim && b < dim {
                c_wavelet[(a, b)]
            } else {
                0.0
            };
            params.alpha * c_landmark[(a, b)] + (1.0 - params.alpha) * r
        });
        map = reuse_search(&mut search, source, target, k)?.point_map(fmap.as_ref())?;
        lap(&mut seconds.blend_nn);
        let finite: Vec<f64> = lmd.iter().copied().filter(|d| d.is_finite()).collect();
        iterations.push(IterationReport {
            epsilon,
            landmarks: chosen.len(),
            dimension: dim,
            mean_distortion: finite.iter().sum::<f64>() / finite.len().max(1) as f64,
        });
    }
    Ok(RefineReport {
        fmap,
        map,
        iterations,
        seconds,
        // The last search has taken over the counts of those before it.
        search_work: search.map(|s| s.work()).unwrap_or_default(),
    })
}

#[cfg(test)]
#[path = "algorithm1_tests.rs"]
mod tests;
