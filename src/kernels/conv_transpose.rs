//! torch `ConvTranspose2d` (no groups, no dilation, `output_padding` 0) on **channels-last**
//! maps `[B, H, W, C]` — the layout in which a ViT's tokens come out (row-major over the patch
//! grid, features last), so that WiLoR's refinement net needs no transpose: its 1 × 1
//! `first_conv` is a Linear on the tokens, its deconvolutions are this kernel.
//!
//! ```text
//! out[b, oy, ox, co] = act(bias[co] + Σ_{ky, kx, ci} x[b, iy, ix, ci] · W[ci, co, ky, kx]),
//!     oy = iy · stride − padding + ky,  ox = ix · stride − padding + kx,
//!     out_h = (in_h − 1) · stride − 2 · padding + kh   (out_w likewise)
//! ```
//!
//! `act` is the identity or ReLU; a following eval-mode BatchNorm folds into `W` and `bias`
//! on the host (see `hopformer::wilor_refine`). The device weight is packed
//! `[kh, kw, cin, cout]` ([`pack_weight`]); the twin reads torch's `[cin, cout, kh, kw]`.

use super::{check_f32, check_numel, check_u32, grid, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/conv_transpose.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/conv_transpose.wgsl");

const SPEC: KernelSpec = KernelSpec {
    family: "conv_transpose",
    source: SOURCE,
    entry: "conv_transpose2d",
    bindings: &[
        Access::Uniform,
        Access::ReadWrite,
        Access::Read,
        Access::Read,
        Access::Read,
    ],
};

/// lavapipe ends a loop silently after 65,535 iterations: the per-invocation loop over the
/// input channels stays below that.
pub const MAX_IN_CHANNELS: usize = 65_535;
/// Kernel sides beyond this are refused (the taps are looped per invocation).
pub const MAX_KERNEL: usize = 64;

/// Shapes of one transposed convolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvTransposeDesc {
    /// Images.
    pub batch: usize,
    /// Input rows.
    pub in_h: usize,
    /// Input columns.
    pub in_w: usize,
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Kernel rows.
    pub kh: usize,
    /// Kernel columns.
    pub kw: usize,
    /// Stride (both axes).
    pub stride: usize,
    /// Zero padding (both axes), torch's `padding`.
    pub padding: usize,
    /// ReLU after the bias.
    pub relu: bool,
}

impl ConvTransposeDesc {
    /// WiLoR's deconvolution: kernel 4, stride 2, padding 1 (doubles each side).
    pub fn k4s2p1(batch: usize, in_h: usize, in_w: usize, cin: usize, cout: usize) -> Self {
        ConvTransposeDesc {
            batch,
            in_h,
            in_w,
            cin,
            cout,
            kh: 4,
            kw: 4,
            stride: 2,
            padding: 1,
            relu: true,
        }
    }

    /// Output rows `(in_h − 1) · stride − 2 · padding + kh` (0 when that is not positive).
    pub fn out_h(&self) -> usize {
        ((self.in_h.saturating_sub(1)) * self.stride + self.kh).saturating_sub(2 * self.padding)
    }

    /// Output columns.
    pub fn out_w(&self) -> usize {
        ((self.in_w.saturating_sub(1)) * self.stride + self.kw).saturating_sub(2 * self.padding)
    }

    /// Checks every field, naming the one at fault.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Invalid(format!("conv_transpose2d: {m}")));
        for (name, v) in [
            ("batch", self.batch),
            ("in_h", self.in_h),
            ("in_w", self.in_w),
            ("cin", self.cin),
            ("cout", self.cout),
            ("kh", self.kh),
            ("kw", self.kw),
            ("stride", self.stride),
        ] {
            if v == 0 {
                return bad(format!("`{name}` is 0"));
            }
        }
        if self.cin > MAX_IN_CHANNELS {
            return bad(format!(
                "`cin` = {} exceeds the {MAX_IN_CHANNELS} input channels one invocation loops over",
                self.cin
            ));
        }
        if self.kh > MAX_KERNEL || self.kw > MAX_KERNEL || self.stride > MAX_KERNEL {
            return bad(format!(
                "kernel {}×{} / stride {} beyond {MAX_KERNEL}",
                self.kh, self.kw, self.stride
            ));
        }
        let full_h = (self.in_h - 1) * self.stride + self.kh;
        let full_w = (self.in_w - 1) * self.stride + self.kw;
        if 2 * self.padding >= full_h.min(full_w) {
            return bad(format!(
                "padding {} leaves no output of the {full_h}×{full_w} full transposed convolution",
                self.padding
            ));
        }
        Ok(())
    }
}

/// torch's weight `[cin, cout, kh, kw]` → the kernel's `[kh, kw, cin, cout]`.
pub fn pack_weight(w: &[f32], cin: usize, cout: usize, kh: usize, kw: usize) -> Vec<f32> {
    let mut out = vec![0.0; cin * cout * kh * kw];
    for ci in 0..cin {
        for co in 0..cout {
            for ky in 0..kh {
                for kx in 0..kw {
                    out[((ky * kw + kx) * cin + ci) * cout + co] =
                        w[((ci * cout + co) * kh + ky) * kw + kx];
                }
            }
        }
    }
    out
}

/// Records `out = act(conv_transpose2d(x, w) + bias)`: `x` [B, in_h, in_w, cin] and `out`
/// [B, out_h, out_w, cout] channels-last, `w` packed by [`pack_weight`], `bias` [cout].
pub fn conv_transpose2d(
    plan: &mut PlanBuilder,
    d: &ConvTransposeDesc,
    x: Value,
    w: Value,
    bias: Option<Value>,
    out: Value,
) -> Result<()> {
    d.validate()?;
    for (v, role) in [(x, "input"), (w, "weight"), (out, "output")] {
        check_f32(plan, v, &format!("conv_transpose2d {role}"))?;
    }
    let (oh, ow) = (d.out_h(), d.out_w());
    let n_in = d.batch * d.in_h * d.in_w * d.cin;
    let n_out = d.batch * oh * ow * d.cout;
    check_numel(
        plan,
        x,
        &format!(
            "conv_transpose2d input [{}, {}, {}, {}]",
            d.batch, d.in_h, d.in_w, d.cin
        ),
        n_in,
    )?;
    check_numel(
        plan,
        w,
        &format!(
            "conv_transpose2d packed weight [{}, {}, {}, {}]",
            d.kh, d.kw, d.cin, d.cout
        ),
        d.kh * d.kw * d.cin * d.cout,
    )?;
    check_numel(
        plan,
        out,
        &format!(
            "conv_transpose2d output [{}, {oh}, {ow}, {}]",
            d.batch, d.cout
        ),
        n_out,
    )?;
    if let Some(b) = bias {
        check_f32(plan, b, "conv_transpose2d bias")?;
        check_numel(plan, b, "conv_transpose2d bias", d.cout)?;
    }
    let u = check_u32;
    u("input elements", n_in)?;
    let p = words(&[
        u("batch", d.batch)?,
        u("in_h", d.in_h)?,
        u("in_w", d.in_w)?,
        u("cin", d.cin)?,
        u("out_h", oh)?,
        u("out_w", ow)?,
        u("cout", d.cout)?,
        d.kh as u32,
        d.kw as u32,
        d.stride as u32,
        d.padding as u32,
        d.relu as u32,
        bias.is_some() as u32,
        u("output elements", n_out)?,
        0,
        0,
    ]);
    let g = grid(plan, n_out, 64)?;
    plan.dispatch(&SPEC, &[], &p, &[out, x, w, bias.unwrap_or(w)], g)
}

/// CPU twin (f64 accumulation).
pub mod cpu {
    use super::ConvTransposeDesc;

    /// `x` [B, in_h, in_w, cin] channels-last, `w` torch's [cin, cout, kh, kw] → [B, out_h,
    /// out_w, cout], by scattering every input pixel as torch's definition does.
    pub fn conv_transpose2d(
        d: &ConvTransposeDesc,
        x: &[f32],
        w: &[f32],
        bias: Option<&[f32]>,
    ) -> Vec<f32> {
        let (oh, ow) = (d.out_h(), d.out_w());
        let mut acc = vec![0.0f64; d.batch * oh * ow * d.cout];
        for b in 0..d.batch {
            for iy in 0..d.in_h {
                for ix in 0..d.in_w {
                    for ky in 0..d.kh {
                        let oy = (iy * d.stride + ky) as isize - d.padding as isize;
                        if oy < 0 || oy >= oh as isize {
                            continue;
                        }
                        for kx in 0..d.kw {
                            let ox = (ix * d.stride + kx) as isize - d.padding as isize;
                            if ox < 0 || ox >= ow as isize {
                                continue;
                            }
                            let o = ((b * oh + oy as usize) * ow + ox as usize) * d.cout;
                            for ci in 0..d.cin {
                                let xv = x[((b * d.in_h + iy) * d.in_w + ix) * d.cin + ci] as f64;
                                for co in 0..d.cout {
                                    let wv = w[((ci * d.cout + co) * d.kh + ky) * d.kw + kx];
                                    acc[o + co] += xv * wv as f64;
                                }
                            }
                        }
                    }
                }
            }
        }
        acc.chunks_exact(d.cout)
            .flat_map(|row| {
                row.iter().enumerate().map(|(co, &v)| {
                    let v = v + bias.map_or(0.0, |b| b[co] as f64);
                    (if d.relu { v.max(0.0) } else { v }) as f32
                })
            })
            .collect()
    }
}
