//! Eigendecomposition of a real symmetric 3×3 matrix by cyclic Jacobi rotations.
//!
//! Why Jacobi and not the closed-form (trigonometric) solution: the closed form loses accuracy
//! in the eigenvectors when two eigenvalues are close, which is exactly the case of a local
//! surface patch (two tangent eigenvalues of similar size). Jacobi is backward stable, returns
//! eigenvectors orthonormal to machine precision, and converges quadratically: 3×3 needs a
//! handful of sweeps, far cheaper than a general dense solver per vertex.

/// Eigenvalues in descending order and the matching unit eigenvectors (`vectors[k]` belongs to
/// `values[k]`), forming an orthonormal basis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SymEigen3 {
    pub values: [f64; 3],
    pub vectors: [[f64; 3]; 3],
}

/// Decomposes the symmetric matrix `a` (only its upper triangle is read).
// Index loops mirror the (p, q) rotation formulas; iterator forms would obscure them.
#[allow(clippy::needless_range_loop)]
pub fn sym_eigen3(a: [[f64; 3]; 3]) -> SymEigen3 {
    let mut m = a;
    for i in 0..3 {
        for j in 0..i {
            m[i][j] = m[j][i];
        }
    }
    // v's columns accumulate the rotations: A = V diag(m) Vᵀ at convergence.
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _sweep in 0..64 {
        let off = m[0][1].abs() + m[0][2].abs() + m[1][2].abs();
        let diag = m[0][0].abs() + m[1][1].abs() + m[2][2].abs();
        if off == 0.0 || off <= f64::EPSILON * f64::EPSILON * diag {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            let apq = m[p][q];
            if apq == 0.0 {
                continue;
            }
            // Rotation angle that zeroes m[p][q]: t = tan θ, the smaller root for stability.
            let theta = (m[q][q] - m[p][p]) / (2.0 * apq);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            // m ← Jᵀ m J with J the rotation in the (p, q) plane.
            for k in 0..3 {
                let (mkp, mkq) = (m[k][p], m[k][q]);
                m[k][p] = c * mkp - s * mkq;
                m[k][q] = s * mkp + c * mkq;
            }
            for k in 0..3 {
                let (mpk, mqk) = (m[p][k], m[q][k]);
                m[p][k] = c * mpk - s * mqk;
                m[q][k] = s * mpk + c * mqk;
            }
            m[p][q] = 0.0;
            m[q][p] = 0.0;
            for row in &mut v {
                let (vp, vq) = (row[p], row[q]);
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| m[j][j].total_cmp(&m[i][i]));
    SymEigen3 {
        values: order.map(|k| m[k][k]),
        vectors: order.map(|k| [v[0][k], v[1][k], v[2][k]]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{dot, norm};

    fn check(a: [[f64; 3]; 3]) {
        let e = sym_eigen3(a);
        let scale = a
            .iter()
            .flatten()
            .map(|x| x.abs())
            .fold(0.0, f64::max)
            .max(f64::MIN_POSITIVE);
        assert!(
            e.values[0] >= e.values[1] && e.values[1] >= e.values[2],
            "{:?}",
            e.values
        );
        for k in 0..3 {
            let v = e.vectors[k];
            let av = [dot(a[0], v), dot(a[1], v), dot(a[2], v)];
            let r = norm([
                av[0] - e.values[k] * v[0],
                av[1] - e.values[k] * v[1],
                av[2] - e.values[k] * v[2],
            ]);
            assert!(r <= 1e-14 * scale, "residual {r} for {a:?}");
            for l in 0..3 {
                let expect = if k == l { 1.0 } else { 0.0 };
                assert!((dot(v, e.vectors[l]) - expect).abs() < 1e-14);
            }
        }
        let trace = a[0][0] + a[1][1] + a[2][2];
        assert!((e.values.iter().sum::<f64>() - trace).abs() <= 1e-14 * scale * 3.0);
    }

    #[test]
    fn known_spectra() {
        // diag(3, 1, 2) in a rotated basis: eigenvalues 3, 2, 1.
        let (c, s) = (0.6f64, 0.8f64);
        let r = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
        let d = [3.0, 1.0, 2.0];
        let mut a = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                a[i][j] = (0..3).map(|k| r[i][k] * d[k] * r[j][k]).sum();
            }
        }
        let e = sym_eigen3(a);
        for (got, want) in e.values.iter().zip([3.0, 2.0, 1.0]) {
            assert!((got - want).abs() < 1e-14);
        }
        // The top eigenvector is ±(first column of r).
        assert!((dot(e.vectors[0], [c, s, 0.0]).abs() - 1.0).abs() < 1e-14);
        check(a);
    }

    #[test]
    fn random_degenerate_and_tiny_matrices() {
        let mut x = 0.37f64;
        let mut next = || {
            x = (x * 3.9 * (1.0 - x)).clamp(1e-3, 1.0 - 1e-3); // logistic map: cheap varied numbers
            x - 0.5
        };
        for _ in 0..200 {
            let a = [
                [next(), next(), next()],
                [0.0, next(), next()],
                [0.0, 0.0, next()],
            ];
            let sym = [
                [a[0][0], a[0][1], a[0][2]],
                [a[0][1], a[1][1], a[1][2]],
                [a[0][2], a[1][2], a[2][2]],
            ];
            check(sym);
        }
        check([[0.0; 3]; 3]);
        check([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        check([[2.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 1.0]]); // repeated eigenvalue 1
        check([
            [1e-300, 1e-301, 0.0],
            [1e-301, 2e-300, 0.0],
            [0.0, 0.0, 5e-301],
        ]);
        check([[1.0, 1e-9, 0.0], [1e-9, 1.0 + 1e-12, 0.0], [0.0, 0.0, 0.5]]); // nearly degenerate
    }
}
