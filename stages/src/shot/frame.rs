//! The SHOT local reference frame (Tombari, Salti & Di Stefano 2010, §4): a repeatable,
//! unique orthonormal frame at a surface point, from the neighbours within the support radius.
//!
//! * Covariance `M = Σ w_i d_i d_iᵀ / Σ w_i` of the offsets `d_i = q_i − p` (relative to the
//!   point itself, not to the centroid, as in the paper), weighted `w_i = R − ‖d_i‖` so that far
//!   neighbours, which enter and leave the support under small deformations, count little.
//! * x = eigenvector of the largest eigenvalue, z = of the smallest, y = z × x.
//! * Sign disambiguation: x and z each point towards the majority of the offsets
//!   (`d_i · axis ≥ 0` counts for +). On an exact tie, the vote is repeated among the (up to) 5
//!   neighbours around the median distance with `d_i · axis > 0`, keeping the sign only on a
//!   strict majority there — the authors' and PCL's rule.
//!
//! The neighbours are passed sorted by distance (then by position) so the median rule does not
//! depend on vertex order.

use super::eigen3::{sym_eigen3, SymEigen3};
use crate::mesh::{cross, dot};

/// A neighbour of the centre point: its offset `q − p` and distance `‖q − p‖ > 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Offset {
    pub delta: [f64; 3],
    pub distance: f64,
}

/// A local reference frame with the evidence of how well it is determined.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalFrame {
    /// Axes (orthonormal, right-handed: y = z × x).
    pub x: [f64; 3],
    pub y: [f64; 3],
    pub z: [f64; 3],
    /// Eigenvalues of the weighted covariance, descending (x ↔ 0, z ↔ 2).
    pub eigenvalues: [f64; 3],
    /// `2·#(d·axis ≥ 0) − N` for x and z before any flip: 0 is a tie.
    pub x_vote: i64,
    pub z_vote: i64,
    /// Whether the sign of x (of z) could flip under a rounding change of the input (a rigid
    /// motion): some projection `|d·axis| ≤ FRAGILE · R` could change the vote's outcome, or
    /// the vote is tied and the median rule's window could change (a projection in it on the
    /// fence, or a distance tie at its edges).
    pub x_fragile: bool,
    pub z_fragile: bool,
}

/// Relative size (to the support radius) under which a projection is "on the fence".
pub const FRAGILE: f64 = 1e-10;

impl LocalFrame {
    /// Whether a rigid motion of the input (rounding at the 1e-16 level) could change this frame
    /// by more than rounding: an eigenvalue gap is below `gap_tol` relative to the largest
    /// eigenvalue (the axes are then ill-conditioned), or a sign decision is fragile.
    pub fn is_ambiguous(&self, gap_tol: f64) -> bool {
        let [l1, l2, l3] = self.eigenvalues;
        let gap = (l1 - l2).min(l2 - l3);
        gap <= gap_tol * l1.abs() || self.x_fragile || self.z_fragile
    }
}

/// The frame at a point whose neighbours (excluding the point itself) are `offsets`, sorted by
/// distance, within support radius `radius`. `None` if the weights sum to zero (every
/// neighbour exactly on the support sphere) or there are no neighbours.
pub fn local_frame(offsets: &[Offset], radius: f64) -> Option<LocalFrame> {
    let mut cov = [[0.0f64; 3]; 3];
    let mut weight_sum = 0.0;
    for o in offsets {
        let w = radius - o.distance;
        weight_sum += w;
        for (r, row) in cov.iter_mut().enumerate() {
            for (c, entry) in row.iter_mut().enumerate().skip(r) {
                *entry += w * o.delta[r] * o.delta[c];
            }
        }
    }
    if offsets.is_empty() || weight_sum <= 0.0 {
        return None;
    }
    for row in cov.iter_mut() {
        for entry in row.iter_mut() {
            *entry /= weight_sum;
        }
    }
    let SymEigen3 { values, vectors } = sym_eigen3(cov);
    let fence = FRAGILE * radius;
    let (x, x_vote, x_fragile) = disambiguate(vectors[0], offsets, fence);
    let (z, z_vote, z_fragile) = disambiguate(vectors[2], offsets, fence);
    Some(LocalFrame {
        x,
        y: cross(z, x),
        z,
        eigenvalues: values,
        x_vote,
        z_vote,
        x_fragile,
        z_fragile,
    })
}

/// Orients `axis` towards the majority of the offsets; returns it with the raw vote and
/// whether the decision is fragile (see [`LocalFrame::x_fragile`]).
fn disambiguate(axis: [f64; 3], offsets: &[Offset], fence: f64) -> ([f64; 3], i64, bool) {
    let n = offsets.len();
    let mut plus = 0i64;
    let mut on_fence = 0i64;
    for o in offsets {
        let p = dot(o.delta, axis);
        plus += (p >= 0.0) as i64;
        on_fence += (p.abs() <= fence) as i64;
    }
    let vote = 2 * plus - n as i64;
    let (flip, fragile) = if vote == 0 {
        // Median rule: the neighbours at sorted positions mid−2..=mid+2 (clipped to the list).
        let mid = n / 2;
        let (lo, hi) = (mid.saturating_sub(2), (mid + 2).min(n - 1));
        let window = &offsets[lo..=hi];
        let positive = window.iter().filter(|o| dot(o.delta, axis) > 0.0).count();
        let edge_tie = (lo > 0 && offsets[lo].distance - offsets[lo - 1].distance <= fence)
            || (hi + 1 < n && offsets[hi + 1].distance - offsets[hi].distance <= fence);
        let fragile = edge_tie || window.iter().any(|o| dot(o.delta, axis).abs() <= fence);
        (positive < window.len() / 2 + 1, fragile)
    } else {
        // Flipping every on-the-fence vote moves `vote` by at most 2·on_fence.
        (vote < 0, vote.abs() <= 2 * on_fence)
    };
    let oriented = if flip { axis.map(|c| -c) } else { axis };
    (oriented, vote, fragile)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::norm;

    fn offsets(points: &[[f64; 3]]) -> Vec<Offset> {
        let mut v: Vec<Offset> = points
            .iter()
            .map(|&d| Offset {
                delta: d,
                distance: norm(d),
            })
            .collect();
        v.sort_by(|a, b| a.distance.total_cmp(&b.distance));
        v
    }

    /// An elongated patch in the plane z = 0.1 x² with more points on the +x side: x must be
    /// ±e_x and point towards +x (the majority); z must be ±e_z.
    #[test]
    fn frame_of_an_elongated_patch() {
        let mut pts = Vec::new();
        for i in -6i32..=9 {
            for j in -2i32..=2 {
                if i == 0 && j == 0 {
                    continue;
                }
                let (x, y) = (i as f64 * 0.1, j as f64 * 0.1);
                pts.push([x, y, 0.1 * x * x + 0.3 * y * y]);
            }
        }
        let f = local_frame(&offsets(&pts), 1.5).unwrap();
        assert!((f.x[0] - 1.0).abs() < 0.05, "{:?}", f.x);
        assert!(f.z[2].abs() > 0.99, "{:?}", f.z);
        // The patch curves upward (z = 0.1x² + 0.3y² ≥ 0): the majority has d·e_z ≥ 0.
        assert!(f.z[2] > 0.0);
        assert!(
            (norm(f.y) - 1.0).abs() < 1e-12
                && dot(f.x, f.y).abs() < 1e-12
                && dot(f.y, f.z).abs() < 1e-12
        );
        assert_eq!(
            cross(f.x, f.y).map(|c| (c * 1e9).round()),
            f.z.map(|c| (c * 1e9).round())
        );
        assert!(!f.is_ambiguous(1e-6));
    }

    /// A symmetric cross in the plane: ties everywhere, the tangent eigenvalues equal, and the
    /// frame must say it is ambiguous.
    #[test]
    fn symmetric_patch_is_flagged() {
        let pts = [
            [0.1, 0.0, 0.0],
            [-0.1, 0.0, 0.0],
            [0.0, 0.1, 0.0],
            [0.0, -0.1, 0.0],
        ];
        let f = local_frame(&offsets(&pts), 1.0).unwrap();
        assert!(f.is_ambiguous(1e-6));
        assert_eq!(f.z_vote, 4); // every projection on the normal is 0 (counted as ≥ 0)
        assert!(f.z_fragile);
    }

    #[test]
    fn no_weight_no_frame() {
        let on_sphere = offsets(&[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        assert!(local_frame(&on_sphere, 1.0).is_none());
        assert!(local_frame(&[], 1.0).is_none());
    }
}
