//! Intrinsic spectral descriptors: the wave kernel signature (Aubry, Schlickewei & Cremers
//! 2011) and the heat kernel signature (Sun, Ovsjanikov & Guibas 2009). Both depend on the
//! metric only, so they survive remeshing (unlike SHOT) — and both are blind to intrinsic
//! symmetries, which is why the descriptor fit needs a refiner after it.

use super::convert::Spectrum;
use faer::Mat;

/// WKS at `n_energies` log-energies spread over the shape's own spectrum (pyFM's choice:
/// `σ = 7 (e_max − e_min) / n`, the range shrunk by 2σ at each end), columns normalised to unit
/// area-weighted L2 norm. Uses the first `k` eigenpairs, skipping the constant one.
pub fn wave_kernel_signature(spectrum: &Spectrum, k: usize, n_energies: usize) -> Mat<f64> {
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
        .map(|t| e_min + (e_max - e_min) * t as f64 / (n_energies.max(2) - 1) as f64)
        .collect();
    let phi = spectrum.vectors;
    let mut out = Mat::zeros(spectrum.n_vertices(), n_energies);
    for (t, &e) in energies.iter().enumerate() {
        let w: Vec<f64> = log_l
            .iter()
            .map(|&l| (-(e - l).powi(2) / (2.0 * sigma * sigma)).exp())
            .collect();
        let total: f64 = w.iter().sum::<f64>().max(f64::MIN_POSITIVE);
        for x in 0..spectrum.n_vertices() {
            let mut s = 0.0;
            for (m, wm) in w.iter().enumerate() {
                let v = phi[(x, m + 1)];
                s += wm * v * v;
            }
            out[(x, t)] = s / total;
        }
    }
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
