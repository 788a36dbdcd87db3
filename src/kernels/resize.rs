//! Bicubic resize of a channels-last grid with torch's semantics (align_corners=False,
//! a = −0.75, border-clamped taps, no antialias) — used to interpolate position embeddings.

use super::{check_f32, check_numel, check_u32, grid, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/resize.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/resize.wgsl");

const SPEC: KernelSpec = KernelSpec {
    family: "resize",
    source: SOURCE,
    entry: "bicubic",
    bindings: &[Access::Uniform, Access::ReadWrite, Access::Read],
};

/// How output coordinates map to input coordinates: `src = (dst + 0.5) · scale − 0.5`.
/// torch uses `in / out` when called with `size=`, `1 / scale_factor` when called with
/// `scale_factor=` (older transformers DINOv2 did the latter).
#[derive(Clone, Copy, Debug)]
pub struct ResizeDesc {
    pub h_in: usize,
    pub w_in: usize,
    pub h_out: usize,
    pub w_out: usize,
    pub channels: usize,
    pub scale_h: f32,
    pub scale_w: f32,
}

impl ResizeDesc {
    /// torch `interpolate(size=(h_out, w_out))`.
    pub fn to_size(
        h_in: usize,
        w_in: usize,
        h_out: usize,
        w_out: usize,
        channels: usize,
    ) -> ResizeDesc {
        ResizeDesc {
            h_in,
            w_in,
            h_out,
            w_out,
            channels,
            scale_h: h_in as f32 / h_out as f32,
            scale_w: w_in as f32 / w_out as f32,
        }
    }
}

/// `src` [h_in, w_in, C] → `out` [h_out, w_out, C].
pub fn bicubic(plan: &mut PlanBuilder, d: &ResizeDesc, src: Value, out: Value) -> Result<()> {
    check_f32(plan, src, "resize input")?;
    if d.h_in == 0 || d.w_in == 0 || d.channels == 0 {
        return Err(Error::Invalid(format!(
            "bicubic resize of an empty grid {}×{}×{}",
            d.h_in, d.w_in, d.channels
        )));
    }
    check_numel(plan, src, "resize input", d.h_in * d.w_in * d.channels)?;
    let n = d.h_out * d.w_out * d.channels;
    check_numel(plan, out, "resize output", n)?;
    let u = check_u32;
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
    plan.dispatch(&SPEC, &[], &p, &[out, src], g)
}

/// CPU twin (f64).
pub mod cpu {
    use super::ResizeDesc;

    const A: f64 = -0.75;
    fn c1(x: f64) -> f64 {
        ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0
    }
    fn c2(x: f64) -> f64 {
        ((A * x - 5.0 * A) * x + 8.0 * A) * x - 4.0 * A
    }
    fn taps(real: f64) -> (i64, [f64; 4]) {
        let f = real.floor();
        let t = real - f;
        (f as i64, [c2(t + 1.0), c1(t), c1(1.0 - t), c2(2.0 - t)])
    }

    /// Bicubic resize of `src` [h_in, w_in, C].
    pub fn bicubic(d: &ResizeDesc, src: &[f32]) -> Vec<f32> {
        let mut out = vec![0.0; d.h_out * d.w_out * d.channels];
        for oy in 0..d.h_out {
            let (iy, wy) = taps(d.scale_h as f64 * (oy as f64 + 0.5) - 0.5);
            for ox in 0..d.w_out {
                let (ix, wx) = taps(d.scale_w as f64 * (ox as f64 + 0.5) - 0.5);
                for c in 0..d.channels {
                    let mut acc = 0.0;
                    for (a, wya) in wy.iter().enumerate() {
                        let yy = (iy - 1 + a as i64).clamp(0, d.h_in as i64 - 1) as usize;
                        for (b, wxb) in wx.iter().enumerate() {
                            let xx = (ix - 1 + b as i64).clamp(0, d.w_in as i64 - 1) as usize;
                            acc += wya * wxb * src[(yy * d.w_in + xx) * d.channels + c] as f64;
                        }
                    }
                    out[(oy * d.w_out + ox) * d.channels + c] = acc as f32;
                }
            }
        }
        out
    }
}
