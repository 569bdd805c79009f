//! Multiscale wavelet reconstruction of a functional map (MWP, Hu et al. 2021; paper Eqs. 5–7).
//!
//! A Meyer filter bank `{g_s}` forms a Parseval frame (`Σ_s g_s(λ)² = 1`), which turns the
//! multiscale least-squares problem into one: `C = C_f ∘ K` with the kernel
//! `K_ab = Σ_s g_s(λ^i_a) g_s(λ^j_b)` applied entrywise to the least-squares map `C_f`.

use super::convert::{lstsq_apply, lstsq_operator, lstsq_update, PointMapSearch, Spectrum};
use super::FmapError;
use faer::Mat;
use std::f64::consts::FRAC_PI_2;

const L1: f64 = 2.0 / 3.0;
const L2: f64 = 4.0 / 3.0;
const L3: f64 = 8.0 / 3.0;

/// Meyer's auxiliary polynomial, rising smoothly from 0 at 0 to 1 at 1.
fn meyer_v(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x.powi(4) * (35.0 - 84.0 * x + 70.0 * x * x - 20.0 * x * x * x)
}

/// The scaling function: 1 below l1, falling to 0 at l2.
pub fn scaling(x: f64) -> f64 {
    if x < L1 {
        1.0
    } else if x < L2 {
        (FRAC_PI_2 * meyer_v(x / L1 - 1.0)).cos()
    } else {
        0.0
    }
}

/// The wavelet: rising on [l1, l2), falling on [l2, l3), zero elsewhere.
pub fn wavelet(x: f64) -> f64 {
    if (L1..L2).contains(&x) {
        (FRAC_PI_2 * meyer_v(x / L1 - 1.0)).sin()
    } else if (L2..L3).contains(&x) {
        (FRAC_PI_2 * meyer_v(x / L2 - 1.0)).cos()
    } else {
        0.0
    }
}

/// The six filters at eigenvalue `lambda` for a shape whose band edge is `lambda_max`:
/// scales `t = 4 / (3 λ_max) · [16, 8, 4, 2, 1]`, `g_1 = sf(t_1 λ)`, `g_{s+1} = wav(t_s λ)`.
pub fn filter_bank(lambda: f64, lambda_max: f64) -> [f64; 6] {
    let base = 4.0 / (3.0 * lambda_max);
    let t = [16.0, 8.0, 4.0, 2.0, 1.0].map(|m| m * base);
    [
        scaling(t[0] * lambda),
        wavelet(t[0] * lambda),
        wavelet(t[1] * lambda),
        wavelet(t[2] * lambda),
        wavelet(t[3] * lambda),
        wavelet(t[4] * lambda),
    ]
}

/// `K_ab = Σ_s g_s(λ^i_a) g_s(λ^j_b)` for the first `k` eigenvalues of each shape, band edges
/// `λ_k` of each.
pub fn kernel(values_i: &[f64], values_j: &[f64], k: usize) -> Mat<f64> {
    let (mi, mj) = (
        values_i[k - 1].max(f64::MIN_POSITIVE),
        values_j[k - 1].max(f64::MIN_POSITIVE),
    );
    let gi: Vec<[f64; 6]> = values_i[..k]
        .iter()
        .map(|&l| filter_bank(l.max(0.0), mi))
        .collect();
    let gj: Vec<[f64; 6]> = values_j[..k]
        .iter()
        .map(|&l| filter_bank(l.max(0.0), mj))
        .collect();
    Mat::from_fn(k, k, |a, b| (0..6).map(|s| gi[a][s] * gj[b][s]).sum())
}

/// `iterations` rounds of: `C = lstsq(Φ_i[:, :k], Φ_j[T, :k]) ∘ K`, then `T` from `C`.
/// Returns the last map and point map.
pub fn reconstruct(
    source: &Spectrum,
    target: &Spectrum,
    map: Vec<u32>,
    k: usize,
    iterations: usize,
) -> Result<(Mat<f64>, Vec<u32>), FmapError> {
    let mut search = PointMapSearch::new(source, target, k)?;
    reconstruct_with(source, target, map, k, iterations, &mut search).map(|(c, map, _)| (c, map))
}

/// Wall-clock seconds of [`reconstruct`]'s three parts.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Split {
    pub setup: f64,
    pub fit: f64,
    pub nn: f64,
}

/// [`reconstruct`] at the dimension `k`, recovering the point maps through `search` (so that
/// bounds from earlier calls carry over: the answers are the same), with the time of its parts
/// (for Algorithm 1's profile). `search` may be wider than `k` (made for `k' ≥ k` functions):
/// it pads the `k × k` maps and finds the same point maps ([`PointMapSearch::point_map`]).
pub fn reconstruct_with(
    source: &Spectrum,
    target: &Spectrum,
    map: Vec<u32>,
    k: usize,
    iterations: usize,
    search: &mut PointMapSearch,
) -> Result<(Mat<f64>, Vec<u32>, Split), FmapError> {
    let clock = std::time::Instant::now();
    let setup = Reconstruction::new(source, target, k)?;
    let seconds = clock.elapsed().as_secs_f64();
    let (c, map, mut split) = setup.run(target, map, iterations, search)?;
    split.setup = seconds;
    Ok((c, map, split))
}

/// What the rounds of a reconstruction at one dimension share: the least-squares operator of
/// `Φ_i[:, :k]` and the wavelet kernel. Depends on the dimension only, not on the map, so
/// Algorithm 1 builds it while the landmark map of that dimension is computed.
pub struct Reconstruction {
    operator: Mat<f64>,
    kernel: Mat<f64>,
}

impl Reconstruction {
    pub fn new(source: &Spectrum, target: &Spectrum, k: usize) -> Result<Self, FmapError> {
        let operator = lstsq_operator(source.basis(k)?);
        let _ = target.basis(k)?;
        Ok(Reconstruction {
            operator,
            kernel: kernel(source.values, target.values, k),
        })
    }

    /// The dimension `k`.
    pub fn k(&self) -> usize {
        self.operator.nrows()
    }

    /// `iterations` rounds from `map` (see [`reconstruct_with`], whose `setup` time this
    /// leaves at 0).
    pub fn run(
        &self,
        target: &Spectrum,
        mut map: Vec<u32>,
        iterations: usize,
        search: &mut PointMapSearch,
    ) -> Result<(Mat<f64>, Vec<u32>, Split), FmapError> {
        let k = self.k();
        let wide = search.k();
        if wide < k {
            return Err(FmapError::Parameter {
                name: "wavelet dimension",
                value: format!("{k} (point-map search for {wide})"),
                expected: "a point-map search at least as wide as the reconstruction",
            });
        }
        let mut split = Split::default();
        let mut clock = std::time::Instant::now();
        let mut lap = |slot: &mut f64| {
            let now = std::time::Instant::now();
            *slot += (now - clock).as_secs_f64();
            clock = now;
        };
        let (operator, kern) = (&self.operator, &self.kernel);
        let mut c = Mat::zeros(k, k);
        // The least-squares map of the previous round and its point map: late rounds change
        // few vertices, and the fit follows by a rank update.
        let mut fit: Option<(Mat<f64>, Vec<u32>)> = None;
        for _ in 0..iterations {
            let cf = match fit.take() {
                None => lstsq_apply(operator.as_ref(), target, &map)?,
                Some((mut cf, old)) => {
                    lstsq_update(&mut cf, operator.as_ref(), target, &old, &map)?;
                    cf
                }
            };
            c = Mat::from_fn(k, k, |a, b| cf[(a, b)] * kern[(a, b)]);
            lap(&mut split.fit);
            let next = search.point_map(c.as_ref())?;
            fit = Some((cf, std::mem::replace(&mut map, next)));
            lap(&mut split.nn);
        }
        Ok((c, map, split))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parseval_on_the_band() {
        for i in 0..=1000 {
            let lambda = i as f64 / 1000.0;
            let g = filter_bank(lambda, 1.0);
            let sum: f64 = g.iter().map(|x| x * x).sum();
            assert!((sum - 1.0).abs() < 1e-12, "λ = {lambda}: Σ g² = {sum}");
        }
        // Beyond 2 λ_max every filter is off.
        assert_eq!(filter_bank(2.01, 1.0), [0.0; 6]);
    }

    #[test]
    fn filters_are_continuous() {
        let mut prev = filter_bank(0.0, 1.0);
        for i in 1..=20000 {
            let g = filter_bank(i as f64 / 10000.0, 1.0);
            for s in 0..6 {
                assert!(
                    (g[s] - prev[s]).abs() < 0.02,
                    "filter {s} jumps near {}",
                    i as f64 / 10000.0
                );
            }
            prev = g;
        }
    }

    /// A search wider than the reconstruction (its map zero-padded) finds the same point maps
    /// as one of the reconstruction's own width.
    #[test]
    fn a_wider_search_gives_the_same_maps() {
        let mut rng = crate::synth::SplitMix64::new(8);
        let (n, k, wide) = (700, 36, 40);
        let pair =
            super::super::test_spectra::SpectrumPair::new(&mut rng, (n, wide), 0.1, 0.1, |i| {
                (i * 211 + 5) % n
            });
        let (source, target) = (pair.source(), pair.target());
        let initial: Vec<u32> = (0..n as u32).map(|i| (i * 7) % n as u32).collect();
        let mut narrow_search = PointMapSearch::new(&source, &target, k).unwrap();
        let mut wide_search = PointMapSearch::new(&source, &target, wide).unwrap();
        let narrow =
            reconstruct_with(&source, &target, initial.clone(), k, 5, &mut narrow_search).unwrap();
        let widened =
            reconstruct_with(&source, &target, initial.clone(), k, 5, &mut wide_search).unwrap();
        assert_ne!(narrow.1, initial, "the rounds must move the map");
        assert_eq!(narrow.1, widened.1);
        assert_eq!(narrow.0, widened.0);
        let too_narrow = reconstruct_with(&source, &target, initial, wide, 1, &mut narrow_search);
        assert!(matches!(too_narrow, Err(FmapError::Parameter { .. })));
    }
}
