//! Algorithm 1 from several initial maps, keeping the best refined map by a ground-truth-free
//! measure.
//!
//! Different initial maps fail on different pairs: the descriptor fit is intrinsic, so it can
//! confuse front and back of a near-symmetric body (a bijective, orientation-preserving,
//! near-isometric map: the orientation term sees left/right mirrors, not that), while SHOT is
//! extrinsic and noisy on remeshed scans, and flips limbs, but is not fooled that way.
//! Refining each and keeping one of the refined maps needs a measure of a map's quality without
//! ground truth ([`StartSelection`]):
//!
//! * **SHOT agreement**: the mean distance between each source vertex's
//!   SHOT descriptor and its image's ([`shot_distance`]). The descriptors describe the extrinsic
//!   neighbourhood of a point, so a map that sends the chest to the back disagrees with them
//!   everywhere, while the small disagreements of a right map (remeshing noise) average out over
//!   the surface. The refined maps come from spectral refinement, not from the descriptors, so the
//!   SHOT start holds no lasting advantage on this score.
//! * **distortion**: the lowest mean local mapping distortion (paper Eq. 2). Algorithm 1 itself
//!   drives it down, so both refined maps score well and a global confusion of front and back,
//!   near-isometric, scores as well as the truth.
//! * **coverage**: the fraction of target vertices reached. A right map is close to a bijection,
//!   but so is a global symmetry confusion.
//!
//! * **combined** (the pipeline's default): all three by the product of their ratios between the
//!   maps ([`combined_scores`]), so that each measure's blind spot is covered by another.
//!
//! Measured on the dev pairs (BENCHMARKS.md, "Accuracy against pyFM's standard pipeline").
//! None of the three sees a global left/right mirror of a symmetric body (SHOT's local frames are
//! mirrored with it); that case is the orientation term's, inside the fit.
//!
//! The pipeline runs the two refinements as separate cache entries and the choice as a stage
//! of its own ([`StartSelectionStage`]), so a refinement is shared with a one-start run of the
//! same initial map and a change of criterion reruns only the choice.
//!
//! Ties keep the earlier start, so the order of `initials` is a preference.

use super::algorithm1::{refine, Algorithm1Params, RefineReport};
use super::convert::Spectrum;
use super::lmd::{local_mapping_distortion, DistanceMatrix, LmdVariant};
use super::FmapError;
use faer::MatRef;
use serde::{Deserialize, Serialize};

/// How the refined map of one start is chosen (see the module docs); each criterion gives a
/// score per refined map, lower is better.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StartSelection {
    /// All three at once ([`combined_scores`]): the lowest sum of the logarithms of the
    /// distortion, the SHOT distance and the inverse coverage.
    #[default]
    Combined,
    /// The lowest [`shot_distance`] (needs both shapes' SHOT descriptors).
    ShotAgreement,
    /// The lowest [`mean_distortion`] (needs both geodesic matrices).
    Distortion,
    /// The highest [`coverage`] of the target (score: its negative).
    Coverage,
}

/// Stage marker: the choice between refined maps ([`choose_start`]).
pub struct StartSelectionStage;
impl crate::Stage for StartSelectionStage {
    const NAME: &'static str = "start_selection";
    // 2: the distortion score at the two shapes' area scale (`lmd::area_scale`).
    const VERSION: u32 = 2;
    type Params = StartSelection;
}

/// The index of the lowest of `scores` (one per refined map), the earliest among equals; an
/// error when there is none or one is NaN.
pub fn choose_start(scores: &[f64]) -> Result<usize, FmapError> {
    if scores.is_empty() {
        return Err(FmapError::Parameter {
            name: "initial maps",
            value: "none".into(),
            expected: "at least one initial map",
        });
    }
    if let Some(s) = scores.iter().find(|s| s.is_nan()) {
        return Err(FmapError::Parameter {
            name: "start score",
            value: s.to_string(),
            expected: "a number (a map scored NaN)",
        });
    }
    let mut best = 0;
    for (i, &s) in scores.iter().enumerate() {
        if s < scores[best] {
            best = i;
        }
    }
    Ok(best)
}

/// One score per map from the three measures: `ln d + ln s − ln c` (distortion, SHOT distance,
/// coverage). Each measure enters by its logarithm, so only ratios between the maps count and
/// no measure's unit or typical size weighs more than another's: with two maps, the first is
/// kept when the product of its three ratios to the second (`d₁/d₂ · s₁/s₂ · c₂/c₁`) is below 1.
/// Each measure has a failure the others see: distortion and coverage cannot tell the front of a
/// body from its back, SHOT descriptors are noisy on remeshed scans. A non-positive value
/// (a measure that is exactly 0) gives −∞, which wins; NaN gives NaN, which
/// [`choose_start`] refuses.
pub fn combined_scores(distortion: &[f64], shot: &[f64], coverage: &[f64]) -> Vec<f64> {
    distortion
        .iter()
        .zip(shot)
        .zip(coverage)
        .map(|((&d, &s), &c)| d.ln() + s.ln() - c.ln())
        .collect()
}

/// Area-weighted mean, over the source vertices, of the distance between a vertex's SHOT
/// descriptor and its image's: low where the map sends points to points that look alike in
/// their extrinsic neighbourhood. Unlike intrinsic measures it tells the front of a body from
/// its back. `source` and `target` are the descriptor matrices (one row per vertex, the same
/// columns); `map` must be in range.
pub fn shot_distance(
    source: MatRef<'_, f32>,
    target: MatRef<'_, f32>,
    source_mass: &[f64],
    map: &[u32],
) -> Result<f64, FmapError> {
    super::convert::check_map(map, source.nrows(), target.nrows())?;
    if source.ncols() != target.ncols() || source_mass.len() != map.len() {
        return Err(FmapError::Parameter {
            name: "SHOT descriptors",
            value: format!(
                "{} and {} columns, {} masses for {} vertices",
                source.ncols(),
                target.ncols(),
                source_mass.len(),
                map.len()
            ),
            expected: "descriptors of one length and one mass per source vertex",
        });
    }
    let (mut sum, mut weight) = (0.0, 0.0);
    for (x, &t) in map.iter().enumerate() {
        let d2: f64 = (0..source.ncols())
            .map(|c| {
                let d = f64::from(source[(x, c)]) - f64::from(target[(t as usize, c)]);
                d * d
            })
            .sum();
        sum += source_mass[x] * d2.sqrt();
        weight += source_mass[x];
    }
    Ok(if weight > 0.0 { sum / weight } else { 0.0 })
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

/// Area-weighted mean (`source_mass`) of a map's local mapping distortion (`variant`, at the
/// two shapes' area scale) over the source vertices where it is finite; infinite when it is
/// finite nowhere.
pub fn mean_distortion(
    source_mass: &[f64],
    target_mass: &[f64],
    source_distances: DistanceMatrix,
    target_distances: DistanceMatrix,
    map: &[u32],
    variant: LmdVariant,
) -> Result<f64, FmapError> {
    let d = local_mapping_distortion(
        source_distances,
        target_distances,
        source_mass,
        map,
        variant,
        super::lmd::area_scale(source_mass, target_mass),
    )?;
    let (mut sum, mut weight) = (0.0, 0.0);
    for (&m, v) in source_mass.iter().zip(&d) {
        if v.is_finite() {
            sum += m * v;
            weight += m;
        }
    }
    Ok(if weight > 0.0 {
        sum / weight
    } else {
        f64::INFINITY
    })
}

/// [`refine`] from each of `initials` (at least one); the result whose final map is best by
/// `selection` (distortion or coverage), with every start's distortion and coverage.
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
    let mut refined = Vec::with_capacity(initials.len());
    let mut distortions = Vec::with_capacity(initials.len());
    for initial in initials {
        let r = refine(
            source,
            target,
            source_distances,
            target_distances,
            initial,
            params,
        )?;
        distortions.push(mean_distortion(
            source.mass,
            target.mass,
            source_distances,
            target_distances,
            &r.map,
            params.lmd,
        )?);
        refined.push(r);
    }
    let n_target = target.mass.len();
    let coverages: Vec<f64> = refined.iter().map(|r| coverage(&r.map, n_target)).collect();
    let scores: Vec<f64> = match selection {
        StartSelection::Distortion => distortions.clone(),
        StartSelection::Coverage => coverages.iter().map(|c| -c).collect(),
        StartSelection::ShotAgreement | StartSelection::Combined => {
            return Err(FmapError::Parameter {
                name: "start selection",
                value: format!("{selection:?}"),
                expected: "distortion or coverage (refine_best_of has no descriptors)",
            })
        }
    };
    let chosen = choose_start(&scores)?;
    Ok(MultiStartReport {
        best: refined.swap_remove(chosen),
        chosen,
        distortions,
        coverages,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shot_distance_is_the_mean_descriptor_distance_along_the_map() {
        // Three source vertices, two target vertices, 2-d descriptors.
        let src = faer::Mat::from_fn(3, 2, |i, j| [[0.0f32, 0.0], [1.0, 0.0], [0.0, 2.0]][i][j]);
        let tgt = faer::Mat::from_fn(2, 2, |i, j| [[0.0f32, 0.0], [1.0, 0.0]][i][j]);
        let mass = [1.0, 1.0, 2.0];
        // Identity-like map: distances 0, 0 and |(0,2)-(0,0)| = 2, weighted (0 + 0 + 4) / 4.
        let d = shot_distance(src.as_ref(), tgt.as_ref(), &mass, &[0, 1, 0]).unwrap();
        assert!((d - 1.0).abs() < 1e-12, "{d}");
        // Swapping the first two images: distances 1, 1, 2 -> (1 + 1 + 4) / 4.
        let swapped = shot_distance(src.as_ref(), tgt.as_ref(), &mass, &[1, 0, 0]).unwrap();
        assert!((swapped - 1.5).abs() < 1e-12, "{swapped}");
        assert!(choose_start(&[d, swapped]).unwrap() == 0);
        assert!(choose_start(&[swapped, d]).unwrap() == 1);
        assert_eq!(
            choose_start(&[1.0, 1.0]).unwrap(),
            0,
            "ties keep the earlier"
        );
        assert!(choose_start(&[]).is_err() && choose_start(&[f64::NAN]).is_err());
        // Combined: the product of the ratios decides. Map 0 is 2× as distorted but 3× closer
        // in SHOT, same coverage: 2 · (1/3) < 1, map 0 wins; with 4× the distortion it loses.
        let c = combined_scores(&[0.2, 0.1], &[1.0, 3.0], &[0.7, 0.7]);
        assert_eq!(choose_start(&c).unwrap(), 0, "{c:?}");
        let c = combined_scores(&[0.4, 0.1], &[1.0, 3.0], &[0.7, 0.7]);
        assert_eq!(choose_start(&c).unwrap(), 1, "{c:?}");
        // Coverage counts inversely: the same ratios with map 1 covering 2× more: 2 · (1/3) · 2 > 1.
        let c = combined_scores(&[0.2, 0.1], &[1.0, 3.0], &[0.35, 0.7]);
        assert_eq!(choose_start(&c).unwrap(), 1, "{c:?}");
        // Scale-free: multiplying one measure by a constant changes nothing.
        let a = combined_scores(&[0.2, 0.1], &[1.0, 3.0], &[0.7, 0.6]);
        let b = combined_scores(&[20.0, 10.0], &[1.0, 3.0], &[0.7, 0.6]);
        assert_eq!(choose_start(&a).unwrap(), choose_start(&b).unwrap());
        assert!(shot_distance(src.as_ref(), tgt.as_ref(), &mass, &[0, 2, 0]).is_err());
        assert!(shot_distance(src.as_ref(), tgt.as_ref(), &mass[..2], &[0, 1, 0]).is_err());
    }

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
