//! Evaluation of a run: per edge and per method, the geodesic error against ground truth
//! (diameter- and √area-normalised), the symmetric-flip rate where a symmetric ground truth
//! exists, and the cycle error over every directed 3-cycle of the graph.

use crate::collection::Collection;
use crate::engine::{GeodesicArtifact, MapArtifact};
use crate::stages::eval;
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, OnceLock};

/// One method's point maps, one per edge in the edge order.
pub struct MethodMaps {
    pub name: String,
    pub maps: Vec<Arc<MapArtifact>>,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct EdgeEvaluation {
    pub source: String,
    pub target: String,
    pub mean_error_diameter: Option<f64>,
    pub mean_error_sqrt_area: Option<f64>,
    pub flip_rate: Option<f64>,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MethodEvaluation {
    pub mean_error_diameter: Option<f64>,
    pub mean_error_sqrt_area: Option<f64>,
    pub flip_rate: Option<f64>,
    /// Mean over all directed 3-cycles of the graph (None when it has none).
    pub cycle_error: Option<f64>,
    pub cycles: usize,
    pub edges: Vec<EdgeEvaluation>,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RunEvaluation {
    pub methods: BTreeMap<String, MethodEvaluation>,
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| s / n as f64)
}

/// Directed 3-cycles (i → j → k → i) whose three edges are all in the graph.
pub fn directed_triangles(edges: &[(usize, usize)]) -> Vec<[usize; 3]> {
    let index: HashMap<(usize, usize), usize> =
        edges.iter().enumerate().map(|(e, &p)| (p, e)).collect();
    let mut out = Vec::new();
    for (&(i, j), &e1) in &index {
        for (&(j2, k), &e2) in &index {
            if j2 != j || k == i {
                continue;
            }
            if let Some(&e3) = index.get(&(k, i)) {
                out.push([e1, e2, e3]);
            }
        }
    }
    out.sort_unstable();
    out
}

pub fn evaluate(
    collection: &Collection,
    edges: &[(usize, usize)],
    methods: &[MethodMaps],
    geodesics: &[OnceLock<Arc<GeodesicArtifact>>],
) -> Result<RunEvaluation, eval::EvalError> {
    let geo = |i: usize| geodesics[i].get();
    let triangles = directed_triangles(edges);
    let mut out = BTreeMap::new();
    for m in methods {
        let mut per_edge = Vec::with_capacity(edges.len());
        for (e, &(i, j)) in edges.iter().enumerate() {
            let (si, sj) = (&collection.shapes[i], &collection.shapes[j]);
            let mut ev = EdgeEvaluation {
                source: si.name.clone(),
                target: sj.name.clone(),
                mean_error_diameter: None,
                mean_error_sqrt_area: None,
                flip_rate: None,
            };
            if let (Some(pairs), Some(g)) =
                (collection.truth.pairs(i, j, si.mesh.n_vertices()), geo(j))
            {
                let area = sj.mesh.total_area();
                let err = eval::geodesic_error(
                    m.maps[e].map(),
                    &pairs,
                    si.mesh.n_vertices(),
                    g.matrix(),
                    g.diameter,
                    area,
                )?;
                ev.mean_error_diameter = Some(err.mean_error_diameter);
                ev.mean_error_sqrt_area = Some(err.mean_error_sqrt_area);
                if let Some(sym) = collection.symmetric_pairs(i, j) {
                    let s = eval::geodesic_error(
                        m.maps[e].map(),
                        &sym,
                        si.mesh.n_vertices(),
                        g.matrix(),
                        g.diameter,
                        area,
                    )?;
                    ev.flip_rate = Some(eval::flip_rate(&err.per_point, &s.per_point));
                }
            }
            per_edge.push(ev);
        }
        let cycle_errors: Vec<f64> = triangles
            .iter()
            .filter_map(|t| {
                let first = edges[t[0]].0;
                let g = geo(first)?;
                let maps: Vec<&[u32]> = t.iter().map(|&e| m.maps[e].map()).collect();
                eval::cycle_error(&maps, g.matrix(), g.diameter)
                    .ok()
                    .map(|(mean, _)| mean)
            })
            .collect();
        out.insert(
            m.name.clone(),
            MethodEvaluation {
                mean_error_diameter: mean(per_edge.iter().filter_map(|e| e.mean_error_diameter)),
                mean_error_sqrt_area: mean(per_edge.iter().filter_map(|e| e.mean_error_sqrt_area)),
                flip_rate: mean(per_edge.iter().filter_map(|e| e.flip_rate)),
                cycle_error: mean(cycle_errors.iter().copied()),
                cycles: cycle_errors.len(),
                edges: per_edge,
            },
        );
    }
    Ok(RunEvaluation { methods: out })
}
