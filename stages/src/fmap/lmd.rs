//! Local mapping distortion (paper Eq. 2, with the indexing done right).
//!
//! `D(x_k) = Σ_m a_i(m) |d_i(m, k) − d_j(T(m), T(k))| / (ρ_k Σ_m a_i(m))`.
//!
//! The reference code compares `d_i(m, k)` with `d_j(m, T(k))`: on collections whose vertex
//! order is the ground truth (FAUST, SCAPE, TOSCA originals) that reads the answer off the
//! indices. Here the target distance is always taken between the *images* `T(m)` and `T(k)`,
//! so the result depends on the map only, and is invariant to shuffling either mesh.

use super::FmapError;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// A dense symmetric geodesic distance matrix, f32 row-major n × n (a view: it may be a
/// memory map of a cache blob).
#[derive(Debug, Clone, Copy)]
pub struct DistanceMatrix<'a> {
    n: usize,
    data: &'a [f32],
}

impl<'a> DistanceMatrix<'a> {
    pub fn new(n: usize, data: &'a [f32]) -> Result<Self, FmapError> {
        if data.len() != n * n {
            return Err(FmapError::DistanceMatrix { n, got: data.len() });
        }
        Ok(DistanceMatrix { n, data })
    }

    pub fn n(&self) -> usize {
        self.n
    }

    pub fn row(&self, i: usize) -> &'a [f32] {
        &self.data[i * self.n..(i + 1) * self.n]
    }

    pub fn get(&self, i: usize, j: usize) -> f32 {
        self.data[i * self.n + j]
    }

    /// The largest finite entry.
    pub fn diameter(&self) -> f64 {
        self.data
            .iter()
            .copied()
            .filter(|d| d.is_finite())
            .fold(0.0f32, f32::max) as f64
    }
}

/// Which neighbourhood the distortion is averaged over.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum LmdVariant {
    /// The whole shape, normalised by the eccentricity `ρ_k = max_m d_i(m, k)` (the reference
    /// code's choice; the default thresholds ε = 0.12, 0.10 were tuned for it).
    #[default]
    Whole,
    /// The geodesic ball of radius γ = `radius` × (source diameter), normalised by γ (the paper's Eq. 2).
    Ball { radius: f64 },
}

/// `√(area_i / area_j)` from the two shapes' vertex areas: the factor that brings lengths on
/// the target to the source's scale (and, since the eigenfunctions are A-orthonormal and so
/// scale as `1/√area`, the norm a functional map between them has). 1 for shapes of one area.
pub fn area_scale(source_mass: &[f64], target_mass: &[f64]) -> f64 {
    let (a, b) = (
        source_mass.iter().sum::<f64>(),
        target_mass.iter().sum::<f64>(),
    );
    if a > 0.0 && b > 0.0 && a.is_finite() && b.is_finite() {
        (a / b).sqrt()
    } else {
        1.0
    }
}

/// The distortion of `map` (source → target) at every source vertex, with the target's
/// distances multiplied by `target_scale` ([`area_scale`]) first: a uniformly scaled copy of
/// the source then has zero distortion, as an isometric one does. Without it, two poses
/// normalised to one height (FAUST_r: arms up against arms down, 19 % apart in area) differ
/// in every distance by the scale alone, which uses up a third of the landmark threshold ε.
pub fn local_mapping_distortion(
    source: DistanceMatrix,
    target: DistanceMatrix,
    source_area: &[f64],
    map: &[u32],
    variant: LmdVariant,
    target_scale: f64,
) -> Result<Vec<f64>, FmapError> {
    super::convert::check_map(map, source.n(), target.n())?;
    if !(target_scale > 0.0 && target_scale.is_finite()) {
        return Err(FmapError::Parameter {
            name: "lmd target scale",
            value: target_scale.to_string(),
            expected: "a positive finite factor (the square root of the two shapes' area ratio)",
        });
    }
    let gamma = match variant {
        LmdVariant::Whole => None,
        LmdVariant::Ball { radius } if radius > 0.0 && radius.is_finite() => {
            Some(radius * source.diameter())
        }
        LmdVariant::Ball { radius } => {
            return Err(FmapError::Parameter {
                name: "lmd.radius",
                value: radius.to_string(),
                expected: "a positive fraction of the source's geodesic diameter, e.g. 0.1",
            })
        }
    };
    // Two source vertices at a time: each one's sums still run over m in order (the same
    // bits as one vertex at a time), but two independent chains hide the adds' latency and
    // share the loads of `map[m]` and the area. The time goes to the gathers from the target
    // rows `dj[map[m]]`: two rows of 5000 f32 stay in L1, eight do not (measured on FAUST_r:
    // 2 lanes 0.09 s per edge, 4 lanes 0.10 s, 8 lanes 0.11 s, one at a time 0.13 s).
    let n = source.n();
    let mut out = vec![0.0; n];
    out.par_chunks_mut(LANES)
        .enumerate()
        .for_each(|(chunk, out)| {
            let lanes = Lanes {
                gamma,
                scale: target_scale,
                first: chunk * LANES,
            };
            distortion_of(source, target, source_area, map, lanes, out);
        });
    Ok(out)
}

/// Vertices distorted side by side by [`distortion_of`].
const LANES: usize = 2;

/// What [`distortion_of`] needs beyond the inputs: the ball radius (None: whole shape), the
/// target scale, and the first source vertex of the lanes.
#[derive(Clone, Copy)]
struct Lanes {
    gamma: Option<f64>,
    scale: f64,
    first: usize,
}

/// The distortion of `map` at the source vertices `first..first + out.len()` (at most
/// [`LANES`] of them) into `out`.
fn distortion_of(
    source: DistanceMatrix,
    target: DistanceMatrix,
    source_area: &[f64],
    map: &[u32],
    lanes: Lanes,
    out: &mut [f64],
) {
    let Lanes {
        gamma,
        scale,
        first,
    } = lanes;
    // Unused lanes repeat the first vertex (their results are dropped).
    let lane = |l: usize| first + l.min(out.len() - 1);
    let di: [&[f32]; LANES] = std::array::from_fn(|l| source.row(lane(l)));
    let dj: [&[f32]; LANES] = std::array::from_fn(|l| target.row(map[lane(l)] as usize));
    let radius = gamma.unwrap_or(f64::INFINITY);
    let (mut num, mut den, mut ecc) = ([0.0f64; LANES], [0.0f64; LANES], [0.0f64; LANES]);
    for m in 0..source.n() {
        let (tm, a) = (map[m] as usize, source_area[m]);
        for l in 0..LANES {
            let d = di[l][m] as f64;
            let e = dj[l][tm] as f64 * scale;
            // A pair outside the ball or with an infinite distance adds nothing: +0.0 to
            // sums that are ≥ +0, which leaves their bits as a skipped term would.
            let used = d.is_finite() && d <= radius && e.is_finite();
            num[l] += if used { a * (d - e).abs() } else { 0.0 };
            den[l] += if used { a } else { 0.0 };
            ecc[l] = if used && d > ecc[l] { d } else { ecc[l] };
        }
    }
    for (l, o) in out.iter_mut().enumerate() {
        let rho = gamma.unwrap_or(ecc[l]);
        *o = if den[l] > 0.0 && rho > 0.0 {
            num[l] / (rho * den[l])
        } else {
            f64::INFINITY
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line_distances(x: &[f64]) -> Vec<f32> {
        x.iter()
            .flat_map(|a| x.iter().map(move |b| (a - b).abs() as f32))
            .collect()
    }

    #[test]
    fn isometry_has_zero_distortion_and_swaps_do_not() {
        let xs: Vec<f64> = (0..20).map(|i| i as f64 * 0.5).collect();
        let d = line_distances(&xs);
        let dm = DistanceMatrix::new(20, &d).unwrap();
        let area = vec![1.0; 20];
        let identity: Vec<u32> = (0..20).collect();
        let lmd =
            local_mapping_distortion(dm, dm, &area, &identity, LmdVariant::Whole, 1.0).unwrap();
        assert!(lmd.iter().all(|&v| v == 0.0));
        // The reflection x -> L - x is an isometry too.
        let flip: Vec<u32> = (0..20).rev().collect();
        let lmd = local_mapping_distortion(dm, dm, &area, &flip, LmdVariant::Whole, 1.0).unwrap();
        assert!(lmd.iter().all(|&v| v < 1e-6));
        // Swapping two far vertices distorts exactly those two most.
        let mut bad = identity.clone();
        bad.swap(2, 17);
        let lmd = local_mapping_distortion(dm, dm, &area, &bad, LmdVariant::Whole, 1.0).unwrap();
        let worst = lmd.iter().cloned().fold(0.0, f64::max);
        assert!(lmd[2] == worst || lmd[17] == worst);
        assert!(lmd[10] > 0.0 && lmd[10] < lmd[2]);
        let ball =
            local_mapping_distortion(dm, dm, &area, &bad, LmdVariant::Ball { radius: 0.2 }, 1.0)
                .unwrap();
        assert_eq!(ball[10], 0.0, "vertex 10 is far from both swapped vertices");
        assert!(ball[2] > 0.5);
    }

    /// The evaluation in lanes gives the bits of the plain per-vertex loop (the reference
    /// below), also with infinite distances (disconnected parts) and on the ball.
    #[test]
    fn lanes_give_the_per_vertex_bits() {
        fn reference(
            source: DistanceMatrix,
            target: DistanceMatrix,
            area: &[f64],
            map: &[u32],
            gamma: Option<f64>,
            scale: f64,
        ) -> Vec<f64> {
            (0..source.n())
                .map(|k| {
                    let (di, dj) = (source.row(k), target.row(map[k] as usize));
                    let (mut num, mut den, mut ecc) = (0.0f64, 0.0f64, 0.0f64);
                    for m in 0..di.len() {
                        let d = di[m] as f64;
                        if !d.is_finite() || gamma.is_some_and(|g| d > g) {
                            continue;
                        }
                        let e = dj[map[m] as usize] as f64 * scale;
                        if !e.is_finite() {
                            continue;
                        }
                        num += area[m] * (d - e).abs();
                        den += area[m];
                        ecc = ecc.max(d);
                    }
                    let rho = gamma.unwrap_or(ecc);
                    if den > 0.0 && rho > 0.0 {
                        num / (rho * den)
                    } else {
                        f64::INFINITY
                    }
                })
                .collect()
        }
        let mut rng = crate::synth::SplitMix64::new(6);
        let n = 29; // not a multiple of the lanes
        let mut random_distances = || -> Vec<f32> {
            let mut d = vec![0f32; n * n];
            for a in 0..n {
                for b in 0..a {
                    let v = if (a + b) % 11 == 0 {
                        f32::INFINITY
                    } else {
                        rng.uniform() as f32
                    };
                    d[a * n + b] = v;
                    d[b * n + a] = v;
                }
            }
            d
        };
        let (ds, dt) = (random_distances(), random_distances());
        let (src, tgt) = (
            DistanceMatrix::new(n, &ds).unwrap(),
            DistanceMatrix::new(n, &dt).unwrap(),
        );
        let area: Vec<f64> = (0..n).map(|_| 0.5 + rng.uniform()).collect();
        let map: Vec<u32> = (0..n as u32).map(|i| (i * 7 + 3) % n as u32).collect();
        for (variant, gamma) in [
            (LmdVariant::Whole, None),
            (LmdVariant::Ball { radius: 0.4 }, Some(0.4 * src.diameter())),
        ] {
            let fast = local_mapping_distortion(src, tgt, &area, &map, variant, 1.3).unwrap();
            let slow = reference(src, tgt, &area, &map, gamma, 1.3);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&fast), bits(&slow), "{variant:?}");
        }
    }

    #[test]
    fn invariant_to_relabelling_the_target() {
        // Target = source with shuffled labels; the map composes with the shuffle.
        let xs: Vec<f64> = (0..12).map(|i| (i as f64).powf(1.3)).collect();
        let d = line_distances(&xs);
        let perm: Vec<usize> = vec![5, 3, 11, 0, 7, 1, 9, 2, 10, 4, 8, 6]; // old -> new
        let mut dp = vec![0f32; 144];
        for a in 0..12 {
            for b in 0..12 {
                dp[perm[a] * 12 + perm[b]] = d[a * 12 + b];
            }
        }
        let src = DistanceMatrix::new(12, &d).unwrap();
        let tgt = DistanceMatrix::new(12, &dp).unwrap();
        let map: Vec<u32> = vec![0, 1, 2, 3, 5, 4, 6, 7, 8, 9, 11, 10];
        let shuffled: Vec<u32> = map.iter().map(|&t| perm[t as usize] as u32).collect();
        let area: Vec<f64> = (0..12).map(|i| 1.0 + i as f64 * 0.1).collect();
        let a = local_mapping_distortion(src, src, &area, &map, LmdVariant::Whole, 1.0).unwrap();
        let b =
            local_mapping_distortion(src, tgt, &area, &shuffled, LmdVariant::Whole, 1.0).unwrap();
        assert_eq!(a, b);
    }

    /// A uniformly scaled copy of the source is as undistorted as the source itself once the
    /// target's distances are brought back by the area scale (area grows with the square of
    /// the length), and is not without it.
    #[test]
    fn a_scaled_copy_is_undistorted_at_the_area_scale() {
        let xs: Vec<f64> = (0..16).map(|i| (i as f64).powf(1.2)).collect();
        let d = line_distances(&xs);
        let factor = 1.25f64;
        let scaled: Vec<f32> = d.iter().map(|&v| (v as f64 * factor) as f32).collect();
        let (src, tgt) = (
            DistanceMatrix::new(16, &d).unwrap(),
            DistanceMatrix::new(16, &scaled).unwrap(),
        );
        let area: Vec<f64> = (0..16).map(|i| 1.0 + 0.05 * i as f64).collect();
        let target_area: Vec<f64> = area.iter().map(|a| a * factor * factor).collect();
        let scale = area_scale(&area, &target_area);
        assert!((scale - 1.0 / factor).abs() < 1e-12);
        let identity: Vec<u32> = (0..16).collect();
        for variant in [LmdVariant::Whole, LmdVariant::Ball { radius: 0.3 }] {
            let fixed =
                local_mapping_distortion(src, tgt, &area, &identity, variant, scale).unwrap();
            assert!(fixed.iter().all(|&v| v < 1e-6), "{variant:?}: {fixed:?}");
            let raw = local_mapping_distortion(src, tgt, &area, &identity, variant, 1.0).unwrap();
            assert!(
                raw.iter().skip(1).all(|&v| v > 0.05),
                "{variant:?}: {raw:?}"
            );
        }
        assert!(
            local_mapping_distortion(src, tgt, &area, &identity, LmdVariant::Whole, 0.0).is_err()
        );
    }
}
