//! User templates from Wavefront OBJ (e.g. the dataset's scaled canonical meshes), through
//! `tobj`, after a line-by-line check that names the first malformed line.
//!
//! Objects or groups whose name contains `handle` become the handle region (scaled apart from
//! the body); everything else is body. User meshes are one part (no articulation).

use super::pool::Template;
use super::template::{Category, Mesh, Region, PART_BOTTOM};
use crate::error::{Error, Result};

/// Loads an OBJ file as a template of `category`; mesh problems (open or non-manifold edges,
/// inverted orientation) are in [`Template::warnings`], not errors.
pub fn load_obj(path: impl AsRef<std::path::Path>, category: Category) -> Result<Template> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    check_obj_text(&path.display().to_string(), &text)?;
    // Positions only, indexed by position: texture and normal seams must not split vertices,
    // or a watertight mesh would read as open.
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: false,
        ignore_points: true,
        ignore_lines: true,
    };
    let (models, _) = tobj::load_obj(path, &opts)
        .map_err(|e| Error::format(path.display().to_string(), format!("OBJ: {e}")))?;
    let mut mesh = Mesh {
        vertices: Vec::new(),
        faces: Vec::new(),
        regions: Vec::new(),
        parts: Vec::new(),
    };
    for m in &models {
        let base = mesh.vertices.len() as u32;
        let region = if m.name.to_lowercase().contains("handle") {
            Region::Handle
        } else {
            Region::Body
        };
        for p in m.mesh.positions.chunks_exact(3) {
            mesh.vertices.push([p[0], p[1], p[2]]);
            mesh.regions.push(region);
            mesh.parts.push(PART_BOTTOM);
        }
        for f in m.mesh.indices.chunks_exact(3) {
            mesh.faces.push([base + f[0], base + f[1], base + f[2]]);
        }
    }
    if mesh.faces.is_empty() {
        return Err(Error::format(
            path.display().to_string(),
            "OBJ has no faces",
        ));
    }
    Template::from_mesh(category, path.display().to_string(), mesh, None)
}

/// Checks `v` and `f` lines: a vertex needs three finite numbers; a face needs at least three
/// vertex references that are integers (1-based, or negative = relative) inside the vertices
/// defined so far. Errors name the source and the line number.
pub fn check_obj_text(source: &str, text: &str) -> Result<()> {
    let mut verts = 0i64;
    for (n, line) in text.lines().enumerate() {
        let line_no = n + 1;
        let mut it = line.split_whitespace();
        let bad = |msg: String| {
            Error::format(source, format!("line {line_no}: {msg}: `{}`", line.trim()))
        };
        match it.next() {
            Some("v") => {
                let xs: Vec<&str> = it.collect();
                if xs.len() < 3 {
                    return Err(bad(format!(
                        "a vertex needs 3 coordinates, found {}",
                        xs.len()
                    )));
                }
                for x in &xs[..3] {
                    match x.parse::<f32>() {
                        Ok(v) if v.is_finite() => {}
                        _ => return Err(bad(format!("`{x}` is not a finite number"))),
                    }
                }
                verts += 1;
            }
            Some("f") => {
                let refs: Vec<&str> = it.collect();
                if refs.len() < 3 {
                    return Err(bad(format!(
                        "a face needs at least 3 vertices, found {}",
                        refs.len()
                    )));
                }
                for r in refs {
                    let idx = r.split('/').next().unwrap_or("");
                    let i: i64 = idx
                        .parse()
                        .map_err(|_| bad(format!("`{r}` is not a vertex index")))?;
                    let resolved = if i < 0 { verts + i + 1 } else { i };
                    if i == 0 || resolved < 1 || resolved > verts {
                        return Err(bad(format!(
                            "vertex index {i} is outside the {verts} vertices defined so far"
                        )));
                    }
                }
            }
            _ => {}
        }
    }
    Ok(())
}
