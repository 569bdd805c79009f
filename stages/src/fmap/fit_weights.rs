//! How the descriptor fit weighs its terms: the Laplacian mask, and each term's typical size.
//!
//! # Laplacian mask
//!
//! Commutativity with the Laplacians penalises `C_rc²` by a mask `M_rc` that vanishes when the
//! eigenvalues `λ^i_r` and `λ^j_c` agree. The classical mask `(λ^i_r − λ^j_c)²` grows without
//! bound with the frequency, so its weight cannot be chosen independently of `k`. The
//! resolvent mask (Ren, Panine, Ovsjanikov & Wonka, SGP 2019, "Structured regularization of
//! functional map computations") compares `R(λ) = 1/(λ^γ − i)` instead: with
//! `ℓ = (λ / λ_max)^γ` (one `λ_max` for both shapes), `R = ℓ/(ℓ² + 1) + i/(ℓ² + 1)` and
//! `M_rc = |R(λ^i_r) − R(λ^j_c)|²`, which is bounded and has the same zeros.
//!
//! # Term scales
//!
//! Each weight is relative to the term's expected value when C is a uniformly random
//! orthogonal matrix (Haar measure), so that weights mean the same on every pair of shapes
//! and for every `k`. With `E[C_rc²] = 1/k` and `E[Cᵀ Q C] = tr(Q)/k · I`:
//! * descriptors: `E‖C A_j − A_i‖² = ‖A_j‖² + ‖A_i‖²` (the constant row left out: the first
//!   column of C is fixed);
//! * the mask: `E Σ M_rc C_rc² = Σ M_rc / k`;
//! * an operator pair: `E‖C P − Q C‖² = ‖P‖² + ‖Q‖² − 2 tr(P) tr(Q)/k`; for the orientation
//!   operators, which are close to antisymmetric (`tr ≈ 0`), the trace term is left out.
//!
//! The descriptor-based sums (descriptors, both operator families) are divided by the
//! effective number of independent descriptors, `p_eff = (tr G)² / ‖G‖²` with `G = Aᵀ A`
//! (mean over the two shapes): many nearly equal WKS columns count as few. pyFM (1.3) weighs
//! its terms the same way; we derived the scales above independently.

use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

/// The Laplacian commutativity mask.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LaplacianMask {
    /// `|R(λ^i) − R(λ^j)|²` with the resolvent `R(λ) = 1/((λ/λ_max)^γ − i)` (bounded).
    #[default]
    Resolvent,
    /// `(λ^i − λ^j)²` (Ovsjanikov et al. 2012; unbounded in the frequency).
    Squared,
}

/// The `k_i × k_j` mask for the two (unit-area) spectra.
pub fn laplacian_mask(source: &[f64], target: &[f64], kind: LaplacianMask, gamma: f64) -> Mat<f64> {
    match kind {
        LaplacianMask::Squared => Mat::from_fn(source.len(), target.len(), |r, c| {
            (source[r] - target[c]).powi(2)
        }),
        LaplacianMask::Resolvent => {
            let top = source
                .iter()
                .chain(target)
                .fold(0.0f64, |m, l| m.max(l.abs()))
                .max(f64::MIN_POSITIVE);
            let resolvent = |l: f64| {
                let g = (l.abs() / top).powf(gamma);
                let d = g * g + 1.0;
                (g / d, 1.0 / d)
            };
            let (ri, rj): (Vec<_>, Vec<_>) = (
                source.iter().map(|&l| resolvent(l)).collect(),
                target.iter().map(|&l| resolvent(l)).collect(),
            );
            Mat::from_fn(source.len(), target.len(), |r, c| {
                (ri[r].0 - rj[c].0).powi(2) + (ri[r].1 - rj[c].1).powi(2)
            })
        }
    }
}

/// `(tr G)² / ‖G‖²` for `G = Bᵀ B`, `B` the descriptor coefficients without the constant row.
fn effective_count(a: MatRef<'_, f64>) -> f64 {
    let b = a.subrows(1, a.nrows() - 1);
    let g = b.transpose() * b;
    let (trace, norm) = (
        (0..g.nrows()).map(|t| g[(t, t)]).sum::<f64>(),
        g.squared_norm_l2(),
    );
    if norm > 0.0 {
        trace * trace / norm
    } else {
        1.0
    }
}

/// The expected value of each term at a random orthogonal map (see the module docs).
pub struct TermScales {
    pub descriptors: f64,
    pub mask: f64,
    pub commutativity: f64,
    pub orientation: f64,
}

fn positive_or_one(x: f64) -> f64 {
    if x > 0.0 && x.is_finite() {
        x
    } else {
        1.0
    }
}

/// Scales for descriptor coefficients `a_i`, `a_j`, the mask, and the operator pairs
/// `(source, target)` of descriptor multiplication and orientation.
pub fn term_scales(
    a_i: MatRef<'_, f64>,
    a_j: MatRef<'_, f64>,
    mask: MatRef<'_, f64>,
    multiplication: &[(&Mat<f64>, &Mat<f64>)],
    orientation: &[(&Mat<f64>, &Mat<f64>)],
) -> TermScales {
    let k = a_i.nrows() as f64;
    let p_eff = 0.5 * (effective_count(a_i) + effective_count(a_j));
    let without_constant = |a: MatRef<'_, f64>| a.subrows(1, a.nrows() - 1).squared_norm_l2();
    let trace = |m: &Mat<f64>| (0..m.nrows()).map(|t| m[(t, t)]).sum::<f64>();
    let pairs = |ops: &[(&Mat<f64>, &Mat<f64>)], with_traces: bool| -> f64 {
        let total: f64 = ops
            .iter()
            .map(|(q, p)| {
                let cross = if with_traces {
                    2.0 * trace(q) * trace(p) / k
                } else {
                    0.0
                };
                q.squared_norm_l2() + p.squared_norm_l2() - cross
            })
            .sum();
        positive_or_one(total / p_eff)
    };
    TermScales {
        descriptors: positive_or_one((without_constant(a_i) + without_constant(a_j)) / p_eff),
        mask: positive_or_one(mask.sum() / k),
        commutativity: pairs(multiplication, true),
        orientation: pairs(orientation, false),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::SplitMix64;

    fn random_orthogonal(rng: &mut SplitMix64, k: usize) -> Mat<f64> {
        let g = Mat::from_fn(k, k, |_, _| {
            // Box–Muller: Gaussian entries give a Haar-distributed Q factor (signs fixed below).
            let (u, v) = (rng.uniform().max(1e-300), rng.uniform());
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        });
        let qr = g.qr();
        let (q, r) = (qr.compute_Q(), qr.R());
        Mat::from_fn(k, k, |a, b| q[(a, b)] * r[(b, b)].signum())
    }

    #[test]
    fn scales_are_the_expected_energies_at_random_orthogonal_maps() {
        let mut rng = SplitMix64::new(5);
        let k = 6;
        let rand = |rng: &mut SplitMix64, r, c| Mat::from_fn(r, c, |_, _| rng.range(-1.0, 1.0));
        let (a_i, a_j) = (rand(&mut rng, k, 4), rand(&mut rng, k, 4));
        let mask = Mat::from_fn(k, k, |r, c| ((r as f64) - (c as f64)).powi(2));
        let (q, p) = (rand(&mut rng, k, k), rand(&mut rng, k, k));
        let s = term_scales(a_i.as_ref(), a_j.as_ref(), mask.as_ref(), &[(&q, &p)], &[]);
        let p_eff = 0.5 * (effective_count(a_i.as_ref()) + effective_count(a_j.as_ref()));
        let n = 20000;
        let (mut desc, mut lap, mut op) = (0.0, 0.0, 0.0);
        for _ in 0..n {
            let c = random_orthogonal(&mut rng, k);
            let ca = &c * &a_j;
            desc += (0..4)
                .map(|t| {
                    (1..k)
                        .map(|r| (ca[(r, t)] - a_i[(r, t)]).powi(2))
                        .sum::<f64>()
                })
                .sum::<f64>();
            lap += (0..k)
                .flat_map(|r| (0..k).map(move |cc| (r, cc)))
                .map(|(r, cc)| mask[(r, cc)] * c[(r, cc)].powi(2))
                .sum::<f64>();
            op += (&c * &p - &q * &c).squared_norm_l2();
        }
        let n = n as f64;
        // Monte Carlo: a few per cent. The descriptor expectation over rows 1.. of C A_j is
        // not exactly ‖A_j[1..]‖² (C mixes the constant row in), so compare loosely.
        assert!(((desc / n) / p_eff / s.descriptors - 1.0).abs() < 0.2);
        assert!(
            ((lap / n) / s.mask - 1.0).abs() < 0.03,
            "{} vs {}",
            lap / n,
            s.mask
        );
        assert!(((op / n) / p_eff / s.commutativity - 1.0).abs() < 0.03);
    }

    #[test]
    fn the_resolvent_mask_is_bounded_and_vanishes_on_equal_eigenvalues() {
        let l: Vec<f64> = (0..40).map(|t| (t * t) as f64).collect();
        let m = laplacian_mask(&l, &l, LaplacianMask::Resolvent, 0.5);
        for r in 0..40 {
            assert_eq!(m[(r, r)], 0.0);
            for c in 0..40 {
                assert!(m[(r, c)] <= 2.0 && m[(r, c)] >= 0.0);
            }
        }
        assert!(m[(0, 39)] > m[(0, 20)] && m[(0, 20)] > m[(0, 1)]);
        let s = laplacian_mask(&l, &l, LaplacianMask::Squared, 0.5);
        assert_eq!(s[(0, 39)], (39.0f64 * 39.0).powi(2));
    }
}
