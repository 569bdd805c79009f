//! Consistent ZoomOut (Huang, Ren, Wonka & Ovsjanikov, "Consistent ZoomOut: Efficient Spectral
//! Map Synchronization", SGP 2020): ZoomOut on a whole collection at once, the strongest
//! published baseline for cycle error.
//!
//! Pairwise ZoomOut alternates "functional map of size k from the point map" and "point map from
//! the functional map" while k grows. Consistent ZoomOut replaces the second step by the
//! latent-basis extraction of `latent.rs`: at each size k the functional maps of all edges give
//! consistent latent bases with `m = ⌊latent_ratio · k⌋` functions, and every edge's new point
//! map is the nearest neighbour between the two shapes' latent embeddings.
//!
//! Defaults follow the authors' Python port (pyFM's `FMN.zoomout_refine`): step 1, latent
//! dimension 0.9 k, a 1000-vertex farthest-point subsample for the intermediate point maps
//! (the last one is on all vertices). The range 20 → 100 is that of our pairwise ZoomOut
//! (pyFM's refinement defaults). One default differs, by measurement: pyFM symmetrises each
//! pair of opposite maps before every extraction ("isometric": the less orthogonal of
//! `C_ij`, `C_ji` becomes the other's transpose); that keeps whichever is more orthogonal,
//! which is not whichever is right, and on FAUST_r subject 0 it cost accuracy (mean error
//! 0.0160 → 0.0120 and cycle error 0.0179 → 0.0076 without it; on the small synthetic
//! pipeline collection 0.156 → 0.007), so `isometric` is off by default. Two simplifications,
//! both stated: edges are weighted uniformly (pyFM's `weight_type = "adjacency"`, not the ICSM
//! linear program), and the latent space is not rotated into the canonical basis (which leaves
//! the point maps unchanged, see `latent.rs`).

use super::graph::ShapeGraph;
use super::latent::{latent_bases, latent_embeddings, latent_pointmaps};
use super::CyclesError;
use crate::fmap::convert::{gather_rows, pointmap_to_fmap};
use crate::fmap::Spectrum;
use crate::stage::Stage;
use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConsistentZoomOutParams {
    /// Functional-map size of the first latent extraction.
    pub k_init: usize,
    /// Size of the last one (and of the returned functional maps).
    pub k_final: usize,
    pub step: usize,
    /// Latent dimension as a fraction of the current size: `m = ⌊latent_ratio · k⌋` (≥ 1).
    pub latent_ratio: f64,
    /// Vertices per shape (farthest-point sample) for the intermediate point maps; 0 = all.
    pub subsample: usize,
    /// Replace the less orthogonal map of each pair (i → j, j → i) by the other's transpose
    /// before each extraction (Consistent ZoomOut-iso, pyFM's default; off here, see the
    /// module docs).
    pub isometric: bool,
}

impl Default for ConsistentZoomOutParams {
    fn default() -> Self {
        ConsistentZoomOutParams {
            k_init: 20,
            k_final: 100,
            step: 1,
            latent_ratio: 0.9,
            subsample: 1000,
            isometric: false,
        }
    }
}

/// Stage marker: Consistent ZoomOut over the collection.
pub struct ConsistentZoomOutStage;
impl Stage for ConsistentZoomOutStage {
    const NAME: &'static str = "consistent_zoomout";
    // 2: point maps by the scale-aware extraction, `isometric` in the unit-area frame.
    const VERSION: u32 = 2;
    type Params = ConsistentZoomOutParams;
}

#[derive(Debug, Clone)]
pub struct ConsistentZoomOutReport {
    /// `k_final × k_final` functional maps of the final point maps, per edge.
    pub maps: Vec<Mat<f64>>,
    /// The final point maps (all vertices), per edge.
    pub pointmaps: Vec<Vec<u32>>,
    /// The sizes k visited, in order.
    pub sizes: Vec<usize>,
    /// Per size, the sum of the `m` smallest eigenvalues of the latent problem, divided by m:
    /// the mean inconsistency per latent direction (0 for a consistent collection).
    pub latent_residual: Vec<f64>,
}

fn check(params: &ConsistentZoomOutParams) -> Result<(), CyclesError> {
    let bad = |name: &'static str, value: String, expected: &'static str| {
        Err(CyclesError::Parameter {
            name,
            value,
            expected,
        })
    };
    if params.k_init == 0 || params.k_final < params.k_init {
        return bad(
            "consistent_zoomout.k_init / k_final",
            format!("{} / {}", params.k_init, params.k_final),
            "0 < k_init <= k_final",
        );
    }
    if params.step == 0 {
        return bad("consistent_zoomout.step", "0".into(), "at least 1");
    }
    if !(params.latent_ratio > 0.0 && params.latent_ratio <= 1.0) {
        return bad(
            "consistent_zoomout.latent_ratio",
            params.latent_ratio.to_string(),
            "in (0, 1]",
        );
    }
    if params.subsample != 0 && params.subsample < params.k_final {
        return bad(
            "consistent_zoomout.subsample",
            params.subsample.to_string(),
            "0 (all vertices) or at least k_final (the least-squares fits need that many rows)",
        );
    }
    Ok(())
}

/// Farthest-point sample of `count` vertices (all when `count >= points.len()`), Euclidean,
/// from vertex 0, ties to the smallest index: deterministic, and evenly spread for the
/// least-squares fits of the intermediate functional maps.
pub fn farthest_point_sample(points: &[[f64; 3]], count: usize) -> Vec<u32> {
    let n = points.len();
    if count >= n {
        return (0..n as u32).collect();
    }
    let mut chosen = Vec::with_capacity(count);
    let mut nearest = vec![f64::INFINITY; n];
    let mut next = 0usize;
    while chosen.len() < count {
        chosen.push(next as u32);
        let p = points[next];
        let mut best = (f64::NEG_INFINITY, 0usize);
        for (v, q) in points.iter().enumerate() {
            let d = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2);
            if d < nearest[v] {
                nearest[v] = d;
            }
            if nearest[v] > best.0 {
                best = (nearest[v], v);
            }
        }
        next = best.1;
    }
    chosen
}

fn orthogonality_defect(c: MatRef<'_, f64>) -> f64 {
    let mut g = Mat::zeros(c.ncols(), c.ncols());
    faer::linalg::matmul::matmul(&mut g, Accum::Replace, c.transpose(), c, 1.0, Par::Seq);
    let mut s = 0.0;
    for j in 0..g.ncols() {
        for i in 0..g.nrows() {
            let v = g[(i, j)] - if i == j { 1.0 } else { 0.0 };
            s += v * v;
        }
    }
    s
}

/// For each pair of opposite edges, the less orthogonal map becomes the other's transpose, in
/// the unit-area frame (`area_frame.rs`): `C̃_ji = C̃_ijᵀ`, so `C_ji = s_ji² C_ijᵀ` with
/// `s_ji = √(a_j / a_i)` the edge's scale.
fn symmetrise(graph: &ShapeGraph, scales: &[f64], maps: &mut [Mat<f64>]) {
    let defects: Vec<f64> = maps
        .par_iter()
        .zip(scales)
        .map(|(c, &s)| orthogonality_defect((c * faer::Scale(1.0 / s)).as_ref()))
        .collect();
    for (e, &(i, j)) in graph.edges().iter().enumerate() {
        if let Some(r) = graph.edge_index(j, i) {
            if e < r {
                if defects[e] <= defects[r] {
                    maps[r] = maps[e].transpose() * faer::Scale(scales[r] * scales[r]);
                } else {
                    maps[e] = maps[r].transpose() * faer::Scale(scales[e] * scales[e]);
                }
            }
        }
    }
}

/// Least-squares functional maps of size `k` from point maps between the subsets:
/// `C_ij = argmin ‖Φ_i[S_i, :k] C − Φ_j[S_j[T_ij], :k]‖`, one QR per source shape.
fn fmaps_on_subsets(
    graph: &ShapeGraph,
    spectra: &[Spectrum<'_>],
    subsets: &[Vec<u32>],
    maps: &[Vec<u32>],
    k: usize,
) -> Result<Vec<Mat<f64>>, CyclesError> {
    use faer::linalg::solvers::SolveLstsq;
    let qrs: Vec<faer::linalg::solvers::Qr<f64>> = spectra
        .par_iter()
        .zip(subsets)
        .map(|(s, sub)| Ok(gather_rows(s.basis(k)?, sub).qr()))
        .collect::<Result<_, CyclesError>>()?;
    graph
        .edges()
        .par_iter()
        .zip(maps)
        .map(|(&(i, j), t)| {
            let full: Vec<u32> = t.iter().map(|&p| subsets[j][p as usize]).collect();
            let mut rhs = gather_rows(spectra[j].basis(k)?, &full);
            qrs[i].solve_lstsq_in_place(rhs.as_mut());
            Ok(rhs.subrows(0, k).to_owned())
        })
        .collect()
}

/// Runs Consistent ZoomOut from `initial` point maps (one per edge of `graph`, all vertices),
/// with `samples[i]` the vertex subset of shape i for the intermediate steps (from
/// [`farthest_point_sample`]; `None` or `subsample = 0`: all vertices).
pub fn consistent_zoomout(
    graph: &ShapeGraph,
    spectra: &[Spectrum<'_>],
    initial: &[&[u32]],
    samples: Option<&[Vec<u32>]>,
    params: &ConsistentZoomOutParams,
) -> Result<ConsistentZoomOutReport, CyclesError> {
    check(params)?;
    let edges = graph.edges();
    if spectra.len() != graph.n() {
        return Err(CyclesError::Length {
            what: "eigenbases (one per shape)",
            expected: graph.n(),
            got: spectra.len(),
        });
    }
    if initial.len() != edges.len() {
        return Err(CyclesError::Length {
            what: "initial point maps (one per directed edge)",
            expected: edges.len(),
            got: initial.len(),
        });
    }
    for s in spectra {
        s.basis(params.k_final)?;
    }
    let samples = match samples {
        Some(s) if params.subsample != 0 => {
            if s.len() != graph.n() {
                return Err(CyclesError::Length {
                    what: "vertex subsamples (one per shape)",
                    expected: graph.n(),
                    got: s.len(),
                });
            }
            Some(s)
        }
        _ => None,
    };
    let mut sizes = Vec::new();
    let mut k = params.k_init;
    loop {
        sizes.push(k);
        if k >= params.k_final {
            break;
        }
        k = (k + params.step).min(params.k_final);
    }
    let mut c: Vec<Mat<f64>> = edges
        .par_iter()
        .zip(initial)
        .map(|(&(i, j), t)| {
            Ok(pointmap_to_fmap(
                &spectra[i],
                &spectra[j],
                t,
                sizes[0],
                sizes[0],
            )?)
        })
        .collect::<Result<_, CyclesError>>()?;
    let areas: Vec<f64> = spectra.iter().map(|s| s.mass.iter().sum()).collect();
    let scales = super::area_frame::edge_scales(graph, &areas)?;
    let mut latent_residual = Vec::with_capacity(sizes.len());
    let mut pointmaps = Vec::new();
    for (step, &k) in sizes.iter().enumerate() {
        if params.isometric {
            symmetrise(graph, &scales, &mut c);
        }
        let m = ((params.latent_ratio * k as f64).floor() as usize).max(1);
        let refs: Vec<MatRef<'_, f64>> = c.iter().map(|x| x.as_ref()).collect();
        let latent = latent_bases(graph, &refs, k, m, None)?;
        latent_residual.push(latent.eigenvalues.iter().sum::<f64>() / m as f64);
        let next = sizes.get(step + 1).copied();
        match (next, samples) {
            (Some(next), Some(sub)) => {
                let emb = latent_embeddings(spectra, &latent, Some(sub))?;
                let t = latent_pointmaps(graph, &emb)?;
                c = fmaps_on_subsets(graph, spectra, sub, &t, next)?;
            }
            (Some(next), None) => {
                let emb = latent_embeddings(spectra, &latent, None)?;
                let t = latent_pointmaps(graph, &emb)?;
                c = fmaps_full(graph, spectra, &t, next)?;
            }
            (None, _) => {
                let emb = latent_embeddings(spectra, &latent, None)?;
                pointmaps = latent_pointmaps(graph, &emb)?;
                c = fmaps_full(graph, spectra, &pointmaps, k)?;
            }
        }
    }
    Ok(ConsistentZoomOutReport {
        maps: c,
        pointmaps,
        sizes,
        latent_residual,
    })
}

fn fmaps_full(
    graph: &ShapeGraph,
    spectra: &[Spectrum<'_>],
    maps: &[Vec<u32>],
    k: usize,
) -> Result<Vec<Mat<f64>>, CyclesError> {
    graph
        .edges()
        .par_iter()
        .zip(maps)
        .map(|(&(i, j), t)| Ok(pointmap_to_fmap(&spectra[i], &spectra[j], t, k, k)?))
        .collect()
}
