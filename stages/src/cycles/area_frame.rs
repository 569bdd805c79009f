//! Functional maps between shapes of different area, in the frame of the unit-area shapes.
//!
//! The eigenfunctions are A-orthonormal, so they scale as `1/√area`: a map with
//! `Φ_i C_ij ≈ Φ_j[T_ij]` between two shapes is `C_ij = s_ij C̃_ij` with `s_ij = √(a_i / a_j)`
//! and `C̃_ij` the map between the same shapes scaled to unit area, which is near-orthogonal for
//! a near-isometry. Terms that compare a map with the identity one map at a time (the
//! orthogonality term of Eq. 12, a transpose used as the inverse) hold in the unit-area frame
//! only; cycle products are the same in both frames (the factors around a cycle multiply to 1).
//! Shapes normalised to one height differ in area by the pose (FAUST_r: arms up against arms
//! down, 19 %), so without the conversion the orthogonality term pulls such maps towards a
//! wrong scale.

use super::graph::ShapeGraph;
use super::refine::{refine_consistency, ConsistencyParams, ConsistencyReport};
use super::{CyclesError, WeightedCycle};
use faer::{Mat, MatRef};

/// `s_ij = √(a_i / a_j)` of every edge, from the shapes' total areas (1 where an area is not a
/// positive finite number, so a degenerate input leaves the maps as they are).
pub fn edge_scales(graph: &ShapeGraph, areas: &[f64]) -> Result<Vec<f64>, CyclesError> {
    if areas.len() != graph.n() {
        return Err(CyclesError::Length {
            what: "shape areas (one per shape)",
            expected: graph.n(),
            got: areas.len(),
        });
    }
    let ok = |a: f64| a > 0.0 && a.is_finite();
    Ok(graph
        .edges()
        .iter()
        .map(|&(i, j)| {
            if ok(areas[i]) && ok(areas[j]) {
                (areas[i] / areas[j]).sqrt()
            } else {
                1.0
            }
        })
        .collect())
}

/// The consistency refinement of Eq. 12 on the unit-area maps `C_e / s_e`, returned in the raw
/// bases' convention again (`× s_e`). With equal areas this is [`refine_consistency`] itself.
pub fn refine_consistency_at_unit_area(
    graph: &ShapeGraph,
    maps: &[MatRef<'_, f64>],
    areas: &[f64],
    cycles: &[WeightedCycle],
    params: &ConsistencyParams,
) -> Result<ConsistencyReport, CyclesError> {
    let scales = edge_scales(graph, areas)?;
    if maps.len() != scales.len() {
        return Err(CyclesError::Length {
            what: "functional maps (one per directed edge)",
            expected: scales.len(),
            got: maps.len(),
        });
    }
    let unit: Vec<Mat<f64>> = maps
        .iter()
        .zip(&scales)
        .map(|(c, &s)| {
            if s == 1.0 {
                c.to_owned()
            } else {
                c * faer::Scale(1.0 / s)
            }
        })
        .collect();
    let mut report = refine_consistency(graph, &unit, cycles, params)?;
    for (c, &s) in report.maps.iter_mut().zip(&scales) {
        if s != 1.0 {
            *c = &*c * faer::Scale(s);
        }
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cycles::{weighted_cycles, CycleWeightsParams};
    use crate::synth::SplitMix64;

    fn views(maps: &[Mat<f64>]) -> Vec<MatRef<'_, f64>> {
        maps.iter().map(|c| c.as_ref()).collect()
    }

    fn rotation(rng: &mut SplitMix64, k: usize) -> Mat<f64> {
        let g = Mat::from_fn(k, k, |_, _| rng.range(-1.0, 1.0));
        g.qr().compute_Q()
    }

    /// Refining maps of shapes with different areas gives the unit-area refinement scaled,
    /// while refining the raw maps does not: their orthogonality term fights the scales.
    #[test]
    fn shapes_of_different_areas_refine_as_unit_area_shapes() {
        let (n, k) = (5, 6);
        let mut rng = SplitMix64::new(3);
        let rotations: Vec<Mat<f64>> = (0..n).map(|_| rotation(&mut rng, k)).collect();
        let areas = [1.0, 1.4, 0.7, 1.2, 0.9];
        let edges: Vec<(usize, usize)> = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .collect();
        let graph = ShapeGraph::new(n, edges.clone()).unwrap();
        let set = weighted_cycles(&graph, &CycleWeightsParams::default()).unwrap();
        // Consistent unit-area maps R_i R_jᵀ, one corrupted by noise.
        let unit: Vec<Mat<f64>> = edges
            .iter()
            .enumerate()
            .map(|(e, &(i, j))| {
                let c = &rotations[i] * rotations[j].transpose();
                if e == 3 {
                    c + Mat::from_fn(k, k, |_, _| 0.3 * rng.range(-1.0, 1.0))
                } else {
                    c
                }
            })
            .collect();
        let scales = edge_scales(&graph, &areas).unwrap();
        let raw: Vec<Mat<f64>> = unit
            .iter()
            .zip(&scales)
            .map(|(c, &s)| c * faer::Scale(s))
            .collect();
        let params = ConsistencyParams {
            k,
            ..Default::default()
        };
        let reference = refine_consistency(&graph, &unit, &set.cycles, &params).unwrap();
        let scaled =
            refine_consistency_at_unit_area(&graph, &views(&raw), &areas, &set.cycles, &params)
                .unwrap();
        let naive = refine_consistency(&graph, &raw, &set.cycles, &params).unwrap();
        let gap = |report: &ConsistencyReport| -> f64 {
            report
                .maps
                .iter()
                .zip(&reference.maps)
                .zip(&scales)
                .map(|((c, r), &s)| (c * faer::Scale(1.0 / s) - r).norm_l2())
                .fold(0.0, f64::max)
        };
        assert!(
            gap(&scaled) < 1e-9,
            "unit-area refinement: {}",
            gap(&scaled)
        );
        assert!(gap(&naive) > 1e-3, "raw refinement: {}", gap(&naive));
        let equal =
            refine_consistency_at_unit_area(&graph, &views(&unit), &[1.0; 5], &set.cycles, &params)
                .unwrap();
        assert_eq!(equal.maps, reference.maps, "equal areas change nothing");
    }
}
