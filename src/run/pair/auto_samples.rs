//! The automatic switch to sampled geodesics for large shapes (issue 18).
//!
//! A full geodesic matrix is `n² · 4` bytes and `O(n² log n)` marching per shape: 1.6 GB at
//! 20k vertices, 3.1 GB at 28k, 16 GB at 63k, which makes `match` on raw scans impractical
//! (BENCHMARKS.md, "Large shapes through sampled geodesics"). Above [`FULL_MATRIX_MAX_VERTICES`]
//! a pair therefore runs on [`AUTO_SAMPLES`] farthest-point samples unless the user chose
//! `geodesics.samples` explicitly (`--set geodesics.samples=0` keeps the full matrix). Below it
//! nothing changes, so every benchmark shape (FAUST, SCAPE, TOSCA_r; ≤ 12.5k vertices) keeps its
//! full-matrix keys and results.

use super::PairRefiner;
use crate::pipeline::config::PipelineConfig;

/// The largest shape matched through its full geodesic matrix by default (1.6 GB of f32).
pub const FULL_MATRIX_MAX_VERTICES: usize = 20_000;

/// Samples taken above [`FULL_MATRIX_MAX_VERTICES`]: the setting measured on SCAPE_orig and
/// TOSCA_orig (error 0.0153 → 0.0160 on the 28k cats for 12× less CPU).
pub const AUTO_SAMPLES: usize = 2000;

/// Whether `overrides` (the `--set KEY=VALUE` strings) choose `geodesics.samples` themselves.
pub fn samples_chosen(overrides: &[String]) -> bool {
    overrides.iter().any(|o| {
        o.split_once('=')
            .is_some_and(|(k, _)| k.trim() == "geodesics.samples")
    })
}

/// Switches `config` to [`AUTO_SAMPLES`] sampled geodesics when a shape has more than
/// [`FULL_MATRIX_MAX_VERTICES`] vertices, the user did not choose `geodesics.samples`, and the
/// refiner works on samples (Algorithm 1 or none; ZoomOut reads full matrices). Returns the
/// note to show the user when it switched.
pub fn apply(
    config: &mut PipelineConfig,
    chosen: bool,
    vertices: [usize; 2],
    refiner: PairRefiner,
) -> Option<String> {
    let largest = vertices[0].max(vertices[1]);
    if chosen
        || config.geodesics.samples > 0
        || largest <= FULL_MATRIX_MAX_VERTICES
        || refiner == PairRefiner::Zoomout
    {
        return None;
    }
    // Algorithm 1 needs at least 2k landmarks among the samples (`sampled.rs`).
    let samples = AUTO_SAMPLES.max(2 * config.refine.k);
    config.geodesics.samples = samples;
    Some(format!(
        "a shape has {largest} vertices (> {FULL_MATRIX_MAX_VERTICES}): geodesics from \
         {samples} farthest-point samples instead of the full matrix \
         (--set geodesics.samples=0 keeps the full matrix)"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> PipelineConfig {
        super::super::settings(&[]).unwrap()
    }

    #[test]
    fn small_shapes_keep_the_full_matrix() {
        let mut c = config();
        assert_eq!(
            apply(&mut c, false, [6890, 20_000], PairRefiner::Algorithm1),
            None
        );
        assert_eq!(c.geodesics.samples, 0);
    }

    #[test]
    fn large_shapes_switch_unless_the_user_chose() {
        let mut c = config();
        let note = apply(&mut c, false, [63_066, 5000], PairRefiner::Algorithm1).unwrap();
        assert!(note.contains("63066 vertices"), "{note}");
        assert_eq!(c.geodesics.samples, AUTO_SAMPLES);
        let mut c = config();
        assert_eq!(
            apply(&mut c, true, [63_066, 63_066], PairRefiner::Algorithm1),
            None
        );
        assert_eq!(c.geodesics.samples, 0);
        let mut c = config();
        assert_eq!(
            apply(&mut c, false, [63_066, 63_066], PairRefiner::Zoomout),
            None
        );
    }

    #[test]
    fn enough_samples_for_the_landmarks() {
        let mut c = config();
        c.refine.k = 1500;
        apply(&mut c, false, [30_000, 30_000], PairRefiner::None).unwrap();
        assert_eq!(c.geodesics.samples, 3000);
    }

    #[test]
    fn an_explicit_setting_is_recognised() {
        assert!(samples_chosen(&["geodesics.samples=0".to_string()]));
        assert!(samples_chosen(&[" geodesics.samples = 500".to_string()]));
        assert!(!samples_chosen(&["geodesics.method=exact".to_string()]));
    }
}
