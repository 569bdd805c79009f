//! The orientation operator of a function (Ren et al. 2018, "Continuous and orientation-preserving
//! correspondences via functional maps"), projected on the eigenbasis.
//!
//! For a function `f` on a surface with unit normal `n`, the operator
//! `O_f : g ↦ ⟨n × ∇f, ∇g⟩` measures how `g` changes across the level lines of `f`, with a
//! sign fixed by the surface's orientation. A map that preserves orientation sends `O_f` to
//! `O_{f∘T}`; its mirror image sends it to `−O_{f∘T}`. Intrinsic descriptors (WKS, HKS) and
//! Laplacian commutativity are the same for a human and its mirror image; this operator is
//! the term of the fit that tells them apart.
//!
//! # Discretisation
//!
//! Functions are piecewise linear (hat basis). On a face F with corners `(a, b, c)` in
//! winding order, unit normal `n_F` and area `A_F`, the gradient of the hat function of a
//! corner is `J_v / A_F` with `J_v = n_F × e_v / 2`, `e_v` the opposite edge in winding order
//! (`J_a = n × (c − b)/2`, …). So `∇f_F = Σ_v f_v J_v / A_F`, and `⟨n × ∇f, ∇g⟩` is constant on
//! F. Its integral against a hat function `φ_u` of a corner `u` of F is `A_F/3` times that
//! constant, which gives the weak (integrated) operator
//! `W_f[u, v] = Σ_{F ∋ u, v} ⟨n_F × ∇f_F, J_v⟩ / 3`.
//! The point-wise operator is `M⁻¹ W_f` (M the lumped mass), and its projection on the
//! M-orthonormal eigenbasis is `Φᵀ M (M⁻¹ W_f) Φ = Φᵀ W_f Φ`: the mass cancels.
//! Writing `H_F = Σ_{u ∈ F} Φ[u, :]` and `G_F = Σ_{v ∈ F} s_v Φ[v, :]` with
//! `s_v = ⟨n_F × ∇f_F, J_v⟩ / 3`, the projection is `Σ_F H_Fᵀ G_F`: one pass over the faces,
//! no sparse matrix.
//!
//! Duplicate faces are counted once and degenerate faces (zero area) skipped, as in the
//! Laplacian (`laplacian::distinct_faces`).

use crate::laplacian::distinct_faces;
use crate::mesh::{cross, dot, norm, scale, sub, Mesh};
use faer::{Mat, MatRef};

/// What one face contributes: its unit normal and the three corner vectors `J_v`.
struct FaceFrame {
    corners: [u32; 3],
    normal: [f64; 3],
    /// `J_v = n × e_v / 2` (the hat gradients times the face area).
    j: [[f64; 3]; 3],
    area: f64,
}

fn face_frames(mesh: &Mesh) -> Vec<FaceFrame> {
    let v = mesh.vertices();
    distinct_faces(mesh)
        .into_iter()
        .filter_map(|corners| {
            let [a, b, c] = corners.map(|i| v[i as usize]);
            let raw = cross(sub(b, a), sub(c, a));
            let twice_area = norm(raw);
            if twice_area <= 0.0 || !twice_area.is_finite() {
                return None;
            }
            let n = scale(raw, 1.0 / twice_area);
            let j = [sub(c, b), sub(a, c), sub(b, a)].map(|e| scale(cross(n, e), 0.5));
            Some(FaceFrame {
                corners,
                normal: n,
                j,
                area: 0.5 * twice_area,
            })
        })
        .collect()
}

/// The rotated gradient `n × ∇f` of `f` on one face.
fn rotated_gradient(face: &FaceFrame, f: &[f64]) -> [f64; 3] {
    let mut g = [0.0; 3];
    for (t, &v) in face.corners.iter().enumerate() {
        for (gd, jd) in g.iter_mut().zip(face.j[t]) {
            *gd += f[v as usize] * jd;
        }
    }
    cross(face.normal, scale(g, 1.0 / face.area))
}

/// The weak operator applied to `g`: `(W_f g)[u] = ∫ φ_u ⟨n × ∇f, ∇g⟩`, one value per vertex.
/// Divide by the vertex areas for the point-wise values (used by the tests against analytic
/// fields; the fit uses [`projected_orientation_operators`]).
pub fn weak_orientation_product(mesh: &Mesh, f: &[f64], g: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; mesh.n_vertices()];
    for face in face_frames(mesh) {
        let r = rotated_gradient(&face, f);
        let value: f64 = (0..3)
            .map(|t| g[face.corners[t] as usize] * dot(r, face.j[t]) / 3.0)
            .sum();
        for &u in &face.corners {
            out[u as usize] += value;
        }
    }
    out
}

/// `Φᵀ W_f Φ` (`k × k`, `k` = the columns of `basis`) for every column `f` of `functions`.
///
/// One pass over the faces per function; `basis` is the first `k` eigenfunctions (one row
/// per vertex). With `reversing`, the operators of the mirror image (`−Φᵀ W_f Φ`): the fit
/// then prefers an orientation-reversing map.
pub fn projected_orientation_operators(
    mesh: &Mesh,
    basis: MatRef<'_, f64>,
    functions: MatRef<'_, f64>,
    reversing: bool,
) -> Vec<Mat<f64>> {
    let faces = face_frames(mesh);
    let k = basis.ncols();
    // H_F = Σ_{u ∈ F} Φ[u, :], shared by every function.
    let h = Mat::from_fn(faces.len(), k, |face, c| {
        faces[face]
            .corners
            .iter()
            .map(|&u| basis[(u as usize, c)])
            .sum::<f64>()
    });
    let sign = if reversing { -1.0 } else { 1.0 };
    (0..functions.ncols())
        .map(|col| {
            let f: Vec<f64> = (0..functions.nrows())
                .map(|r| functions[(r, col)])
                .collect();
            let s: Vec<[f64; 3]> = faces
                .iter()
                .map(|face| {
                    let r = rotated_gradient(face, &f);
                    std::array::from_fn(|t| dot(r, face.j[t]) / 3.0)
                })
                .collect();
            let g = Mat::from_fn(faces.len(), k, |face, c| {
                let fr = &faces[face];
                (0..3)
                    .map(|t| s[face][t] * basis[(fr.corners[t] as usize, c)])
                    .sum::<f64>()
            });
            let mut op = Mat::zeros(k, k);
            faer::linalg::matmul::matmul(
                &mut op,
                faer::Accum::Replace,
                h.transpose(),
                &g,
                sign,
                faer::Par::Seq,
            );
            op
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize) -> Mesh {
        let mut v = Vec::new();
        for y in 0..=n {
            for x in 0..=n {
                // A slightly irregular grid: the operator is exact for linear functions on
                // any triangulation of the plane.
                let jitter = if (x + y) % 3 == 0 && x > 0 && y > 0 && x < n && y < n {
                    0.17
                } else {
                    0.0
                };
                v.push([(x as f64 + jitter) / n as f64, y as f64 / n as f64, 0.0]);
            }
        }
        let mut f = Vec::new();
        let id = |x: usize, y: usize| (y * (n + 1) + x) as u32;
        for y in 0..n {
            for x in 0..n {
                f.push([id(x, y), id(x + 1, y), id(x + 1, y + 1)]);
                f.push([id(x, y), id(x + 1, y + 1), id(x, y + 1)]);
            }
        }
        Mesh::new(v, f).unwrap()
    }

    fn pointwise(mesh: &Mesh, f: &[f64], g: &[f64]) -> Vec<f64> {
        // Barycentric vertex areas: the weak operator of a field constant on every face,
        // divided by them, gives that constant back exactly.
        let mut area = vec![0.0; mesh.n_vertices()];
        for (face, a) in mesh.faces().iter().zip(mesh.face_areas()) {
            for &u in face {
                area[u as usize] += a / 3.0;
            }
        }
        weak_orientation_product(mesh, f, g)
            .iter()
            .zip(&area)
            .map(|(w, a)| w / a)
            .collect()
    }

    #[test]
    fn linear_functions_on_a_plane_give_the_rotated_gradient_product() {
        // f = 2x + y, g = x − 3y: n × ∇f = e_z × (2, 1, 0) = (−1, 2, 0), and ⟨·, ∇g⟩ = −1 − 6 = −7.
        let mesh = grid(8);
        let f: Vec<f64> = mesh.vertices().iter().map(|p| 2.0 * p[0] + p[1]).collect();
        let g: Vec<f64> = mesh.vertices().iter().map(|p| p[0] - 3.0 * p[1]).collect();
        for value in pointwise(&mesh, &f, &g) {
            assert!((value + 7.0).abs() < 1e-12, "{value}");
        }
        // Antisymmetry: ⟨n × ∇f, ∇g⟩ = −⟨n × ∇g, ∇f⟩, and ⟨n × ∇f, ∇f⟩ = 0.
        for value in pointwise(&mesh, &g, &f) {
            assert!((value - 7.0).abs() < 1e-12, "{value}");
        }
        for value in pointwise(&mesh, &f, &f) {
            assert!(value.abs() < 1e-12, "{value}");
        }
    }

    #[test]
    fn the_height_on_a_sphere_rotates_x_into_y() {
        // Unit sphere, outward normal: n × ∇z = (y, −x, 0), so ⟨n × ∇z, ∇x⟩ = y.
        let mesh = crate::primitives::icosphere(4);
        let z: Vec<f64> = mesh.vertices().iter().map(|p| p[2]).collect();
        let x: Vec<f64> = mesh.vertices().iter().map(|p| p[0]).collect();
        let got = pointwise(&mesh, &z, &x);
        let worst = mesh
            .vertices()
            .iter()
            .zip(&got)
            .map(|(p, v)| (v - p[1]).abs())
            .fold(0.0, f64::max);
        assert!(worst < 0.02, "largest deviation from y: {worst}");
    }

    #[test]
    fn projection_matches_the_weak_operator_and_mirrors_flip_its_sign() {
        let mesh = crate::primitives::icosphere(3);
        let spectrum = crate::eigen::eigenbasis(
            &mesh,
            &crate::eigen::EigenParams {
                k: 12,
                ..Default::default()
            },
        )
        .unwrap();
        let basis = spectrum.vectors.as_ref();
        let f = Mat::from_fn(mesh.n_vertices(), 1, |r, _| {
            let p = mesh.vertices()[r];
            p[2] + 0.3 * p[0] * p[1]
        });
        let ops = projected_orientation_operators(&mesh, basis, f.as_ref(), false);
        let fcol: Vec<f64> = (0..mesh.n_vertices()).map(|r| f[(r, 0)]).collect();
        for q in 0..12 {
            let g: Vec<f64> = (0..mesh.n_vertices()).map(|r| basis[(r, q)]).collect();
            let wg = weak_orientation_product(&mesh, &fcol, &g);
            for p in 0..12 {
                let direct: f64 = (0..mesh.n_vertices()).map(|r| basis[(r, p)] * wg[r]).sum();
                assert!((direct - ops[0][(p, q)]).abs() < 1e-10);
            }
        }
        let mirrored = projected_orientation_operators(&mesh, basis, f.as_ref(), true);
        assert!((&mirrored[0] + &ops[0]).norm_max() == 0.0);
        assert!(
            ops[0].norm_max() > 1e-3,
            "the operator is not trivially zero"
        );
    }
}
