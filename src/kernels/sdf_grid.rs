//! Penetration against a precomputed signed-distance grid, sampled trilinearly: the cheap
//! per-step form of [`sdf`](super::sdf)'s brute-force distance for a rigid object whose shape
//! does not change during a fit (build the grid once in the object's frame, sample it every
//! step).
//!
//! Build a grid with [`GridSpec::around`] and [`GridSpec::node_points`], run
//! [`sdf::signed_distance`](super::sdf::signed_distance) on the node points, and pass its
//! [nx·ny·nz, 4] output to [`penetration`].

use super::{check_f32, check_numel, check_u32, grid as workgroups, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/sdf_grid.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/sdf_grid.wgsl");

/// The largest grid, in nodes (64 MiB of [node, 4] f32).
pub const MAX_NODES: usize = 1 << 22;

use Access::{Read as R, ReadWrite as W, Uniform as U};
const PENETRATION: KernelSpec = KernelSpec {
    family: "sdf_grid",
    source: SOURCE,
    entry: "penetration",
    bindings: &[U, W, W, R, R],
};

/// A regular grid of nodes: node (i, j, k) sits at `origin + pitch · (i, j, k)` (metres); nodes
/// are numbered x fastest, `i + nx · (j + ny · k)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridSpec {
    /// Position of node (0, 0, 0), metres.
    pub origin: [f32; 3],
    /// Node spacing, metres.
    pub pitch: f32,
    /// Nodes along x, y, z (each at least 2).
    pub dims: [usize; 3],
}

impl GridSpec {
    /// Covers the bounding box of `vertices` [V, 3] (metres) grown by `margin` metres on every
    /// side, at `pitch` metres: node 0 sits at the grown box's low corner and the last node
    /// along each axis at or beyond its high corner (to within 10⁻⁶ pitch).
    /// Errors on empty or non-finite vertices, a non-positive pitch, a negative margin, or a
    /// grid of more than [`MAX_NODES`] nodes.
    pub fn around(vertices: &[f32], margin: f32, pitch: f32) -> Result<GridSpec> {
        if vertices.is_empty() || vertices.len() % 3 != 0 {
            return Err(Error::shape(
                "grid vertices",
                "[V ≥ 1, 3] (a non-empty multiple of 3 values)",
                format!("{} values", vertices.len()),
            ));
        }
        if let Some(i) = vertices.iter().position(|v| !v.is_finite()) {
            return Err(Error::Invalid(format!(
                "grid vertices: vertex {} has a non-finite coordinate {}",
                i / 3,
                vertices[i]
            )));
        }
        if !(pitch.is_finite() && pitch > 0.0) {
            return Err(Error::Invalid(format!(
                "grid pitch must be a positive number of metres, got {pitch}"
            )));
        }
        if !(margin.is_finite() && margin >= 0.0) {
            return Err(Error::Invalid(format!(
                "grid margin must be a non-negative number of metres, got {margin}"
            )));
        }
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for v in vertices.chunks_exact(3) {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k] as f64);
                hi[k] = hi[k].max(v[k] as f64);
            }
        }
        let (m, h) = (margin as f64, pitch as f64);
        let mut cells = [0f64; 3];
        for k in 0..3 {
            lo[k] -= m;
            // A hair below the exact ratio, so that f32 noise in an exact multiple of the
            // pitch does not add a whole cell.
            cells[k] = ((hi[k] + m - lo[k]) / h - 1e-6).ceil().max(1.0);
        }
        let nodes: f64 = cells.iter().map(|c| c + 1.0).product();
        if nodes > MAX_NODES as f64 {
            return Err(Error::Invalid(format!(
                "a grid at pitch {pitch} m over the box {lo:?} + {:?} m would have {} × {} × {} \
                 nodes, over the limit of {MAX_NODES}; use a coarser pitch",
                [0, 1, 2].map(|k| hi[k] + m - lo[k]),
                cells[0] + 1.0,
                cells[1] + 1.0,
                cells[2] + 1.0
            )));
        }
        Ok(GridSpec {
            origin: lo.map(|x| x as f32),
            pitch,
            dims: cells.map(|c| c as usize + 1),
        })
    }

    /// nx · ny · nz.
    pub fn nodes(&self) -> usize {
        self.dims.iter().product()
    }

    /// Checks that the spec describes a usable grid (pitch > 0, at least 2 nodes per axis, at
    /// most [`MAX_NODES`], finite origin).
    pub fn validate(&self) -> Result<()> {
        if !(self.pitch.is_finite() && self.pitch > 0.0)
            || self.origin.iter().any(|o| !o.is_finite())
        {
            return Err(Error::Invalid(format!(
                "grid spec {self:?}: the pitch must be positive and the origin finite"
            )));
        }
        if self.dims.iter().any(|&d| d < 2)
            || self
                .dims
                .iter()
                .try_fold(1usize, |a, &d| a.checked_mul(d))
                .is_none_or(|n| n > MAX_NODES)
        {
            return Err(Error::Invalid(format!(
                "grid spec {self:?}: needs at least 2 nodes per axis and at most {MAX_NODES} in all"
            )));
        }
        Ok(())
    }

    /// Grid node positions [nx·ny·nz, 3] (metres), x fastest — the query points from which
    /// [`sdf::signed_distance`](super::sdf::signed_distance) builds the grid.
    pub fn node_points(&self) -> Vec<f32> {
        let [nx, ny, nz] = self.dims;
        let mut out = Vec::with_capacity(3 * self.nodes());
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    for (a, idx) in [i, j, k].into_iter().enumerate() {
                        out.push((self.origin[a] as f64 + self.pitch as f64 * idx as f64) as f32);
                    }
                }
            }
        }
        out
    }
}

/// Penetration of `points` [B, N, 3] (metres, in the grid's frame) into the shape of `grid`:
///
/// * `grid` — the [nx·ny·nz, 4] output of [`sdf::signed_distance`](super::sdf::signed_distance)
///   on [`GridSpec::node_points`] (column 0 = ψ, metres, positive inside; the other columns are
///   not read);
/// * `grad_out` [B, N, 3] ← weight · ∂/∂p of mean_n max(ψ̃(p), 0), ψ̃ the trilinear interpolant
///   (points outside the grid, or NaN, have no penetration and zero gradient);
/// * `losses[b · loss_stride + loss_slot]` ← weight · mean_n max(ψ̃, 0) (metres × weight); the
///   other entries of `losses` are left as they are.
///
/// One dispatch, one workgroup per hypothesis.
#[allow(clippy::too_many_arguments)]
pub fn penetration(
    plan: &mut PlanBuilder,
    spec: &GridSpec,
    batch: usize,
    grid: Value,
    points: Value,
    weight: f32,
    grad_out: Value,
    losses: Value,
    loss_stride: usize,
    loss_slot: usize,
) -> Result<()> {
    let lanes = super::hypothesis_lanes(plan);
    penetration_with_lanes(
        plan,
        spec,
        batch,
        grid,
        points,
        weight,
        grad_out,
        losses,
        loss_stride,
        loss_slot,
        lanes,
    )
}

/// [`penetration`] with an explicit number of lanes per hypothesis (a power of two in 1..=256).
#[allow(clippy::too_many_arguments)]
pub fn penetration_with_lanes(
    plan: &mut PlanBuilder,
    spec: &GridSpec,
    batch: usize,
    grid: Value,
    points: Value,
    weight: f32,
    grad_out: Value,
    losses: Value,
    loss_stride: usize,
    loss_slot: usize,
    lanes: u32,
) -> Result<()> {
    super::check_lanes(lanes)?;
    spec.validate()?;
    if batch == 0 {
        return Err(Error::Invalid(
            "grid penetration: batch must be at least 1 hypothesis".into(),
        ));
    }
    if !weight.is_finite() {
        return Err(Error::Invalid(format!(
            "grid penetration: weight must be finite, got {weight}"
        )));
    }
    for (v, role) in [
        (grid, "signed-distance grid"),
        (points, "penetration points"),
        (grad_out, "penetration gradient"),
        (losses, "losses"),
    ] {
        check_f32(plan, v, role)?;
    }
    check_numel(
        plan,
        grid,
        &format!("signed-distance grid [{} nodes, 4]", spec.nodes()),
        spec.nodes() * 4,
    )?;
    let n3 = numel(plan, points);
    if n3 == 0 || n3 % (3 * batch) != 0 {
        return Err(Error::shape(
            format!("penetration points `{}`", plan.name(points)),
            format!("[B = {batch}, N ≥ 1, 3]"),
            format!("{:?}", plan.shape(points)),
        ));
    }
    let n = n3 / (3 * batch);
    check_numel(plan, grad_out, "penetration gradient [B, N, 3]", n3)?;
    if loss_slot >= loss_stride {
        return Err(Error::Invalid(format!(
            "grid penetration: loss slot {loss_slot} must be below the loss stride {loss_stride}"
        )));
    }
    let need = (batch - 1) * loss_stride + loss_slot + 1;
    if numel(plan, losses) < need {
        return Err(Error::shape(
            format!("losses `{}`", plan.name(losses)),
            format!(
                "at least {need} elements (B = {batch}, stride {loss_stride}, slot {loss_slot})"
            ),
            format!("{:?}", plan.shape(losses)),
        ));
    }
    check_u32("penetration points B·N·3", n3)?;
    check_u32("loss index", need)?;
    let [nx, ny, nz] = spec.dims;
    let mut w = vec![
        batch as u32,
        n as u32,
        nx as u32,
        ny as u32,
        nz as u32,
        loss_stride as u32,
        loss_slot as u32,
        0,
    ];
    w.extend(spec.origin.map(f32::to_bits));
    w.extend([spec.pitch.to_bits(), weight.to_bits(), 0, 0, 0]);
    let g = workgroups(plan, batch, 1)?;
    plan.dispatch(
        &PENETRATION,
        &[("WG", lanes as f64)],
        &words(&w),
        &[grad_out, losses, grid, points],
        g,
    )
}

/// CPU twins (f64).
pub mod cpu {
    use super::GridSpec;

    /// ψ̃(p) and ∇ψ̃(p) (per metre) from the ψ column of `grid` [nodes, 4]; `None` outside the
    /// grid.
    pub fn sample(spec: &GridSpec, grid: &[f32], p: [f64; 3]) -> Option<(f64, [f64; 3])> {
        let [nx, ny, _] = spec.dims;
        let h = spec.pitch as f64;
        let mut c = [0usize; 3];
        let mut f = [0f64; 3];
        for k in 0..3 {
            let u = (p[k] - spec.origin[k] as f64) / h;
            let top = (spec.dims[k] - 1) as f64;
            if !(0.0..=top).contains(&u) {
                return None;
            }
            c[k] = (u.floor() as usize).min(spec.dims[k] - 2);
            f[k] = u - c[k] as f64;
        }
        let v = |dx: usize, dy: usize, dz: usize| {
            grid[4 * ((c[2] + dz) * ny * nx + (c[1] + dy) * nx + c[0] + dx)] as f64
        };
        let mix = |a: f64, b: f64, t: f64| a * (1.0 - t) + b * t;
        let x00 = mix(v(0, 0, 0), v(1, 0, 0), f[0]);
        let x10 = mix(v(0, 1, 0), v(1, 1, 0), f[0]);
        let x01 = mix(v(0, 0, 1), v(1, 0, 1), f[0]);
        let x11 = mix(v(0, 1, 1), v(1, 1, 1), f[0]);
        let (y0, y1) = (mix(x00, x10, f[1]), mix(x01, x11, f[1]));
        let dx0 = mix(v(1, 0, 0) - v(0, 0, 0), v(1, 1, 0) - v(0, 1, 0), f[1]);
        let dx1 = mix(v(1, 0, 1) - v(0, 0, 1), v(1, 1, 1) - v(0, 1, 1), f[1]);
        Some((
            mix(y0, y1, f[2]),
            [
                mix(dx0, dx1, f[2]) / h,
                mix(x10 - x00, x11 - x01, f[2]) / h,
                (y1 - y0) / h,
            ],
        ))
    }

    /// One hypothesis: `points` [N, 3] → (weight · mean max(ψ̃, 0), its gradient [N, 3]).
    pub fn penetration(
        spec: &GridSpec,
        grid: &[f32],
        points: &[f64],
        weight: f64,
    ) -> (f64, Vec<f64>) {
        let n = (points.len() / 3) as f64;
        let mut loss = 0.0;
        let mut grad = vec![0.0; points.len()];
        for (q, g) in points.chunks_exact(3).zip(grad.chunks_exact_mut(3)) {
            if let Some((psi, d)) = sample(spec, grid, [q[0], q[1], q[2]]) {
                if psi > 0.0 {
                    loss += psi;
                    for k in 0..3 {
                        g[k] = weight * d[k] / n;
                    }
                }
            }
        }
        (weight * loss / n, grad)
    }
}
