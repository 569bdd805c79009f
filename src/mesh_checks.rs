//! One warning per shape whose mesh the stages accept but cannot treat as one closed-or-open
//! manifold surface: several connected components, non-manifold edges or vertices, inconsistent
//! winding. `run` and `match` print them before they compute (and list them in `--json`), so a
//! poor result is not the first sign; `cycomatch inspect` gives the full defect report and
//! `cycomatch clean` removes what can be removed. Boundaries are no defect (partial scans have
//! them), nor are duplicate or degenerate faces, which every stage skips.

use crate::engine::ShapeInput;
use crate::stages::topology;
use crate::stages::Mesh;
use rayon::prelude::*;

/// The warning for one mesh, or None when it is one manifold component.
pub fn mesh_warning(name: &str, mesh: &Mesh) -> Option<String> {
    let t = topology::report(mesh);
    let mut what = Vec::new();
    if t.components > 1 {
        what.push(format!(
            "{} connected components (no map crosses between them: a ground-truth point whose \
             image lies in another component has an infinite geodesic error, printed inf, null \
             in JSON)",
            t.components
        ));
    }
    if t.non_manifold_edges > 0 {
        what.push(format!("{} non-manifold edges", t.non_manifold_edges));
    }
    if t.non_manifold_vertices > 0 {
        what.push(format!("{} non-manifold vertices", t.non_manifold_vertices));
    }
    if t.flipped_edges > 0 {
        what.push(format!(
            "{} edges with inconsistent winding (the orientation term of the descriptor fit \
             reads the winding)",
            t.flipped_edges
        ));
    }
    (!what.is_empty()).then(|| {
        format!(
            "shape {name:?}: {}; see `cycomatch inspect`, `cycomatch clean`",
            what.join(", ")
        )
    })
}

/// The warnings of all `shapes`, in their order.
pub fn shape_warnings(shapes: &[&ShapeInput]) -> Vec<String> {
    shapes
        .par_iter()
        .map(|s| mesh_warning(&s.name, &s.mesh))
        .collect::<Vec<_>>()
        .into_iter()
        .flatten()
        .collect()
}

/// Prints each warning on stderr.
pub fn print_warnings(warnings: &[String]) {
    for w in warnings {
        eprintln!("warning: {w}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stages::primitives::icosphere;

    #[test]
    fn one_closed_surface_has_no_warning() {
        assert_eq!(mesh_warning("ball", &icosphere(2)), None);
    }

    #[test]
    fn two_components_are_named() {
        let a = icosphere(1);
        let n = a.n_vertices() as u32;
        let mut v = a.vertices().to_vec();
        v.extend(a.vertices().iter().map(|&[x, y, z]| [x + 3.0, y, z]));
        let mut f = a.faces().to_vec();
        f.extend(a.faces().iter().map(|&[p, q, r]| [p + n, q + n, r + n]));
        let two = Mesh::new(v, f).unwrap();
        let w = mesh_warning("pair", &two).expect("a warning");
        assert!(
            w.contains("\"pair\"") && w.contains("2 connected components"),
            "{w}"
        );
    }

    #[test]
    fn an_edge_of_three_faces_is_non_manifold() {
        let v = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, -1.0, 0.0],
            [0.0, 0.0, 1.0],
        ];
        let f = vec![[0, 1, 2], [1, 0, 3], [0, 1, 4]];
        let w = mesh_warning("fin", &Mesh::new(v, f).unwrap()).expect("a warning");
        assert!(w.contains("non-manifold edges"), "{w}");
    }
}
