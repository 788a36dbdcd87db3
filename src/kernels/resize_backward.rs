//! Backward of [`super::resize::bicubic`]'s plain path (torch `interpolate(mode="bicubic",
//! align_corners=False)`, no antialias — as DINOv2 interpolates its position embeddings):
//! `d_out` [h_out, w_out, C] → `d_src` [h_in, w_in, C], for the same [`ResizeDesc`].
//!
//! A gather: each source element sums the outputs whose 4 × 4 taps (clamped to the border,
//! as the forward clamps them) land on it; the contiguous range of such outputs is found by
//! binary search on the forward's own coordinate expression, so loops are bounded by the
//! outputs that actually touch the pixel (all of a row's outputs only when the mapping clamps
//! them all onto one border pixel). No atomics: bit-identical runs.

use super::resize::ResizeDesc;
use super::{check_f32, check_numel, check_u32, grid, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/resize_backward.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/resize_backward.wgsl");

const SPEC: KernelSpec = KernelSpec {
    family: "resize_backward",
    source: SOURCE,
    entry: "bicubic_backward",
    bindings: &[Access::Uniform, Access::ReadWrite, Access::Read],
};

/// `d_out` [h_out, w_out, C] (∂L/∂ of [`super::resize::bicubic`]'s output) → `d_src`
/// [h_in, w_in, C]. The antialiased path has no backward yet: an error.
pub fn bicubic_backward(
    plan: &mut PlanBuilder,
    d: &ResizeDesc,
    d_out: Value,
    d_src: Value,
) -> Result<()> {
    if d.antialias {
        return Err(Error::Invalid(
            "bicubic resize backward: the antialiased path (antialias = true) has no backward"
                .into(),
        ));
    }
    if d.h_in == 0 || d.w_in == 0 || d.h_out == 0 || d.w_out == 0 || d.channels == 0 {
        return Err(Error::Invalid(format!(
            "bicubic resize backward of an empty grid {}×{}×{} → {}×{}",
            d.h_in, d.w_in, d.channels, d.h_out, d.w_out
        )));
    }
    for (what, s) in [("scale_h", d.scale_h), ("scale_w", d.scale_w)] {
        if !(s.is_finite() && s > 0.0) {
            return Err(Error::Invalid(format!(
                "bicubic resize backward: {what} = {s} must be finite and positive"
            )));
        }
    }
    check_f32(plan, d_out, "resize output gradient")?;
    check_f32(plan, d_src, "resize input gradient")?;
    let u = check_u32;
    check_numel(
        plan,
        d_out,
        "resize output gradient",
        d.h_out * d.w_out * d.channels,
    )?;
    u("output gradient elements", d.h_out * d.w_out * d.channels)?;
    let n = d.h_in * d.w_in * d.channels;
    check_numel(plan, d_src, "resize input gradient", n)?;
    let p = words(&[
        u("h_in", d.h_in)?,
        u("w_in", d.w_in)?,
        u("h_out", d.h_out)?,
        u("w_out", d.w_out)?,
        u("channels", d.channels)?,
        u("elements", n)?,
        d.scale_h.to_bits(),
        d.scale_w.to_bits(),
    ]);
    let g = grid(plan, n, 256)?;
    plan.dispatch(&SPEC, &[], &p, &[d_src, d_out], g)
}

/// CPU twin (f64): the adjoint of `resize::cpu::bicubic_f64`'s plain path, its loops with
/// every product sent back to the source pixel it read (a scatter; the order is fixed on the
/// CPU). The Keys weights are written out again here, not borrowed from the forward.
pub mod cpu {
    use super::ResizeDesc;

    fn keys(t: f64) -> [f64; 4] {
        const A: f64 = -0.75;
        let near = |x: f64| ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0;
        let far = |x: f64| ((A * x - 5.0 * A) * x + 8.0 * A) * x - 4.0 * A;
        [far(t + 1.0), near(t), near(1.0 - t), far(2.0 - t)]
    }

    /// `d_out` [h_out, w_out, C] → `d_src` [h_in, w_in, C] (plain path; `d.antialias` is
    /// ignored).
    pub fn bicubic_backward(d: &ResizeDesc, d_out: &[f64]) -> Vec<f64> {
        let mut d_src = vec![0.0; d.h_in * d.w_in * d.channels];
        let clamp = |i: i64, n: usize| i.clamp(0, n as i64 - 1) as usize;
        for oy in 0..d.h_out {
            let ry = d.scale_h as f64 * (oy as f64 + 0.5) - 0.5;
            let (iy, wy) = (ry.floor() as i64, keys(ry - ry.floor()));
            for ox in 0..d.w_out {
                let rx = d.scale_w as f64 * (ox as f64 + 0.5) - 0.5;
                let (ix, wx) = (rx.floor() as i64, keys(rx - rx.floor()));
                for c in 0..d.channels {
                    let g = d_out[(oy * d.w_out + ox) * d.channels + c];
                    for (a, wya) in wy.iter().enumerate() {
                        let yy = clamp(iy - 1 + a as i64, d.h_in);
                        for (b, wxb) in wx.iter().enumerate() {
                            let xx = clamp(ix - 1 + b as i64, d.w_in);
                            d_src[(yy * d.w_in + xx) * d.channels + c] += wya * wxb * g;
                        }
                    }
                }
            }
        }
        d_src
    }
}
