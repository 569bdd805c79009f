//! Sampled geodesics against the full matrix and against analytic geodesics.

use super::*;
use crate::geodesic::{farthest_point_samples, Geodesics};
use crate::primitives;

fn sampled(mesh: &Mesh, count: usize) -> SampledGeodesics {
    let samples = farthest_point_samples(mesh, count);
    SampledGeodesics::compute(mesh, GeodesicMethod::FastMarching, samples).unwrap()
}

/// Between the samples, the sampled form is the full (symmetrised) matrix, bit for bit; each
/// row is the unsymmetrised march of the full computation, so it is within the scheme's
/// asymmetry of the full matrix's row.
#[test]
fn between_samples_it_is_the_full_matrix() {
    let mesh = primitives::icosphere(3);
    let n = mesh.n_vertices();
    let full = Geodesics::run(&mesh, &Default::default()).unwrap();
    let g = sampled(&mesh, 60);
    let v = g.view();
    let among = v.among_samples();
    let s = v.samples();
    for a in 0..s.len() {
        for b in 0..s.len() {
            let want = full[s[a] as usize * n + s[b] as usize];
            assert_eq!(
                among[a * s.len() + b].to_bits(),
                want.to_bits(),
                "({a}, {b})"
            );
        }
    }
    for (r, &src) in s.iter().enumerate() {
        let row = v.row(r);
        assert_eq!(row[src as usize], 0.0);
        for y in 0..n {
            let d = (row[y] - full[src as usize * n + y]).abs();
            assert!(d < 0.02, "row {r} vertex {y}: {d}");
        }
    }
    // The cells partition the vertices, each vertex in the cell of its nearest sample.
    for y in 0..n {
        let r = v.nearest()[y] as usize;
        let best = (0..s.len())
            .map(|q| v.row(q)[y])
            .fold(f32::INFINITY, f32::min);
        assert_eq!(v.row(r)[y], best);
    }
    let mass = vec![1.0; n];
    let cells = v.cell_areas(&mass);
    assert_eq!(cells.iter().sum::<f64>(), n as f64);
    assert!(
        cells.iter().all(|&c| c >= 1.0),
        "every sample is in its own cell"
    );
}

/// The oracle `d(σ(x), y)` on the unit sphere, against great circles: off by at most the
/// cell radius plus the marching error of the sample rows (triangle inequality of the arc
/// metric), and the radius shrinks as samples are added.
#[test]
fn oracle_error_is_bounded_by_the_cell_radius_on_a_sphere() {
    let mesh = primitives::icosphere(4);
    let p = mesh.vertices();
    let arc = |a: usize, b: usize| {
        let d: f64 = (0..3).map(|i| p[a][i] * p[b][i]).sum();
        d.clamp(-1.0, 1.0).acos()
    };
    let n = mesh.n_vertices();
    let mut radii = Vec::new();
    for count in [40, 160] {
        let g = sampled(&mesh, count);
        let v = g.view();
        let s = v.samples();
        // The rows' own error against the analytic distance.
        let mut march_error = 0.0f64;
        for (r, &src) in s.iter().enumerate() {
            for y in 0..n {
                march_error = march_error.max((v.row(r)[y] as f64 - arc(src as usize, y)).abs());
            }
        }
        assert!(march_error < 0.08, "{march_error}");
        let radius = (0..n)
            .map(|x| arc(x, s[v.nearest()[x] as usize] as usize))
            .fold(0.0, f64::max);
        for x in (0..n).step_by(7) {
            let cell = arc(x, s[v.nearest()[x] as usize] as usize);
            for y in (0..n).step_by(5) {
                let e = (v.distance(x, y) as f64 - arc(x, y)).abs();
                assert!(
                    e <= cell + march_error + 1e-6,
                    "x {x} y {y}: {e} > {cell} + {march_error}"
                );
            }
        }
        // Exact at a sample.
        assert_eq!(v.distance(s[3] as usize, 17), v.row(3)[17]);
        // The sampled diameter is a lower bound within the radius of the true one (π),
        // allowing for the marching error.
        let d = v.diameter();
        assert!(
            d <= std::f64::consts::PI + march_error
                && d >= std::f64::consts::PI - radius - march_error,
            "{d}"
        );
        radii.push(radius);
    }
    assert!(radii[1] < 0.6 * radii[0], "{radii:?}");
}

/// On a flat grid the oracle is off by at most x's distance to its sample from the Euclidean
/// distance (plus the rows' own error against it).
#[test]
fn oracle_error_is_bounded_on_a_plane() {
    let mesh = primitives::grid(30, 30, 1.0 / 30.0);
    let p = mesh.vertices();
    let e = |a: usize, b: usize| ((p[a][0] - p[b][0]).powi(2) + (p[a][1] - p[b][1]).powi(2)).sqrt();
    let n = mesh.n_vertices();
    let g = sampled(&mesh, 50);
    let v = g.view();
    let s = v.samples();
    let mut march_error = 0.0f64;
    for (r, &src) in s.iter().enumerate() {
        for y in 0..n {
            march_error = march_error.max((v.row(r)[y] as f64 - e(src as usize, y)).abs());
        }
    }
    assert!(march_error < 0.05, "{march_error}");
    for x in (0..n).step_by(3) {
        let cell = e(x, s[v.nearest()[x] as usize] as usize);
        assert!(cell < 0.2, "{cell}");
        for y in (0..n).step_by(11) {
            let err = (v.distance(x, y) as f64 - e(x, y)).abs();
            assert!(
                err <= cell + march_error + 1e-6,
                "{err} > {cell} + {march_error}"
            );
        }
    }
}

#[test]
fn parts_that_do_not_fit_are_refused() {
    let samples = [0u32, 2];
    let d = vec![0.0f32; 6];
    assert!(SampledDistances::new(&samples, &d, &[0, 1, 1]).is_ok());
    assert!(SampledDistances::new(&samples, &d[..5], &[0, 1, 1]).is_err());
    assert!(SampledDistances::new(&samples, &d, &[0, 2, 1]).is_err());
    assert!(SampledDistances::new(&[0, 3], &d, &[0, 1, 1]).is_err());
    assert!(SampledDistances::new(&[], &[], &[]).is_err());
}

/// A march stopped at the target gives the full march's value there, bit for bit, and the
/// pair oracle serves exactly those.
#[test]
fn stopped_marches_give_the_full_values() {
    use crate::geodesic::{DistanceOracle, GeodesicSolver, PairDistances};
    let mesh = primitives::icosphere(3);
    let solver = GeodesicSolver::new(&mesh);
    let pairs = [(0u32, 5u32), (17, 300), (300, 17), (42, 42), (100, 641)];
    let got = solver.distances_between(&pairs).unwrap();
    for (&(a, b), d) in pairs.iter().zip(&got) {
        let row = solver.distances_from(&[a]).unwrap();
        assert_eq!(d.to_bits(), row[b as usize].to_bits(), "({a}, {b})");
    }
    let oracle = PairDistances::compute(&mesh, &pairs).unwrap();
    assert_eq!(oracle.distance(17, 300), got[1] as f32);
    assert_eq!(oracle.distance(42, 42), 0.0);
    assert!(solver.distances_between(&[(0, 100_000)]).is_err());
}
