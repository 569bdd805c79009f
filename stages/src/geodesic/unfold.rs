//! Kimmel–Sethian unfolding of obtuse corners.
//!
//! The first-order two-point update at vertex `w` of triangle `(w, v, u)` assumes the wave
//! front arrives from inside the angle at `w`. When that angle is obtuse, the plane wave that
//! fits `d(v)` and `d(u)` can reach `w` from outside the triangle, and the update is either
//! rejected (falling back to the edges, which overestimates) or non-causal. Kimmel and Sethian
//! (PNAS 1998) split the obtuse angle: unfold the triangles across the opposite edge into the
//! plane of `(w, v, u)` until a vertex `c` lands in the *section* of `w` — the cone of directions
//! making an angle of at most 90° with both `wv` and `wu` — and update `w` from the two virtual
//! triangles `(w, v, c)` and `(w, c, u)`, whose angles at `w` are no longer obtuse.
//!
//! The unfolding gives up (and the caller keeps the obtuse triangle with a causality check) at
//! a boundary, at a non-manifold edge (no unique face across), when the strip comes back to a
//! vertex of the triangle, or after `MAX_STEPS` triangles.

use super::adjacency::Adjacency;
use crate::mesh::{dot, norm, sub};

/// Triangles unfolded at most before giving up. Kimmel–Sethian bound the search by the
/// section's width; on the meshes seen here one to three steps suffice.
pub(crate) const MAX_STEPS: usize = 16;

/// A vertex found in the section, with its unfolded position (`w` at the origin, `v` on +x).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Unfolded {
    pub vertex: u32,
    pub at: [f64; 2],
}

fn dist(positions: &[[f64; 3]], a: u32, b: u32) -> f64 {
    norm(sub(positions[a as usize], positions[b as usize]))
}

/// Places the point at distances `to_p` from `p` and `to_q` from `q` on the side of line `pq`
/// opposite to `away`. `None` when `p` and `q` coincide.
fn place(p: [f64; 2], q: [f64; 2], away: [f64; 2], to_p: f64, to_q: f64) -> Option<[f64; 2]> {
    let e = [q[0] - p[0], q[1] - p[1]];
    let len = (e[0] * e[0] + e[1] * e[1]).sqrt();
    if len <= 0.0 {
        return None;
    }
    let e = [e[0] / len, e[1] / len];
    let along = (to_p * to_p - to_q * to_q + len * len) / (2.0 * len);
    let across = (to_p * to_p - along * along).max(0.0).sqrt();
    let normal = [-e[1], e[0]];
    let side = normal[0] * (away[0] - p[0]) + normal[1] * (away[1] - p[1]);
    let s = if side > 0.0 { -across } else { across };
    Some([
        p[0] + along * e[0] + s * normal[0],
        p[1] + along * e[1] + s * normal[1],
    ])
}

/// The planar layout of triangle `(w, v, u)`: `w` at the origin, `v` on +x, `u` above.
pub(crate) fn layout(positions: &[[f64; 3]], w: u32, v: u32, u: u32) -> ([f64; 2], [f64; 2]) {
    let ev = sub(positions[v as usize], positions[w as usize]);
    let eu = sub(positions[u as usize], positions[w as usize]);
    let lv = norm(ev);
    let x = if lv > 0.0 { dot(ev, eu) / lv } else { 0.0 };
    let y = (dot(eu, eu) - x * x).max(0.0).sqrt();
    ([lv, 0.0], [x, y])
}

/// Finds the vertex in the section of the obtuse corner `w` of face `face = (w, v, u)`.
pub(crate) fn find_section_vertex(
    positions: &[[f64; 3]],
    adjacency: &Adjacency,
    face: u32,
    w: u32,
    v: u32,
    u: u32,
) -> Option<Unfolded> {
    let (ev, eu) = layout(positions, w, v, u);
    let (mut p, mut pp) = (v, ev);
    let (mut q, mut qp) = (u, eu);
    let mut apex = [0.0, 0.0];
    let mut prev_face = face;
    for _ in 0..MAX_STEPS {
        let mut across = adjacency.faces_across(p, q, prev_face);
        let next_face = across.next()?;
        if across.next().is_some() {
            return None; // non-manifold edge: no unique continuation
        }
        let f = adjacency.faces[next_face as usize];
        let c = *f.iter().find(|&&x| x != p && x != q)?;
        if c == w || c == v || c == u {
            return None;
        }
        let cp = place(pp, qp, apex, dist(positions, p, c), dist(positions, q, c))?;
        let along_v = cp[0] * ev[0] + cp[1] * ev[1];
        let along_u = cp[0] * eu[0] + cp[1] * eu[1];
        if along_v > 0.0 && along_u > 0.0 {
            return Some(Unfolded { vertex: c, at: cp });
        }
        if along_v <= 0.0 {
            // `c` lies beyond the perpendicular to `wv` on the `u` side: the section is
            // between `p` and `c`, cross edge (p, c) next.
            apex = qp;
            q = c;
            qp = cp;
        } else {
            apex = pp;
            p = c;
            pp = cp;
        }
        prev_face = next_face;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn place_is_isometric_and_on_the_far_side() {
        let c = place([0.0, 0.0], [2.0, 0.0], [1.0, 1.0], 2f64.sqrt(), 2f64.sqrt()).unwrap();
        assert!(
            (c[0] - 1.0).abs() < 1e-12 && (c[1] + 1.0).abs() < 1e-12,
            "{c:?}"
        );
        let c = place(
            [0.0, 0.0],
            [2.0, 0.0],
            [1.0, -1.0],
            2f64.sqrt(),
            2f64.sqrt(),
        )
        .unwrap();
        assert!((c[1] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn finds_the_vertex_across_a_flat_obtuse_triangle() {
        // w = (0,0) with an obtuse angle between v = (1,-0.2)... laid flat: the face across
        // (v, u) has its third vertex c = (0, 1) straight up, inside the section.
        let positions = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.3, 0.0],
            [-1.0, 0.3, 0.0],
            [0.0, 1.0, 0.0],
        ];
        let faces = [[0, 1, 2], [1, 3, 2]];
        let adj = Adjacency::new(4, &faces);
        let found = find_section_vertex(&positions, &adj, 0, 0, 1, 2).unwrap();
        assert_eq!(found.vertex, 3);
        // Unfolding a flat mesh is a rigid motion: the distance to w is preserved.
        let r = (found.at[0].powi(2) + found.at[1].powi(2)).sqrt();
        assert!((r - 1.0).abs() < 1e-12, "{r}");
        // A boundary edge gives up.
        let adj = Adjacency::new(4, &faces[..1]);
        assert_eq!(find_section_vertex(&positions, &adj, 0, 0, 1, 2), None);
    }
}
