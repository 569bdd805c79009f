//! Ground-truth and map files. Everything is 0-based in memory.
//!
//! * `.vts`: one 1-based vertex index per line; line k of `A.vts` and of `B.vts` name the same
//!   template point, so the ground truth is defined on that subset (indices may repeat).
//! * map files: one target index per source vertex, one per line, with an explicit index base.
//!   cycomatch writes them 0-based with a `# ` header naming the direction and the base.

use super::error::ParseError;
use super::text::{as_text, content_lines, parse_usize};
use std::fmt::Write as _;

/// Reads a `.vts` file: returns 0-based indices. `n_vertices`, when given, is checked.
pub fn parse_vts(bytes: &[u8], n_vertices: Option<usize>) -> Result<Vec<u32>, ParseError> {
    let text = as_text(bytes, ".vts")?;
    let mut out = Vec::new();
    for (l, line) in content_lines(text) {
        let mut t = line.split_whitespace();
        let tok = t.next().unwrap_or_default();
        if t.next().is_some() {
            return Err(ParseError::line(
                l,
                format!("expected one index per line, found {line:?}"),
            ));
        }
        let i = parse_usize(tok, l, "a 1-based vertex index")?;
        if i == 0 {
            return Err(ParseError::line(
                l,
                "index 0 in a .vts file: .vts indices are 1-based",
            ));
        }
        if let Some(n) = n_vertices {
            if i > n {
                return Err(ParseError::line(
                    l,
                    format!(
                        "index {i} is out of range for a mesh with {n} vertices (1-based: 1..={n})"
                    ),
                ));
            }
        }
        out.push((i - 1) as u32);
    }
    if out.is_empty() {
        return Err(ParseError::whole(
            "empty .vts file: expected one 1-based index per line",
        ));
    }
    Ok(out)
}

/// Index base of a map file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IndexBase {
    Zero,
    One,
}

impl std::str::FromStr for IndexBase {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "0" => Ok(IndexBase::Zero),
            "1" => Ok(IndexBase::One),
            _ => Err(format!("index base must be 0 or 1, not {s:?}")),
        }
    }
}

/// Reads a point map: line k is the target vertex of source vertex k. Checks the length
/// against the source's vertex count and the indices against the target's, when given.
pub fn parse_map(
    bytes: &[u8],
    base: IndexBase,
    n_source: Option<usize>,
    n_target: Option<usize>,
) -> Result<Vec<u32>, ParseError> {
    let text = as_text(bytes, "map")?;
    let offset = match base {
        IndexBase::Zero => 0,
        IndexBase::One => 1,
    };
    let mut out = Vec::new();
    for (l, line) in content_lines(text) {
        let i = parse_usize(line, l, "a target vertex index")?;
        if i < offset {
            return Err(ParseError::line(l, "index 0 in a 1-based map file"));
        }
        let i = i - offset;
        if let Some(n) = n_target {
            if i >= n {
                return Err(ParseError::line(
                    l,
                    format!(
                        "target index {} is out of range: the target has {n} vertices",
                        i + offset
                    ),
                ));
            }
        }
        out.push(i as u32);
    }
    if let Some(n) = n_source {
        if out.len() != n {
            return Err(ParseError::whole(format!(
                "the map has {} entries, but the source mesh has {n} vertices (one line per source vertex expected)",
                out.len()
            )));
        }
    }
    Ok(out)
}

/// Writes a point map 0-based, with a header comment naming the direction.
pub fn write_map(map: &[u32], source: &str, target: &str) -> String {
    let mut s = String::with_capacity(map.len() * 6 + 100);
    let _ = writeln!(
        s,
        "# cycomatch point map {source} -> {target}: line k (after comments) is the 0-based vertex of {target} matched to vertex k of {source}"
    );
    for &t in map {
        let _ = writeln!(s, "{t}");
    }
    s
}

/// File name of a map with its direction, e.g. `tr_reg_000-to-tr_reg_001.map.txt`.
pub fn map_file_name(source: &str, target: &str) -> String {
    format!("{source}-to-{target}.map.txt")
}

/// The ground-truth map source → target on the template subset given by two `.vts` files:
/// pairs (source vertex, target vertex).
pub fn vts_pairs(source_vts: &[u32], target_vts: &[u32]) -> Result<Vec<(u32, u32)>, String> {
    if source_vts.len() != target_vts.len() {
        return Err(format!(
            "the two .vts files have different lengths ({} and {}): they must list the same template points",
            source_vts.len(),
            target_vts.len()
        ));
    }
    Ok(source_vts
        .iter()
        .copied()
        .zip(target_vts.iter().copied())
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vts_is_one_based() {
        assert_eq!(parse_vts(b"1\n3\n3\n", Some(3)).unwrap(), vec![0, 2, 2]);
        assert!(parse_vts(b"0\n", None)
            .unwrap_err()
            .message
            .contains("1-based"));
        assert!(parse_vts(b"4\n", Some(3))
            .unwrap_err()
            .message
            .contains("out of range"));
    }

    #[test]
    fn map_round_trip() {
        let map = vec![2, 0, 1];
        let text = write_map(&map, "a", "b");
        assert_eq!(
            parse_map(text.as_bytes(), IndexBase::Zero, Some(3), Some(3)).unwrap(),
            map
        );
        assert_eq!(
            parse_map(b"3\n1\n2\n", IndexBase::One, Some(3), Some(3)).unwrap(),
            map
        );
        assert!(parse_map(b"1\n", IndexBase::Zero, Some(3), None)
            .unwrap_err()
            .message
            .contains("3 vertices"));
    }
}
