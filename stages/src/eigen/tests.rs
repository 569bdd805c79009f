use super::*;
use crate::primitives::{grid, icosphere};
use faer::Side;

fn params(k: usize) -> EigenParams {
    EigenParams {
        k,
        ..Default::default()
    }
}

/// Φᵀ A Φ − I, largest entry.
fn orthonormality_error(basis: &Eigenbasis) -> f64 {
    let k = basis.vectors.ncols();
    let aphi = Mat::from_fn(basis.vectors.nrows(), k, |i, j| {
        basis.mass[i] * basis.vectors[(i, j)]
    });
    let g = basis.vectors.transpose() * &aphi;
    let mut worst = 0.0f64;
    for i in 0..k {
        for j in 0..k {
            let target = if i == j { 1.0 } else { 0.0 };
            worst = worst.max((g[(i, j)] - target).abs());
        }
    }
    worst
}

/// Largest relative residual ‖Wφ − λAφ‖/‖λAφ‖ over pairs with λ not ≈ 0, computed from a
/// freshly assembled W (independent of the solver's internals).
fn max_residual(mesh: &Mesh, basis: &Eigenbasis) -> f64 {
    let (w, mass) = cotangent_laplacian(mesh);
    let wphi = w.as_ref() * basis.vectors.as_ref();
    let mut worst = 0.0f64;
    for j in 0..basis.values.len() {
        let l = basis.values[j];
        if l.abs() < 1e-8 {
            continue;
        }
        let (mut num, mut den) = (0.0, 0.0);
        for i in 0..mass.len() {
            let a = l * mass[i] * basis.vectors[(i, j)];
            num += (wphi[(i, j)] - a).powi(2);
            den += a * a;
        }
        worst = worst.max((num / den).sqrt());
    }
    worst
}

/// A sphere with smooth radial bumps and no mirror symmetry, so every eigenvalue is simple and
/// no eigenvector is odd (odd ones would leave the sign rule to its last, order-dependent tie-break).
fn bumpy_sphere(subdivisions: u32) -> Mesh {
    icosphere(subdivisions)
        .map_vertices(|p| {
            let r = 1.0
                + 0.15 * (3.0 * p[0] + 1.0).sin() * (2.0 * p[1] + 0.4).cos()
                + 0.1 * (2.0 * p[2] + 0.7).sin();
            [p[0] * r, p[1] * r * 1.3, p[2] * r * 0.8]
        })
        .unwrap()
}

#[test]
fn icosphere_spectrum_is_l_l_plus_one_with_multiplicities() {
    let mesh = icosphere(5);
    let (basis, stats) = eigenbasis_with_stats(&mesh, &params(100)).unwrap();
    assert_eq!(stats.method, "lanczos");
    assert!(basis.values[0].abs() < 1e-8, "λ0 = {}", basis.values[0]);
    for (i, &v) in basis.values.iter().enumerate().skip(1) {
        let l = (i as f64).sqrt().floor();
        let exact = l * (l + 1.0);
        assert!(
            (v - exact).abs() <= 0.01 * exact,
            "λ{i} = {v}, expected {exact} (l = {l})"
        );
    }
    assert!(orthonormality_error(&basis) < 1e-8);
    assert!(max_residual(&mesh, &basis) < 1e-6);
    assert!((basis.mass.iter().sum::<f64>() - mesh.total_area()).abs() < 1e-10);
}

#[test]
fn lanczos_agrees_with_dense_and_is_deterministic() {
    // 1296 vertices: just above the dense limit, so the Krylov route runs.
    let mesh = grid(35, 35, 0.1);
    let p = params(24);
    let (a, stats) = eigenbasis_with_stats(&mesh, &p).unwrap();
    assert_eq!(stats.method, "lanczos");
    let (w, mass) = cotangent_laplacian(&mesh);
    let problem = ActiveProblem::new(&w, &mass);
    let (dense_values, _) = dense::smallest(&problem, 24).unwrap();
    for (x, y) in a.values.iter().zip(&dense_values) {
        assert!((x - y).abs() <= 1e-9 * y.abs().max(1.0), "{x} vs {y}");
    }
    assert!(orthonormality_error(&a) < 1e-8);
    assert!(max_residual(&mesh, &a) < 1e-6);
    let b = eigenbasis(&mesh, &p).unwrap();
    assert_eq!(a, b, "same input must give bit-identical output");
}

#[test]
fn rigid_motion_and_vertex_order_invariance() {
    let mesh = bumpy_sphere(4);
    let p = params(30);
    let base = eigenbasis(&mesh, &p).unwrap();
    assert!(orthonormality_error(&base) < 1e-8);
    assert!(max_residual(&mesh, &base) < 1e-6);
    let (c, s) = (0.6f64.cos(), 0.6f64.sin());
    let moved = mesh
        .map_vertices(|q| {
            [
                c * q[0] - s * q[1] + 3.0,
                s * q[0] + c * q[1] - 1.0,
                q[2] + 0.5,
            ]
        })
        .unwrap();
    let n = mesh.n_vertices();
    let perm: Vec<u32> = (0..n as u32)
        .map(|i| ((i as u64 * 7919 + 13) % n as u64) as u32)
        .collect();
    let shuffled = mesh.permuted(&perm);
    for (other, map) in [(moved, None), (shuffled, Some(&perm))] {
        let o = eigenbasis(&other, &p).unwrap();
        for j in 0..p.k {
            let (x, y) = (base.values[j], o.values[j]);
            assert!((x - y).abs() <= 1e-8 * x.abs().max(1.0), "λ{j}: {x} vs {y}");
            // Simple eigenvalues and a sign rule that ignores vertex order: vectors match.
            let mut worst = 0.0f64;
            for i in 0..n {
                let oi = map.map_or(i, |m| m[i] as usize);
                worst = worst.max((base.vectors[(i, j)] - o.vectors[(oi, j)]).abs());
            }
            assert!(
                worst < 1e-5,
                "eigenvector {j} differs by {worst}; values {:?}",
                &base.values[..8]
            );
        }
    }
}

#[test]
fn components_and_unreferenced_vertices() {
    // Two disjoint spheres of radii 1 and 2, plus one vertex no face uses.
    let small = icosphere(3);
    let big = small
        .map_vertices(|q| [2.0 * q[0] + 5.0, 2.0 * q[1], 2.0 * q[2]])
        .unwrap();
    let (mut vertices, mut faces) = small.clone().into_parts();
    let offset = vertices.len() as u32;
    let (bv, bf) = big.into_parts();
    vertices.extend(bv);
    faces.extend(bf.into_iter().map(|f| f.map(|i| i + offset)));
    vertices.push([9.0, 9.0, 9.0]);
    let mesh = Mesh::new(vertices, faces).unwrap();
    let basis = eigenbasis(&mesh, &params(20)).unwrap();
    let lonely = mesh.n_vertices() - 1;
    assert_eq!(basis.mass[lonely], 0.0);
    assert!((0..20).all(|j| basis.vectors[(lonely, j)] == 0.0));
    // Union of l(l+1) and l(l+1)/4: 0, 0, 0.5 ×3, 1.5 ×5, 2 ×3, 3 ×7, ...
    let mut expected: Vec<f64> = Vec::new();
    for l in 0..6u32 {
        let e = (l * (l + 1)) as f64;
        for _ in 0..2 * l + 1 {
            expected.push(e);
            expected.push(e / 4.0);
        }
    }
    expected.sort_by(f64::total_cmp);
    for (j, &e) in expected.iter().enumerate().take(20) {
        let v = basis.values[j];
        assert!((v - e).abs() <= 0.02 * e + 1e-8, "λ{j} = {v}, expected {e}");
    }
    assert!(orthonormality_error(&basis) < 1e-8);
}

#[test]
fn inertia_counts_eigenvalues_below_a_shift() {
    let mesh = bumpy_sphere(2);
    let (w, mass) = cotangent_laplacian(&mesh);
    let problem = ActiveProblem::new(&w, &mass);
    let (values, _) = dense::smallest(&problem, problem.n()).unwrap();
    for tau in [
        0.5 * (values[10] + values[11]),
        0.5 * (values[40] + values[41]),
    ] {
        let count = negative_inertia(&problem.shifted(tau)).unwrap();
        assert_eq!(count, values.iter().filter(|&&v| v < tau).count());
    }
    // And on the dense matrix itself, as a check of the dense route's values.
    let d = problem.shifted(values[20] + 1e-3).to_dense();
    let ev = d.self_adjoint_eigenvalues(Side::Lower).unwrap();
    assert!(ev.iter().filter(|&&v| v < 0.0).count() >= 21);
}

#[test]
fn invalid_parameters_are_named() {
    let mesh = icosphere(1);
    let e = eigenbasis(&mesh, &params(0)).unwrap_err();
    assert!(e.to_string().contains("k = 0"), "{e}");
    let e = eigenbasis(&mesh, &params(43)).unwrap_err();
    assert!(e.to_string().contains("42"), "{e}");
    let e = eigenbasis(
        &mesh,
        &EigenParams {
            shift: 0.1,
            ..params(5)
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("shift"), "{e}");
    // Small meshes go dense and still satisfy the properties.
    let basis = eigenbasis(&icosphere(3), &params(16)).unwrap();
    assert!(orthonormality_error(&basis) < 1e-10);
    assert!(max_residual(&icosphere(3), &basis) < 1e-8);
}

/// Largest |VᵀAV − I| of vectors given on the active vertices.
fn active_orthonormality_error(problem: &ActiveProblem, v: &Mat<f64>) -> f64 {
    let av = Mat::from_fn(v.nrows(), v.ncols(), |i, j| problem.mass[i] * v[(i, j)]);
    let g = v.transpose() * &av;
    let mut worst = 0.0f64;
    for i in 0..v.ncols() {
        for j in 0..v.ncols() {
            worst = worst.max((g[(i, j)] - if i == j { 1.0 } else { 0.0 }).abs());
        }
    }
    worst
}

#[test]
fn spectrum_slices_agree_with_dense_and_with_one_slice() {
    // A square with free boundary: λ ∝ i² + j², so most eigenvalues are double, and some
    // doubles fall on or near the slice cuts.
    let mesh = grid(35, 35, 0.1);
    let (w, mass) = cotangent_laplacian(&mesh);
    let problem = ActiveProblem::new(&w, &mass);
    let p = params(60);
    let sigma = p.shift * 4.0 * std::f64::consts::PI / problem.total_mass();
    let (dense_values, _) = dense::smallest(&problem, 60).unwrap();
    let mut one = SolveStats::default();
    let (v1, x1) = slices::solve_sliced(&problem, &p, sigma, &mut one, 1000).unwrap();
    let mut many = SolveStats::default();
    let (v3, x3) = slices::solve_sliced(&problem, &p, sigma, &mut many, 20).unwrap();
    assert_eq!(one.krylov_dims.len(), 1, "{one:?}");
    assert!(many.krylov_dims.len() >= 3, "three slices: {many:?}");
    for j in 0..60 {
        let (d, a, b) = (dense_values[j], v1[j], v3[j]);
        let scale = d.abs().max(1.0);
        assert!(
            (a - d).abs() <= 1e-9 * scale,
            "λ{j}: one slice {a} vs dense {d}"
        );
        assert!(
            (b - d).abs() <= 1e-9 * scale,
            "λ{j}: three slices {b} vs dense {d}"
        );
        assert!((a - b).abs() <= 1e-10 * scale, "λ{j}: {a} vs {b}");
    }
    assert!(active_orthonormality_error(&problem, &x1) < 1e-10);
    assert!(active_orthonormality_error(&problem, &x3) < 1e-10);
    let (v3b, x3b) = slices::solve_sliced(&problem, &p, sigma, &mut many, 20).unwrap();
    assert!(v3 == v3b && x3 == x3b, "slicing must be bit-reproducible");
    // Through the public route (which polishes): residuals and determinism.
    let a = eigenbasis(&mesh, &p).unwrap();
    assert!(max_residual(&mesh, &a) < 1e-6);
}

#[test]
fn ldlt_of_an_interior_shift_solves_and_counts() {
    let mesh = bumpy_sphere(2);
    let (w, mass) = cotangent_laplacian(&mesh);
    let problem = ActiveProblem::new(&w, &mass);
    let (values, _) = dense::smallest(&problem, problem.n()).unwrap();
    let tau = 0.5 * (values[30] + values[31]);
    let m = problem.shifted(tau);
    let f = factor::Ldlt::new(&m).unwrap();
    assert_eq!(f.negative_count(), 31);
    assert!(f.pivot_ratio() > 0.0 && f.pivot_ratio() <= 1.0);
    let n = problem.n();
    let mut rng = lanczos::SplitMix(7);
    let rhs = Mat::<f64>::from_fn(n, 5, |_, _| rng.next_f64());
    let mut x = rhs.clone();
    f.solve_in_place(x.as_mut());
    let back = m.as_ref() * x.as_ref();
    let err = (&back - &rhs).norm_l2() / rhs.norm_l2();
    assert!(err < 1e-10, "‖(W − τA)x − b‖/‖b‖ = {err:e}");
}
