//! Wavefront OBJ through `tobj`, keeping the file's vertex order.
//!
//! Ground truth is given by vertex index, so a loader must not reorder vertices. `tobj`
//! numbers vertices in the order faces first reference them, and splits the file into one
//! model per object, group and material. So before parsing we (1) turn `o`, `g`, `usemtl` and
//! `mtllib` lines into comments, which keeps one model, and (2) prepend one point element
//! `f i` per vertex in file order, which makes first-reference order the file order (and keeps
//! unreferenced vertices). The triangles those points produce are dropped afterwards.
//! `tobj` reports errors without a line number; we then scan the file for the first line of
//! the kind that failed, so the message still names it.

use super::error::ParseError;
use super::off::RawMesh;
use super::text::as_text;
use std::fmt::Write as _;

pub fn parse(bytes: &[u8]) -> Result<RawMesh, ParseError> {
    let text = as_text(bytes, "OBJ")?;
    let n_vertices = text
        .lines()
        .filter(|l| l.trim_start().starts_with("v "))
        .count();
    let mut prepared = String::with_capacity(text.len() + n_vertices * 8);
    for i in 1..=n_vertices {
        let _ = writeln!(prepared, "f {i}");
    }
    let mut polygons = 0;
    for line in text.lines() {
        let head = line.split_whitespace().next().unwrap_or_default();
        match head {
            "o" | "g" | "usemtl" | "mtllib" | "s" => prepared.push('#'),
            "f" => polygons += 1,
            _ => {}
        }
        prepared.push_str(line);
        prepared.push('\n');
    }
    let options = tobj::LoadOptions {
        triangulate: true,
        ignore_lines: true,
        ignore_points: false,
        single_index: false,
    };
    let (models, _) = tobj::load_obj_buf(&mut prepared.as_bytes(), &options, |_| {
        Err(tobj::LoadError::OpenFileFailed)
    })
    .map_err(|e| locate(text, e))?;
    let Some(model) = models.into_iter().next() else {
        return Err(ParseError::whole("no vertices and no faces"));
    };
    let mesh = model.mesh;
    if mesh.positions.len() != 3 * n_vertices {
        return Err(ParseError::whole(format!(
            "expected {n_vertices} vertices from the \"v\" lines, the OBJ parser found {}",
            mesh.positions.len() / 3
        )));
    }
    let vertices = mesh
        .positions
        .chunks_exact(3)
        .map(|p| [p[0], p[1], p[2]])
        .collect::<Vec<_>>();
    if let Some((k, p)) = vertices
        .iter()
        .enumerate()
        .find(|(_, p)| !p.iter().all(|c| c.is_finite()))
    {
        return Err(locate_nth_vertex(
            text,
            k,
            &format!("vertex {k} has a non-finite coordinate {p:?}"),
        ));
    }
    let faces = mesh
        .indices
        .chunks_exact(3)
        .skip(n_vertices)
        .map(|t| [t[0], t[1], t[2]])
        .collect();
    Ok(RawMesh {
        vertices,
        faces,
        polygons,
    })
}

/// Finds the first line that explains a `tobj` error.
fn locate(text: &str, e: tobj::LoadError) -> ParseError {
    use tobj::LoadError as E;
    let n_vertices = text
        .lines()
        .filter(|l| l.trim_start().starts_with("v "))
        .count();
    let lines = || text.lines().enumerate().map(|(i, l)| (i + 1, l.trim()));
    match e {
        E::PositionParseError => {
            for (no, l) in lines().filter(|(_, l)| l.starts_with("v ")) {
                let values: Vec<_> = l.split_whitespace().skip(1).collect();
                if values.len() < 3 || values.iter().any(|v| v.parse::<f64>().is_err()) {
                    return ParseError::line(
                        no,
                        format!("expected a vertex \"v x y z\" with 3 numbers, found {l:?}"),
                    );
                }
            }
            ParseError::whole(format!("a vertex line could not be parsed ({e})"))
        }
        E::FaceParseError | E::FaceVertexOutOfBounds | E::InvalidPolygon => {
            let mut seen = 0usize;
            for (no, l) in lines() {
                if l.starts_with("v ") {
                    seen += 1;
                }
                if !l.starts_with("f ") {
                    continue;
                }
                for c in l.split_whitespace().skip(1) {
                    let index = c.split('/').next().unwrap_or_default();
                    match index.parse::<i64>() {
                        Ok(i) if i > 0 && (i as usize) <= n_vertices => {}
                        Ok(i) if i < 0 && (-i as usize) <= seen => {}
                        Ok(i) => {
                            return ParseError::line(
                                no,
                                format!("face vertex index {i} is out of range (the file has {n_vertices} vertices, OBJ indices 1..={n_vertices} or negative relative ones)"),
                            )
                        }
                        Err(_) => return ParseError::line(no, format!("expected a face vertex index, found {c:?}")),
                    }
                }
            }
            ParseError::whole(format!("a face could not be read ({e})"))
        }
        other => ParseError::whole(format!("not a readable OBJ file: {other}")),
    }
}

fn locate_nth_vertex(text: &str, k: usize, message: &str) -> ParseError {
    text.lines()
        .enumerate()
        .filter(|(_, l)| l.trim_start().starts_with("v "))
        .nth(k)
        .map(|(i, _)| ParseError::line(i + 1, message))
        .unwrap_or_else(|| ParseError::whole(message))
}

/// Writes OBJ (1-based indices).
pub fn write(mesh: &cycomatch_stages::Mesh) -> String {
    let mut s = String::new();
    for p in mesh.vertices() {
        let _ = writeln!(s, "v {} {} {}", p[0], p[1], p[2]);
    }
    for f in mesh.faces() {
        let _ = writeln!(s, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_file_order_across_groups() {
        // The faces reference vertices in reverse order and sit in two groups.
        let src = "mtllib x.mtl\no a\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 5 5 5\nv 1 1 0\ng one\nusemtl m\nf 5/1 3 2\ng two\nf 3 2 1\nf -1 -4 -5\n";
        let m = parse(src.as_bytes()).unwrap();
        assert_eq!(m.vertices.len(), 5);
        assert_eq!(m.vertices[3], [5.0, 5.0, 5.0]);
        assert_eq!(m.faces, vec![[4, 2, 1], [2, 1, 0], [4, 1, 0]]);
    }

    #[test]
    fn quads_are_split() {
        let m = parse(b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n").unwrap();
        assert_eq!(m.faces.len(), 2);
        assert_eq!(m.polygons, 1);
    }
}
