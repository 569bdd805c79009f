//! Random pairs of spectra for the tests of the point-map searches.

use super::Spectrum;
use crate::synth::SplitMix64;
use faer::Mat;

/// A source basis of `n × k` entries uniform in [−0.5, 0.5), and a target whose row `i` is the
/// source's row `partner(i)` plus uniform noise of width `noise`: a shuffled, jittered copy.
/// Eigenvalues `step · i`, unit masses.
pub(crate) struct SpectrumPair {
    pub source_vectors: Mat<f64>,
    pub target_vectors: Mat<f64>,
    values: Vec<f64>,
    mass: Vec<f64>,
}

impl SpectrumPair {
    pub fn new(
        rng: &mut SplitMix64,
        (n, k): (usize, usize),
        step: f64,
        noise: f64,
        partner: impl Fn(usize) -> usize,
    ) -> Self {
        let source_vectors = Mat::from_fn(n, k, |_, _| rng.uniform() - 0.5);
        let target_vectors = Mat::from_fn(n, k, |i, j| {
            source_vectors[(partner(i), j)] + noise * (rng.uniform() - 0.5)
        });
        SpectrumPair {
            source_vectors,
            target_vectors,
            values: (0..k).map(|i| step * i as f64).collect(),
            mass: vec![1.0; n],
        }
    }

    pub fn source(&self) -> Spectrum<'_> {
        Spectrum {
            values: &self.values,
            vectors: self.source_vectors.as_ref(),
            mass: &self.mass,
        }
    }

    pub fn target(&self) -> Spectrum<'_> {
        Spectrum {
            vectors: self.target_vectors.as_ref(),
            ..self.source()
        }
    }
}
