//! Consistency that only repairs, by a vote of the collection: at each vertex, keep the edge's own
//! image or take the consistent one, whichever the other shapes' maps agree with more.
//!
//! # Why
//!
//! The threshold rule of `repair.rs` keeps the pairwise image p where the consistent image q is
//! near it and takes q elsewhere. Where the two disagree it always believes q, though q is itself
//! an estimate (read off latent bases of a low-frequency block) and is often the worse of the two
//! on an edge that was already good. Which one is right can be asked of the rest of the
//! collection without ground truth: every shape k linked to both ends gives an independent
//! estimate of where x goes, the composite `h_k = T_kj(T_ik(x))` of two pairwise maps.
//!
//! # Rule
//!
//! For an edge i → j and a vertex x of shape i, with witnesses K = { k ∉ {i, j} : the graph has
//! i → k and k → j }, score a candidate image c by the median over K of `‖v_c − v_{h_k}‖`
//! (Euclidean on shape j, as in `repair.rs`), and take q where its score is below p's by more
//! than `τ √area_j`; otherwise keep p. τ (`repair_threshold`) is the size of a difference that
//! is discretisation noise: the composites carry two maps' fine-scale errors, so between two
//! images a few edge lengths apart they cannot tell which is right, and the edge's own map
//! (Algorithm 1 at full resolution) is then kept. The median makes a minority of wrong
//! composites (a flipped limb on one witness edge) harmless. An edge without witnesses
//! (possible on a sparse graph) falls back to the threshold rule of `repair.rs` with the same τ.
//!
//! Against the threshold rule, on FAUST_r subject 1 (90 edges), measured by the one evaluator:
//! mean error 0.01117 → 0.01087, cycle error 0.00766 → 0.00610, edges worse than pairwise 38 → 22
//! (BENCHMARKS.md, "Collection stages: cycle error").

use rayon::prelude::*;

use super::repair::{repair_pointmaps, EdgeMaps, RepairReport};
use super::CyclesError;

/// The collection the vote reads: the directed edges, their pairwise and consistent point maps
/// (in edge order), and every shape's vertex positions and total area.
pub struct VoteInput<'a> {
    pub edges: &'a [(usize, usize)],
    pub pairwise: &'a [&'a [u32]],
    pub consistent: &'a [&'a [u32]],
    pub vertices: &'a [&'a [[f64; 3]]],
    pub areas: &'a [f64],
}

/// The voted point map of every edge (see the module docs); `threshold` is τ, the margin by
/// which the consistent image must agree better, and the threshold rule's τ on edges without
/// witnesses. The report's fraction is, per edge, the
/// share of source vertices that took the consistent image.
pub fn vote_pointmaps(
    input: &VoteInput<'_>,
    threshold: f64,
) -> Result<(Vec<Vec<u32>>, RepairReport), CyclesError> {
    let VoteInput {
        edges,
        pairwise,
        consistent,
        vertices,
        areas,
    } = *input;
    if !(threshold.is_finite() && threshold >= 0.0) {
        return Err(CyclesError::Parameter {
            name: "repair_threshold",
            value: threshold.to_string(),
            expected: "a finite number ≥ 0 (a fraction of the target's √area)",
        });
    }
    let e_count = edges.len();
    for (what, got) in [
        ("pairwise point maps", pairwise.len()),
        ("consistent point maps", consistent.len()),
    ] {
        if got != e_count {
            return Err(CyclesError::Length {
                what,
                expected: e_count,
                got,
            });
        }
    }
    if areas.len() != vertices.len() {
        return Err(CyclesError::Length {
            what: "shape areas",
            expected: vertices.len(),
            got: areas.len(),
        });
    }
    // Every map checked against its ends' sizes before any indexing.
    for (e, &(i, j)) in edges.iter().enumerate() {
        let (ni, nj) = match (vertices.get(i), vertices.get(j)) {
            (Some(a), Some(b)) => (a.len(), b.len()),
            _ => {
                return Err(CyclesError::Parameter {
                    name: "edge",
                    value: format!("{i} -> {j}"),
                    expected: "shape indices below the number of shapes",
                })
            }
        };
        for (what, map) in [
            ("pairwise point map", pairwise[e]),
            ("consistent point map", consistent[e]),
        ] {
            if map.len() != ni {
                return Err(CyclesError::Length {
                    what,
                    expected: ni,
                    got: map.len(),
                });
            }
            if let Some(&bad) = map.iter().find(|&&t| t as usize >= nj) {
                return Err(CyclesError::Parameter {
                    name: "point map",
                    value: bad.to_string(),
                    expected: "target vertex indices below the target's vertex count",
                });
            }
        }
    }
    let index: std::collections::HashMap<(usize, usize), usize> =
        edges.iter().enumerate().map(|(e, &ij)| (ij, e)).collect();

    let voted: Vec<Option<(Vec<u32>, f64)>> = edges
        .par_iter()
        .enumerate()
        .map(|(e, &(i, j))| {
            // Witnesses in ascending shape order, so the result does not depend on the edge order.
            let witnesses: Vec<(&[u32], &[u32])> = (0..vertices.len())
                .filter(|&k| k != i && k != j)
                .filter_map(|k| {
                    Some((
                        pairwise[*index.get(&(i, k))?],
                        pairwise[*index.get(&(k, j))?],
                    ))
                })
                .collect();
            if witnesses.is_empty() {
                return None;
            }
            let target = vertices[j];
            let margin = threshold * areas[j].max(0.0).sqrt();
            let mut hops = Vec::with_capacity(witnesses.len());
            let mut dp = Vec::with_capacity(witnesses.len());
            let mut dq = Vec::with_capacity(witnesses.len());
            let mut took = 0usize;
            let map: Vec<u32> = (0..pairwise[e].len())
                .map(|x| {
                    let (p, q) = (pairwise[e][x], consistent[e][x]);
                    if p == q {
                        return p;
                    }
                    hops.clear();
                    hops.extend(witnesses.iter().map(|(ik, kj)| kj[ik[x] as usize]));
                    let score = |c: u32, d: &mut Vec<f64>| {
                        d.clear();
                        d.extend(
                            hops.iter()
                                .map(|&h| distance(&target[c as usize], &target[h as usize])),
                        );
                        median(d)
                    };
                    if score(q, &mut dq) + margin < score(p, &mut dp) {
                        took += 1;
                        q
                    } else {
                        p
                    }
                })
                .collect();
            let fraction = if map.is_empty() {
                0.0
            } else {
                took as f64 / map.len() as f64
            };
            Some((map, fraction))
        })
        .collect();

    // Edges without witnesses: the threshold rule.
    let orphans: Vec<usize> = (0..e_count).filter(|&e| voted[e].is_none()).collect();
    let fallback_inputs: Vec<EdgeMaps> = orphans
        .iter()
        .map(|&e| EdgeMaps {
            pairwise: pairwise[e],
            consistent: consistent[e],
            target_vertices: vertices[edges[e].1],
            target_area: areas[edges[e].1],
        })
        .collect();
    let (fallback_maps, fallback_report) = repair_pointmaps(&fallback_inputs, threshold)?;
    let mut fallback = orphans.iter().zip(
        fallback_maps
            .into_iter()
            .zip(fallback_report.repaired_fraction),
    );
    let mut next = fallback.next();
    let mut maps = Vec::with_capacity(e_count);
    let mut fractions = Vec::with_capacity(e_count);
    for (e, v) in voted.into_iter().enumerate() {
        let (map, f) = match v {
            Some(mf) => mf,
            None => {
                let (&orphan, mf) = next.take().expect("every orphan has a fallback map");
                debug_assert_eq!(orphan, e);
                next = fallback.next();
                mf
            }
        };
        maps.push(map);
        fractions.push(f);
    }
    Ok((
        maps,
        RepairReport {
            repaired_fraction: fractions,
        },
    ))
}

fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The median (the mean of the two middle values for an even count); `d` is reordered.
fn median(d: &mut [f64]) -> f64 {
    let n = d.len();
    d.sort_unstable_by(f64::total_cmp);
    if n % 2 == 1 {
        d[n / 2]
    } else {
        0.5 * (d[n / 2 - 1] + d[n / 2])
    }
}

#[cfg(test)]
#[path = "repair_vote_tests.rs"]
mod tests;
