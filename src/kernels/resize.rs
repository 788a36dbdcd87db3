//! Bicubic resize of a channels-last grid with torch's semantics (align_corners=False,
//! a = −0.75, border-clamped taps, no antialias) — used to interpolate position embeddings.

use super::{check_f32, check_numel, check_u32, grid, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/resize.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/resize.wgsl");

const BINDINGS: &[Access] = &[Access::Uniform, Access::ReadWrite, Access::Read];
const SPEC: KernelSpec = KernelSpec {
    family: "resize",
    source: SOURCE,
    entry: "bicubic",
    bindings: BINDINGS,
};
const SPEC_AA: KernelSpec = KernelSpec {
    family: "resize",
    source: SOURCE,
    entry: "bicubic_aa",
    bindings: BINDINGS,
};

/// How output coordinates map to input coordinates: `src = (dst + 0.5) · scale − 0.5`.
/// torch uses `in / out` when called with `size=`, `1 / scale_factor` when called with
/// `scale_factor=` (older transformers DINOv2 did the latter).
#[derive(Clone, Copy, Debug)]
pub struct ResizeDesc {
    /// Input grid height (cells).
    pub h_in: usize,
    /// Input grid width (cells).
    pub w_in: usize,
    /// Output grid height (cells).
    pub h_out: usize,
    /// Output grid width (cells).
    pub w_out: usize,
    /// Channels per cell (the innermost dimension).
    pub channels: usize,
    /// Input rows per output row (`scale` of the mapping above).
    pub scale_h: f32,
    /// Input columns per output column.
    pub scale_w: f32,
    /// torch's `antialias=True` path (a = −0.5, truncated and renormalised taps).
    pub antialias: bool,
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
            antialias: false,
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
    plan.dispatch(
        if d.antialias { &SPEC_AA } else { &SPEC },
        &[],
        &p,
        &[out, src],
        g,
    )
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

    /// torch's antialias window: (first tap, weights normalised to sum 1) for output `i`.
    fn aa_taps(scale: f64, i: usize, size: usize) -> (usize, Vec<f64>) {
        let filter = |x: f64| {
            let (a, ax) = (-0.5, x.abs());
            if ax < 1.0 {
                ((a + 2.0) * ax - (a + 3.0)) * ax * ax + 1.0
            } else if ax < 2.0 {
                ((a * ax - 5.0 * a) * ax + 8.0 * a) * ax - 4.0 * a
            } else {
                0.0
            }
        };
        let support = if scale >= 1.0 { 2.0 * scale } else { 2.0 };
        let inv = if scale >= 1.0 { 1.0 / scale } else { 1.0 };
        let center = scale * (i as f64 + 0.5);
        let first = ((center - support + 0.5) as i64).max(0) as usize;
        let last = ((center + support + 0.5) as i64)
            .min(size as i64)
            .max(first as i64) as usize;
        let w: Vec<f64> = (first..last)
            .map(|j| filter((j as f64 - center + 0.5) * inv))
            .collect();
        let total: f64 = w.iter().sum();
        (
            first,
            if total != 0.0 {
                w.iter().map(|x| x / total).collect()
            } else {
                w
            },
        )
    }

    /// Bicubic resize of `src` [h_in, w_in, C] (either path, per `d.antialias`):
    /// [`bicubic_f64`] rounded.
    pub fn bicubic(d: &ResizeDesc, src: &[f32]) -> Vec<f32> {
        let src: Vec<f64> = src.iter().map(|&x| x as f64).collect();
        bicubic_f64(d, &src).into_iter().map(|x| x as f32).collect()
    }

    /// [`bicubic`] in f64 throughout (the reference for the backward's central differences).
    pub fn bicubic_f64(d: &ResizeDesc, src: &[f64]) -> Vec<f64> {
        if d.antialias {
            let mut out = vec![0.0; d.h_out * d.w_out * d.channels];
            for oy in 0..d.h_out {
                let (y0, wy) = aa_taps(d.scale_h as f64, oy, d.h_in);
                for ox in 0..d.w_out {
                    let (x0, wx) = aa_taps(d.scale_w as f64, ox, d.w_in);
                    for c in 0..d.channels {
                        let mut acc = 0.0;
                        for (a, wya) in wy.iter().enumerate() {
                            for (b, wxb) in wx.iter().enumerate() {
                                acc +=
                                    wya * wxb * src[((y0 + a) * d.w_in + x0 + b) * d.channels + c];
                            }
                        }
                        out[(oy * d.w_out + ox) * d.channels + c] = acc;
                    }
                }
            }
            return out;
        }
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
                            acc += wya * wxb * src[(yy * d.w_in + xx) * d.channels + c];
                        }
                    }
                    out[(oy * d.w_out + ox) * d.channels + c] = acc;
                }
            }
        }
        out
    }
}
