//! User templates from Wavefront OBJ (e.g. the dataset's scaled canonical meshes), through
//! `tobj`, after a line-by-line check that names the first malformed line.
//!
//! Objects or groups whose name contains `handle` become the handle region (scaled apart from
//! the body); everything else is body. User meshes are one part (no articulation). Only
//! geometry is read: `mtllib` lines are ignored (no material file is ever opened).

use super::pool::Template;
use super::template::{Category, Mesh, Region, PART_BOTTOM};
use crate::error::{Error, Result};

/// Largest coordinate (absolute value, metres) an OBJ vertex may have: anything larger is a
/// unit mistake or a corrupt file, and would make sizes downstream infinite.
pub const MAX_COORDINATE_M: f32 = 1e4;

/// Loads an OBJ file as a template of `category`; mesh problems (open or non-manifold edges,
/// inverted orientation) are in [`Template::warnings`], not errors.
pub fn load_obj(path: impl AsRef<std::path::Path>, category: Category) -> Result<Template> {
    let path = path.as_ref();
    let text = crate::io::read_text(path, crate::io::MAX_MESH_FILE_BYTES)?;
    check_obj_text(&path.display().to_string(), &text)?;
    // Positions only, indexed by position: texture and normal seams must not split vertices,
    // or a watertight mesh would read as open.
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: false,
        ignore_points: true,
        ignore_lines: true,
    };
    // From memory, with a material loader that loads nothing: `mtllib` names a file that is
    // never opened (it could be anything, e.g. /dev/zero).
    let no_materials =
        |_: &std::path::Path| -> tobj::MTLLoadResult { Ok((Vec::new(), Default::default())) };
    let (models, _) = tobj::load_obj_buf(&mut text.as_bytes(), &opts, no_materials)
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

/// Checks the lines `tobj` reads. A vertex (`v`) needs three finite numbers of at most
/// [`MAX_COORDINATE_M`] in magnitude, optionally a weight `w` (then the coordinates are
/// divided by it, and the quotients are checked) or an `r g b` colour; texture coordinates
/// (`vt`) two numbers, normals (`vn`) three. A face (`f`, and `l` with three or more vertices,
/// which `tobj` reads as a face) needs vertex references `v`, `v/vt`, `v//vn` or `v/vt/vn`:
/// integers (1-based, or negative = relative) inside the vertices, texture coordinates and
/// normals defined so far. Errors name the source and the line number.
pub fn check_obj_text(source: &str, text: &str) -> Result<()> {
    // Counts of v, vt and vn lines so far.
    let mut counts = [0i64; 3];
    for (n, line) in text.lines().enumerate() {
        let line_no = n + 1;
        let mut it = line.split_whitespace();
        let bad = |msg: String| {
            let shown: String = line.trim().chars().take(120).collect();
            Error::format(source, format!("line {line_no}: {msg}: `{shown}`"))
        };
        let number = |x: &str| -> Result<f32> {
            match x.parse::<f32>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => Err(bad(format!("`{x}` is not a finite number"))),
            }
        };
        match it.next() {
            Some("v") => {
                let xs: Vec<&str> = it.collect();
                if !matches!(xs.len(), 3 | 4 | 6) {
                    return Err(bad(format!(
                        "a vertex needs 3 coordinates (optionally a weight w, or a colour r g b), found {} numbers",
                        xs.len()
                    )));
                }
                let mut xyz = [0f32; 3];
                for (slot, x) in xyz.iter_mut().zip(&xs) {
                    *slot = number(x)?;
                }
                if xs.len() == 4 {
                    let w = number(xs[3])?;
                    if w == 0.0 {
                        return Err(bad("the vertex weight w is 0".into()));
                    }
                    xyz = xyz.map(|c| c / w);
                }
                if let Some(c) = xyz
                    .iter()
                    .find(|c| !c.is_finite() || c.abs() > MAX_COORDINATE_M)
                {
                    return Err(bad(format!(
                        "coordinate {c} is implausible (over {MAX_COORDINATE_M} m, or not finite after the weight)"
                    )));
                }
                counts[0] += 1;
            }
            Some(kw @ ("vt" | "vn")) => {
                let need = if kw == "vt" { 2 } else { 3 };
                let xs: Vec<&str> = it.take(need).collect();
                if xs.len() < need || xs.iter().any(|x| x.parse::<f32>().is_err()) {
                    return Err(bad(format!("`{kw}` needs {need} numbers")));
                }
                counts[if kw == "vt" { 1 } else { 2 }] += 1;
            }
            Some(kw @ ("f" | "l")) => {
                let refs: Vec<&str> = it.collect();
                let min = if kw == "f" { 3 } else { 2 };
                if refs.len() < min {
                    return Err(bad(format!(
                        "`{kw}` needs at least {min} vertices, found {}",
                        refs.len()
                    )));
                }
                for r in refs {
                    let parts: Vec<&str> = r.split('/').collect();
                    if parts.len() > 3 {
                        return Err(bad(format!("`{r}` is not a vertex reference")));
                    }
                    for (k, part) in parts.iter().enumerate() {
                        if part.is_empty() && k > 0 {
                            continue; // `v//vn`, `v/vt/`
                        }
                        let what = ["vertex", "texture coordinate", "normal"][k];
                        let i: i64 = part
                            .parse()
                            .map_err(|_| bad(format!("`{r}` is not a {what} index")))?;
                        let defined = counts[k];
                        let resolved = if i < 0 { defined + i + 1 } else { i };
                        if i == 0 || resolved < 1 || resolved > defined {
                            return Err(bad(format!(
                                "{what} index {i} is outside the {defined} {what}s defined so far"
                            )));
                        }
                    }
                }
            }
            _ => {}
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str, text: &str) -> std::path::PathBuf {
        let p = std::env::temp_dir().join(format!("hopgpu-load-{}-{name}", std::process::id()));
        std::fs::write(&p, text).unwrap();
        p
    }

    const TETRA: &str =
        "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";

    #[test]
    fn mtllib_is_never_opened() {
        // tobj's own loader opens the material file, and /dev/zero is read until memory runs
        // out; a material file that exists is not read either.
        #[cfg(unix)]
        {
            let p = temp(
                "devzero.obj",
                &format!("mtllib /dev/zero\nusemtl x\n{TETRA}"),
            );
            let start = std::time::Instant::now();
            let t = load_obj(&p, Category::Mug).unwrap();
            assert_eq!(t.mesh.faces.len(), 4);
            assert!(start.elapsed().as_secs_f64() < 5.0);
            let _ = std::fs::remove_file(p);
        }
        let mtl = temp("real.mtl", "newmtl x\nKd 1 0 0\n");
        let p = temp(
            "withmtl.obj",
            &format!("mtllib {}\nusemtl x\n{TETRA}", mtl.display()),
        );
        assert_eq!(load_obj(&p, Category::Mug).unwrap().mesh.vertices.len(), 4);
        let _ = std::fs::remove_file(p);
        let _ = std::fs::remove_file(mtl);
    }

    #[test]
    fn implausible_coordinates_are_errors_naming_file_and_line() {
        for (bad, line) in [
            ("v 3.4e38 0 0", 2),
            ("v 0 1e30 0", 2),
            ("v 0 0 -10001", 2),
            ("v 1 1 1 1e-38", 2),
            ("v 1 1 1 0", 2),
            ("v 1 2 3 4 5", 2),
            ("v 1e39 0 0", 2),
        ] {
            let text = format!("v 0 0 0\n{bad}\nv 0 1 0\nf 1 2 3\n");
            let e = check_obj_text("big.obj", &text).unwrap_err().to_string();
            assert!(
                e.contains("big.obj") && e.contains(&format!("line {line}")),
                "{bad}: {e}"
            );
            let p = temp("big.obj", &text);
            let e = load_obj(&p, Category::Mug).unwrap_err().to_string();
            assert!(e.contains("big.obj") && e.contains("line 2"), "{bad}: {e}");
            let _ = std::fs::remove_file(p);
        }
        // A weight that brings large numbers back into range is fine; colours are ignored.
        check_obj_text("ok.obj", "v 2e4 0 0 10\nv 1 2 3 0.5 0.5 0.5\n").unwrap();
    }

    #[test]
    fn texture_and_normal_references_are_checked() {
        let head = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\n";
        for (face, want) in [
            ("f 1/2 2/1 3/1", "texture coordinate index 2"),
            ("f 1/-2 2/1 3/1", "texture coordinate index -2"),
            ("f 1/0 2/1 3/1", "texture coordinate index 0"),
            ("f 1//3 2//1 3//1", "normal index 3"),
            ("f 1/1/1/1 2 3", "not a vertex reference"),
            ("f /1 2 3", "not a vertex index"),
            ("l 1 5", "vertex index 5"),
            ("l 1", "at least 2"),
        ] {
            let e = check_obj_text("t.obj", &format!("{head}{face}\n"))
                .unwrap_err()
                .to_string();
            assert!(e.contains(want) && e.contains("line 6"), "{face}: {e}");
        }
        check_obj_text(
            "t.obj",
            &format!("{head}f 1/1/1 2//1 3/1\nf -1/-1/-1 -2 -3\n"),
        )
        .unwrap();
    }
}
