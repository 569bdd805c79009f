//! Loops written over 16 independent lanes so that they compile to vector instructions: the
//! f64 sums of the error bounds and drifts (whose order of summation changes no answer, unlike
//! `brute::squared_distance`'s), and the lane masks of the candidate filters over f32 rows.

use super::KnnScalar;

/// `Σ term(a_k, b_k)` in f64 over 16 lanes, so that it vectorises: for the error bounds and
/// drifts, which need their sums to a relative `(d + 2) 2⁻⁵³`, far inside their margins
/// (unlike [`squared_distance`], whose order of summation defines the answer).
#[inline(always)]
fn lane_sum<S: KnnScalar>(a: &[S], b: &[S], term: impl Fn(S, S) -> f64) -> f64 {
    const W: usize = 16;
    let mut acc = [0.0f64; W];
    let (ca, cb) = (a.chunks_exact(W), b.chunks_exact(W));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..W {
            acc[l] += term(x[l], y[l]);
        }
    }
    for (l, (&x, &y)) in ra.iter().zip(rb).enumerate() {
        acc[l] += term(x, y);
    }
    acc.iter().sum()
}

/// `Σ (a_k − b_k)²` in f64 (entries promoted), by [`lane_sum`].
pub(super) fn lane_squared_difference<S: KnnScalar>(a: &[S], b: &[S]) -> f64 {
    lane_sum(a, b, |x, y| {
        (x.to_f64() - y.to_f64()) * (x.to_f64() - y.to_f64())
    })
}

/// `‖a‖` for the error bounds, by [`lane_sum`].
pub(super) fn norm<S: KnnScalar>(a: &[S]) -> f64 {
    lane_sum(a, a, |x, _| x.to_f64() * x.to_f64()).sqrt()
}

/// Lanes of the filters over f32 rows (the GEMM's candidate filter, the repeated search's
/// bound test): 16 compares per chunk into one mask, then only the set bits are visited.
pub(crate) const LANES: usize = 16;

/// Bit `l` set where `test(l)`, for `l < LANES` (written as a loop over lanes so that it
/// compiles to one vector compare).
#[inline(always)]
pub(crate) fn lane_mask(test: impl Fn(usize) -> bool) -> u32 {
    let mut mask = 0u32;
    for l in 0..LANES {
        mask |= (test(l) as u32) << l;
    }
    mask
}

/// `base + l` for each set bit `l` of `mask`, in increasing order.
#[inline(always)]
pub(crate) fn set_lanes(base: usize, mut mask: u32) -> impl Iterator<Item = usize> {
    std::iter::from_fn(move || {
        (mask != 0).then(|| {
            let l = mask.trailing_zeros() as usize;
            mask &= mask - 1;
            base + l
        })
    })
}
