//! The `eigenbasis` stage on real benchmark meshes (skipped when ../shared/data is absent):
//! a remeshed FAUST shape, an original SCAPE pose (one duplicated face, two non-manifold edges)
//! and an original TOSCA cat (27894 vertices, an open boundary). On each, every returned pair
//! must satisfy ΦᵀAΦ = I to 1e-8 and ‖Wφ − λAφ‖/‖λAφ‖ ≤ 1e-6, checked against a freshly
//! assembled W, and the values must ascend from a single zero mode. Two cases ask for enough
//! pairs (k = 200, 300) that the solver cuts the spectrum into several slices.

use cycomatch::io::read_mesh;
use cycomatch_stages::eigen::{eigenbasis_with_stats, EigenParams};
use cycomatch_stages::laplacian::distinct_faces;
use cycomatch_stages::mesh::{cross, norm, sub};
use cycomatch_stages::{cotangent_laplacian, topology};
use std::path::PathBuf;
use std::time::Instant;

fn data(rel: &str) -> Option<PathBuf> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    if !root.is_dir() {
        println!("skipping: ../shared/data not found");
        return None;
    }
    Some(root.join(rel))
}

fn check(rel: &str, k: usize) {
    check_mesh(rel, k, false);
}

/// [`check`], on the mesh as loaded or (`canonical`) renumbered as every stage sees it.
/// Returns the solver's statistics.
fn check_mesh(rel: &str, k: usize, canonical: bool) -> Option<cycomatch_stages::eigen::SolveStats> {
    let path = data(rel)?;
    let mesh = read_mesh(&path).expect("mesh loads");
    let mesh = if canonical {
        mesh.canonical_order().0
    } else {
        mesh
    };
    let report = topology::report(&mesh);
    let t = Instant::now();
    let (basis, stats) = eigenbasis_with_stats(
        &mesh,
        &EigenParams {
            k,
            ..Default::default()
        },
    )
    .expect("eigenbasis");
    println!(
        "{rel}: n = {}, k = {k}, {:.2} s, {stats:?}, defects {:?}",
        mesh.n_vertices(),
        t.elapsed().as_secs_f64(),
        report.defects()
    );
    assert_eq!(basis.values.len(), k);
    assert_eq!(basis.vectors.nrows(), mesh.n_vertices());
    let (w, mass) = cotangent_laplacian(&mesh);
    assert_eq!(mass, basis.mass);
    // The mass sums to the area of the distinct faces (a duplicated face is counted once).
    let total: f64 = mass.iter().sum();
    let area: f64 = distinct_faces(&mesh)
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| mesh.vertices()[i as usize]);
            0.5 * norm(cross(sub(b, a), sub(c, a)))
        })
        .sum();
    assert!(
        (total - area).abs() <= 1e-9 * total,
        "mass {total} vs area {area}"
    );
    // One zero mode per component, then strictly positive and ascending.
    let zero = 1e-8 * basis.values[k - 1];
    let zeros = basis.values.iter().filter(|v| v.abs() < zero).count();
    assert_eq!(zeros, report.components, "zero modes vs components");
    assert!(
        basis.values.windows(2).all(|p| p[0] <= p[1]),
        "values ascend"
    );
    // Orthonormality in the mass inner product.
    let aphi = faer::Mat::from_fn(mass.len(), k, |i, j| mass[i] * basis.vectors[(i, j)]);
    let g = basis.vectors.transpose() * &aphi;
    let mut worst_orth = 0.0f64;
    for i in 0..k {
        for j in 0..k {
            worst_orth = worst_orth.max((g[(i, j)] - if i == j { 1.0 } else { 0.0 }).abs());
        }
    }
    assert!(worst_orth < 1e-8, "ΦᵀAΦ − I = {worst_orth:e}");
    // Residuals of every non-zero pair.
    let wphi = w.as_ref() * basis.vectors.as_ref();
    let mut worst_res = 0.0f64;
    for j in zeros..k {
        let l = basis.values[j];
        let (mut num, mut den) = (0.0, 0.0);
        for i in 0..mass.len() {
            let a = l * mass[i] * basis.vectors[(i, j)];
            num += (wphi[(i, j)] - a).powi(2);
            den += a * a;
        }
        worst_res = worst_res.max((num / den).sqrt());
    }
    assert!(worst_res <= 1e-6, "relative residual {worst_res:e}");
    println!("  max |ΦᵀAΦ − I| = {worst_orth:.1e}, max relative residual = {worst_res:.1e}");
    Some(stats)
}

#[test]
fn faust_r() {
    check("FAUST_r/off/tr_reg_000.off", 60);
}

#[test]
fn scape_orig_with_duplicate_face() {
    check("SCAPE_orig/off/mesh000.off", 40);
}

#[test]
fn tosca_orig_cat_with_boundary() {
    check("TOSCA_orig/off/cat0.off", 30);
}

/// k = 300 is cut into three spectrum slices (two of them around interior shifts, LDLᵀ):
/// the same acceptance checks hold across the slice boundaries.
#[test]
fn faust_r_three_spectrum_slices() {
    check("FAUST_r/off/tr_reg_000.off", 300);
}

/// Two slices on the shape with a duplicated face and non-manifold edges.
#[test]
fn scape_orig_two_spectrum_slices() {
    check("SCAPE_orig/off/mesh000.off", 200);
}

/// The raw TOSCA cat at the default k = 500 and tolerance, in the canonical vertex order the
/// stages use. Its interior LDLᵀ solves used to put a floor of 2.1e-8 under the residuals of
/// one slice, above the default tolerance 1e-8, and the stage failed; the slice is now rerun
/// with refined solves (`refined_slices` says whether that was needed on this machine).
#[test]
fn tosca_orig_cat_at_default_k_and_tolerance() {
    let Some(stats) = check_mesh("TOSCA_orig/off/cat0.off", 500, true) else {
        return;
    };
    let tolerance = EigenParams::default().tolerance;
    assert!(
        stats.max_residual <= tolerance,
        "solver residual {:e} above the default tolerance {tolerance:e}",
        stats.max_residual
    );
    println!("  refined slices: {}", stats.refined_slices);
}
