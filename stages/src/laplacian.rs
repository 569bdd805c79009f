//! The cotangent Laplacian: stiffness W and lumped mixed-Voronoi (Meyer) mass A.
//!
//! W is the P1 finite-element stiffness matrix, assembled face by face: every non-degenerate
//! triangle adds a 3 × 3 positive semi-definite block, so W is PSD with zero row sums whatever
//! the topology (non-manifold edges and open boundaries just sum fewer or more blocks).
//!
//! Robustness choices for real data, all independent of the vertex order:
//! * **Duplicate faces** (same vertex set, either winding) are counted once: they are scanning
//!   artefacts, and counting them twice would double the local area and stiffness.
//! * **Degenerate faces** (repeated index, or twice the area below `1e-12` times the squared
//!   longest edge) add nothing to W (their cotangents are unbounded) and a third of their
//!   (numerically zero) area to each corner, so that the mass still sums to the total area.
//! * **Needle-like faces** whose largest |cot| exceeds [`MAX_COT`] have their three cotangents
//!   scaled down together by the same factor. Scaling the whole face block by a positive number
//!   keeps it PSD; clamping each cotangent on its own would not.
//! * **Vertices with zero mass** (unreferenced, or only in degenerate faces) keep mass 0 and an
//!   all-zero row in W here; the eigenbasis stage leaves them out of the eigenproblem and gives
//!   them the value 0 in every eigenvector (see `eigen`).

use crate::mesh::{cross, dot, norm, sub, Mesh};
use faer::sparse::{SparseColMat, Triplet};
use std::collections::HashSet;

/// The largest |cot| a face may contribute (an angle of about 0.0006°); see the module doc.
pub const MAX_COT: f64 = 1e5;

/// Relative area below which a face is treated as degenerate: 2·area < this · (longest edge)².
const DEGENERATE_RATIO: f64 = 1e-12;

/// The faces the operators are assembled from: duplicates (same vertex set, either winding)
/// removed, first occurrence kept.
pub fn distinct_faces(mesh: &Mesh) -> Vec<[u32; 3]> {
    let mut seen = HashSet::with_capacity(mesh.n_faces());
    mesh.faces()
        .iter()
        .filter(|f| {
            let mut key = **f;
            key.sort_unstable();
            seen.insert(key)
        })
        .copied()
        .collect()
}

/// Per-face geometry: the cotangent at each corner (possibly scaled, see the module doc;
/// `None` for a degenerate face) and the Meyer mass of each corner.
struct FaceTerms {
    cot: Option<[f64; 3]>,
    mass: [f64; 3],
}

fn face_terms(p: [[f64; 3]; 3]) -> FaceTerms {
    // Edge opposite corner i goes from corner i+1 to corner i+2.
    let e = [sub(p[2], p[1]), sub(p[0], p[2]), sub(p[1], p[0])];
    let len2 = [dot(e[0], e[0]), dot(e[1], e[1]), dot(e[2], e[2])];
    let twice_area = norm(cross(e[1], e[2]));
    let area = 0.5 * twice_area;
    let longest2 = len2[0].max(len2[1]).max(len2[2]);
    // Coordinates are finite (Mesh validates them), so the comparison cannot see a NaN.
    if twice_area <= DEGENERATE_RATIO * longest2 {
        return FaceTerms {
            cot: None,
            mass: [area / 3.0; 3],
        };
    }
    // cot at corner i = (u·v)/|u×v| with u, v the two edges leaving corner i; u·v = −e_{i+1}·e_{i+2}.
    let cot = [
        -dot(e[1], e[2]) / twice_area,
        -dot(e[2], e[0]) / twice_area,
        -dot(e[0], e[1]) / twice_area,
    ];
    let mass = if let Some(obtuse) = (0..3).find(|&i| cot[i] < 0.0) {
        let mut m = [0.25 * area; 3];
        m[obtuse] = 0.5 * area;
        m
    } else {
        // Voronoi area of corner i: (|e_{i+1}|² cot_{i+1} + |e_{i+2}|² cot_{i+2}) / 8.
        std::array::from_fn(|i| {
            let (j, k) = ((i + 1) % 3, (i + 2) % 3);
            (len2[j] * cot[j] + len2[k] * cot[k]) / 8.0
        })
    };
    let largest = cot.iter().fold(0.0f64, |a, c| a.max(c.abs()));
    let cot = if largest > MAX_COT {
        cot.map(|c| c * (MAX_COT / largest))
    } else {
        cot
    };
    FaceTerms {
        cot: Some(cot),
        mass,
    }
}

/// Cotangent stiffness W (n × n, PSD, zero row sums) and lumped Meyer mass A (length n).
///
/// Off-diagonal `W_ij = −½ Σ cot` over the angles opposite edge ij, diagonal the negated sum of
/// the off-diagonal row. Both are assembled from [`distinct_faces`]; see the module doc for the
/// treatment of degenerate faces and zero-mass vertices.
pub fn cotangent_laplacian(mesh: &Mesh) -> (SparseColMat<usize, f64>, Vec<f64>) {
    let n = mesh.n_vertices();
    let verts = mesh.vertices();
    let faces = distinct_faces(mesh);
    let mut mass = vec![0.0; n];
    let mut triplets = Vec::with_capacity(faces.len() * 9);
    for f in &faces {
        let idx = f.map(|i| i as usize);
        let terms = face_terms(idx.map(|i| verts[i]));
        for c in 0..3 {
            mass[idx[c]] += terms.mass[c];
        }
        let Some(cot) = terms.cot else { continue };
        for c in 0..3 {
            // The edge opposite corner c joins the other two corners.
            let (a, b) = (idx[(c + 1) % 3], idx[(c + 2) % 3]);
            let w = 0.5 * cot[c];
            triplets.push(Triplet::new(a, b, -w));
            triplets.push(Triplet::new(b, a, -w));
            triplets.push(Triplet::new(a, a, w));
            triplets.push(Triplet::new(b, b, w));
        }
    }
    // Every vertex gets a (possibly zero) diagonal entry so the pattern is the same for every
    // mesh with the same faces, and factorisations of W − σA always see the diagonal.
    triplets.extend((0..n).map(|i| Triplet::new(i, i, 0.0)));
    let w = SparseColMat::try_new_from_triplets(n, n, &triplets)
        .expect("indices are in range by Mesh's validation");
    (w, mass)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::primitives::{grid, icosphere};

    fn dense(w: &SparseColMat<usize, f64>) -> faer::Mat<f64> {
        w.to_dense()
    }

    #[test]
    fn symmetric_zero_row_sums_and_mass_sums_to_area() {
        let mesh = icosphere(3);
        let (w, mass) = cotangent_laplacian(&mesh);
        let d = dense(&w);
        let n = mesh.n_vertices();
        for i in 0..n {
            let row: f64 = (0..n).map(|j| d[(i, j)]).sum();
            assert!(row.abs() < 1e-12, "row {i} sums to {row}");
            for j in 0..i {
                assert_eq!(d[(i, j)], d[(j, i)]);
            }
        }
        let total: f64 = mass.iter().sum();
        assert!((total - mesh.total_area()).abs() < 1e-12 * total);
        assert!(mass.iter().all(|&m| m > 0.0));
    }

    #[test]
    fn grid_stencil_is_the_five_point_laplacian() {
        // On a regular right-triangle grid the cotangent Laplacian is the 5-point stencil:
        // interior diagonal 4, the four axis neighbours −1, diagonal neighbours 0.
        let (nx, h) = (6, 0.5);
        let mesh = grid(nx, nx, h);
        let (w, mass) = cotangent_laplacian(&mesh);
        let d = dense(&w);
        let id = |x: usize, y: usize| y * (nx + 1) + x;
        let c = id(3, 3);
        assert!((d[(c, c)] - 4.0).abs() < 1e-12, "{}", d[(c, c)]);
        for nb in [id(2, 3), id(4, 3), id(3, 2), id(3, 4)] {
            assert!((d[(c, nb)] + 1.0).abs() < 1e-12);
        }
        for nb in [id(2, 2), id(4, 4), id(2, 4), id(4, 2)] {
            assert!(d[(c, nb)].abs() < 1e-12);
        }
        // Right triangles: Voronoi areas, h² for an interior vertex.
        assert!((mass[c] - h * h).abs() < 1e-12, "{}", mass[c]);
        let total: f64 = mass.iter().sum();
        assert!((total - (nx as f64 * h).powi(2)).abs() < 1e-12);
    }

    #[test]
    fn obtuse_triangle_gets_half_and_quarters() {
        let mesh = Mesh::new(
            vec![[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [1.0, 0.2, 0.0]],
            vec![[0, 1, 2]],
        )
        .unwrap();
        let (_, mass) = cotangent_laplacian(&mesh);
        let area = 0.2;
        assert!((mass[2] - 0.5 * area).abs() < 1e-15);
        assert!((mass[0] - 0.25 * area).abs() < 1e-15);
        assert!((mass[1] - 0.25 * area).abs() < 1e-15);
    }

    #[test]
    fn defects_give_finite_psd_operators() {
        // A square of two triangles, plus: a duplicate face with opposite winding, a zero-area
        // face (collinear), a face repeating an index, a needle face, and an unreferenced vertex.
        let vertices = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.5, 0.0, 0.0],        // on edge 0–1: face (0, 4, 1) is collinear
            [7.0, 7.0, 7.0],        // unreferenced
            [0.5, 1.0 + 1e-9, 0.0], // needle on top edge
        ];
        let faces = vec![
            [0, 1, 2],
            [0, 2, 3],
            [0, 3, 2],
            [0, 4, 1],
            [1, 1, 2],
            [3, 2, 6],
        ];
        let mesh = Mesh::new(vertices, faces).unwrap();
        let (w, mass) = cotangent_laplacian(&mesh);
        let d = dense(&w);
        assert!(d.col_iter().all(|c| c.iter().all(|x| x.is_finite())));
        assert!(mass.iter().all(|m| m.is_finite() && *m >= 0.0));
        assert_eq!(mass[5], 0.0);
        let total: f64 = mass.iter().sum();
        assert!(
            (total - 1.0).abs() < 1e-8,
            "duplicate counted once: {total}"
        );
        let ev = d.self_adjoint_eigenvalues(faer::Side::Lower).unwrap();
        let scale = ev.iter().fold(0.0f64, |a, &b| a.max(b.abs()));
        assert!(ev[0] > -1e-12 * scale, "W must stay PSD: {ev:?}");
        for i in 0..mesh.n_vertices() {
            let row: f64 = (0..mesh.n_vertices()).map(|j| d[(i, j)]).sum();
            assert!(row.abs() <= 1e-12 * scale);
        }
    }
}
