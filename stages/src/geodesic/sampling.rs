//! Farthest-point sampling: the vertices a large shape's geodesics are marched from
//! (docs/algorithm.md §2b).
//!
//! Euclidean, not geodesic, farthest points: the choice needs no march at all (O(n · s)
//! distance updates, a fraction of a second at 60k vertices and 2000 samples), so the
//! marches from the chosen samples can all run in parallel afterwards. The samples only have
//! to cover the surface evenly; distances between them, and every vertex's cell, are then
//! geodesic (`sampled.rs`).
//!
//! Vertex-order invariance: nothing here reads an index except to break a tie between two
//! vertices at exactly the same position. The first sample is the vertex farthest from the
//! centre of the bounding box (min and max are exact, whatever the order); each later one the
//! vertex farthest from those chosen; a tie in distance goes to the smaller position in
//! `(x, y, z)` order (`f64::total_cmp`). So a shuffled mesh gets the same sample positions in
//! the same order.

use crate::mesh::Mesh;
use rayon::prelude::*;
use std::cmp::Ordering;

/// Vertices per rayon task of the distance updates.
const CHUNK: usize = 4096;

/// Up to `count` farthest-point samples of the vertices `mesh` faces use, in the order they
/// were chosen (every prefix is itself a farthest-point sample). Fewer when the mesh has fewer
/// distinct used positions.
pub fn farthest_point_samples(mesh: &Mesh, count: usize) -> Vec<u32> {
    let v = mesh.vertices();
    let mut used = vec![false; v.len()];
    for f in mesh.faces() {
        for &c in f {
            used[c as usize] = true;
        }
    }
    if count == 0 || !used.iter().any(|&u| u) {
        return Vec::new();
    }
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for (p, _) in v.iter().zip(&used).filter(|(_, &u)| u) {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let centre = std::array::from_fn(|a| 0.5 * (lo[a] + hi[a]));
    // Squared distance to the chosen set; unused vertices are never chosen (-inf).
    let mut gap: Vec<f64> = v
        .iter()
        .zip(&used)
        .map(|(p, &u)| {
            if u {
                squared(*p, centre)
            } else {
                f64::NEG_INFINITY
            }
        })
        .collect();
    let mut samples = Vec::with_capacity(count.min(v.len()));
    loop {
        let (best, d) = farthest(v, &gap);
        // The first pick is measured from the centre; later ones from the samples, where a
        // zero gap means every used position is taken.
        if d == f64::NEG_INFINITY || (!samples.is_empty() && d <= 0.0) {
            break;
        }
        samples.push(best as u32);
        if samples.len() == count {
            break;
        }
        let p = v[best];
        let first = samples.len() == 1;
        gap.par_chunks_mut(CHUNK)
            .zip(v.par_chunks(CHUNK))
            .for_each(|(g, q)| {
                for (g, q) in g.iter_mut().zip(q) {
                    if *g != f64::NEG_INFINITY {
                        let d = squared(*q, p);
                        // After the first sample the centre no longer counts.
                        *g = if first { d } else { g.min(d) };
                    }
                }
            });
    }
    samples
}

fn squared(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|i| (a[i] - b[i]) * (a[i] - b[i])).sum()
}

/// `(x, y, z)` in `total_cmp` order.
fn position_order(a: [f64; 3], b: [f64; 3]) -> Ordering {
    a[0].total_cmp(&b[0])
        .then(a[1].total_cmp(&b[1]))
        .then(a[2].total_cmp(&b[2]))
}

/// The vertex of largest gap; ties to the smaller position, then to the smaller index
/// (only vertices at one position tie there). A total order, so the parallel reduction is
/// deterministic.
fn farthest(v: &[[f64; 3]], gap: &[f64]) -> (usize, f64) {
    let better = |a: (usize, f64), b: (usize, f64)| -> (usize, f64) {
        let order =
            a.1.total_cmp(&b.1)
                .then_with(|| position_order(v[b.0], v[a.0]))
                .then_with(|| b.0.cmp(&a.0));
        if order == Ordering::Less {
            b
        } else {
            a
        }
    };
    gap.par_iter()
        .enumerate()
        .map(|(i, &g)| (i, g))
        .reduce(|| (0, f64::NEG_INFINITY), better)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::primitives;

    #[test]
    fn samples_spread_and_follow_the_geometry_not_the_numbering() {
        let mesh = primitives::icosphere(3);
        let s = farthest_point_samples(&mesh, 40);
        assert_eq!(s.len(), 40);
        let mut unique = s.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), 40);
        // Covering: every vertex is within the last pick's gap of a sample (FPS invariant),
        // and that gap is far below the sphere's size.
        let v = mesh.vertices();
        let cover = |sub: &[u32]| {
            v.iter()
                .map(|p| {
                    sub.iter()
                        .map(|&i| squared(*p, v[i as usize]).sqrt())
                        .fold(f64::INFINITY, f64::min)
                })
                .fold(0.0, f64::max)
        };
        let r40 = cover(&s);
        assert!(r40 < 0.6, "covering radius {r40}");
        assert!(cover(&s[..10]) > r40);
        // A shuffled copy picks the same positions in the same order.
        let n = mesh.n_vertices();
        let perm: Vec<u32> = (0..n as u32).map(|i| (i * 37 + 11) % n as u32).collect();
        let shuffled = mesh.permuted(&perm);
        let t = farthest_point_samples(&shuffled, 40);
        let pos = |m: &Mesh, s: &[u32]| -> Vec<[f64; 3]> {
            s.iter().map(|&i| m.vertices()[i as usize]).collect()
        };
        assert_eq!(pos(&mesh, &s), pos(&shuffled, &t));
    }

    #[test]
    fn small_meshes_give_what_they_have() {
        let mesh = primitives::icosphere(0);
        let s = farthest_point_samples(&mesh, 1000);
        assert_eq!(s.len(), mesh.n_vertices());
        assert!(farthest_point_samples(&mesh, 0).is_empty());
    }
}
