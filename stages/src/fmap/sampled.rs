//! A large shape's maps through its samples (docs/algorithm.md §2b): the pair's stages run on
//! the farthest-point samples of each shape — the rows of the full-mesh eigenbasis at the
//! samples, weighted by their cells' areas, and the exact geodesic distances between them —
//! and the final functional map is then read off at every vertex of the source
//! ([`extend_map`]).
//!
//! Why the samples and not the whole mesh: every step of a pair (point maps, Algorithm 1's
//! distortion and re-matching, the start selection) is quadratic in the vertex counts; on s
//! samples it costs what a shape of s vertices costs, whatever n. The eigenbasis stays the
//! full mesh's, so the functional maps are the full shapes' maps: the samples are only the
//! quadrature points at which they are fitted, with the cell areas as the quadrature weights
//! (they sum to the surface area, so the area scales of `lmd`/`convert` are unchanged).

use super::convert::{adjoint_scale, Spectrum};
use super::FmapError;
use crate::knn;
use crate::mesh::Mesh;
use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;

/// The eigenbasis restricted to the samples: `vectors` s × k (rows of the full basis), `mass`
/// the cells' areas, `values` the full mesh's eigenvalues.
#[derive(Debug, Clone)]
pub struct SampledBasis {
    pub values: Vec<f64>,
    pub vectors: Mat<f64>,
    pub mass: Vec<f64>,
}

impl SampledBasis {
    /// Rows `samples` of `full`, with `cell_areas` (one per sample) as their mass.
    pub fn restrict(full: &Spectrum, samples: &[u32], cell_areas: Vec<f64>) -> Self {
        assert_eq!(samples.len(), cell_areas.len(), "one cell area per sample");
        SampledBasis {
            values: full.values.to_vec(),
            vectors: super::convert::gather_rows(full.vectors, samples),
            mass: cell_areas,
        }
    }

    pub fn spectrum(&self) -> Spectrum<'_> {
        Spectrum {
            values: &self.values,
            vectors: self.vectors.as_ref(),
            mass: &self.mass,
        }
    }
}

/// Rows `rows` of a row-major f32 matrix (SHOT descriptors at the samples).
pub fn restrict_rows(m: MatRef<'_, f32>, rows: &[u32]) -> Mat<f32> {
    Mat::from_fn(rows.len(), m.ncols(), |r, c| m[(rows[r] as usize, c)])
}

/// A map between samples (source sample row → target sample row) as a map between all
/// vertices: each source vertex goes where its cell's sample goes (the initial maps' report).
pub fn extend_by_cells(
    sample_map: &[u32],
    source_nearest: &[u32],
    target_samples: &[u32],
) -> Vec<u32> {
    source_nearest
        .iter()
        .map(|&r| target_samples[sample_map[r as usize] as usize])
        .collect()
}

/// The vertex neighbours of `mesh` (CSR: offsets n + 1, neighbours sorted by index).
pub fn vertex_neighbours(mesh: &Mesh) -> (Vec<usize>, Vec<u32>) {
    let n = mesh.n_vertices();
    let edges = crate::topology::unique_edges(mesh);
    let mut degree = vec![0usize; n + 1];
    for &(a, b) in &edges {
        degree[a as usize + 1] += 1;
        degree[b as usize + 1] += 1;
    }
    for i in 0..n {
        degree[i + 1] += degree[i];
    }
    let offsets = degree;
    let mut fill = offsets.clone();
    let mut list = vec![0u32; 2 * edges.len()];
    for &(a, b) in &edges {
        list[fill[a as usize]] = b;
        fill[a as usize] += 1;
        list[fill[b as usize]] = a;
        fill[b as usize] += 1;
    }
    for i in 0..n {
        list[offsets[i]..offsets[i + 1]].sort_unstable();
    }
    (offsets, list)
}

/// The point map of the `k × k` functional map `c` at every source vertex:
/// `T(x) = argmin_y ‖(a_j/a_i) Φ_j(y) Cᵀ − Φ_i(x)‖` as `convert::fmap_to_pointmap`, found
/// without an n_i × n_j search: the nearest among the target's samples first (exact, over
/// s_j targets), then a descent over the target mesh — move to the nearest neighbour in
/// the embedding while that is nearer — which ends at a local minimum next to the sample.
///
/// `source`, `target`: the full meshes' eigenbases (areas from their own masses);
/// `target_mesh` gives the neighbours. Distances in f32 (as `PointMapSearch`), summed in f64.
pub fn extend_map(
    source: &Spectrum,
    target: &Spectrum,
    target_mesh: &Mesh,
    target_samples: &[u32],
    c: MatRef<'_, f64>,
) -> Result<Vec<u32>, FmapError> {
    let (ki, kj) = (c.nrows(), c.ncols());
    let phi_i = source.basis(ki)?;
    let phi_j = target.basis(kj)?;
    let nj = phi_j.nrows();
    if target_mesh.n_vertices() != nj {
        return Err(FmapError::MapLength {
            expected: nj,
            got: target_mesh.n_vertices(),
        });
    }
    let mut embedded = Mat::<f64>::zeros(nj, ki);
    faer::linalg::matmul::matmul(
        embedded.as_mut(),
        Accum::Replace,
        phi_j,
        c.transpose(),
        adjoint_scale(source, target),
        Par::rayon(0),
    );
    // Row-major f32 copies, so that each point's coordinates are contiguous.
    let rows32 = |m: MatRef<'_, f64>| -> Vec<f32> {
        let mut out = vec![0.0f32; m.nrows() * m.ncols()];
        out.par_chunks_mut(m.ncols())
            .enumerate()
            .for_each(|(r, row)| {
                for (c, o) in row.iter_mut().enumerate() {
                    *o = m[(r, c)] as f32;
                }
            });
        out
    };
    let targets = rows32(embedded.as_ref());
    let queries = rows32(phi_i);
    let at_samples = Mat::from_fn(target_samples.len(), ki, |r, c| {
        targets[target_samples[r] as usize * ki + c]
    });
    let queries_mat = MatRef::from_row_major_slice(&queries, phi_i.nrows(), ki);
    let start = knn::nearest_neighbors(queries_mat, at_samples.as_ref())?;
    let (offsets, neighbours) = vertex_neighbours(target_mesh);
    let dist = |q: &[f32], y: usize| -> f64 {
        let t = &targets[y * ki..(y + 1) * ki];
        q.iter()
            .zip(t)
            .map(|(&a, &b)| {
                let d = a as f64 - b as f64;
                d * d
            })
            .sum()
    };
    Ok(start
        .par_iter()
        .enumerate()
        .map(|(x, &s)| {
            let q = &queries[x * ki..(x + 1) * ki];
            let mut y = target_samples[s as usize] as usize;
            let mut best = dist(q, y);
            loop {
                let mut next = None;
                for &w in &neighbours[offsets[y]..offsets[y + 1]] {
                    let d = dist(q, w as usize);
                    if d < best {
                        best = d;
                        next = Some(w as usize);
                    }
                }
                match next {
                    Some(w) => y = w,
                    None => break y as u32,
                }
            }
        })
        .collect())
}
