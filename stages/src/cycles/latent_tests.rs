//! Tests of the latent bases, the consistent point maps and Consistent ZoomOut: analytic
//! answers on exactly consistent collections, the optimality of the eigenvector solution, and
//! ground truth on the synthetic collection.

use super::consistent_zoomout::{consistent_zoomout, farthest_point_sample};
use super::latent::{latent_bases, latent_maps};
use super::*;
use crate::eigen::{eigenbasis, EigenParams, Eigenbasis};
use crate::fmap::{fmap_to_pointmap, pointmap_to_fmap, zoomout, Spectrum, ZoomOutParams};
use crate::synth::{synth_collection, SplitMix64, SynthParams, SynthShape};
use faer::{Accum, Mat, MatRef, Par};

/// A standard normal sample (Box–Muller); shared with `latent_lobpcg_tests.rs`.
pub(super) fn normal(rng: &mut SplitMix64) -> f64 {
    let u1 = rng.uniform().max(1e-300);
    let u2 = rng.uniform();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

pub(super) fn random_orthogonal(rng: &mut SplitMix64, k: usize) -> Mat<f64> {
    let g = Mat::from_fn(k, k, |_, _| normal(rng));
    g.qr().compute_Q()
}

pub(super) fn mul(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    let mut c = Mat::zeros(a.nrows(), b.ncols());
    faer::linalg::matmul::matmul(&mut c, Accum::Replace, a, b, 1.0, Par::Seq);
    c
}

pub(super) fn max_abs_diff(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
    let mut m = 0.0f64;
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            m = m.max((a[(i, j)] - b[(i, j)]).abs());
        }
    }
    m
}

/// `C_ij = R_i R_jᵀ`: exactly consistent and orthogonal.
fn consistent(graph: &ShapeGraph, k: usize, seed: u64) -> Vec<Mat<f64>> {
    let mut rng = SplitMix64::new(seed);
    let r: Vec<Mat<f64>> = (0..graph.n())
        .map(|_| random_orthogonal(&mut rng, k))
        .collect();
    graph
        .edges()
        .iter()
        .map(|&(i, j)| mul(r[i].as_ref(), r[j].transpose()))
        .collect()
}

/// A ring 0 → 1 → … → n−1 → 0 in both directions plus one chord: not complete, cycles of
/// several lengths.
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

#[test]
fn latent_bases_reproduce_an_exactly_consistent_collection() {
    let k = 7;
    for g in [ShapeGraph::complete(5).unwrap(), ring_with_chord(6)] {
        let maps = consistent(&g, k, 3);
        let refs: Vec<MatRef<'_, f64>> = maps.iter().map(|m| m.as_ref()).collect();
        let latent = latent_bases(&g, &refs, k, k, None).unwrap();
        assert!(
            latent.eigenvalues.iter().all(|v| v.abs() < 1e-10),
            "{:?}",
            latent.eigenvalues
        );
        // Σ Y_iᵀ Y_i = n I.
        let mut sum = Mat::<f64>::zeros(k, k);
        for y in &latent.bases {
            sum += mul(y.transpose(), y.as_ref());
        }
        let n_id = Mat::<f64>::identity(k, k) * faer::Scale(g.n() as f64);
        assert!(max_abs_diff(sum.as_ref(), n_id.as_ref()) < 1e-9);
        // The implied maps are the input maps.
        for (c, d) in latent_maps(&g, &latent).iter().zip(&maps) {
            assert!(max_abs_diff(c.as_ref(), d.as_ref()) < 1e-9);
        }
        // With fewer latent functions, C_ij Y_j = Y_i still holds exactly.
        let small = latent_bases(&g, &refs, k, 3, None).unwrap();
        for (e, &(i, j)) in g.edges().iter().enumerate() {
            let lhs = mul(maps[e].as_ref(), small.bases[j].as_ref());
            assert!(max_abs_diff(lhs.as_ref(), small.bases[i].as_ref()) < 1e-9);
        }
    }
}

#[test]
fn latent_bases_minimise_the_objective() {
    // For inconsistent maps the eigenvectors minimise Σ_e ‖C_ij Y_j − Y_i‖² over Σ YᵀY = n I:
    // the objective equals n Σ λ and no random feasible point does better.
    let g = ring_with_chord(5);
    let (k, m) = (4, 2);
    let mut rng = SplitMix64::new(21);
    let maps: Vec<Mat<f64>> = g
        .edges()
        .iter()
        .map(|_| Mat::from_fn(k, k, |_, _| normal(&mut rng)))
        .collect();
    let refs: Vec<MatRef<'_, f64>> = maps.iter().map(|m| m.as_ref()).collect();
    let weights: Vec<f64> = (0..g.edges().len()).map(|e| 0.5 + (e % 3) as f64).collect();
    let latent = latent_bases(&g, &refs, k, m, Some(&weights)).unwrap();
    let objective = |ys: &[Mat<f64>]| -> f64 {
        g.edges()
            .iter()
            .enumerate()
            .map(|(e, &(i, j))| {
                let r = mul(maps[e].as_ref(), ys[j].as_ref()) - &ys[i];
                weights[e] * r.squared_norm_l2()
            })
            .sum()
    };
    let best = objective(&latent.bases);
    let predicted = g.n() as f64 * latent.eigenvalues.iter().sum::<f64>();
    assert!(
        (best - predicted).abs() < 1e-9 * predicted.max(1.0),
        "{best} vs {predicted}"
    );
    for _ in 0..200 {
        let q = random_orthogonal(&mut rng, g.n() * k);
        let ys: Vec<Mat<f64>> = (0..g.n())
            .map(|i| Mat::from_fn(k, m, |a, c| (g.n() as f64).sqrt() * q[(i * k + a, c)]))
            .collect();
        assert!(objective(&ys) >= best - 1e-9);
    }
}

#[test]
fn latent_input_errors() {
    let g = ShapeGraph::complete(3).unwrap();
    let maps = consistent(&g, 4, 1);
    let refs: Vec<MatRef<'_, f64>> = maps.iter().map(|m| m.as_ref()).collect();
    assert!(matches!(
        latent_bases(&g, &refs[..5], 4, 2, None),
        Err(CyclesError::Length { .. })
    ));
    assert!(matches!(
        latent_bases(&g, &refs, 5, 2, None),
        Err(CyclesError::MapShape { .. })
    ));
    assert!(matches!(
        latent_bases(&g, &refs, 4, 0, None),
        Err(CyclesError::Parameter { .. })
    ));
    let w = vec![1.0, 1.0, -1.0, 1.0, 1.0, 1.0];
    assert!(matches!(
        latent_bases(&g, &refs, 4, 2, Some(&w)),
        Err(CyclesError::BadWeight { index: 2, .. })
    ));
}

#[test]
fn farthest_points_on_a_line() {
    let pts: Vec<[f64; 3]> = (0..10).map(|x| [x as f64, 0.0, 0.0]).collect();
    assert_eq!(farthest_point_sample(&pts, 3), vec![0, 9, 4]);
    assert_eq!(farthest_point_sample(&pts, 20).len(), 10);
}

// ---------------------------------------------------------------------------------------------
// The synthetic collection with ground truth.

struct Collection {
    shapes: Vec<SynthShape>,
    bases: Vec<Eigenbasis>,
    graph: ShapeGraph,
}

impl Collection {
    fn new(n: usize, k: usize) -> Self {
        let shapes = synth_collection(&SynthParams {
            shapes: n,
            subdivisions: 3,
            ..Default::default()
        });
        let bases = shapes
            .iter()
            .map(|s| {
                eigenbasis(
                    &s.mesh,
                    &EigenParams {
                        k,
                        ..Default::default()
                    },
                )
                .unwrap()
            })
            .collect();
        Collection {
            shapes,
            bases,
            graph: ShapeGraph::complete(n).unwrap(),
        }
    }

    fn spectra(&self) -> Vec<Spectrum<'_>> {
        self.bases
            .iter()
            .map(|b| Spectrum {
                values: &b.values,
                vectors: b.vectors.as_ref(),
                mass: &b.mass,
            })
            .collect()
    }

    /// The ground-truth map i → j.
    fn truth(&self, i: usize, j: usize) -> Vec<u32> {
        let (ti, tj) = (&self.shapes[i].template, &self.shapes[j].template);
        let mut t = vec![0u32; ti.len()];
        for (p, &v) in ti.iter().enumerate() {
            t[v as usize] = tj[p];
        }
        t
    }

    fn diameter(&self, i: usize) -> f64 {
        let v = self.shapes[i].mesh.vertices();
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in v {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2) + (hi[2] - lo[2]).powi(2)).sqrt()
    }

    fn dist(&self, i: usize, a: u32, b: u32) -> f64 {
        let v = self.shapes[i].mesh.vertices();
        let (p, q) = (v[a as usize], v[b as usize]);
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    }

    /// Mean over edges and vertices of the Euclidean error against the truth / bbox diagonal.
    fn map_error(&self, maps: &[Vec<u32>]) -> f64 {
        let per: Vec<f64> = self
            .graph
            .edges()
            .iter()
            .zip(maps)
            .map(|(&(i, j), t)| {
                let truth = self.truth(i, j);
                let s: f64 = t
                    .iter()
                    .zip(&truth)
                    .map(|(&a, &b)| self.dist(j, a, b))
                    .sum();
                s / t.len() as f64 / self.diameter(j)
            })
            .collect();
        per.iter().sum::<f64>() / per.len() as f64
    }

    /// Mean over directed triangles (i → j → l → i) and vertices of the Euclidean distance of
    /// the composed map's image to the start / bbox diagonal.
    fn cycle_error(&self, maps: &[Vec<u32>]) -> f64 {
        let g = &self.graph;
        let mut total = 0.0;
        let mut count = 0;
        for (e1, &(i, j)) in g.edges().iter().enumerate() {
            for l in 0..g.n() {
                let (Some(e2), Some(e3)) = (g.edge_index(j, l), g.edge_index(l, i)) else {
                    continue;
                };
                if l == i {
                    continue;
                }
                let s: f64 = (0..maps[e1].len())
                    .map(|x| {
                        let y = maps[e3][maps[e2][maps[e1][x] as usize] as usize];
                        self.dist(i, x as u32, y)
                    })
                    .sum();
                total += s / maps[e1].len() as f64 / self.diameter(i);
                count += 1;
            }
        }
        total / count as f64
    }
}

fn pairwise_pointmaps(c: &Collection, fmaps: &[Mat<f64>]) -> Vec<Vec<u32>> {
    let sp = c.spectra();
    c.graph
        .edges()
        .iter()
        .zip(fmaps)
        .map(|(&(i, j), m)| fmap_to_pointmap(&sp[i], &sp[j], m.as_ref(), None).unwrap())
        .collect()
}

#[test]
fn latent_point_maps_repair_a_corrupted_edge_on_the_synthetic_collection() {
    let k = 20;
    let c = Collection::new(5, k);
    let sp = c.spectra();
    let mut fmaps: Vec<Mat<f64>> = c
        .graph
        .edges()
        .iter()
        .map(|&(i, j)| pointmap_to_fmap(&sp[i], &sp[j], &c.truth(i, j), k, k).unwrap())
        .collect();
    let bad = c.graph.edge_index(1, 3).unwrap();
    let mut rng = SplitMix64::new(5);
    fmaps[bad] = mul(fmaps[bad].as_ref(), random_orthogonal(&mut rng, k).as_ref());
    let pairwise = pairwise_pointmaps(&c, &fmaps);
    let refs: Vec<MatRef<'_, f64>> = fmaps.iter().map(|m| m.as_ref()).collect();
    let latent = consistent_pointmaps(&c.graph, &refs, &sp, k, k, OBJECTIVE_TOLERANCE).unwrap();
    let (pe, pc) = (c.map_error(&pairwise), c.cycle_error(&pairwise));
    let (le, lc) = (c.map_error(&latent), c.cycle_error(&latent));
    let bad_err = |maps: &[Vec<u32>]| {
        let (i, j) = c.graph.edges()[bad];
        let truth = c.truth(i, j);
        maps[bad]
            .iter()
            .zip(&truth)
            .map(|(&a, &b)| c.dist(j, a, b))
            .sum::<f64>()
            / truth.len() as f64
            / c.diameter(j)
    };
    eprintln!(
        "pairwise: error {pe:.4}, cycle {pc:.4}, corrupted edge {:.4}; latent: error {le:.4}, cycle {lc:.4}, corrupted edge {:.4}",
        bad_err(&pairwise),
        bad_err(&latent)
    );
    assert!(lc < 0.5 * pc, "cycle error {pc} -> {lc}");
    assert!(le < pe, "mean error {pe} -> {le}");
    assert!(bad_err(&latent) < 0.25 * bad_err(&pairwise));
}

#[test]
fn consistent_zoomout_lowers_both_errors_on_the_synthetic_collection() {
    let k = 30;
    let c = Collection::new(5, k);
    let sp = c.spectra();
    // Coarse, noisy, independently extracted initial maps.
    let mut rng = SplitMix64::new(17);
    let k0 = 8;
    let noisy: Vec<Mat<f64>> = c
        .graph
        .edges()
        .iter()
        .map(|&(i, j)| {
            let m = pointmap_to_fmap(&sp[i], &sp[j], &c.truth(i, j), k0, k0).unwrap();
            m + Mat::from_fn(k0, k0, |_, _| 0.12 * normal(&mut rng))
        })
        .collect();
    let initial = pairwise_pointmaps(&c, &noisy);
    let params = ConsistentZoomOutParams {
        k_init: k0,
        k_final: 24,
        step: 2,
        subsample: 300,
        ..Default::default()
    };
    let samples: Vec<Vec<u32>> = c
        .shapes
        .iter()
        .map(|s| farthest_point_sample(s.mesh.vertices(), params.subsample))
        .collect();
    let refs: Vec<&[u32]> = initial.iter().map(|t| t.as_slice()).collect();
    let report = consistent_zoomout(&c.graph, &sp, &refs, Some(&samples), &params).unwrap();
    assert_eq!(report.sizes, vec![8, 10, 12, 14, 16, 18, 20, 22, 24]);
    assert_eq!(report.maps[0].nrows(), 24);
    let zo: Vec<Vec<u32>> = c
        .graph
        .edges()
        .iter()
        .zip(&initial)
        .map(|(&(i, j), t)| {
            zoomout(
                &sp[i],
                &sp[j],
                t,
                &ZoomOutParams {
                    k_start: k0,
                    k_end: 24,
                    step: 2,
                },
            )
            .unwrap()
            .1
        })
        .collect();
    let (ie, ic) = (c.map_error(&initial), c.cycle_error(&initial));
    let (ze, zc) = (c.map_error(&zo), c.cycle_error(&zo));
    let (ce, cc) = (
        c.map_error(&report.pointmaps),
        c.cycle_error(&report.pointmaps),
    );
    eprintln!(
        "initial: error {ie:.4}, cycle {ic:.4}; pairwise ZoomOut: {ze:.4}, {zc:.4}; Consistent ZoomOut: {ce:.4}, {cc:.4}; latent residual {:?}",
        report.latent_residual
    );
    assert!(ce < ie, "mean error {ie} -> {ce}");
    assert!(cc < 0.5 * ic, "cycle error {ic} -> {cc}");
    // Without a subsample the same run works on all vertices.
    let full = consistent_zoomout(
        &c.graph,
        &sp,
        &refs,
        None,
        &ConsistentZoomOutParams {
            subsample: 0,
            ..params.clone()
        },
    )
    .unwrap();
    assert!(c.cycle_error(&full.pointmaps) < 0.5 * ic);
}

#[test]
fn consistent_zoomout_parameter_errors() {
    let c = Collection::new(3, 10);
    let sp = c.spectra();
    let maps: Vec<Vec<u32>> = c
        .graph
        .edges()
        .iter()
        .map(|&(i, j)| c.truth(i, j))
        .collect();
    let refs: Vec<&[u32]> = maps.iter().map(|t| t.as_slice()).collect();
    let run = |p: ConsistentZoomOutParams| consistent_zoomout(&c.graph, &sp, &refs, None, &p);
    let base = ConsistentZoomOutParams {
        k_init: 4,
        k_final: 8,
        subsample: 0,
        ..Default::default()
    };
    assert!(run(base.clone()).is_ok());
    for bad in [
        ConsistentZoomOutParams {
            step: 0,
            ..base.clone()
        },
        ConsistentZoomOutParams {
            k_init: 9,
            ..base.clone()
        },
        ConsistentZoomOutParams {
            latent_ratio: 0.0,
            ..base.clone()
        },
        ConsistentZoomOutParams {
            subsample: 5,
            ..base.clone()
        },
    ] {
        assert!(matches!(run(bad), Err(CyclesError::Parameter { .. })));
    }
    assert!(matches!(
        run(ConsistentZoomOutParams {
            k_final: 11,
            ..base.clone()
        }),
        Err(CyclesError::Fmap(_))
    ));
    // From exact input maps, no worse than pairwise ZoomOut over the same sizes (both lose
    // accuracy at such small k: the point maps of a 4- to 8-function embedding are coarse).
    let r = run(base.clone()).unwrap();
    let zo: Vec<Vec<u32>> = c
        .graph
        .edges()
        .iter()
        .zip(&maps)
        .map(|(&(i, j), t)| {
            let p = ZoomOutParams {
                k_start: base.k_init,
                k_end: base.k_final,
                step: base.step,
            };
            zoomout(&sp[i], &sp[j], t, &p).unwrap().1
        })
        .collect();
    let floor = c.map_error(&zo);
    let got = c.map_error(&r.pointmaps);
    eprintln!("from exact maps: Consistent ZoomOut {got:.4}, pairwise ZoomOut {floor:.4}");
    assert!(got < 1.5 * floor, "{got} vs {floor}");
}
