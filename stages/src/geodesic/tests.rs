//! Fast marching against closed forms (great circles, Euclidean distance), against the
//! edge-graph baseline, and against the properties a distance matrix must have.

use super::*;
use crate::mesh::{dot, norm, sub, Mesh};
use crate::primitives::{grid, icosphere};

/// A fixed pseudo-random stream (no dependency, reproducible).
struct Lcg(u64);
impl Lcg {
    fn next_f64(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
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
        let exact: Vec<f64> = p
            .iter()
            .map(|q| dot(*q, p[s as usize]).clamp(-1.0, 1.0).acos())
            .collect();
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
    eprintln!(
        "icosphere(5): mean |d - great circle| fmm {fmm:.5} ({:.3} % of pi), dijkstra {dij:.5}",
        100.0 * fmm / std::f64::consts::PI
    );
    assert!(
        fmm <= 0.01 * std::f64::consts::PI,
        "fast marching mean error {fmm}"
    );
    assert!(
        fmm < dij,
        "fast marching {fmm} not better than edge Dijkstra {dij}"
    );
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
        assert!(
            max < 0.05 && mean < 0.02,
            "source {source}: max {max}, mean {mean}"
        );
    }
}

#[test]
fn sheared_grid_with_obtuse_triangles_matches_euclidean() {
    // Shearing makes every other triangle obtuse; the plane is still flat, so Euclidean
    // distance is exact, and the obtuse corners must be unfolded.
    let sheared = grid(40, 40, 0.025)
        .map_vertices(|[x, y, z]| [x + 0.9 * y, y, z])
        .unwrap();
    let solver = GeodesicSolver::new(&sheared);
    let stats = solver.stats();
    eprintln!("sheared grid stats {stats:?}");
    assert!(stats.obtuse_corners > 1000 && stats.unfolded_corners > stats.obtuse_corners / 2);
    for source in [0u32, 20 * 41 + 20, 40] {
        let (max, mean) = planar_errors(&sheared, source);
        eprintln!("sheared source {source}: max rel {max:.4}, mean rel {mean:.4}");
        assert!(
            max < 0.08 && mean < 0.02,
            "source {source}: max {max}, mean {mean}"
        );
        let dijkstra = EdgeGraph::new(&sheared).distances_from(&[source]).unwrap();
        let (_, mean_dijkstra) = planar_errors_of(&sheared, source, &dijkstra);
        assert!(
            mean < 0.5 * mean_dijkstra,
            "fmm {mean} vs dijkstra {mean_dijkstra}"
        );
    }
    // Perturbed grid: irregular, some obtuse corners.
    let jittered = jitter(&grid(40, 40, 0.025), 0.008, 7, false);
    let (max, mean) = planar_errors(&jittered, 20 * 41 + 20);
    eprintln!("jittered: max rel {max:.4}, mean rel {mean:.4}");
    assert!(
        max < 0.08 && mean < 0.02,
        "jittered: max {max}, mean {mean}"
    );
}

/// An irregular closed surface with no symmetry (so no exact ties): a jittered icosphere(3).
fn irregular_sphere() -> Mesh {
    jitter(&icosphere(3), 0.03, 11, true)
}

#[test]
fn matrix_is_symmetric_metric_like_and_zero_on_the_diagonal() {
    let mesh = irregular_sphere();
    let n = mesh.n_vertices();
    let m = distance_matrix(&mesh).unwrap();
    let h = longest_edge(&mesh) as f32;
    for i in 0..n {
        assert_eq!(m[i * n + i], 0.0);
        for j in 0..n {
            assert_eq!(m[i * n + j], m[j * n + i]);
            assert!(m[i * n + j].is_finite() && (i == j || m[i * n + j] > 0.0));
        }
    }
    // The triangle inequality holds up to the scheme's error (a fraction of an edge).
    let mut rng = Lcg(3);
    let mut worst = f32::NEG_INFINITY;
    for _ in 0..20000 {
        let [a, b, c] = [0; 3].map(|_| (rng.next_f64() * n as f64) as usize);
        worst = worst.max(m[a * n + c] - m[a * n + b] - m[b * n + c]);
    }
    eprintln!("worst triangle-inequality excess {worst} (longest edge {h})");
    assert!(worst < 0.25 * h, "triangle inequality violated by {worst}");
    // The diameter of a unit sphere is π; the jitter and the scheme change it a little.
    let diam = diameter(&m);
    assert!(
        (diam - std::f32::consts::PI).abs() < 0.05 * std::f32::consts::PI,
        "{diam}"
    );
    // Against the single-source queries: the matrix is their symmetrised f32 rounding.
    let solver = GeodesicSolver::new(&mesh);
    let (r0, r1) = (
        solver.distances_from(&[5]).unwrap(),
        solver.distances_from(&[77]).unwrap(),
    );
    let expected = ((r0[77] as f32 as f64 + r1[5] as f32 as f64) * 0.5) as f32;
    assert_eq!(m[5 * n + 77], expected);
}

#[test]
fn permuted_mesh_gives_the_permuted_matrix() {
    let mesh = irregular_sphere();
    let n = mesh.n_vertices();
    let mut rng = Lcg(5);
    let mut perm: Vec<u32> = (0..n as u32).collect();
    for i in (1..n).rev() {
        perm.swap(i, (rng.next_f64() * (i + 1) as f64) as usize);
    }
    let permuted = mesh.permuted(&perm);
    let (a, b) = (
        distance_matrix(&mesh).unwrap(),
        distance_matrix(&permuted).unwrap(),
    );
    let mut worst = 0.0f32;
    for i in 0..n {
        for j in 0..n {
            let (x, y) = (a[i * n + j], b[perm[i] as usize * n + perm[j] as usize]);
            worst = worst.max((x - y).abs() / x.max(1e-3));
        }
    }
    eprintln!("worst relative difference under permutation {worst}");
    assert!(worst < 1e-6, "{worst}");
}

#[test]
fn matrix_is_bit_identical_whatever_the_thread_count() {
    let mesh = irregular_sphere();
    let run = |threads| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| distance_matrix(&mesh).unwrap())
    };
    let one = run(1);
    assert!(one
        .iter()
        .zip(&run(3))
        .all(|(a, b)| a.to_bits() == b.to_bits()));
}

#[test]
fn unreachable_components_are_infinite() {
    // Two grids side by side, not connected, plus one vertex no face uses.
    let (va, fa) = grid(6, 6, 0.1).into_parts();
    let (vb, fb) = grid(4, 4, 0.1).into_parts();
    let offset = va.len() as u32;
    let mut vertices = va.clone();
    vertices.extend(vb.iter().map(|&[x, y, z]| [x + 5.0, y, z]));
    vertices.push([9.0, 9.0, 9.0]);
    let mut faces = fa;
    faces.extend(fb.iter().map(|f| f.map(|i| i + offset)));
    let mesh = Mesh::new(vertices, faces).unwrap();
    let n = mesh.n_vertices();
    let lonely = n - 1;
    let m = distance_matrix(&mesh).unwrap();
    let within_a = m[1]; // (0, 1)
    assert!(within_a.is_finite());
    assert_eq!(m[offset as usize], f32::INFINITY);
    assert_eq!(m[offset as usize * n], f32::INFINITY);
    assert_eq!(m[lonely * n + lonely], 0.0);
    assert_eq!(m[lonely], f32::INFINITY);
    // The diameter is the largest finite entry: the first grid's diagonal.
    let d = diameter(&m);
    assert!((d - 0.6 * 2f32.sqrt()).abs() < 0.02, "{d}");
    // Both components from two sources at once.
    let both = distances_from(&mesh, &[0, offset]).unwrap();
    assert!(both[..lonely].iter().all(|d| d.is_finite()) && both[lonely].is_infinite());
}

#[test]
fn duplicate_non_manifold_and_degenerate_faces_are_harmless() {
    let base = jitter(&grid(12, 12, 0.1), 0.03, 9, false);
    let clean = distances_from(&base, &[0]).unwrap();
    let (mut vertices, faces) = base.clone().into_parts();
    let mut dirty = faces.clone();
    // A duplicate with opposite winding, a face repeating an index, and a zero-area face
    // (three collinear points: an edge midpoint of an existing edge).
    let [a, b, c] = faces[40];
    dirty.push([a, c, b]);
    dirty.push([a, a, b]);
    let (pa, pb) = (vertices[a as usize], vertices[b as usize]);
    vertices.push([(pa[0] + pb[0]) / 2.0, (pa[1] + pb[1]) / 2.0, 0.0]);
    let mid = (vertices.len() - 1) as u32;
    dirty.push([a, mid, b]);
    // A non-manifold fin: a third face on edge (a, b), standing out of the plane.
    vertices.push([(pa[0] + pb[0]) / 2.0, (pa[1] + pb[1]) / 2.0, 0.5]);
    let fin = (vertices.len() - 1) as u32;
    dirty.push([a, b, fin]);
    let mesh = Mesh::new(vertices, dirty).unwrap();
    let solver = GeodesicSolver::new(&mesh);
    let stats = solver.stats();
    assert_eq!(
        (stats.duplicate_faces, stats.degenerate_faces),
        (1, 2),
        "{stats:?}"
    );
    let d = solver.distances_from(&[0]).unwrap();
    assert!(d.iter().all(|x| x.is_finite()));
    // The extra faces add no shortcut: the grid's vertices keep their distances (the fin
    // and the collinear face only offer paths that are no shorter in the plane).
    let worst = clean
        .iter()
        .zip(&d)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-9, "{worst}");
    // The midpoint is about halfway between its endpoints' distances.
    let expect = 0.5 * (d[a as usize] + d[b as usize]);
    assert!(
        (d[mid as usize] - expect).abs() < 0.06,
        "{} vs {expect}",
        d[mid as usize]
    );
}

#[test]
fn multi_source_is_the_minimum_of_single_sources() {
    let mesh = irregular_sphere();
    let solver = GeodesicSolver::new(&mesh);
    let sources = [3u32, 200, 555];
    let multi = solver.distances_from(&sources).unwrap();
    let singles: Vec<Vec<f64>> = sources
        .iter()
        .map(|&s| solver.distances_from(&[s]).unwrap())
        .collect();
    let h = longest_edge(&mesh);
    for (v, &d) in multi.iter().enumerate() {
        let min = singles.iter().map(|s| s[v]).fold(f64::INFINITY, f64::min);
        // Fronts meeting interact only where they meet; never by more than an edge fraction.
        assert!((d - min).abs() < 0.3 * h, "vertex {v}: {d} vs {min}");
    }
    for &s in &sources {
        assert_eq!(multi[s as usize], 0.0);
    }
    // Dijkstra's multi-source distance is exactly the minimum.
    let graph = EdgeGraph::new(&mesh);
    let gm = graph.distances_from(&sources).unwrap();
    let gs: Vec<Vec<f64>> = sources
        .iter()
        .map(|&s| graph.distances_from(&[s]).unwrap())
        .collect();
    assert!(gm
        .iter()
        .enumerate()
        .all(|(v, &d)| d == gs.iter().map(|s| s[v]).fold(f64::INFINITY, f64::min)));
}

#[test]
fn approximate_diameter_is_close_and_below_the_exact_one() {
    let mesh = irregular_sphere();
    let solver = GeodesicSolver::new(&mesh);
    let exact = diameter(&solver.distance_matrix().unwrap()) as f64;
    let approx = solver.approximate_diameter(0, 3).unwrap();
    eprintln!("diameter {exact}, three sweeps {approx}");
    assert!(
        approx <= exact * (1.0 + 1e-6) && approx > 0.97 * exact,
        "{approx} vs {exact}"
    );
}

#[test]
fn bad_arguments_are_reported() {
    let mesh = grid(2, 2, 1.0);
    let solver = GeodesicSolver::new(&mesh);
    assert_eq!(solver.distances_from(&[]), Err(GeodesicError::NoSources));
    let e = solver.distances_from(&[9]).unwrap_err();
    assert_eq!(
        e,
        GeodesicError::SourceOutOfRange {
            vertex: 9,
            n_vertices: 9
        }
    );
    assert!(e.to_string().contains("valid: 0..9"), "{e}");
    let mut small = vec![0.0f32; 80];
    let e = solver.distance_matrix_into(&mut small).unwrap_err();
    assert_eq!(
        e,
        GeodesicError::MatrixLength {
            n: 9,
            expected: 81,
            got: 80
        }
    );
    let mut ws = Workspace::new(9);
    let e = solver
        .distances_from_into(&[0], &mut ws, &mut [0.0; 3])
        .unwrap_err();
    assert_eq!(
        e,
        GeodesicError::OutputLength {
            expected: 9,
            got: 3
        }
    );
    assert!(solver.approximate_diameter(100, 2).is_err());
}

#[test]
fn symmetrize_averages_in_place() {
    let n = 131; // not a multiple of the block size
    let mut rng = Lcg(1);
    let original: Vec<f32> = (0..n * n).map(|_| rng.next_f64() as f32).collect();
    let mut m = original.clone();
    symmetrize_in_place(&mut m, n);
    for i in 0..n {
        for j in 0..n {
            let e = ((original[i * n + j] as f64 + original[j * n + i] as f64) * 0.5) as f32;
            assert_eq!(m[i * n + j], e);
        }
    }
}
