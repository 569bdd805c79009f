//! Tests of the iterative (LOBPCG) latent-basis solver against the dense one: eigenvalues,
//! latent subspaces and the maps they induce, point maps, exact consistency, clustered spectra,
//! thread-count independence and the non-convergence error.

use super::latent::{latent_bases_with, latent_maps, latent_pointmaps, LatentBases, LatentSolver};
use super::latent_lobpcg::IterativeParams;
use super::latent_tests::{max_abs_diff, mul, normal, random_orthogonal};
use super::*;
use crate::synth::SplitMix64;
use faer::{Mat, MatRef};

/// Shapes as random points in the unit cube, each to its `k` nearest others and back: the
/// sparse, irregular graph of a real collection's shape-DNA kNN graph.
pub(super) fn knn_like(n: usize, k: usize, seed: u64) -> ShapeGraph {
    let mut rng = SplitMix64::new(seed);
    let p: Vec<[f64; 3]> = (0..n)
        .map(|_| [rng.uniform(), rng.uniform(), rng.uniform()])
        .collect();
    let d: Vec<f64> = (0..n * n)
        .map(|x| {
            let (a, b) = (p[x / n], p[x % n]);
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        })
        .collect();
    ShapeGraph::k_nearest(&d, n, k).unwrap()
}

fn ring_with_chord(n: usize) -> ShapeGraph {
    let mut e = Vec::new();
    for i in 0..n {
        e.push((i, (i + 1) % n));
        e.push(((i + 1) % n, i));
    }
    e.push((0, n / 2));
    e.push((n / 2, 0));
    ShapeGraph::new(n, e).unwrap()
}

/// `C_ij = R_i R_jᵀ + noise · G` (G standard normal per entry).
pub(super) fn noisy_consistent(
    graph: &ShapeGraph,
    k: usize,
    noise: f64,
    seed: u64,
) -> Vec<Mat<f64>> {
    let mut rng = SplitMix64::new(seed);
    let r: Vec<Mat<f64>> = (0..graph.n())
        .map(|_| random_orthogonal(&mut rng, k))
        .collect();
    graph
        .edges()
        .iter()
        .map(|&(i, j)| {
            mul(r[i].as_ref(), r[j].transpose())
                + Mat::from_fn(k, k, |_, _| noise * normal(&mut rng))
        })
        .collect()
}

fn refs(maps: &[Mat<f64>]) -> Vec<MatRef<'_, f64>> {
    maps.iter().map(|m| m.as_ref()).collect()
}

fn iterative(tolerance: f64) -> LatentSolver {
    LatentSolver::Iterative(IterativeParams {
        tolerance,
        objective_tolerance: 0.0,
        ..Default::default()
    })
}

/// The bases stacked as one `nk × m` matrix with orthonormal columns.
fn stacked(l: &LatentBases) -> Mat<f64> {
    let (n, k, m) = (l.bases.len(), l.bases[0].nrows(), l.bases[0].ncols());
    let s = 1.0 / (n as f64).sqrt();
    Mat::from_fn(n * k, m, |r, c| s * l.bases[r / k][(r % k, c)])
}

/// The sine of the largest principal angle between the two latent subspaces,
/// `‖(I − Q_a Q_aᵀ) Q_b‖₂` (accurate near zero, unlike `√(1 − σ_min²)`).
fn subspace_sine(a: &LatentBases, b: &LatentBases) -> f64 {
    let (qa, qb) = (stacked(a), stacked(b));
    let cross = mul(qa.transpose(), qb.as_ref());
    let rest = &qb - mul(qa.as_ref(), cross.as_ref());
    rest.singular_values()
        .unwrap()
        .into_iter()
        .fold(0.0, f64::max)
}

/// `‖M‖₂` from the dense full spectrum.
fn full_norm(graph: &ShapeGraph, maps: &[MatRef<'_, f64>], k: usize, w: Option<&[f64]>) -> f64 {
    let all = latent_bases_with(graph, maps, k, graph.n() * k, w, LatentSolver::Dense).unwrap();
    *all.eigenvalues.last().unwrap()
}

#[test]
fn iterative_matches_dense_on_noisy_weighted_collections() {
    let k = 10;
    let graphs = [
        ShapeGraph::complete(7).unwrap(),
        ring_with_chord(9),
        knn_like(14, 3, 7),
    ];
    for (g_index, g) in graphs.iter().enumerate() {
        let maps = noisy_consistent(g, k, 0.05, 11 + g_index as u64);
        let maps = refs(&maps);
        let mut rng = SplitMix64::new(3);
        let w: Vec<f64> = g.edges().iter().map(|_| rng.range(0.5, 2.0)).collect();
        let norm = full_norm(g, &maps, k, Some(&w));
        for m in [k, k / 2, k + 3] {
            let d = latent_bases_with(g, &maps, k, m, Some(&w), LatentSolver::Dense).unwrap();
            let it = latent_bases_with(g, &maps, k, m, Some(&w), iterative(1e-10)).unwrap();
            let dl = d.eigenvalues.iter().zip(&it.eigenvalues);
            let worst = dl.map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            let sine = subspace_sine(&d, &it);
            eprintln!(
                "graph {g_index}, m = {m}: {} iterations, max |Δλ| / ‖M‖ = {:.2e}, sin θ_max = {sine:.2e}",
                it.iterations,
                worst / norm
            );
            assert!(worst <= 1e-12 * norm, "eigenvalues differ by {worst}");
            assert!(sine < 1e-6, "latent subspaces differ: sin θ = {sine}");
            // The induced maps Y_i Y_jᵀ agree (they do not depend on the basis of the subspace).
            for (a, b) in latent_maps(g, &d).iter().zip(&latent_maps(g, &it)) {
                assert!(max_abs_diff(a.as_ref(), b.as_ref()) < 1e-6);
            }
        }
    }
}

#[test]
fn iterative_recovers_an_exactly_consistent_collection() {
    let k = 12;
    let g = knn_like(16, 3, 5);
    let maps = noisy_consistent(&g, k, 0.0, 9);
    let r = refs(&maps);
    let norm = full_norm(&g, &r, k, None);
    // m = k: the k zero eigenvalues and the input maps exactly.
    let it = latent_bases_with(&g, &r, k, k, None, iterative(1e-10)).unwrap();
    assert!(
        it.eigenvalues.iter().all(|v| v.abs() < 1e-10 * norm),
        "{:?}",
        it.eigenvalues
    );
    for (c, d) in latent_maps(&g, &it).iter().zip(&maps) {
        assert!(max_abs_diff(c.as_ref(), d.as_ref()) < 1e-8);
    }
    // m < k: the wanted eigenvalue 0 is k-fold, so the subspace is not unique, but any answer
    // must satisfy C_ij Y_j = Y_i exactly.
    let half = latent_bases_with(&g, &r, k, k / 2, None, iterative(1e-10)).unwrap();
    for (e, &(i, j)) in g.edges().iter().enumerate() {
        let lhs = mul(maps[e].as_ref(), half.bases[j].as_ref());
        assert!(max_abs_diff(lhs.as_ref(), half.bases[i].as_ref()) < 1e-8);
    }
}

#[test]
fn iterative_handles_a_clustered_spectrum() {
    // Noise 1e-6 splits the k-fold zero eigenvalue by ~1e-12: the individual eigenvectors of the
    // cluster are ill-determined, the cluster's subspace (gap ~ algebraic connectivity) is not.
    let k = 10;
    let g = knn_like(12, 3, 21);
    let maps = noisy_consistent(&g, k, 1e-6, 4);
    let r = refs(&maps);
    let d = latent_bases_with(&g, &r, k, k, None, LatentSolver::Dense).unwrap();
    let it = latent_bases_with(&g, &r, k, k, None, iterative(1e-10)).unwrap();
    let sine = subspace_sine(&d, &it);
    assert!(sine < 1e-8, "sin θ = {sine}");
    for (a, b) in latent_maps(&g, &d).iter().zip(&latent_maps(&g, &it)) {
        assert!(max_abs_diff(a.as_ref(), b.as_ref()) < 1e-8);
    }
}

#[test]
fn iterative_point_maps_equal_the_dense_ones() {
    // Synthetic "eigenbases": 300 random points per shape in a k-dimensional spectral space.
    let (k, n) = (12, 14);
    let g = knn_like(n, 3, 13);
    let maps = noisy_consistent(&g, k, 0.03, 8);
    let r = refs(&maps);
    let mut rng = SplitMix64::new(99);
    let phi: Vec<Mat<f64>> = (0..n)
        .map(|_| Mat::from_fn(300, k, |_, _| normal(&mut rng)))
        .collect();
    let embed = |l: &LatentBases| -> Vec<Mat<f64>> {
        phi.iter()
            .zip(&l.bases)
            .map(|(p, y)| mul(p.as_ref(), y.as_ref()))
            .collect()
    };
    let d = latent_bases_with(&g, &r, k, k, None, LatentSolver::Dense).unwrap();
    let it = latent_bases_with(&g, &r, k, k, None, iterative(1e-10)).unwrap();
    let pd = latent_pointmaps(&g, &embed(&d)).unwrap();
    let pi = latent_pointmaps(&g, &embed(&it)).unwrap();
    assert_eq!(pd, pi);
}

#[test]
fn iterative_results_do_not_depend_on_the_thread_count() {
    let k = 10;
    let g = knn_like(14, 3, 2);
    let maps = noisy_consistent(&g, k, 0.05, 6);
    let r = refs(&maps);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| latent_bases_with(&g, &r, k, k, None, iterative(1e-10)).unwrap())
    };
    let one = run(1);
    for threads in [2, 3, 5] {
        let other = run(threads);
        assert_eq!(one.eigenvalues, other.eigenvalues, "{threads} threads");
        assert_eq!(one.iterations, other.iterations);
        for (a, b) in one.bases.iter().zip(&other.bases) {
            assert!(a == b, "{threads} threads: bases differ");
        }
    }
}

#[test]
fn auto_is_the_dense_solver_on_small_problems() {
    let k = 8;
    let g = knn_like(10, 3, 1);
    let maps = noisy_consistent(&g, k, 0.05, 1);
    let r = refs(&maps);
    let auto = latent_bases(&g, &r, k, k, None).unwrap();
    let dense = latent_bases_with(&g, &r, k, k, None, LatentSolver::Dense).unwrap();
    assert_eq!(auto.eigenvalues, dense.eigenvalues);
    assert!(auto.bases.iter().zip(&dense.bases).all(|(a, b)| a == b));
    assert_eq!(auto.iterations, 0);
}

#[test]
fn iterative_errors() {
    let k = 10;
    let g = knn_like(14, 3, 2);
    let maps = noisy_consistent(&g, k, 0.3, 6);
    let r = refs(&maps);
    let capped = LatentSolver::Iterative(IterativeParams {
        tolerance: 1e-12,
        objective_tolerance: 0.0,
        max_iterations: 2,
        ..Default::default()
    });
    match latent_bases_with(&g, &r, k, k, None, capped) {
        Err(CyclesError::LatentNotConverged {
            iterations,
            residual,
            tolerance,
        }) => {
            assert_eq!(iterations, 2);
            assert!(residual > tolerance && residual.is_finite());
        }
        other => panic!("expected LatentNotConverged, got {other:?}"),
    }
    assert!(matches!(
        latent_bases_with(&g, &r, k, k, None, iterative(0.0)),
        Err(CyclesError::Parameter { .. })
    ));
    for bad in [1.0, -1e-3, f64::NAN] {
        let solver = LatentSolver::Auto(IterativeParams {
            objective_tolerance: bad,
            ..Default::default()
        });
        assert!(matches!(
            latent_bases_with(&g, &r, k, k, None, solver),
            Err(CyclesError::Parameter {
                name: "consistency.latent_objective_tolerance",
                ..
            })
        ));
    }
    // A block too large for the iterative solver is refused, not solved badly.
    assert!(matches!(
        latent_bases_with(&g, &r, k, 100, None, iterative(1e-9)),
        Err(CyclesError::Parameter { .. })
    ));
}

#[test]
fn both_preconditioners_match_dense_also_on_inconsistent_maps() {
    // Random Gaussian maps: no consistent frames at all, so the connection preconditioner's
    // frames are poor; it must still converge to the dense answer (only more slowly).
    let k = 6;
    let g = knn_like(15, 3, 31);
    let mut rng = SplitMix64::new(77);
    let maps: Vec<Mat<f64>> = g
        .edges()
        .iter()
        .map(|_| Mat::from_fn(k, k, |_, _| normal(&mut rng) / (k as f64).sqrt()))
        .collect();
    let r = refs(&maps);
    let norm = full_norm(&g, &r, k, None);
    let d = latent_bases_with(&g, &r, k, k, None, LatentSolver::Dense).unwrap();
    for kind in [
        PreconditionerKind::Connection,
        PreconditionerKind::BlockJacobi,
    ] {
        let solver = LatentSolver::Iterative(IterativeParams {
            tolerance: 1e-10,
            objective_tolerance: 0.0,
            preconditioner: kind,
            ..Default::default()
        });
        let it = latent_bases_with(&g, &r, k, k, None, solver).unwrap();
        let worst = d
            .eigenvalues
            .iter()
            .zip(&it.eigenvalues)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        let sine = subspace_sine(&d, &it);
        eprintln!(
            "{kind:?}: {} iterations, |Δλ| / ‖M‖ = {:.1e}, sin θ = {sine:.1e}",
            it.iterations,
            worst / norm
        );
        assert!(
            worst <= 1e-12 * norm,
            "{kind:?}: eigenvalues differ by {worst}"
        );
        assert!(sine < 1e-6, "{kind:?}: sin θ = {sine}");
    }
}

#[test]
fn auto_is_the_iterative_solver_above_the_cutoff() {
    // 41 shapes × k = 100 = 4100 > DENSE_MAX_NK unknowns; m = k: the whole near-null cluster, so
    // the gap at m is wide and LOBPCG quick.
    let (n, k, m) = (41, 100, 100);
    assert!(n * k > DENSE_MAX_NK);
    let g = knn_like(n, 3, 4);
    let maps = noisy_consistent(&g, k, 0.01, 2);
    let r = refs(&maps);
    let auto = latent_bases(&g, &r, k, m, None).unwrap();
    let default = LatentSolver::Iterative(IterativeParams::default());
    let it = latent_bases_with(&g, &r, k, m, None, default).unwrap();
    assert!(auto.iterations > 0);
    assert_eq!(auto.eigenvalues, it.eigenvalues);
    assert!(auto.bases.iter().zip(&it.bases).all(|(a, b)| a == b));
    // And the default stopping rules leave it at the eigenvalues of a tight solve.
    let tight = latent_bases_with(&g, &r, k, m, None, iterative(1e-9)).unwrap();
    for (a, b) in auto.eigenvalues.iter().zip(&tight.eigenvalues) {
        assert!((a - b).abs() <= 1e-12 * b.abs(), "{a} vs {b}");
    }
}

#[test]
fn the_objective_rule_stops_a_solve_whose_residuals_cannot_reach_the_tolerance() {
    // Heavy noise packs the wanted spectrum against the next eigenvalues (as real maps do at
    // m = k): the last wanted eigenvectors converge very slowly, the objective Σθ fast. With an
    // unattainable residual tolerance the objective rule must stop the solve, and the subspace it
    // returns must be near-optimal: Σθ ≥ Σλ (Ritz values bound the eigenvalues from above) and
    // within the rule's tolerance of it.
    use super::latent_lobpcg::{block_size, lobpcg, start_block, LatentOperator, Preconditioner};
    let k = 12;
    let g = knn_like(30, 4, 5);
    let maps = noisy_consistent(&g, k, 0.3, 17);
    let r = refs(&maps);
    let dense = latent_bases_with(&g, &r, k, k, None, LatentSolver::Dense).unwrap();
    let optimum: f64 = dense.eigenvalues.iter().sum();
    let params = IterativeParams {
        tolerance: 1e-15,
        ..Default::default()
    };
    let op = LatentOperator::new(&g, &r, k, None);
    let pre = Preconditioner::new(params.preconditioner, &op, &g, &r, None).unwrap();
    let start = start_block(&g, &r, k, block_size(k, params.guard));
    let eig = lobpcg(&op, &pre, start, k, &params).unwrap();
    assert!(eig.stalled, "{} iterations", eig.iterations);
    assert!(eig.residual > params.tolerance);
    let objective: f64 = eig.values.iter().sum();
    assert!(
        objective >= optimum - 1e-9 * optimum,
        "{objective} < {optimum}"
    );
    // The rule bounds the last window's decrease; the distance to the optimum is a small
    // multiple of it for a linearly converging solve.
    let gap = (objective - optimum) / optimum;
    assert!(
        gap < 50.0 * params.objective_tolerance,
        "relative gap {gap:.2e}"
    );
    // Without the rule the same solve runs into the iteration cap.
    let strict = IterativeParams {
        objective_tolerance: 0.0,
        max_iterations: eig.iterations,
        ..params
    };
    let start = start_block(&g, &r, k, block_size(k, strict.guard));
    assert!(matches!(
        lobpcg(&op, &pre, start, k, &strict),
        Err(CyclesError::LatentNotConverged { .. })
    ));
}
