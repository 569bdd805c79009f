//! The prepared fast-marching solver: per-vertex update stencils, built once per mesh.
//!
//! Everything geometric is precomputed so that marching from a source touches only flat
//! arrays. For each triangle corner `w` with neighbours `(a, b)` (real, or virtual after an
//! obtuse unfolding) the two-point update needs the inverse Gram matrix `Q = (E Eᵀ)⁻¹` of the
//! edge vectors `E = [a − w; b − w]`: the plane wave `d(x) = d_w + g·(x − w)` with `|g| = 1`
//! through `d_a`, `d_b` satisfies `(t − d_w 1)ᵀ Q (t − d_w 1) = 1`, `t = (d_a, d_b)`, and it
//! arrives from inside the angle iff `Q (d_w 1 − t) ≥ 0` componentwise.
//!
//! Each stencil is stored twice, once under each of `a` and `b` (an *incidence*), so that when
//! the march accepts a vertex it walks exactly the stencils that vertex can now complete.
//! The incidences of a vertex are grouped by the vertex they update (a [`Target`]: usually
//! the two faces on an edge), so the march tests "already accepted?", forms the edge update
//! and pushes to the queue once per neighbour rather than once per face.

use super::adjacency::Adjacency;
use super::unfold::{find_section_vertex, layout};
use crate::mesh::{norm, sub, Mesh};

/// One stencil seen from one of its two support vertices (`self`, the accepted one).
///
/// A build-time record, regrouped into [`Target`]s and [`Stencil`]s for the march. Lengths and
/// inverse Gram entries are kept in f32: the march streams them from memory for every source,
/// and their rounding (relative 6e-8) is far below the scheme's O(h) error; the arithmetic
/// is done in f64.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Incidence {
    /// The vertex this stencil updates.
    pub target: u32,
    /// The other support vertex; equal to `target` for an edge-only incidence.
    pub other: u32,
    /// Length of the real edge `self`–`target`; `+inf` for a virtual (unfolded) edge, which
    /// serves the two-point update only.
    pub len: f32,
    /// Inverse Gram entries `(Q_self,self, Q_self,other, Q_other,other)`; all zero when the
    /// triangle is degenerate (edge updates only).
    pub q_self: f32,
    pub q_cross: f32,
    pub q_other: f32,
}

/// The two-point part of an incidence, as the march reads it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Stencil {
    pub other: u32,
    pub q_self: f32,
    pub q_cross: f32,
    pub q_other: f32,
}

/// A vertex updated from the accepted one: by its edge (`len`, `+inf` when virtual) and by
/// the stencils `stencils[start..next target's start]`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Target {
    pub vertex: u32,
    pub len: f32,
    pub start: usize,
}

/// What the preparation found, for logs and tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SolverStats {
    /// Triangles marched on (distinct vertex sets with three distinct indices).
    pub faces: usize,
    /// Input faces dropped as repeats of an earlier vertex set (either winding).
    pub duplicate_faces: usize,
    /// Faces whose two-point update is disabled because they have (numerically) no area, or
    /// that repeat an index; their edges still propagate distance.
    pub degenerate_faces: usize,
    /// Corners with an angle above 90°.
    pub obtuse_corners: usize,
    /// Obtuse corners split by unfolding into two virtual triangles.
    pub unfolded_corners: usize,
}

/// Fast-marching geodesic distances on one mesh, prepared once and reusable across sources.
///
/// Distances are those of the first-order Kimmel–Sethian scheme with obtuse unfolding.
/// Vertices that no path of edges links to a source (other components, unreferenced
/// vertices) get `f64::INFINITY`.
#[derive(Debug, Clone)]
pub struct GeodesicSolver {
    pub(crate) n: usize,
    /// `rank[v]` is the internal index of input vertex `v`. Internally vertices are in
    /// Morton (Z-curve) order of their positions, so that the vertices a front sweeps over
    /// together are near each other in memory: on FAUST_r, whose file order is scattered
    /// (mean index gap along an edge ≈ 470), this alone makes the march much faster.
    pub(crate) rank: Vec<u32>,
    /// `targets[offsets[v]..offsets[v + 1]]` are updated when `v` is accepted; `targets`
    /// ends with a sentinel whose `start` closes the last stencil range.
    pub(crate) offsets: Vec<usize>,
    pub(crate) targets: Vec<Target>,
    pub(crate) stencils: Vec<Stencil>,
    stats: SolverStats,
}

/// `sin²` of the corner angle under which a triangle is treated as degenerate: its two-point
/// update would divide by a vanishing Gram determinant.
const DEGENERATE_SIN2: f64 = 1e-10;

/// Inverse Gram matrix of two edge vectors, `None` when (nearly) parallel or zero.
fn inverse_gram(ea: [f64; 3], eb: [f64; 3]) -> Option<(f64, f64, f64)> {
    let g11 = crate::mesh::dot(ea, ea);
    let g12 = crate::mesh::dot(ea, eb);
    let g22 = crate::mesh::dot(eb, eb);
    let det = g11 * g22 - g12 * g12;
    if det.is_nan() || det <= DEGENERATE_SIN2 * g11 * g22 {
        return None;
    }
    Some((g22 / det, -g12 / det, g11 / det))
}

/// A stencil's support vertex: index, edge vector from the updated vertex, real-edge length.
type Support = (u32, [f64; 3], f64);

struct Builder {
    per_vertex: Vec<Vec<Incidence>>,
}

impl Builder {
    /// Adds stencil `w ← (a, b)`; each support comes with its edge vector from `w` (real or
    /// unfolded) and the length of the real edge to `w` (`+inf` when virtual).
    fn stencil(&mut self, w: u32, support_a: Support, support_b: Support) {
        let ((a, ea, la), (b, eb, lb)) = (support_a, support_b);
        let (qaa, qab, qbb) = inverse_gram(ea, eb).unwrap_or((0.0, 0.0, 0.0));
        let (la, lb) = (la as f32, lb as f32);
        let (qaa, qab, qbb) = (qaa as f32, qab as f32, qbb as f32);
        self.per_vertex[a as usize].push(Incidence {
            target: w,
            other: b,
            len: la,
            q_self: qaa,
            q_cross: qab,
            q_other: qbb,
        });
        self.per_vertex[b as usize].push(Incidence {
            target: w,
            other: a,
            len: lb,
            q_self: qbb,
            q_cross: qab,
            q_other: qaa,
        });
    }

    fn edge(&mut self, from: u32, to: u32, len: f64) {
        self.per_vertex[from as usize].push(Incidence {
            target: to,
            other: to,
            len: len as f32,
            q_self: 0.0,
            q_cross: 0.0,
            q_other: 0.0,
        });
    }
}

impl GeodesicSolver {
    /// Prepares the stencils of `mesh`: O(faces) work, done once per mesh.
    pub fn new(mesh: &Mesh) -> Self {
        let n = mesh.n_vertices();
        let rank = morton_rank(mesh.vertices());
        let mut internal = vec![[0.0; 3]; n];
        for (v, &r) in rank.iter().enumerate() {
            internal[r as usize] = mesh.vertices()[v];
        }
        let pos = &internal[..];
        let faces: Vec<[u32; 3]> = mesh
            .faces()
            .iter()
            .map(|f| f.map(|v| rank[v as usize]))
            .collect();
        let adjacency = Adjacency::new(n, &faces);
        let mut stats = SolverStats {
            faces: adjacency.faces.len(),
            duplicate_faces: adjacency.duplicate_faces,
            ..SolverStats::default()
        };
        let mut b = Builder {
            per_vertex: vec![Vec::new(); n],
        };
        let d = |x: u32, y: u32| norm(sub(pos[y as usize], pos[x as usize]));
        for (fi, f) in adjacency.faces.iter().enumerate() {
            let [x, y, z] = *f;
            let ex = |from: u32, to: u32| sub(pos[to as usize], pos[from as usize]);
            if inverse_gram(ex(x, y), ex(x, z)).is_none() {
                stats.degenerate_faces += 1;
            }
            for (w, v, u) in [(x, y, z), (y, z, x), (z, x, y)] {
                let (ev, eu) = (ex(w, v), ex(w, u));
                let (lv, lu) = (d(w, v), d(w, u));
                let obtuse = crate::mesh::dot(ev, eu) < 0.0 && inverse_gram(ev, eu).is_some();
                if obtuse {
                    stats.obtuse_corners += 1;
                    if let Some(c) = find_section_vertex(pos, &adjacency, fi as u32, w, v, u) {
                        stats.unfolded_corners += 1;
                        let (pv, pu) = layout(pos, w, v, u);
                        let (v2, u2, c2) = (
                            [pv[0], pv[1], 0.0],
                            [pu[0], pu[1], 0.0],
                            [c.at[0], c.at[1], 0.0],
                        );
                        b.stencil(w, (v, v2, lv), (c.vertex, c2, f64::INFINITY));
                        b.stencil(w, (c.vertex, c2, f64::INFINITY), (u, u2, lu));
                        continue;
                    }
                }
                b.stencil(w, (v, ev, lv), (u, eu, lu));
            }
        }
        let mut degenerate_index_faces = 0;
        for f in &faces {
            if f[0] == f[1] || f[1] == f[2] || f[0] == f[2] {
                degenerate_index_faces += 1;
            }
        }
        stats.degenerate_faces += degenerate_index_faces;
        for &(p, q) in &adjacency.degenerate_edges {
            let l = d(p, q);
            b.edge(p, q, l);
            b.edge(q, p, l);
        }
        let (offsets, targets, stencils) = group(b.per_vertex);
        Self {
            n,
            rank,
            offsets,
            targets,
            stencils,
            stats,
        }
    }

    pub fn n_vertices(&self) -> usize {
        self.n
    }

    pub fn stats(&self) -> SolverStats {
        self.stats
    }
}

/// Groups each vertex's incidences by target (stable, so the order stays a function of the
/// input) into the CSR the march walks.
fn group(per_vertex: Vec<Vec<Incidence>>) -> (Vec<usize>, Vec<Target>, Vec<Stencil>) {
    let mut offsets = Vec::with_capacity(per_vertex.len() + 1);
    offsets.push(0);
    let mut targets = Vec::new();
    let mut stencils = Vec::new();
    for mut list in per_vertex {
        list.sort_by_key(|inc| inc.target);
        for (k, inc) in list.iter().enumerate() {
            if k == 0 || list[k - 1].target != inc.target {
                targets.push(Target {
                    vertex: inc.target,
                    len: f32::INFINITY,
                    start: stencils.len(),
                });
            }
            if let Some(t) = targets.last_mut() {
                t.len = t.len.min(inc.len);
            }
            if inc.other != inc.target {
                stencils.push(Stencil {
                    other: inc.other,
                    q_self: inc.q_self,
                    q_cross: inc.q_cross,
                    q_other: inc.q_other,
                });
            }
        }
        offsets.push(targets.len());
    }
    targets.push(Target {
        vertex: u32::MAX,
        len: f32::INFINITY,
        start: stencils.len(),
    });
    (offsets, targets, stencils)
}

/// Internal index of every vertex: its rank in Morton order of the positions quantised to
/// 2^21 cells per axis of the bounding box (ties by input index).
fn morton_rank(positions: &[[f64; 3]]) -> Vec<u32> {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in positions {
        for d in 0..3 {
            lo[d] = lo[d].min(p[d]);
            hi[d] = hi[d].max(p[d]);
        }
    }
    let extent = (0..3).map(|d| hi[d] - lo[d]).fold(0.0, f64::max);
    let scale = if extent > 0.0 {
        ((1u64 << 21) - 1) as f64 / extent
    } else {
        0.0
    };
    let spread = |x: u64| {
        // Spreads the low 21 bits of x to every third bit.
        let mut x = x & 0x1f_ffff;
        x = (x | x << 32) & 0x1f00000000ffff;
        x = (x | x << 16) & 0x1f0000ff0000ff;
        x = (x | x << 8) & 0x100f00f00f00f00f;
        x = (x | x << 4) & 0x10c30c30c30c30c3;
        (x | x << 2) & 0x1249249249249249
    };
    let mut keyed: Vec<(u64, u32)> = positions
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let q = |d: usize| ((p[d] - lo[d]) * scale) as u64;
            (
                spread(q(0)) | spread(q(1)) << 1 | spread(q(2)) << 2,
                i as u32,
            )
        })
        .collect();
    keyed.sort_unstable();
    let mut rank = vec![0u32; positions.len()];
    for (r, &(_, i)) in keyed.iter().enumerate() {
        rank[i as usize] = r as u32;
    }
    rank
}
