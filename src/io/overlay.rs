//! Shaded renders of triangle meshes through a pinhole camera (OpenCV convention: x right,
//! y down, z forward), drawn over a background image: a CPU z-buffer rasteriser for pictures
//! and overlays (not for optimisation — that is `render/` on the GPU).

use crate::error::{Error, Result};

/// Pinhole intrinsics in pixels.
#[derive(Clone, Copy, Debug)]
pub struct Intrinsics {
    /// Focal length along x, pixels.
    pub fx: f32,
    /// Focal length along y, pixels.
    pub fy: f32,
    /// Principal point x, pixels.
    pub cx: f32,
    /// Principal point y, pixels.
    pub cy: f32,
}

/// One mesh to draw: camera-frame vertices [V × 3] (metres, z > 0 in front), faces, colour.
pub struct MeshDraw<'a> {
    /// Camera-frame vertices [V × 3], metres.
    pub vertices: &'a [f32],
    /// Triangles (vertex ids).
    pub faces: &'a [[u32; 3]],
    /// Flat colour, RGB8.
    pub rgb: [u8; 3],
}

/// Draws the meshes over `image` (RGB8), flat-shaded by the angle to the viewing ray, nearest
/// surface wins. `opacity` in [0, 1] blends the shaded surface over the background.
pub fn draw_meshes(
    image: &mut image::RgbImage,
    k: &Intrinsics,
    meshes: &[MeshDraw],
    opacity: f32,
) -> Result<()> {
    let (w, h) = image.dimensions();
    let mut depth = vec![f32::INFINITY; (w * h) as usize];
    let mut colour: Vec<Option<[f32; 3]>> = vec![None; (w * h) as usize];
    for m in meshes {
        let nv = m.vertices.len() / 3;
        for (i, f) in m.faces.iter().enumerate() {
            if f.iter().any(|&v| v as usize >= nv) {
                return Err(Error::Invalid(format!(
                    "mesh face {i} {f:?} refers past its {nv} vertices"
                )));
            }
            let p = |v: u32| {
                let o = v as usize * 3;
                [m.vertices[o], m.vertices[o + 1], m.vertices[o + 2]]
            };
            let (a, b, c) = (p(f[0]), p(f[1]), p(f[2]));
            if a[2] <= 1e-4 || b[2] <= 1e-4 || c[2] <= 1e-4 {
                continue;
            }
            let n = cross(sub(b, a), sub(c, a));
            let nl = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            if nl == 0.0 {
                continue;
            }
            let centre = [
                (a[0] + b[0] + c[0]) / 3.0,
                (a[1] + b[1] + c[1]) / 3.0,
                (a[2] + b[2] + c[2]) / 3.0,
            ];
            let cl = (centre[0] * centre[0] + centre[1] * centre[1] + centre[2] * centre[2]).sqrt();
            // Two-sided Lambert against a headlight at the camera.
            let shade = 0.25
                + 0.75
                    * ((n[0] * centre[0] + n[1] * centre[1] + n[2] * centre[2]) / (nl * cl)).abs();
            let rgb = [
                m.rgb[0] as f32 * shade,
                m.rgb[1] as f32 * shade,
                m.rgb[2] as f32 * shade,
            ];
            let proj = |q: [f32; 3]| [k.fx * q[0] / q[2] + k.cx, k.fy * q[1] / q[2] + k.cy, q[2]];
            let (pa, pb, pc) = (proj(a), proj(b), proj(c));
            let area = edge(pa, pb, pc);
            if area.abs() < 1e-12 {
                continue;
            }
            let x0 = pa[0].min(pb[0]).min(pc[0]).floor().max(0.0) as u32;
            let x1 = (pa[0].max(pb[0]).max(pc[0]).ceil() as i64).min(w as i64 - 1);
            let y0 = pa[1].min(pb[1]).min(pc[1]).floor().max(0.0) as u32;
            let y1 = (pa[1].max(pb[1]).max(pc[1]).ceil() as i64).min(h as i64 - 1);
            if x1 < 0 || y1 < 0 {
                continue;
            }
            for y in y0..=y1 as u32 {
                for x in x0..=x1 as u32 {
                    let q = [x as f32 + 0.5, y as f32 + 0.5, 0.0];
                    let (w0, w1, w2) = (
                        edge(pb, pc, q) / area,
                        edge(pc, pa, q) / area,
                        edge(pa, pb, q) / area,
                    );
                    if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                        continue;
                    }
                    // Perspective-correct depth: interpolate 1/z.
                    let z = 1.0 / (w0 / pa[2] + w1 / pb[2] + w2 / pc[2]);
                    let idx = (y * w + x) as usize;
                    if z < depth[idx] {
                        depth[idx] = z;
                        colour[idx] = Some(rgb);
                    }
                }
            }
        }
    }
    for (idx, c) in colour.iter().enumerate() {
        if let Some(c) = c {
            let px = image.get_pixel_mut(idx as u32 % w, idx as u32 / w);
            for (dst, &src) in px.0.iter_mut().zip(c) {
                *dst = (*dst as f32 * (1.0 - opacity) + src.min(255.0) * opacity).round() as u8;
            }
        }
    }
    Ok(())
}

/// Saves an RGB image as PNG.
pub fn save_png(image: &image::RgbImage, path: impl AsRef<std::path::Path>) -> Result<()> {
    let path = path.as_ref();
    image
        .save(path)
        .map_err(|e| Error::format(path.display().to_string(), format!("writing PNG: {e}")))
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn edge(a: [f32; 3], b: [f32; 3], p: [f32; 3]) -> f32 {
    (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_triangle_in_front_covers_its_projection_and_nothing_else() {
        let mut img = image::RgbImage::new(40, 30);
        let k = Intrinsics {
            fx: 40.0,
            fy: 40.0,
            cx: 20.0,
            cy: 15.0,
        };
        // Triangle at z = 1 spanning x in [-0.25, 0.25] → pixels 10..30.
        let v = [-0.25, -0.2, 1.0, 0.25, -0.2, 1.0, 0.0, 0.2, 1.0];
        draw_meshes(
            &mut img,
            &k,
            &[MeshDraw {
                vertices: &v,
                faces: &[[0, 1, 2]],
                rgb: [200, 100, 50],
            }],
            1.0,
        )
        .unwrap();
        assert_ne!(img.get_pixel(20, 15).0, [0, 0, 0]);
        assert_eq!(img.get_pixel(2, 2).0, [0, 0, 0]);
        assert_eq!(img.get_pixel(35, 15).0, [0, 0, 0]);
        // Behind the camera: nothing drawn.
        let mut img2 = image::RgbImage::new(40, 30);
        let back: Vec<f32> = v
            .iter()
            .enumerate()
            .map(|(i, &x)| if i % 3 == 2 { -1.0 } else { x })
            .collect();
        draw_meshes(
            &mut img2,
            &k,
            &[MeshDraw {
                vertices: &back,
                faces: &[[0, 1, 2]],
                rgb: [200, 100, 50],
            }],
            1.0,
        )
        .unwrap();
        assert!(img2.pixels().all(|p| p.0 == [0, 0, 0]));
    }
}
