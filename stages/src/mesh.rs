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
