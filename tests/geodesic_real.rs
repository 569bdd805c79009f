//! The `geodesics` stage on real benchmark meshes (skipped when ../shared/data is absent).

use cycomatch::io::read_mesh;
use cycomatch_stages::geodesic::{diameter, GeodesicParams, GeodesicSolver, Geodesics};
use cycomatch_stages::Mesh;
use std::path::PathBuf;

fn data(rel: &str) -> Option<PathBuf> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    if !root.is_dir() {
        println!("skipping: ../shared/data not found");
        return None;
    }
    Some(root.join(rel))
}

/// Largest extent of the bounding box: a lower bound of the geodesic diameter.
fn max_extent(mesh: &Mesh) -> f64 {
    let (lo, hi) = mesh.bounding_box();
    (0..3).map(|d| hi[d] - lo[d]).fold(0.0, f64::max)
}

#[test]
fn faust_r_all_pairs_matrix() {
    let Some(path) = data("FAUST_r/off/tr_reg_000.off") else {
        return;
    };
    let mesh = read_mesh(&path).expect("FAUST_r mesh");
    let n = mesh.n_vertices();
    let m = Geodesics::run(&mesh, &GeodesicParams::default()).expect("matrix");
    assert_eq!(m.len(), n * n);
    for i in 0..n {
        assert_eq!(m[i * n + i], 0.0, "diagonal at {i}");
        for j in (i + 1)..n {
            let d = m[i * n + j];
            assert!(d.is_finite() && d > 0.0, "entry ({i}, {j}) = {d}");
            assert_eq!(d, m[j * n + i], "asymmetric at ({i}, {j})");
        }
    }
    // Geodesic ≥ Euclidean, and a standing human's geodesic diameter (hand to foot or head to
    // foot) is between its height and twice it.
    let diam = diameter(&m) as f64;
    let extent = max_extent(&mesh);
    println!("FAUST_r tr_reg_000: n = {n}, diameter {diam:.4}, largest extent {extent:.4}");
    assert!(
        diam > extent && diam < 2.0 * extent,
        "diameter {diam} vs extent {extent}"
    );
    // The cheap farthest-point estimate agrees with the matrix.
    let approx = GeodesicSolver::new(&mesh)
        .approximate_diameter(0, 4)
        .expect("sweeps");
    assert!(
        approx <= diam * 1.0001 && approx > 0.98 * diam,
        "approx {approx} vs {diam}"
    );
}

#[test]
fn scape_with_its_duplicate_face_is_finite_everywhere() {
    let Some(path) = data("SCAPE_orig/off/mesh000.off") else {
        return;
    };
    let mesh = read_mesh(&path).expect("SCAPE mesh");
    let solver = GeodesicSolver::new(&mesh);
    let stats = solver.stats();
    // Faces 5014 and 24932 are the same triangle with opposite windings.
    assert_eq!(stats.duplicate_faces, 1, "{stats:?}");
    let extent = max_extent(&mesh);
    for source in [0u32, 419, 6000] {
        let d = solver.distances_from(&[source]).expect("distances");
        assert!(
            d.iter().all(|x| x.is_finite()),
            "source {source}: unreachable vertices"
        );
        let far = d.iter().copied().fold(0.0, f64::max);
        assert!(
            far > 0.5 * extent && far < 2.0 * extent,
            "source {source}: eccentricity {far}"
        );
        // Around the duplicated face the distances stay within an edge of each other.
        let around = [419usize, 473, 398].map(|v| d[v]);
        let spread = around.iter().fold(0.0f64, |a, &x| a.max(x))
            - around.iter().fold(f64::INFINITY, |a, &x| a.min(x));
        assert!(spread < 0.1 * extent, "source {source}: {around:?}");
    }
}
