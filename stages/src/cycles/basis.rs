//! The cycle-consistency basis of Guibas, Huang & Liang (NeurIPS 2019), docs/algorithm.md §12.
//!
//! On the undirected graph: a BFS tree from every root (neighbours visited in ascending order,
//! so the trees are deterministic); every non-tree edge `(a, b)` closes one cycle with the tree
//! path between `a` and `b`. The cycles of one root form a basis of the cycle space
//! (`|E| − |V| + 1` of them, each holding exactly one non-tree edge). `C_sup` is the union over
//! all roots, deduplicated; `C_min` the cycles of the root of smallest BFS depth (ties: the
//! smallest index). On a complete graph every candidate is a triangle.
//!
//! Departure from the reference code: it closes each cycle through the *root* (path a → root →
//! b), which on non-complete graphs repeats the edges between the paths' meeting point and the
//! root (a back-and-forth the signed incidence cancels, but a map product does not). Here the
//! tree path goes through the lowest common ancestor, so every cycle is simple.

use super::graph::ShapeGraph;
use super::CyclesError;
use std::collections::HashMap;

/// A cycle as a vertex sequence `(v0, v1, …, v_{m−1})`, closed implicitly by `v_{m−1} → v0`.
/// In `CycleBasis` cycles are canonical: rotated so the smallest vertex is first, and with the
/// second vertex smaller than the last.
pub type Cycle = Vec<usize>;

/// Serialisable: the `cycle_basis` stage stores it for the `cycle_weights` stage.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CycleBasis {
    /// Number of vertices of the graph.
    pub vertices: usize,
    /// `C_sup`: distinct canonical cycles, in order of first appearance over roots 0, 1, ….
    pub sup: Vec<Cycle>,
    /// `C_min`: indices into `sup` of the minimum-depth root's cycles.
    pub min: Vec<usize>,
    /// That root, and its BFS depth (largest distance from it).
    pub root: usize,
    pub depth: usize,
}

/// The rotation/reflection of `cycle` that starts at its smallest vertex and goes towards the
/// smaller of that vertex's two cycle neighbours.
pub fn canonical(cycle: &[usize]) -> Cycle {
    let m = cycle.len();
    let start = (0..m).min_by_key(|&t| cycle[t]).unwrap_or(0);
    let forward: Cycle = (0..m).map(|t| cycle[(start + t) % m]).collect();
    if m >= 3 && forward[m - 1] < forward[1] {
        let mut backward = vec![forward[0]];
        backward.extend(forward[1..].iter().rev());
        backward
    } else {
        forward
    }
}

/// BFS parents (`usize::MAX` at the root), depths, and the tree's depth.
fn bfs(graph: &ShapeGraph, root: usize) -> (Vec<usize>, Vec<usize>, usize) {
    let n = graph.n();
    let mut parent = vec![usize::MAX; n];
    let mut depth = vec![usize::MAX; n];
    depth[root] = 0;
    let mut queue = std::collections::VecDeque::from([root]);
    let mut deepest = 0;
    while let Some(v) = queue.pop_front() {
        for &w in graph.neighbours(v) {
            if depth[w] == usize::MAX {
                depth[w] = depth[v] + 1;
                deepest = deepest.max(depth[w]);
                parent[w] = v;
                queue.push_back(w);
            }
        }
    }
    (parent, depth, deepest)
}

/// The cycles closed by the non-tree edges of the BFS tree from `root`, in undirected-edge order.
fn tree_cycles(graph: &ShapeGraph, parent: &[usize], depth: &[usize]) -> Vec<Cycle> {
    let mut out = Vec::with_capacity(graph.cycle_rank());
    for &(a, b) in graph.undirected_edges() {
        if parent[a] == b || parent[b] == a {
            continue;
        }
        // Walk both ends up to their lowest common ancestor.
        let (mut x, mut y) = (a, b);
        let mut up_a = vec![a];
        let mut up_b = vec![b];
        while depth[x] > depth[y] {
            x = parent[x];
            up_a.push(x);
        }
        while depth[y] > depth[x] {
            y = parent[y];
            up_b.push(y);
        }
        while x != y {
            x = parent[x];
            y = parent[y];
            up_a.push(x);
            up_b.push(y);
        }
        // a → … → lca → … → b, closed by b → a.
        up_b.pop();
        let mut cycle = up_a;
        cycle.extend(up_b.into_iter().rev());
        out.push(cycle);
    }
    out
}

/// `C_sup` and `C_min` of a (connected, as [`ShapeGraph`] guarantees) graph.
pub fn cycle_basis(graph: &ShapeGraph) -> CycleBasis {
    let n = graph.n();
    let mut sup: Vec<Cycle> = Vec::new();
    let mut seen: HashMap<Cycle, usize> = HashMap::new();
    let mut per_root: Vec<Vec<usize>> = Vec::with_capacity(n);
    let mut depths = Vec::with_capacity(n);
    for root in 0..n {
        let (parent, depth, deepest) = bfs(graph, root);
        depths.push(deepest);
        let mut ids = Vec::new();
        for cycle in tree_cycles(graph, &parent, &depth) {
            let c = canonical(&cycle);
            let id = *seen.entry(c.clone()).or_insert_with(|| {
                sup.push(c);
                sup.len() - 1
            });
            ids.push(id);
        }
        per_root.push(ids);
    }
    let root = (0..n).min_by_key(|&r| (depths[r], r)).unwrap_or(0);
    CycleBasis {
        vertices: n,
        min: per_root[root].clone(),
        depth: depths[root],
        root,
        sup,
    }
}

/// A cycle in one direction along the directed graph, with its weight in Eq. 12.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WeightedCycle {
    /// `(v0, …, v_{m−1})`: the product is `C_{v0 v1} C_{v1 v2} ⋯ C_{v_{m−1} v0}`.
    pub vertices: Vec<usize>,
    /// Storage indices of those directed edges, in product order.
    pub edges: Vec<usize>,
    pub weight: f64,
}

/// The directed edge indices of `cycle` traversed forwards, if all exist.
pub fn directed_edges(graph: &ShapeGraph, cycle: &[usize]) -> Option<Vec<usize>> {
    let m = cycle.len();
    (0..m)
        .map(|t| graph.edge_index(cycle[t], cycle[(t + 1) % m]))
        .collect()
}

/// Orient undirected cycles along the directed graph. Each cycle is used in every direction
/// whose edges all exist, each direction with the cycle's full weight: on the complete directed
/// graph the maps `C_ij` and `C_ji` are separate unknowns, and each orientation constrains a
/// disjoint set of them, so both get the weight the cycle earned in Eq. 9. A missing
/// orientation is skipped; a cycle with neither is an error.
pub fn orient(
    graph: &ShapeGraph,
    cycles: &[Cycle],
    weights: &[f64],
) -> Result<Vec<WeightedCycle>, CyclesError> {
    if cycles.len() != weights.len() {
        return Err(CyclesError::Length {
            what: "cycle weights",
            expected: cycles.len(),
            got: weights.len(),
        });
    }
    let mut out = Vec::with_capacity(2 * cycles.len());
    for (cycle, &weight) in cycles.iter().zip(weights) {
        let forward = cycle.clone();
        let mut backward = vec![cycle[0]];
        backward.extend(cycle[1..].iter().rev());
        let mut any = false;
        for vertices in [forward, backward] {
            if let Some(edges) = directed_edges(graph, &vertices) {
                any = true;
                out.push(WeightedCycle {
                    vertices,
                    edges,
                    weight,
                });
            }
        }
        if !any {
            return Err(CyclesError::NoOrientation {
                cycle: cycle.clone(),
            });
        }
    }
    Ok(out)
}
