//! PLY meshes, ASCII and binary (little- or big-endian), as trimesh, Open3D, MeshLab and
//! WiLoR's `{side}_hand_posed_mesh.ply` write them: the `vertex` element's `x`, `y`, `z` (any
//! numeric type) and the `face` element's vertex-index list (`vertex_indices` or
//! `vertex_index`, any integer types). Other properties and elements are skipped; polygons are
//! split into triangle fans. Every count is checked against what the file can hold before
//! anything is allocated, and errors name the file and the element, property or line.

use std::path::Path;

use crate::error::{Error, Result};

/// A triangle mesh from a PLY file.
#[derive(Clone, Debug, PartialEq)]
pub struct PlyMesh {
    /// Vertex positions (the file's units, usually metres).
    pub vertices: Vec<[f32; 3]>,
    /// Triangles as vertex indices (polygons split into fans), in the file's winding.
    pub faces: Vec<[u32; 3]>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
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
    fn parse(t: &str) -> Option<Scalar> {
        Some(match t {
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
}

#[derive(Clone, Debug)]
enum Property {
    Scalar(String, Scalar),
    /// name, count type, item type
    List(String, Scalar, Scalar),
}

#[derive(Clone, Debug)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Format {
    Ascii,
    Little,
    Big,
}

/// Largest polygon read (vertices); larger lists are an error, not a fan of thousands.
const MAX_POLYGON: usize = 64;

/// Reads a PLY file.
pub fn load(path: impl AsRef<Path>) -> Result<PlyMesh> {
    let path = path.as_ref();
    let bytes = super::read_file(path, super::MAX_MESH_FILE_BYTES)?;
    parse(&path.display().to_string(), &bytes)
}

/// Parses PLY bytes; `source` names them in errors.
pub fn parse(source: &str, bytes: &[u8]) -> Result<PlyMesh> {
    let bad = |m: String| Error::format(source, format!("PLY: {m}"));
    let end = find(bytes, b"end_header")
        .ok_or_else(|| bad("no `end_header` line (not a PLY file?)".into()))?;
    let header =
        std::str::from_utf8(&bytes[..end]).map_err(|_| bad("the header is not text".into()))?;
    let mut body = end + b"end_header".len();
    // The header ends with a newline (\n or \r\n).
    if bytes.get(body) == Some(&b'\r') {
        body += 1;
    }
    if bytes.get(body) == Some(&b'\n') {
        body += 1;
    }
    let mut lines = header.lines();
    if lines.next().map(str::trim) != Some("ply") {
        return Err(bad("the first line is not `ply`".into()));
    }
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    for (n, line) in lines.enumerate() {
        let t: Vec<&str> = line.split_whitespace().collect();
        let at = |what: &str| bad(format!("header line {}: {what}: `{line}`", n + 2));
        match t.first().copied() {
            None | Some("comment") | Some("obj_info") => {}
            Some("format") => {
                format = Some(match t.get(1).copied() {
                    Some("ascii") => Format::Ascii,
                    Some("binary_little_endian") => Format::Little,
                    Some("binary_big_endian") => Format::Big,
                    _ => return Err(at("unknown format")),
                })
            }
            Some("element") => {
                let (Some(name), Some(count)) = (t.get(1), t.get(2)) else {
                    return Err(at("an element needs a name and a count"));
                };
                let count: usize = count.parse().map_err(|_| at("bad element count"))?;
                // Every element takes at least one byte in the body (two in ASCII).
                if count > bytes.len() {
                    return Err(at("more elements than the file has bytes"));
                }
                elements.push(Element {
                    name: name.to_string(),
                    count,
                    properties: Vec::new(),
                });
            }
            Some("property") => {
                let e = elements
                    .last_mut()
                    .ok_or_else(|| at("a property before any element"))?;
                let p = if t.get(1) == Some(&"list") {
                    match (t.get(2), t.get(3), t.get(4)) {
                        (Some(c), Some(i), Some(name)) => Property::List(
                            name.to_string(),
                            Scalar::parse(c).ok_or_else(|| at("unknown list count type"))?,
                            Scalar::parse(i).ok_or_else(|| at("unknown list item type"))?,
                        ),
                        _ => return Err(at("a list property needs two types and a name")),
                    }
                } else {
                    match (t.get(1), t.get(2)) {
                        (Some(ty), Some(name)) => Property::Scalar(
                            name.to_string(),
                            Scalar::parse(ty).ok_or_else(|| at("unknown property type"))?,
                        ),
                        _ => return Err(at("a property needs a type and a name")),
                    }
                };
                e.properties.push(p);
            }
            Some(_) => return Err(at("unknown header keyword")),
        }
    }
    let format = format.ok_or_else(|| bad("no `format` line".into()))?;
    let mut r = Reader {
        bytes,
        pos: body,
        format,
        source,
    };
    let mut mesh = PlyMesh {
        vertices: Vec::new(),
        faces: Vec::new(),
    };
    let mut saw_vertex = false;
    for e in &elements {
        match e.name.as_str() {
            "vertex" => {
                saw_vertex = true;
                let find = |k: &str| {
                    e.properties
                        .iter()
                        .position(|p| matches!(p, Property::Scalar(n, _) if n == k))
                };
                let (Some(x), Some(y), Some(z)) = (find("x"), find("y"), find("z")) else {
                    return Err(bad("element `vertex` lacks one of x, y, z".into()));
                };
                mesh.vertices.reserve(e.count.min(bytes.len()));
                for i in 0..e.count {
                    let mut v = [0f64; 3];
                    for (k, p) in e.properties.iter().enumerate() {
                        let value = r.property(p, &e.name, i)?;
                        for (slot, want) in [(0, x), (1, y), (2, z)] {
                            if k == want {
                                v[slot] = value.first().copied().unwrap_or(0.0);
                            }
                        }
                    }
                    if !v.iter().all(|c| c.is_finite() && c.abs() <= 1e4) {
                        return Err(bad(format!(
                            "vertex {i} at {v:?} is not finite or more than 1e4 from the origin"
                        )));
                    }
                    mesh.vertices.push(v.map(|c| c as f32));
                }
            }
            "face" => {
                if !saw_vertex {
                    return Err(bad("element `face` comes before `vertex`".into()));
                }
                let idx = e.properties.iter().position(|p| {
                    matches!(p, Property::List(n, _, _) if n == "vertex_indices" || n == "vertex_index")
                });
                let Some(idx) = idx else {
                    return Err(bad("element `face` has no `vertex_indices` list".into()));
                };
                let nv = mesh.vertices.len();
                for i in 0..e.count {
                    for (k, p) in e.properties.iter().enumerate() {
                        let values = r.property(p, &e.name, i)?;
                        if k != idx {
                            continue;
                        }
                        if values.len() < 3 {
                            return Err(bad(format!("face {i} has {} vertices", values.len())));
                        }
                        let mut ids = Vec::with_capacity(values.len());
                        for &v in &values {
                            if !(v >= 0.0 && v.fract() == 0.0 && (v as usize) < nv) {
                                return Err(bad(format!(
                                    "face {i} refers to vertex {v}, outside 0..{nv}"
                                )));
                            }
                            ids.push(v as u32);
                        }
                        for j in 1..ids.len() - 1 {
                            mesh.faces.push([ids[0], ids[j], ids[j + 1]]);
                        }
                    }
                }
            }
            _ => {
                for i in 0..e.count {
                    for p in &e.properties {
                        r.property(p, &e.name, i)?;
                    }
                }
            }
        }
    }
    if !saw_vertex {
        return Err(bad("no `vertex` element".into()));
    }
    Ok(mesh)
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
    format: Format,
    source: &'a str,
}

impl Reader<'_> {
    fn err(&self, element: &str, i: usize, what: &str) -> Error {
        Error::format(
            self.source,
            format!("PLY: {element} {i}: {what} (at byte {})", self.pos),
        )
    }

    /// The values of one property of element `i` (one for a scalar, the items of a list).
    fn property(&mut self, p: &Property, element: &str, i: usize) -> Result<Vec<f64>> {
        match p {
            Property::Scalar(_, t) => Ok(vec![self.scalar(*t, element, i)?]),
            Property::List(_, ct, it) => {
                let n = self.scalar(*ct, element, i)?;
                if !(n >= 0.0 && n.fract() == 0.0 && n as usize <= MAX_POLYGON) {
                    return Err(self.err(
                        element,
                        i,
                        &format!("a list of {n} items (at most {MAX_POLYGON})"),
                    ));
                }
                (0..n as usize)
                    .map(|_| self.scalar(*it, element, i))
                    .collect()
            }
        }
    }

    fn scalar(&mut self, t: Scalar, element: &str, i: usize) -> Result<f64> {
        if self.format == Format::Ascii {
            let rest = &self.bytes[self.pos.min(self.bytes.len())..];
            let start = rest
                .iter()
                .position(|b| !b.is_ascii_whitespace())
                .ok_or_else(|| self.err(element, i, "the file ends early"))?;
            let len = rest[start..]
                .iter()
                .position(|b| b.is_ascii_whitespace())
                .unwrap_or(rest.len() - start);
            let word = String::from_utf8_lossy(&rest[start..start + len]).into_owned();
            self.pos += start + len;
            return word
                .parse::<f64>()
                .map_err(|_| self.err(element, i, &format!("`{word}` is not a number")));
        }
        let n = t.size();
        let s = self
            .bytes
            .get(self.pos..self.pos + n)
            .ok_or_else(|| self.err(element, i, "the file ends early"))?;
        self.pos += n;
        let mut b = [0u8; 8];
        b[..n].copy_from_slice(s);
        if self.format == Format::Big {
            b[..n].reverse();
        }
        Ok(match t {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F64 => f64::from_le_bytes(b),
        })
    }
}
