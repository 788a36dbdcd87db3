//! Wavefront OBJ output (positions and triangles, 1-based indices).

use std::io::Write;

use crate::error::{Error, Result};

/// Writes `vertices` [V × 3] (metres) and `faces` as an OBJ file; a comment line first.
pub fn write_obj(
    path: impl AsRef<std::path::Path>,
    comment: &str,
    vertices: &[f32],
    faces: &[[u32; 3]],
) -> Result<()> {
    let path = path.as_ref();
    let nv = vertices.len() / 3;
    if vertices.len() % 3 != 0 {
        return Err(Error::shape(
            format!("vertices for {}", path.display()),
            "[V, 3]",
            format!("{} values", vertices.len()),
        ));
    }
    if let Some((i, f)) = faces
        .iter()
        .enumerate()
        .find(|(_, f)| f.iter().any(|&v| v as usize >= nv))
    {
        return Err(Error::Invalid(format!(
            "{}: face {i} {f:?} refers past the {nv} vertices",
            path.display()
        )));
    }
    let mut s = String::with_capacity(vertices.len() * 12 + faces.len() * 16);
    for line in comment.lines() {
        s.push_str(&format!("# {line}\n"));
    }
    for v in vertices.chunks_exact(3) {
        s.push_str(&format!("v {} {} {}\n", v[0], v[1], v[2]));
    }
    for f in faces {
        s.push_str(&format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1));
    }
    let mut file = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
    file.write_all(s.as_bytes()).map_err(|e| Error::io(path, e))
}
