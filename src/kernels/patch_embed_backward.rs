//! Backward of the patch embedding ([`super::patch_embed`]: a convolution with stride =
//! kernel = p and optional zero padding, as im2col + one Linear). From ∂L/∂tokens
//! `d_tokens` [B, gh·gw, D]:
//!
//! * [`weight_grad`]: ∂L/∂W [D, C, p, p] = d_tokensᵀ · im2col(image), one invocation per
//!   weight, the im2col matrix read straight from the image (no intermediate);
//! * [`bias_grad`]: ∂L/∂b \[D\] = Σ over every token of every image;
//! * [`image_grad`]: ∂L/∂image [B, C, H, W] = col2im(d_tokens · W) as a gather: with stride =
//!   kernel each pixel is read by at most one patch; pixels in the padding-free border that
//!   Conv2d drops (past the last whole patch) get 0.
//!
//! [`patch_embed_backward`] records whichever of the three it is given outputs for. Every
//! sum has a fixed order (no atomics): results are bit-identical run to run. The weight must
//! be stored f32 (training keeps f32 weights).

use super::patch_embed::grid_size_padded;
use super::{check_f32, check_numel, check_u32, grid, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/patch_embed_backward.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/patch_embed_backward.wgsl");

use Access::{Read as R, ReadWrite as W, Uniform as U, Unused as X};

const fn spec(entry: &'static str, bindings: &'static [Access]) -> KernelSpec {
    KernelSpec {
        family: "patch_embed_backward",
        source: SOURCE,
        entry,
        bindings,
    }
}
const WEIGHT_GRAD: KernelSpec = spec("weight_grad", &[U, W, R, R, X]);
const BIAS_GRAD: KernelSpec = spec("bias_grad", &[U, W, R, X, X]);
const IMAGE_GRAD: KernelSpec = spec("image_grad", &[U, W, R, X, R]);

/// The longest loop one invocation may run (llvmpipe ends loops after 65,535 iterations).
const LOOP_LIMIT: usize = 65_535;

/// The shapes of one patch embedding, as the backward sees them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PatchGeometry {
    /// Images.
    pub batch: usize,
    /// Image channels.
    pub channels: usize,
    /// Image height (pixels, before padding).
    pub height: usize,
    /// Image width.
    pub width: usize,
    /// Patch size p (kernel = stride).
    pub patch: usize,
    /// Zero padding on every side.
    pub padding: usize,
    /// Embedding width D.
    pub dim: usize,
}

impl PatchGeometry {
    /// The patch grid `(gh, gw)`.
    pub fn grid(&self) -> (usize, usize) {
        grid_size_padded(self.height, self.width, self.patch, self.padding)
    }
    /// Tokens per image, gh·gw.
    pub fn tokens(&self) -> usize {
        let (gh, gw) = self.grid();
        gh * gw
    }
    fn params(&self, n: usize) -> Result<Vec<u8>> {
        let (gh, gw) = self.grid();
        let u = check_u32;
        Ok(words(&[
            u("batch", self.batch)?,
            u("channels", self.channels)?,
            u("height", self.height)?,
            u("width", self.width)?,
            u("patch", self.patch)?,
            u("grid height", gh)?,
            u("grid width", gw)?,
            u("dim", self.dim)?,
            u("padding", self.padding)?,
            u("elements", n)?,
            0,
            0,
        ]))
    }
}

/// Reads the geometry from `d_tokens` [B, gh·gw, D] and the image shape [B, C, H, W],
/// checking both (errors name the tensors).
fn geometry(
    plan: &PlanBuilder,
    d_tokens: Value,
    image_shape: &[usize],
    image_name: &str,
    patch: usize,
    padding: usize,
) -> Result<PatchGeometry> {
    check_f32(plan, d_tokens, "patch embedding token gradient")?;
    let s = image_shape;
    let bad_image = || {
        Error::shape(
            format!("image `{image_name}` for patch size {patch}, padding {padding}"),
            "[B, C, H, W] with B, C ≥ 1 and H + 2·padding, W + 2·padding ≥ patch ≥ 1",
            format!("{s:?}"),
        )
    };
    if s.len() != 4 || s[0] == 0 || s[1] == 0 || patch == 0 {
        return Err(bad_image());
    }
    let (gh, gw) = grid_size_padded(s[2], s[3], patch, padding);
    if gh == 0 || gw == 0 {
        return Err(bad_image());
    }
    let t = plan.shape(d_tokens).to_vec();
    if t.len() != 3 || t[0] != s[0] || t[1] != gh * gw || t[2] == 0 {
        return Err(Error::shape(
            format!("patch embedding token gradient `{}`", plan.name(d_tokens)),
            format!(
                "[{}, {}, D] with D ≥ 1 ({gh} × {gw} patches)",
                s[0],
                gh * gw
            ),
            format!("{t:?}"),
        ));
    }
    let g = PatchGeometry {
        batch: s[0],
        channels: s[1],
        height: s[2],
        width: s[3],
        patch,
        padding,
        dim: t[2],
    };
    // Loops of one invocation: images × patch rows × patch columns (weight), channels (image).
    for (what, n) in [
        ("batch", g.batch),
        ("patch rows", gh),
        ("patch columns", gw),
    ] {
        if n > LOOP_LIMIT {
            return Err(Error::Invalid(format!(
                "patch embedding backward: {what} = {n} exceeds the per-loop limit {LOOP_LIMIT}"
            )));
        }
    }
    check_u32("image elements", g.batch * g.channels * g.height * g.width)?;
    check_u32("token gradient elements", g.batch * gh * gw * g.dim)?;
    check_u32("weight elements", g.dim * g.channels * patch * patch)?;
    Ok(g)
}

fn check_out(plan: &PlanBuilder, v: Value, role: &str, n: usize) -> Result<()> {
    check_f32(plan, v, role)?;
    check_numel(plan, v, role, n)
}

/// ∂L/∂W: `d_tokens` [B, gh·gw, D], `image` [B, C, H, W] → `d_weight` [D, C, p, p] (any
/// shape with D·C·p·p elements), in torch Conv2d's weight order.
pub fn weight_grad(
    plan: &mut PlanBuilder,
    d_tokens: Value,
    image: Value,
    patch: usize,
    padding: usize,
    d_weight: Value,
) -> Result<()> {
    check_f32(plan, image, "image")?;
    let s = plan.shape(image).to_vec();
    let name = plan.name(image).to_string();
    let g = geometry(plan, d_tokens, &s, &name, patch, padding)?;
    let n = g.dim * g.channels * patch * patch;
    check_out(plan, d_weight, "patch embedding weight gradient", n)?;
    let p = g.params(n)?;
    let wg = grid(plan, n, 256)?;
    plan.dispatch(&WEIGHT_GRAD, &[], &p, &[d_weight, d_tokens, image], wg)
}

/// ∂L/∂b: `d_tokens` [B, N, D] → `d_bias` \[D\], the sum over all B·N tokens.
pub fn bias_grad(plan: &mut PlanBuilder, d_tokens: Value, d_bias: Value) -> Result<()> {
    check_f32(plan, d_tokens, "patch embedding token gradient")?;
    let t = plan.shape(d_tokens).to_vec();
    if t.len() != 3 || t.contains(&0) {
        return Err(Error::shape(
            format!("patch embedding token gradient `{}`", plan.name(d_tokens)),
            "[B, N, D], none of them 0",
            format!("{t:?}"),
        ));
    }
    check_out(plan, d_bias, "patch embedding bias gradient", t[2])?;
    // As one grid of 1 × (B·N) patches: the kernel only needs the row count.
    let rows = check_u32("token rows", t[0] * t[1])?;
    let dim = check_u32("dim", t[2])?;
    check_u32("token gradient elements", t[0] * t[1] * t[2])?;
    let p = words(&[1, 1, 1, 1, 1, 1, rows, dim, 0, dim, 0, 0]);
    let wg = grid(plan, t[2], 256)?;
    plan.dispatch(&BIAS_GRAD, &[], &p, &[d_bias, d_tokens], wg)
}

/// ∂L/∂image: `d_tokens` [B, gh·gw, D], `weight` [D, C, p, p] or [D, C·p·p] (f32) →
/// `d_image` with `image_shape` [B, C, H, W], the forward image's (`d_image` may have any
/// shape with as many elements).
#[allow(clippy::too_many_arguments)]
pub fn image_grad(
    plan: &mut PlanBuilder,
    d_tokens: Value,
    weight: Value,
    image_shape: &[usize],
    patch: usize,
    padding: usize,
    d_image: Value,
) -> Result<()> {
    check_f32(plan, weight, "patch embedding weight")?;
    let ws = plan.shape(weight).to_vec();
    let name = plan.name(d_image).to_string();
    let g = geometry(plan, d_tokens, image_shape, &name, patch, padding)?;
    let ok = match ws.len() {
        4 => ws[0] == g.dim && ws[1] == g.channels && ws[2] == patch && ws[3] == patch,
        2 => ws[0] == g.dim && ws[1] == g.channels * patch * patch,
        _ => false,
    };
    if !ok {
        return Err(Error::shape(
            format!("patch embedding weight `{}`", plan.name(weight)),
            format!(
                "[{}, {}, p, p] (or [{}, {}·p·p])",
                g.dim, g.channels, g.dim, g.channels
            ),
            format!("{ws:?}"),
        ));
    }
    let n = g.batch * g.channels * g.height * g.width;
    check_out(plan, d_image, "patch embedding image gradient", n)?;
    let p = g.params(n)?;
    let wg = grid(plan, n, 256)?;
    plan.dispatch(&IMAGE_GRAD, &[], &p, &[d_image, d_tokens, weight], wg)
}

/// Outputs of [`patch_embed_backward`]; `None` skips that gradient.
#[derive(Clone, Copy, Debug, Default)]
pub struct PatchEmbedGrads {
    /// ∂L/∂W [D, C, p, p].
    pub weight: Option<Value>,
    /// ∂L/∂b \[D\].
    pub bias: Option<Value>,
    /// ∂L/∂image [B, C, H, W].
    pub image: Option<Value>,
}

/// The whole backward of [`super::patch_embed::patch_embed`] (same `image`, `weight`, `patch`,
/// `padding`): records one dispatch per requested gradient.
#[allow(clippy::too_many_arguments)]
pub fn patch_embed_backward(
    plan: &mut PlanBuilder,
    d_tokens: Value,
    image: Value,
    weight: Value,
    patch: usize,
    padding: usize,
    grads: PatchEmbedGrads,
) -> Result<()> {
    let ws = plan.shape(weight).to_vec();
    let s = plan.shape(image).to_vec();
    let dim = plan.shape(d_tokens).last().copied();
    let ok = dim == ws.first().copied()
        && match ws.len() {
            4 => s.len() == 4 && ws[1] == s[1] && ws[2] == patch && ws[3] == patch,
            2 => s.len() == 4 && ws[1] == s[1] * patch * patch,
            _ => false,
        };
    if !ok {
        return Err(Error::shape(
            format!("patch embedding weight `{}`", plan.name(weight)),
            format!(
                "[{}, {}, {patch}, {patch}] (D from the token gradient)",
                dim.map_or("D".to_string(), |d| d.to_string()),
                s.get(1).map_or("C".to_string(), |c| c.to_string())
            ),
            format!("{ws:?}"),
        ));
    }
    if let Some(dw) = grads.weight {
        weight_grad(plan, d_tokens, image, patch, padding, dw)?;
    }
    if let Some(db) = grads.bias {
        bias_grad(plan, d_tokens, db)?;
    }
    if let Some(di) = grads.image {
        image_grad(plan, d_tokens, weight, &s, patch, padding, di)?;
    }
    Ok(())
}

/// CPU twins (f64 in and out): the adjoint of `patch_embed::cpu::patch_embed_f64`, written as
/// the forward's loops with every product sent back to its operands (a scatter; on the CPU
/// the order is fixed anyway).
pub mod cpu {
    /// Gradients `(d_weight [d, c, p, p], d_bias [d], d_image [b, c, h, w])` of the patch
    /// embedding of `image` [b, c, h, w] with `weight` [d, c, p, p], given `d_tokens`
    /// [b, gh·gw, d].
    #[allow(clippy::too_many_arguments)]
    pub fn patch_embed_backward(
        d_tokens: &[f64],
        image: &[f64],
        weight: &[f64],
        b: usize,
        c: usize,
        h: usize,
        w: usize,
        p: usize,
        pad: usize,
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let d = weight.len() / (c * p * p);
        let (gh, gw) = super::grid_size_padded(h, w, p, pad);
        let mut dw = vec![0.0; weight.len()];
        let mut db = vec![0.0; d];
        let mut di = vec![0.0; image.len()];
        for bi in 0..b {
            for py in 0..gh {
                for px in 0..gw {
                    for o in 0..d {
                        let g = d_tokens[((bi * gh + py) * gw + px) * d + o];
                        db[o] += g;
                        for ci in 0..c {
                            for ky in 0..p {
                                let y = (py * p + ky) as isize - pad as isize;
                                if y < 0 || y >= h as isize {
                                    continue;
                                }
                                for kx in 0..p {
                                    let x = (px * p + kx) as isize - pad as isize;
                                    if x < 0 || x >= w as isize {
                                        continue;
                                    }
                                    let ii = ((bi * c + ci) * h + y as usize) * w + x as usize;
                                    let wi = ((o * c + ci) * p + ky) * p + kx;
                                    dw[wi] += g * image[ii];
                                    di[ii] += g * weight[wi];
                                }
                            }
                        }
                    }
                }
            }
        }
        (dw, db, di)
    }
}
