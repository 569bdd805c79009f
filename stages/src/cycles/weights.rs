//! Cycle weights (docs/algorithm.md §13, Eq. 9 as the reference codes it).
//!
//! With `J` the signed `|E_u| × |C|` edge–cycle incidence of the undirected graph (entry ±1
//! where the cycle traverses the edge along / against its canonical orientation `a < b`),
//! restricted to its range (`Jr = Qᵀ J`, `Q` an orthonormal basis of the column space, so `Jr`
//! has `d = |E| − |V| + 1` rows), find
//!
//! `min_w λ_max(M(w)) − λ_min(M(w))`, `M(w) = Jr diag(w) Jrᵀ`,
//! s.t. `Σ w = 1`, `w ≥ 0`, `w_c ≥ δ = 1/(4d)` for `c ∈ C_min`.
//!
//! The spread is convex in `w` but not smooth. Rather than a semidefinite program (which
//! scales as ~d^4.3, docs/numerics.md §7), it is solved by accelerated projected gradient (FISTA with
//! backtracking and adaptive restart) on the log-sum-exp smoothing
//! `f_t(w) = t⁻¹ log Σ e^{t λ_i} + t⁻¹ log Σ e^{−t λ_i}`, which over-estimates the spread by at
//! most `2 log(d)/t`, with continuation in `t`. Each evaluation is one `d × d` symmetric
//! eigendecomposition; the gradient is `∂f_t/∂w_c = Σ_i (p_i − q_i)(v_iᵀ jr_c)²` with `p`, `q`
//! the two softmax weight vectors.
//!
//! The result carries a certificate: a lower bound on the optimal spread from the linearisation
//! of the (convex) smoothed and unsmoothed objectives over the feasible set (a Frank–Wolfe gap),
//! so `spread − lower_bound` bounds the sub-optimality. The solver stops when it is below
//! `tolerance × max(spread, mean eigenvalue)`.

use super::basis::CycleBasis;
use super::graph::ShapeGraph;
use super::CyclesError;
use faer::{Accum, Mat, Par, Side};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WeightParams {
    /// Stop when `spread − lower_bound ≤ tolerance × max(spread, mean eigenvalue of M(w))`.
    pub tolerance: f64,
    /// Cap on accelerated-gradient iterations (over all continuation stages).
    pub max_iterations: usize,
}

impl Default for WeightParams {
    fn default() -> Self {
        WeightParams {
            tolerance: 1e-2,
            max_iterations: 5000,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Weights {
    /// One weight per cycle of `C_sup`.
    pub w: Vec<f64>,
    /// `λ_max − λ_min` of `M(w)` at the returned weights.
    pub spread: f64,
    /// A certified lower bound on the optimal spread.
    pub lower_bound: f64,
    /// The spread at the starting point (the feasible point closest to uniform).
    pub initial_spread: f64,
    /// Extreme eigenvalues of `M(w)`.
    pub lambda_min: f64,
    pub lambda_max: f64,
    /// `d = |E| − |V| + 1`, the size of the restricted matrix.
    pub dimension: usize,
    /// The lower bound `δ = 1/(4d)` imposed on `C_min`.
    pub delta: f64,
    pub iterations: usize,
    /// Whether the certified gap reached the tolerance.
    pub converged: bool,
}

/// The signed undirected edge–cycle incidence, `|E_u| × |C|`.
pub fn incidence(graph: &ShapeGraph, cycles: &[Vec<usize>]) -> Mat<f64> {
    let index: HashMap<(usize, usize), usize> = graph
        .undirected_edges()
        .iter()
        .enumerate()
        .map(|(e, &ab)| (ab, e))
        .collect();
    let mut j = Mat::zeros(graph.undirected_edges().len(), cycles.len());
    for (c, cycle) in cycles.iter().enumerate() {
        let m = cycle.len();
        for t in 0..m {
            let (a, b) = (cycle[t], cycle[(t + 1) % m]);
            if let Some(&e) = index.get(&(a.min(b), a.max(b))) {
                j[(e, c)] += if a < b { 1.0 } else { -1.0 };
            }
        }
    }
    j
}

struct Problem {
    /// `|E_u| × d`: orthonormal basis of the range of `J`.
    q: Mat<f64>,
    /// The sparse columns of `J`: (undirected edge, ±1) per step of each cycle.
    columns: Vec<Vec<(usize, f64)>>,
    lower: Vec<f64>,
    /// `1 − Σ lower`: the mass free to move.
    free: f64,
}

struct Eval {
    values: Vec<f64>,
    /// `Q V`: the eigenvectors of the restricted matrix, expressed on the edges.
    edge_vectors: Mat<f64>,
}

impl Problem {
    fn d(&self) -> usize {
        self.q.ncols()
    }

    /// `Qᵀ (J diag(w) Jᵀ) Q`, the middle factor assembled sparsely.
    fn restricted(&self, w: &[f64]) -> Mat<f64> {
        let (ne, d) = (self.q.nrows(), self.q.ncols());
        let mut a = Mat::<f64>::zeros(ne, ne);
        for (col, &wc) in self.columns.iter().zip(w) {
            if wc == 0.0 {
                continue;
            }
            for &(e1, s1) in col {
                for &(e2, s2) in col {
                    a[(e1, e2)] += wc * s1 * s2;
                }
            }
        }
        let mut aq = Mat::zeros(ne, d);
        faer::linalg::matmul::matmul(&mut aq, Accum::Replace, &a, &self.q, 1.0, Par::Seq);
        let mut m = Mat::zeros(d, d);
        faer::linalg::matmul::matmul(
            &mut m,
            Accum::Replace,
            self.q.transpose(),
            &aq,
            1.0,
            Par::Seq,
        );
        m
    }

    /// The eigenvalues of [`Problem::restricted`], ascending: all that the objective at a trial
    /// point needs (half of the solver's evaluations), at a fraction of the cost of the
    /// eigenvectors.
    fn values(&self, w: &[f64]) -> Result<Vec<f64>, CyclesError> {
        let mut values = self
            .restricted(w)
            .self_adjoint_eigenvalues(Side::Lower)
            .map_err(|_| CyclesError::Eigen)?;
        values.sort_by(f64::total_cmp);
        Ok(values)
    }

    /// The eigenpairs of [`Problem::restricted`] (for the gradient).
    fn eval(&self, w: &[f64]) -> Result<Eval, CyclesError> {
        let evd = self
            .restricted(w)
            .self_adjoint_eigen(Side::Lower)
            .map_err(|_| CyclesError::Eigen)?;
        let (ne, d) = (self.q.nrows(), self.q.ncols());
        let mut edge_vectors = Mat::zeros(ne, d);
        faer::linalg::matmul::matmul(
            &mut edge_vectors,
            Accum::Replace,
            &self.q,
            evd.U(),
            1.0,
            Par::Seq,
        );
        Ok(Eval {
            values: (0..d).map(|i| evd.S()[i]).collect(),
            edge_vectors,
        })
    }

    /// `g_c = Σ_i coef_i (v_iᵀ Qᵀ j_c)²`.
    fn gradient(&self, e: &Eval, coef: &[f64]) -> Vec<f64> {
        let active: Vec<(usize, f64)> = coef
            .iter()
            .enumerate()
            .filter(|(_, &k)| k != 0.0)
            .map(|(i, &k)| (i, k))
            .collect();
        self.columns
            .iter()
            .map(|col| {
                active
                    .iter()
                    .map(|&(i, k)| {
                        let u: f64 = col
                            .iter()
                            .map(|&(e1, s1)| s1 * e.edge_vectors[(e1, i)])
                            .sum();
                        k * u * u
                    })
                    .sum()
            })
            .collect()
    }

    /// `min_{w' feasible} g · w'`: the lower bounds, plus all free mass on the smallest entry.
    fn linear_min(&self, g: &[f64]) -> f64 {
        let base: f64 = g.iter().zip(&self.lower).map(|(a, b)| a * b).sum();
        base + self.free * g.iter().copied().fold(f64::INFINITY, f64::min)
    }

    /// Euclidean projection onto `{w ≥ lower, Σ w = 1}`: the lower bounds plus the projection
    /// of the rest onto the simplex of mass `free` (sort-based, Duchi et al. 2008).
    fn project(&self, v: &[f64]) -> Vec<f64> {
        let u: Vec<f64> = v.iter().zip(&self.lower).map(|(a, b)| a - b).collect();
        let mut sorted = u.clone();
        sorted.sort_by(|a, b| b.total_cmp(a));
        let mut cumulative = 0.0;
        let mut tau = 0.0;
        for (k, &s) in sorted.iter().enumerate() {
            cumulative += s;
            let candidate = (cumulative - self.free) / (k + 1) as f64;
            if s - candidate > 0.0 {
                tau = candidate;
            }
        }
        u.iter()
            .zip(&self.lower)
            .map(|(a, l)| (a - tau).max(0.0) + l)
            .collect()
    }
}

/// The smoothed spread and the coefficients of its gradient.
fn smoothed(values: &[f64], t: f64) -> (f64, Vec<f64>) {
    let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let a: Vec<f64> = values.iter().map(|&l| (t * (l - hi)).exp()).collect();
    let b: Vec<f64> = values.iter().map(|&l| (-t * (l - lo)).exp()).collect();
    let (za, zb) = (a.iter().sum::<f64>(), b.iter().sum::<f64>());
    let value = hi - lo + (za.ln() + zb.ln()) / t;
    let coef = a.iter().zip(&b).map(|(p, q)| p / za - q / zb).collect();
    (value, coef)
}

fn spread(values: &[f64]) -> f64 {
    values.last().copied().unwrap_or(0.0) - values.first().copied().unwrap_or(0.0)
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Solve the weight program for `basis.sup` with the `C_min` lower bounds.
pub fn cycle_weights(
    graph: &ShapeGraph,
    basis: &CycleBasis,
    params: &WeightParams,
) -> Result<Weights, CyclesError> {
    if !(params.tolerance.is_finite() && params.tolerance > 0.0) {
        return Err(CyclesError::Parameter {
            name: "weights.tolerance",
            value: params.tolerance.to_string(),
            expected: "a positive number (relative to the mean eigenvalue), e.g. 1e-3",
        });
    }
    let d_expected = graph.cycle_rank();
    let nc = basis.sup.len();
    if d_expected == 0 || nc == 0 {
        // A tree: no cycles, nothing to weigh.
        return Ok(Weights {
            w: Vec::new(),
            spread: 0.0,
            lower_bound: 0.0,
            initial_spread: 0.0,
            lambda_min: 0.0,
            lambda_max: 0.0,
            dimension: 0,
            delta: 0.0,
            iterations: 0,
            converged: true,
        });
    }
    let j = incidence(graph, &basis.sup);
    // Range of J from the eigenvectors of J Jᵀ with non-negligible eigenvalues.
    let mut jjt = Mat::zeros(j.nrows(), j.nrows());
    faer::linalg::matmul::matmul(&mut jjt, Accum::Replace, &j, j.transpose(), 1.0, Par::Seq);
    let evd = jjt
        .self_adjoint_eigen(Side::Lower)
        .map_err(|_| CyclesError::Eigen)?;
    let top = (0..j.nrows()).map(|i| evd.S()[i]).fold(0.0f64, f64::max);
    let keep: Vec<usize> = (0..j.nrows())
        .filter(|&i| evd.S()[i] > 1e-9 * top.max(1.0))
        .collect();
    if keep.len() != d_expected {
        return Err(CyclesError::Rank {
            rank: keep.len(),
            expected: d_expected,
        });
    }
    let q = Mat::from_fn(j.nrows(), keep.len(), |r, c| evd.U()[(r, keep[c])]);
    let columns: Vec<Vec<(usize, f64)>> = (0..nc)
        .map(|c| {
            (0..j.nrows())
                .filter(|&e| j[(e, c)] != 0.0)
                .map(|e| (e, j[(e, c)]))
                .collect()
        })
        .collect();

    let delta = 1.0 / (4.0 * d_expected as f64);
    let mut lower = vec![0.0; nc];
    for &c in &basis.min {
        lower[c] = delta;
    }
    let free = 1.0 - lower.iter().sum::<f64>();
    let problem = Problem {
        q,
        columns,
        lower,
        free,
    };
    let d = problem.d();

    // Start: the lower bounds plus the free mass spread evenly.
    let mut w: Vec<f64> = problem.lower.iter().map(|l| l + free / nc as f64).collect();
    let start = problem.values(&w)?;
    let initial_spread = spread(&start);
    let scale = start.iter().sum::<f64>() / d as f64;
    // The gap allowed: relative to the spread, floored by the mean eigenvalue (the optimum
    // can be 0, e.g. on complete graphs without active lower bounds).
    let target = |best: f64| params.tolerance * best.max(scale);

    let mut best_w = w.clone();
    let mut best = initial_spread;
    let mut best_values = start.clone();
    let mut lower_bound = 0.0f64;
    let mut iterations = 0;
    if d > 1 {
        let log_d = (d as f64).ln();
        let mut final_h = target(initial_spread) / 2.0;
        let mut h = (scale / 2.0).max(final_h);
        let mut lipschitz = 1.0;
        'stages: loop {
            let t = 2.0 * log_d / h;
            let mut x = w.clone();
            let mut y = w.clone();
            let mut theta = 1.0f64;
            let mut fx = smoothed(&problem.values(&x)?, t).0;
            let mut stage_lb = f64::NEG_INFINITY;
            loop {
                if iterations >= params.max_iterations {
                    break 'stages;
                }
                iterations += 1;
                let ey = problem.eval(&y)?;
                let (fy, coef) = smoothed(&ey.values, t);
                let g = problem.gradient(&ey, &coef);
                // Certificates at y (valid for any y: both objectives are convex everywhere).
                let lin = problem.linear_min(&g) - dot(&g, &y);
                stage_lb = stage_lb.max(fy + lin);
                lower_bound = lower_bound.max(fy + lin - 2.0 * log_d / t);
                let mut sub = vec![0.0; d];
                sub[d - 1] = 1.0;
                sub[0] = -1.0;
                let gs = problem.gradient(&ey, &sub);
                lower_bound =
                    lower_bound.max(spread(&ey.values) + problem.linear_min(&gs) - dot(&gs, &y));
                // Backtracking step from y.
                let (x_new, f_new, values_new) = loop {
                    let step: Vec<f64> = y.iter().zip(&g).map(|(a, b)| a - b / lipschitz).collect();
                    let cand = problem.project(&step);
                    let ec = problem.values(&cand)?;
                    let fc = smoothed(&ec, t).0;
                    let diff: Vec<f64> = cand.iter().zip(&y).map(|(a, b)| a - b).collect();
                    let model = fy + dot(&g, &diff) + 0.5 * lipschitz * dot(&diff, &diff);
                    if fc <= model + 1e-14 * fy.abs().max(1.0) || lipschitz > 1e300 {
                        break (cand, fc, ec);
                    }
                    lipschitz *= 2.0;
                };
                let s_new = spread(&values_new);
                if s_new < best {
                    best = s_new;
                    best_w = x_new.clone();
                    best_values = values_new;
                }
                if best - lower_bound <= target(best) {
                    break 'stages;
                }
                if f_new > fx {
                    // Adaptive restart: drop the momentum.
                    theta = 1.0;
                    y = x_new.clone();
                } else {
                    let theta_next = 0.5 * (1.0 + (1.0 + 4.0 * theta * theta).sqrt());
                    let beta = (theta - 1.0) / theta_next;
                    y = x_new
                        .iter()
                        .zip(&x)
                        .map(|(a, b)| a + beta * (a - b))
                        .collect();
                    theta = theta_next;
                }
                x = x_new;
                fx = f_new;
                lipschitz *= 0.8;
                if fx - stage_lb <= h {
                    break;
                }
            }
            w = x;
            final_h = target(best) / 2.0;
            if h <= final_h {
                // Last stage done but the certificate is not yet tight: keep refining.
                h = final_h;
                continue;
            }
            h = (h / 4.0).max(final_h);
        }
    } else {
        lower_bound = 0.0;
    }
    let lower_bound = lower_bound.min(best).max(0.0);
    Ok(Weights {
        w: best_w,
        spread: best,
        lower_bound,
        initial_spread,
        lambda_min: best_values.first().copied().unwrap_or(0.0),
        lambda_max: best_values.last().copied().unwrap_or(0.0),
        dimension: d,
        delta,
        iterations,
        converged: best - lower_bound <= target(best) || d == 1,
    })
}
