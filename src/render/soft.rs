//! The soft silhouette with PyTorch3D's `MeshRasterizer` + `SoftSilhouetteShader` semantics, for
//! meshes in OpenCV camera coordinates (x right, y down, z forward) seen by a pinhole camera.
//!
//! Units: the rasteriser works in image pixels, pixel (row i, column j) sampled at its centre
//! (j + ½, i + ½). PyTorch3D states σ and the blur radius in *squared NDC units*, where the
//! shorter image side spans [−1, 1]; one pixel is `2 / min(H, W)` NDC units, so squared NDC
//! distances are squared pixel distances times `(2 / min(H, W))²`. This module keeps
//! PyTorch3D's parameters (`sigma_ndc2`, `blur_radius_ndc`) and applies that scale.
//! EC-fit uses σ = γ = 1e-4, blur = ln(1/1e-4 − 1)·σ, 100 faces per pixel.
//!
//! Per pixel: the faces whose projected triangle contains the pixel, or whose squared distance
//! to it is at most the blur radius, sorted by depth (perspective-correct barycentrics, clipped
//! to the triangle, as PyTorch3D does when blur > 0) and cut to the nearest `faces_per_pixel`;
//! d_k = squared distance to the face's nearest edge, negative inside; p_k = sigmoid(−d_k/σ);
//! coverage α = 1 − Π_k (1 − p_k).

use crate::error::{Error, Result};

/// Camera and soft-rasteriser settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SoftSettings {
    /// Image width W in pixels.
    pub width: usize,
    /// Image height H in pixels.
    pub height: usize,
    /// Focal length along x, pixels.
    pub fx: f32,
    /// Focal length along y, pixels.
    pub fy: f32,
    /// Principal point x, pixels.
    pub cx: f32,
    /// Principal point y, pixels.
    pub cy: f32,
    /// σ in squared NDC units.
    pub sigma_ndc2: f32,
    /// Blur radius in squared NDC units (PyTorch3D compares it with squared distances).
    pub blur_radius_ndc: f32,
    /// Nearest faces blended per pixel (PyTorch3D's `faces_per_pixel`).
    pub faces_per_pixel: usize,
    /// The shorter side, in pixels, of the image whose NDC units σ and the blur radius are
    /// stated in: `None` for this image's own; a window cut from a larger frame passes the
    /// frame's, so that it renders exactly what the frame would.
    pub ndc_side: Option<usize>,
}

impl SoftSettings {
    /// The blur radius in pixels (the farthest a face can be from a pixel and still cover it).
    pub fn blur_radius_px(&self) -> f64 {
        (self.blur_radius_ndc as f64 / self.ndc2_per_px2()).sqrt()
    }

    /// Squared NDC units per squared pixel.
    pub fn ndc2_per_px2(&self) -> f64 {
        let s = 2.0 / self.ndc_side.unwrap_or(self.width.min(self.height)) as f64;
        s * s
    }

    /// The GPU kernel's constants.
    pub fn kernel_params(&self) -> crate::kernels::soft::SoftParams {
        crate::kernels::soft::SoftParams {
            width: self.width,
            height: self.height,
            faces_per_pixel: self.faces_per_pixel,
            k: [self.fx, self.fy, self.cx, self.cy],
            scale: self.ndc2_per_px2().sqrt() as f32,
            sigma: self.sigma_ndc2,
            blur: self.blur_radius_ndc,
            bin_capacity: None,
        }
    }

    /// Checks the settings; names the bad field.
    pub fn validate(&self) -> Result<()> {
        let bad = |f: &str, v: f64| {
            Err(Error::Invalid(format!(
                "soft silhouette setting `{f}` = {v} is invalid"
            )))
        };
        if self.width == 0 || self.height == 0 {
            return bad("width/height", 0.0);
        }
        for (n, v) in [
            ("fx", self.fx),
            ("fy", self.fy),
            ("sigma_ndc2", self.sigma_ndc2),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(n, v as f64);
            }
        }
        if !(self.blur_radius_ndc.is_finite() && self.blur_radius_ndc >= 0.0) {
            return bad("blur_radius_ndc", self.blur_radius_ndc as f64);
        }
        if self.faces_per_pixel == 0 || self.faces_per_pixel > 128 {
            return bad("faces_per_pixel", self.faces_per_pixel as f64);
        }
        if self.ndc_side == Some(0) {
            return bad("ndc_side", 0.0);
        }
        Ok(())
    }
}

/// CPU twin (f64): forward and the exact backward of Σ α·weights.
pub mod cpu {
    use super::SoftSettings;

    /// Per pixel candidate: depth, signed distance (NDC²), whether inside, nearest-edge
    /// vertex ids, and that edge's closest-point parameter and point (NDC-scaled pixels).
    struct Hit {
        z: f64,
        d: f64,
        inside: bool,
        edge: (usize, usize),
        t: f64,
        c: [f64; 2],
    }

    fn project(s: &SoftSettings, v: &[f32]) -> Vec<[f64; 2]> {
        let sc = s.ndc2_per_px2().sqrt();
        v.chunks_exact(3)
            .map(|p| {
                let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
                [
                    sc * (s.fx as f64 * x / z + s.cx as f64),
                    sc * (s.fy as f64 * y / z + s.cy as f64),
                ]
            })
            .collect()
    }

    fn seg(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> (f64, f64, [f64; 2]) {
        let ab = [b[0] - a[0], b[1] - a[1]];
        let l = ab[0] * ab[0] + ab[1] * ab[1];
        let t = if l < 1e-30 {
            0.0
        } else {
            (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / l).clamp(0.0, 1.0)
        };
        let c = [a[0] + t * ab[0], a[1] + t * ab[1]];
        ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2), t, c)
    }

    fn cross(o: [f64; 2], x: [f64; 2], y: [f64; 2]) -> f64 {
        (x[0] - o[0]) * (y[1] - o[1]) - (x[1] - o[1]) * (y[0] - o[0])
    }

    fn hits(
        s: &SoftSettings,
        v: &[f32],
        faces: &[[u32; 3]],
        p2: &[[f64; 2]],
        px: [f64; 2],
    ) -> Vec<Hit> {
        let mut out = Vec::new();
        for f in faces {
            let (i0, i1, i2) = (f[0] as usize, f[1] as usize, f[2] as usize);
            let (a, b, c) = (p2[i0], p2[i1], p2[i2]);
            let area = cross(a, b, c);
            if area.abs() < 1e-20 {
                continue;
            }
            let (w0, w1) = (cross(b, c, px) / area, cross(c, a, px) / area);
            let w2 = 1.0 - w0 - w1;
            let inside = w0 > 0.0 && w1 > 0.0 && w2 > 0.0;
            let es = [seg(px, a, b), seg(px, b, c), seg(px, c, a)];
            let k = (0..3)
                .min_by(|&x, &y| es[x].0.total_cmp(&es[y].0))
                .unwrap_or(0);
            if !inside && es[k].0 > s.blur_radius_ndc as f64 {
                continue;
            }
            let (z0, z1, z2) = (
                v[i0 * 3 + 2] as f64,
                v[i1 * 3 + 2] as f64,
                v[i2 * 3 + 2] as f64,
            );
            // Perspective-correct barycentrics, clipped to the triangle, give the depth.
            let (t0, t1, t2) = (w0 * z1 * z2, z0 * w1 * z2, z0 * z1 * w2);
            let den = t0 + t1 + t2;
            if den.abs() < 1e-30 {
                continue;
            }
            let (c0, c1, c2) = (
                (t0 / den).max(0.0),
                (t1 / den).max(0.0),
                (t2 / den).max(0.0),
            );
            let sum = c0 + c1 + c2;
            if sum <= 0.0 {
                continue;
            }
            let z = (c0 * z0 + c1 * z1 + c2 * z2) / sum;
            if z < 0.0 {
                continue;
            }
            let edge = [(i0, i1), (i1, i2), (i2, i0)][k];
            out.push(Hit {
                z,
                d: if inside { -es[k].0 } else { es[k].0 },
                inside,
                edge,
                t: es[k].1,
                c: es[k].2,
            });
        }
        out.sort_by(|a, b| a.z.total_cmp(&b.z));
        out.truncate(s.faces_per_pixel);
        out
    }

    /// α [H × W] and ∂(Σ α·weights)/∂vertices [V × 3] (vertices in metres, camera frame).
    pub fn soft_silhouette(
        s: &SoftSettings,
        vertices: &[f32],
        faces: &[[u32; 3]],
        weights: Option<&[f32]>,
    ) -> (Vec<f64>, Vec<f64>) {
        let p2 = project(s, vertices);
        let sigma = s.sigma_ndc2 as f64;
        let mut alpha = vec![0.0f64; s.width * s.height];
        let mut g2 = vec![[0.0f64; 2]; p2.len()];
        for i in 0..s.height {
            for j in 0..s.width {
                let sc = s.ndc2_per_px2().sqrt();
                let px = [sc * (j as f64 + 0.5), sc * (i as f64 + 0.5)];
                let h = hits(s, vertices, faces, &p2, px);
                let probs: Vec<f64> = h
                    .iter()
                    .map(|x| 1.0 / (1.0 + (x.d / sigma).exp()))
                    .collect();
                let keep: f64 = probs.iter().map(|p| 1.0 - p).product();
                alpha[i * s.width + j] = 1.0 - keep;
                let Some(w) = weights else { continue };
                let wt = w[i * s.width + j] as f64;
                for (k, x) in h.iter().enumerate() {
                    let others: f64 = probs
                        .iter()
                        .enumerate()
                        .filter(|(m, _)| *m != k)
                        .map(|(_, p)| 1.0 - p)
                        .product();
                    // ∂α/∂d_k = Π_{j≠k}(1 − p_j) · ∂p_k/∂d_k, ∂p/∂d = −p(1 − p)/σ.
                    let dad = others * (-probs[k] * (1.0 - probs[k]) / sigma) * wt;
                    let sgn = if x.inside { -1.0 } else { 1.0 };
                    let r = [px[0] - x.c[0], px[1] - x.c[1]];
                    for c in 0..2 {
                        g2[x.edge.0][c] += dad * sgn * (-2.0 * r[c] * (1.0 - x.t));
                        g2[x.edge.1][c] += dad * sgn * (-2.0 * r[c] * x.t);
                    }
                }
            }
        }
        let sc = s.ndc2_per_px2().sqrt();
        let mut grad = vec![0.0f64; vertices.len()];
        for (k, p) in vertices.chunks_exact(3).enumerate() {
            let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
            let (fx, fy) = (sc * s.fx as f64, sc * s.fy as f64);
            grad[k * 3] = g2[k][0] * fx / z;
            grad[k * 3 + 1] = g2[k][1] * fy / z;
            grad[k * 3 + 2] = -(g2[k][0] * fx * x + g2[k][1] * fy * y) / (z * z);
        }
        (alpha, grad)
    }

    /// Scanline twin of the hard mask: for each face and pixel row, the span of pixel centres
    /// inside the projected triangle; nearest perspective depth wins. Returns (coverage, face
    /// id or −1) per pixel.
    pub fn hard_mask(
        s: &SoftSettings,
        vertices: &[f32],
        faces: &[[u32; 3]],
    ) -> (Vec<u8>, Vec<i64>) {
        let (w, h) = (s.width, s.height);
        let pr: Vec<[f64; 3]> = vertices
            .chunks_exact(3)
            .map(|p| {
                let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
                [
                    s.fx as f64 * x / z + s.cx as f64,
                    s.fy as f64 * y / z + s.cy as f64,
                    z,
                ]
            })
            .collect();
        let mut depth = vec![f64::INFINITY; w * h];
        let mut face = vec![-1i64; w * h];
        for (fi, f) in faces.iter().enumerate() {
            let t = [pr[f[0] as usize], pr[f[1] as usize], pr[f[2] as usize]];
            let area = (t[1][0] - t[0][0]) * (t[2][1] - t[0][1])
                - (t[1][1] - t[0][1]) * (t[2][0] - t[0][0]);
            if area.abs() < 1e-20 {
                continue;
            }
            let ymin = t.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
            let ymax = t.iter().map(|p| p[1]).fold(f64::NEG_INFINITY, f64::max);
            let r0 = (ymin - 0.5).ceil().max(0.0) as usize;
            let r1 = ((ymax - 0.5).floor().min(h as f64 - 1.0)).max(-1.0) as i64;
            for row in r0 as i64..=r1 {
                let yc = row as f64 + 0.5;
                // The span where the horizontal line crosses the triangle's edges.
                let mut xs = Vec::new();
                for e in 0..3 {
                    let (a, b) = (t[e], t[(e + 1) % 3]);
                    if (a[1] - yc) * (b[1] - yc) <= 0.0 && a[1] != b[1] {
                        xs.push(a[0] + (yc - a[1]) / (b[1] - a[1]) * (b[0] - a[0]));
                    }
                }
                if xs.len() < 2 {
                    continue;
                }
                let (xl, xr) = (
                    xs.iter().cloned().fold(f64::INFINITY, f64::min),
                    xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
                );
                let c0 = (xl - 0.5).ceil().max(0.0) as i64;
                let c1 = ((xr - 0.5).floor()).min(w as f64 - 1.0) as i64;
                for col in c0..=c1 {
                    let xc = col as f64 + 0.5;
                    if xc <= xl || xc >= xr {
                        continue;
                    }
                    let w0 =
                        ((t[1][0] - xc) * (t[2][1] - yc) - (t[1][1] - yc) * (t[2][0] - xc)) / area;
                    let w1 =
                        ((t[2][0] - xc) * (t[0][1] - yc) - (t[2][1] - yc) * (t[0][0] - xc)) / area;
                    let w2 = 1.0 - w0 - w1;
                    let z = 1.0 / (w0 / t[0][2] + w1 / t[1][2] + w2 / t[2][2]);
                    let idx = row as usize * w + col as usize;
                    if z > 0.0 && z < depth[idx] {
                        depth[idx] = z;
                        face[idx] = fi as i64;
                    }
                }
            }
        }
        (face.iter().map(|&f| (f >= 0) as u8).collect(), face)
    }
}
