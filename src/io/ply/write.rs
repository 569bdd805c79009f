//! Writing PLY: binary with optional vertex colours (the export's colour-transfer meshes), and ASCII.

use cycomatch_stages::Mesh;
use std::fmt::Write as _;

/// Binary little-endian PLY with optional per-vertex RGB colours (what viewers such as
/// MeshLab and Blender show directly).
pub fn write(mesh: &Mesh, colours: Option<&[[u8; 3]]>) -> Vec<u8> {
    let mut h = String::new();
    let _ = writeln!(
        h,
        "ply\nformat binary_little_endian 1.0\ncomment written by cycomatch"
    );
    let _ = writeln!(
        h,
        "element vertex {}\nproperty double x\nproperty double y\nproperty double z",
        mesh.n_vertices()
    );
    if colours.is_some() {
        let _ = writeln!(
            h,
            "property uchar red\nproperty uchar green\nproperty uchar blue"
        );
    }
    let _ = writeln!(
        h,
        "element face {}\nproperty list uchar int vertex_indices\nend_header",
        mesh.n_faces()
    );
    let mut out = h.into_bytes();
    for (i, p) in mesh.vertices().iter().enumerate() {
        for c in p {
            out.extend_from_slice(&c.to_le_bytes());
        }
        if let Some(col) = colours {
            out.extend_from_slice(&col[i]);
        }
    }
    for f in mesh.faces() {
        out.push(3);
        for &i in f {
            out.extend_from_slice(&(i as i32).to_le_bytes());
        }
    }
    out
}

/// ASCII PLY (for people who want to read the file).
pub fn write_ascii(mesh: &Mesh) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "ply\nformat ascii 1.0\nelement vertex {}\nproperty double x\nproperty double y\nproperty double z", mesh.n_vertices());
    let _ = writeln!(
        s,
        "element face {}\nproperty list uchar int vertex_indices\nend_header",
        mesh.n_faces()
    );
    for p in mesh.vertices() {
        let _ = writeln!(s, "{} {} {}", p[0], p[1], p[2]);
    }
    for f in mesh.faces() {
        let _ = writeln!(s, "3 {} {} {}", f[0], f[1], f[2]);
    }
    s
}
