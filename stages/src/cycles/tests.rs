//! Tests of the collection stages against analytic answers, brute force and properties.

use super::basis::canonical;
use super::refine::objective_and_gradient;
use super::weights::incidence;
use super::*;
use crate::synth::SplitMix64;
use faer::{Accum, Mat, Par};

fn normal(rng: &mut SplitMix64) -> f64 {
    let u1 = rng.uniform().max(1e-300);
    let u2 = rng.uniform();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn random_matrix(rng: &mut SplitMix64, k: usize, scale: f64) -> Mat<f64> {
    Mat::from_fn(k, k, |_, _| scale * normal(rng))
}

/// A random orthogonal matrix by Gram–Schmidt on a Gaussian matrix.
fn random_orthogonal(rng: &mut SplitMix64, k: usize) -> Mat<f64> {
    let mut q = random_matrix(rng, k, 1.0);
    for j in 0..k {
        for p in 0..j {
            let d: f64 = (0..k).map(|i| q[(i, j)] * q[(i, p)]).sum();
            for i in 0..k {
                q[(i, j)] -= d * q[(i, p)];
            }
        }
        let n: f64 = (0..k).map(|i| q[(i, j)] * q[(i, j)]).sum::<f64>().sqrt();
        for i in 0..k {
            q[(i, j)] /= n;
        }
    }
    q
}

fn mul(a: &Mat<f64>, b: faer::MatRef<'_, f64>) -> Mat<f64> {
    let mut c = Mat::zeros(a.nrows(), b.ncols());
    faer::linalg::matmul::matmul(&mut c, Accum::Replace, a, b, 1.0, Par::Seq);
    c
}

fn frob(a: &Mat<f64>, b: &Mat<f64>) -> f64 {
    let mut s = 0.0;
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            s += (a[(i, j)] - b[(i, j)]).powi(2);
        }
    }
    s.sqrt()
}

/// `C_ij = R_i R_jᵀ`: orthogonal and exactly consistent (`C_ij C_jl = C_il`).
fn consistent_maps(graph: &ShapeGraph, k: usize, seed: u64) -> Vec<Mat<f64>> {
    let mut rng = SplitMix64::new(seed);
    let r: Vec<Mat<f64>> = (0..graph.n())
        .map(|_| random_orthogonal(&mut rng, k))
        .collect();
    graph
        .edges()
        .iter()
        .map(|&(i, j)| mul(&r[i], r[j].transpose()))
        .collect()
}

fn spread_at(graph: &ShapeGraph, basis: &CycleBasis, w: &[f64]) -> f64 {
    let j = incidence(graph, &basis.sup);
    let mut m = Mat::<f64>::zeros(j.nrows(), j.nrows());
    for c in 0..j.ncols() {
        for a in 0..j.nrows() {
            for b in 0..j.nrows() {
                m[(a, b)] += w[c] * j[(a, c)] * j[(b, c)];
            }
        }
    }
    let ev = m.self_adjoint_eigenvalues(faer::Side::Lower).unwrap();
    // The restriction to the range drops exactly the |V| − 1 zero eigenvalues of the cut space.
    let skip = ev.len() - graph.cycle_rank();
    ev[ev.len() - 1] - ev[skip]
}

fn undirected(n: usize, pairs: &[(usize, usize)]) -> ShapeGraph {
    let edges = pairs.iter().flat_map(|&(a, b)| [(a, b), (b, a)]).collect();
    ShapeGraph::new(n, edges).unwrap()
}

// ---------- graph ----------

#[test]
fn complete_graph_counts() {
    for n in 2..8 {
        let g = ShapeGraph::complete(n).unwrap();
        assert_eq!(g.edges().len(), n * (n - 1));
        assert_eq!(g.undirected_edges().len(), n * (n - 1) / 2);
        assert_eq!(g.cycle_rank(), (n - 1) * (n - 2) / 2);
        for (e, &(i, j)) in g.edges().iter().enumerate() {
            assert_eq!(g.edge_index(i, j), Some(e));
        }
    }
}

#[test]
fn graph_validation_errors() {
    assert!(matches!(
        ShapeGraph::new(3, vec![(0, 1), (1, 1)]),
        Err(CyclesError::SelfLoop { i: 1 })
    ));
    assert!(matches!(
        ShapeGraph::new(3, vec![(0, 1), (1, 2), (0, 1)]),
        Err(CyclesError::DuplicateEdge { i: 0, j: 1 })
    ));
    assert!(matches!(
        ShapeGraph::new(3, vec![(0, 3)]),
        Err(CyclesError::VertexOutOfRange { i: 0, j: 3, n: 3 })
    ));
    let err = ShapeGraph::new(5, vec![(0, 1), (1, 0), (2, 3), (3, 4)]).unwrap_err();
    assert_eq!(
        err,
        CyclesError::Disconnected {
            components: 2,
            unreached: 2
        }
    );
    assert!(err.to_string().contains("not connected"));
    // A direction-only connection still connects the underlying graph.
    assert!(ShapeGraph::new(3, vec![(0, 1), (2, 1)]).is_ok());
}

#[test]
fn k_nearest_on_a_line() {
    // Shapes at positions 0, 1, 3, 6, 10: nearest of each is its left or right neighbour.
    let x: [f64; 5] = [0.0, 1.0, 3.0, 6.0, 10.0];
    let n = x.len();
    let d: Vec<f64> = (0..n * n).map(|t| (x[t / n] - x[t % n]).abs()).collect();
    let g = ShapeGraph::k_nearest(&d, n, 1).unwrap();
    let mut expected = vec![
        (0, 1),
        (1, 0),
        (1, 2),
        (2, 1),
        (2, 3),
        (3, 2),
        (3, 4),
        (4, 3),
    ];
    expected.sort_unstable();
    assert_eq!(g.edges(), expected.as_slice());
    let g2 = ShapeGraph::k_nearest(&d, n, 2).unwrap();
    assert!(g2.edge_index(0, 2).is_some() && g2.edge_index(2, 0).is_some());
    assert!(g2.edge_index(0, 3).is_none());
    // Two far-apart clusters with k = 1 disconnect.
    let y: [f64; 4] = [0.0, 1.0, 100.0, 101.0];
    let d: Vec<f64> = (0..16).map(|t| (y[t / 4] - y[t % 4]).abs()).collect();
    assert!(matches!(
        ShapeGraph::k_nearest(&d, 4, 1),
        Err(CyclesError::Disconnected { .. })
    ));
    assert!(matches!(
        ShapeGraph::k_nearest(&d, 4, 4),
        Err(CyclesError::Parameter {
            name: "graph.k",
            ..
        })
    ));
}

#[test]
fn shape_dna_properties() {
    let a: Vec<f64> = (0..40).map(|i| (i as f64).powf(1.1)).collect(); // a[0] = 0: a zero mode
    let scaled: Vec<f64> = a.iter().map(|v| 3.7 * v).collect();
    assert!(shape_dna_distance(&a, &scaled, 30).unwrap() < 1e-14);
    let b: Vec<f64> = (0..40).map(|i| (i as f64).powf(1.2)).collect();
    let dab = shape_dna_distance(&a, &b, 30).unwrap();
    let dba = shape_dna_distance(&b, &a, 30).unwrap();
    assert!(dab > 0.05);
    assert!((dab - dba).abs() < 1e-15);
    assert!(matches!(
        shape_dna_distance(&a[..20], &b, 30),
        Err(CyclesError::TooFewEigenvalues { needed: 30, .. })
    ));
    // The k-nearest graph from spectra links the two similar spectra.
    let c: Vec<f64> = (0..40).map(|i| 2.0 * (i as f64).powf(1.11)).collect();
    let spectra: Vec<&[f64]> = vec![&a, &b, &c];
    let g = ShapeGraph::from_params(
        &GraphParams {
            kind: GraphKind::KNearest { k: 1 },
            shape_dna_count: 30,
        },
        &spectra,
    )
    .unwrap();
    assert!(g.edge_index(0, 2).is_some() && g.edge_index(2, 0).is_some());
}

#[test]
fn graph_params_serde_round_trip() {
    let p = GraphParams {
        kind: GraphKind::KNearest { k: 3 },
        shape_dna_count: 20,
    };
    let s = serde_json::to_string(&p).unwrap();
    assert_eq!(serde_json::from_str::<GraphParams>(&s).unwrap(), p);
    assert!(serde_json::from_str::<ConsistencyParams>(r#"{"kk": 3}"#).is_err());
    assert_eq!(
        serde_json::from_str::<ConsistencyParams>("{}").unwrap(),
        ConsistencyParams::default()
    );
}

// ---------- basis ----------

#[test]
fn complete_graph_basis_is_triangles() {
    for n in 3..9 {
        let g = ShapeGraph::complete(n).unwrap();
        let b = cycle_basis(&g);
        assert_eq!(b.min.len(), (n - 1) * (n - 2) / 2);
        assert_eq!(b.sup.len(), n * (n - 1) * (n - 2) / 6, "all triangles");
        assert!(b.sup.iter().all(|c| c.len() == 3));
        assert_eq!((b.root, b.depth), (0, 1));
        // The minimum-depth root's cycles are the triangles through it.
        assert!(b.min.iter().all(|&c| b.sup[c][0] == 0));
        for c in &b.sup {
            assert_eq!(&canonical(c), c);
        }
    }
}

fn assert_valid_simple_cycles(g: &ShapeGraph, b: &CycleBasis) {
    for c in &b.sup {
        let mut v = c.clone();
        v.sort_unstable();
        v.dedup();
        assert_eq!(v.len(), c.len(), "cycle {c:?} repeats a vertex");
        assert!(c.len() >= 3);
        for t in 0..c.len() {
            let (x, y) = (c[t], c[(t + 1) % c.len()]);
            assert!(g.neighbours(x).contains(&y), "{c:?} uses a non-edge");
        }
    }
    // C_min spans the cycle space: its incidence has full rank d.
    let cmin: Vec<Cycle> = b.min.iter().map(|&c| b.sup[c].clone()).collect();
    let j = incidence(g, &cmin);
    let sv = j.singular_values().unwrap();
    let rank = sv.iter().filter(|&&s| s > 1e-9).count();
    assert_eq!(rank, g.cycle_rank());
    assert_eq!(b.min.len(), g.cycle_rank());
}

#[test]
fn basis_on_sparse_graphs() {
    // A ring of 6: one hexagon.
    let ring: Vec<(usize, usize)> = (0..6).map(|i| (i, (i + 1) % 6)).collect();
    let g = undirected(6, &ring);
    let b = cycle_basis(&g);
    assert_eq!(b.sup, vec![vec![0, 1, 2, 3, 4, 5]]);
    assert_eq!(b.min, vec![0]);
    assert_valid_simple_cycles(&g, &b);
    // A 3 × 4 grid: rank 6; the path graph plus a pendant vertex keeps the minimum-depth root.
    let mut grid = Vec::new();
    for r in 0..3 {
        for c in 0..4 {
            let v = r * 4 + c;
            if c < 3 {
                grid.push((v, v + 1));
            }
            if r < 2 {
                grid.push((v, v + 4));
            }
        }
    }
    let g = undirected(12, &grid);
    let b = cycle_basis(&g);
    assert_eq!(g.cycle_rank(), 6);
    assert_valid_simple_cycles(&g, &b);
    assert!(
        b.sup.iter().any(|c| c.len() > 4),
        "BFS cycles are longer than faces"
    );
    // Centre vertices 5 and 6 have depth 3; 5 wins the tie.
    assert_eq!((b.root, b.depth), (5, 3));
    // A random sparse connected graph.
    let mut rng = SplitMix64::new(7);
    let mut pairs: Vec<(usize, usize)> = (1..15)
        .map(|v| ((rng.next_u64() % v as u64) as usize, v))
        .collect();
    for _ in 0..12 {
        let a = (rng.next_u64() % 15) as usize;
        let c = (rng.next_u64() % 15) as usize;
        if a != c && !pairs.contains(&(a.min(c), a.max(c))) {
            pairs.push((a.min(c), a.max(c)));
        }
    }
    let pairs: Vec<(usize, usize)> = pairs.iter().map(|&(a, c)| (a.min(c), a.max(c))).collect();
    let g = undirected(15, &pairs);
    assert_valid_simple_cycles(&g, &cycle_basis(&g));
}

#[test]
fn orientation_rules() {
    let g = ShapeGraph::complete(4).unwrap();
    let b = cycle_basis(&g);
    let w = vec![0.25; b.sup.len()];
    let oriented = orient(&g, &b.sup, &w).unwrap();
    assert_eq!(oriented.len(), 2 * b.sup.len());
    assert_eq!(oriented[0].vertices, vec![0, 1, 2]);
    assert_eq!(oriented[1].vertices, vec![0, 2, 1]);
    assert_eq!(
        oriented[1].edges,
        vec![
            g.edge_index(0, 2).unwrap(),
            g.edge_index(2, 1).unwrap(),
            g.edge_index(1, 0).unwrap()
        ]
    );
    // A directed 3-cycle graph: one orientation only.
    let g = ShapeGraph::new(3, vec![(0, 1), (1, 2), (2, 0)]).unwrap();
    let b = cycle_basis(&g);
    let o = orient(&g, &b.sup, &[1.0]).unwrap();
    assert_eq!(o.len(), 1);
    assert_eq!(o[0].vertices, vec![0, 1, 2]);
    // An acyclic orientation of a triangle: neither direction.
    let g = ShapeGraph::new(3, vec![(0, 1), (1, 2), (0, 2)]).unwrap();
    let b = cycle_basis(&g);
    assert!(matches!(
        orient(&g, &b.sup, &[1.0]),
        Err(CyclesError::NoOrientation { .. })
    ));
}

// ---------- weights ----------

fn assert_feasible(b: &CycleBasis, w: &Weights) {
    let sum: f64 = w.w.iter().sum();
    assert!((sum - 1.0).abs() < 1e-9, "sum {sum}");
    assert!(w.w.iter().all(|&x| x >= -1e-15));
    for &c in &b.min {
        assert!(w.w[c] >= w.delta - 1e-12);
    }
}

#[test]
fn triangle_weight_is_one() {
    let g = ShapeGraph::complete(3).unwrap();
    let b = cycle_basis(&g);
    let w = cycle_weights(&g, &b, &WeightParams::default()).unwrap();
    assert_eq!(w.w.len(), 1);
    assert!((w.w[0] - 1.0).abs() < 1e-12);
    assert!(w.spread.abs() < 1e-12 && w.converged);
    assert_eq!((w.dimension, w.delta), (1, 0.25));
}

#[test]
fn complete_graphs_reach_zero_spread() {
    // By symmetry the uniform weights make M ∝ I on the cycle space (spread 0), so the optimum is 0.
    for n in 4..7 {
        let g = ShapeGraph::complete(n).unwrap();
        let b = cycle_basis(&g);
        let uniform = vec![1.0 / b.sup.len() as f64; b.sup.len()];
        assert!(spread_at(&g, &b, &uniform) < 1e-12);
        let w = cycle_weights(&g, &b, &WeightParams::default()).unwrap();
        assert_feasible(&b, &w);
        let scale = (w.lambda_min + w.lambda_max) / 2.0;
        assert!(w.converged, "n = {n}: {w:?}");
        assert!(
            w.spread <= 1e-2 * scale + 1e-12,
            "n = {n}: spread {}",
            w.spread
        );
        assert!((spread_at(&g, &b, &w.w) - w.spread).abs() < 1e-10);
    }
}

#[test]
fn weights_match_brute_force_on_a_diamond() {
    // K4 minus the edge (2, 3): two triangles and a 4-cycle, d = 2.
    let g = undirected(4, &[(0, 1), (0, 2), (0, 3), (1, 2), (1, 3)]);
    let b = cycle_basis(&g);
    assert_eq!(b.sup.len(), 3);
    let w = cycle_weights(
        &g,
        &b,
        &WeightParams {
            tolerance: 1e-6,
            ..Default::default()
        },
    )
    .unwrap();
    assert_feasible(&b, &w);
    assert!(w.converged);
    // Grid over the feasible set (w_c ≥ δ on C_min, Σ = 1).
    let steps = 400;
    let mut best = f64::INFINITY;
    for a in 0..=steps {
        for c in 0..=(steps - a) {
            let mut x = [a as f64 / steps as f64, c as f64 / steps as f64, 0.0];
            x[2] = 1.0 - x[0] - x[1];
            if b.min.iter().any(|&m| x[m] < w.delta - 1e-15) {
                continue;
            }
            best = best.min(spread_at(&g, &b, &x));
        }
    }
    assert!(
        w.lower_bound <= best + 1e-12,
        "bound {} > grid {best}",
        w.lower_bound
    );
    assert!(
        w.spread <= best + 1e-4,
        "solver {} vs grid {best}",
        w.spread
    );
    assert!(w.spread < w.initial_spread);
}

#[test]
fn weight_certificate_holds_on_a_random_graph() {
    let g = undirected(
        7,
        &[
            (0, 1),
            (1, 2),
            (2, 3),
            (3, 4),
            (4, 5),
            (5, 6),
            (6, 0),
            (0, 3),
            (1, 5),
            (2, 6),
            (0, 4),
        ],
    );
    let b = cycle_basis(&g);
    let w = cycle_weights(&g, &b, &WeightParams::default()).unwrap();
    assert_feasible(&b, &w);
    assert!(w.converged, "{w:?}");
    assert!(w.lower_bound <= w.spread);
    assert!(w.spread < w.initial_spread);
    // No random feasible point beats the certified bound.
    let mut rng = SplitMix64::new(3);
    let free = 1.0 - w.delta * b.min.len() as f64;
    for _ in 0..300 {
        let raw: Vec<f64> = (0..b.sup.len())
            .map(|_| -rng.uniform().max(1e-300).ln())
            .collect();
        let total: f64 = raw.iter().sum();
        let mut x: Vec<f64> = raw.iter().map(|r| free * r / total).collect();
        for &c in &b.min {
            x[c] += w.delta;
        }
        assert!(spread_at(&g, &b, &x) >= w.lower_bound - 1e-12);
    }
}

// ---------- sampling ----------

#[test]
fn sampling_keeps_everything_on_complete_graph_with_reference_settings() {
    let g = ShapeGraph::complete(10).unwrap();
    let b = cycle_basis(&g);
    let w = cycle_weights(&g, &b, &WeightParams::default()).unwrap();
    let s = sample(&b, &w.w, &SamplingParams::default()).unwrap();
    assert_eq!(s.dropped, 0);
    assert_eq!(s.cycles.len(), b.sup.len());
    let mut all = s.cycles.clone();
    all.sort_unstable();
    assert_eq!(all, (0..b.sup.len()).collect::<Vec<_>>());
    for (&c, &ws) in s.cycles.iter().zip(&s.weights) {
        assert_eq!(ws, w.w[c]);
    }
    let set = weighted_cycles(&g, &CycleWeightsParams::default()).unwrap();
    assert_eq!(set.cycles.len(), 240);
}

/// The default target: every cycle on complete graphs of up to 12 shapes (the reference's
/// result), and 4 per dimension of the cycle space where `C_sup` is larger, so that the cycles
/// Eq. 12 runs over grow linearly with the edges.
#[test]
fn the_default_target_keeps_complete_graphs_whole_and_is_linear_on_sparse_ones() {
    for n in [3, 5, 10, 12] {
        let b = cycle_basis(&ShapeGraph::complete(n).unwrap());
        assert!(default_target(&b) >= b.sup.len(), "n = {n}");
    }
    let b = cycle_basis(&ShapeGraph::complete(13).unwrap());
    assert_eq!(default_target(&b), CYCLES_PER_DIMENSION * b.min.len());
    assert!(default_target(&b) < b.sup.len());
    // A sparse graph: 40 shapes on a ring, each also linked to the shapes 2 and 5 further on.
    let n = 40;
    let edges: Vec<(usize, usize)> = (0..n)
        .flat_map(|i| {
            [1, 2, 5]
                .into_iter()
                .flat_map(move |s| [(i, (i + s) % n), ((i + s) % n, i)])
        })
        .collect();
    let g = ShapeGraph::new(n, edges).unwrap();
    let b = cycle_basis(&g);
    let d = b.min.len();
    assert_eq!(d, g.undirected_edges().len() - n + 1);
    assert_eq!(default_target(&b), CYCLES_PER_DIMENSION * d);
    assert!(
        b.sup.len() > CYCLES_PER_DIMENSION * d,
        "{} candidates",
        b.sup.len()
    );
    let w = cycle_weights(&g, &b, &WeightParams::default()).unwrap();
    let s = sample(&b, &w.w, &SamplingParams::default()).unwrap();
    assert_eq!(&s.cycles[..d], b.min.as_slice());
    let kept = s.cycles.len() as f64;
    let wanted = (CYCLES_PER_DIMENSION * d) as f64;
    assert!(
        (kept - wanted).abs() < 0.15 * wanted,
        "{kept} cycles kept, {wanted} expected"
    );
    assert_eq!(s.dropped, b.sup.len() - s.cycles.len());
}

/// The `cycle_weights` stage runs on a basis read back from the store: a basis that went through
/// serialisation gives exactly the cycles and weights of the one-step [`weighted_cycles`], on a
/// graph that is not complete, with a target (12 of its 20 candidates) at which sampling drops
/// cycles and the seed matters.
#[test]
fn weights_on_a_stored_basis_are_those_of_the_one_step_path() {
    let edges: Vec<(usize, usize)> = (0..7)
        .flat_map(|i| {
            let (j, l) = ((i + 1) % 7, (i + 3) % 7);
            [(i, j), (j, i), (i, l), (l, i)]
        })
        .collect();
    let g = ShapeGraph::new(7, edges).unwrap();
    let params = CycleWeightsParams {
        sampling: SamplingParams {
            target: Some(12),
            ..SamplingParams::default()
        },
        ..CycleWeightsParams::default()
    };
    let direct = weighted_cycles(&g, &params).unwrap();
    let stored: CycleBasis =
        serde_json::from_str(&serde_json::to_string(&cycle_basis(&g)).unwrap()).unwrap();
    let split = weighted_cycles_of(&g, stored, &params).unwrap();
    assert_eq!(split.basis, direct.basis);
    assert_eq!(split.weights, direct.weights);
    assert_eq!(split.sampled, direct.sampled);
    assert_eq!(split.cycles, direct.cycles);
    assert_eq!(direct.basis.sup.len(), 20);
    assert!(direct.sampled.dropped > 0);
    assert!(!direct.cycles.is_empty());
}

#[test]
fn sampling_is_deterministic_and_unbiased() {
    let g = ShapeGraph::complete(10).unwrap();
    let b = cycle_basis(&g);
    let mut rng = SplitMix64::new(11);
    let w: Vec<f64> = (0..b.sup.len()).map(|_| 0.1 + rng.uniform()).collect();
    let params = SamplingParams {
        target: Some(b.min.len() + 20),
        eta: None,
        seed: 5,
    };
    let a = sample(&b, &w, &params).unwrap();
    assert_eq!(a, sample(&b, &w, &params).unwrap());
    let other = sample(
        &b,
        &w,
        &SamplingParams {
            seed: 6,
            ..params.clone()
        },
    )
    .unwrap();
    assert_ne!(a.cycles, other.cycles);
    assert!(a.eta > 0.0 && a.eta <= 1.0);
    assert_eq!(&a.cycles[..b.min.len()], b.min.as_slice());
    // The expected sample size is M = 20; the reweighted sum estimates the full sum.
    let orig_sum: f64 = (0..b.sup.len())
        .filter(|c| !b.min.contains(c))
        .map(|c| w[c])
        .sum();
    let (mut count, mut est) = (0.0, 0.0);
    let runs = 400;
    for seed in 0..runs {
        let s = sample(
            &b,
            &w,
            &SamplingParams {
                seed,
                ..params.clone()
            },
        )
        .unwrap();
        count += (s.cycles.len() - b.min.len()) as f64;
        est += s.weights[b.min.len()..].iter().sum::<f64>();
    }
    let (count, est) = (count / runs as f64, est / runs as f64);
    assert!((count - 20.0).abs() < 1.5, "mean sample size {count}");
    assert!(
        (est - orig_sum).abs() < 0.05 * orig_sum,
        "{est} vs {orig_sum}"
    );
    assert!(matches!(
        sample(
            &b,
            &w,
            &SamplingParams {
                eta: Some(1.5),
                ..params
            }
        ),
        Err(CyclesError::Parameter {
            name: "sampling.eta",
            ..
        })
    ));
}

// ---------- refinement ----------

#[test]
fn gradient_matches_finite_differences() {
    let mut rng = SplitMix64::new(21);
    let k = 4;
    // Complete graph (triangles, both orientations) plus 4-cycles from a ring graph.
    for g in [
        ShapeGraph::complete(4).unwrap(),
        undirected(5, &[(0, 1), (1, 2), (2, 3), (3, 4), (4, 0), (0, 2)]),
    ] {
        let b = cycle_basis(&g);
        let w: Vec<f64> = (0..b.sup.len()).map(|_| 0.2 + rng.uniform()).collect();
        let cycles = orient(&g, &b.sup, &w).unwrap();
        let maps: Vec<Mat<f64>> = (0..g.edges().len())
            .map(|_| {
                let q = random_orthogonal(&mut rng, k);
                let n = random_matrix(&mut rng, k, 0.3);
                &q + &n
            })
            .collect();
        let initial: Vec<Mat<f64>> = (0..g.edges().len())
            .map(|_| random_matrix(&mut rng, k, 1.0))
            .collect();
        let (f, grad) = objective_and_gradient(&maps, &initial, &cycles, 0.7, 1.3);
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        for trial in 0..40 {
            let idx = (rng.next_u64() as usize) % grad.len();
            let (e, r) = (idx / (k * k), idx % (k * k));
            let (i, j) = (r % k, r / k);
            let mut plus = maps.clone();
            plus[e][(i, j)] += h;
            let mut minus = maps.clone();
            minus[e][(i, j)] -= h;
            let fp = objective_and_gradient(&plus, &initial, &cycles, 0.7, 1.3).0;
            let fm = objective_and_gradient(&minus, &initial, &cycles, 0.7, 1.3).0;
            let fd = (fp - fm) / (2.0 * h);
            let err = (fd - grad[idx]).abs() / (1.0 + grad[idx].abs());
            worst = worst.max(err);
            assert!(
                err < 1e-6,
                "trial {trial}: fd {fd} vs analytic {} (f = {f})",
                grad[idx]
            );
        }
        assert!(worst < 1e-6);
    }
}

#[test]
fn consistent_maps_are_left_unchanged() {
    let g = ShapeGraph::complete(6).unwrap();
    let maps = consistent_maps(&g, 12, 4);
    let set = weighted_cycles(&g, &CycleWeightsParams::default()).unwrap();
    let report = refine_consistency(
        &g,
        &maps,
        &set.cycles,
        &ConsistencyParams {
            k: 12,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(
        report.objective_history[0] < 1e-20,
        "{:?}",
        report.objective_history
    );
    assert!(report.converged);
    assert_eq!(report.block, 12);
    for (a, b) in report.maps.iter().zip(&maps) {
        assert!(frob(a, b) < 1e-10);
    }
    assert!(report.final_cycle_residual < 1e-10);
}

fn noisy(maps: &[Mat<f64>], rng: &mut SplitMix64, scale: f64) -> Vec<Mat<f64>> {
    maps.iter()
        .map(|m| {
            let n = random_matrix(rng, m.nrows(), scale);
            m + &n
        })
        .collect()
}

#[test]
fn objective_decreases_monotonically_and_cycles_improve() {
    let g = ShapeGraph::complete(7).unwrap();
    let truth = consistent_maps(&g, 10, 8);
    let mut rng = SplitMix64::new(9);
    let maps = noisy(&truth, &mut rng, 0.05);
    let set = weighted_cycles(&g, &CycleWeightsParams::default()).unwrap();
    let report = refine_consistency(
        &g,
        &maps,
        &set.cycles,
        &ConsistencyParams {
            k: 10,
            ..Default::default()
        },
    )
    .unwrap();
    let h = &report.objective_history;
    assert!(h.len() > 3);
    for t in 1..h.len() {
        assert!(h[t] <= h[t - 1], "iteration {t}: {} > {}", h[t], h[t - 1]);
    }
    assert!(h[h.len() - 1] < 0.1 * h[0], "{h:?}");
    assert!(report.final_cycle_residual < 0.2 * report.initial_cycle_residual);
    // Refined maps are closer to the truth than the noisy input.
    let before: f64 = maps
        .iter()
        .zip(&truth)
        .map(|(a, b)| frob(a, b).powi(2))
        .sum();
    let after: f64 = report
        .maps
        .iter()
        .zip(&truth)
        .map(|(a, b)| frob(a, b).powi(2))
        .sum();
    assert!(after < 0.5 * before, "{after} vs {before}");
}

#[test]
fn a_corrupted_edge_is_repaired() {
    let g = ShapeGraph::complete(8).unwrap();
    let k = 10;
    let truth = consistent_maps(&g, k, 12);
    let mut maps = truth.clone();
    let bad = g.edge_index(2, 5).unwrap();
    let mut rng = SplitMix64::new(13);
    maps[bad] = random_orthogonal(&mut rng, k);
    let set = weighted_cycles(&g, &CycleWeightsParams::default()).unwrap();
    let report = refine_consistency(
        &g,
        &maps,
        &set.cycles,
        &ConsistencyParams {
            k,
            max_iterations: 500,
            ..Default::default()
        },
    )
    .unwrap();
    let before = frob(&maps[bad], &truth[bad]);
    let after = frob(&report.maps[bad], &truth[bad]);
    let others = (0..maps.len())
        .filter(|&e| e != bad)
        .map(|e| frob(&report.maps[e], &truth[e]))
        .fold(0.0f64, f64::max);
    eprintln!("corrupted edge: {before:.3} -> {after:.4}; others moved at most {others:.4}; {} iterations", report.iterations);
    assert!(after < before / 5.0, "{before} -> {after}");
    assert!(others < after.max(0.05 * before), "others moved {others}");
}

#[test]
fn only_the_leading_block_changes() {
    let g = ShapeGraph::complete(4).unwrap();
    let truth = consistent_maps(&g, 14, 2);
    let mut rng = SplitMix64::new(3);
    let maps = noisy(&truth, &mut rng, 0.05);
    let set = weighted_cycles(&g, &CycleWeightsParams::default()).unwrap();
    let report = refine_consistency(
        &g,
        &maps,
        &set.cycles,
        &ConsistencyParams {
            k: 6,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(report.block, 6);
    let mut changed = false;
    for (a, b) in report.maps.iter().zip(&maps) {
        assert_eq!((a.nrows(), a.ncols()), (14, 14));
        for j in 0..14 {
            for i in 0..14 {
                if i >= 6 || j >= 6 {
                    assert_eq!(a[(i, j)], b[(i, j)]);
                } else if a[(i, j)] != b[(i, j)] {
                    changed = true;
                }
            }
        }
    }
    assert!(changed);
    // k larger than the maps is clipped.
    let r = refine_consistency(
        &g,
        &maps,
        &set.cycles,
        &ConsistencyParams {
            k: 50,
            max_iterations: 2,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(r.block, 14);
}

#[test]
fn refinement_is_independent_of_thread_count() {
    let g = ShapeGraph::complete(5).unwrap();
    let truth = consistent_maps(&g, 8, 5);
    let mut rng = SplitMix64::new(6);
    let maps = noisy(&truth, &mut rng, 0.05);
    let set = weighted_cycles(&g, &CycleWeightsParams::default()).unwrap();
    let params = ConsistencyParams {
        k: 8,
        max_iterations: 20,
        ..Default::default()
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| refine_consistency(&g, &maps, &set.cycles, &params).unwrap())
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a.objective_history, b.objective_history);
    for (x, y) in a.maps.iter().zip(&b.maps) {
        assert_eq!(frob(x, y), 0.0);
    }
}

#[test]
fn refinement_input_errors() {
    let g = ShapeGraph::complete(3).unwrap();
    let maps = consistent_maps(&g, 4, 1);
    let set = weighted_cycles(&g, &CycleWeightsParams::default()).unwrap();
    let p = ConsistencyParams::default();
    assert!(matches!(
        refine_consistency(&g, &maps[..5], &set.cycles, &p),
        Err(CyclesError::Length {
            expected: 6,
            got: 5,
            ..
        })
    ));
    let mut bad = maps.clone();
    bad[2] = Mat::zeros(4, 3);
    assert!(matches!(
        refine_consistency(&g, &bad, &set.cycles, &p),
        Err(CyclesError::MapShape { edge: 2, .. })
    ));
    let mut cycles = set.cycles.clone();
    cycles[0].edges.swap(0, 1);
    assert!(matches!(
        refine_consistency(&g, &maps, &cycles, &p),
        Err(CyclesError::MissingEdge { .. })
    ));
    assert!(matches!(
        refine_consistency(
            &g,
            &maps,
            &set.cycles,
            &ConsistencyParams { beta: -1.0, ..p }
        ),
        Err(CyclesError::Parameter {
            name: "consistency.beta",
            ..
        })
    ));
}

/// Timing for the lead: 10 shapes, 90 directed edges, 240 oriented triangles, k_c = 50.
/// `cargo test --release -p cycomatch-stages refine_timing -- --ignored --nocapture`
#[test]
#[ignore]
fn refine_timing_10_shapes_k50() {
    let g = ShapeGraph::complete(10).unwrap();
    let k = 50;
    let truth = consistent_maps(&g, k, 30);
    let mut rng = SplitMix64::new(31);
    let noise: f64 = std::env::var("NOISE")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.02);
    let maps = noisy(&truth, &mut rng, noise);
    let t0 = std::time::Instant::now();
    let set = weighted_cycles(&g, &CycleWeightsParams::default()).unwrap();
    let t1 = std::time::Instant::now();
    let report = refine_consistency(&g, &maps, &set.cycles, &ConsistencyParams::default()).unwrap();
    let t2 = std::time::Instant::now();
    eprintln!(
        "weights+sampling {:.3} s ({} iterations, spread {:.3e} ≥ {:.3e}); refinement {:.2} s, {} iterations (converged {}), F {:.4e} -> {:.4e} (data, orth, cycle = {:.3e}, {:.3e}, {:.3e}), cycle residual {:.3} -> {:.3}",
        (t1 - t0).as_secs_f64(),
        set.weights.iterations,
        set.weights.spread,
        set.weights.lower_bound,
        (t2 - t1).as_secs_f64(),
        report.iterations,
        report.converged,
        report.objective_history[0],
        report.objective_history.last().unwrap(),
        report.final_terms[0],
        report.final_terms[1],
        report.final_terms[2],
        report.initial_cycle_residual,
        report.final_cycle_residual
    );
}

/// Timing of the weight program on larger graphs.
/// `cargo test --release -p cycomatch-stages weights_timing -- --ignored --nocapture`
#[test]
#[ignore]
fn weights_timing() {
    let mut rng = SplitMix64::new(40);
    let mut cases = vec![("complete 20".to_string(), ShapeGraph::complete(20).unwrap())];
    for (n, k) in [(30usize, 4usize), (60, 5)] {
        let pts: Vec<[f64; 3]> = (0..n)
            .map(|_| [rng.uniform(), rng.uniform(), rng.uniform()])
            .collect();
        let d: Vec<f64> = (0..n * n)
            .map(|t| {
                let (a, b) = (pts[t / n], pts[t % n]);
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
            })
            .collect();
        cases.push((
            format!("{n} shapes, {k}-nearest"),
            ShapeGraph::k_nearest(&d, n, k).unwrap(),
        ));
    }
    for (name, g) in cases {
        let t0 = std::time::Instant::now();
        let b = cycle_basis(&g);
        let tol: f64 = std::env::var("TOL")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(1e-2);
        let w = cycle_weights(
            &g,
            &b,
            &WeightParams {
                tolerance: tol,
                ..Default::default()
            },
        )
        .unwrap();
        eprintln!(
            "{name}: |C_sup| = {}, d = {}, {:.3} s, {} iterations, spread {:.4e} (initial {:.4e}) ≥ {:.4e}, mean eigenvalue {:.4e}, converged {}",
            b.sup.len(),
            w.dimension,
            t0.elapsed().as_secs_f64(),
            w.iterations,
            w.spread,
            w.initial_spread,
            w.lower_bound,
            b.sup.iter().zip(&w.w).map(|(c, x)| c.len() as f64 * x).sum::<f64>() / w.dimension as f64,
            w.converged
        );
    }
}

#[test]
fn refinement_on_a_sparse_graph_with_long_cycles() {
    // A 3 × 3 grid (cycle rank 4, BFS cycles of length 4 to 8), both directions.
    let mut pairs = Vec::new();
    for r in 0..3 {
        for c in 0..3 {
            let v = r * 3 + c;
            if c < 2 {
                pairs.push((v, v + 1));
            }
            if r < 2 {
                pairs.push((v, v + 3));
            }
        }
    }
    let g = undirected(9, &pairs);
    let truth = consistent_maps(&g, 8, 14);
    let mut rng = SplitMix64::new(15);
    let maps = noisy(&truth, &mut rng, 0.05);
    let set = weighted_cycles(&g, &CycleWeightsParams::default()).unwrap();
    assert!(set.cycles.iter().any(|c| c.vertices.len() > 4));
    let report = refine_consistency(
        &g,
        &maps,
        &set.cycles,
        &ConsistencyParams {
            k: 8,
            ..Default::default()
        },
    )
    .unwrap();
    let h = &report.objective_history;
    assert!(h.windows(2).all(|w| w[1] <= w[0]));
    assert!(h[h.len() - 1] < 0.2 * h[0]);
    assert!(report.final_cycle_residual < 0.3 * report.initial_cycle_residual);
}
