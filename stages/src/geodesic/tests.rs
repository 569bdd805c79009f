//! Fast marching against closed forms (great circles, Euclidean distance), against the
//! edge-graph baseline, and against the properties a distance matrix must have.

use super::*;
use crate::mesh::{dot, norm, sub, Mesh};
use crate::primitives::{grid, icosphere};

/// A fixed pseudo-random stream (no dependency, reproducible).
struct Lcg(u64);
impl Lcg {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Moves every vertex by a uniform offset in [-amp/2, amp/2]² (in-plane) or ³.
fn jitter(mesh: &Mesh, amp: f64, seed: u64, all_axes: bool) -> Mesh {
    let mut rng = Lcg(seed);
    let vertices = mesh
        .vertices()
        .iter()
        .map(|&[x, y, z]| {
            let mut d = || amp * (rng.next_f64() - 0.5);
            [x + d(), y + d(), if all_axes { z + d() } else { z }]
        })
        .collect();
    Mesh::new(vertices, mesh.faces().to_vec()).unwrap()
}

fn mean_abs(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f64>() / a.len() as f64
}

/// Mean |d − great circle| over all vertices, averaged over `sources`.
fn sphere_errors(mesh: &Mesh, sources: &[u32]) -> (f64, f64) {
    let fmm = GeodesicSolver::new(mesh);
    let graph = EdgeGraph::new(mesh);
    let p = mesh.vertices();
    let (mut e_fmm, mut e_dij) = (0.0, 0.0);
    for &s in sources {
        let exact: Vec<f64> =
            p.iter().map(|q| dot(*q, p[s as usize]).clamp(-1.0, 1.0).acos()).collect();
        e_fmm += mean_abs(&fmm.distances_from(&[s]).unwrap(), &exact);
        e_dij += mean_abs(&graph.distances_from(&[s]).unwrap(), &exact);
    }
    (e_fmm / sources.len() as f64, e_dij / sources.len() as f64)
}

#[test]
fn sphere_matches_great_circles_and_beats_dijkstra() {
    let mesh = icosphere(5);
    let n = mesh.n_vertices() as u32;
    let sources: Vec<u32> = (0..50).map(|k| (k * 7919) % n).collect();
    let (fmm, dij) = sphere_errors(&mesh, &sources);
    eprintln!("icosphere(5): mean |d - great circle| fmm {fmm:.5} ({:.3} % of pi), dijkstra {dij:.5}", 100.0 * fmm / std::f64::consts::PI);
    assert!(fmm <= 0.01 * std::f64::consts::PI, "fast marching mean error {fmm}");
    assert!(fmm < dij, "fast marching {fmm} not better than edge Dijkstra {dij}");
}

fn longest_edge(mesh: &Mesh) -> f64 {
    let p = mesh.vertices();
    crate::topology::unique_edges(mesh)
        .iter()
        .map(|&(a, b)| norm(sub(p[a as usize], p[b as usize])))
        .fold(0.0, f64::max)
}

/// Max and mean relative error against Euclidean distance from `source` on a planar mesh,
/// over vertices farther than four longest edges: a first-order scheme assumes a plane wave
/// in each triangle, so its relative error is largest next to the source, where the front's
/// curvature is one over a few edge lengths (there it is bounded by edge Dijkstra's).
fn planar_errors(mesh: &Mesh, source: u32) -> (f64, f64) {
    planar_errors_of(mesh, source, &distances_from(mesh, &[source]).unwrap())
}

fn planar_errors_of(mesh: &Mesh, source: u32, d: &[f64]) -> (f64, f64) {
    let min_dist = 4.0 * longest_edge(mesh);
    let p = mesh.vertices();
    let (mut max, mut sum, mut count) = (0.0f64, 0.0, 0);
    for (q, &dq) in p.iter().zip(d) {
        let exact = norm(sub(*q, p[source as usize]));
        if exact > min_dist {
            let rel = (dq - exact).abs() / exact;
            max = max.max(rel);
            sum += rel;
            count += 1;
        }
    }
    (max, sum / count as f64)
}

#[test]
fn flat_grid_matches_euclidean() {
    let mesh = grid(40, 40, 0.025);
    for source in [0u32, 20 * 41 + 20, 40] {
        let (max, mean) = planar_errors(&mesh, source);
        eprintln!("grid source {source}: max rel {max:.4}, mean rel {mean:.4}");
        assert!(max < 0.05 && mean < 0.02, "source {source}: max {max}, mean {mean}");
    }
}

#[test]
fn sheared_grid_with_obtuse_triangles_matches_euclidean() {
    // Shearing makes every other triangle obtuse; the plane is still flat, so Euclidean
    // distance is exact, and the obtuse corners must be unfolded.
    let sheared = grid(40, 40, 0.025).map_vertices(|[x, y, z]| [x + 0.9 * y, y, z]).unwrap();
    let solver = GeodesicSolver::new(&sheared);
    let stats = solver.stats();
    eprintln!("sheared grid stats {stats:?}");
    assert!(stats.obtuse_corners > 1000 && stats.unfolded_corners > stats.obtuse_corners / 2);
    for source in [0u32, 20 * 41 + 20, 40] {
        let (max, mean) = planar_errors(&sheared, source);
        eprintln!("sheared source {source}: max rel {max:.4}, mean rel {mean:.4}");
        assert!(max < 0.08 && mean < 0.02, "source {source}: max {max}, mean {mean}");
        let dijkstra = EdgeGraph::new(&sheared).distances_from(&[source]).unwrap();
        let (_, mean_dijkstra) = planar_errors_of(&sheared, source, &dijkstra);
        assert!(mean < 0.5 * mean_dijkstra, "fmm {mean} vs dijkstra {mean_dijkstra}");
    }
    // Perturbed grid: irregular, some obtuse corners.
    let jittered = jitter(&grid(40, 40, 0.025), 0.008, 7, false);
    let (max, mean) = planar_errors(&jittered, 20 * 41 + 20);
    eprintln!("jittered: max rel {max:.4}, mean rel {mean:.4}");
    assert!(max < 0.08 && mean < 0.02, "jittered: max {max}, mean {mean}");
}

