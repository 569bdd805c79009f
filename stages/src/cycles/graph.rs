//! The directed shape graph (docs/algorithm.md §11): which ordered pairs of shapes get a map.
//!
//! The reference matches every ordered pair (the complete directed graph, n(n−1) maps). Large
//! collections need sparser graphs; [`ShapeGraph::k_nearest`] links each shape to its k most
//! similar ones (in both directions), with similarity from any n × n distance matrix, e.g.
//! [`shape_dna_distance`] on the eigenvalues, which costs nothing once the eigenbases exist.
//! The cycle machinery only needs the underlying undirected graph to be connected.

use super::CyclesError;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// How the pipeline builds the graph.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum GraphKind {
    /// Every ordered pair (the reference).
    Complete,
    /// Each shape to its `k` nearest shapes by shape-DNA distance, both directions, union.
    KNearest { k: usize },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GraphParams {
    pub kind: GraphKind,
    /// Eigenvalues (after the zero modes) compared by [`shape_dna_distance`].
    pub shape_dna_count: usize,
}

impl Default for GraphParams {
    fn default() -> Self {
        GraphParams {
            kind: GraphKind::Complete,
            shape_dna_count: 30,
        }
    }
}

/// A directed graph on shapes `0..n`: no self-loops, no duplicate edges, connected as an
/// undirected graph. The edge order is the order maps are stored in everywhere else.
#[derive(Debug, Clone, PartialEq)]
pub struct ShapeGraph {
    n: usize,
    edges: Vec<(usize, usize)>,
    index: HashMap<(usize, usize), usize>,
    /// Undirected edges `(a, b)`, `a < b`, sorted.
    undirected: Vec<(usize, usize)>,
    /// Sorted undirected neighbours of each vertex.
    neighbours: Vec<Vec<usize>>,
}

impl ShapeGraph {
    /// A graph from an explicit edge list, kept in the given order.
    pub fn new(n: usize, edges: Vec<(usize, usize)>) -> Result<Self, CyclesError> {
        if n < 2 {
            return Err(CyclesError::TooFewVertices { n, needed: 2 });
        }
        let mut index = HashMap::with_capacity(edges.len());
        for (e, &(i, j)) in edges.iter().enumerate() {
            if i >= n || j >= n {
                return Err(CyclesError::VertexOutOfRange { i, j, n });
            }
            if i == j {
                return Err(CyclesError::SelfLoop { i });
            }
            if index.insert((i, j), e).is_some() {
                return Err(CyclesError::DuplicateEdge { i, j });
            }
        }
        let mut undirected: Vec<(usize, usize)> =
            edges.iter().map(|&(i, j)| (i.min(j), i.max(j))).collect();
        undirected.sort_unstable();
        undirected.dedup();
        let mut neighbours = vec![Vec::new(); n];
        for &(a, b) in &undirected {
            neighbours[a].push(b);
            neighbours[b].push(a);
        }
        for list in &mut neighbours {
            list.sort_unstable();
        }
        // Connectivity by BFS from vertex 0, counting components for the message.
        let mut component = vec![usize::MAX; n];
        let mut components = 0;
        let mut first_unreached = None;
        for start in 0..n {
            if component[start] != usize::MAX {
                continue;
            }
            if components == 1 && first_unreached.is_none() {
                first_unreached = Some(start);
            }
            component[start] = components;
            let mut queue = std::collections::VecDeque::from([start]);
            while let Some(v) = queue.pop_front() {
                for &w in &neighbours[v] {
                    if component[w] == usize::MAX {
                        component[w] = components;
                        queue.push_back(w);
                    }
                }
            }
            components += 1;
        }
        if let Some(unreached) = first_unreached {
            return Err(CyclesError::Disconnected {
                components,
                unreached,
            });
        }
        Ok(ShapeGraph {
            n,
            edges,
            index,
            undirected,
            neighbours,
        })
    }

    /// Every ordered pair `(i, j)`, `i ≠ j`, in lexicographic order.
    pub fn complete(n: usize) -> Result<Self, CyclesError> {
        let edges = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .collect();
        Self::new(n, edges)
    }

    /// Each shape to its `k` nearest others (ties by index) and back, union, in lexicographic
    /// order. `distances` is row-major `n × n`; only off-diagonal entries are read, and it need
    /// not be symmetric (row i ranks the neighbours of i).
    pub fn k_nearest(distances: &[f64], n: usize, k: usize) -> Result<Self, CyclesError> {
        if distances.len() != n * n {
            return Err(CyclesError::DistanceMatrix {
                n,
                got: distances.len(),
            });
        }
        if k == 0 || k >= n.max(1) {
            return Err(CyclesError::Parameter {
                name: "graph.k",
                value: k.to_string(),
                expected: "between 1 and the number of shapes − 1",
            });
        }
        for i in 0..n {
            for j in 0..n {
                let value = distances[i * n + j];
                if i != j && !(value.is_finite() && value >= 0.0) {
                    return Err(CyclesError::BadDistance { i, j, value });
                }
            }
        }
        let mut edges = Vec::with_capacity(2 * n * k);
        for i in 0..n {
            let mut order: Vec<usize> = (0..n).filter(|&j| j != i).collect();
            order.sort_by(|&a, &b| {
                distances[i * n + a]
                    .total_cmp(&distances[i * n + b])
                    .then(a.cmp(&b))
            });
            for &j in &order[..k] {
                edges.push((i, j));
                edges.push((j, i));
            }
        }
        edges.sort_unstable();
        edges.dedup();
        Self::new(n, edges)
    }

    /// Build the graph the parameters ask for; `eigenvalues[i]` is shape i's spectrum
    /// (ascending), read only for [`GraphKind::KNearest`].
    pub fn from_params(params: &GraphParams, eigenvalues: &[&[f64]]) -> Result<Self, CyclesError> {
        let n = eigenvalues.len();
        match params.kind {
            GraphKind::Complete => Self::complete(n),
            GraphKind::KNearest { k } => {
                let mut d = vec![0.0; n * n];
                for i in 0..n {
                    for j in (i + 1)..n {
                        let v = shape_dna_distance(
                            eigenvalues[i],
                            eigenvalues[j],
                            params.shape_dna_count,
                        )?;
                        d[i * n + j] = v;
                        d[j * n + i] = v;
                    }
                }
                Self::k_nearest(&d, n, k)
            }
        }
    }

    pub fn n(&self) -> usize {
        self.n
    }

    /// Directed edges in storage order.
    pub fn edges(&self) -> &[(usize, usize)] {
        &self.edges
    }

    /// The storage index of the directed edge `i → j`, if present.
    pub fn edge_index(&self, i: usize, j: usize) -> Option<usize> {
        self.index.get(&(i, j)).copied()
    }

    /// Undirected edges `(a, b)` with `a < b`, sorted: the canonical orientation used by the
    /// signed edge–cycle incidence.
    pub fn undirected_edges(&self) -> &[(usize, usize)] {
        &self.undirected
    }

    /// Sorted undirected neighbours of `v`.
    pub fn neighbours(&self, v: usize) -> &[usize] {
        &self.neighbours[v]
    }

    /// `|E_u| − |V| + 1`: the dimension of the cycle space of the undirected graph.
    pub fn cycle_rank(&self) -> usize {
        self.undirected.len() + 1 - self.n
    }
}

/// Shape DNA (Reuter et al. 2006), scale-free: drop the (near-)zero modes, take the next `count`
/// eigenvalues of each shape, divide each sequence by its first entry (removing the global
/// scale, under which eigenvalues scale as 1/area), and return `‖a − b‖ / ((‖a‖ + ‖b‖)/2)`.
/// Isometric shapes give 0 whatever their vertex order; symmetric in its arguments.
pub fn shape_dna_distance(a: &[f64], b: &[f64], count: usize) -> Result<f64, CyclesError> {
    if count == 0 {
        return Err(CyclesError::Parameter {
            name: "graph.shape_dna_count",
            value: count.to_string(),
            expected: "at least 1",
        });
    }
    let seq = |values: &[f64], which: &'static str| -> Result<Vec<f64>, CyclesError> {
        let largest = values.iter().fold(0.0f64, |m, &v| m.max(v.abs()));
        let nonzero: Vec<f64> = values
            .iter()
            .copied()
            .filter(|&v| v > 1e-8 * largest)
            .collect();
        if nonzero.len() < count || !nonzero.iter().all(|v| v.is_finite()) {
            return Err(CyclesError::TooFewEigenvalues {
                which,
                got: nonzero.len(),
                needed: count,
            });
        }
        let first = nonzero[0];
        Ok(nonzero[..count].iter().map(|v| v / first).collect())
    };
    let (x, y) = (seq(a, "the first shape")?, seq(b, "the second shape")?);
    let norm = |v: &[f64]| v.iter().map(|t| t * t).sum::<f64>().sqrt();
    let diff: Vec<f64> = x.iter().zip(&y).map(|(p, q)| p - q).collect();
    Ok(norm(&diff) / (0.5 * (norm(&x) + norm(&y))))
}
