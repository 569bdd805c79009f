//! The consistency refinement of Eq. 12 (docs/algorithm.md §15), by L-BFGS with an Armijo line search.
//!
//! `F(C) = (1/|E|) Σ_e ‖C_e − C⁰_e‖² + β Σ_e ‖C_eᵀ C_e − I‖² + μ Σ_c w_c ‖C_{c1} ⋯ C_{cm} − I‖²`.
//!
//! The reference solves it by an ADMM that, as released, barely moves the maps (docs/algorithm.md
//! §15). This solver minimises F itself: every accepted step satisfies the Armijo condition
//! `F(x + αd) ≤ F(x) + c₁ α ∇F·d` along a descent direction (`∇F·d < 0`; the L-BFGS direction
//! falls back to steepest descent when it is not one), so the logged objective strictly
//! decreases. Gradients are analytic: for `P = A_1 ⋯ A_m`,
//! `∂‖P − I‖²/∂A_t = 2 (A_1 ⋯ A_{t−1})ᵀ (P − I) (A_{t+1} ⋯ A_m)ᵀ`, from prefix products and
//! a backward recursion; `∂‖XᵀX − I‖²/∂X = 4 X (XᵀX − I)`. A cycle of `m` maps costs `3 (m − 1)` block
//! products for its value and all `m` gradients (`cycle_value_and_gradients`).
//!
//! **Only the leading `k × k` block of each map is optimised** (`k` = [`ConsistencyParams::k`],
//! clipped to the smallest map dimension and reported as `block`); entries outside it are
//! returned unchanged. Full 500 × 500 products for hundreds of cycles are far too costly, and
//! the leading block holds the low frequencies where near-isometric maps carry their energy.
//! The orthogonality and cycle terms are then those of the blocks, which is exact when maps are
//! block-diagonal beyond `k` and an approximation otherwise.
//!
//! How strongly a bad map is repaired is set by the weights of Eq. 12, not by the solver: an
//! edge's data term has weight `1/|E|` and its cycle terms `μ Σ_{c ∋ e} w_c`. On the complete
//! graph of n shapes with near-uniform weights (Σ w = 1 over the n(n−1)(n−2)/6 triangles, each
//! orientation of an edge in n − 2 of them) the two are `1/(n(n−1))` and about `6/(n(n−1))`, so a
//! single corrupted map moves about 6/7 of the way back to consistency (measured: distance to
//! the truth 4.7 → 0.79 for 8 shapes). Raise `mu` for a stronger pull.
//!
//! Work is parallel over cycles and edges (rayon), each small product sequential; the partial
//! gradients are summed in a fixed order, so results do not depend on the thread count.

use super::basis::WeightedCycle;
use super::graph::ShapeGraph;
use super::residual::cycle_residuals;
use super::CyclesError;
use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConsistencyParams {
    /// Size of the leading block that is optimised (see the module docs).
    pub k: usize,
    /// Weight of the orthogonality term.
    pub beta: f64,
    /// Weight of the cycle term.
    pub mu: f64,
    pub max_iterations: usize,
    /// Stop when one iteration lowers F by less than `tolerance × F`.
    pub tolerance: f64,
    /// Stop when `‖∇F‖ ≤ gradient_tolerance`.
    pub gradient_tolerance: f64,
    /// L-BFGS memory (pairs kept).
    pub memory: usize,
    /// How the point maps of the refined maps are extracted (by the pipeline, after the
    /// refinement; `refine_consistency` itself returns functional maps only).
    pub point_maps: PointMapExtraction,
    /// For [`PointMapExtraction::Latent`]: the leading block of the refined maps the latent
    /// bases are built from (0: the whole map; clipped to the map size). Beyond the refined
    /// block `k` the maps are the pairwise ones, so a latent block much larger than `k` lets
    /// their inconsistent high frequencies back in, and a much smaller one loses detail.
    pub latent_k: usize,
    /// For [`PointMapExtraction::Latent`]: latent functions as a fraction of `latent_k`.
    pub latent_ratio: f64,
    /// For [`PointMapExtraction::Latent`] on the iterative solver (collections with more than
    /// [`super::latent::DENSE_MAX_NK`] latent unknowns): stop when the latent objective fell by at
    /// most this fraction over the last [`super::latent_lobpcg::STALL_WINDOW`] iterations
    /// ([`super::latent_lobpcg::IterativeParams::objective_tolerance`]).
    pub latent_objective_tolerance: f64,
    /// For [`PointMapExtraction::Latent`]: how each vertex chooses between its edge's own image
    /// and the consistent one (`repair_vote.rs`, `repair.rs`).
    pub repair: RepairRule,
    /// For [`PointMapExtraction::Latent`]: τ of `repair.rs`, as a fraction of the target's
    /// √area, for `repair = "threshold"` and for the edges the vote has no witnesses for. A
    /// vertex keeps its pairwise image where the consistent one lies within τ √area of it; 0
    /// takes the consistent point maps everywhere. 0.03 (about one to two edge lengths on a
    /// 5k-vertex scan): of 0, 0.03, 0.05 and 0.1 on FAUST_r subject 1 and TOSCA_r dog, within
    /// 0.00002 of the best mean error on both (BENCHMARKS.md, "Collection stages: cycle error").
    pub repair_threshold: f64,
}

/// How the latent point maps repair the pairwise ones, vertex by vertex.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RepairRule {
    /// Keep the pairwise image where the consistent one is within `repair_threshold` of it, and
    /// take the consistent one elsewhere (`repair.rs`).
    #[default]
    Threshold,
    /// Keep the pairwise image unless the other shapes' two-edge composites agree with the
    /// consistent one by more than `repair_threshold` (`repair_vote.rs`). Better where the
    /// pairwise maps are mostly right (FAUST_r), worse where many are wrong (TOSCA_r dog).
    Vote,
}

impl RepairRule {
    /// The default rule, which the point-map key leaves out (so that keys from before the vote
    /// existed still hit).
    pub fn is_threshold(&self) -> bool {
        *self == RepairRule::Threshold
    }
}

/// Point maps from the refined functional maps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PointMapExtraction {
    /// Each edge on its own: nearest neighbours of `Φ_i` among `Φ_j C_ijᵀ` (`fmap`).
    Pairwise,
    /// All edges through one set of consistent latent bases (`latent.rs`).
    Latent,
}

impl Default for ConsistencyParams {
    fn default() -> Self {
        ConsistencyParams {
            k: 50,
            beta: 1.0,
            mu: 1.0,
            max_iterations: 200,
            tolerance: 1e-6,
            gradient_tolerance: 1e-10,
            memory: 8,
            // Measured on FAUST_r subject 0 (BENCHMARKS.md, "Collection stages: cycle error"):
            // latent_k = 50 / 100 / 150 / 200 / 300 / 500 gave cycle error 0.0159 / 0.0098 /
            // 0.0081 / 0.0079 / 0.0101 / 0.0206 (pairwise extraction: 0.0463), and ratio 0.9 at
            // 500 was worse than 1.0 (0.0390).
            point_maps: PointMapExtraction::Latent,
            latent_k: 200,
            latent_ratio: 1.0,
            latent_objective_tolerance: super::latent_lobpcg::OBJECTIVE_TOLERANCE,
            repair: RepairRule::Threshold,
            repair_threshold: 0.03,
        }
    }
}

#[derive(Debug, Clone)]
pub struct ConsistencyReport {
    /// The refined maps, in graph edge order, each the shape of its input.
    pub maps: Vec<Mat<f64>>,
    /// F at the start and after every accepted iteration (non-increasing).
    pub objective_history: Vec<f64>,
    /// The three terms of F at the end: data, orthogonality, cycle.
    pub final_terms: [f64; 3],
    /// The block size actually used.
    pub block: usize,
    pub iterations: usize,
    /// Whether a tolerance (not the iteration cap) ended the run.
    pub converged: bool,
    /// `Σ_c ‖Π_c − I‖_F` over the given cycles on the block, before and after.
    pub initial_cycle_residual: f64,
    pub final_cycle_residual: f64,
}

/// F and its gradient over the flattened blocks (edge after edge, each column-major).
struct Objective<'a> {
    k: usize,
    edges: usize,
    x0: Vec<f64>,
    cycles: &'a [WeightedCycle],
    beta: f64,
    mu: f64,
    /// Per edge, the (cycle, position) of every cycle gradient it receives, in cycle order: so
    /// the gradient is summed edge by edge in parallel, in the order a sequential pass over the
    /// cycles would add it.
    uses: Vec<Vec<(usize, usize)>>,
}

impl<'a> Objective<'a> {
    fn new(
        k: usize,
        edges: usize,
        x0: Vec<f64>,
        cycles: &'a [WeightedCycle],
        beta: f64,
        mu: f64,
    ) -> Self {
        let mut uses = vec![Vec::new(); edges];
        for (c, cycle) in cycles.iter().enumerate() {
            for (t, &e) in cycle.edges.iter().enumerate() {
                uses[e].push((c, t));
            }
        }
        Objective {
            k,
            edges,
            x0,
            cycles,
            beta,
            mu,
            uses,
        }
    }
}

fn view(x: &[f64], e: usize, k: usize) -> MatRef<'_, f64> {
    MatRef::from_column_major_slice(&x[e * k * k..(e + 1) * k * k], k, k)
}

fn mul(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    let mut c = Mat::zeros(a.nrows(), b.ncols());
    faer::linalg::matmul::matmul(&mut c, Accum::Replace, a, b, 1.0, Par::Seq);
    c
}

fn minus_identity_sq(p: &Mat<f64>) -> f64 {
    let mut s = 0.0;
    for j in 0..p.ncols() {
        for i in 0..p.nrows() {
            let v = p[(i, j)] - if i == j { 1.0 } else { 0.0 };
            s += v * v;
        }
    }
    s
}

/// Entries per partial sum of [`dot`]: fixed, so the summation order (and the result) does not
/// depend on the number of threads.
const DOT_CHUNK: usize = 1 << 14;

/// `aᵀ b`, over fixed chunks in parallel, the partial sums added in chunk order. The solve's
/// vectors hold every edge's block (1.5 M entries at 616 edges and k = 50), and the L-BFGS
/// recursion takes some 40 such products per iteration: sequential, they were a fifth of the
/// solve.
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let partial: Vec<f64> = a
        .par_chunks(DOT_CHUNK)
        .zip(b.par_chunks(DOT_CHUNK))
        .map(|(x, y)| x.iter().zip(y).map(|(p, q)| p * q).sum::<f64>())
        .collect();
    partial.iter().sum()
}

/// `y += a x`, in parallel (elementwise: no order to fix).
fn axpy(y: &mut [f64], a: f64, x: &[f64]) {
    y.par_iter_mut()
        .zip(x)
        .with_min_len(DOT_CHUNK)
        .for_each(|(yi, xi)| *yi += a * xi);
}

impl Objective<'_> {
    fn terms(&self, x: &[f64]) -> [f64; 3] {
        let k = self.k;
        let per_edge: Vec<(f64, f64)> = (0..self.edges)
            .into_par_iter()
            .map(|e| {
                let xe = &x[e * k * k..(e + 1) * k * k];
                let x0 = &self.x0[e * k * k..(e + 1) * k * k];
                let data: f64 = xe.iter().zip(x0).map(|(a, b)| (a - b) * (a - b)).sum();
                let v = view(x, e, k);
                let orth = minus_identity_sq(&mul(v.transpose(), v));
                (data, orth)
            })
            .collect();
        let per_cycle: Vec<f64> = self
            .cycles
            .par_iter()
            .map(|c| {
                let mut p = view(x, c.edges[0], k).to_owned();
                for &e in &c.edges[1..] {
                    p = mul(p.as_ref(), view(x, e, k));
                }
                c.weight * minus_identity_sq(&p)
            })
            .collect();
        let data: f64 = per_edge.iter().map(|t| t.0).sum::<f64>() / self.edges as f64;
        let orth: f64 = self.beta * per_edge.iter().map(|t| t.1).sum::<f64>();
        let cyc: f64 = self.mu * per_cycle.iter().sum::<f64>();
        [data, orth, cyc]
    }

    fn value(&self, x: &[f64]) -> f64 {
        self.terms(x).iter().sum()
    }

    fn value_grad(&self, x: &[f64]) -> (f64, Vec<f64>) {
        let k = self.k;
        let kk = k * k;
        let mut grad = vec![0.0; x.len()];
        let edge_values: Vec<(f64, f64)> = grad
            .par_chunks_mut(kk)
            .enumerate()
            .map(|(e, g)| {
                let xe = &x[e * kk..(e + 1) * kk];
                let x0 = &self.x0[e * kk..(e + 1) * kk];
                let scale = 2.0 / self.edges as f64;
                let mut data = 0.0;
                for ((gi, a), b) in g.iter_mut().zip(xe).zip(x0) {
                    data += (a - b) * (a - b);
                    *gi = scale * (a - b);
                }
                let v = view(x, e, k);
                let mut r = mul(v.transpose(), v);
                for i in 0..k {
                    r[(i, i)] -= 1.0;
                }
                let orth: f64 = (0..k)
                    .flat_map(|j| (0..k).map(move |i| (i, j)))
                    .map(|(i, j)| r[(i, j)] * r[(i, j)])
                    .sum();
                let vr = mul(v, r.as_ref());
                for j in 0..k {
                    for i in 0..k {
                        g[j * k + i] += 4.0 * self.beta * vr[(i, j)];
                    }
                }
                (data, orth)
            })
            .collect();
        let cycle_parts: Vec<(f64, Vec<Mat<f64>>)> = self
            .cycles
            .par_iter()
            .map(|c| cycle_value_and_gradients(&c.edges, c.weight, self.mu, x, k))
            .collect();
        let cyc: f64 = cycle_parts.iter().map(|(value, _)| value).sum();
        grad.par_chunks_mut(kk)
            .zip(&self.uses)
            .for_each(|(dst, uses)| {
                for &(c, t) in uses {
                    let g = &cycle_parts[c].1[t];
                    for j in 0..k {
                        for i in 0..k {
                            dst[j * k + i] += g[(i, j)];
                        }
                    }
                }
            });
        let data: f64 = edge_values.iter().map(|t| t.0).sum::<f64>() / self.edges as f64;
        let orth: f64 = self.beta * edge_values.iter().map(|t| t.1).sum::<f64>();
        (data + orth + self.mu * cyc, grad)
    }
}

/// One cycle's weighted term `w ‖A_1 ⋯ A_m − I‖²` and its gradients `2 μ w (A_1 ⋯ A_{t−1})ᵀ R
/// (A_{t+1} ⋯ A_m)ᵀ` (`R = P − I`), one per position `t`, in `3 (m − 1)` products of `k × k`
/// blocks: the prefixes `A_1 ⋯ A_t` forwards, then `Q_t = R (A_{t+1} ⋯ A_m)ᵀ` backwards by
/// `Q_t = Q_{t+1} A_{t+1}ᵀ` (so no suffix products are formed), and `G_t = prefix_{t−1}ᵀ Q_t`.
fn cycle_value_and_gradients(
    edges: &[usize],
    weight: f64,
    mu: f64,
    x: &[f64],
    k: usize,
) -> (f64, Vec<Mat<f64>>) {
    let m = edges.len();
    let a: Vec<MatRef<'_, f64>> = edges.iter().map(|&e| view(x, e, k)).collect();
    // prefix[t] = A_1 ⋯ A_{t+1} (0-based: the product of the first t + 1 maps).
    let mut prefix: Vec<Mat<f64>> = Vec::with_capacity(m);
    prefix.push(a[0].to_owned());
    for t in 1..m {
        let next = mul(prefix[t - 1].as_ref(), a[t]);
        prefix.push(next);
    }
    let value = weight * minus_identity_sq(&prefix[m - 1]);
    let mut r = prefix[m - 1].clone();
    for i in 0..k {
        r[(i, i)] -= 1.0;
    }
    let s = 2.0 * mu * weight;
    // q = R (A_{t+1} ⋯ A_m)ᵀ for the (0-based) position t, from t = m − 1 (q = R) down to 0.
    let mut grads = vec![Mat::<f64>::zeros(0, 0); m];
    let mut q = r;
    for t in (0..m).rev() {
        let mut g = if t == 0 {
            q.clone()
        } else {
            mul(prefix[t - 1].transpose(), q.as_ref())
        };
        g *= faer::Scale(s);
        grads[t] = g;
        if t > 0 {
            q = mul(q.as_ref(), a[t].transpose());
        }
    }
    (value, grads)
}

impl ConsistencyParams {
    /// Every parameter in range (the named error says which is not). The solve checks them
    /// before it runs; a pipeline checks them when it loads, since a cached solve would not.
    pub fn check(&self) -> Result<(), CyclesError> {
        check_params(self)
    }
}

fn check_params(p: &ConsistencyParams) -> Result<(), CyclesError> {
    let bad = |name: &'static str, value: String, expected: &'static str| {
        Err(CyclesError::Parameter {
            name,
            value,
            expected,
        })
    };
    if p.k == 0 {
        return bad("consistency.k", p.k.to_string(), "at least 1");
    }
    if !(p.beta.is_finite() && p.beta >= 0.0) {
        return bad(
            "consistency.beta",
            p.beta.to_string(),
            "a finite number ≥ 0",
        );
    }
    if !(p.mu.is_finite() && p.mu >= 0.0) {
        return bad("consistency.mu", p.mu.to_string(), "a finite number ≥ 0");
    }
    if !(p.tolerance.is_finite() && p.tolerance >= 0.0) {
        return bad(
            "consistency.tolerance",
            p.tolerance.to_string(),
            "a finite number ≥ 0",
        );
    }
    if !(p.gradient_tolerance.is_finite() && p.gradient_tolerance >= 0.0) {
        return bad(
            "consistency.gradient_tolerance",
            p.gradient_tolerance.to_string(),
            "a finite number ≥ 0",
        );
    }
    if p.memory == 0 {
        return bad("consistency.memory", p.memory.to_string(), "at least 1");
    }
    if !(p.latent_objective_tolerance >= 0.0 && p.latent_objective_tolerance < 1.0) {
        return bad(
            "consistency.latent_objective_tolerance",
            p.latent_objective_tolerance.to_string(),
            "in [0, 1)",
        );
    }
    if !(p.latent_ratio > 0.0 && p.latent_ratio <= 1.0) {
        return bad(
            "consistency.latent_ratio",
            p.latent_ratio.to_string(),
            "in (0, 1]",
        );
    }
    Ok(())
}

/// Refine the maps (one per directed edge of `graph`, in its edge order) by minimising Eq. 12
/// over the given oriented, weighted cycles.
pub fn refine_consistency(
    graph: &ShapeGraph,
    maps: &[Mat<f64>],
    cycles: &[WeightedCycle],
    params: &ConsistencyParams,
) -> Result<ConsistencyReport, CyclesError> {
    check_params(params)?;
    let edges = graph.edges().len();
    if maps.len() != edges {
        return Err(CyclesError::Length {
            what: "functional maps (one per directed edge)",
            expected: edges,
            got: maps.len(),
        });
    }
    for (e, m) in maps.iter().enumerate() {
        if m.nrows() != m.ncols() {
            return Err(CyclesError::MapShape {
                edge: e,
                rows: m.nrows(),
                cols: m.ncols(),
            });
        }
        for j in 0..m.ncols() {
            for i in 0..m.nrows() {
                if !m[(i, j)].is_finite() {
                    return Err(CyclesError::NonFiniteMap { edge: e });
                }
            }
        }
    }
    for (index, c) in cycles.iter().enumerate() {
        if !(c.weight.is_finite() && c.weight >= 0.0) {
            return Err(CyclesError::BadWeight {
                index,
                value: c.weight,
            });
        }
        let m = c.vertices.len();
        if c.edges.len() != m || m == 0 {
            return Err(CyclesError::Length {
                what: "cycle edges (one per cycle vertex)",
                expected: m,
                got: c.edges.len(),
            });
        }
        for t in 0..m {
            let (i, j) = (c.vertices[t], c.vertices[(t + 1) % m]);
            if graph.edge_index(i, j) != Some(c.edges[t]) {
                return Err(CyclesError::MissingEdge {
                    cycle: c.vertices.clone(),
                    i,
                    j,
                });
            }
        }
    }
    let block = maps
        .iter()
        .map(|m| m.nrows())
        .min()
        .unwrap_or(0)
        .min(params.k);
    let k = block;
    let kk = k * k;
    let mut x0 = vec![0.0; edges * kk];
    for (e, m) in maps.iter().enumerate() {
        for j in 0..k {
            for i in 0..k {
                x0[e * kk + j * k + i] = m[(i, j)];
            }
        }
    }
    let initial_cycle_residual: f64 = cycle_residuals(maps, cycles, k)?.iter().sum();
    let objective = Objective::new(k, edges, x0.clone(), cycles, params.beta, params.mu);

    let mut x = x0;
    let (mut f, mut g) = objective.value_grad(&x);
    let mut history = vec![f];
    let mut memory: VecDeque<(Vec<f64>, Vec<f64>, f64)> = VecDeque::new();
    let mut iterations = 0;
    let mut converged = false;
    const ARMIJO: f64 = 1e-4;
    while iterations < params.max_iterations {
        let gnorm = dot(&g, &g).sqrt();
        if gnorm <= params.gradient_tolerance || f == 0.0 {
            converged = true;
            break;
        }
        let mut direction = lbfgs_direction(&g, &memory);
        let mut slope = dot(&g, &direction);
        if slope >= 0.0 || slope.is_nan() {
            memory.clear();
            direction = g.iter().map(|v| -v).collect();
            slope = -gnorm * gnorm;
        }
        let mut alpha = if memory.is_empty() {
            (1.0 / gnorm).min(1.0)
        } else {
            1.0
        };
        let mut accepted = None;
        for attempt in 0..60 {
            let trial: Vec<f64> = x
                .par_iter()
                .zip(&direction)
                .with_min_len(DOT_CHUNK)
                .map(|(a, d)| a + alpha * d)
                .collect();
            // An L-BFGS step's first trial (α = 1) is nearly always accepted, so its gradient is
            // computed with its value: `value_grad`'s value is `value`'s bit for bit (the same
            // products and sums in the same order), and an accepted step then needs no second
            // pass over the cycles (a quarter of the solve's products).
            let (ft, gt) = if attempt == 0 && !memory.is_empty() {
                let (v, g) = objective.value_grad(&trial);
                (v, Some(g))
            } else {
                (objective.value(&trial), None)
            };
            if ft.is_finite() && ft <= f + ARMIJO * alpha * slope && ft < f {
                accepted = Some((trial, ft, gt));
                break;
            }
            alpha *= 0.5;
        }
        let Some((x_new, ft, gt)) = accepted else {
            if memory.is_empty() {
                // Not even a tiny steepest-descent step lowers F: at numerical precision.
                converged = true;
                break;
            }
            memory.clear();
            continue;
        };
        let (f_new, g_new) = match gt {
            Some(g) => (ft, g),
            None => objective.value_grad(&x_new),
        };
        iterations += 1;
        let difference = |a: &[f64], b: &[f64]| -> Vec<f64> {
            a.par_iter()
                .zip(b)
                .with_min_len(DOT_CHUNK)
                .map(|(p, q)| p - q)
                .collect()
        };
        let s = difference(&x_new, &x);
        let y = difference(&g_new, &g);
        let sy = dot(&s, &y);
        if sy > 1e-12 * dot(&s, &s).sqrt() * dot(&y, &y).sqrt() {
            if memory.len() == params.memory {
                memory.pop_front();
            }
            memory.push_back((s, y, sy));
        }
        let decrease = f - f_new;
        history.push(f_new);
        x = x_new;
        f = f_new;
        g = g_new;
        if decrease <= params.tolerance * f.abs().max(f64::MIN_POSITIVE) {
            converged = true;
            break;
        }
    }
    let final_terms = objective.terms(&x);
    let mut out = maps.to_vec();
    for (e, m) in out.iter_mut().enumerate() {
        for j in 0..k {
            for i in 0..k {
                m[(i, j)] = x[e * kk + j * k + i];
            }
        }
    }
    let final_cycle_residual: f64 = cycle_residuals(&out, cycles, k)?.iter().sum();
    Ok(ConsistencyReport {
        maps: out,
        objective_history: history,
        final_terms,
        block,
        iterations,
        converged,
        initial_cycle_residual,
        final_cycle_residual,
    })
}

/// The L-BFGS two-loop recursion: `−H g` with the initial scaling `sᵀy / yᵀy`.
fn lbfgs_direction(g: &[f64], memory: &VecDeque<(Vec<f64>, Vec<f64>, f64)>) -> Vec<f64> {
    let mut q = g.to_vec();
    let mut alphas = Vec::with_capacity(memory.len());
    for (s, y, sy) in memory.iter().rev() {
        let a = dot(s, &q) / sy;
        axpy(&mut q, -a, y);
        alphas.push(a);
    }
    if let Some((_, y, sy)) = memory.back() {
        let gamma = sy / dot(y, y);
        q.par_iter_mut()
            .with_min_len(DOT_CHUNK)
            .for_each(|qi| *qi *= gamma);
    }
    for ((s, y, sy), a) in memory.iter().zip(alphas.iter().rev()) {
        let b = dot(y, &q) / sy;
        axpy(&mut q, a - b, s);
    }
    q.par_iter().with_min_len(DOT_CHUNK).map(|v| -v).collect()
}

#[doc(hidden)]
/// Objective and gradient at the given maps' leading blocks, for tests (gradient checks); it
/// also checks that the value alone (`Objective::value`) has the same bits.
pub fn objective_and_gradient(
    maps: &[Mat<f64>],
    initial: &[Mat<f64>],
    cycles: &[WeightedCycle],
    beta: f64,
    mu: f64,
) -> (f64, Vec<f64>) {
    let k = maps.first().map(|m| m.nrows()).unwrap_or(0);
    let flat = |ms: &[Mat<f64>]| -> Vec<f64> {
        ms.iter()
            .flat_map(|m| (0..k).flat_map(move |j| (0..k).map(move |i| m[(i, j)])))
            .collect()
    };
    let objective = Objective::new(k, maps.len(), flat(initial), cycles, beta, mu);
    let x = flat(maps);
    let (value, grad) = objective.value_grad(&x);
    // The line search takes a trial's value from either; the solve is reproducible only if
    // they agree to the bit.
    assert_eq!(
        value.to_bits(),
        objective.value(&x).to_bits(),
        "value_grad's value must be value()'s, bit for bit"
    );
    (value, grad)
}
