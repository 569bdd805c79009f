//! Properties of the SHOT descriptor: invariance to rigid motions and scale, equivariance to
//! vertex order, unit norm, and the analytic sign/cosine layout on a sphere.

use super::*;
use crate::mesh::{add, cross};
use crate::primitives::icosphere;
use crate::synth::SplitMix64 as Rng;

/// Relative eigenvalue gap under which a frame counts as ill-defined (see
/// [`LocalFrame::is_ambiguous`]). Rounding perturbs the covariance by ~1e-16 relative, which
/// turns the eigenvectors by ~1e-16 / gap: at gaps ≥ 1e-6 that is ≤ 1e-10, far inside the
/// 1e-6 tolerance of the comparisons.
const GAP_TOL: f64 = 1e-6;

/// A generic, asymmetric closed surface: an ellipsoid (axes 1, 0.8, 0.65) carrying five
/// Gaussian bumps and dents of different sizes, on an icosphere of 2562 vertices.
fn bumpy() -> Mesh {
    let bumps: [([f64; 3], f64, f64); 5] = [
        ([0.6, 0.64, 0.48], 0.35, 0.25),
        ([-0.8, 0.0, 0.6], 0.5, -0.15),
        ([0.0, -1.0, 0.0], 0.25, 0.3),
        ([0.36, -0.48, -0.8], 0.6, 0.2),
        ([-0.6, 0.6, -0.53], 0.2, 0.12),
    ];
    icosphere(4)
        .map_vertices(|p| {
            let h: f64 = bumps
                .iter()
                .map(|&(c, w, a)| {
                    let d = sub(p, c);
                    a * (-dot(d, d) / (w * w)).exp()
                })
                .sum();
            let q = scale(p, 1.0 + h);
            [q[0], 0.8 * q[1], 0.65 * q[2]]
        })
        .expect("a smooth map of a valid mesh is valid")
}

fn ambiguous(mesh: &Mesh) -> Vec<bool> {
    local_frames(mesh, &ShotParams::default())
        .unwrap()
        .iter()
        .map(|f| f.is_none_or(|f| f.is_ambiguous(GAP_TOL)))
        .collect()
}

fn row_distance(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| (x as f64 - y as f64).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Compares descriptors of well-defined vertices (`skip` false) within `tol` (rows have unit
/// norm, so this is relative); returns the worst difference.
fn compare(
    a: &ShotDescriptors,
    b: &ShotDescriptors,
    map: impl Fn(usize) -> usize,
    skip: &[bool],
    tol: f64,
) -> f64 {
    let mut worst = 0f64;
    for (i, _) in skip.iter().enumerate().filter(|&(_, &s)| !s) {
        let d = row_distance(a.row(i), b.row(map(i)));
        assert!(d <= tol, "vertex {i}: descriptors differ by {d:e}");
        worst = worst.max(d);
    }
    worst
}

#[test]
fn rows_have_unit_norm_and_the_right_length() {
    let mesh = bumpy();
    let d = shot(&mesh, &ShotParams::default()).unwrap();
    assert_eq!((d.n, d.dim, d.values.len()), (2562, 352, 2562 * 352));
    for i in 0..d.n {
        let l: f64 = d
            .row(i)
            .iter()
            .map(|&x| (x as f64).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!((l - 1.0).abs() < 1e-6, "vertex {i}: norm {l}");
        assert!(d.row(i).iter().all(|&x| x >= 0.0));
    }
    assert_eq!(d.as_mat().nrows(), 2562);
    assert_eq!(d.as_mat()[(5, 7)], d.row(5)[7]);
}

#[test]
fn invariant_to_rotation_and_translation() {
    let mesh = bumpy();
    let params = ShotParams::default();
    let base = shot(&mesh, &params).unwrap();
    let skip_base = ambiguous(&mesh);
    let excluded = skip_base.iter().filter(|&&s| s).count() as f64 / mesh.n_vertices() as f64;
    eprintln!("ambiguous frames: {:.2}%", 100.0 * excluded);
    assert!(
        excluded < 0.02,
        "{:.2}% of the frames are ambiguous on a generic surface",
        100.0 * excluded
    );
    let mut rng = Rng::new(7);
    for _ in 0..3 {
        let r = rng.rotation();
        let t = [3.0 * rng.uniform() - 1.5, 40.0 * rng.uniform(), -7.0];
        let moved = mesh
            .map_vertices(|p| add([dot(r[0], p), dot(r[1], p), dot(r[2], p)], t))
            .unwrap();
        let skip: Vec<bool> = skip_base
            .iter()
            .zip(ambiguous(&moved))
            .map(|(&a, b)| a || b)
            .collect();
        let worst = compare(&base, &shot(&moved, &params).unwrap(), |i| i, &skip, 1e-6);
        assert!(worst.is_finite());
    }
}

/// The rotation test's exclusion must not hide a real failure: with the frames' sign votes
/// forced wrong (a reflected mesh is not a rigid motion), the descriptors must change.
#[test]
fn reflection_changes_descriptors() {
    let mesh = bumpy();
    let params = ShotParams::default();
    let base = shot(&mesh, &params).unwrap();
    let mirrored = mesh.map_vertices(|p| [-p[0], p[1], p[2]]).unwrap();
    let other = shot(&mirrored, &params).unwrap();
    let changed = (0..base.n)
        .filter(|&i| row_distance(base.row(i), other.row(i)) > 1e-3)
        .count();
    assert!(
        changed > base.n / 2,
        "only {changed} of {} descriptors changed under a reflection",
        base.n
    );
}

#[test]
fn scale_normalised() {
    let mesh = bumpy();
    let params = ShotParams::default();
    let base = shot(&mesh, &params).unwrap();
    let big = mesh.map_vertices(|p| scale(p, 3.7)).unwrap();
    let skip: Vec<bool> = ambiguous(&mesh)
        .into_iter()
        .zip(ambiguous(&big))
        .map(|(a, b)| a || b)
        .collect();
    compare(&base, &shot(&big, &params).unwrap(), |i| i, &skip, 1e-6);
}

/// Sums run in position order, so a shuffle gives *bitwise* the same descriptors, shuffled —
/// at every vertex, ambiguous or not.
#[test]
fn equivariant_to_vertex_shuffling() {
    let mesh = bumpy();
    let params = ShotParams::default();
    let n = mesh.n_vertices();
    let mut rng = Rng::new(11);
    let mut perm: Vec<u32> = (0..n as u32).collect();
    for i in (1..n).rev() {
        perm.swap(i, (rng.uniform() * (i + 1) as f64) as usize);
    }
    let base = shot(&mesh, &params).unwrap();
    let shuffled = shot(&mesh.permuted(&perm), &params).unwrap();
    for (i, &p) in perm.iter().enumerate() {
        assert_eq!(base.row(i), shuffled.row(p as usize), "vertex {i}");
    }
}

/// On a sphere every offset q − p points inward, so the majority vote orients z along the
/// inward normal; neighbours' normals are then anti-parallel to z (cos ≈ −1), and all the
/// weight lands in cosine slots 0 and 1.
#[test]
fn sphere_layout_is_analytic() {
    let sphere = icosphere(4);
    let params = ShotParams::default();
    let frames = local_frames(&sphere, &params).unwrap();
    for (p, f) in sphere.vertices().iter().zip(&frames) {
        let f = f.expect("every sphere vertex has neighbours");
        assert!(dot(f.z, *p) < -0.999, "z = {:?} at {p:?}", f.z);
        assert!((dot(cross(f.z, f.x), f.y) - 1.0).abs() < 1e-12);
    }
    let d = shot(&sphere, &params).unwrap();
    for i in 0..d.n {
        for (k, &x) in d.row(i).iter().enumerate() {
            if k % 11 > 1 {
                assert_eq!(x, 0.0, "vertex {i}, slot {k}");
            }
        }
    }
}

#[test]
fn too_few_neighbours_give_zero_descriptors() {
    let mesh = bumpy();
    let tiny = ShotParams {
        radius_factor: 1e-4,
        ..ShotParams::default()
    };
    let d = shot(&mesh, &tiny).unwrap();
    assert!(d.values.iter().all(|&x| x == 0.0));
    // With the reference radius, but asking for more neighbours than any vertex has.
    let strict = ShotParams {
        min_neighbors: 100_000,
        ..ShotParams::default()
    };
    assert!(shot(&mesh, &strict)
        .unwrap()
        .values
        .iter()
        .all(|&x| x == 0.0));
}

#[test]
fn bad_parameters_are_named() {
    let mesh = bumpy();
    for r in [0.0, -1.0, f64::NAN] {
        let e = shot(
            &mesh,
            &ShotParams {
                radius_factor: r,
                ..ShotParams::default()
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("radius_factor"), "{e}");
    }
    let e = shot(
        &mesh,
        &ShotParams {
            cosine_bins: 0,
            ..ShotParams::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("cosine_bins"), "{e}");
    let flat = Mesh::new(vec![[1.0; 3]; 3], vec![[0, 1, 2]]).unwrap();
    assert_eq!(
        shot(&flat, &ShotParams::default()).unwrap_err(),
        ShotError::NoExtent
    );
}

#[test]
fn stage_identity() {
    assert_eq!(Shot::NAME, "shot");
    assert_eq!(ShotParams::default().descriptor_len(), 352);
    assert_eq!(ShotParams::default().radius_factor, 0.05);
}

/// Descriptors at a few vertices are those rows of the full computation, bit for bit.
#[test]
fn descriptors_at_some_vertices_are_those_rows() {
    let mesh = crate::primitives::icosphere(3);
    let params = ShotParams::default();
    let all = shot(&mesh, &params).unwrap();
    let at = [5u32, 600, 17, 5];
    let some = shot_at(&mesh, &params, &at).unwrap();
    assert_eq!((some.n, some.dim), (4, all.dim));
    for (r, &v) in at.iter().enumerate() {
        let bits = |x: &[f32]| x.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(some.row(r)), bits(all.row(v as usize)), "vertex {v}");
    }
}
