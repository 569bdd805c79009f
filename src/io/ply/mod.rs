//! PLY: ASCII, binary little-endian and binary big-endian. The `vertex` element's `x y z`
//! and the `face` element's `vertex_indices` (or `vertex_index`) list are read; every other
//! element and property is parsed and ignored. Errors give the line (ASCII header and body)
//! or the byte offset (binary body).

use super::error::ParseError;
use super::off::RawMesh;
use super::text::fan;

mod write;
pub use write::{write, write_ascii};

#[derive(Debug, Clone, Copy, PartialEq)]
enum Format {
    Ascii,
    BinaryLittle,
    BinaryBig,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Option<Scalar> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn is_integer(self) -> bool {
        !matches!(self, Scalar::F32 | Scalar::F64)
    }
}

#[derive(Debug, Clone)]
enum Property {
    Scalar {
        name: String,
        ty: Scalar,
    },
    List {
        name: String,
        count: Scalar,
        item: Scalar,
    },
}

impl Property {
    fn name(&self) -> &str {
        match self {
            Property::Scalar { name, .. } | Property::List { name, .. } => name,
        }
    }
}

#[derive(Debug, Clone)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

struct Header {
    format: Format,
    elements: Vec<Element>,
    /// Byte offset of the body.
    body: usize,
    /// Number of lines in the header (the ASCII body starts on the next line).
    lines: usize,
}

fn parse_header(bytes: &[u8]) -> Result<Header, ParseError> {
    if bytes.is_empty() {
        return Err(ParseError::whole("empty file: expected a \"ply\" header"));
    }
    let mut pos = 0;
    let mut line_no = 0;
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .ok_or_else(|| {
                ParseError::line(
                    line_no + 1,
                    "the header never ends: expected an \"end_header\" line",
                )
            })?;
        line_no += 1;
        let raw = &bytes[pos..pos + end];
        pos += end + 1;
        let line = std::str::from_utf8(raw)
            .map_err(|_| ParseError::line(line_no, "the header is not text (invalid UTF-8)"))?
            .trim_end_matches('\r');
        let mut t = line.split_whitespace();
        let keyword = t.next().unwrap_or_default();
        if line_no == 1 {
            if line.trim() != "ply" {
                return Err(ParseError::line(
                    1,
                    format!(
                        "expected the magic line \"ply\", found {:?}",
                        truncate(line)
                    ),
                ));
            }
            continue;
        }
        match keyword {
            "format" => {
                let f = match t.next() {
                    Some("ascii") => Format::Ascii,
                    Some("binary_little_endian") => Format::BinaryLittle,
                    Some("binary_big_endian") => Format::BinaryBig,
                    other => {
                        return Err(ParseError::line(
                            line_no,
                            format!("unknown format {other:?}: expected ascii, binary_little_endian or binary_big_endian"),
                        ))
                    }
                };
                format = Some(f);
            }
            "comment" | "obj_info" | "" => {}
            "element" => {
                let name = t
                    .next()
                    .ok_or_else(|| ParseError::line(line_no, "element without a name"))?;
                let count = t
                    .next()
                    .and_then(|c| c.parse::<usize>().ok())
                    .ok_or_else(|| {
                        ParseError::line(
                            line_no,
                            format!("element {name}: expected a non-negative count"),
                        )
                    })?;
                elements.push(Element {
                    name: name.to_string(),
                    count,
                    properties: Vec::new(),
                });
            }
            "property" => {
                let element = elements
                    .last_mut()
                    .ok_or_else(|| ParseError::line(line_no, "property before any element"))?;
                let ty = t.next().unwrap_or_default();
                let bad_type = |ty: &str| {
                    ParseError::line(line_no, format!("unknown property type {ty:?} (expected char, uchar, short, ushort, int, uint, float, double or their intN/floatN names)"))
                };
                let prop = if ty == "list" {
                    let count = t.next().unwrap_or_default();
                    let count = Scalar::parse(count).ok_or_else(|| bad_type(count))?;
                    let item = t.next().unwrap_or_default();
                    let item = Scalar::parse(item).ok_or_else(|| bad_type(item))?;
                    if !count.is_integer() {
                        return Err(ParseError::line(
                            line_no,
                            "a list count must have an integer type",
                        ));
                    }
                    let name = t
                        .next()
                        .ok_or_else(|| ParseError::line(line_no, "list property without a name"))?;
                    Property::List {
                        name: name.to_string(),
                        count,
                        item,
                    }
                } else {
                    let ty = Scalar::parse(ty).ok_or_else(|| bad_type(ty))?;
                    let name = t
                        .next()
                        .ok_or_else(|| ParseError::line(line_no, "property without a name"))?;
                    Property::Scalar {
                        name: name.to_string(),
                        ty,
                    }
                };
                element.properties.push(prop);
            }
            "end_header" => break,
            other => {
                return Err(ParseError::line(
                    line_no,
                    format!("unexpected header keyword {:?}", truncate(other)),
                ))
            }
        }
    }
    let format =
        format.ok_or_else(|| ParseError::line(line_no, "the header has no \"format\" line"))?;
    Ok(Header {
        format,
        elements,
        body: pos,
        lines: line_no,
    })
}

fn truncate(s: &str) -> String {
    s.chars().take(40).collect()
}

/// Where the mesh's data sits in an element's properties.
struct Layout {
    vertex: usize,
    xyz: [usize; 3],
    face: Option<(usize, usize)>,
}

fn layout(header: &Header) -> Result<Layout, ParseError> {
    let find_el = |name: &str| header.elements.iter().position(|e| e.name == name);
    let vertex = find_el("vertex")
        .ok_or_else(|| ParseError::whole("no \"vertex\" element in the header"))?;
    let props = &header.elements[vertex].properties;
    let mut xyz = [0; 3];
    for (d, axis) in ["x", "y", "z"].iter().enumerate() {
        xyz[d] = props
            .iter()
            .position(|p| p.name() == *axis && matches!(p, Property::Scalar { .. }))
            .ok_or_else(|| {
                ParseError::whole(format!(
                    "the vertex element has no scalar property {axis:?}"
                ))
            })?;
    }
    let face = match find_el("face") {
        None => None,
        Some(f) => {
            let p = header.elements[f]
                .properties
                .iter()
                .position(|p| matches!(p, Property::List { name, .. } if name == "vertex_indices" || name == "vertex_index"))
                .ok_or_else(|| ParseError::whole("the face element has no \"vertex_indices\" list"))?;
            Some((f, p))
        }
    };
    Ok(Layout { vertex, xyz, face })
}

pub fn parse(bytes: &[u8]) -> Result<RawMesh, ParseError> {
    let header = parse_header(bytes)?;
    let layout = layout(&header)?;
    let mut sink = Sink::new(&header, &layout, bytes.len());
    match header.format {
        Format::Ascii => read_ascii(&header, &bytes[header.body..], &mut sink)?,
        Format::BinaryLittle => read_binary::<true>(&header, bytes, &mut sink)?,
        Format::BinaryBig => read_binary::<false>(&header, bytes, &mut sink)?,
    }
    let nv = sink.vertices.len();
    Ok(RawMesh {
        vertices: sink.vertices,
        faces: sink.faces,
        polygons: sink.polygons,
    })
    .and_then(|m| {
        check_indices(&m, nv)?;
        Ok(m)
    })
}

fn check_indices(m: &RawMesh, nv: usize) -> Result<(), ParseError> {
    for (k, f) in m.faces.iter().enumerate() {
        if let Some(&i) = f.iter().find(|&&i| i as usize >= nv) {
            return Err(ParseError::whole(format!(
                "triangle {k}: vertex index {i} is out of range (the file has {nv} vertices, indices 0..{nv})"
            )));
        }
    }
    Ok(())
}

/// Collects vertices and faces as the elements stream past.
struct Sink {
    vertices: Vec<[f64; 3]>,
    faces: Vec<[u32; 3]>,
    polygons: usize,
    corners: Vec<u32>,
}

impl Sink {
    fn new(header: &Header, layout: &Layout, file_len: usize) -> Self {
        let nv = header.elements[layout.vertex].count;
        Sink {
            vertices: Vec::with_capacity(nv.min(file_len / 3)),
            faces: Vec::new(),
            polygons: 0,
            corners: Vec::new(),
        }
    }
}

fn read_ascii(header: &Header, body: &[u8], sink: &mut Sink) -> Result<(), ParseError> {
    let text = std::str::from_utf8(body).map_err(|e| {
        ParseError::byte(
            (header.body + e.valid_up_to()) as u64,
            "ASCII PLY body is not text (invalid UTF-8)",
        )
    })?;
    let layout = layout(header)?;
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + header.lines + 1, l))
        .filter(|(_, l)| !l.trim().is_empty());
    for (ei, el) in header.elements.iter().enumerate() {
        for k in 0..el.count {
            let (l, line) = lines.next().ok_or_else(|| {
                ParseError::whole(format!(
                    "truncated: element {} promises {} entries, the file ends after {k}",
                    el.name, el.count
                ))
            })?;
            let mut t = line.split_whitespace();
            let mut xyz = [0.0; 3];
            for (pi, p) in el.properties.iter().enumerate() {
                let mut next = |what: &str| -> Result<f64, ParseError> {
                    let tok = t.next().ok_or_else(|| {
                        ParseError::line(
                            l,
                            format!(
                                "{} {k}: expected a value for {what}, the line ends",
                                el.name
                            ),
                        )
                    })?;
                    let v: f64 = tok.parse().map_err(|_| {
                        ParseError::line(
                            l,
                            format!(
                                "{} {k}: expected a number for {what}, found {tok:?}",
                                el.name
                            ),
                        )
                    })?;
                    if !v.is_finite() {
                        return Err(ParseError::line(
                            l,
                            format!("{} {k}: {what} is not finite ({tok:?})", el.name),
                        ));
                    }
                    Ok(v)
                };
                match p {
                    Property::Scalar { name, .. } => {
                        let v = next(name)?;
                        if ei == layout.vertex {
                            if let Some(d) = layout.xyz.iter().position(|&x| x == pi) {
                                xyz[d] = v;
                            }
                        }
                    }
                    Property::List { name, .. } => {
                        let n = next(&format!("the length of {name}"))?;
                        let n = as_count(n).ok_or_else(|| {
                            ParseError::line(l, format!("{} {k}: bad list length {n}", el.name))
                        })?;
                        let is_face = layout.face == Some((ei, pi));
                        sink.corners.clear();
                        for _ in 0..n {
                            let v = next(name)?;
                            if is_face {
                                let i = as_index(v).ok_or_else(|| {
                                    ParseError::line(l, format!("face {k}: vertex index {v} is not a non-negative integer"))
                                })?;
                                sink.corners.push(i);
                            }
                        }
                        if is_face {
                            sink.polygons += 1;
                            fan(&sink.corners, l, &mut sink.faces)?;
                        }
                    }
                }
            }
            if ei == layout.vertex {
                sink.vertices.push(xyz);
            }
        }
    }
    Ok(())
}

fn as_count(v: f64) -> Option<usize> {
    (v >= 0.0 && v.fract() == 0.0 && v < 1e9).then_some(v as usize)
}

fn as_index(v: f64) -> Option<u32> {
    (v >= 0.0 && v.fract() == 0.0 && v < u32::MAX as f64).then_some(v as u32)
}

struct Cursor<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl Cursor<'_> {
    fn take<const LE: bool>(
        &mut self,
        ty: Scalar,
        what: &dyn Fn() -> String,
    ) -> Result<f64, ParseError> {
        let n = ty.size();
        let b = self.bytes.get(self.pos..self.pos + n).ok_or_else(|| {
            ParseError::byte(
                self.pos as u64,
                format!("truncated: the file ends while reading {}", what()),
            )
        })?;
        self.pos += n;
        macro_rules! num {
            ($t:ty) => {{
                let arr = b.try_into().expect("slice of the type's size");
                (if LE {
                    <$t>::from_le_bytes(arr)
                } else {
                    <$t>::from_be_bytes(arr)
                }) as f64
            }};
        }
        Ok(match ty {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => num!(i16),
            Scalar::U16 => num!(u16),
            Scalar::I32 => num!(i32),
            Scalar::U32 => num!(u32),
            Scalar::F32 => num!(f32),
            Scalar::F64 => num!(f64),
        })
    }
}

fn read_binary<const LE: bool>(
    header: &Header,
    bytes: &[u8],
    sink: &mut Sink,
) -> Result<(), ParseError> {
    let layout = layout(header)?;
    let mut c = Cursor {
        bytes,
        pos: header.body,
    };
    for (ei, el) in header.elements.iter().enumerate() {
        for k in 0..el.count {
            let mut xyz = [0.0; 3];
            for (pi, p) in el.properties.iter().enumerate() {
                match p {
                    Property::Scalar { name, ty } => {
                        let at = c.pos as u64;
                        let v =
                            c.take::<LE>(*ty, &|| format!("{} {k} property {name}", el.name))?;
                        if ei == layout.vertex {
                            if let Some(d) = layout.xyz.iter().position(|&x| x == pi) {
                                if !v.is_finite() {
                                    return Err(ParseError::byte(
                                        at,
                                        format!("vertex {k}: coordinate {name} is not finite"),
                                    ));
                                }
                                xyz[d] = v;
                            }
                        }
                    }
                    Property::List { name, count, item } => {
                        let at = c.pos as u64;
                        let n = c.take::<LE>(*count, &|| {
                            format!("{} {k}: the length of {name}", el.name)
                        })?;
                        let n = as_count(n).ok_or_else(|| {
                            ParseError::byte(at, format!("{} {k}: bad list length {n}", el.name))
                        })?;
                        let is_face = layout.face == Some((ei, pi));
                        sink.corners.clear();
                        for _ in 0..n {
                            let at = c.pos as u64;
                            let v = c.take::<LE>(*item, &|| {
                                format!("{} {k}: an entry of {name}", el.name)
                            })?;
                            if is_face {
                                let i = as_index(v).ok_or_else(|| {
                                    ParseError::byte(at, format!("face {k}: vertex index {v} is not a non-negative integer"))
                                })?;
                                sink.corners.push(i);
                            }
                        }
                        if is_face {
                            sink.polygons += 1;
                            fan(&sink.corners, 0, &mut sink.faces).map_err(|e| {
                                ParseError::byte(at, format!("face {k}: {}", e.message))
                            })?;
                        }
                    }
                }
            }
            if ei == layout.vertex {
                sink.vertices.push(xyz);
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn big_endian_with_extra_elements() {
        let mut b = b"ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty float y\nproperty float x\nproperty float z\nproperty uchar q\nelement edge 1\nproperty int a\nelement face 1\nproperty list uchar uint vertex_index\nend_header\n".to_vec();
        for v in [[0f32, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 2.0]] {
            for c in v {
                b.extend_from_slice(&c.to_be_bytes());
            }
            b.push(7);
        }
        b.extend_from_slice(&5i32.to_be_bytes());
        b.push(3);
        for i in [0u32, 1, 2] {
            b.extend_from_slice(&i.to_be_bytes());
        }
        let m = parse(&b).unwrap();
        assert_eq!(
            m.vertices,
            vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 2.0]]
        );
        assert_eq!(m.faces, vec![[0, 1, 2]]);
    }
}
