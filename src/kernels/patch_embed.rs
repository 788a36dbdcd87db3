//! Patch embedding: a convolution with stride = kernel, as im2col followed by one Linear.

use super::{check_f32, check_numel, check_u32, grid, matmul, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/patch_embed.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/patch_embed.wgsl");

const IM2COL: KernelSpec = KernelSpec {
    family: "patch_embed",
    source: SOURCE,
    entry: "im2col",
    bindings: &[Access::Uniform, Access::ReadWrite, Access::Read],
};

/// Patch grid `(rows, cols)` of an `h × w` image: whole patches only, as Conv2d.
pub fn grid_size(h: usize, w: usize, patch: usize) -> (usize, usize) {
    (h / patch, w / patch)
}

/// `image` [B, C, H, W] → `cols` [B, gh·gw, C·p·p] (torch Conv2d weight order).
pub fn im2col(plan: &mut PlanBuilder, image: Value, patch: usize, cols: Value) -> Result<()> {
    check_f32(plan, image, "image")?;
    let s = plan.shape(image).to_vec();
    if s.len() != 4 || patch == 0 || s[2] < patch || s[3] < patch {
        return Err(Error::shape(
            format!("image `{}` for patch size {patch}", plan.name(image)),
            "[B, C, H, W] with H, W ≥ patch",
            format!("{s:?}"),
        ));
    }
    let (gh, gw) = grid_size(s[2], s[3], patch);
    let n = s[0] * gh * gw * s[1] * patch * patch;
    check_numel(plan, cols, "im2col output", n)?;
    let u = check_u32;
    let p = words(&[
        u("batch", s[0])?,
        u("channels", s[1])?,
        u("height", s[2])?,
        u("width", s[3])?,
        patch as u32,
        gh as u32,
        gw as u32,
        u("elements", n)?,
    ]);
    let g = grid(plan, n, 256)?;
    plan.dispatch(&IM2COL, &[], &p, &[cols, image], g)
}

/// Patch embedding: `image` [B, C, H, W], `weight` [D, C, p, p] (or [D, C·p·p]), `bias` [D]
/// → `out` [B, gh·gw, D]. Uses an intermediate for the im2col matrix.
pub fn patch_embed(
    plan: &mut PlanBuilder,
    image: Value,
    weight: Value,
    bias: Option<Value>,
    patch: usize,
    out: Value,
) -> Result<()> {
    let s = plan.shape(image).to_vec();
    if s.len() != 4 {
        return Err(Error::shape(
            format!("image `{}`", plan.name(image)),
            "[B, C, H, W]",
            format!("{s:?}"),
        ));
    }
    let ws = plan.shape(weight).to_vec();
    let kk = s[1] * patch * patch;
    let ok = match ws.len() {
        4 => ws[1] == s[1] && ws[2] == patch && ws[3] == patch,
        2 => ws[1] == kk,
        _ => false,
    };
    if !ok {
        return Err(Error::shape(
            format!("patch embedding weight `{}`", plan.name(weight)),
            format!("[D, {}, {patch}, {patch}]", s[1]),
            format!("{ws:?}"),
        ));
    }
    let (gh, gw) = grid_size(s[2], s[3], patch);
    let cols = plan.temp("im2col", &[s[0] * gh * gw, kk])?;
    im2col(plan, image, patch, cols)?;
    // A [D, C, p, p] weight is the same memory as [D, C·p·p].
    let d = ws[0];
    let desc = matmul::MatmulDesc {
        m: s[0] * gh * gw,
        n: d,
        k: kk,
        batch_outer: 1,
        batch_inner: 1,
        b_layout: matmul::BLayout::NK,
        a: matmul::Strides {
            row_stride: kk,
            ..Default::default()
        },
        b: matmul::Strides {
            row_stride: kk,
            ..Default::default()
        },
        c: matmul::Strides {
            row_stride: d,
            ..Default::default()
        },
        bias_off: 0,
    };
    check_numel(plan, out, "patch embedding output", s[0] * gh * gw * d)?;
    matmul::matmul(plan, &desc, cols, weight, bias, out)
}

/// CPU twins.
pub mod cpu {
    /// `image` [b, c, h, w] → [b, gh·gw, c·p·p].
    pub fn im2col(image: &[f32], b: usize, c: usize, h: usize, w: usize, p: usize) -> Vec<f32> {
        let (gh, gw) = (h / p, w / p);
        let mut out = Vec::with_capacity(b * gh * gw * c * p * p);
        for bi in 0..b {
            for py in 0..gh {
                for px in 0..gw {
                    for ci in 0..c {
                        for ky in 0..p {
                            for kx in 0..p {
                                out.push(
                                    image[((bi * c + ci) * h + py * p + ky) * w + px * p + kx],
                                );
                            }
                        }
                    }
                }
            }
        }
        out
    }

    #[allow(clippy::too_many_arguments)]
    /// Direct convolution with stride = kernel = `p` (not via im2col, so it checks it):
    /// `weight` [d, c, p, p] → [b, gh·gw, d].
    pub fn patch_embed(
        image: &[f32],
        b: usize,
        c: usize,
        h: usize,
        w: usize,
        p: usize,
        weight: &[f32],
        bias: Option<&[f32]>,
    ) -> Vec<f32> {
        let d = weight.len() / (c * p * p);
        let (gh, gw) = (h / p, w / p);
        let mut out = vec![0.0; b * gh * gw * d];
        for bi in 0..b {
            for py in 0..gh {
                for px in 0..gw {
                    for o in 0..d {
                        let mut acc = bias.map_or(0.0, |bv| bv[o] as f64);
                        for ci in 0..c {
                            for ky in 0..p {
                                for kx in 0..p {
                                    let x =
                                        image[((bi * c + ci) * h + py * p + ky) * w + px * p + kx];
                                    acc +=
                                        x as f64 * weight[((o * c + ci) * p + ky) * p + kx] as f64;
                                }
                            }
                        }
                        out[((bi * gh + py) * gw + px) * d + o] = acc as f32;
                    }
                }
            }
        }
        out
    }
}
