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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eigen::{eigenbasis, EigenParams};
    use crate::fmap::convert::{fmap_to_pointmap, pointmap_to_fmap};
    use crate::geodesic::farthest_point_samples;
    use crate::primitives;

    fn basis(mesh: &Mesh, k: usize) -> crate::Eigenbasis {
        eigenbasis(
            mesh,
            &EigenParams {
                k,
                ..Default::default()
            },
        )
        .unwrap()
    }

    fn spectrum(b: &crate::Eigenbasis) -> Spectrum<'_> {
        Spectrum {
            values: &b.values,
            vectors: b.vectors.as_ref(),
            mass: &b.mass,
        }
    }

    /// The extension finds what the exact n_i × n_j search finds, from the samples and a
    /// descent: the identity map of a shape onto itself, and the map of a stretched copy.
    #[test]
    fn extension_agrees_with_the_full_search() {
        let mesh = primitives::icosphere(3);
        let k = 30;
        let b = basis(&mesh, k);
        let s = spectrum(&b);
        let samples = farthest_point_samples(&mesh, 120);
        let identity = Mat::<f64>::identity(k, k);
        let map = extend_map(&s, &s, &mesh, &samples, identity.as_ref()).unwrap();
        let n = mesh.n_vertices();
        let fixed = (0..n).filter(|&x| map[x] == x as u32).count();
        assert_eq!(fixed, n, "a shape onto itself by the identity map");

        // A stretched copy (same numbering): its map from the true correspondence, then
        // its point map by the full search and by the extension.
        let stretched = mesh
            .map_vertices(|p| [1.3 * p[0], p[1], 0.8 * p[2]])
            .unwrap();
        let bt = basis(&stretched, k);
        let t = spectrum(&bt);
        let truth: Vec<u32> = (0..n as u32).collect();
        let c = pointmap_to_fmap(&s, &t, &truth, k, k).unwrap();
        let full = fmap_to_pointmap(&s, &t, c.as_ref(), None).unwrap();
        let tsamples = farthest_point_samples(&stretched, 120);
        let ext = extend_map(&s, &t, &stretched, &tsamples, c.as_ref()).unwrap();
        let same = (0..n).filter(|&x| full[x] == ext[x]).count();
        assert!(same as f64 >= 0.97 * n as f64, "{same} of {n} agree");
    }

    #[test]
    fn restriction_and_cells() {
        let mesh = primitives::icosphere(2);
        let b = basis(&mesh, 10);
        let s = spectrum(&b);
        let samples = vec![3u32, 7, 11];
        let r = SampledBasis::restrict(&s, &samples, vec![1.0, 2.0, 3.0]);
        let rs = r.spectrum();
        assert_eq!((rs.n_vertices(), rs.k()), (3, 10));
        assert_eq!(rs.vectors[(1, 4)], s.vectors[(7, 4)]);
        assert_eq!(rs.mass, &[1.0, 2.0, 3.0]);
        let m = Mat::from_fn(12, 2, |r, c| (r * 2 + c) as f32);
        assert_eq!(restrict_rows(m.as_ref(), &samples)[(2, 1)], 23.0);
        // Vertices 0, 1 in cell 0, vertex 2 in cell 1; sample map 0 → 1, 1 → 0.
        assert_eq!(extend_by_cells(&[1, 0], &[0, 0, 1], &[5, 9]), vec![9, 9, 5]);
        let (off, nb) = vertex_neighbours(&mesh);
        assert_eq!(off.len(), mesh.n_vertices() + 1);
        assert!((0..mesh.n_vertices()).all(|v| (5..=6).contains(&(off[v + 1] - off[v]))));
        assert!(nb[off[0]..off[1]].windows(2).all(|w| w[0] < w[1]));
    }
}
