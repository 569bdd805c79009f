//! Importance sampling of the cycles (docs/algorithm.md §14, paper Eqs. 10–11).
//!
//! `C_min` is always kept with its weights. Each other cycle `c ∈ C_orig = C_sup ∖ C_min` is
//! kept independently with probability `p_c = min(1, M w_c^η / Σ_{C_orig} w^η)` and its
//! weight becomes `w_c / p_c`, so the weighted sum over the sample is an unbiased estimate of
//! the weighted sum over `C_orig`. `M = target − |C_min|` is the expected number of sampled
//! cycles. When `η` is not given it is chosen as the reference does: the largest η on the grid
//! 1, 0.99, …, 0 with `M ≤ Σ (w_c / w_max)^η`, which keeps every `p_c ≤ 1`.
//!
//! # The default target
//!
//! The reference's `target` is `n(n−1)(n−2)/2` (360 for 10 shapes). That is `n · d` on a complete
//! graph (`d = |E| − |V| + 1`, the dimension of the cycle space), and `C_sup`, the union of `n`
//! roots' bases of `d` cycles each, never has more than `n · d` members: so the reference never
//! drops a cycle, on any graph. On sparse graphs `C_sup` grows like `n · d`, quadratically in the
//! edges, and its cycles lengthen with the graph's diameter; Eq. 12's cost is their total length.
//! The default here is therefore [`CYCLES_PER_DIMENSION`]` · d` when that is smaller: a number of
//! cycles linear in the edges. On complete graphs of up to 12 shapes every triangle is still
//! kept (`n(n−1)(n−2)/6 ≤ 4d` exactly when `n ≤ 12`), so their results are the reference's.

use super::basis::CycleBasis;
use super::CyclesError;
use crate::synth::SplitMix64;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SamplingParams {
    /// Total number of cycles wanted (C_min included); `None`: [`default_target`].
    pub target: Option<usize>,
    /// The exponent η in (0, 1]; `None`: chosen as the reference does (see the module docs).
    pub eta: Option<f64>,
    pub seed: u64,
}

impl Default for SamplingParams {
    fn default() -> Self {
        SamplingParams {
            target: None,
            eta: None,
            seed: 1,
        }
    }
}

/// The default target's cycles per dimension of the cycle space (module docs). Measured on the 80
/// FAUST_r shapes' kNN graph (d = 229, 2688 candidates; BENCHMARKS.md, "The collection stage
/// from 10 to 160 shapes"): 4 d cycles gave the refined maps of all 2688 to four digits of mean
/// and cycle error, with the solve 3.5× faster.
pub const CYCLES_PER_DIMENSION: usize = 4;

/// The sampling target when none is given: the reference's `n(n−1)(n−2)/2`, or
/// [`CYCLES_PER_DIMENSION`] per dimension of the cycle space if that is fewer.
pub fn default_target(basis: &CycleBasis) -> usize {
    let n = basis.vertices;
    let reference = n * n.saturating_sub(1) * n.saturating_sub(2) / 2;
    reference.min(CYCLES_PER_DIMENSION * basis.min.len())
}

#[derive(Debug, Clone, PartialEq)]
pub struct SampledCycles {
    /// Indices into `basis.sup`: `C_min` first (in its order), then the sampled rest in order.
    pub cycles: Vec<usize>,
    /// Their corrected weights.
    pub weights: Vec<f64>,
    /// The η used.
    pub eta: f64,
    /// How many of `C_orig` were dropped.
    pub dropped: usize,
}

pub fn sample(
    basis: &CycleBasis,
    weights: &[f64],
    params: &SamplingParams,
) -> Result<SampledCycles, CyclesError> {
    if weights.len() != basis.sup.len() {
        return Err(CyclesError::Length {
            what: "cycle weights",
            expected: basis.sup.len(),
            got: weights.len(),
        });
    }
    for (index, &value) in weights.iter().enumerate() {
        if !(value.is_finite() && value >= 0.0) {
            return Err(CyclesError::BadWeight { index, value });
        }
    }
    if let Some(eta) = params.eta {
        if !(eta > 0.0 && eta <= 1.0) {
            return Err(CyclesError::Parameter {
                name: "sampling.eta",
                value: eta.to_string(),
                expected: "a number in (0, 1], or absent to choose it automatically",
            });
        }
    }
    let target = params.target.unwrap_or_else(|| default_target(basis));
    let mut in_min = vec![false; basis.sup.len()];
    for &c in &basis.min {
        in_min[c] = true;
    }
    let orig: Vec<usize> = (0..basis.sup.len()).filter(|&c| !in_min[c]).collect();
    let m = target.saturating_sub(basis.min.len()) as f64;

    let mut cycles = basis.min.clone();
    let mut out_weights: Vec<f64> = basis.min.iter().map(|&c| weights[c]).collect();
    let w_max = orig.iter().map(|&c| weights[c]).fold(0.0f64, f64::max);
    let powered = |eta: f64| -> Vec<f64> {
        orig.iter()
            .map(|&c| {
                if w_max > 0.0 {
                    (weights[c] / w_max).powf(eta)
                } else {
                    1.0
                }
            })
            .collect()
    };
    let eta = match params.eta {
        Some(eta) => eta,
        None => (0..=100)
            .map(|s| 1.0 - s as f64 / 100.0)
            .find(|&eta| powered(eta).iter().sum::<f64>() >= m)
            .unwrap_or(0.0),
    };
    let p = powered(eta);
    let total: f64 = p.iter().sum();
    let mut rng = SplitMix64::new(params.seed);
    let mut dropped = 0;
    for (t, &c) in orig.iter().enumerate() {
        let prob = if total > 0.0 {
            (m * p[t] / total).min(1.0)
        } else {
            0.0
        };
        // One draw per candidate, in order, so the choice is reproducible from the seed.
        let u = rng.uniform();
        if prob > 0.0 && (prob >= 1.0 || u < prob) {
            cycles.push(c);
            out_weights.push(weights[c] / prob);
        } else {
            dropped += 1;
        }
    }
    Ok(SampledCycles {
        cycles,
        weights: out_weights,
        eta,
        dropped,
    })
}
