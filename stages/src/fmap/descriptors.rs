//! Intrinsic spectral descriptors: the wave kernel signature (Aubry, Schlickewei & Cremers
//! 2011) and the heat kernel signature (Sun, Ovsjanikov & Guibas 2009). Both depend on the
//! metric only, so they survive remeshing (unlike SHOT) — and both are blind to intrinsic
//! symmetries, which is why the descriptor fit needs a refiner after it.

use super::convert::Spectrum;
use faer::Mat;

/// WKS at `n_energies` log-energies spread over the shape's own spectrum (pyFM's choice:
/// `σ = 7 (e_max − e_min) / n`, the range shrunk by 2σ at each end), keeping every `step`-th
/// energy, columns normalised to unit area-weighted L2 norm. Uses the first `k` eigenpairs,
/// skipping the constant one. Each energy's weights are normalised to sum 1 (pyFM's `scaled`).
///
/// Computed as one product `(Φ ∘ Φ) Wᵀ` of the squared eigenfunctions with the weights.
pub fn wave_kernel_signature(
    spectrum: &Spectrum,
    k: usize,
    n_energies: usize,
    step: usize,
) -> Mat<f64> {
    let k = k.min(spectrum.k());
    let log_l: Vec<f64> = spectrum.values[1..k]
        .iter()
        .map(|&l| l.abs().max(1e-12).ln())
        .collect();
    let (mut e_min, mut e_max) = (log_l[0], log_l[log_l.len() - 1]);
    let sigma = 7.0 * (e_max - e_min) / n_energies as f64;
    e_min += 2.0 * sigma;
    e_max -= 2.0 * sigma;
    let energies: Vec<f64> = (0..n_energies)
        .step_by(step.max(1))
        .map(|t| e_min + (e_max - e_min) * t as f64 / (n_energies.max(2) - 1) as f64)
        .collect();
    let weights = Mat::from_fn(log_l.len(), energies.len(), |m, t| {
        let w = |l: f64| (-(energies[t] - l).powi(2) / (2.0 * sigma * sigma)).exp();
        let total: f64 = log_l
            .iter()
            .map(|&l| w(l))
            .sum::<f64>()
            .max(f64::MIN_POSITIVE);
        w(log_l[m]) / total
    });
    let phi = spectrum.vectors;
    let squared = Mat::from_fn(spectrum.n_vertices(), log_l.len(), |x, m| {
        phi[(x, m + 1)].powi(2)
    });
    let mut out = Mat::zeros(spectrum.n_vertices(), energies.len());
    faer::linalg::matmul::matmul(
        &mut out,
        faer::Accum::Replace,
        &squared,
        &weights,
        1.0,
        faer::Par::Seq,
    );
    normalise_columns(&mut out, spectrum.mass);
    out
}

/// HKS at `n_times` log-spaced times between `4 ln 10 / λ_k` and `4 ln 10 / λ_1`.
pub fn heat_kernel_signature(spectrum: &Spectrum, k: usize, n_times: usize) -> Mat<f64> {
    let k = k.min(spectrum.k());
    let (l1, lk) = (
        spectrum.values[1].abs().max(1e-12),
        spectrum.values[k - 1].abs().max(1e-12),
    );
    let (t_min, t_max) = ((4.0 * 10f64.ln() / lk).ln(), (4.0 * 10f64.ln() / l1).ln());
    let phi = spectrum.vectors;
    let mut out = Mat::zeros(spectrum.n_vertices(), n_times);
    for t in 0..n_times {
        let time = (t_min + (t_max - t_min) * t as f64 / (n_times.max(2) - 1) as f64).exp();
        let w: Vec<f64> = spectrum.values[..k]
            .iter()
            .map(|&l| (-time * l.max(0.0)).exp())
            .collect();
        for x in 0..spectrum.n_vertices() {
            out[(x, t)] = w
                .iter()
                .enumerate()
                .map(|(m, wm)| wm * phi[(x, m)].powi(2))
                .sum();
        }
    }
    normalise_columns(&mut out, spectrum.mass);
    out
}

fn normalise_columns(m: &mut Mat<f64>, mass: &[f64]) {
    for c in 0..m.ncols() {
        let norm = (0..m.nrows())
            .map(|r| mass[r] * m[(r, c)].powi(2))
            .sum::<f64>()
            .sqrt();
        if norm > 0.0 {
            for r in 0..m.nrows() {
                m[(r, c)] /= norm;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eigen::{eigenbasis, EigenParams};
    use crate::primitives::icosphere;

    #[test]
    fn wks_is_the_weighted_sum_of_squared_eigenfunctions_and_follows_the_vertices() {
        let mesh = icosphere(3)
            .map_vertices(|[x, y, z]| [x * 1.3, y, z * (1.0 + 0.2 * x)])
            .unwrap();
        let b = eigenbasis(
            &mesh,
            &EigenParams {
                k: 20,
                ..Default::default()
            },
        )
        .unwrap();
        let s = Spectrum {
            values: &b.values,
            vectors: b.vectors.as_ref(),
            mass: &b.mass,
        };
        let all = wave_kernel_signature(&s, 20, 10, 1);
        let every_third = wave_kernel_signature(&s, 20, 10, 3);
        assert_eq!(every_third.ncols(), 4);
        for (c, t) in [0, 3, 6, 9].into_iter().enumerate() {
            for x in 0..mesh.n_vertices() {
                assert!((every_third[(x, c)] - all[(x, t)]).abs() < 1e-12);
            }
        }
        // Each column has unit area-weighted norm and is positive.
        for c in 0..all.ncols() {
            let n: f64 = (0..mesh.n_vertices())
                .map(|x| b.mass[x] * all[(x, c)].powi(2))
                .sum();
            assert!((n - 1.0).abs() < 1e-10);
            assert!((0..mesh.n_vertices()).all(|x| all[(x, c)] > 0.0));
        }
        // A vertex's WKS depends on the eigenfunctions at that vertex only: the ratio between
        // two vertices of one column is the ratio of their weighted sums of squares.
        let log_l: Vec<f64> = b.values[1..20].iter().map(|l| l.ln()).collect();
        let sigma = 7.0 * (log_l[18] - log_l[0]) / 10.0;
        let e0 = log_l[0] + 2.0 * sigma;
        let raw = |x: usize| -> f64 {
            (0..19)
                .map(|m| {
                    (-(e0 - log_l[m]).powi(2) / (2.0 * sigma * sigma)).exp()
                        * b.vectors[(x, m + 1)].powi(2)
                })
                .sum()
        };
        let (r_direct, r_wks) = (raw(3) / raw(100), all[(3, 0)] / all[(100, 0)]);
        assert!(
            (r_direct / r_wks - 1.0).abs() < 1e-10,
            "{r_direct} vs {r_wks}"
        );
    }
}
