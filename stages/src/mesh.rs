//! The triangle mesh every stage works on.
//!
//! A `Mesh` is validated on construction (indices in range, finite coordinates, at least one
//! face), so every stage can rely on those three facts without checking again. It does *not*
//! require a manifold: real benchmark data has duplicate faces, non-manifold edges, open
//! boundaries and several components, and the stages must cope with them (see `topology`).

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Why a set of vertices and faces is not a usable mesh.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum MeshError {
    #[error("the mesh has no vertices")]
    NoVertices,
    #[error("the mesh has no faces")]
    NoFaces,
    #[error("vertex {vertex} has a non-finite coordinate ({x}, {y}, {z})")]
    NonFinite {
        vertex: usize,
        x: f64,
        y: f64,
        z: f64,
    },
    #[error("face {face} refers to vertex {index}, but the mesh has only {n_vertices} vertices (valid: 0..{n_vertices})")]
    IndexOutOfRange {
        face: usize,
        index: u32,
        n_vertices: usize,
    },
    #[error("the mesh has {0} vertices, more than the 2^32 - 1 a u32 index can address")]
    TooManyVertices(usize),
}

/// A triangle mesh: vertex positions and counter-clockwise triangles (0-based indices).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Mesh {
    vertices: Vec<[f64; 3]>,
    faces: Vec<[u32; 3]>,
}

impl Mesh {
    /// Builds a mesh, checking that it is non-empty, finite and that every index is in range.
    pub fn new(vertices: Vec<[f64; 3]>, faces: Vec<[u32; 3]>) -> Result<Self, MeshError> {
        if vertices.is_empty() {
            return Err(MeshError::NoVertices);
        }
        if vertices.len() > u32::MAX as usize {
            return Err(MeshError::TooManyVertices(vertices.len()));
        }
        if faces.is_empty() {
            return Err(MeshError::NoFaces);
        }
        for (vertex, p) in vertices.iter().enumerate() {
            if !p.iter().all(|c| c.is_finite()) {
                return Err(MeshError::NonFinite {
                    vertex,
                    x: p[0],
                    y: p[1],
                    z: p[2],
                });
            }
        }
        let n_vertices = vertices.len();
        for (face, f) in faces.iter().enumerate() {
            if let Some(&index) = f.iter().find(|&&i| i as usize >= n_vertices) {
                return Err(MeshError::IndexOutOfRange {
                    face,
                    index,
                    n_vertices,
                });
            }
        }
        Ok(Self { vertices, faces })
    }

    pub fn vertices(&self) -> &[[f64; 3]] {
        &self.vertices
    }

    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }

    pub fn n_vertices(&self) -> usize {
        self.vertices.len()
    }

    pub fn n_faces(&self) -> usize {
        self.faces.len()
    }

    /// The three corner positions of face `f`.
    pub fn corners(&self, f: usize) -> [[f64; 3]; 3] {
        let [a, b, c] = self.faces[f];
        [
            self.vertices[a as usize],
            self.vertices[b as usize],
            self.vertices[c as usize],
        ]
    }

    /// Area of every face (zero for degenerate faces).
    pub fn face_areas(&self) -> Vec<f64> {
        (0..self.n_faces())
            .map(|f| {
                let [a, b, c] = self.corners(f);
                0.5 * norm(cross(sub(b, a), sub(c, a)))
            })
            .collect()
    }

    pub fn total_area(&self) -> f64 {
        self.face_areas().iter().sum()
    }

    /// Axis-aligned bounding box as (min, max).
    pub fn bounding_box(&self) -> ([f64; 3], [f64; 3]) {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in &self.vertices {
            for d in 0..3 {
                lo[d] = lo[d].min(p[d]);
                hi[d] = hi[d].max(p[d]);
            }
        }
        (lo, hi)
    }

    /// Area-weighted vertex normals (unit length; zero for vertices in no non-degenerate face).
    pub fn vertex_normals(&self) -> Vec<[f64; 3]> {
        let mut normals = vec![[0.0; 3]; self.n_vertices()];
        for f in &self.faces {
            let [a, b, c] = f.map(|i| self.vertices[i as usize]);
            let n = cross(sub(b, a), sub(c, a)); // length = 2 * area
            for &i in f {
                for d in 0..3 {
                    normals[i as usize][d] += n[d];
                }
            }
        }
        for n in &mut normals {
            let l = norm(*n);
            if l > 0.0 {
                *n = n.map(|c| c / l);
            }
        }
        normals
    }

    /// The same surface with vertex `i` moved to position `new_index[i]`.
    ///
    /// `new_index` must be a permutation of `0..n`. This is what the vertex-order invariance
    /// tests use: a matcher must return the same correspondences, permuted.
    pub fn permuted(&self, new_index: &[u32]) -> Mesh {
        assert_eq!(new_index.len(), self.n_vertices(), "permutation length");
        let mut vertices = vec![[0.0; 3]; self.n_vertices()];
        for (old, &new) in new_index.iter().enumerate() {
            vertices[new as usize] = self.vertices[old];
        }
        let faces = self
            .faces
            .iter()
            .map(|f| f.map(|i| new_index[i as usize]))
            .collect();
        Mesh { vertices, faces }
    }

    /// The same surface in a numbering that depends on its geometry only, and the permutation
    /// that gets there (`new_index[input vertex] = canonical vertex`, as `permuted` takes it).
    ///
    /// Vertices are sorted by position, lexicographically by (x, y, z) with `f64::total_cmp`.
    /// Vertices at exactly the same position are ordered by the sorted list of their
    /// neighbours' positions (the other corners of the faces they belong to, with
    /// multiplicity); those that still tie — the same position and the same neighbourhood, so
    /// indistinguishable to every stage — keep their input order. Each face is rotated so that
    /// its smallest canonical index comes first (its orientation kept), and the faces are
    /// sorted. So any renumbering of the vertices, any reordering of the faces and any rotation
    /// of a face's corners give the bit-identical canonical mesh, and every floating-point sum
    /// over vertices or faces runs in the same order.
    pub fn canonical_order(&self) -> (Mesh, Vec<u32>) {
        let n = self.n_vertices();
        let pos_cmp = |a: &[f64; 3], b: &[f64; 3]| {
            a[0].total_cmp(&b[0])
                .then(a[1].total_cmp(&b[1]))
                .then(a[2].total_cmp(&b[2]))
        };
        let mut order: Vec<u32> = (0..n as u32).collect();
        order.sort_by(|&a, &b| pos_cmp(&self.vertices[a as usize], &self.vertices[b as usize]));
        // Runs of exactly equal positions: order them by their neighbourhoods.
        let mut start = 0;
        let mut neighbours: Option<Vec<Vec<[f64; 3]>>> = None;
        while start < n {
            let p = self.vertices[order[start] as usize];
            let mut end = start + 1;
            while end < n && pos_cmp(&self.vertices[order[end] as usize], &p).is_eq() {
                end += 1;
            }
            if end - start > 1 {
                let around = neighbours.get_or_insert_with(|| {
                    let mut around = vec![Vec::new(); n];
                    for f in &self.faces {
                        for (k, &i) in f.iter().enumerate() {
                            for (l, &j) in f.iter().enumerate() {
                                if k != l {
                                    around[i as usize].push(self.vertices[j as usize]);
                                }
                            }
                        }
                    }
                    for list in &mut around {
                        list.sort_by(pos_cmp);
                    }
                    around
                });
                order[start..end].sort_by(|&a, &b| {
                    let (la, lb) = (&around[a as usize], &around[b as usize]);
                    la.iter()
                        .zip(lb)
                        .map(|(x, y)| pos_cmp(x, y))
                        .find(|o| o.is_ne())
                        .unwrap_or(la.len().cmp(&lb.len()))
                });
            }
            start = end;
        }
        let mut new_index = vec![0u32; n];
        for (new, &old) in order.iter().enumerate() {
            new_index[old as usize] = new as u32;
        }
        let vertices = order
            .iter()
            .map(|&old| self.vertices[old as usize])
            .collect();
        let mut faces: Vec<[u32; 3]> = self
            .faces
            .iter()
            .map(|f| {
                // The least of the three rotations: smallest index first, and canonical even
                // for degenerate faces that repeat an index.
                let [a, b, c] = f.map(|i| new_index[i as usize]);
                [a, b, c].min([b, c, a]).min([c, a, b])
            })
            .collect();
        faces.sort_unstable();
        (Mesh { vertices, faces }, new_index)
    }

    /// The same mesh with every vertex mapped through `f` (a rigid motion, a deformation).
    pub fn map_vertices(&self, f: impl Fn([f64; 3]) -> [f64; 3]) -> Result<Mesh, MeshError> {
        Mesh::new(
            self.vertices.iter().map(|&p| f(p)).collect(),
            self.faces.clone(),
        )
    }

    /// Takes the mesh apart.
    pub fn into_parts(self) -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
        (self.vertices, self.faces)
    }
}

pub fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

pub fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

pub fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetra() -> Mesh {
        Mesh::new(
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
            ],
            vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        )
        .unwrap()
    }

    #[test]
    fn validation_names_the_problem() {
        assert_eq!(Mesh::new(vec![], vec![]), Err(MeshError::NoVertices));
        assert_eq!(Mesh::new(vec![[0.0; 3]], vec![]), Err(MeshError::NoFaces));
        let e = Mesh::new(vec![[0.0; 3]; 3], vec![[0, 1, 3]]).unwrap_err();
        assert!(e.to_string().contains("vertex 3"), "{e}");
        let e = Mesh::new(vec![[0.0, f64::NAN, 0.0]; 3], vec![[0, 1, 2]]).unwrap_err();
        assert!(e.to_string().contains("non-finite"), "{e}");
    }

    /// `m` with its vertices renumbered by `perm`, its faces reordered and their corners rotated
    /// (orientation kept), all from `seed`.
    fn scrambled(m: &Mesh, seed: u64) -> Mesh {
        let mut rng = crate::synth::SplitMix64::new(seed);
        let p = m.permuted(&rng.permutation(m.n_vertices()));
        let order = rng.permutation(p.n_faces());
        let faces = order
            .iter()
            .map(|&f| {
                let [a, b, c] = p.faces[f as usize];
                match rng.next_u64() % 3 {
                    0 => [a, b, c],
                    1 => [b, c, a],
                    _ => [c, a, b],
                }
            })
            .collect();
        Mesh::new(p.vertices.clone(), faces).unwrap()
    }

    #[test]
    fn canonical_order_forgets_the_input_numbering() {
        let sphere = crate::primitives::icosphere(3);
        let (canonical, new_index) = sphere.canonical_order();
        // The permutation is the one `permuted` applies, and the faces are rotated and sorted.
        let (_, faces) = sphere.permuted(&new_index).into_parts();
        let mut rotated: Vec<[u32; 3]> = faces
            .iter()
            .map(|&[a, b, c]| [a, b, c].min([b, c, a]).min([c, a, b]))
            .collect();
        rotated.sort_unstable();
        assert_eq!(canonical.faces(), &rotated[..]);
        assert_eq!(canonical.vertices(), sphere.permuted(&new_index).vertices());
        assert!(canonical
            .vertices()
            .windows(2)
            .all(|w| (w[0][0], w[0][1], w[0][2]) <= (w[1][0], w[1][1], w[1][2])));
        for seed in [1, 2, 3] {
            let s = scrambled(&sphere, seed);
            assert_ne!(s, sphere);
            let (c, idx) = s.canonical_order();
            assert_eq!(
                c, canonical,
                "seed {seed}: the same canonical mesh, bit for bit"
            );
            for (v, &i) in idx.iter().enumerate() {
                assert_eq!(c.vertices()[i as usize], s.vertices()[v]);
            }
        }
        // Canonical already: a fixed point.
        assert_eq!(canonical.canonical_order().0, canonical);
        assert_eq!(
            canonical.canonical_order().1,
            (0..canonical.n_vertices() as u32).collect::<Vec<_>>()
        );
    }

    #[test]
    fn canonical_order_separates_coincident_vertices_by_their_neighbours() {
        // Two triangles glued at nothing but a shared position: vertex 0 and vertex 3 sit at the
        // origin, one in the triangle towards +x, the other towards +y. Plus a degenerate face
        // repeating an index, whose rotations must also canonicalise.
        let m = Mesh::new(
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
                [0.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [-1.0, 1.0, 0.0],
            ],
            vec![[0, 1, 2], [3, 4, 5], [1, 1, 2]],
        )
        .unwrap();
        let (canonical, new_index) = m.canonical_order();
        // Vertex 3's neighbours (-1, 1, 0), (0, 1, 0) sort before vertex 0's (1, 0, 0), (1, 1, 0).
        assert!(new_index[3] < new_index[0], "{new_index:?}");
        for seed in 0..20 {
            let s = scrambled(&m, seed);
            assert_eq!(s.canonical_order().0, canonical, "seed {seed}");
        }
    }

    #[test]
    fn areas_and_permutation() {
        let m = tetra();
        let area = m.total_area();
        assert!((area - (1.5 + 3f64.sqrt() / 2.0)).abs() < 1e-12);
        let p = m.permuted(&[2, 0, 3, 1]);
        assert!((p.total_area() - area).abs() < 1e-12);
        assert_eq!(p.vertices()[2], m.vertices()[0]);
    }
}
