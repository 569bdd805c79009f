//! Algorithm 1 from several initial maps, keeping the result that distorts geodesics least.
//!
//! Different initial maps fail on different pairs: the descriptor fit is intrinsic, so it can
//! confuse front and back of a body where both are nearly isometric (the orientation term sees
//! left/right mirrors, not that), while SHOT is extrinsic and noisy on remeshed scans but not
//! fooled that way. Refining each and keeping the refined map with the lowest mean local
//! mapping distortion (paper Eq. 2, the variant of the refinement's parameters) needs no
//! ground truth: a wrong map bends geodesic distances, a right one preserves them. (A global
//! left/right mirror of a symmetric body preserves them too; that case is the orientation
//! term's, inside the fit.)
//!
//! Ties keep the earlier start, so the order of `initials` is a preference.

use super::algorithm1::{refine, Algorithm1Params, RefineReport};
use super::convert::Spectrum;
use super::lmd::{local_mapping_distortion, DistanceMatrix};
use super::FmapError;

/// The chosen refinement, which start it came from, and every start's final distortion.
pub struct MultiStartReport {
    pub best: RefineReport,
    pub chosen: usize,
    pub distortions: Vec<f64>,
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

/// [`refine`] from each of `initials` (at least one); the result with the lowest
/// [`mean_distortion`] of its final map.
pub fn refine_best_of(
    source: &Spectrum,
    target: &Spectrum,
    source_distances: DistanceMatrix,
    target_distances: DistanceMatrix,
    initials: &[&[u32]],
    params: &Algorithm1Params,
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
        let better = distortions.iter().all(|&e: &f64| d < e);
        distortions.push(d);
        if better {
            best = Some((r, start));
        }
    }
    let (best, chosen) = best.expect("at least one start");
    Ok(MultiStartReport {
        best,
        chosen,
        distortions,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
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
        let forward = refine_best_of(&s, &t, ds, dt, &[&bad, &good], &params).unwrap();
        let backward = refine_best_of(&s, &t, ds, dt, &[&good, &bad], &params).unwrap();
        assert_eq!(forward.chosen, 1, "{:?}", forward.distortions);
        assert_eq!(backward.chosen, 0, "{:?}", backward.distortions);
        assert_eq!(forward.best.map, backward.best.map);
        let alone = refine(&s, &t, ds, dt, &good, &params).unwrap();
        assert_eq!(
            alone.map, forward.best.map,
            "the winner is that start's own refinement"
        );
        let right = alone.map.iter().zip(&good).filter(|(a, b)| a == b).count();
        assert!(right > n / 2, "{right} of {n}");
        assert!(refine_best_of(&s, &t, ds, dt, &[], &params).is_err());
    }
}
