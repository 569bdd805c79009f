//! Topology queries and the defect report: what real scanned and remeshed data contains.
//!
//! Nothing here rejects a mesh. The report says what is there (boundaries, non-manifold
//! edges, duplicate faces, several components, ...) so that `inspect` can show it and the
//! stages can be robust to it; `clean` removes what can be removed without changing the surface.

use crate::mesh::Mesh;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Counts of the defects and topological features of a mesh.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TopologyReport {
    pub n_vertices: usize,
    pub n_faces: usize,
    /// Distinct undirected edges.
    pub n_edges: usize,
    /// Edges used by exactly one face.
    pub boundary_edges: usize,
    /// Edges used by three faces or more.
    pub non_manifold_edges: usize,
    /// Vertices whose faces form more than one fan (a "bowtie": two sheets touch at a point).
    pub non_manifold_vertices: usize,
    /// Faces with the same vertex set as an earlier face (either winding).
    pub duplicate_faces: usize,
    /// Faces with a repeated index or zero area.
    pub degenerate_faces: usize,
    /// Vertices no face refers to.
    pub unreferenced_vertices: usize,
    /// Connected components of the face graph (vertices shared), unreferenced vertices excluded.
    pub components: usize,
    /// Interior edges whose two faces traverse it in the same direction (inconsistent winding).
    pub flipped_edges: usize,
    /// Euler characteristic V − E + F over referenced vertices.
    pub euler_characteristic: i64,
}

impl TopologyReport {
    /// Human-readable defects, empty when the mesh is a clean manifold.
    pub fn defects(&self) -> Vec<String> {
        let mut out = Vec::new();
        let mut note = |count: usize, what: &str| {
            if count > 0 {
                out.push(format!("{count} {what}"));
            }
        };
        note(self.duplicate_faces, "duplicate faces");
        note(self.degenerate_faces, "degenerate faces");
        note(self.non_manifold_edges, "non-manifold edges");
        note(self.non_manifold_vertices, "non-manifold vertices");
        note(self.boundary_edges, "boundary edges");
        note(self.flipped_edges, "edges with inconsistent winding");
        note(self.unreferenced_vertices, "unreferenced vertices");
        if self.components > 1 {
            out.push(format!("{} connected components", self.components));
        }
        out
    }
}

/// Undirected edge key with the smaller index first.
pub fn edge_key(a: u32, b: u32) -> (u32, u32) {
    if a < b {
        (a, b)
    } else {
        (b, a)
    }
}

/// Every distinct undirected edge, sorted.
pub fn unique_edges(mesh: &Mesh) -> Vec<(u32, u32)> {
    let mut edges: Vec<(u32, u32)> = mesh
        .faces()
        .iter()
        .flat_map(|f| {
            [
                edge_key(f[0], f[1]),
                edge_key(f[1], f[2]),
                edge_key(f[2], f[0]),
            ]
        })
        .filter(|(a, b)| a != b)
        .collect();
    edges.sort_unstable();
    edges.dedup();
    edges
}

/// A face is degenerate when it repeats an index or has (numerically) zero area.
pub fn is_degenerate(mesh: &Mesh, f: usize, area: f64, area_floor: f64) -> bool {
    let [a, b, c] = mesh.faces()[f];
    a == b || b == c || a == c || area <= area_floor
}

/// Component label of every vertex (unreferenced vertices get their own label each).
pub fn vertex_components(mesh: &Mesh) -> (usize, Vec<u32>) {
    let n = mesh.n_vertices();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn find(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            parent[x as usize] = parent[parent[x as usize] as usize];
            x = parent[x as usize];
        }
        x
    }
    for f in mesh.faces() {
        for (a, b) in [(f[0], f[1]), (f[1], f[2])] {
            let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
            if ra != rb {
                parent[ra.max(rb) as usize] = ra.min(rb);
            }
        }
    }
    let mut label = vec![u32::MAX; n];
    let mut roots: HashMap<u32, u32> = HashMap::new();
    for v in 0..n as u32 {
        let r = find(&mut parent, v);
        let next = roots.len() as u32;
        label[v as usize] = *roots.entry(r).or_insert(next);
    }
    (roots.len(), label)
}

/// Computes the full report.
pub fn report(mesh: &Mesh) -> TopologyReport {
    let n = mesh.n_vertices();
    let areas = mesh.face_areas();
    let area_floor = degenerate_area_floor(mesh, &areas);

    let mut referenced = vec![false; n];
    for f in mesh.faces() {
        for &i in f {
            referenced[i as usize] = true;
        }
    }
    let unreferenced_vertices = referenced.iter().filter(|r| !**r).count();

    let mut seen_faces: HashMap<[u32; 3], usize> = HashMap::new();
    let mut duplicate_faces = 0;
    let mut degenerate_faces = 0;
    // Directed half-edge uses per undirected edge: (forward count, backward count).
    let mut edge_uses: HashMap<(u32, u32), (u32, u32)> = HashMap::new();
    for (fi, f) in mesh.faces().iter().enumerate() {
        if is_degenerate(mesh, fi, areas[fi], area_floor) {
            degenerate_faces += 1;
        }
        let mut sorted = *f;
        sorted.sort_unstable();
        if seen_faces.insert(sorted, fi).is_some() {
            duplicate_faces += 1;
        }
        for (a, b) in [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])] {
            if a == b {
                continue;
            }
            let e = edge_uses.entry(edge_key(a, b)).or_default();
            if a < b {
                e.0 += 1;
            } else {
                e.1 += 1;
            }
        }
    }
    let mut boundary_edges = 0;
    let mut non_manifold_edges = 0;
    let mut flipped_edges = 0;
    for &(fwd, bwd) in edge_uses.values() {
        match fwd + bwd {
            1 => boundary_edges += 1,
            2 if fwd != 1 => flipped_edges += 1,
            2 => {}
            _ => non_manifold_edges += 1,
        }
    }
    let (all_components, _) = vertex_components(mesh);
    let components = all_components - unreferenced_vertices;
    let n_edges = edge_uses.len();
    let euler_characteristic =
        (n - unreferenced_vertices) as i64 - n_edges as i64 + mesh.n_faces() as i64;
    TopologyReport {
        n_vertices: n,
        n_faces: mesh.n_faces(),
        n_edges,
        boundary_edges,
        non_manifold_edges,
        non_manifold_vertices: non_manifold_vertices(mesh),
        duplicate_faces,
        degenerate_faces,
        unreferenced_vertices,
        components,
        flipped_edges,
        euler_characteristic,
    }
}

/// Counts vertices whose incident faces, linked when they share an edge through the vertex,
/// fall into more than one group.
pub fn non_manifold_vertices(mesh: &Mesh) -> usize {
    let n = mesh.n_vertices();
    // Per vertex, the pairs of other corners of each incident face (its "link" edges).
    let mut offsets = vec![0usize; n + 1];
    for f in mesh.faces() {
        for &v in f {
            offsets[v as usize + 1] += 1;
        }
    }
    for i in 0..n {
        offsets[i + 1] += offsets[i];
    }
    let mut link = vec![(0u32, 0u32); offsets[n]];
    let mut fill = offsets.clone();
    for f in mesh.faces() {
        for k in 0..3 {
            let v = f[k] as usize;
            link[fill[v]] = (f[(k + 1) % 3], f[(k + 2) % 3]);
            fill[v] += 1;
        }
    }
    let mut count = 0;
    let mut parent: HashMap<u32, u32> = HashMap::new();
    for v in 0..n {
        let edges = &link[offsets[v]..offsets[v + 1]];
        if edges.is_empty() {
            continue;
        }
        // Union-find over the link's vertices: a manifold fan is one connected path or cycle.
        parent.clear();
        fn find(p: &mut HashMap<u32, u32>, x: u32) -> u32 {
            let mut r = x;
            while let Some(&q) = p.get(&r) {
                if q == r {
                    break;
                }
                r = q;
            }
            p.insert(x, r);
            r
        }
        for &(a, b) in edges {
            parent.entry(a).or_insert(a);
            parent.entry(b).or_insert(b);
            let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
            if ra != rb {
                parent.insert(ra, rb);
            }
        }
        let keys: Vec<u32> = parent.keys().copied().collect();
        let mut roots: Vec<u32> = keys.into_iter().map(|k| find(&mut parent, k)).collect();
        roots.sort_unstable();
        roots.dedup();
        if roots.len() > 1 {
            count += 1;
        }
    }
    count
}

/// Faces below this area count as degenerate: a tiny fraction of the mean face area,
/// so that the test is independent of the mesh's units.
fn degenerate_area_floor(mesh: &Mesh, areas: &[f64]) -> f64 {
    let mean = areas.iter().sum::<f64>() / mesh.n_faces() as f64;
    mean * 1e-12
}

/// The result of `clean`: the cleaned mesh and how its vertices relate to the input's.
#[derive(Debug, Clone)]
pub struct Cleaned {
    pub mesh: Mesh,
    /// For each vertex of the cleaned mesh, its index in the input mesh.
    pub to_original: Vec<u32>,
    /// For each vertex of the input mesh, its index in the cleaned mesh (None when removed).
    pub from_original: Vec<Option<u32>>,
    pub removed_duplicate_faces: usize,
    pub removed_degenerate_faces: usize,
    pub removed_vertices: usize,
}

/// Removes duplicate faces (keeping the first), degenerate faces and unreferenced vertices,
/// keeping the index maps both ways so that ground truth and results can be carried across.
pub fn clean(mesh: &Mesh) -> Result<Cleaned, crate::mesh::MeshError> {
    let areas = mesh.face_areas();
    let floor = degenerate_area_floor(mesh, &areas);
    let mut seen = std::collections::HashSet::new();
    let mut faces = Vec::with_capacity(mesh.n_faces());
    let (mut dup, mut degen) = (0, 0);
    for (fi, f) in mesh.faces().iter().enumerate() {
        if is_degenerate(mesh, fi, areas[fi], floor) {
            degen += 1;
            continue;
        }
        let mut sorted = *f;
        sorted.sort_unstable();
        if !seen.insert(sorted) {
            dup += 1;
            continue;
        }
        faces.push(*f);
    }
    let mut from_original = vec![None; mesh.n_vertices()];
    let mut to_original = Vec::new();
    for f in &faces {
        for &i in f {
            if from_original[i as usize].is_none() {
                from_original[i as usize] = Some(0);
            }
        }
    }
    for (old, slot) in from_original.iter_mut().enumerate() {
        if slot.is_some() {
            *slot = Some(to_original.len() as u32);
            to_original.push(old as u32);
        }
    }
    let vertices = to_original
        .iter()
        .map(|&o| mesh.vertices()[o as usize])
        .collect();
    let faces = faces
        .into_iter()
        .map(|f| f.map(|i| from_original[i as usize].expect("referenced vertex kept")))
        .collect();
    let removed_vertices = mesh.n_vertices() - to_original.len();
    Ok(Cleaned {
        mesh: Mesh::new(vertices, faces)?,
        to_original,
        from_original,
        removed_duplicate_faces: dup,
        removed_degenerate_faces: degen,
        removed_vertices,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::primitives;

    #[test]
    fn closed_sphere_is_clean() {
        let m = primitives::icosphere(2);
        let r = report(&m);
        assert!(r.defects().is_empty(), "{:?}", r.defects());
        assert_eq!(r.euler_characteristic, 2);
        assert_eq!(r.n_edges, 3 * m.n_faces() / 2);
    }

    #[test]
    fn grid_has_a_boundary() {
        let m = primitives::grid(4, 3, 1.0);
        let r = report(&m);
        assert_eq!(r.boundary_edges, 2 * (4 + 3));
        assert_eq!(r.euler_characteristic, 1);
    }

    #[test]
    fn defects_are_counted_and_cleaned() {
        let m = primitives::icosphere(1);
        let (mut v, mut f) = m.clone().into_parts();
        let first = f[0];
        f.push([first[0], first[2], first[1]]); // duplicate, opposite winding
        f.push([0, 0, 1]); // degenerate
        v.push([5.0, 5.0, 5.0]); // unreferenced
        let bad = Mesh::new(v, f).unwrap();
        let r = report(&bad);
        assert_eq!(r.duplicate_faces, 1);
        assert_eq!(r.degenerate_faces, 1);
        assert_eq!(r.unreferenced_vertices, 1);
        assert_eq!(r.non_manifold_edges, 3);
        assert_eq!(r.components, 1);
        let c = clean(&bad).unwrap();
        assert_eq!(c.mesh, m);
        assert_eq!(c.removed_vertices, 1);
        assert_eq!(c.from_original[m.n_vertices()], None);
        assert!(report(&c.mesh).defects().is_empty());
    }

    #[test]
    fn two_components() {
        let a = primitives::icosphere(1);
        let n = a.n_vertices() as u32;
        let (mut v, mut f) = a.clone().into_parts();
        let (v2, f2) = a.into_parts();
        v.extend(v2.iter().map(|p| [p[0] + 3.0, p[1], p[2]]));
        f.extend(f2.iter().map(|t| t.map(|i| i + n)));
        let r = report(&Mesh::new(v.clone(), f.clone()).unwrap());
        assert_eq!(r.components, 2);
        assert_eq!(r.euler_characteristic, 4);
        assert_eq!(r.non_manifold_vertices, 0);
        // Glue the two spheres at one point: a bowtie vertex.
        let (a, b) = (f[0][0], f[f.len() - 1][0]);
        let f: Vec<[u32; 3]> = f
            .into_iter()
            .map(|t| t.map(|i| if i == b { a } else { i }))
            .collect();
        let r = report(&Mesh::new(v, f).unwrap());
        assert_eq!(r.non_manifold_vertices, 1);
        assert_eq!(r.components, 1);
        assert_eq!(r.euler_characteristic, 3, "two spheres sharing one vertex");
    }
}
