//! Published EC-fit's SDF collision loss (`src/utils/sdf/sdf/sdf_loss.py`, `SDFLoss` with its
//! CUDA grid builder `csrc/sdf_cuda_kernel.cu`), for B hypotheses of moving points P against
//! one fixed mesh M (the "grid mesh": the hand in stage 2, the object in stage 3).
//!
//! * **The cube.** lo, hi = per-axis min and max of M's vertices; c = (lo + hi) / 2 and
//!   h = (1 + scale_factor) · ½ · max_axis(hi − lo) (metres; EC-fit uses scale_factor 0.2 in
//!   stage 2 and 0.01 in stage 3). A point p has normalised coordinates u = (p − c) / h; M lies
//!   in [−1, 1]³.
//! * **The grid φ** of G³ values (G = [`GRID_SIZE`] = 32), x fastest (`i + G (j + G k)`, torch's
//!   `[D, H, W]` order with x along W): value (i, j, k) is the distance (normalised units) from
//!   q = −1 + (idx + ½) dx, dx = 2 / (G − 1), to M if q is inside M, else 0.
//! * **The half-cell shift, reproduced on purpose.** φ is *computed* at −1 + (i + ½) dx but
//!   *sampled* by `grid_sample(align_corners=True)` as if value i sat at −1 + i dx; so φ(p) is
//!   the trilinear sample at index x = (u + 1)(G − 1) / 2 with zero padding (corners outside
//!   [0, G − 1] contribute 0; a point at x ∉ [−1, G) samples nothing).
//! * **The loss** per hypothesis: ρ = (φ / r)² / ((φ / r)² + 1), r = [`ROBUSTIFIER`] = 1,
//!   S = Σ_p ρ(φ(p)), loss = S² — and exactly 0, with a zero gradient, when the axis-aligned
//!   boxes of M's vertices and of the hypothesis's points do not overlap (EC-fit's
//!   `check_overlap`: touching boxes overlap).
//! * **The gradient** per point: 2 S ρ'(φ) ∇φ, ∇φ the gradient of the zero-padded trilinear
//!   interpolant over the cell ⌊x⌋ (grid_sample's backward), per metre: ∂x/∂p = (G − 1) / (2h).
//!
//! **The inside test differs from EC-fit's.** EC-fit counts the crossings of the ray from q
//! towards (−1, −1, −1) with M's triangles (Möller–Trumbore, |det| < 10⁻⁶ skipped) and calls q
//! inside on an odd count; [`build`] reuses [`sdf::signed_distance`](super::sdf), inside ⇔
//! generalised winding number > ½. For a closed, consistently oriented, non-self-intersecting
//! mesh the two agree except on degenerate rays (through an edge or a vertex, counted twice or
//! not at all; nearly in a face's plane), where ray parity is wrong and the winding number is
//! not; for open meshes the winding number degrades gracefully and ray parity does not
//! ([`cpu::build_ray_parity`] is EC-fit's rule, for comparison). The distances are the same
//! (exact point–triangle distance; EC-fit's Bridson clamp is exact too), computed in metres at
//! c + h q and divided by h instead of in normalised units: equal up to rounding.
//!
//! Use: [`CollisionGrid::new`] on the host from M's vertices, [`build`] once per stage (one
//! submit), then [`collision`] every step (one dispatch).

use super::{check_f32, check_numel, check_u32, grid as workgroups, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, Gpu, KernelSpec, PlanBuilder, Tensor, Value};

/// `shaders/collision.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/collision.wgsl");

/// EC-fit's grid size (`SDFLoss(grid_size=32)`).
pub const GRID_SIZE: usize = 32;

/// The largest grid size [`CollisionGrid::with_size`] accepts (128³ nodes, 32 MiB of signed
/// distances while building).
pub const MAX_GRID_SIZE: usize = 128;

/// EC-fit's robustifier r in ρ = (φ/r)² / ((φ/r)² + 1).
pub const ROBUSTIFIER: f64 = 1.0;

use Access::{Read as R, ReadWrite as W, Uniform as U, Unused as X};
const FINISH: KernelSpec = KernelSpec {
    family: "collision",
    source: SOURCE,
    entry: "collision_grid",
    bindings: &[U, W, X, X, R],
};
const LOSS: KernelSpec = KernelSpec {
    family: "collision",
    source: SOURCE,
    entry: "collision_loss",
    bindings: &[U, W, W, R, R],
};

/// The cube and grid of EC-fit's collision loss for one fixed mesh M (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CollisionGrid {
    /// c, the centre of M's vertex box, metres.
    pub center: [f32; 3],
    /// h, the half-side of the cube, metres.
    pub half: f32,
    /// G, grid values per axis.
    pub size: usize,
    /// Per-axis minimum of M's vertices, metres (the box of the overlap test).
    pub lo: [f32; 3],
    /// Per-axis maximum of M's vertices, metres.
    pub hi: [f32; 3],
    /// The scale factor h was made with (0.2 in EC-fit's stage 2, 0.01 in stage 3).
    pub scale_factor: f32,
}

impl CollisionGrid {
    /// The cube of EC-fit for `vertices` [V, 3] (metres) at `scale_factor`, with a
    /// [`GRID_SIZE`]³ grid.
    pub fn new(vertices: &[f32], scale_factor: f32) -> Result<CollisionGrid> {
        CollisionGrid::with_size(vertices, scale_factor, GRID_SIZE)
    }

    /// [`CollisionGrid::new`] with `size` values per axis (2..=[`MAX_GRID_SIZE`]). Errors on
    /// empty, ragged or non-finite vertices, a negative or non-finite scale factor, and a mesh
    /// whose vertices all coincide (h = 0).
    pub fn with_size(vertices: &[f32], scale_factor: f32, size: usize) -> Result<CollisionGrid> {
        if vertices.is_empty() || vertices.len() % 3 != 0 {
            return Err(Error::shape(
                "collision grid vertices",
                "[V ≥ 1, 3] (a non-empty multiple of 3 values)",
                format!("{} values", vertices.len()),
            ));
        }
        if let Some(i) = vertices.iter().position(|v| !v.is_finite()) {
            return Err(Error::Invalid(format!(
                "collision grid vertices: vertex {} has a non-finite coordinate {}",
                i / 3,
                vertices[i]
            )));
        }
        if !(scale_factor.is_finite() && scale_factor >= 0.0) {
            return Err(Error::Invalid(format!(
                "collision grid scale factor must be a non-negative number, got {scale_factor}"
            )));
        }
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for v in vertices.chunks_exact(3) {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
        let center = [0, 1, 2].map(|k| ((lo[k] as f64 + hi[k] as f64) / 2.0) as f32);
        let extent = (0..3)
            .map(|k| hi[k] as f64 - lo[k] as f64)
            .fold(0.0, f64::max);
        let half = ((1.0 + scale_factor as f64) * 0.5 * extent) as f32;
        let spec = CollisionGrid {
            center,
            half,
            size,
            lo,
            hi,
            scale_factor,
        };
        spec.validate()?;
        Ok(spec)
    }

    /// G³.
    pub fn nodes(&self) -> usize {
        self.size * self.size * self.size
    }

    /// dx = 2 / (G − 1), the grid step in normalised units.
    pub fn step(&self) -> f64 {
        2.0 / (self.size as f64 - 1.0)
    }

    /// Checks that the spec is usable: finite centre and box, h > 0 and finite, G in
    /// 2..=[`MAX_GRID_SIZE`], lo ≤ hi.
    pub fn validate(&self) -> Result<()> {
        let finite = self
            .center
            .iter()
            .chain(&self.lo)
            .chain(&self.hi)
            .all(|x| x.is_finite());
        if !(finite && self.half.is_finite() && self.half > 0.0) {
            return Err(Error::Invalid(format!(
                "collision grid {self:?}: needs a finite centre and box and a positive half-side \
                 (a mesh whose vertices all coincide has none)"
            )));
        }
        if !(2..=MAX_GRID_SIZE).contains(&self.size) {
            return Err(Error::Invalid(format!(
                "collision grid size must be in 2..={MAX_GRID_SIZE}, got {}",
                self.size
            )));
        }
        if (0..3).any(|k| self.lo[k] > self.hi[k]) {
            return Err(Error::Invalid(format!(
                "collision grid {self:?}: lo must not exceed hi"
            )));
        }
        Ok(())
    }

    /// The points where the grid values are computed, metres, [G³, 3], x fastest:
    /// c + h (−1 + (idx + ½) dx) per axis (EC-fit's cell centres, half a cell off the points
    /// the sampler assigns them to).
    pub fn node_points(&self) -> Vec<f32> {
        let g = self.size;
        let dx = self.step();
        let mut out = Vec::with_capacity(3 * self.nodes());
        for k in 0..g {
            for j in 0..g {
                for i in 0..g {
                    for (a, idx) in [i, j, k].into_iter().enumerate() {
                        let q = -1.0 + (idx as f64 + 0.5) * dx;
                        out.push((self.center[a] as f64 + self.half as f64 * q) as f32);
                    }
                }
            }
        }
        out
    }
}

/// Builds the grid of `spec` for the mesh `vertices` [V, 3] (metres; the ones `spec` was made
/// from) and `faces`, on the GPU in one submit → φ `[G³]` (normalised units, x fastest).
/// Errors if `vertices` do not give `spec` (a grid built for one mesh and sampled against
/// another's cube would be silently wrong), on bad faces, and on meshes over
/// [`sdf::CPU_MAX_FACES`](super::sdf::CPU_MAX_FACES) faces on CPU adapters.
pub fn build(
    gpu: &Gpu,
    spec: &CollisionGrid,
    vertices: &[f32],
    faces: &[[u32; 3]],
    name: &str,
) -> Result<Tensor> {
    spec.validate()?;
    let again = CollisionGrid::with_size(vertices, spec.scale_factor, spec.size)?;
    if again != *spec {
        return Err(Error::Invalid(format!(
            "collision grid `{name}`: the vertices give {again:?}, not the spec {spec:?}"
        )));
    }
    let nv = vertices.len() / 3;
    let nodes = spec.node_points();
    let tn = gpu.upload(&format!("{name}.nodes"), &[spec.nodes(), 3], &nodes)?;
    let tv = gpu.upload(&format!("{name}.vertices"), &[nv, 3], vertices)?;
    let tf = gpu.upload(
        &format!("{name}.faces"),
        &[faces.len(), 3],
        &super::sdf::face_words(faces, nv)?,
    )?;
    let grid = gpu.zeros(&format!("{name}.collision_grid"), &[spec.nodes()])?;
    let mut plan = PlanBuilder::new(gpu);
    let (n, v, f, g) = (
        plan.external(&tn),
        plan.external(&tv),
        plan.external(&tf),
        plan.external(&grid),
    );
    record_build(&mut plan, spec, n, v, f, g)?;
    plan.build()?.run(gpu)?;
    Ok(grid)
}

/// Records the grid build into `plan` (two dispatches): `nodes` = [`CollisionGrid::node_points`]
/// [G³, 3], the mesh (`vertices` [V, 3] metres, `faces` from
/// [`sdf::face_words`](super::sdf::face_words)) → `grid` `[G³]` = max(ψ, 0) / h, ψ the signed
/// distance (positive inside).
pub fn record_build(
    plan: &mut PlanBuilder,
    spec: &CollisionGrid,
    nodes: Value,
    vertices: Value,
    faces: Value,
    grid: Value,
) -> Result<()> {
    spec.validate()?;
    let n = spec.nodes();
    check_numel(plan, nodes, "collision grid nodes [G³, 3]", 3 * n)?;
    check_f32(plan, grid, "collision grid")?;
    check_numel(plan, grid, "collision grid [G³]", n)?;
    let sd = plan.temp("collision.signed_distance", &[n, 4])?;
    super::sdf::signed_distance(plan, nodes, vertices, faces, sd)?;
    // The loss's parameter block, with only `points` (= G³) and `half` read.
    let mut w = vec![0u32; 24];
    w[1] = check_u32("collision grid nodes", n)?;
    w[11] = spec.half.to_bits();
    let g = workgroups(plan, n, 64)?;
    plan.dispatch(&FINISH, &[], &words(&w), &[grid, sd], g)
}

/// EC-fit's collision loss of `points` [B, N, 3] (metres, the frame of M) against `grid` (the
/// `[G³]` output of [`build`] for `spec`):
///
/// * `grad_out` [B, N, 3] ← weight · ∂(S²)/∂p = weight · 2 S ρ'(φ(p)) ∇φ(p) (per metre);
/// * `losses[b · loss_stride + loss_slot]` ← weight · S² (dimensionless × weight); the other
///   entries are left as they are;
///
/// both exactly 0 for a hypothesis whose point box does not overlap M's (`spec.lo`, `spec.hi`).
/// Non-finite points are left out of the box and sample nothing.
///
/// One dispatch, one workgroup per hypothesis: it sums S and the point box, then writes the
/// gradients with S known.
#[allow(clippy::too_many_arguments)]
pub fn collision(
    plan: &mut PlanBuilder,
    spec: &CollisionGrid,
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
    collision_with_lanes(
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

/// [`collision`] with an explicit number of lanes per hypothesis (a power of two in 1..=256).
#[allow(clippy::too_many_arguments)]
pub fn collision_with_lanes(
    plan: &mut PlanBuilder,
    spec: &CollisionGrid,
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
            "collision loss: batch must be at least 1 hypothesis".into(),
        ));
    }
    if !weight.is_finite() {
        return Err(Error::Invalid(format!(
            "collision loss: weight must be finite, got {weight}"
        )));
    }
    for (v, role) in [
        (grid, "collision grid"),
        (points, "collision points"),
        (grad_out, "collision gradient"),
        (losses, "losses"),
    ] {
        check_f32(plan, v, role)?;
    }
    check_numel(
        plan,
        grid,
        &format!("collision grid [G³ = {}]", spec.nodes()),
        spec.nodes(),
    )?;
    let n3 = numel(plan, points);
    if n3 == 0 || n3 % (3 * batch) != 0 {
        return Err(Error::shape(
            format!("collision points `{}`", plan.name(points)),
            format!("[B = {batch}, N ≥ 1, 3]"),
            format!("{:?}", plan.shape(points)),
        ));
    }
    let n = n3 / (3 * batch);
    check_numel(plan, grad_out, "collision gradient [B, N, 3]", n3)?;
    if loss_slot >= loss_stride {
        return Err(Error::Invalid(format!(
            "collision loss: loss slot {loss_slot} must be below the loss stride {loss_stride}"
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
    check_u32("collision points B·N·3", n3)?;
    check_u32("loss index", need)?;
    let mut w = vec![
        batch as u32,
        n as u32,
        spec.size as u32,
        loss_stride as u32,
        loss_slot as u32,
        0,
        0,
        0,
    ];
    w.extend(spec.center.map(f32::to_bits));
    w.push(spec.half.to_bits());
    w.extend(spec.lo.map(f32::to_bits));
    w.push(weight.to_bits());
    w.extend(spec.hi.map(f32::to_bits));
    w.push(0);
    let g = workgroups(plan, batch, 1)?;
    plan.dispatch(
        &LOSS,
        &[("WG", lanes as f64)],
        &words(&w),
        &[grad_out, losses, grid, points],
        g,
    )
}

/// CPU twins (f64).
pub mod cpu {
    use super::{CollisionGrid, ROBUSTIFIER};
    use crate::kernels::sdf::cpu as sdf;

    /// The grid `[G³]` as [`build`](super::build) computes it: max(ψ, 0) / h at
    /// [`CollisionGrid::node_points`], ψ from [`sdf::signed_distance`] (winding-number inside).
    pub fn build(spec: &CollisionGrid, vertices: &[f32], faces: &[[u32; 3]]) -> Vec<f64> {
        spec.node_points()
            .chunks_exact(3)
            .map(|q| sdf::signed_distance([q[0], q[1], q[2]], vertices, faces)[0].max(0.0))
            .map(|psi| psi / spec.half as f64)
            .collect()
    }

    /// EC-fit's own rule (`sdf_cuda_kernel`), in normalised units: the distance from the cell
    /// centre q to M's vertices mapped by (v − c) / h where the ray from q towards
    /// (−1, −1, −1) crosses an odd number of triangles (Möller–Trumbore with |det| < 10⁻⁶
    /// skipped, t ≥ 0), else 0. For comparison with [`build`].
    pub fn build_ray_parity(
        spec: &CollisionGrid,
        vertices: &[f32],
        faces: &[[u32; 3]],
    ) -> Vec<f64> {
        let (c, h) = (spec.center.map(|x| x as f64), spec.half as f64);
        let v: Vec<[f64; 3]> = vertices
            .chunks_exact(3)
            .map(|p| [0, 1, 2].map(|k| (p[k] as f64 - c[k]) / h))
            .collect();
        let g = spec.size;
        let dx = spec.step();
        let mut out = Vec::with_capacity(spec.nodes());
        for k in 0..g {
            for j in 0..g {
                for i in 0..g {
                    let q = [i, j, k].map(|x| -1.0 + (x as f64 + 0.5) * dx);
                    let mut best = f64::INFINITY;
                    let mut crossings = 0usize;
                    for f in faces {
                        let (a, b, cc) = (v[f[0] as usize], v[f[1] as usize], v[f[2] as usize]);
                        let p = sdf::closest_on_triangle(q, a, b, cc);
                        best = best.min(dist(q, p));
                        let dir = [-1.0 - q[0], -1.0 - q[1], -1.0 - q[2]];
                        if ray_hits(q, dir, a, b, cc) {
                            crossings += 1;
                        }
                    }
                    out.push(if crossings % 2 == 1 { best } else { 0.0 });
                }
            }
        }
        out
    }

    fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    }

    /// Möller–Trumbore as EC-fit's `intersect_triangle` (u, v inclusive; t ≥ 0).
    fn ray_hits(o: [f64; 3], d: [f64; 3], v0: [f64; 3], v1: [f64; 3], v2: [f64; 3]) -> bool {
        let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
        let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        let cross = |a: [f64; 3], b: [f64; 3]| {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        };
        let (e1, e2) = (sub(v1, v0), sub(v2, v0));
        let pv = cross(d, e2);
        let det = dot(e1, pv);
        if det > -1e-6 && det < 1e-6 {
            return false;
        }
        let inv = 1.0 / det;
        let tv = sub(o, v0);
        let u = dot(tv, pv) * inv;
        if !(0.0..=1.0).contains(&u) {
            return false;
        }
        let qv = cross(tv, e1);
        let v = dot(d, qv) * inv;
        if v < 0.0 || u + v > 1.0 {
            return false;
        }
        dot(e2, qv) * inv >= 0.0
    }

    /// φ(p) and ∇φ(p) (per metre) from `grid` `[G³]`: torch's `grid_sample(align_corners=True,
    /// padding_mode='zeros')` at u = (p − c) / h, and its backward.
    pub fn sample(spec: &CollisionGrid, grid: &[f32], p: [f64; 3]) -> (f64, [f64; 3]) {
        let g = spec.size;
        let top = (g - 1) as f64;
        let mut x = [0f64; 3];
        for k in 0..3 {
            let u = (p[k] - spec.center[k] as f64) / spec.half as f64;
            x[k] = (u + 1.0) / 2.0 * top;
            // Every corner is padding (and NaN samples nothing).
            if !(x[k] >= -1.0 && x[k] < g as f64) {
                return (0.0, [0.0; 3]);
            }
        }
        let x0 = x.map(f64::floor);
        let f = [0, 1, 2].map(|k| x[k] - x0[k]);
        let i0 = x0.map(|v| v as i64);
        let v = |dx: i64, dy: i64, dz: i64| {
            let (i, j, k) = (i0[0] + dx, i0[1] + dy, i0[2] + dz);
            let n = g as i64;
            if (0..n).contains(&i) && (0..n).contains(&j) && (0..n).contains(&k) {
                grid[(i + n * (j + n * k)) as usize] as f64
            } else {
                0.0
            }
        };
        let mut phi = 0.0;
        let mut d = [0.0; 3];
        for dz in 0..2 {
            for dy in 0..2 {
                for dx in 0..2 {
                    let w = [dx, dy, dz].map(|b| b as f64);
                    // Weight along each axis: f for the upper corner, 1 − f for the lower.
                    let wt = [0, 1, 2].map(|a| if w[a] > 0.0 { f[a] } else { 1.0 - f[a] });
                    let s = [0, 1, 2].map(|a| if w[a] > 0.0 { 1.0 } else { -1.0 });
                    let val = v(dx, dy, dz);
                    phi += val * wt[0] * wt[1] * wt[2];
                    d[0] += val * s[0] * wt[1] * wt[2];
                    d[1] += val * wt[0] * s[1] * wt[2];
                    d[2] += val * wt[0] * wt[1] * s[2];
                }
            }
        }
        // ∂x/∂p = (G − 1) / (2h).
        let scale = top / (2.0 * spec.half as f64);
        (phi, d.map(|x| x * scale))
    }

    /// ρ(φ) and ρ'(φ) with r = [`ROBUSTIFIER`].
    pub fn robust(phi: f64) -> (f64, f64) {
        let r2 = ROBUSTIFIER * ROBUSTIFIER;
        let f = phi * phi / r2;
        (f / (f + 1.0), 2.0 * phi / r2 / ((f + 1.0) * (f + 1.0)))
    }

    /// Whether the box of the finite `points` [N, 3] overlaps M's box (`spec.lo`, `spec.hi`),
    /// touching included (EC-fit's `check_overlap`).
    pub fn boxes_overlap(spec: &CollisionGrid, points: &[f64]) -> bool {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for q in points.chunks_exact(3) {
            if q.iter().all(|x| x.is_finite()) {
                for k in 0..3 {
                    lo[k] = lo[k].min(q[k]);
                    hi[k] = hi[k].max(q[k]);
                }
            }
        }
        (0..3).all(|k| !(lo[k] > spec.hi[k] as f64 || (spec.lo[k] as f64) > hi[k]))
    }

    /// One hypothesis: `points` [N, 3] (metres) → (weight · S², its gradient [N, 3]); both 0
    /// without box overlap.
    pub fn collision(
        spec: &CollisionGrid,
        grid: &[f32],
        points: &[f64],
        weight: f64,
    ) -> (f64, Vec<f64>) {
        let mut grad = vec![0.0; points.len()];
        if !boxes_overlap(spec, points) {
            return (0.0, grad);
        }
        let at = |q: &[f64]| sample(spec, grid, [q[0], q[1], q[2]]);
        let s: f64 = points.chunks_exact(3).map(|q| robust(at(q).0).0).sum();
        for (q, g) in points.chunks_exact(3).zip(grad.chunks_exact_mut(3)) {
            let (phi, d) = at(q);
            let k = weight * 2.0 * s * robust(phi).1;
            for a in 0..3 {
                g[a] = k * d[a];
            }
        }
        (weight * s * s, grad)
    }
}
