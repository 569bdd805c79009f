//! Landmark selection, the landmark map `C^l` (orthogonal Procrustes, paper Eq. 3) and the
//! dimension of the landmark functional space (docs/algorithm.md §6–8).

use super::convert::Spectrum;
use super::FmapError;
use faer::{Accum, Mat, Par};

/// Vertices whose distortion is below `epsilon`; when fewer than `min_count` pass, the
/// `min_count` least distorted ones (ties by index), so that a poor initial map still yields a
/// well-posed Procrustes problem.
pub fn select(lmd: &[f64], epsilon: f64, min_count: usize) -> Vec<u32> {
    let chosen: Vec<u32> = (0..lmd.len() as u32)
        .filter(|&v| lmd[v as usize] < epsilon)
        .collect();
    if chosen.len() >= min_count.min(lmd.len()) {
        return chosen;
    }
    let mut order: Vec<u32> = (0..lmd.len() as u32).collect();
    order.sort_by(|&a, &b| lmd[a as usize].total_cmp(&lmd[b as usize]).then(a.cmp(&b)));
    order.truncate(min_count.min(lmd.len()));
    order.sort_unstable();
    order
}

/// The `k × k` map `C = s U Vᵀ` from `H = Φ_i(L)ᵀ Φ_j(T(L))` (first `k` functions), and the
/// singular values of `H` (descending). `U Vᵀ` is the orthogonal Procrustes solution between
/// the unit-area shapes; `s = √(area_i / area_j)` ([`super::lmd::area_scale`]) converts it to
/// the A-orthonormal eigenfunctions, whose values scale as `1/√area`, so that `Φ_i C ≈ Φ_j[T]`
/// holds for shapes of different area too (as the least-squares maps of the wavelet rounds,
/// which it is blended with, do by construction).
pub fn procrustes(
    source: &Spectrum,
    target: &Spectrum,
    landmarks: &[u32],
    images: &[u32],
    k: usize,
) -> Result<(Mat<f64>, Vec<f64>), FmapError> {
    let phi_i = source.basis(k)?;
    let phi_j = target.basis(k)?;
    let a = super::convert::gather_rows(phi_i, landmarks);
    let b = super::convert::gather_rows(phi_j, images);
    let mut h = Mat::zeros(k, k);
    faer::linalg::matmul::matmul(
        &mut h,
        Accum::Replace,
        a.transpose(),
        &b,
        1.0,
        Par::rayon(0),
    );
    let svd = super::dense::svd_sequential(h.as_ref()).ok_or(FmapError::Svd)?;
    let mut c = Mat::zeros(k, k);
    faer::linalg::matmul::matmul(
        &mut c,
        Accum::Replace,
        &svd.u,
        svd.v.transpose(),
        super::lmd::area_scale(source.mass, target.mass),
        Par::rayon(0),
    );
    Ok((c, svd.s))
}

/// docs/algorithm.md §8: `d_t = σ_t / mean(σ_1..σ_100)`; the dimension is the first t whose window
/// `Σ_{s=t}^{t+10} d_s` falls below `threshold` (0.1), else all `k`; never below `min_dim`.
pub fn extract_dimension(sigma: &[f64], threshold: f64, min_dim: usize) -> usize {
    let k = sigma.len();
    let head = k.min(100);
    let mean = sigma[..head].iter().sum::<f64>() / head.max(1) as f64;
    if mean <= 0.0 {
        return min_dim.min(k);
    }
    let d: Vec<f64> = sigma.iter().map(|s| s / mean).collect();
    // Windows of 11 values (s = t..t+10), complete windows only. With t 1-based as in
    // docs/algorithm.md, the dimension is t itself: the functions up to the first one whose window
    // has died out.
    const WINDOW: usize = 11;
    for t0 in 0..k.saturating_sub(WINDOW - 1) {
        if d[t0..t0 + WINDOW].iter().sum::<f64>() < threshold {
            return (t0 + 1).max(min_dim).min(k);
        }
    }
    k
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dimension_stops_where_the_spectrum_dies() {
        let mut sigma = vec![1.0; 40];
        sigma.extend(vec![1e-4; 60]);
        assert_eq!(extract_dimension(&sigma, 0.1, 5), 41);
        assert_eq!(extract_dimension(&vec![1.0; 100], 0.1, 5), 100);
        assert_eq!(extract_dimension(&sigma, 0.1, 50), 50, "the floor");
    }

    #[test]
    fn selection_keeps_a_floor() {
        let lmd = vec![0.5, 0.01, 0.3, 0.02, 0.2];
        assert_eq!(select(&lmd, 0.1, 2), vec![1, 3]);
        assert_eq!(select(&lmd, 0.1, 3), vec![1, 3, 4]);
        assert_eq!(select(&lmd, 1.0, 3), vec![0, 1, 2, 3, 4]);
    }
}
