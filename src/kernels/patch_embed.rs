//! Patch embedding: a convolution with stride = kernel and optional zero padding (ViTPose /
//! WiLoR use `padding=2`), as im2col followed by one Linear.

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
    grid_size_padded(h, w, patch, 0)
}

/// Patch grid of an `h × w` image zero-padded by `padding` on every side, as Conv2d with
/// stride = kernel: `((h + 2·padding − patch) / patch + 1, …)`; `(0, 0)` when the padded image
/// is smaller than one patch (or `patch` is 0).
pub fn grid_size_padded(h: usize, w: usize, patch: usize, padding: usize) -> (usize, usize) {
    let side = |n: usize| {
        let n = n + 2 * padding;
        if patch == 0 || n < patch {
            0
        } else {
            (n - patch) / patch + 1
        }
    };
    (side(h), side(w))
}

/// `image` [B, C, H, W] → `cols` [B, gh·gw, C·p·p] (torch Conv2d weight order), the image
/// zero-padded by `padding` pixels on every side (reads outside it give 0).
pub fn im2col(
    plan: &mut PlanBuilder,
    image: Value,
    patch: usize,
    padding: usize,
    cols: Value,
) -> Result<()> {
    check_f32(plan, image, "image")?;
    let s = plan.shape(image).to_vec();
    if s.len() != 4 || patch == 0 || s[2] + 2 * padding < patch || s[3] + 2 * padding < patch {
        return Err(Error::shape(
            format!(
                "image `{}` for patch size {patch}, padding {padding}",
                plan.name(image)
            ),
            "[B, C, H, W] with H + 2·padding, W + 2·padding ≥ patch",
            format!("{s:?}"),
        ));
    }
    let (gh, gw) = grid_size_padded(s[2], s[3], patch, padding);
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
        u("padding", padding)?,
        0,
        0,
        0,
    ]);
    let g = grid(plan, n, 256)?;
    plan.dispatch(&IM2COL, &[], &p, &[cols, image], g)
}

/// Patch embedding: `image` [B, C, H, W], `weight` [D, C, p, p] (or [D, C·p·p]), `bias` \[D\]
/// → `out` [B, gh·gw, D], the image zero-padded by `padding` on every side (torch
/// `Conv2d(C, D, kernel_size=p, stride=p, padding=padding)`). Uses an intermediate for the
/// im2col matrix.
#[allow(clippy::too_many_arguments)]
pub fn patch_embed(
    plan: &mut PlanBuilder,
    image: Value,
    weight: Value,
    bias: Option<Value>,
    patch: usize,
    padding: usize,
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
    let (gh, gw) = grid_size_padded(s[2], s[3], patch, padding);
    if gh == 0 || gw == 0 {
        return Err(Error::shape(
            format!(
                "image `{}` for patch size {patch}, padding {padding}",
                plan.name(image)
            ),
            "[B, C, H, W] with H + 2·padding, W + 2·padding ≥ patch",
            format!("{s:?}"),
        ));
    }
    let cols = plan.temp("im2col", &[s[0] * gh * gw, kk])?;
    im2col(plan, image, patch, padding, cols)?;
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
    /// The value at row `y`, column `x` of channel plane `plane` of an `h × w` image shifted by
    /// `pad`: 0 outside the image.
    fn at(image: &[f32], plane: usize, h: usize, w: usize, pad: usize, y: usize, x: usize) -> f32 {
        if y < pad || x < pad || y - pad >= h || x - pad >= w {
            0.0
        } else {
            image[(plane * h + y - pad) * w + x - pad]
        }
    }

    #[allow(clippy::too_many_arguments)]
    /// `image` [b, c, h, w] zero-padded by `pad` → [b, gh·gw, c·p·p].
    pub fn im2col(
        image: &[f32],
        b: usize,
        c: usize,
        h: usize,
        w: usize,
        p: usize,
        pad: usize,
    ) -> Vec<f32> {
        let (gh, gw) = super::grid_size_padded(h, w, p, pad);
        let mut out = Vec::with_capacity(b * gh * gw * c * p * p);
        for bi in 0..b {
            for py in 0..gh {
                for px in 0..gw {
                    for ci in 0..c {
                        for ky in 0..p {
                            for kx in 0..p {
                                out.push(at(
                                    image,
                                    bi * c + ci,
                                    h,
                                    w,
                                    pad,
                                    py * p + ky,
                                    px * p + kx,
                                ));
                            }
                        }
                    }
                }
            }
        }
        out
    }

    #[allow(clippy::too_many_arguments)]
    /// Direct convolution with stride = kernel = `p` and zero padding `pad` (not via im2col, so
    /// it checks it): `weight` [d, c, p, p] → [b, gh·gw, d]. Padding is handled by bounds on
    /// the source pixel, not by building a padded image. [`patch_embed_f64`] rounded.
    pub fn patch_embed(
        image: &[f32],
        b: usize,
        c: usize,
        h: usize,
        w: usize,
        p: usize,
        pad: usize,
        weight: &[f32],
        bias: Option<&[f32]>,
    ) -> Vec<f32> {
        let f = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
        let bias = bias.map(f);
        patch_embed_f64(&f(image), b, c, h, w, p, pad, &f(weight), bias.as_deref())
            .into_iter()
            .map(|x| x as f32)
            .collect()
    }

    #[allow(clippy::too_many_arguments)]
    /// [`patch_embed`] in f64 throughout (the reference for the backward's central
    /// differences).
    pub fn patch_embed_f64(
        image: &[f64],
        b: usize,
        c: usize,
        h: usize,
        w: usize,
        p: usize,
        pad: usize,
        weight: &[f64],
        bias: Option<&[f64]>,
    ) -> Vec<f64> {
        let d = weight.len() / (c * p * p);
        let (gh, gw) = super::grid_size_padded(h, w, p, pad);
        let mut out = vec![0.0; b * gh * gw * d];
        for bi in 0..b {
            for py in 0..gh {
                for px in 0..gw {
                    for o in 0..d {
                        let mut acc = bias.map_or(0.0, |bv| bv[o]);
                        for ci in 0..c {
                            for ky in 0..p {
                                // Source row in image coordinates (signed: padding is negative).
                                let y = (py * p + ky) as isize - pad as isize;
                                if y < 0 || y >= h as isize {
                                    continue;
                                }
                                for kx in 0..p {
                                    let x = (px * p + kx) as isize - pad as isize;
                                    if x < 0 || x >= w as isize {
                                        continue;
                                    }
                                    let v =
                                        image[((bi * c + ci) * h + y as usize) * w + x as usize];
                                    acc += v * weight[((o * c + ci) * p + ky) * p + kx];
                                }
                            }
                        }
                        out[((bi * gh + py) * gw + px) * d + o] = acc;
                    }
                }
            }
        }
        out
    }
}
