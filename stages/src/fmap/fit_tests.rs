//! The descriptor fit on shapes whose correct map is known: a shape with one mirror symmetry
//! matched to itself (shuffled), and an asymmetric shape matched to its mirror image.

use super::*;
use crate::eigen::{eigenbasis, EigenParams, Eigenbasis};
use crate::primitives::icosphere;
use crate::synth::SplitMix64;

/// A bumpy sphere whose only symmetry is the mirror x → −x (the icosphere's vertex set is
/// itself mirror symmetric, so the mirror is an exact vertex permutation).
fn mirror_symmetric() -> Mesh {
    icosphere(3)
        .map_vertices(|[x, y, z]| {
            let r = 1.0 + 0.25 * x * x + 0.2 * (2.0 * y + 0.5).sin() + 0.15 * (z + 0.5 * y).powi(2);
            [x * r * 0.7, y * r * 1.3, z * r]
        })
        .unwrap()
}

/// A bumpy sphere with no symmetry.
fn asymmetric() -> Mesh {
    icosphere(3)
        .map_vertices(|[x, y, z]| {
            let r = 1.0
                + 0.2 * (2.0 * x + 0.3).sin()
                + 0.2 * (2.0 * y + 0.5).sin()
                + 0.15 * (z + 0.5 * y + 0.4 * x).powi(2);
            [x * r * 0.7, y * r * 1.3, z * r]
        })
        .unwrap()
}

/// The mirror image x → −x with the winding reversed, so normals still point outwards (as a
/// scan of the mirrored object would have them): vertex i of the result is vertex i of `mesh`.
fn mirror_image(mesh: &Mesh) -> Mesh {
    let v = mesh
        .vertices()
        .iter()
        .map(|&[x, y, z]| [-x, y, z])
        .collect();
    let f = mesh.faces().iter().map(|&[a, b, c]| [a, c, b]).collect();
    Mesh::new(v, f).unwrap()
}

/// The defaults, with descriptors from the 30 eigenpairs the tests compute.
fn test_params() -> DescriptorFitParams {
    DescriptorFitParams {
        descriptor_k: 30,
        upsample_to: 0,
        ..Default::default()
    }
}

fn basis(mesh: &Mesh) -> Eigenbasis {
    eigenbasis(
        mesh,
        &EigenParams {
            k: 30,
            ..Default::default()
        },
    )
    .unwrap()
}

fn spectrum(b: &Eigenbasis) -> Spectrum<'_> {
    Spectrum {
        values: &b.values,
        vectors: b.vectors.as_ref(),
        mass: &b.mass,
    }
}

/// Mean distance between where `map` sends each source vertex and where `truth` does, over
/// the target's bounding-box diagonal.
fn error(map: &[u32], truth: &[u32], target: &Mesh) -> f64 {
    let (lo, hi) = target.bounding_box();
    let diag = crate::mesh::norm(crate::mesh::sub(hi, lo));
    let v = target.vertices();
    map.iter()
        .zip(truth)
        .map(|(&a, &b)| crate::mesh::norm(crate::mesh::sub(v[a as usize], v[b as usize])))
        .sum::<f64>()
        / (map.len() as f64 * diag)
}

fn fit(a: &Mesh, b: &Mesh, orientation: Orientation) -> Vec<u32> {
    let (ba, bb) = (basis(a), basis(b));
    let params = DescriptorFitParams {
        orientation,
        ..test_params()
    };
    let source = FitShape {
        spectrum: spectrum(&ba),
        mesh: a,
    };
    let target = FitShape {
        spectrum: spectrum(&bb),
        mesh: b,
    };
    descriptor_fit(&source, &target, &params).unwrap().1
}

/// The vertex of `mesh` at the mirror position of each vertex.
fn mirror_permutation(mesh: &Mesh) -> Vec<u32> {
    let v = mesh.vertices();
    v.iter()
        .map(|&[x, y, z]| {
            (0..v.len())
                .min_by(|&a, &b| {
                    let d = |i: usize| crate::mesh::norm(crate::mesh::sub(v[i], [-x, y, z]));
                    d(a).total_cmp(&d(b))
                })
                .unwrap() as u32
        })
        .collect()
}

#[test]
fn the_orientation_term_tells_a_symmetric_shape_from_its_mirror_map() {
    let shape = mirror_symmetric();
    let order = SplitMix64::new(7).permutation(shape.n_vertices());
    let shuffled = shape.permuted(&order);
    let mirror = mirror_permutation(&shape);
    let identity_truth: Vec<u32> = order.clone();
    let mirror_truth: Vec<u32> = mirror.iter().map(|&m| order[m as usize]).collect();

    let kept = fit(&shape, &shuffled, Orientation::Preserving);
    let (to_identity, to_mirror) = (
        error(&kept, &identity_truth, &shuffled),
        error(&kept, &mirror_truth, &shuffled),
    );
    assert!(
        to_identity < 0.02 && to_mirror > 5.0 * to_identity,
        "preserving: error {to_identity} against the identity, {to_mirror} against the mirror"
    );

    let flipped = fit(&shape, &shuffled, Orientation::Reversing);
    let (to_identity, to_mirror) = (
        error(&flipped, &identity_truth, &shuffled),
        error(&flipped, &mirror_truth, &shuffled),
    );
    assert!(
        to_mirror < 0.02 && to_identity > 5.0 * to_mirror,
        "reversing: error {to_identity} against the identity, {to_mirror} against the mirror"
    );
}

/// `½ Σ ‖C P − Q C‖²` over the orientation operators alone (unit-area frame).
fn orientation_residual(a: &FitShape, b: &FitShape, c: &Mat<f64>, reversing: bool) -> f64 {
    let params = test_params();
    let (ta, tb) = (
        shape_terms(a, &params, false).unwrap(),
        shape_terms(b, &params, reversing).unwrap(),
    );
    let k = params.k;
    FitProblem {
        source_descriptors: Mat::zeros(k, 0),
        target_descriptors: Mat::zeros(k, 0),
        descriptor_weight: 0.0,
        eigenvalue_gaps: Mat::zeros(k, k),
        laplacian_weight: 0.0,
        operators: pairs(&ta.orientation, &tb.orientation, 1.0),
        first_column: Vec::new(),
    }
    .energy(c.as_ref())
}

#[test]
fn a_mirror_image_satisfies_the_reversing_term_only() {
    // An asymmetric shape and its mirror image: the true map (vertex i to vertex i) reverses
    // orientation. The reversing operators commute with it, the preserving ones do not, and
    // the reversing fit finds it.
    let shape = asymmetric();
    let image = mirror_image(&shape);
    let truth: Vec<u32> = (0..shape.n_vertices() as u32).collect();
    let (ba, bb) = (basis(&shape), basis(&image));
    let (a, b) = (
        FitShape {
            spectrum: spectrum(&ba),
            mesh: &shape,
        },
        FitShape {
            spectrum: spectrum(&bb),
            mesh: &image,
        },
    );
    let c =
        super::super::convert::pointmap_to_fmap(&a.spectrum, &b.spectrum, &truth, 30, 30).unwrap();
    let (rev, pres) = (
        orientation_residual(&a, &b, &c, true),
        orientation_residual(&a, &b, &c, false),
    );
    assert!(
        pres > 20.0 * rev,
        "residual of the true map: reversing {rev}, preserving {pres}"
    );
    let reversing = error(&fit(&shape, &image, Orientation::Reversing), &truth, &image);
    assert!(reversing < 0.02, "reversing fit error {reversing}");
}

#[test]
fn without_the_orientation_term_the_fit_cannot_choose() {
    // The control for the tests above: with orientation_weight = 0 the energy of the identity
    // and of the mirror map are equal on a mirror-symmetric shape (up to round-off), so it is
    // the orientation term, not the descriptors, that makes the choice.
    let shape = mirror_symmetric();
    let b = basis(&shape);
    let s = FitShape {
        spectrum: spectrum(&b),
        mesh: &shape,
    };
    let params = DescriptorFitParams {
        orientation_weight: 0.0,
        ..test_params()
    };
    let (p, _) = problem(&s, &s, &params).unwrap();
    let mirror = mirror_permutation(&shape);
    let c_mirror = super::super::convert::pointmap_to_fmap(
        &s.spectrum,
        &s.spectrum,
        &mirror,
        params.k,
        params.k,
    )
    .unwrap();
    let identity = Mat::<f64>::identity(params.k, params.k);
    let (e_id, e_mirror) = (p.energy(identity.as_ref()), p.energy(c_mirror.as_ref()));
    assert!(
        (e_id - e_mirror).abs() <= 1e-3 * p.energy(Mat::<f64>::zeros(30, 30).as_ref()),
        "{e_id} vs {e_mirror}"
    );
    let with = test_params();
    let (p, _) = problem(&s, &s, &with).unwrap();
    assert!(p.energy(c_mirror.as_ref()) > p.energy(identity.as_ref()) + 1e-6);
}

#[test]
fn bad_parameters_are_named() {
    let shape = asymmetric();
    let b = basis(&shape);
    let s = FitShape {
        spectrum: spectrum(&b),
        mesh: &shape,
    };
    let params = DescriptorFitParams {
        orientation_weight: -1.0,
        ..test_params()
    };
    let e = descriptor_fit(&s, &s, &params).unwrap_err().to_string();
    assert!(e.contains("descriptor_fit.orientation_weight"), "{e}");
    let params = DescriptorFitParams {
        resolvent_gamma: 1.5,
        ..test_params()
    };
    let e = descriptor_fit(&s, &s, &params).unwrap_err().to_string();
    assert!(e.contains("descriptor_fit.resolvent_gamma"), "{e}");
}

#[test]
fn a_fit_larger_than_the_eigenbasis_is_capped_at_it() {
    let shape = asymmetric();
    let b = basis(&shape);
    let s = FitShape {
        spectrum: spectrum(&b),
        mesh: &shape,
    };
    let capped = descriptor_fit(
        &s,
        &s,
        &DescriptorFitParams {
            k: 40,
            ..test_params()
        },
    )
    .unwrap();
    let exact = descriptor_fit(&s, &s, &test_params()).unwrap();
    assert_eq!(capped.0.nrows(), 30);
    assert_eq!(capped.1, exact.1);
}
