//! Colour-transfer colours: a colour for every vertex of a shape from its position, and the
//! pull-back of a target's colours through a point map (a correct map shows the same colours on
//! source and target).
//!
//! The position colour must make the typical failure of shape matching visible: a left/right
//! (or front/back) symmetric flip. Raw bounding-box RGB does that badly — the three channels are
//! perceptually unequal, so a flip along one axis can be a barely visible tint change. Here each
//! axis is normalised to its bounding-box extent (t ∈ [−1, 1]) and drives one axis of the
//! perceptually uniform OKLab space:
//!
//! | mesh axis | OKLab axis | ends                         |
//! |-----------|------------|------------------------------|
//! | x         | b          | blue (−x) ↔ yellow (+x)      |
//! | y         | a          | green (−y) ↔ red/magenta (+y)|
//! | z         | L          | darker (−z) ↔ lighter (+z)   |
//!
//! so mirror images across the x = 0 plane differ in hue along blue–yellow (an axis that most
//! colour-vision deficiencies keep), the quadrants of the (x, y) plane get four distinct hues,
//! and depth only changes the lightness. Colours outside the sRGB gamut keep their lightness and
//! hue and lose chroma until they fit, so the map stays smooth (no clipping creases).

use super::ReportError;
use crate::stages::Mesh;

/// Chroma (OKLab a/b half-range) at the ends of the x and y axes.
const CHROMA: f64 = 0.14;
/// Lightness at the centre of the z range, and its half-range.
const LIGHTNESS: f64 = 0.72;
const LIGHTNESS_RANGE: f64 = 0.12;

/// The colour of every vertex of `mesh` from its position in the bounding box (see the module
/// doc). Deterministic; a flat axis (zero extent) maps to the middle of its colour axis.
pub fn position_colours(mesh: &Mesh) -> Vec<[u8; 3]> {
    let (lo, hi) = mesh.bounding_box();
    mesh.vertices()
        .iter()
        .map(|p| {
            let t: [f64; 3] = std::array::from_fn(|d| {
                let extent = hi[d] - lo[d];
                if extent > 0.0 {
                    (2.0 * (p[d] - lo[d]) / extent - 1.0).clamp(-1.0, 1.0)
                } else {
                    0.0
                }
            });
            oklab_to_srgb8(
                LIGHTNESS + LIGHTNESS_RANGE * t[2],
                CHROMA * t[1],
                CHROMA * t[0],
            )
        })
        .collect()
}

/// The colours of the source through a point map source → target: source vertex `v` gets
/// `target_colours[map[v]]`.
pub fn pull_back(target_colours: &[[u8; 3]], map: &[u32]) -> Result<Vec<[u8; 3]>, ReportError> {
    map.iter()
        .enumerate()
        .map(|(vertex, &target)| {
            target_colours
                .get(target as usize)
                .copied()
                .ok_or(ReportError::MapOutOfRange {
                    vertex,
                    target,
                    n_target: target_colours.len(),
                })
        })
        .collect()
}

/// OKLab → 8-bit sRGB, reducing chroma (a, b) by bisection until the colour is in gamut.
fn oklab_to_srgb8(l: f64, a: f64, b: f64) -> [u8; 3] {
    let mut rgb = oklab_to_linear_srgb(l, a, b);
    if !in_gamut(rgb) {
        // Chroma 0 (grey of lightness l ∈ [0, 1]) is always in gamut.
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..24 {
            let mid = 0.5 * (lo + hi);
            if in_gamut(oklab_to_linear_srgb(l, mid * a, mid * b)) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        rgb = oklab_to_linear_srgb(l, lo * a, lo * b);
    }
    rgb.map(|c| (255.0 * linear_to_srgb(c.clamp(0.0, 1.0))).round() as u8)
}

fn in_gamut(rgb: [f64; 3]) -> bool {
    rgb.iter().all(|c| (-1e-9..=1.0 + 1e-9).contains(c))
}

/// Björn Ottosson's OKLab → linear sRGB (D65).
fn oklab_to_linear_srgb(l: f64, a: f64, b: f64) -> [f64; 3] {
    let l_ = l + 0.396_337_777_4 * a + 0.215_803_757_3 * b;
    let m_ = l - 0.105_561_345_8 * a - 0.063_854_172_8 * b;
    let s_ = l - 0.089_484_177_5 * a - 1.291_485_548_0 * b;
    let (l3, m3, s3) = (l_ * l_ * l_, m_ * m_ * m_, s_ * s_ * s_);
    [
        4.076_741_662_1 * l3 - 3.307_711_591_3 * m3 + 0.230_969_929_2 * s3,
        -1.268_438_004_6 * l3 + 2.609_757_401_1 * m3 - 0.341_319_396_5 * s3,
        -0.004_196_086_3 * l3 - 0.703_418_614_7 * m3 + 1.707_614_701_0 * s3,
    ]
}

/// The sRGB transfer function (linear light → encoded).
fn linear_to_srgb(c: f64) -> f64 {
    if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 8-bit sRGB → OKLab, Ottosson's forward transform: the independent inverse of the
    /// conversion under test.
    fn srgb8_to_oklab(c: [u8; 3]) -> [f64; 3] {
        let [r, g, b] = c.map(|v| {
            let v = v as f64 / 255.0;
            if v <= 0.040_45 {
                v / 12.92
            } else {
                ((v + 0.055) / 1.055).powf(2.4)
            }
        });
        let l = (0.412_221_470_8 * r + 0.536_332_536_3 * g + 0.051_445_992_9 * b).cbrt();
        let m = (0.211_903_498_2 * r + 0.680_699_545_1 * g + 0.107_396_956_6 * b).cbrt();
        let s = (0.088_302_461_9 * r + 0.281_718_837_6 * g + 0.629_978_700_5 * b).cbrt();
        [
            0.210_454_255_3 * l + 0.793_617_785_0 * m - 0.004_072_046_8 * s,
            1.977_998_495_1 * l - 2.428_592_205_0 * m + 0.450_593_709_9 * s,
            0.025_904_037_1 * l + 0.782_771_766_2 * m - 0.808_675_766_0 * s,
        ]
    }

    /// Perceptual colour difference: Euclidean distance in OKLab (≈ 0.02 is just noticeable).
    fn distance(p: [u8; 3], q: [u8; 3]) -> f64 {
        let (p, q) = (srgb8_to_oklab(p), srgb8_to_oklab(q));
        (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f64>().sqrt()
    }

    #[test]
    fn conversion_round_trips_inside_the_gamut() {
        for &(l, a, b) in &[
            (0.5, 0.0, 0.0),
            (0.7, 0.1, -0.05),
            (0.8, -0.08, 0.1),
            (0.6, 0.05, 0.05),
        ] {
            let back = srgb8_to_oklab(oklab_to_srgb8(l, a, b));
            let err =
                ((back[0] - l).powi(2) + (back[1] - a).powi(2) + (back[2] - b).powi(2)).sqrt();
            assert!(err < 0.006, "({l}, {a}, {b}) came back as {back:?}");
        }
    }

    /// A mesh whose vertices are the given points (faces are irrelevant to the colours).
    fn cloud(points: Vec<[f64; 3]>) -> Mesh {
        Mesh::new(points, vec![[0, 1, 2]]).unwrap()
    }

    #[test]
    fn known_colours_of_the_conversion() {
        // OKLab (1, 0, 0) is white and (0, 0, 0) black (Ottosson's reference values).
        assert_eq!(oklab_to_srgb8(1.0, 0.0, 0.0), [255, 255, 255]);
        assert_eq!(oklab_to_srgb8(0.0, 0.0, 0.0), [0, 0, 0]);
        // sRGB red is OKLab (0.627955, 0.224863, 0.125846).
        assert_eq!(oklab_to_srgb8(0.627_955, 0.224_863, 0.125_846), [255, 0, 0]);
        // Out of gamut: a very saturated blue keeps its hue (blue dominant), lands in gamut.
        let c = oklab_to_srgb8(0.8, 0.0, -0.4);
        assert!(c[2] > c[0] && c[2] > c[1], "{c:?}");
    }

    #[test]
    fn deterministic_and_distinct_at_the_ends_of_each_axis() {
        let mut points = vec![[0.0; 3]];
        for d in 0..3 {
            for s in [-1.0, 1.0] {
                let mut p = [0.0; 3];
                p[d] = s * (1.0 + d as f64); // unequal extents: normalised per axis
                points.push(p);
            }
        }
        let mesh = cloud(points);
        let c = position_colours(&mesh);
        assert_eq!(c, position_colours(&mesh));
        for d in 0..3 {
            let (lo, hi) = (c[1 + 2 * d], c[2 + 2 * d]);
            assert!(
                distance(lo, hi) > 0.15,
                "axis {d}: {lo:?} vs {hi:?} too close"
            );
        }
        // The centre is the neutral mid colour: equal distance to both ends of each axis is not
        // required (gamut), but it is a grey.
        let centre = c[0];
        assert!(
            centre.iter().max().unwrap() - centre.iter().min().unwrap() <= 3,
            "{centre:?}"
        );
    }

    #[test]
    fn mirror_images_get_clearly_different_colours() {
        // A symmetric cloud in x; pairs (x, y, z) and (−x, y, z) at |x| ≥ half the half-width.
        let mut points = Vec::new();
        for i in 0..5 {
            for j in 0..5 {
                for k in 0..5 {
                    let (y, z) = (j as f64 - 2.0, k as f64 - 2.0);
                    let x = 0.5 + 0.125 * i as f64;
                    points.push([x, y, z]);
                    points.push([-x, y, z]);
                }
            }
        }
        let c = position_colours(&cloud(points));
        let closest = c
            .chunks_exact(2)
            .map(|p| distance(p[0], p[1]))
            .fold(f64::INFINITY, f64::min);
        assert!(
            closest > 0.1,
            "closest mirror pair only {closest} apart (OKLab)"
        );
        // Every pair differs the same way in hue: +x is more yellow (R + G up, B down).
        for p in c.chunks_exact(2) {
            assert!(
                p[0][2] < p[1][2]
                    && p[0][0] as u32 + p[0][1] as u32 > p[1][0] as u32 + p[1][1] as u32,
                "{p:?}"
            );
        }
    }

    #[test]
    fn smooth_small_moves_give_small_changes() {
        let n = 200;
        let points: Vec<[f64; 3]> = (0..=n)
            .map(|i| {
                let t = i as f64 / n as f64;
                [t, (3.0 * t).sin(), t * t]
            })
            .collect();
        let c = position_colours(&cloud(points));
        let worst = c
            .windows(2)
            .map(|w| distance(w[0], w[1]))
            .fold(0.0, f64::max);
        assert!(
            worst < 0.02,
            "a 1/200 step changed a colour by {worst} (OKLab)"
        );
    }

    #[test]
    fn pull_back_through_identity_and_permutation() {
        let target: Vec<[u8; 3]> = (0..5u8).map(|i| [i, 2 * i, 3 * i]).collect();
        let identity: Vec<u32> = (0..5).collect();
        assert_eq!(pull_back(&target, &identity).unwrap(), target);
        let perm = [3u32, 0, 4, 1, 2];
        let pulled = pull_back(&target, &perm).unwrap();
        for (v, &t) in perm.iter().enumerate() {
            assert_eq!(pulled[v], target[t as usize]);
        }
        // A map onto fewer vertices (many-to-one) is fine; an index past the end is not.
        assert_eq!(pull_back(&target, &[4, 4]).unwrap(), vec![target[4]; 2]);
        assert_eq!(
            pull_back(&target, &[0, 5]),
            Err(ReportError::MapOutOfRange {
                vertex: 1,
                target: 5,
                n_target: 5
            })
        );
    }
}
