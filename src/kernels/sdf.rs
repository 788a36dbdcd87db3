//! Signed distance to a closed mesh (positive inside, by the generalised winding number) and
//! its gradient with respect to the query point, brute force over the faces.

use super::{check_f32, check_numel, check_u32, grid, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/sdf.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/sdf.wgsl");

const SPEC: KernelSpec = KernelSpec {
    family: "sdf",
    source: SOURCE,
    entry: "signed_distance",
    bindings: &[
        Access::Uniform,
        Access::ReadWrite,
        Access::Read,
        Access::Read,
        Access::Read,
    ],
};

const TERMS: KernelSpec = KernelSpec {
    family: "sdf",
    source: SOURCE,
    entry: "penetration_terms",
    bindings: &[Access::Uniform, Access::ReadWrite, Access::Read],
};

/// From `sd` [N, 4] ([`signed_distance`] output) → `out` [N, 4]: (max(ψ, 0) / N, its gradient
/// with respect to the point). Column 0 sums to the penetration loss mean(max(ψ, 0)).
pub fn penetration_terms(plan: &mut PlanBuilder, sd: Value, out: Value) -> Result<()> {
    check_f32(plan, sd, "signed distances")?;
    let n = numel(plan, sd);
    if n % 4 != 0 || n == 0 {
        return Err(Error::shape(
            format!("signed distances `{}`", plan.name(sd)),
            "[N ≥ 1, 4]",
            format!("{:?}", plan.shape(sd)),
        ));
    }
    check_numel(plan, out, "penetration terms", n)?;
    let p = words(&[check_u32("points", n / 4)?, 0, 0, 0]);
    let g = grid(plan, n / 4, 64)?;
    plan.dispatch(&TERMS, &[], &p, &[out, sd], g)
}

/// Faces as the 32-bit words the kernel reads (bit patterns in an f32 tensor), after checking
/// every vertex id against `num_verts`.
pub fn face_words(faces: &[[u32; 3]], num_verts: usize) -> Result<Vec<f32>> {
    if let Some((i, f)) = faces
        .iter()
        .enumerate()
        .find(|(_, f)| f.iter().any(|&v| v as usize >= num_verts))
    {
        return Err(Error::Invalid(format!(
            "face {i} {f:?} refers past the mesh's {num_verts} vertices"
        )));
    }
    Ok(faces.iter().flatten().map(|&v| f32::from_bits(v)).collect())
}

/// `points` [N, 3] against the mesh (`vertices` [V, 3], `faces` from [`face_words`]) →
/// `out` [N, 4] = (ψ, ∇ψ), ψ > 0 inside, metres.
pub fn signed_distance(
    plan: &mut PlanBuilder,
    points: Value,
    vertices: Value,
    faces: Value,
    out: Value,
) -> Result<()> {
    for (v, role) in [
        (points, "query points"),
        (vertices, "mesh vertices"),
        (faces, "mesh faces"),
    ] {
        check_f32(plan, v, role)?;
    }
    let n = numel(plan, points);
    let f = numel(plan, faces);
    if n % 3 != 0 || f % 3 != 0 || f == 0 || numel(plan, vertices) % 3 != 0 {
        return Err(Error::shape(
            "signed distance inputs",
            "points [N, 3], vertices [V, 3], faces [F ≥ 1, 3]",
            format!(
                "{:?}, {:?}, {:?}",
                plan.shape(points),
                plan.shape(vertices),
                plan.shape(faces)
            ),
        ));
    }
    check_numel(plan, out, "signed distances", n / 3 * 4)?;
    if plan.gpu().adapter_info().device_type == wgpu::DeviceType::Cpu && f / 3 > CPU_MAX_FACES {
        return Err(Error::Invalid(format!(
            "signed distance: mesh `{}` has {} faces, over the {CPU_MAX_FACES} a CPU adapter \
             (lavapipe) can loop over in one invocation; decimate it or use a GPU",
            plan.name(faces),
            f / 3
        )));
    }
    let p = words(&[
        check_u32("points", n / 3)?,
        check_u32("faces", f / 3)?,
        0,
        0,
    ]);
    let g = grid(plan, n / 3, 64)?;
    plan.dispatch(&SPEC, &[], &p, &[out, points, vertices, faces], g)
}

/// Faces one invocation can visit on a CPU adapter: llvmpipe ends a loop after 65535
/// iterations without an error, and the kernel visits four faces per iteration.
pub const CPU_MAX_FACES: usize = 4 * 65535;

/// CPU twins (f64).
pub mod cpu {
    type V = [f64; 3];
    fn sub(a: V, b: V) -> V {
        [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
    }
    fn dot(a: V, b: V) -> f64 {
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    }
    fn cross(a: V, b: V) -> V {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    }
    fn add_scaled(a: V, b: V, s: f64) -> V {
        [a[0] + b[0] * s, a[1] + b[1] * s, a[2] + b[2] * s]
    }

    /// Closest point on triangle (a, b, c) to q.
    pub fn closest_on_triangle(q: V, a: V, b: V, c: V) -> V {
        let (ab, ac, ap) = (sub(b, a), sub(c, a), sub(q, a));
        let (d1, d2) = (dot(ab, ap), dot(ac, ap));
        if d1 <= 0.0 && d2 <= 0.0 {
            return a;
        }
        let bp = sub(q, b);
        let (d3, d4) = (dot(ab, bp), dot(ac, bp));
        if d3 >= 0.0 && d4 <= d3 {
            return b;
        }
        let vc = d1 * d4 - d3 * d2;
        if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
            return add_scaled(a, ab, d1 / (d1 - d3));
        }
        let cp = sub(q, c);
        let (d5, d6) = (dot(ab, cp), dot(ac, cp));
        if d6 >= 0.0 && d5 <= d6 {
            return c;
        }
        let vb = d5 * d2 - d1 * d6;
        if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
            return add_scaled(a, ac, d2 / (d2 - d6));
        }
        let va = d3 * d6 - d5 * d4;
        if va <= 0.0 && d4 - d3 >= 0.0 && d5 - d6 >= 0.0 {
            return add_scaled(b, sub(c, b), (d4 - d3) / ((d4 - d3) + (d5 - d6)));
        }
        let den = 1.0 / (va + vb + vc);
        add_scaled(add_scaled(a, ab, vb * den), ac, vc * den)
    }

    /// Generalised winding number of the mesh at q.
    pub fn winding_number(q: V, verts: &[f32], faces: &[[u32; 3]]) -> f64 {
        let p = |i: u32| {
            [
                verts[3 * i as usize] as f64,
                verts[3 * i as usize + 1] as f64,
                verts[3 * i as usize + 2] as f64,
            ]
        };
        let mut omega = 0.0;
        for f in faces {
            let (a, b, c) = (sub(p(f[0]), q), sub(p(f[1]), q), sub(p(f[2]), q));
            let (la, lb, lc) = (dot(a, a).sqrt(), dot(b, b).sqrt(), dot(c, c).sqrt());
            let num = dot(a, cross(b, c));
            let den = la * lb * lc + dot(a, b) * lc + dot(a, c) * lb + dot(b, c) * la;
            omega += 2.0 * num.atan2(den);
        }
        omega / (4.0 * std::f64::consts::PI)
    }

    /// Penetration loss mean(max(ψ, 0)) and its gradient per point, from (ψ, ∇ψ) rows.
    pub fn penetration(sd: &[[f64; 4]]) -> (f64, Vec<[f64; 3]>) {
        let n = sd.len() as f64;
        let loss = sd.iter().map(|r| r[0].max(0.0)).sum::<f64>() / n;
        let grad = sd
            .iter()
            .map(|r| {
                if r[0] > 0.0 {
                    [r[1] / n, r[2] / n, r[3] / n]
                } else {
                    [0.0; 3]
                }
            })
            .collect();
        (loss, grad)
    }

    /// (ψ, ∇ψ) of one point: ψ > 0 inside.
    pub fn signed_distance(q: [f32; 3], verts: &[f32], faces: &[[u32; 3]]) -> [f64; 4] {
        let q = q.map(|x| x as f64);
        let p = |i: u32| {
            [
                verts[3 * i as usize] as f64,
                verts[3 * i as usize + 1] as f64,
                verts[3 * i as usize + 2] as f64,
            ]
        };
        let mut best = (f64::INFINITY, q);
        for f in faces {
            let c = closest_on_triangle(q, p(f[0]), p(f[1]), p(f[2]));
            let d = dot(sub(q, c), sub(q, c));
            if d < best.0 {
                best = (d, c);
            }
        }
        let s = if winding_number(q, verts, faces) > 0.5 {
            1.0
        } else {
            -1.0
        };
        let d = best.0.sqrt();
        let g = if d > 0.0 {
            sub(q, best.1).map(|x| x / d)
        } else {
            [0.0; 3]
        };
        [s * d, s * g[0], s * g[1], s * g[2]]
    }
}
