//! Vertex → face adjacency in compressed sparse row form, over the faces worth marching on.
//!
//! Real data repeats faces (SCAPE has one face twice with opposite windings) and has faces
//! that repeat an index. A repeated face adds nothing to a distance but would double the work
//! and make the "face across this edge" question ambiguous for the obtuse unfolding, so faces
//! are deduplicated by their vertex *set* (winding ignored) first. Faces that repeat an index
//! are kept apart: they carry at most one edge, which still is a valid path.

/// Faces with three distinct vertices, each vertex set once, plus the edges of index-degenerate
/// faces, and the vertex → face CSR over the former.
#[derive(Debug, Clone)]
pub(crate) struct Adjacency {
    /// Faces with three distinct indices, deduplicated by vertex set, in first-seen order.
    pub faces: Vec<[u32; 3]>,
    /// Edges `(a, b)`, `a != b`, of faces that repeat an index (e.g. `[a, a, b]`).
    pub degenerate_edges: Vec<(u32, u32)>,
    /// `faces_of[offsets[v]..offsets[v + 1]]` are the faces around vertex `v`.
    offsets: Vec<usize>,
    faces_of: Vec<u32>,
    /// How many input faces were dropped as repeats of an earlier vertex set.
    pub duplicate_faces: usize,
}

fn sorted(f: [u32; 3]) -> [u32; 3] {
    let mut s = f;
    s.sort_unstable();
    s
}

impl Adjacency {
    pub(crate) fn new(n_vertices: usize, input: &[[u32; 3]]) -> Self {
        // Deduplicate by sorting (key, original index); keep the first occurrence, in input order.
        let mut keyed: Vec<([u32; 3], u32)> = input
            .iter()
            .enumerate()
            .filter(|(_, f)| f[0] != f[1] && f[1] != f[2] && f[0] != f[2])
            .map(|(i, &f)| (sorted(f), i as u32))
            .collect();
        keyed.sort_unstable();
        let mut keep = vec![false; input.len()];
        let mut duplicate_faces = 0;
        for (k, item) in keyed.iter().enumerate() {
            if k > 0 && keyed[k - 1].0 == item.0 {
                duplicate_faces += 1;
            } else {
                keep[item.1 as usize] = true;
            }
        }
        let faces: Vec<[u32; 3]> = input
            .iter()
            .zip(&keep)
            .filter(|(_, &k)| k)
            .map(|(&f, _)| f)
            .collect();
        let mut degenerate_edges = Vec::new();
        for f in input {
            if f[0] == f[1] || f[1] == f[2] || f[0] == f[2] {
                for (a, b) in [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])] {
                    if a != b {
                        degenerate_edges.push((a.min(b), a.max(b)));
                    }
                }
            }
        }
        degenerate_edges.sort_unstable();
        degenerate_edges.dedup();

        let mut offsets = vec![0usize; n_vertices + 1];
        for f in &faces {
            for &v in f {
                offsets[v as usize + 1] += 1;
            }
        }
        for v in 0..n_vertices {
            offsets[v + 1] += offsets[v];
        }
        let mut fill = offsets.clone();
        let mut faces_of = vec![0u32; offsets[n_vertices]];
        for (fi, f) in faces.iter().enumerate() {
            for &v in f {
                faces_of[fill[v as usize]] = fi as u32;
                fill[v as usize] += 1;
            }
        }
        Self {
            faces,
            degenerate_edges,
            offsets,
            faces_of,
            duplicate_faces,
        }
    }

    /// Faces (indices into `self.faces`) around vertex `v`.
    pub(crate) fn faces_around(&self, v: u32) -> &[u32] {
        &self.faces_of[self.offsets[v as usize]..self.offsets[v as usize + 1]]
    }

    /// The faces other than `except` that contain both `p` and `q`.
    pub(crate) fn faces_across(
        &self,
        p: u32,
        q: u32,
        except: u32,
    ) -> impl Iterator<Item = u32> + '_ {
        self.faces_around(p)
            .iter()
            .copied()
            .filter(move |&f| f != except && self.faces[f as usize].contains(&q))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dedups_by_vertex_set_and_keeps_degenerate_edges() {
        let faces = [[0, 1, 2], [2, 1, 0], [1, 3, 2], [0, 0, 3], [1, 2, 3]];
        let adj = Adjacency::new(4, &faces);
        assert_eq!(adj.faces, vec![[0, 1, 2], [1, 3, 2]]);
        assert_eq!(adj.duplicate_faces, 2);
        assert_eq!(adj.degenerate_edges, vec![(0, 3)]);
        assert_eq!(adj.faces_around(1), &[0, 1]);
        assert_eq!(adj.faces_around(3), &[1]);
        assert_eq!(adj.faces_across(1, 2, 0).collect::<Vec<_>>(), vec![1]);
        assert_eq!(adj.faces_across(0, 1, 0).count(), 0);
    }
}
