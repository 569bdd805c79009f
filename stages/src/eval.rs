//! Evaluation: geodesic error of a map against ground truth, cycle error of a composition of
//! maps, and CQC curves (docs/algorithm.md, Evaluation).

use crate::fmap::DistanceMatrix;
use crate::geodesic::DistanceOracle;
use serde::{Deserialize, Serialize};
use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum EvalError {
    #[error("ground-truth pair ({source_vertex}, {target_vertex}) is out of range for meshes of {n_source} and {n_target} vertices")]
    PairOutOfRange {
        source_vertex: u32,
        target_vertex: u32,
        n_source: usize,
        n_target: usize,
    },
    #[error("the map has {got} entries but the source has {expected} vertices")]
    MapLength { expected: usize, got: usize },
    #[error("no ground-truth pairs to evaluate")]
    Empty,
    #[error("a cycle needs at least two maps")]
    ShortCycle,
}

/// The evaluation of one method's point maps over a collection (geodesic errors per edge,
/// symmetric flips, cycle errors, CQC curve) as a cached stage: its key names the shapes and
/// edges, and as inputs the digests of what it reads (each edge's map and ground-truth pairs,
/// each shape's mesh and geodesic matrix with its diameter). Bump `VERSION` when the figures
/// it stores, or how they are computed, change.
pub struct EvaluationStage;

/// What names an evaluation besides its inputs: the shapes (their names appear in the figures)
/// and the directed edges, as shape indices.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EvaluationParams {
    pub shapes: Vec<String>,
    pub edges: Vec<[usize; 2]>,
}

impl crate::Stage for EvaluationStage {
    const NAME: &'static str = "evaluation";
    const VERSION: u32 = 1;
    type Params = EvaluationParams;
}

/// Per-point errors and their means under both normalisations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorSummary {
    /// Mean of d_j(T(x), T*(x)) / diameter_j.
    pub mean_error_diameter: f64,
    /// Mean of d_j(T(x), T*(x)) / √area_j.
    pub mean_error_sqrt_area: f64,
    /// Per evaluated point, diameter-normalised (for CQC curves).
    pub per_point: Vec<f64>,
}

/// Geodesic error of `map` (source → target) on the ground-truth pairs
/// `(source vertex, true target vertex)`, with the target's distances, diameter and area.
///
/// Each distance is asked from the true target vertex, `d(T*(x), T(x))`: the full matrix's
/// entry (T(x), T*(x)) as before, and exact for marches from the true targets (the
/// large-shape evaluation's `geodesic::PairDistances`).
pub fn geodesic_error(
    map: &[u32],
    truth: &[(u32, u32)],
    n_source: usize,
    target: impl DistanceOracle,
    target_diameter: f64,
    target_area: f64,
) -> Result<ErrorSummary, EvalError> {
    if map.len() != n_source {
        return Err(EvalError::MapLength {
            expected: n_source,
            got: map.len(),
        });
    }
    if truth.is_empty() {
        return Err(EvalError::Empty);
    }
    let mut raw = Vec::with_capacity(truth.len());
    for &(s, t) in truth {
        if s as usize >= n_source || t as usize >= target.n() {
            return Err(EvalError::PairOutOfRange {
                source_vertex: s,
                target_vertex: t,
                n_source,
                n_target: target.n(),
            });
        }
        raw.push(target.distance(t as usize, map[s as usize] as usize) as f64);
    }
    let mean = raw.iter().sum::<f64>() / raw.len() as f64;
    Ok(ErrorSummary {
        mean_error_diameter: mean / target_diameter,
        mean_error_sqrt_area: mean / target_area.sqrt(),
        per_point: raw.iter().map(|d| d / target_diameter).collect(),
    })
}

/// Ground-truth pairs from two `.vts`-style lists (line k of each names the same template point).
pub fn pairs_from_template(source_template: &[u32], target_template: &[u32]) -> Vec<(u32, u32)> {
    source_template
        .iter()
        .copied()
        .zip(target_template.iter().copied())
        .collect()
}

/// Cycle error of `maps` composed in order (S_1 → S_2 → … → S_1): mean over the vertices x of
/// S_1 of `d_1(T_cyc(x), x) / diameter_1`, and the per-vertex values.
pub fn cycle_error(
    maps: &[&[u32]],
    first: DistanceMatrix,
    first_diameter: f64,
) -> Result<(f64, Vec<f64>), EvalError> {
    if maps.len() < 2 {
        return Err(EvalError::ShortCycle);
    }
    let n = first.n();
    if maps[0].len() != n {
        return Err(EvalError::MapLength {
            expected: n,
            got: maps[0].len(),
        });
    }
    let per: Vec<f64> = (0..n)
        .map(|x| {
            let end = maps.iter().fold(x as u32, |v, m| m[v as usize]);
            first.get(end as usize, x) as f64 / first_diameter
        })
        .collect();
    Ok((per.iter().sum::<f64>() / n as f64, per))
}

/// Fraction of points with error ≤ r for each threshold r (the CQC curve).
pub fn cqc_curve(errors: &[f64], thresholds: &[f64]) -> Vec<f64> {
    let mut sorted = errors.to_vec();
    sorted.sort_by(f64::total_cmp);
    thresholds
        .iter()
        .map(|&r| sorted.partition_point(|&e| e <= r) as f64 / sorted.len().max(1) as f64)
        .collect()
}

/// Fraction of points closer to the symmetric ground truth than to the true one by a clear
/// margin (errors per point under both, same normalisation): the symmetric-flip rate.
pub fn flip_rate(errors: &[f64], symmetric_errors: &[f64]) -> f64 {
    let flips = errors
        .iter()
        .zip(symmetric_errors)
        .filter(|(e, s)| **s < **e && **e > 0.05)
        .count();
    flips as f64 / errors.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_on_a_line() {
        let xs: Vec<f64> = (0..5).map(|i| i as f64).collect();
        let d: Vec<f32> = xs
            .iter()
            .flat_map(|a| xs.iter().map(move |b| (a - b).abs() as f32))
            .collect();
        let dm = DistanceMatrix::new(5, &d).unwrap();
        let truth: Vec<(u32, u32)> = (0..5).map(|i| (i, i)).collect();
        let perfect = geodesic_error(&[0, 1, 2, 3, 4], &truth, 5, dm, 4.0, 16.0).unwrap();
        assert_eq!(perfect.mean_error_diameter, 0.0);
        let off = geodesic_error(&[1, 1, 2, 3, 3], &truth, 5, dm, 4.0, 16.0).unwrap();
        assert!((off.mean_error_diameter - 2.0 / 5.0 / 4.0).abs() < 1e-12);
        assert!((off.mean_error_sqrt_area - 2.0 / 5.0 / 4.0).abs() < 1e-12);
        assert_eq!(cqc_curve(&off.per_point, &[0.0, 0.25]), vec![0.6, 1.0]);
        let fwd: Vec<u32> = vec![1, 2, 3, 4, 4];
        let back: Vec<u32> = vec![0, 0, 1, 2, 3];
        let (mean, per) = cycle_error(&[&fwd, &back], dm, 4.0).unwrap();
        assert_eq!(per, vec![0.0, 0.0, 0.0, 0.0, 0.25]);
        assert!((mean - 0.05).abs() < 1e-12);
    }
}
