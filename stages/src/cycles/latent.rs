//! Consistent latent bases (Wang, Huang & Guibas 2013; Huang, Ren, Wonka & Ovsjanikov 2020,
//! "Consistent ZoomOut") and the point maps they induce.
//!
//! # Why
//!
//! Extracting each edge's point map independently from its functional map throws away the
//! collection's consistency: even when the maps compose to the identity around every cycle,
//! the nearest-neighbour step of each edge makes its own discretisation errors. A latent basis
//! gives every shape one embedding in a shared space, and every edge's point map is read off
//! the same pair of embeddings, so the point maps inherit the consistency of the embeddings
//! (up to the nearest-neighbour discretisation).
//!
//! # Definition (our convention, see the module docs of `cycles`)
//!
//! For an edge i → j, `Φ_i C_ij ≈ Φ_j[T_ij, :]`. Latent bases `Y_i` (`k × m`) express one set of
//! `m` latent functions on every shape (`Φ_i Y_i`); pulling shape j's copy back along `T_ij` must
//! give shape i's copy, `Φ_j[T_ij, :] Y_j ≈ Φ_i Y_i`, i.e. `C_ij Y_j ≈ Y_i`. The bases minimise
//!
//! `Σ_e w_e ‖C_ij Y_j − Y_i‖²_F  subject to  Σ_i Y_iᵀ Y_i = n I`,
//!
//! whose solution is the `m` eigenvectors of the smallest eigenvalues of the `nk × nk` PSD
//! matrix `M = Σ_e w_e B_eᵀ B_e`, `B_e = [… −I (block i) … C_ij (block j) …]`:
//! `M_ii += w I`, `M_jj += w C_ijᵀ C_ij`, `M_ij −= w C_ij`, `M_ji −= w C_ijᵀ`. The eigenvectors
//! are orthonormal, so scaling them by `√n` gives the constraint (as pyFM's `equals_id = False`:
//! each `Y_i` is then close to orthonormal).
//!
//! For an exactly consistent, orthogonal collection (`C_ij = R_i R_jᵀ`) the `k` smallest
//! eigenvalues are 0 with `Y_i = R_i Z`, so `Y_i Y_jᵀ = C_ij` exactly when `m = k`
//! ([`latent_maps`]).
//!
//! The Canonical Consistent Latent Basis of the papers rotates the latent space by the
//! eigenvectors of `Σ_i Y_iᵀ Λ_i Y_i`; a rotation of the latent space moves every embedding
//! alike and leaves all nearest neighbours, hence all point maps, unchanged, so it is not
//! computed here.
//!
//! # Solvers
//!
//! Up to [`DENSE_MAX_NK`] unknowns (`n · k`) `M` is formed and diagonalised completely (exact to
//! rounding and fast at that size); above, the `m` smallest eigenpairs come from the matrix-free
//! LOBPCG of `latent_lobpcg.rs`, which never forms `M` (memory `O(n k m)` instead of
//! `O((nk)²)`). [`LatentSolver`] forces either.
//!
//! # Point maps
//!
//! `T_ij(x)` = the nearest row of `Φ_j Y_j` to row `x` of `Φ_i Y_i` (exact kNN, `knn`); an edge
//! and its reverse come from one two-way search (`knn::nearest_neighbors_both_ways`).

use super::graph::ShapeGraph;
use super::latent_lobpcg::{self, IterativeParams, LatentOperator, Preconditioner};
use super::CyclesError;
use crate::fmap::convert::gather_rows;
use crate::fmap::Spectrum;
use crate::knn;
use faer::{Accum, Mat, MatRef, Par, Side};
use rayon::prelude::*;

/// The latent bases of a collection, one `k × m` matrix per shape.
#[derive(Debug, Clone)]
pub struct LatentBases {
    pub bases: Vec<Mat<f64>>,
    /// The `m` smallest eigenvalues of `M`, ascending: `Σ_e w_e ‖C_ij y_j − y_i‖²` of each latent
    /// direction (before the `√n` scaling), zero for an exactly consistent collection.
    pub eigenvalues: Vec<f64>,
    /// LOBPCG iterations (0 for the dense solver, or when the start already met the tolerance).
    pub iterations: usize,
}

/// Largest `n · k` solved densely by [`LatentSolver::Auto`]. Measured (BENCHMARKS.md, "Latent
/// bases: dense vs iterative"): below it the complete dense eigendecomposition is about as fast
/// as LOBPCG and exact to rounding; the default collection of 10 shapes with `latent_k = 200`
/// (`n · k = 2000`) stays on the dense path, bit for bit as before.
pub const DENSE_MAX_NK: usize = 4000;

/// How [`latent_bases_with`] finds the smallest eigenpairs of `M`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LatentSolver {
    /// Dense up to [`DENSE_MAX_NK`] unknowns, LOBPCG with these parameters above (and dense
    /// whenever the LOBPCG block would be more than a quarter of `n · k`).
    Auto(IterativeParams),
    /// Form `M` and diagonalise it completely.
    Dense,
    /// Matrix-free LOBPCG (`latent_lobpcg.rs`).
    Iterative(IterativeParams),
}

impl Default for LatentSolver {
    /// [`LatentSolver::Auto`] with the iterative solver's default parameters.
    fn default() -> Self {
        LatentSolver::Auto(IterativeParams::default())
    }
}

/// The latent bases of the leading `k × k` blocks of `maps` (one per directed edge of `graph`, in
/// its edge order), `m` latent functions, optional per-edge weights (default 1), solved by
/// [`LatentSolver::Auto`].
pub fn latent_bases(
    graph: &ShapeGraph,
    maps: &[MatRef<'_, f64>],
    k: usize,
    m: usize,
    weights: Option<&[f64]>,
) -> Result<LatentBases, CyclesError> {
    latent_bases_with(graph, maps, k, m, weights, LatentSolver::default())
}

/// [`latent_bases`] with the choice of eigensolver.
pub fn latent_bases_with(
    graph: &ShapeGraph,
    maps: &[MatRef<'_, f64>],
    k: usize,
    m: usize,
    weights: Option<&[f64]>,
    solver: LatentSolver,
) -> Result<LatentBases, CyclesError> {
    let edges = graph.edges();
    if maps.len() != edges.len() {
        return Err(CyclesError::Length {
            what: "functional maps (one per directed edge)",
            expected: edges.len(),
            got: maps.len(),
        });
    }
    if let Some(w) = weights {
        if w.len() != edges.len() {
            return Err(CyclesError::Length {
                what: "edge weights (one per directed edge)",
                expected: edges.len(),
                got: w.len(),
            });
        }
        if let Some((index, &value)) = w
            .iter()
            .enumerate()
            .find(|(_, v)| !(v.is_finite() && **v >= 0.0))
        {
            return Err(CyclesError::BadWeight { index, value });
        }
    }
    if k == 0 {
        return Err(CyclesError::Parameter {
            name: "latent k",
            value: k.to_string(),
            expected: "at least 1",
        });
    }
    let n = graph.n();
    if m == 0 || m > n * k {
        return Err(CyclesError::Parameter {
            name: "latent dimension m",
            value: m.to_string(),
            expected: "between 1 and (shapes × k)",
        });
    }
    for (e, c) in maps.iter().enumerate() {
        if c.nrows() < k || c.ncols() < k {
            return Err(CyclesError::MapShape {
                edge: e,
                rows: c.nrows(),
                cols: c.ncols(),
            });
        }
        for j in 0..k {
            for i in 0..k {
                if !c[(i, j)].is_finite() {
                    return Err(CyclesError::NonFiniteMap { edge: e });
                }
            }
        }
    }
    if let LatentSolver::Iterative(p) | LatentSolver::Auto(p) = solver {
        if !(p.tolerance > 0.0 && p.tolerance < 1.0) {
            return Err(CyclesError::Parameter {
                name: "latent solver tolerance",
                value: p.tolerance.to_string(),
                expected: "in (0, 1)",
            });
        }
        if !(0.0..1.0).contains(&p.objective_tolerance) {
            return Err(CyclesError::Parameter {
                name: "consistency.latent_objective_tolerance",
                value: p.objective_tolerance.to_string(),
                expected: "in [0, 1)",
            });
        }
    }
    let guard = match solver {
        LatentSolver::Iterative(p) | LatentSolver::Auto(p) => p.guard,
        _ => IterativeParams::default().guard,
    };
    let b = latent_lobpcg::block_size(m, guard);
    let fits = 4 * b <= n * k;
    let params = match solver {
        LatentSolver::Dense => None,
        LatentSolver::Auto(_) if n * k <= DENSE_MAX_NK || !fits => None,
        LatentSolver::Auto(p) => Some(p),
        LatentSolver::Iterative(_) if !fits => {
            return Err(CyclesError::Parameter {
                name: "latent dimension m",
                value: m.to_string(),
                expected: "small enough for the iterative solver: 4 (m + guard) ≤ shapes × k",
            })
        }
        LatentSolver::Iterative(p) => Some(p),
    };
    match params {
        None => dense(graph, maps, k, m, weights),
        Some(p) => {
            let op = LatentOperator::new(graph, maps, k, weights);
            let pre = Preconditioner::new(p.preconditioner, &op, graph, maps, weights)?;
            let start = latent_lobpcg::start_block(graph, maps, k, b);
            let eig = latent_lobpcg::lobpcg(&op, &pre, start, m, &p)?;
            let scale = (n as f64).sqrt();
            Ok(LatentBases {
                bases: eig.vectors.iter().map(|v| v * faer::Scale(scale)).collect(),
                eigenvalues: eig.values,
                iterations: eig.iterations,
            })
        }
    }
}

/// The dense solver: `M` formed and diagonalised completely.
fn dense(
    graph: &ShapeGraph,
    maps: &[MatRef<'_, f64>],
    k: usize,
    m: usize,
    weights: Option<&[f64]>,
) -> Result<LatentBases, CyclesError> {
    let edges = graph.edges();
    let n = graph.n();
    // CᵀC per edge in parallel (the only k³ work besides the eigensolver).
    let gram: Vec<Mat<f64>> = maps
        .par_iter()
        .map(|c| {
            let b = c.submatrix(0, 0, k, k);
            let mut g = Mat::zeros(k, k);
            faer::linalg::matmul::matmul(&mut g, Accum::Replace, b.transpose(), b, 1.0, Par::Seq);
            g
        })
        .collect();
    let mut big = Mat::<f64>::zeros(n * k, n * k);
    for (e, &(i, j)) in edges.iter().enumerate() {
        let w = weights.map_or(1.0, |w| w[e]);
        let c = maps[e].submatrix(0, 0, k, k);
        for a in 0..k {
            big[(i * k + a, i * k + a)] += w;
        }
        for b in 0..k {
            for a in 0..k {
                big[(j * k + a, j * k + b)] += w * gram[e][(a, b)];
                big[(i * k + a, j * k + b)] -= w * c[(a, b)];
                big[(j * k + b, i * k + a)] -= w * c[(a, b)];
            }
        }
    }
    let evd = big
        .self_adjoint_eigen(Side::Lower)
        .map_err(|_| CyclesError::Eigen)?;
    let (s, u) = (evd.S(), evd.U());
    // faer returns the eigenvalues in ascending order.
    let scale = (n as f64).sqrt();
    let bases = (0..n)
        .map(|i| Mat::from_fn(k, m, |a, c| scale * u[(i * k + a, c)]))
        .collect();
    Ok(LatentBases {
        bases,
        eigenvalues: (0..m).map(|c| s[c]).collect(),
        iterations: 0,
    })
}

/// The functional maps the latent bases imply, `Y_i Y_jᵀ` per edge (`k × k`): equal to the
/// input maps for an exactly consistent orthogonal collection with `m = k`, and exactly
/// consistent for any bases whose `Y_j` have orthonormal columns (`Y_i Y_jᵀ Y_j Y_lᵀ = Y_i Y_lᵀ`).
pub fn latent_maps(graph: &ShapeGraph, latent: &LatentBases) -> Vec<Mat<f64>> {
    graph
        .edges()
        .par_iter()
        .map(|&(i, j)| {
            let (yi, yj) = (&latent.bases[i], &latent.bases[j]);
            let mut c = Mat::zeros(yi.nrows(), yj.nrows());
            faer::linalg::matmul::matmul(&mut c, Accum::Replace, yi, yj.transpose(), 1.0, Par::Seq);
            c
        })
        .collect()
}

/// Each shape's latent embedding `Φ_i[rows, :k] Y_i` (`rows` all vertices when `None`).
pub fn latent_embeddings(
    spectra: &[Spectrum<'_>],
    latent: &LatentBases,
    rows: Option<&[Vec<u32>]>,
) -> Result<Vec<Mat<f64>>, CyclesError> {
    if spectra.len() != latent.bases.len() {
        return Err(CyclesError::Length {
            what: "eigenbases (one per shape)",
            expected: latent.bases.len(),
            got: spectra.len(),
        });
    }
    if let Some(r) = rows {
        if r.len() != spectra.len() {
            return Err(CyclesError::Length {
                what: "vertex subsets (one per shape)",
                expected: spectra.len(),
                got: r.len(),
            });
        }
    }
    spectra
        .par_iter()
        .zip(&latent.bases)
        .enumerate()
        .map(|(i, (s, y))| {
            let phi = s.basis(y.nrows())?;
            let subset;
            let phi = match rows {
                None => phi,
                Some(r) => {
                    if let Some(&v) = r[i].iter().find(|&&v| v as usize >= phi.nrows()) {
                        return Err(CyclesError::Fmap(crate::fmap::FmapError::MapIndex {
                            index: v,
                            n: phi.nrows(),
                        }));
                    }
                    subset = gather_rows(phi, &r[i]);
                    subset.as_ref()
                }
            };
            let mut e = Mat::zeros(phi.nrows(), y.ncols());
            faer::linalg::matmul::matmul(&mut e, Accum::Replace, phi, y, 1.0, Par::Seq);
            Ok(e)
        })
        .collect()
}

/// `T_ij(x)` = the nearest row of `embeddings[j]` to row `x` of `embeddings[i]`, per edge of
/// `graph` in its order. Indices are rows of the embeddings (vertices, or positions in the
/// subsets the embeddings were built on).
pub fn latent_pointmaps(
    graph: &ShapeGraph,
    embeddings: &[Mat<f64>],
) -> Result<Vec<Vec<u32>>, CyclesError> {
    if embeddings.len() != graph.n() {
        return Err(CyclesError::Length {
            what: "latent embeddings (one per shape)",
            expected: graph.n(),
            got: embeddings.len(),
        });
    }
    // Edges one after another: each search is parallel inside and holds n × block scores. An
    // edge and its reverse search the same two embeddings, each way: one two-way search serves
    // both (the same answers, one GEMM instead of two).
    let edges = graph.edges();
    let index: std::collections::HashMap<(usize, usize), usize> =
        edges.iter().enumerate().map(|(e, &ij)| (ij, e)).collect();
    let mut maps: Vec<Option<Vec<u32>>> = vec![None; edges.len()];
    for (e, &(i, j)) in edges.iter().enumerate() {
        if maps[e].is_some() {
            continue;
        }
        let (a, b) = (embeddings[i].as_ref(), embeddings[j].as_ref());
        match index.get(&(j, i)) {
            Some(&r) if r != e => {
                let (forward, reverse) = knn::nearest_neighbors_both_ways(a, b)?;
                maps[e] = Some(forward);
                maps[r] = Some(reverse);
            }
            _ => maps[e] = Some(knn::nearest_neighbors(a, b)?),
        }
    }
    Ok(maps.into_iter().flatten().collect())
}

/// The consistent point maps of functional maps: latent bases of their leading `k × k` blocks
/// with `m` latent functions ([`LatentSolver::Auto`], the iterative solver stopping at
/// `objective_tolerance`), then [`latent_pointmaps`] on the full shapes.
pub fn consistent_pointmaps(
    graph: &ShapeGraph,
    maps: &[MatRef<'_, f64>],
    spectra: &[Spectrum<'_>],
    k: usize,
    m: usize,
    objective_tolerance: f64,
) -> Result<Vec<Vec<u32>>, CyclesError> {
    let solver = LatentSolver::Auto(IterativeParams {
        objective_tolerance,
        ..IterativeParams::default()
    });
    let latent = latent_bases_with(graph, maps, k, m, None, solver)?;
    let embeddings = latent_embeddings(spectra, &latent, None)?;
    latent_pointmaps(graph, &embeddings)
}
