//! ASCII OFF: `OFF` (or COFF/NOFF/CNOFF/NCOFF), then `nv nf [ne ...]`, nv vertex lines (`x y z`
//! and optional extra values such as colours or normals, ignored), nf face lines (`n i1 .. in`
//! and optional colour values, ignored), 0-based indices. Comments (`#`) and blank lines are
//! tolerated anywhere; the counts may stand on the header line. Polygons are split into fans.

use super::error::ParseError;
use super::text::{as_text, content_lines, fan, parse_f64, parse_usize};
use cycomatch_stages::Mesh;
use std::fmt::Write as _;

/// Vertices and triangles as read, before mesh validation (which the caller reports with the path).
pub struct RawMesh {
    pub vertices: Vec<[f64; 3]>,
    pub faces: Vec<[u32; 3]>,
    /// Number of polygons in the file (before triangulation).
    pub polygons: usize,
}

pub fn parse(bytes: &[u8]) -> Result<RawMesh, ParseError> {
    let text = as_text(bytes, "OFF")?;
    let mut lines = content_lines(text);
    let (first_line, header) = lines
        .next()
        .ok_or_else(|| ParseError::whole("empty file: expected an \"OFF\" header"))?;
    let mut tokens = header.split_whitespace();
    let keyword = tokens.next().unwrap_or_default();
    if !matches!(keyword, "OFF" | "COFF" | "NOFF" | "CNOFF" | "NCOFF") {
        return Err(ParseError::line(
            first_line,
            format!("expected the header \"OFF\", found {keyword:?}"),
        ));
    }
    if tokens.clone().next() == Some("BINARY") {
        return Err(ParseError::line(
            first_line,
            "binary OFF is not supported; convert to ASCII OFF or PLY",
        ));
    }
    let mut rest: Vec<&str> = tokens.collect();
    let mut counts_line = first_line;
    if rest.is_empty() {
        let (l, counts) = lines.next().ok_or_else(|| {
            ParseError::line(
                first_line,
                "file ends after the header: expected \"nv nf ne\"",
            )
        })?;
        counts_line = l;
        rest = counts.split_whitespace().collect();
    }
    if rest.len() < 2 {
        return Err(ParseError::line(
            counts_line,
            "expected the counts \"nv nf [ne]\"",
        ));
    }
    let nv = parse_usize(rest[0], counts_line, "the vertex count")?;
    let nf = parse_usize(rest[1], counts_line, "the face count")?;

    // Counts come from the file: cap what is reserved up front so garbage cannot exhaust memory.
    let cap = bytes.len() / 2;
    let mut vertices = Vec::with_capacity(nv.min(cap));
    for k in 0..nv {
        let (l, line) = lines.next().ok_or_else(|| {
            ParseError::whole(format!(
                "truncated: the header promises {nv} vertices, the file ends after {k}"
            ))
        })?;
        let mut t = line.split_whitespace();
        let mut coord = [0.0; 3];
        for (d, name) in ["x", "y", "z"].iter().enumerate() {
            let tok = t.next().ok_or_else(|| {
                ParseError::line(l, format!("vertex {k}: expected 3 coordinates, found {d}"))
            })?;
            coord[d] = parse_f64(tok, l, &format!("vertex {k} coordinate {name}"))?;
        }
        vertices.push(coord);
    }
    let mut faces = Vec::with_capacity(nf.min(cap));
    let mut corners = Vec::new();
    for k in 0..nf {
        let (l, line) = lines.next().ok_or_else(|| {
            ParseError::whole(format!(
                "truncated: the header promises {nf} faces, the file ends after {k}"
            ))
        })?;
        let mut t = line.split_whitespace();
        let n = parse_usize(
            t.next().unwrap_or_default(),
            l,
            &format!("face {k}: the corner count"),
        )?;
        corners.clear();
        for c in 0..n {
            let tok = t.next().ok_or_else(|| {
                ParseError::line(
                    l,
                    format!("face {k}: expected {n} vertex indices, found {c}"),
                )
            })?;
            let i = parse_usize(tok, l, &format!("face {k}: vertex index"))?;
            if i >= nv {
                return Err(ParseError::line(
                    l,
                    format!("face {k}: vertex index {i} is out of range (the file has {nv} vertices, indices 0..{nv})"),
                ));
            }
            corners.push(i as u32);
        }
        fan(&corners, l, &mut faces)?;
    }
    Ok(RawMesh {
        vertices,
        faces,
        polygons: nf,
    })
}

/// Writes ASCII OFF with full `f64` round-trip precision.
pub fn write(mesh: &Mesh) -> String {
    let mut s = String::with_capacity(mesh.n_vertices() * 60 + mesh.n_faces() * 24);
    let _ = writeln!(s, "OFF\n{} {} 0", mesh.n_vertices(), mesh.n_faces());
    for p in mesh.vertices() {
        let _ = writeln!(s, "{} {} {}", p[0], p[1], p[2]);
    }
    for f in mesh.faces() {
        let _ = writeln!(s, "3 {} {} {}", f[0], f[1], f[2]);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn comments_extra_counts_polygons() {
        let src = "# a comment\nOFF\n# another\n4 1 99 7\n0 0 0\n1 0 0 # trailing\n\n1 1 0 0.5 0.5 0.5\n0 1 0\n4 0 1 2 3 255 0 0\n";
        let m = parse(src.as_bytes()).unwrap();
        assert_eq!(m.vertices.len(), 4);
        assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(m.polygons, 1);
    }

    #[test]
    fn counts_on_header_line() {
        let m = parse(b"OFF 3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n").unwrap();
        assert_eq!(m.faces.len(), 1);
    }
}
