//! The SHOT signature: histograms of normal orientations over a spherical grid in the local
//! reference frame, with the binning and interpolation conventions of the authors' code (as
//! ported to PCL's `SHOTEstimation`), so that descriptors are comparable with the reference.
//!
//! # Layout
//!
//! 32 volumes (8 azimuth × 2 radial × 2 elevation); volume `v = 4·a + 2·r + e` with
//! * `a` the azimuth sector of `atan2(y, x)`: sector `a` spans `[−π + aπ/4, −π + (a+1)π/4)`,
//!   its centre at `−7π/8 + aπ/4`;
//! * `r = 1` beyond half the support radius (shells `[0, R/2]`, `(R/2, R]`);
//! * `e = 1` in the upper half-space `z > 0` of the frame.
//!
//! Each volume holds `nbins + 1` cosine slots (11 for the standard 10 bins: 32 · 11 = 352
//! values). The neighbour's cosine `cos θ = n_q · z` maps to `b = (1 + cos θ)·nbins/2 ∈ [0, nbins]`,
//! its slot is `round(b)` (so the slot centres are the integers 0..=nbins).
//!
//! # Interpolation ("quadrilinear")
//!
//! As in the authors' code, each of the four coordinates splits *its own* unit of weight
//! between the neighbour's bin and the adjacent bin along that coordinate, linearly in the
//! distance to the bin centres; the neighbour's own slot receives the four "own" parts (total
//! weight per neighbour: 4). Along the radius, elevation and azimuth the adjacent bin is taken
//! at the neighbour's cosine slot. Azimuth wraps around the circle (no azimuth vote when
//! x = y = 0). Radius and elevation do not wrap: beyond the innermost or outermost bin centre
//! (radius < R/4 or > 3R/4, inclination < π/4 or > 3π/4) the neighbour's own part is
//! `1 − (its distance to that centre in bin widths)` and the rest is dropped, so such a
//! neighbour weighs less than 4 in total (as in the authors' code).
//!
//! Along the cosine, the authors' code finds the adjacent slot *modulo nbins* (slot nbins−1's
//! upper neighbour is slot 0, not slot nbins): `wrap_cosine_bins = true` reproduces that;
//! `false` interpolates between the true neighbours `round(b) ± 1`.

use super::frame::LocalFrame;
use crate::mesh::dot;
use std::f64::consts::PI;

/// Number of spatial volumes.
pub const VOLUMES: usize = 32;

/// One neighbour as seen from the centre point: offset, distance and unit normal.
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    pub delta: [f64; 3],
    pub distance: f64,
    pub normal: [f64; 3],
}

/// Adds the neighbours' votes into `hist` (length `VOLUMES · (nbins + 1)`, zeroed by the caller).
pub fn accumulate(
    hist: &mut [f64],
    frame: &LocalFrame,
    samples: &[Sample],
    radius: f64,
    nbins: usize,
    wrap: bool,
) {
    let stride = nbins + 1;
    debug_assert_eq!(hist.len(), VOLUMES * stride);
    let (r14, r12, r34) = (radius / 4.0, radius / 2.0, 3.0 * radius / 4.0);
    for s in samples {
        // The cosine between the neighbour's normal and the frame's z axis.
        let cos = dot(s.normal, frame.z).clamp(-1.0, 1.0);
        let b = (1.0 + cos) * nbins as f64 / 2.0;
        let step = (b + 0.5).floor().min(nbins as f64) as usize;
        let frac = b - step as f64;

        let x = dot(s.delta, frame.x);
        let y = dot(s.delta, frame.y);
        let z = dot(s.delta, frame.z);
        let d = s.distance;

        let a = azimuth_sector(x, y);
        let r = (d > r12) as usize;
        let e = (z > 0.0) as usize;
        let v = 4 * a + 2 * r + e;
        let slot = |volume: usize, bin: usize| volume * stride + bin;

        // Cosine.
        let mut own = 1.0 - frac.abs();
        if frac > 0.0 {
            let up = if wrap { (step + 1) % nbins } else { step + 1 };
            hist[slot(v, up)] += frac;
        } else if frac < 0.0 {
            let down = if wrap {
                (step + nbins - 1) % nbins
            } else {
                step - 1
            };
            hist[slot(v, down)] -= frac;
        }

        // Radius: shell centres at R/4 and 3R/4.
        if r == 1 {
            let t = (d - r34) / r12;
            if d > r34 {
                own += 1.0 - t;
            } else {
                own += 1.0 + t;
                hist[slot(v - 2, step)] -= t;
            }
        } else {
            let t = (d - r14) / r12;
            if d < r14 {
                own += 1.0 + t;
            } else {
                own += 1.0 - t;
                hist[slot(v + 2, step)] += t;
            }
        }

        // Elevation: hemisphere centres at inclinations π/4 (upper) and 3π/4 (lower).
        let inclination = (z / d).clamp(-1.0, 1.0).acos();
        if e == 0 {
            let t = (inclination - 3.0 * PI / 4.0) / (PI / 2.0);
            if inclination > 3.0 * PI / 4.0 {
                own += 1.0 - t;
            } else {
                own += 1.0 + t;
                hist[slot(v + 1, step)] -= t;
            }
        } else {
            let t = (inclination - PI / 4.0) / (PI / 2.0);
            if inclination < PI / 4.0 {
                own += 1.0 + t;
            } else {
                own += 1.0 - t;
                hist[slot(v - 1, step)] += t;
            }
        }

        // Azimuth: sector centres at −7π/8 + aπ/4, wrapping around.
        if x != 0.0 || y != 0.0 {
            let az = azimuth(x, y);
            let t = ((az - (-7.0 * PI / 8.0 + a as f64 * PI / 4.0)) / (PI / 4.0)).clamp(-0.5, 0.5);
            if t > 0.0 {
                own += 1.0 - t;
                hist[slot((v + 4) % VOLUMES, step)] += t;
            } else {
                own += 1.0 + t;
                hist[slot((v + VOLUMES - 4) % VOLUMES, step)] -= t;
            }
        }

        hist[slot(v, step)] += own;
    }
}

/// `atan2(y, x)` in `(−π, π]`, with `y = −0` read as `+0` (so the negative x axis is `π`).
fn azimuth(x: f64, y: f64) -> f64 {
    if y == 0.0 {
        if x < 0.0 {
            PI
        } else {
            0.0
        }
    } else {
        y.atan2(x)
    }
}

/// The azimuth sector 0..8 of the direction (x, y); sector 7 includes the angle π.
fn azimuth_sector(x: f64, y: f64) -> usize {
    if x == 0.0 && y == 0.0 {
        return 0;
    }
    (((azimuth(x, y) + PI) / (PI / 4.0)).floor() as usize).min(7)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> LocalFrame {
        LocalFrame {
            x: [1.0, 0.0, 0.0],
            y: [0.0, 1.0, 0.0],
            z: [0.0, 0.0, 1.0],
            eigenvalues: [3.0, 2.0, 1.0],
            x_vote: 1,
            z_vote: 1,
            x_fragile: false,
            z_fragile: false,
        }
    }

    #[test]
    fn sectors_follow_the_angle() {
        assert_eq!(azimuth_sector(1.0, 0.0), 4); // angle 0 starts sector 4 ([0, π/4))
        assert_eq!(azimuth_sector(1.0, 1e-9), 4);
        assert_eq!(azimuth_sector(1.0, -1e-9), 3);
        assert_eq!(azimuth_sector(-1.0, 0.0), 7);
        assert_eq!(azimuth_sector(-1.0, -0.0), 7);
        assert_eq!(azimuth_sector(-1.0, -1e-9), 0);
        assert_eq!(azimuth_sector(0.0, 1.0), 6);
        assert_eq!(azimuth_sector(0.0, -1.0), 2);
    }

    /// A single neighbour exactly at a bin centre in every coordinate gives all its weight (4)
    /// to one slot: radius 3R/4, inclination 3π/4 ... is not reachable with azimuth at a centre
    /// and elevation at a centre simultaneously unless placed explicitly, so place it.
    #[test]
    fn neighbour_at_every_centre_votes_once() {
        let radius = 1.0;
        let d = 0.75; // outer shell centre
        let (inc, az) = (PI / 4.0, -7.0 * PI / 8.0 + 5.0 * PI / 4.0); // upper, sector 5's centre
        let delta = [
            d * inc.sin() * az.cos(),
            d * inc.sin() * az.sin(),
            d * inc.cos(),
        ];
        // cos θ = 0.6 → b = 8 exactly, a slot centre.
        let normal = [0.8, 0.0, 0.6];
        let sample = Sample {
            delta,
            distance: d,
            normal,
        };
        let mut h = vec![0.0; VOLUMES * 11];
        accumulate(&mut h, &frame(), &[sample], radius, 10, true);
        let v = 4 * 5 + 2 + 1;
        assert!((h[v * 11 + 8] - 4.0).abs() < 1e-12, "{}", h[v * 11 + 8]);
        assert!((h.iter().sum::<f64>() - 4.0).abs() < 1e-12);
    }

    /// Neighbours inside the interior of the radial and elevation ranges conserve their weight
    /// (4, or 3 when x = y = 0); beyond the extreme bin centres they weigh less.
    #[test]
    fn weight_is_conserved_inside_and_decays_outside() {
        let mut h = vec![0.0; VOLUMES * 11];
        let mut total = 0.0;
        for k in 0..500 {
            let t = k as f64 * 0.731;
            let d = 0.25 + 0.5 * (0.5 + 0.5 * (3.1 * t).sin());
            let inc = PI / 4.0 + PI / 2.0 * (0.5 + 0.5 * (1.3 * t).sin());
            let delta = [
                d * inc.sin() * t.cos(),
                d * inc.sin() * t.sin(),
                d * inc.cos(),
            ];
            let c = (2.3 * t).cos();
            let normal = [(1.0 - c * c).sqrt(), 0.0, c];
            accumulate(
                &mut h,
                &frame(),
                &[Sample {
                    delta,
                    distance: d,
                    normal,
                }],
                1.0,
                10,
                k % 2 == 0,
            );
            total += 4.0;
        }
        let sum = h.iter().sum::<f64>();
        assert!((sum - total).abs() < 1e-9, "total {sum} != {total}");
        assert!(h.iter().all(|&x| x >= 0.0));
        // On the z axis at radius 0.3: no azimuth vote, inclination 0 (a quarter bin beyond
        // the upper centre π/4 in units of π/2: weight 1 − 0.5), radius interior.
        let mut h = vec![0.0; VOLUMES * 11];
        let on_axis = Sample {
            delta: [0.0, 0.0, 0.3],
            distance: 0.3,
            normal: [0.0, 0.0, 1.0],
        };
        accumulate(&mut h, &frame(), &[on_axis], 1.0, 10, true);
        assert!(
            (h.iter().sum::<f64>() - 2.5).abs() < 1e-12,
            "{}",
            h.iter().sum::<f64>()
        );
        // At radius 0.1 (0.3 bin widths inside R/4): radial part 0.7.
        let mut h = vec![0.0; VOLUMES * 11];
        let inner = Sample {
            delta: [0.0, 0.0, 0.1],
            distance: 0.1,
            normal: [0.0, 0.0, 1.0],
        };
        accumulate(&mut h, &frame(), &[inner], 1.0, 10, true);
        assert!(
            (h.iter().sum::<f64>() - 2.2).abs() < 1e-12,
            "{}",
            h.iter().sum::<f64>()
        );
    }

    /// The cosine wrap: b = 9.3 puts 0.3 into slot 0 (reference) or slot 10 (linear).
    #[test]
    fn cosine_wrap_convention() {
        let c: f64 = 9.3 / 5.0 - 1.0;
        let normal = [(1.0 - c * c).sqrt(), 0.0, c];
        let s = Sample {
            delta: [0.0, 0.0, 0.1],
            distance: 0.1,
            normal,
        };
        for (wrap, slot) in [(true, 0), (false, 10)] {
            let mut h = vec![0.0; VOLUMES * 11];
            accumulate(&mut h, &frame(), &[s], 1.0, 10, wrap);
            // Upper hemisphere, inner shell, sector 0 (x = y = 0): volume 1.
            assert!(
                (h[11 + slot] - 0.3).abs() < 1e-9,
                "wrap {wrap}: {:?}",
                &h[11..22]
            );
        }
    }
}
