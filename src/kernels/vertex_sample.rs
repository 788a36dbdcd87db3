//! WiLoR's camera conventions and its vertex-feature sampling (rolpotamias/WiLoR
//! `wilor/models/heads/refinement_net.py`, `wilor/models/wilor.py`), channels-last.
//!
//! A weak-perspective camera `(s, tx, ty)` of an `R`-pixel image with focal `f` (WiLoR:
//! `f = 5000`) is the translation `t = (tx, ty, 2f / (R·s + 1e-9))` seen by a pinhole of focal
//! `f / R` with its principal point at 0:
//!
//! * [`cam_translation`]: `cam` [n, 3] → `t` [n, 3] (WiLoR's `pred_cam_t` with R = 256; unlike
//!   `kernels::camera::cam_to_translation`, no floor on `s`, WiLoR's `+ 1e-9` instead);
//! * [`project_weak`]: points [B, N, 3] → `(u, v) = (f/R)·(x + tx, y + ty)/(z + tz)` [B, N, 2]
//!   (WiLoR's `pred_keypoints_2d`, R = 256);
//! * [`sample_max`]: the refinement net's `sample_joint_features(...).max(1)` for one feature
//!   map [B, H, W, C] channels-last: R = H (the map's height), every vertex projected to
//!   `(u, v)`, the map sampled there by `grid_sample(bilinear, padding_mode='zeros',
//!   align_corners=True)` at `(u/(W−1)·2−1, v/(H−1)·2−1)` — which is pixel `(u, v)` itself,
//!   pixel centres at integers, each of the four taps outside the map reading 0 — and the
//!   maximum over the vertices, per channel, written to `out[b, off + c]` of an
//!   `[B, out_stride]` buffer (so the three scales concatenate in place).

use super::{check_extent, check_f32, check_numel, check_u32, grid, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/vertex_sample.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/vertex_sample.wgsl");

const B: &[Access] = &[
    Access::Uniform,
    Access::ReadWrite,
    Access::Read,
    Access::Read,
    Access::Read,
];

fn spec(entry: &'static str) -> KernelSpec {
    KernelSpec {
        family: "vertex_sample",
        source: SOURCE,
        entry,
        bindings: B,
    }
}

/// lavapipe ends a loop silently after 65,535 iterations: [`sample_max`]'s loop over the
/// points stays below that.
pub const MAX_POINTS: usize = 65_535;

/// WiLoR's `+ 1e-9` in `2f / (R·s + 1e-9)`.
pub const CAM_EPS: f64 = 1e-9;

fn check_camera(focal: f32, res: f32) -> Result<()> {
    if !(focal.is_finite() && focal > 0.0 && res.is_finite() && res > 0.0) {
        return Err(Error::Invalid(format!(
            "WiLoR camera: focal {focal} and resolution {res} must be positive and finite"
        )));
    }
    Ok(())
}

fn check_cams(plan: &PlanBuilder, cam: Value, batch: usize) -> Result<()> {
    check_f32(plan, cam, "weak-perspective camera")?;
    check_numel(
        plan,
        cam,
        &format!("weak-perspective cameras [{batch}, 3]"),
        batch * 3,
    )
}

#[allow(clippy::too_many_arguments)]
fn params(
    batch: usize,
    n: usize,
    h: usize,
    w: usize,
    c: usize,
    out_stride: usize,
    out_off: usize,
    total: usize,
    focal: f32,
    res: f32,
) -> Result<Vec<u8>> {
    let u = check_u32;
    Ok(words(&[
        u("batch", batch)?,
        u("points", n)?,
        u("map height", h)?,
        u("map width", w)?,
        u("channels", c)?,
        u("output row stride", out_stride)?,
        u("output offset", out_off)?,
        u("invocations", total)?,
        focal.to_bits(),
        res.to_bits(),
        0,
        0,
    ]))
}

/// `cam` [n, 3] → `out` [n, 3] = `(tx, ty, 2·focal / (res·s + 1e-9))`.
pub fn cam_translation(
    plan: &mut PlanBuilder,
    cam: Value,
    focal: f32,
    res: f32,
    out: Value,
) -> Result<()> {
    check_camera(focal, res)?;
    let n = numel(plan, cam);
    if n % 3 != 0 || n == 0 {
        return Err(Error::shape(
            format!("weak-perspective cameras `{}`", plan.name(cam)),
            "[n, 3]",
            format!("{:?}", plan.shape(cam)),
        ));
    }
    check_cams(plan, cam, n / 3)?;
    check_numel(plan, out, "camera translations", n)?;
    let p = params(n / 3, 1, 1, 1, 1, 0, 0, n / 3, focal, res)?;
    let g = grid(plan, n / 3, 64)?;
    plan.dispatch(&spec("cam_translation"), &[], &p, &[out, cam, cam, cam], g)
}

/// `points` [batch, N, 3] and `cam` [batch, 3] → `out` [batch, N, 2], WiLoR's projection at
/// resolution `res` (see the module doc).
pub fn project_weak(
    plan: &mut PlanBuilder,
    batch: usize,
    points: Value,
    cam: Value,
    focal: f32,
    res: f32,
    out: Value,
) -> Result<()> {
    check_camera(focal, res)?;
    check_f32(plan, points, "points")?;
    let np = numel(plan, points);
    if batch == 0 || np == 0 || np % (3 * batch) != 0 {
        return Err(Error::shape(
            format!("points `{}` of {batch} image(s)", plan.name(points)),
            format!("[{batch}, N, 3]"),
            format!("{:?}", plan.shape(points)),
        ));
    }
    let total = np / 3;
    check_cams(plan, cam, batch)?;
    check_numel(plan, out, "projected points", total * 2)?;
    let p = params(batch, total / batch, 1, 1, 1, 0, 0, total, focal, res)?;
    let g = grid(plan, total, 64)?;
    plan.dispatch(
        &spec("project_weak"),
        &[],
        &p,
        &[out, cam, points, points],
        g,
    )
}

/// One feature map's sampling: see [`sample_max`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SampleDesc {
    /// Images.
    pub batch: usize,
    /// Points (vertices) per image.
    pub points: usize,
    /// Map rows H (also the camera's resolution R).
    pub h: usize,
    /// Map columns W.
    pub w: usize,
    /// Channels C.
    pub c: usize,
    /// Row stride of the output `[batch, out_stride]`.
    pub out_stride: usize,
    /// First output column written (`out_off + C ≤ out_stride`).
    pub out_off: usize,
}

impl SampleDesc {
    /// Checks every field, naming the one at fault.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Invalid(format!("vertex sample_max: {m}")));
        for (name, v) in [
            ("batch", self.batch),
            ("points", self.points),
            ("c", self.c),
        ] {
            if v == 0 {
                return bad(format!("`{name}` is 0"));
            }
        }
        if self.h < 2 || self.w < 2 {
            return bad(format!(
                "map {}×{}: align_corners sampling divides by H − 1 and W − 1, both must be ≥ 1",
                self.h, self.w
            ));
        }
        if self.points > MAX_POINTS {
            return bad(format!(
                "{} points exceed the {MAX_POINTS} one invocation loops over",
                self.points
            ));
        }
        if self.out_off + self.c > self.out_stride {
            return bad(format!(
                "columns {}..{} do not fit the output row of {}",
                self.out_off,
                self.out_off + self.c,
                self.out_stride
            ));
        }
        Ok(())
    }
}

/// `feat` [batch, H, W, C] channels-last, `points` [batch, N, 3], `cam` [batch, 3] →
/// `out[b, out_off + c]` = max over the points of the bilinear sample of channel c at the
/// point's projection (R = H, see the module doc); other columns of `out` are left alone.
pub fn sample_max(
    plan: &mut PlanBuilder,
    d: &SampleDesc,
    feat: Value,
    points: Value,
    cam: Value,
    focal: f32,
    out: Value,
) -> Result<()> {
    d.validate()?;
    check_camera(focal, d.h as f32)?;
    check_f32(plan, feat, "feature map")?;
    check_f32(plan, points, "points")?;
    check_f32(plan, out, "sampled features")?;
    check_numel(
        plan,
        feat,
        &format!("feature map [{}, {}, {}, {}]", d.batch, d.h, d.w, d.c),
        d.batch * d.h * d.w * d.c,
    )?;
    check_numel(
        plan,
        points,
        &format!("points [{}, {}, 3]", d.batch, d.points),
        d.batch * d.points * 3,
    )?;
    check_cams(plan, cam, d.batch)?;
    check_extent(
        plan,
        out,
        "sampled features",
        (d.batch - 1) * d.out_stride + d.out_off + d.c - 1,
    )?;
    let total = d.batch * d.c;
    let p = params(
        d.batch,
        d.points,
        d.h,
        d.w,
        d.c,
        d.out_stride,
        d.out_off,
        total,
        focal,
        d.h as f32,
    )?;
    let g = grid(plan, total, 64)?;
    plan.dispatch(&spec("sample_max"), &[], &p, &[out, cam, points, feat], g)
}

/// CPU twins (f64), written as WiLoR's code computes: translation, projection, the
/// normalisation to [−1, 1] and grid_sample's unnormalisation.
pub mod cpu {
    use super::{SampleDesc, CAM_EPS};

    /// `(tx, ty, 2f / (res·s + 1e-9))`.
    pub fn cam_translation(cam: [f64; 3], focal: f64, res: f64) -> [f64; 3] {
        [cam[1], cam[2], 2.0 * focal / (res * cam[0] + CAM_EPS)]
    }

    /// One point's `(u, v)` at resolution `res`.
    pub fn project_weak(p: [f64; 3], cam: [f64; 3], focal: f64, res: f64) -> [f64; 2] {
        let t = cam_translation(cam, focal, res);
        let f = focal / res;
        let z = p[2] + t[2];
        [f * (p[0] + t[0]) / z, f * (p[1] + t[1]) / z]
    }

    /// `grid_sample(bilinear, zeros, align_corners=True)` of channel `c` of one channels-last
    /// map at normalised `(gx, gy)`.
    pub fn grid_sample(
        map: &[f32],
        h: usize,
        w: usize,
        ch: usize,
        c: usize,
        gx: f64,
        gy: f64,
    ) -> f64 {
        let x = (gx + 1.0) / 2.0 * (w - 1) as f64;
        let y = (gy + 1.0) / 2.0 * (h - 1) as f64;
        if !(x.is_finite() && y.is_finite()) {
            return 0.0;
        }
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let tap = |xi: f64, yi: f64| -> f64 {
            if xi < 0.0 || yi < 0.0 || xi >= w as f64 || yi >= h as f64 {
                0.0
            } else {
                map[((yi as usize) * w + xi as usize) * ch + c] as f64
            }
        };
        (1.0 - fy) * ((1.0 - fx) * tap(x0, y0) + fx * tap(x0 + 1.0, y0))
            + fy * ((1.0 - fx) * tap(x0, y0 + 1.0) + fx * tap(x0 + 1.0, y0 + 1.0))
    }

    /// [`super::sample_max`] for every image: `feat` [B, H, W, C], `points` [B, N, 3], `cam`
    /// [B, 3] → `out[b·out_stride + out_off + c]`.
    pub fn sample_max(
        d: &SampleDesc,
        feat: &[f32],
        points: &[f32],
        cam: &[f32],
        focal: f64,
        out: &mut [f32],
    ) {
        let (h, w, ch) = (d.h, d.w, d.c);
        for b in 0..d.batch {
            let cm = [
                cam[3 * b] as f64,
                cam[3 * b + 1] as f64,
                cam[3 * b + 2] as f64,
            ];
            let map = &feat[b * h * w * ch..(b + 1) * h * w * ch];
            let grid: Vec<[f64; 2]> = (0..d.points)
                .map(|k| {
                    let o = 3 * (b * d.points + k);
                    let p = [points[o] as f64, points[o + 1] as f64, points[o + 2] as f64];
                    let uv = project_weak(p, cm, focal, h as f64);
                    [
                        uv[0] / (w - 1) as f64 * 2.0 - 1.0,
                        uv[1] / (h - 1) as f64 * 2.0 - 1.0,
                    ]
                })
                .collect();
            for c in 0..ch {
                let m = grid
                    .iter()
                    .map(|g| grid_sample(map, h, w, ch, c, g[0], g[1]))
                    .fold(f64::NEG_INFINITY, f64::max);
                out[b * d.out_stride + d.out_off + c] = m as f32;
            }
        }
    }
}
