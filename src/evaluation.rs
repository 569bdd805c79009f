//! Evaluation of a run: per edge and per method, the geodesic error against ground truth
//! (diameter- and √area-normalised), the symmetric-flip rate where a symmetric ground truth
//! exists, the cycle error over every directed 3-cycle of the graph (each cycle's value kept),
//! and the CQC curve of each method (fraction of ground-truth points within each error).

use crate::collection::Collection;
use crate::engine::{GeodesicArtifact, MapArtifact};
use crate::stages::cycles::{self, ShapeGraph};
use crate::stages::eval;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, OnceLock};

/// The method the others are compared with edge by edge ([`EdgeComparison`]).
pub const PAIRWISE: &str = "pairwise";
/// The initial maps, as a method.
pub const INITIAL: &str = "initial";
/// The consistency refinement's point maps, as a method.
pub const REFINED: &str = "refined";
/// Consistent ZoomOut's maps, as a method. A method's name is written here and not taken from
/// its stage's marker: it names output folders (`maps/<method>/`) and report columns, which a
/// renamed stage must not move.
pub const CONSISTENT_ZOOMOUT: &str = "consistent_zoomout";

/// One method's point maps, one per edge in the edge order.
#[derive(Clone)]
pub struct MethodMaps {
    pub name: String,
    pub maps: Vec<Arc<MapArtifact>>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct EdgeEvaluation {
    pub source: String,
    pub target: String,
    pub mean_error_diameter: Option<f64>,
    pub mean_error_sqrt_area: Option<f64>,
    pub flip_rate: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct MethodEvaluation {
    pub mean_error_diameter: Option<f64>,
    pub mean_error_sqrt_area: Option<f64>,
    pub flip_rate: Option<f64>,
    /// Mean over all directed 3-cycles of the graph (None when it has none).
    pub cycle_error: Option<f64>,
    pub cycles: usize,
    /// Fraction of all ground-truth points (pooled over edges) whose diameter-normalised error
    /// is at most each of [`RunEvaluation::cqc_thresholds`]; None without ground truth.
    pub cqc: Option<Vec<f64>>,
    pub edges: Vec<EdgeEvaluation>,
    /// Every directed 3-cycle's error (mean over the first shape's vertices, diameter-normalised).
    pub cycle_errors: Vec<CycleEvaluation>,
    /// Mean cycle error over the cycles of the graph's cycle-consistency basis (the minimum-depth
    /// root's fundamental cycles, oriented along the directed edges): on a graph that is not
    /// complete these are the cycles that exist, of any length.
    pub basis_cycle_error: Option<f64>,
    pub basis_cycle_errors: Vec<BasisCycleEvaluation>,
    /// Edge by edge against the `pairwise` method (None for `pairwise` itself, when the run has
    /// no pairwise method, or without ground truth).
    pub versus_pairwise: Option<EdgeComparison>,
}

/// How many edges a method made better or worse than the pairwise maps it started from.
///
/// A collection stage should repair the edges that need it and leave good ones alone; the
/// mean error alone hides a method that improves bad edges while spending accuracy on good
/// ones, so the counts are reported beside it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct EdgeComparison {
    /// Mean error lower than the pairwise map's by more than [`EdgeComparison::TOLERANCE`].
    pub better: usize,
    /// Mean error higher than the pairwise map's by more than the tolerance.
    pub worse: usize,
    /// Within the tolerance (identical maps included).
    pub same: usize,
    /// The largest increase over pairwise on one edge (0 when none got worse).
    pub worst_increase: f64,
}

impl EdgeComparison {
    /// Differences below this (diameter-normalised mean error) count as unchanged: a few
    /// vertices moving to an equally good neighbour.
    pub const TOLERANCE: f64 = 1e-5;

    /// Compares `method`'s per-edge errors with `pairwise`'s (same edge order); None when no
    /// edge has an error in both.
    pub fn of(method: &[EdgeEvaluation], pairwise: &[EdgeEvaluation]) -> Option<EdgeComparison> {
        let mut c = EdgeComparison {
            better: 0,
            worse: 0,
            same: 0,
            worst_increase: 0.0,
        };
        for (m, p) in method.iter().zip(pairwise) {
            let (Some(m), Some(p)) = (m.mean_error_diameter, p.mean_error_diameter) else {
                continue;
            };
            let d = m - p;
            if d > Self::TOLERANCE {
                c.worse += 1;
                c.worst_increase = c.worst_increase.max(d);
            } else if d < -Self::TOLERANCE {
                c.better += 1;
            } else {
                c.same += 1;
            }
        }
        (c.better + c.worse + c.same > 0).then_some(c)
    }
}

/// The composite map around one cycle of the basis.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct BasisCycleEvaluation {
    /// The shapes in the order the cycle visits them (it returns to the first).
    pub shapes: Vec<String>,
    pub error: f64,
}

/// The composite map around one directed 3-cycle.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct CycleEvaluation {
    /// The shapes in the order the cycle visits them (it returns to the first).
    pub shapes: [String; 3],
    pub error: f64,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RunEvaluation {
    /// The error radii of every method's `cqc` curve.
    pub cqc_thresholds: Vec<f64>,
    pub methods: BTreeMap<String, MethodEvaluation>,
}

/// CQC radii: 0 to 0.25 of the diameter in 101 steps (the range of the paper's curves).
pub fn cqc_thresholds() -> Vec<f64> {
    (0..=100).map(|i| 0.0025 * i as f64).collect()
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| s / n as f64)
}

/// The basis cycles of the graph as directed edge-index lists in traversal order (empty when
/// the graph has none, or one of them cannot be traversed along the directed edges).
pub fn basis_cycles(n_shapes: usize, edges: &[(usize, usize)]) -> Vec<Vec<usize>> {
    let Ok(graph) = ShapeGraph::new(n_shapes, edges.to_vec()) else {
        return Vec::new();
    };
    let basis = cycles::cycle_basis(&graph);
    let chosen: Vec<cycles::Cycle> = basis.min.iter().map(|&c| basis.sup[c].clone()).collect();
    let ones = vec![1.0; chosen.len()];
    cycles::orient(&graph, &chosen, &ones)
        .map(|w| w.into_iter().map(|c| c.edges).collect())
        .unwrap_or_default()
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

/// The shapes whose geodesic matrices the evaluation of any method reads: every edge's target
/// when there is ground truth, and the first shape of every 3-cycle and basis cycle.
pub fn geodesics_read(collection: &Collection, edges: &[(usize, usize)]) -> Vec<usize> {
    let mut out: Vec<usize> = Vec::new();
    if collection.truth.is_known() {
        out.extend(edges.iter().map(|&(_, j)| j));
    }
    out.extend(directed_triangles(edges).iter().map(|t| edges[t[0]].0));
    out.extend(
        basis_cycles(collection.shapes.len(), edges)
            .iter()
            .filter_map(|c| c.first().map(|&e| edges[e].0)),
    );
    out.sort_unstable();
    out.dedup();
    out
}

/// Evaluates every method (uncached: [`evaluate_method`] for each, then each against
/// `pairwise`). `Engine::evaluation` caches the per-method part, and [`assemble`] finishes it.
pub fn evaluate(
    collection: &Collection,
    edges: &[(usize, usize)],
    methods: &[MethodMaps],
    geodesics: &[OnceLock<Arc<GeodesicArtifact>>],
) -> Result<RunEvaluation, eval::EvalError> {
    let geo = |i: usize| geodesics[i].get().map(|g| g.as_ref());
    let mut out = Vec::with_capacity(methods.len());
    for m in methods {
        let maps: Vec<&[u32]> = m.maps.iter().map(|a| a.map()).collect();
        out.push((
            m.name.clone(),
            evaluate_method(collection, edges, &maps, &geo)?,
        ));
    }
    Ok(assemble(out))
}

/// The run's evaluation from each method's: the CQC radii and each method edge by edge
/// against `pairwise`.
pub fn assemble(methods: Vec<(String, MethodEvaluation)>) -> RunEvaluation {
    let mut out: BTreeMap<String, MethodEvaluation> = methods.into_iter().collect();
    if let Some(pairwise) = out.get(PAIRWISE).map(|p| p.edges.clone()) {
        for (name, m) in out.iter_mut() {
            if name != PAIRWISE {
                m.versus_pairwise = EdgeComparison::of(&m.edges, &pairwise);
            }
        }
    }
    RunEvaluation {
        cqc_thresholds: cqc_thresholds(),
        methods: out,
    }
}

/// One method's evaluation (`versus_pairwise` left empty: [`assemble`] fills it), from its
/// point maps (one per edge, canonical indices) and the shapes' geodesic matrices.
pub fn evaluate_method<'g>(
    collection: &Collection,
    edges: &[(usize, usize)],
    maps: &[&[u32]],
    geo: &dyn Fn(usize) -> Option<&'g GeodesicArtifact>,
) -> Result<MethodEvaluation, eval::EvalError> {
    let triangles = directed_triangles(edges);
    let basis = basis_cycles(collection.shapes.len(), edges);
    let thresholds = cqc_thresholds();
    let mut per_edge = Vec::with_capacity(edges.len());
    let mut pooled: Vec<f64> = Vec::new();
    for (e, &(i, j)) in edges.iter().enumerate() {
        let (si, sj) = (&collection.shapes[i], &collection.shapes[j]);
        let mut ev = EdgeEvaluation {
            source: si.name.clone(),
            target: sj.name.clone(),
            mean_error_diameter: None,
            mean_error_sqrt_area: None,
            flip_rate: None,
        };
        if let (Some(pairs), Some(g)) = (collection.truth.pairs(i, j), geo(j)) {
            let area = sj.mesh.total_area();
            let err = eval::geodesic_error(
                maps[e],
                &pairs,
                si.mesh.n_vertices(),
                g.matrix(),
                g.diameter,
                area,
            )?;
            ev.mean_error_diameter = Some(err.mean_error_diameter);
            pooled.extend(err.per_point.iter().copied());
            ev.mean_error_sqrt_area = Some(err.mean_error_sqrt_area);
            if let Some(sym) = collection.symmetric_pairs(i, j) {
                let s = eval::geodesic_error(
                    maps[e],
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
    let cycle_errors: Vec<CycleEvaluation> = triangles
        .iter()
        .filter_map(|t| {
            let first = edges[t[0]].0;
            let g = geo(first)?;
            let cycle: Vec<&[u32]> = t.iter().map(|&e| maps[e]).collect();
            let (error, _) = eval::cycle_error(&cycle, g.matrix(), g.diameter).ok()?;
            let name = |e: usize| collection.shapes[edges[e].0].name.clone();
            Some(CycleEvaluation {
                shapes: [name(t[0]), name(t[1]), name(t[2])],
                error,
            })
        })
        .collect();
    let basis_cycle_errors: Vec<BasisCycleEvaluation> = basis
        .iter()
        .filter_map(|c| {
            let g = geo(edges[c[0]].0)?;
            let cycle: Vec<&[u32]> = c.iter().map(|&e| maps[e]).collect();
            let (error, _) = eval::cycle_error(&cycle, g.matrix(), g.diameter).ok()?;
            Some(BasisCycleEvaluation {
                shapes: c
                    .iter()
                    .map(|&e| collection.shapes[edges[e].0].name.clone())
                    .collect(),
                error,
            })
        })
        .collect();
    Ok(MethodEvaluation {
        mean_error_diameter: mean(per_edge.iter().filter_map(|e| e.mean_error_diameter)),
        mean_error_sqrt_area: mean(per_edge.iter().filter_map(|e| e.mean_error_sqrt_area)),
        flip_rate: mean(per_edge.iter().filter_map(|e| e.flip_rate)),
        cycle_error: mean(cycle_errors.iter().map(|c| c.error)),
        cycles: cycle_errors.len(),
        cqc: (!pooled.is_empty()).then(|| eval::cqc_curve(&pooled, &thresholds)),
        edges: per_edge,
        cycle_errors,
        basis_cycle_error: mean(basis_cycle_errors.iter().map(|c| c.error)),
        basis_cycle_errors,
        versus_pairwise: None,
    })
}
