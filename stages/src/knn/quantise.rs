//! Lower bounds rounded *down* for the repeated search's table (`moving.rs`): from f32 scores
//! to bounds on distances, to bf16 bits ([`Bound`]) for half the memory, and f64 values to f32.
//! Every rounding here only lowers a bound, so the pruning stays certified.

/// One query's lower bounds from its f32 scores: the exact squared distance is at least
/// `‖q‖² + score − half`, so `sqrt` of that (rounded down) bounds the distance; stored plus
/// the target's drift so far (`drift_down`: rounded down to f32, which only lowers a bound).
///
/// In f32 so that it vectorises (25 M entries per full search). The f32 sum `base + score`
/// and the conversion of `base` each err by at most `u₃₂ (‖q‖ + max ‖t‖)²`, less than
/// `half / 16` (`half ≥ 4 (d + 4) u₃₂ (‖q‖ + max ‖t‖)²`), so subtracting `3·half` instead of
/// the certificate's `half` (which already carries a factor 2 of margin) covers them; the
/// square root and the final add round by half an ulp each, which the factor `1 − 1e-6` covers.
pub(super) fn write_bounds(
    row: &mut [Bound],
    col: &[f32],
    t_sq: &[f32],
    q_sq: f64,
    half: f64,
    drift_down: &[f32],
) {
    // ‖q‖² was summed in f64 from f32 squares: a relative 1e-9 covers its rounding.
    let base = round_down_f32(q_sq * (1.0 - 1e-9) - 3.0 * half);
    const SHRINK: f32 = 1.0 - 1e-6;
    for (((out, &ts), &g), &s) in row.iter_mut().zip(t_sq).zip(col).zip(drift_down) {
        let lower = (base + (ts - 2.0 * g)).max(0.0).sqrt();
        *out = bound_down((lower + s) * SHRINK);
    }
}

/// A stored lower bound: the bf16 bits of a non-negative f32, rounded *down* (truncated), so
/// that the repeated search's m × n table and its scan take half the bytes of f32 (the scan
/// is bound by memory; a bound lower by at most 2⁻⁸ relative lets a few more candidates
/// through).
pub(crate) type Bound = u16;

/// `x ≥ 0` rounded down to a [`Bound`].
#[inline(always)]
pub(crate) fn bound_down(x: f32) -> Bound {
    (x.max(0.0).to_bits() >> 16) as Bound
}

/// The value of a stored bound.
#[inline(always)]
pub(crate) fn bound_value(b: Bound) -> f32 {
    f32::from_bits((b as u32) << 16)
}

/// The largest f32 not above `x`.
fn round_down_f32(x: f64) -> f32 {
    let f = x as f32;
    if f as f64 > x {
        f.next_down()
    } else {
        f
    }
}

/// `x` rounded down to f32 with room for the f64 rounding before it (the bounds only ever
/// need to be smaller than the truth).
pub(crate) fn store_down(x: f64) -> f32 {
    (x * (1.0 - 1e-6)) as f32
}
