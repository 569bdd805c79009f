//! Shortest paths along mesh edges: the baseline fast marching is measured against.
//!
//! Edge paths zig-zag, so on a sphere they overestimate geodesics by several per cent whatever
//! the resolution (a metrication error that does not vanish as the mesh is refined); fast
//! marching's error does shrink with the edge length. Kept as an option of the stage for
//! comparison and as an independent check in the tests.

use super::march::{check_sources, Workspace};
use super::GeodesicError;
use crate::mesh::{norm, sub, Mesh};
use crate::topology::unique_edges;

/// The undirected edge graph of a mesh, weighted by Euclidean edge length, in CSR form.
#[derive(Debug, Clone)]
pub struct EdgeGraph {
    n: usize,
    offsets: Vec<usize>,
    neighbours: Vec<(u32, f64)>,
}

impl EdgeGraph {
    pub fn new(mesh: &Mesh) -> Self {
        let n = mesh.n_vertices();
        let pos = mesh.vertices();
        let edges: Vec<(u32, u32)> = unique_edges(mesh)
            .into_iter()
            .filter(|(a, b)| a != b)
            .collect();
        let mut offsets = vec![0usize; n + 1];
        for &(a, b) in &edges {
            offsets[a as usize + 1] += 1;
            offsets[b as usize + 1] += 1;
        }
        for v in 0..n {
            offsets[v + 1] += offsets[v];
        }
        let mut fill = offsets.clone();
        let mut neighbours = vec![(0u32, 0.0f64); offsets[n]];
        for &(a, b) in &edges {
            let l = norm(sub(pos[a as usize], pos[b as usize]));
            neighbours[fill[a as usize]] = (b, l);
            fill[a as usize] += 1;
            neighbours[fill[b as usize]] = (a, l);
            fill[b as usize] += 1;
        }
        Self {
            n,
            offsets,
            neighbours,
        }
    }

    pub fn n_vertices(&self) -> usize {
        self.n
    }

    /// Marches from `sources` (checked) into `ws.dist` (input vertex order).
    pub(crate) fn march(&self, sources: &[u32], ws: &mut Workspace) {
        ws.reset(self.n);
        let Workspace {
            accepted,
            heap,
            dist,
        } = ws;
        for &s in sources {
            dist[s as usize] = 0.0;
            heap.push(0.0, s);
        }
        while let Some((dv, v)) = heap.pop() {
            let vi = v as usize;
            if accepted[vi] || dv > dist[vi] {
                continue;
            }
            accepted[vi] = true;
            for &(w, l) in &self.neighbours[self.offsets[vi]..self.offsets[vi + 1]] {
                let cand = dv + l;
                if cand < dist[w as usize] {
                    dist[w as usize] = cand;
                    heap.push(cand, w);
                }
            }
        }
    }

    /// Edge-path distance from the nearest of `sources` to every vertex (`+inf` if unreachable).
    pub fn distances_from(&self, sources: &[u32]) -> Result<Vec<f64>, GeodesicError> {
        check_sources(self.n, sources)?;
        let mut ws = Workspace::new(self.n);
        self.march(sources, &mut ws);
        Ok(ws.dist)
    }
}
