//! Algorithm 1 from several initial maps, keeping the best refined map by a ground-truth-free
//! measure.
//!
//! Different initial maps fail on different pairs: the descriptor fit is intrinsic, so it can
//! confuse front and back of a body where both are nearly isometric (the orientation term sees
//! left/right mirrors, not that), while SHOT is extrinsic and noisy on remeshed scans but not
//! fooled that way. Refining each and keeping one of the refined maps needs a measure of a map's
//! quality without ground truth ([`StartSelection`]):
//!
//! * **coverage** (the default): the fraction of target vertices that are the image of some
//!   source vertex. Between near-isometric shapes sampled alike a right map is close to a
//!   bijection; a flipped limb, a front/back confusion or a collapsed region maps two parts of
//!   the source onto one part of the target and leaves another part unreached. Measured on the
//!   dev pairs (BENCHMARKS.md, "Accuracy against pyFM's standard pipeline") it picks the better
//!   start far more often than the distortion does.
//! * **distortion**: the lowest mean local mapping distortion (paper Eq. 2, the variant of the
//!   refinement's parameters). A wrong map bends geodesic distances, but Algorithm 1 itself
//!   minimises this quantity, so both refined maps score well on it and the differences left
//!   are small and often misleading.
//!
//! Neither sees a global left/right mirror of a symmetric body (a bijective isometry); that case
//! is the orientation term's, inside the fit.
//!
//! Ties keep the earlier start, so the order of `initials` is a preference.

use super::algorithm1::{refine, Algorithm1Params, RefineReport};
use super::convert::Spectrum;
use super::lmd::{local_mapping_distortion, DistanceMatrix};
use super::FmapError;
use serde::{Deserialize, Serialize};

/// How the refined map of one start is chosen (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StartSelection {
    /// The highest [`coverage`] of the target.
    #[default]
    Coverage,
    /// The lowest [`mean_distortion`].
    Distortion,
}

/// The chosen refinement, which start it came from, and every start's final distortion and
/// coverage.
pub struct MultiStartReport {
    pub best: RefineReport,
    pub chosen: usize,
    pub distortions: Vec<f64>,
    pub coverages: Vec<f64>,
}

/// Fraction of the `n_target` target vertices that are the image of at least one source
/// vertex (1 for a surjective map). `map` must hold target indices below `n_target`.
pub fn coverage(map: &[u32], n_target: usize) -> f64 {
    if n_target == 0 {
        return 0.0;
    }
    let mut hit = vec![false; n_target];
    for &t in map {
        hit[t as usize] = true;
    }
    hit.iter().filter(|&&h| h).count() as f64 / n_target as f64
}

/// Area-weighted mean of a map's local mapping distortion over the source vertices where it
/// is finite.
pub fn mean_distortion(
    source: &Spectrum,
    source_distances: DistanceMatrix,
    target_distances: DistanceMatrix,
    map: &[u32],
    params: &Algorithm1Params,
) -> Result<f64, FmapError> {
    let d = local_mapping_distortion(
        source_distances,
        target_distances,
        source.mass,
        map,
        params.lmd,
    )?;
    let (mut sum, mut weight) = (0.0, 0.0);
    for (x, v) in d.iter().enumerate() {
        if v.is_finite() {
            sum += source.mass[x] * v;
            weight += source.mass[x];
        }
    }
    Ok(if weight > 0.0 {
        sum / weight
    } else {
        f64::INFINITY
    })
}

/// [`refine`] from each of `initials` (at least one); the result whose final map is best by
/// `selection`: the highest [`coverage`] or the lowest [`mean_distortion`].
pub fn refine_best_of(
    source: &Spectrum,
    target: &Spectrum,
    source_distances: DistanceMatrix,
    target_distances: DistanceMatrix,
    initials: &[&[u32]],
    params: &Algorithm1Params,
    selection: StartSelection,
) -> Result<MultiStartReport, FmapError> {
    if initials.is_empty() {
        return Err(FmapError::Parameter {
            name: "initial maps",
            value: "none".into(),
            expected: "at least one initial map",
        });
    }
    let mut best: Option<(RefineReport, usize)> = None;
    let mut distortions = Vec::with_capacity(initials.len());
    let mut coverages = Vec::with_capacity(initials.len());
    let n_target = target.mass.len();
    for (start, initial) in initials.iter().enumerate() {
        let r = refine(
            source,
            target,
            source_distances,
            target_distances,
            initial,
            params,
        )?;
        let d = mean_distortion(source, source_distances, target_distances, &r.map, params)?;
        let c = coverage(&r.map, n_target);
        let better = match selection {
            StartSelection::Distortion => distortions.iter().all(|&e: &f64| d < e),
            StartSelection::Coverage => coverages.iter().all(|&e: &f64| c > e),
        };
        distortions.push(d);
        coverages.push(c);
        if better {
            best = Some((r, start));
        }
    }
    let (best, chosen) = best.expect("at least one start");
    Ok(MultiStartReport {
        best,
        chosen,
        distortions,
        coverages,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coverage_counts_the_target_vertices_reached() {
        assert_eq!(coverage(&[0, 1, 2, 3], 4), 1.0);
        assert_eq!(coverage(&[0, 0, 0, 3], 4), 0.5);
        assert_eq!(coverage(&[2, 2], 8), 0.125);
        assert_eq!(coverage(&[], 0), 0.0);
        // Invariant to the order of the source vertices and to renumbering the target.
        let order = [3u32, 0, 2, 1];
        let map = [0u32, 0, 1, 3, 3];
        let renumbered: Vec<u32> = map.iter().rev().map(|&t| order[t as usize]).collect();
        assert_eq!(coverage(&map, 4), coverage(&renumbered, 4));
    }
    use crate::eigen::{eigenbasis, EigenParams, Eigenbasis};
    use crate::geodesic::distance_matrix;
    use crate::synth::{synth_collection, SynthParams};

    fn spectrum(b: &Eigenbasis) -> Spectrum<'_> {
        Spectrum {
            values: &b.values,
            vectors: b.vectors.as_ref(),
            mass: &b.mass,
        }
    }

    #[test]
    fn the_less_distorted_refinement_wins_whatever_the_order() {
        let shapes = synth_collection(&SynthParams {
            shapes: 2,
            seed: 2,
            subdivisions: 3,
            ..Default::default()
        });
        let k = 40;
        let bases: Vec<_> = shapes
            .iter()
            .map(|s| {
                eigenbasis(
                    &s.mesh,
                    &EigenParams {
                        k,
                        ..Default::default()
                    },
                )
                .unwrap()
            })
            .collect();
        let distances: Vec<_> = shapes
            .iter()
            .map(|s| distance_matrix(&s.mesh).unwrap())
            .collect();
        let n = shapes[0].mesh.n_vertices();
        let mut good = vec![0u32; n];
        for (point, &v) in shapes[0].template.iter().enumerate() {
            good[v as usize] = shapes[1].template[point];
        }
        // A start far from the truth: every vertex sent half-way round the index order.
        let bad: Vec<u32> = good
            .iter()
            .map(|&t| (t + n as u32 / 2) % n as u32)
            .collect();
        let (s, t) = (spectrum(&bases[0]), spectrum(&bases[1]));
        let (ds, dt) = (
            DistanceMatrix::new(n, &distances[0]).unwrap(),
            DistanceMatrix::new(n, &distances[1]).unwrap(),
        );
        let params = Algorithm1Params {
            k,
            ..Default::default()
        };
        let alone = refine(&s, &t, ds, dt, &good, &params).unwrap();
        let right = alone.map.iter().zip(&good).filter(|(a, b)| a == b).count();
        assert!(right > n / 2, "{right} of {n}");
        for selection in [StartSelection::Coverage, StartSelection::Distortion] {
            let forward =
                refine_best_of(&s, &t, ds, dt, &[&bad, &good], &params, selection).unwrap();
            let backward =
                refine_best_of(&s, &t, ds, dt, &[&good, &bad], &params, selection).unwrap();
            let why = format!(
                "{selection:?}: {:?} {:?}",
                forward.distortions, forward.coverages
            );
            assert_eq!(forward.chosen, 1, "{why}");
            assert_eq!(backward.chosen, 0, "{why}");
            assert_eq!(forward.best.map, backward.best.map);
            assert_eq!(
                alone.map, forward.best.map,
                "the winner is that start's own refinement"
            );
            assert!(forward.coverages[1] > forward.coverages[0], "{why}");
            assert!(forward.distortions[1] < forward.distortions[0], "{why}");
            assert!(refine_best_of(&s, &t, ds, dt, &[], &params, selection).is_err());
        }
    }
}
