//! The energy of the descriptor fit: a convex quadratic in the functional map, minimised exactly.
//!
//! For an edge i → j the unknown is `C` (`k_i × k_j`, pulling S_j's coefficients back to S_i,
//! see `fmap`). With descriptor coefficients `A_i`, `A_j` (`k × p`), squared eigenvalue
//! differences `S` and pairs of operators `(Q_t, P_t)` (on S_i and S_j) that a good map carries
//! into each other, the energy is
//!
//! `E(C) = w_d/2 ‖C A_j − A_i‖² + w_l/2 Σ_rc S_rc C_rc² + Σ_t w_t/2 ‖C P_t − Q_t C‖²`.
//!
//! Every term is quadratic, so `E(x) = ½ xᵀ H x − bᵀ x + const` in `x = vec(C)` (column-major,
//! entry (r, c) at `r + k_i c`), and the minimiser solves `H x = b`. For a map of size 30 that is
//! a 900 × 900 positive-definite system: a Cholesky factorisation gives the exact minimum in a
//! few milliseconds, where pyFM runs L-BFGS to a tolerance. `H` is assembled from
//! `H[X] = w (X P Pᵀ − Q X Pᵀ − Qᵀ X P + Qᵀ Q X)` for each operator term (summing `P Pᵀ` and `QᵀQ`
//! over terms first), `w_d X A_j A_jᵀ` and `w_l S ∘ X`.
//!
//! The first column of C, the image of the constant function, is fixed (a map sends constants
//! to constants and preserves total mass): only the other columns are unknowns.

use faer::linalg::solvers::Solve;
use faer::{Accum, Mat, MatRef, Par};

/// One commutativity term: a good map satisfies `C P ≈ Q C`.
pub struct OperatorPair {
    /// On the source S_i (`k_i × k_i`).
    pub source: Mat<f64>,
    /// On the target S_j (`k_j × k_j`).
    pub target: Mat<f64>,
    pub weight: f64,
}

/// Everything the energy needs, already projected on the two eigenbases.
pub struct FitProblem {
    /// `A_i` (`k_i × p`) and `A_j` (`k_j × p`).
    pub source_descriptors: Mat<f64>,
    pub target_descriptors: Mat<f64>,
    pub descriptor_weight: f64,
    /// `S` (`k_i × k_j`): squared eigenvalue differences, normalised.
    pub eigenvalue_gaps: Mat<f64>,
    pub laplacian_weight: f64,
    pub operators: Vec<OperatorPair>,
    /// The fixed first column of C.
    pub first_column: Vec<f64>,
}

fn product(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    let mut out = Mat::zeros(a.nrows(), b.ncols());
    faer::linalg::matmul::matmul(&mut out, Accum::Replace, a, b, 1.0, Par::Seq);
    out
}

impl FitProblem {
    fn ki(&self) -> usize {
        self.source_descriptors.nrows()
    }

    fn kj(&self) -> usize {
        self.target_descriptors.nrows()
    }

    /// `E(C)`.
    pub fn energy(&self, c: MatRef<'_, f64>) -> f64 {
        let residual = product(c, self.target_descriptors.as_ref()) - &self.source_descriptors;
        let mut e = 0.5 * self.descriptor_weight * residual.squared_norm_l2();
        let mut lap = 0.0;
        for col in 0..c.ncols() {
            for r in 0..c.nrows() {
                lap += self.eigenvalue_gaps[(r, col)] * c[(r, col)].powi(2);
            }
        }
        e += 0.5 * self.laplacian_weight * lap;
        for op in &self.operators {
            let d = product(c, op.target.as_ref()) - product(op.source.as_ref(), c);
            e += 0.5 * op.weight * d.squared_norm_l2();
        }
        e
    }

    /// `∇E(C)` (`k_i × k_j`), every entry including the fixed first column.
    pub fn gradient(&self, c: MatRef<'_, f64>) -> Mat<f64> {
        let residual = product(c, self.target_descriptors.as_ref()) - &self.source_descriptors;
        let mut g = product(residual.as_ref(), self.target_descriptors.transpose())
            * faer::Scale(self.descriptor_weight);
        for col in 0..c.ncols() {
            for r in 0..c.nrows() {
                g[(r, col)] += self.laplacian_weight * self.eigenvalue_gaps[(r, col)] * c[(r, col)];
            }
        }
        for op in &self.operators {
            // d/dC ½‖C P − Q C‖² = (C P − Q C) Pᵀ − Qᵀ (C P − Q C).
            let d = product(c, op.target.as_ref()) - product(op.source.as_ref(), c);
            g += (product(d.as_ref(), op.target.transpose())
                - product(op.source.transpose(), d.as_ref()))
                * faer::Scale(op.weight);
        }
        g
    }

    /// `H` and `b` of `E(x) = ½ xᵀ H x − bᵀ x + const`, over all `k_i k_j` entries.
    pub fn normal_equations(&self) -> (Mat<f64>, Vec<f64>) {
        let (ki, kj) = (self.ki(), self.kj());
        let n = ki * kj;
        let at = |r: usize, c: usize| r + ki * c;
        // Terms of the form δ_rr' X[c', c] (right multiplication) and δ_cc' Y[r, r'] (left).
        let mut right = product(
            self.target_descriptors.as_ref(),
            self.target_descriptors.transpose(),
        ) * faer::Scale(self.descriptor_weight);
        let mut left = Mat::<f64>::zeros(ki, ki);
        for op in &self.operators {
            right += product(op.target.as_ref(), op.target.transpose()) * faer::Scale(op.weight);
            left += product(op.source.transpose(), op.source.as_ref()) * faer::Scale(op.weight);
        }
        let mut h = Mat::<f64>::zeros(n, n);
        for c in 0..kj {
            for cp in 0..kj {
                let v = right[(cp, c)];
                for r in 0..ki {
                    h[(at(r, c), at(r, cp))] += v;
                }
            }
        }
        for c in 0..kj {
            for r in 0..ki {
                for rp in 0..ki {
                    h[(at(r, c), at(rp, c))] += left[(r, rp)];
                }
                h[(at(r, c), at(r, c))] += self.laplacian_weight * self.eigenvalue_gaps[(r, c)];
            }
        }
        // Cross terms −w (Q[r, r'] P[c, c'] + Q[r', r] P[c', c]).
        for op in &self.operators {
            let (q, p) = (&op.source, &op.target);
            for cp in 0..kj {
                for rp in 0..ki {
                    let col = at(rp, cp);
                    for c in 0..kj {
                        let (pc, pt) = (p[(c, cp)], p[(cp, c)]);
                        for r in 0..ki {
                            h[(at(r, c), col)] -= op.weight * (q[(r, rp)] * pc + q[(rp, r)] * pt);
                        }
                    }
                }
            }
        }
        let rhs = product(
            self.source_descriptors.as_ref(),
            self.target_descriptors.transpose(),
        );
        let b = (0..n)
            .map(|x| self.descriptor_weight * rhs[(x % ki, x / ki)])
            .collect();
        (h, b)
    }

    /// The exact minimiser with the first column fixed: `H_ff x_f = b_f − H_f0 x_0`.
    /// `None` when the reduced system is not positive definite (no descriptor information
    /// and no regularisation: the minimiser is not unique).
    pub fn solve(&self) -> Option<Mat<f64>> {
        let (ki, kj) = (self.ki(), self.kj());
        let (h, b) = self.normal_equations();
        let free = ki * (kj - 1);
        let hff = h.submatrix(ki, ki, free, free).to_owned();
        let mut rhs = Mat::from_fn(free, 1, |x, _| {
            b[ki + x]
                - (0..ki)
                    .map(|r| h[(ki + x, r)] * self.first_column[r])
                    .sum::<f64>()
        });
        let llt = hff.llt(faer::Side::Lower).ok()?;
        llt.solve_in_place(rhs.as_mut());
        Some(Mat::from_fn(ki, kj, |r, c| {
            if c == 0 {
                self.first_column[r]
            } else {
                rhs[(r + ki * (c - 1), 0)]
            }
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::SplitMix64 as Rng;

    fn random(rng: &mut Rng, r: usize, c: usize) -> Mat<f64> {
        Mat::from_fn(r, c, |_, _| rng.range(-1.0, 1.0))
    }

    fn problem(seed: u64, ki: usize, kj: usize) -> FitProblem {
        let mut rng = Rng::new(seed);
        let operators = (0..3)
            .map(|t| OperatorPair {
                source: random(&mut rng, ki, ki),
                target: random(&mut rng, kj, kj),
                weight: 0.5 + t as f64,
            })
            .collect();
        FitProblem {
            source_descriptors: random(&mut rng, ki, 7),
            target_descriptors: random(&mut rng, kj, 7),
            descriptor_weight: 1.3,
            eigenvalue_gaps: Mat::from_fn(ki, kj, |_, _| rng.uniform()),
            laplacian_weight: 0.7,
            operators,
            first_column: (0..ki).map(|_| rng.range(-1.0, 1.0)).collect(),
        }
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let p = problem(3, 5, 4);
        let mut rng = Rng::new(9);
        let c = random(&mut rng, 5, 4);
        let g = p.gradient(c.as_ref());
        let h = 1e-6;
        for col in 0..4 {
            for r in 0..5 {
                let (mut plus, mut minus) = (c.clone(), c.clone());
                plus[(r, col)] += h;
                minus[(r, col)] -= h;
                let fd = (p.energy(plus.as_ref()) - p.energy(minus.as_ref())) / (2.0 * h);
                assert!(
                    (fd - g[(r, col)]).abs() < 1e-6 * (1.0 + fd.abs()),
                    "({r}, {col}): finite difference {fd}, gradient {}",
                    g[(r, col)]
                );
            }
        }
    }

    #[test]
    fn normal_equations_reproduce_the_energy() {
        let p = problem(5, 4, 6);
        let (h, b) = p.normal_equations();
        let mut rng = Rng::new(2);
        let zero = Mat::<f64>::zeros(4, 6);
        let e0 = p.energy(zero.as_ref());
        for _ in 0..3 {
            let c = random(&mut rng, 4, 6);
            let x: Vec<f64> = (0..24).map(|i| c[(i % 4, i / 4)]).collect();
            let mut quad = 0.0;
            for a in 0..24 {
                for bb in 0..24 {
                    quad += x[a] * h[(a, bb)] * x[bb];
                }
            }
            let lin: f64 = x.iter().zip(&b).map(|(x, b)| x * b).sum();
            let e = 0.5 * quad - lin + e0;
            assert!((e - p.energy(c.as_ref())).abs() < 1e-9 * (1.0 + e.abs()));
        }
        assert!((&h - h.transpose()).norm_max() < 1e-12, "H is symmetric");
    }

    #[test]
    fn solution_is_stationary_in_the_free_columns_and_keeps_the_first() {
        let p = problem(11, 6, 6);
        let c = p.solve().expect("positive definite");
        let g = p.gradient(c.as_ref());
        let scale = p.gradient(Mat::<f64>::zeros(6, 6).as_ref()).norm_max();
        for col in 1..6 {
            for r in 0..6 {
                assert!(g[(r, col)].abs() < 1e-10 * scale, "{}", g[(r, col)]);
            }
        }
        for r in 0..6 {
            assert_eq!(c[(r, 0)], p.first_column[r]);
        }
        // A minimum, not just a stationary point: any perturbation of the free part raises E.
        let e = p.energy(c.as_ref());
        let mut rng = Rng::new(4);
        for _ in 0..5 {
            let mut moved = c.clone();
            for col in 1..6 {
                for r in 0..6 {
                    moved[(r, col)] += 1e-3 * rng.range(-1.0, 1.0);
                }
            }
            assert!(p.energy(moved.as_ref()) > e);
        }
    }
}
