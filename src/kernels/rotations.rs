//! Rotation conversions: axis-angle → matrix (Rodrigues), PyTorch3D 6D ↔ matrix.
//! Matrices are row-major 3×3. See `hand::rotations` for the convention converters.

use super::{check_f32, check_numel, check_u32, grid, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/rotations.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/rotations.wgsl");

const B: &[Access] = &[Access::Uniform, Access::ReadWrite, Access::Read];

fn convert(
    plan: &mut PlanBuilder,
    entry: &'static str,
    src: Value,
    per_in: usize,
    out: Value,
    per_out: usize,
) -> Result<()> {
    check_f32(plan, src, "rotation input")?;
    let n_in = numel(plan, src);
    if n_in % per_in != 0 {
        return Err(Error::shape(
            format!("rotation input `{}` of {entry}", plan.name(src)),
            format!("a multiple of {per_in} values"),
            format!("{:?}", plan.shape(src)),
        ));
    }
    let n = n_in / per_in;
    check_numel(plan, out, "rotation output", n * per_out)?;
    let spec = KernelSpec {
        family: "rotations",
        source: SOURCE,
        entry,
        bindings: B,
    };
    let g = grid(plan, n, 64)?;
    plan.dispatch(
        &spec,
        &[],
        &words(&[check_u32("rotations", n)?, 0, 0, 0]),
        &[out, src],
        g,
    )
}

/// `aa` [..., 3] → `out` [..., 3, 3].
pub fn axis_angle_to_matrix(plan: &mut PlanBuilder, aa: Value, out: Value) -> Result<()> {
    convert(plan, "axis_angle_to_matrix", aa, 3, out, 9)
}

/// `d6` [..., 6] (PyTorch3D: first two rows) → `out` [..., 3, 3].
pub fn rot6d_to_matrix(plan: &mut PlanBuilder, d6: Value, out: Value) -> Result<()> {
    convert(plan, "rot6d_to_matrix", d6, 6, out, 9)
}

/// `m` [..., 3, 3] → `out` [..., 3] axis-angle (angle in [0, π]).
pub fn matrix_to_axis_angle(plan: &mut PlanBuilder, m: Value, out: Value) -> Result<()> {
    convert(plan, "matrix_to_axis_angle", m, 9, out, 3)
}

/// `m` [..., 3, 3] → `out` [..., 6] (the first two rows).
pub fn matrix_to_rot6d(plan: &mut PlanBuilder, m: Value, out: Value) -> Result<()> {
    convert(plan, "matrix_to_rot6d", m, 9, out, 6)
}

/// CPU twins (f64 inside).
pub mod cpu {
    /// Rodrigues' formula, row-major.
    pub fn axis_angle_to_matrix(v: [f64; 3]) -> [f64; 9] {
        let t2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
        let t = t2.sqrt();
        let (s, c1) = if t < 1e-8 {
            (1.0, 0.5)
        } else {
            (t.sin() / t, (1.0 - t.cos()) / t2)
        };
        let [x, y, z] = v;
        [
            1.0 + c1 * (x * x - t2),
            c1 * x * y - s * z,
            c1 * x * z + s * y,
            c1 * y * x + s * z,
            1.0 + c1 * (y * y - t2),
            c1 * y * z - s * x,
            c1 * z * x - s * y,
            c1 * z * y + s * x,
            1.0 + c1 * (z * z - t2),
        ]
    }

    fn normalize(a: [f64; 3]) -> [f64; 3] {
        let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt().max(1e-12);
        [a[0] / n, a[1] / n, a[2] / n]
    }

    /// PyTorch3D `rotation_6d_to_matrix`: rows b1, b2, b1 × b2.
    pub fn rot6d_to_matrix(d: [f64; 6]) -> [f64; 9] {
        let b1 = normalize([d[0], d[1], d[2]]);
        let dot = b1[0] * d[3] + b1[1] * d[4] + b1[2] * d[5];
        let b2 = normalize([d[3] - dot * b1[0], d[4] - dot * b1[1], d[5] - dot * b1[2]]);
        let b3 = [
            b1[1] * b2[2] - b1[2] * b2[1],
            b1[2] * b2[0] - b1[0] * b2[2],
            b1[0] * b2[1] - b1[1] * b2[0],
        ];
        [
            b1[0], b1[1], b1[2], b2[0], b2[1], b2[2], b3[0], b3[1], b3[2],
        ]
    }

    /// PyTorch3D `matrix_to_rotation_6d`: the first two rows.
    pub fn matrix_to_rot6d(m: [f64; 9]) -> [f64; 6] {
        [m[0], m[1], m[2], m[3], m[4], m[5]]
    }

    /// Matrix → axis-angle (angle in [0, π]) via Shepperd's quaternion.
    pub fn matrix_to_axis_angle(m: [f64; 9]) -> [f64; 3] {
        let [m00, m01, m02, m10, m11, m12, m20, m21, m22] = m;
        let tr = m00 + m11 + m22;
        let mut q = if tr >= m00 && tr >= m11 && tr >= m22 {
            let s = 2.0 * (1.0 + tr).max(1e-300).sqrt();
            [0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s]
        } else if m00 >= m11 && m00 >= m22 {
            let s = 2.0 * (1.0 + m00 - m11 - m22).max(1e-300).sqrt();
            [(m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s]
        } else if m11 >= m22 {
            let s = 2.0 * (1.0 + m11 - m00 - m22).max(1e-300).sqrt();
            [(m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s]
        } else {
            let s = 2.0 * (1.0 + m22 - m00 - m11).max(1e-300).sqrt();
            [(m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s]
        };
        if q[0] < 0.0 {
            q = q.map(|x| -x);
        }
        let sin_half = (q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        let theta = 2.0 * sin_half.atan2(q[0]);
        let scale = if sin_half < 1e-15 {
            2.0
        } else {
            theta / sin_half
        };
        [q[1] * scale, q[2] * scale, q[3] * scale]
    }

    /// Row-major product of 3×3 matrices.
    pub fn matmul3(a: &[f64; 9], b: &[f64; 9]) -> [f64; 9] {
        let mut c = [0.0; 9];
        for i in 0..3 {
            for j in 0..3 {
                c[i * 3 + j] = (0..3).map(|k| a[i * 3 + k] * b[k * 3 + j]).sum();
            }
        }
        c
    }
}
