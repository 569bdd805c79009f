//! The exact nearest of a few candidate targets, screened in the data's own precision.
//!
//! The naive loop's distance (`knn::brute::squared_distance`: f64, index order) is one serial chain
//! of additions per target, which the exact re-checks of both searches paid for every
//! candidate (20–40 per query in Algorithm 1's repeated searches, 500 coordinates each).
//! Here every candidate first gets a *screening* value `v`: the same sum in the scalar's own
//! precision over 32 independent lanes, which vectorises. Its error is relative (every term
//! is a square), so `v` brackets the naive loop's value:
//!
//! * each term `fl(fl(a − b)²)` (a rounded difference, then a rounded product) is within
//!   `(1 + u)³ − 1 ≈ 3u` of `(a − b)²` (relative), and a sum of `d` non-negative terms in any
//!   order within `γ_{d−1} = (d − 1)u / (1 − (d − 1)u)` of their exact sum, so `v` is within
//!   `(d + 2)u` (relative, first order) of the real `Σ (a − b)²`, up to an absolute
//!   `(2d + 2) · 2⁻¹⁴⁹` for gradual underflow (f32; far less for f64);
//! * the naive f64 loop is within `(d + 1) · 2⁻⁵³` of the same real sum;
//! * [`Screen`] widens both by a factor 2: `ρ = 2 (d + 4) u + 4 (d + 4) 2⁻⁵³`, and the
//!   absolute term to `(2d + 2) · 2⁻¹⁴⁰`.
//!
//! Only candidates whose lower end `(v − abs)(1 − ρ)` is at most the smallest upper end
//! `(v + abs)(1 + ρ)` can be the naive loop's winner; those few (typically one) get the naive
//! loop's distance, in index order, first strict minimum. So the answer is the naive loop's,
//! bit for bit, and the lower ends are lower bounds on the real squared distances (the
//! repeated search refreshes its bounds with them). A non-finite `v` (overflow) keeps its
//! candidate with no bound.

use super::brute::squared_distance;
use super::{KnnScalar, Neighbor, RowMajor};

/// Screening constants for one dimension.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Screen {
    rho: f64,
    abs: f64,
}

impl Screen {
    pub(crate) fn new<S: KnnScalar>(d: usize) -> Self {
        let d = d as f64;
        Screen {
            rho: 2.0 * (d + 4.0) * S::UNIT + 4.0 * (d + 4.0) * f64::EPSILON / 2.0,
            abs: (2.0 * d + 2.0) * 2f64.powi(-140),
        }
    }

    fn lower(&self, v: f64) -> f64 {
        if v.is_finite() {
            ((v - self.abs) * (1.0 - self.rho)).max(0.0)
        } else {
            0.0
        }
    }

    fn upper(&self, v: f64) -> f64 {
        if v.is_finite() {
            (v + self.abs) * (1.0 + self.rho)
        } else {
            f64::INFINITY
        }
    }

    /// An upper bound on the naive loop's squared distance from `q` to `t` (from the
    /// screening value, without the naive loop's serial sum).
    pub(crate) fn upper_distance<S: KnnScalar>(&self, q: &[S], t: &[S]) -> f64 {
        self.upper(S::lane_squared_distance(q, t))
    }

    /// The naive loop's nearest of the rows `cand` of `t` to `q` (its index into `t`'s rows
    /// and naive distance), `None` if `cand` is empty; `lower` gets, per candidate in order,
    /// a lower bound on the real squared distance. `keep` is scratch.
    pub(crate) fn nearest<S: KnnScalar>(
        &self,
        q: &[S],
        t: &RowMajor<S>,
        cand: &[u32],
        lower: &mut Vec<f64>,
        keep: &mut Vec<u32>,
    ) -> Option<Neighbor> {
        lower.clear();
        let mut best_upper = f64::INFINITY;
        for &y in cand {
            let v = S::lane_squared_distance(q, t.row(y as usize));
            lower.push(self.lower(v));
            best_upper = best_upper.min(self.upper(v));
        }
        keep.clear();
        keep.extend(
            cand.iter()
                .zip(lower.iter())
                .filter(|(_, &low)| low <= best_upper)
                .map(|(&y, _)| y),
        );
        let mut winner: Option<Neighbor> = None;
        for &y in keep.iter() {
            let d2 = squared_distance(q, t.row(y as usize));
            if winner.is_none_or(|w| d2 < w.squared_distance) {
                winner = Some(Neighbor {
                    index: y,
                    squared_distance: d2,
                });
            }
        }
        winner
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::SplitMix64;

    /// The screened winner is the naive loop's over the same candidates, also among exact
    /// duplicates and near-ties the screening cannot separate, and the lower ends are below
    /// the naive values.
    #[test]
    fn screening_keeps_the_naive_winner() {
        let mut rng = SplitMix64::new(9);
        let d = 300;
        let base: Vec<f32> = (0..d).map(|_| (rng.uniform() - 0.5) as f32).collect();
        // Rows: the base point moved by a tiny amount in one coordinate (1e-7 relative: below
        // the screening's resolution), exact duplicates, and far points.
        let mut rows: Vec<Vec<f32>> = Vec::new();
        for i in 0..40 {
            let mut r = base.clone();
            r[i % d] += (i / 4) as f32 * 1e-7;
            rows.push(r);
        }
        for _ in 0..20 {
            rows.push((0..d).map(|_| (rng.uniform() - 0.5) as f32).collect());
        }
        let flat: Vec<f32> = rows.concat();
        let t = RowMajor::from_rows(
            faer::MatRef::from_row_major_slice(&flat, rows.len(), d),
            &(0..rows.len() as u32).collect::<Vec<_>>(),
        );
        let q: Vec<f32> = base.iter().map(|&x| x + 0.01).collect();
        let screen = Screen::new::<f32>(d);
        let (mut lower, mut keep) = (Vec::new(), Vec::new());
        for take in [1usize, 7, 33, 60] {
            let cand: Vec<u32> = (0..take as u32).collect();
            let got = screen
                .nearest(&q, &t, &cand, &mut lower, &mut keep)
                .unwrap();
            let mut naive: Option<Neighbor> = None;
            for &y in &cand {
                let d2 = squared_distance(&q, t.row(y as usize));
                if naive.is_none_or(|w| d2 < w.squared_distance) {
                    naive = Some(Neighbor {
                        index: y,
                        squared_distance: d2,
                    });
                }
                let low = lower[cand.iter().position(|&c| c == y).unwrap()];
                assert!(low <= d2, "lower end {low} above {d2}");
            }
            assert_eq!(Some(got), naive, "{take} candidates");
            if take >= 33 {
                assert!(keep.len() > 1, "the near-ties must reach the naive loop");
            }
        }
        assert!(screen.nearest(&q, &t, &[], &mut lower, &mut keep).is_none());
    }
}
