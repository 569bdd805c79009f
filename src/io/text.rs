//! Shared helpers of the line-oriented text parsers (OFF, ASCII PLY, ground-truth files).

use super::error::ParseError;

/// The bytes as UTF-8 text, or an error at the first invalid byte (binary garbage fed to a
/// text parser must say so, not fail later with a confusing message).
pub fn as_text<'a>(bytes: &'a [u8], what: &str) -> Result<&'a str, ParseError> {
    std::str::from_utf8(bytes).map_err(|e| {
        ParseError::byte(
            e.valid_up_to() as u64,
            format!(
                "not a text {what} file: invalid UTF-8 byte at offset {}",
                e.valid_up_to()
            ),
        )
    })
}

/// Content lines with their 1-based numbers: comments (`#` to end of line) stripped, blank lines skipped.
pub fn content_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines().enumerate().filter_map(|(i, line)| {
        let line = match line.find('#') {
            Some(c) => &line[..c],
            None => line,
        };
        let line = line.trim();
        (!line.is_empty()).then_some((i + 1, line))
    })
}

pub fn parse_f64(token: &str, line: usize, what: &str) -> Result<f64, ParseError> {
    let v: f64 = token.parse().map_err(|_| {
        ParseError::line(line, format!("expected {what} (a number), found {token:?}"))
    })?;
    if !v.is_finite() {
        return Err(ParseError::line(
            line,
            format!("{what} is not finite: {token:?}"),
        ));
    }
    Ok(v)
}

pub fn parse_usize(token: &str, line: usize, what: &str) -> Result<usize, ParseError> {
    token.parse().map_err(|_| {
        ParseError::line(
            line,
            format!("expected {what} (a non-negative integer), found {token:?}"),
        )
    })
}

/// Splits a polygon into a triangle fan; polygons with fewer than three corners are errors.
pub fn fan(corners: &[u32], line: usize, out: &mut Vec<[u32; 3]>) -> Result<(), ParseError> {
    if corners.len() < 3 {
        return Err(ParseError::line(
            line,
            format!("a face needs at least 3 vertices, found {}", corners.len()),
        ));
    }
    for w in 1..corners.len() - 1 {
        out.push([corners[0], corners[w], corners[w + 1]]);
    }
    Ok(())
}
