//! SHOT on real scans: the nearest-neighbour map in descriptor space between FAUST_orig shapes
//! (identity ground truth: vertex i ↔ vertex i) must be plausible — nearly perfect against a
//! rigidly moved copy, and far better than chance between two poses.

use cycomatch::data::shared_data_or_skip;
use cycomatch::io::read_mesh;
use cycomatch::stages::knn::nearest_neighbors;
use cycomatch::stages::mesh::{add, dot, norm, sub};
use cycomatch::stages::shot::{shot, ShotParams};
use cycomatch::stages::Mesh;

/// Exact hit rate and the fraction of matches within `0.05·√area` (Euclidean, on the target)
/// of the true vertex, for the SHOT map source → target under identity ground truth.
fn map_quality(source: &Mesh, target: &Mesh, params: &ShotParams) -> (f64, f64) {
    let a = shot(source, params).unwrap();
    let b = shot(target, params).unwrap();
    let map = nearest_neighbors(a.as_mat(), b.as_mat()).unwrap();
    let n = map.len() as f64;
    let hits = map
        .iter()
        .enumerate()
        .filter(|&(i, &j)| i == j as usize)
        .count() as f64;
    let tol = 0.05 * target.total_area().sqrt();
    let v = target.vertices();
    let close = map
        .iter()
        .enumerate()
        .filter(|&(i, &j)| norm(sub(v[i], v[j as usize])) <= tol)
        .count() as f64;
    (hits / n, close / n)
}

#[test]
fn shot_nearest_neighbour_maps_on_faust() {
    let Some(data) = shared_data_or_skip("shot_nearest_neighbour_maps_on_faust") else {
        return;
    };
    let dir = data.join("FAUST_orig/off");
    let a = read_mesh(dir.join("tr_reg_000.off")).unwrap();
    let b = read_mesh(dir.join("tr_reg_001.off")).unwrap();
    // A rigid motion: rotation about the axis (1, 2, 2)/3 by 1 radian, then a translation.
    let (k, th) = ([1.0 / 3.0, 2.0 / 3.0, 2.0 / 3.0], 1.0f64);
    let rotate = |p: [f64; 3]| {
        // Rodrigues: p cos θ + (k × p) sin θ + k (k·p)(1 − cos θ).
        let kxp = [
            k[1] * p[2] - k[2] * p[1],
            k[2] * p[0] - k[0] * p[2],
            k[0] * p[1] - k[1] * p[0],
        ];
        let kp = dot(k, p) * (1.0 - th.cos());
        let r = [0, 1, 2].map(|d| p[d] * th.cos() + kxp[d] * th.sin() + k[d] * kp);
        add(r, [0.3, -2.0, 5.0])
    };
    let moved = a.map_vertices(rotate).unwrap();

    let params = ShotParams::default();
    let (rigid_hits, rigid_close) = map_quality(&a, &moved, &params);
    let (pose_hits, pose_close) = map_quality(&a, &b, &params);
    eprintln!(
        "SHOT NN map: tr_reg_000 → rotated copy: {:.1}% exact, {:.1}% within 0.05√A; \
         tr_reg_000 → tr_reg_001: {:.1}% exact, {:.1}% within 0.05√A",
        100.0 * rigid_hits,
        100.0 * rigid_close,
        100.0 * pose_hits,
        100.0 * pose_close
    );
    // A rigid copy: descriptors are invariant, so the map is the identity up to the rare
    // ambiguous frame and near-duplicate descriptors (measured: 100%).
    assert!(
        rigid_hits > 0.97,
        "rigid copy: only {:.1}% exact hits",
        100.0 * rigid_hits
    );
    // Two poses of one subject (measured: 46% exact, 73% within 0.05√A); chance is 1/6890
    // exact and about 1% within 0.05√A.
    assert!(
        pose_hits > 0.2,
        "two poses: only {:.2}% exact hits",
        100.0 * pose_hits
    );
    assert!(
        pose_close > 0.5,
        "two poses: only {:.1}% within 0.05√A",
        100.0 * pose_close
    );
}
