//! Consistency that only repairs: keep each edge's own point map where the collection agrees
//! with it, take the consistent one where it does not.
//!
//! # Why
//!
//! The consistent point maps (`latent.rs`) are read off latent bases of the refined maps' leading
//! block, so they trade some of the pairwise maps' detail (Algorithm 1 at k = 500) for
//! consistency: on an edge that was already good they move most vertices by a little, often for
//! the worse, while on an edge with a flipped limb they move that limb to where the rest of the
//! collection puts it. A user who adds a collection stage expects the second and not the first.
//!
//! # Rule
//!
//! For an edge i → j and a vertex x of shape i, let `p = T_pair(x)` and `q = T_cons(x)`. When
//! `‖v_p − v_q‖ ≤ τ √area_j` (v: shape j's vertex positions), the two maps agree up to the
//! discretisation and the pairwise image is kept; otherwise the collection disagrees with this
//! edge there and the consistent image is taken. The distance is Euclidean on the target, which
//! needs only its vertices (two images on the same shape close in space are close on the surface
//! at this scale; a wrong image far along the surface but near in space, a hand touching a hip,
//! is then kept, which errs on the side of leaving the edge alone). `τ = 0` takes the consistent
//! map everywhere (the maps of `latent.rs` unchanged); a large τ returns the pairwise maps.
//!
//! Kept vertices agree with the consistent map within `τ √area`, so around a cycle of m edges
//! the composite of the repaired maps departs from the consistent maps' by at most about
//! `m τ √area` at a vertex: the repair keeps the large inconsistencies out and leaves the small
//! ones, of the size of the pairwise maps' own noise.

use super::CyclesError;

/// What [`repair_pointmaps`] changed.
#[derive(Debug, Clone, PartialEq)]
pub struct RepairReport {
    /// Per edge, the fraction of source vertices that took the consistent image.
    pub repaired_fraction: Vec<f64>,
}

/// One edge's inputs: its pairwise and consistent point maps (source vertex → target vertex)
/// and the target's vertex positions and total area.
pub struct EdgeMaps<'a> {
    pub pairwise: &'a [u32],
    pub consistent: &'a [u32],
    pub target_vertices: &'a [[f64; 3]],
    pub target_area: f64,
}

/// The repaired point map of each edge (see the module docs); `threshold` is τ.
pub fn repair_pointmaps(
    edges: &[EdgeMaps<'_>],
    threshold: f64,
) -> Result<(Vec<Vec<u32>>, RepairReport), CyclesError> {
    if !(threshold.is_finite() && threshold >= 0.0) {
        return Err(CyclesError::Parameter {
            name: "repair_threshold",
            value: threshold.to_string(),
            expected: "a finite number ≥ 0 (a fraction of the target's √area)",
        });
    }
    let mut maps = Vec::with_capacity(edges.len());
    let mut fractions = Vec::with_capacity(edges.len());
    for e in edges {
        if e.pairwise.len() != e.consistent.len() {
            return Err(CyclesError::Length {
                what: "consistent point map",
                expected: e.pairwise.len(),
                got: e.consistent.len(),
            });
        }
        let n = e.target_vertices.len();
        if let Some(&bad) = e
            .pairwise
            .iter()
            .chain(e.consistent)
            .find(|&&t| t as usize >= n)
        {
            return Err(CyclesError::Parameter {
                name: "point map",
                value: bad.to_string(),
                expected: "target vertex indices below the target's vertex count",
            });
        }
        let radius = threshold * e.target_area.max(0.0).sqrt();
        let r2 = radius * radius;
        let v = e.target_vertices;
        let mut repaired = 0usize;
        let map: Vec<u32> = e
            .pairwise
            .iter()
            .zip(e.consistent)
            .map(|(&p, &q)| {
                let (a, b) = (v[p as usize], v[q as usize]);
                let d2 = (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2);
                if d2 <= r2 {
                    p
                } else {
                    repaired += 1;
                    q
                }
            })
            .collect();
        fractions.push(if map.is_empty() {
            0.0
        } else {
            repaired as f64 / map.len() as f64
        });
        maps.push(map);
    }
    Ok((
        maps,
        RepairReport {
            repaired_fraction: fractions,
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Target: 10 vertices on a line, spacing 1; "area" 100 so √area = 10.
    fn line() -> Vec<[f64; 3]> {
        (0..10).map(|i| [i as f64, 0.0, 0.0]).collect()
    }

    #[test]
    fn keeps_agreeing_vertices_and_repairs_disagreeing_ones() {
        let v = line();
        let pairwise = [0, 1, 2, 9, 9, 5];
        let consistent = [0, 2, 2, 3, 4, 5];
        let edges = [EdgeMaps {
            pairwise: &pairwise,
            consistent: &consistent,
            target_vertices: &v,
            target_area: 100.0,
        }];
        // τ √area = 0.15 × 10 = 1.5: vertex 1 (1 apart) kept, vertices 3, 4 (6 and 5 apart) repaired.
        let (maps, report) = repair_pointmaps(&edges, 0.15).unwrap();
        assert_eq!(maps[0], vec![0, 1, 2, 3, 4, 5]);
        assert_eq!(report.repaired_fraction, vec![2.0 / 6.0]);
        // τ = 0: the consistent map, every differing vertex replaced.
        let (maps, report) = repair_pointmaps(&edges, 0.0).unwrap();
        assert_eq!(maps[0], consistent.to_vec());
        assert_eq!(report.repaired_fraction, vec![3.0 / 6.0]);
        // A radius beyond the largest disagreement: the pairwise map.
        let (maps, _) = repair_pointmaps(&edges, 0.61).unwrap();
        assert_eq!(maps[0], pairwise.to_vec());
    }

    #[test]
    fn the_radius_scales_with_the_target() {
        // The same maps on a target twice as large (positions ×2, area ×4): same decisions.
        let v: Vec<[f64; 3]> = line().iter().map(|p| [2.0 * p[0], 0.0, 0.0]).collect();
        let pairwise = [1, 9];
        let consistent = [2, 3];
        let edges = [EdgeMaps {
            pairwise: &pairwise,
            consistent: &consistent,
            target_vertices: &v,
            target_area: 400.0,
        }];
        let (maps, _) = repair_pointmaps(&edges, 0.15).unwrap();
        assert_eq!(maps[0], vec![1, 3]);
    }

    #[test]
    fn bad_input_is_an_error() {
        let v = line();
        let ok = [0u32, 1];
        let edges = |c: &'static [u32]| {
            vec![EdgeMaps {
                pairwise: &ok,
                consistent: c,
                target_vertices: &v,
                target_area: 1.0,
            }]
        };
        assert!(repair_pointmaps(&edges(&[0]), 0.1).is_err());
        assert!(repair_pointmaps(&edges(&[0, 10]), 0.1).is_err());
        assert!(repair_pointmaps(&edges(&[0, 1]), -1.0).is_err());
        assert!(repair_pointmaps(&edges(&[0, 1]), f64::NAN).is_err());
    }
}
