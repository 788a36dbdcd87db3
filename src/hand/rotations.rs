//! Rotation conventions at the boundaries of the system, each a small exact converter.
//!
//! Inside hopgpu a rotation matrix `R` is row-major and acts on column vectors: `x' = R x`.
//! * PyTorch3D's 6D (what HOPformer predicts): the first two **rows** of `R`
//!   ([`crate::kernels::rotations::cpu::rot6d_to_matrix`]).
//! * WiLoR's 6D (its `rot6d_to_rotmat`, `x.reshape(-1, 2, 3).permute(0, 2, 1)`): the first two
//!   **columns** of `R`, one after the other: `[R00, R10, R20, R01, R11, R21]` — so
//!   `R = PyTorch3D's matrix of the same six numbers, transposed`.
//! * EC-fit applies rotations to row vectors, `v' = v · M`, so its `M` is `Rᵀ`.

use crate::kernels::rotations::cpu as rc;

/// Transposes a row-major 3×3 matrix.
pub fn transpose(m: &[f64; 9]) -> [f64; 9] {
    [m[0], m[3], m[6], m[1], m[4], m[7], m[2], m[5], m[8]]
}

/// WiLoR's 6D (`reshape(-1, 2, 3).permute(0, 2, 1)`: columns a1 = (d0, d1, d2),
/// a2 = (d3, d4, d5), Gram–Schmidt, stacked as columns) → our row-major matrix.
pub fn wilor_6d_to_matrix(d: [f64; 6]) -> [f64; 9] {
    // Gram–Schmidt on the columns is PyTorch3D's on the rows of the transpose.
    transpose(&rc::rot6d_to_matrix(d))
}

/// Our matrix → WiLoR's 6D (its first two columns).
pub fn matrix_to_wilor_6d(m: &[f64; 9]) -> [f64; 6] {
    [m[0], m[3], m[6], m[1], m[4], m[7]]
}

/// Our matrix (column vectors) → EC-fit's `v @ M` matrix.
pub fn to_row_vector_convention(m: &[f64; 9]) -> [f64; 9] {
    transpose(m)
}

/// EC-fit's `v @ M` matrix → ours.
pub fn from_row_vector_convention(m: &[f64; 9]) -> [f64; 9] {
    transpose(m)
}

/// Applies a row-major matrix to a column vector.
pub fn apply(m: &[f64; 9], v: [f64; 3]) -> [f64; 3] {
    [
        m[0] * v[0] + m[1] * v[1] + m[2] * v[2],
        m[3] * v[0] + m[4] * v[1] + m[5] * v[2],
        m[6] * v[0] + m[7] * v[1] + m[8] * v[2],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f64], b: &[f64]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    #[test]
    fn wilor_6d_reads_columns() {
        let r = rc::axis_angle_to_matrix([0.4, -0.9, 0.3]);
        let d = matrix_to_wilor_6d(&r);
        // The first column of R is (d0, d1, d2), the second (d3, d4, d5).
        assert!(close(&d[..3], &[r[0], r[3], r[6]]));
        assert!(close(&d[3..], &[r[1], r[4], r[7]]));
        // torch: x.reshape(-1, 2, 3).permute(0, 2, 1) of non-orthonormal numbers, then
        // Gram–Schmidt on the columns: b1 = a1 / |a1| is column 0.
        let m = wilor_6d_to_matrix([3.0, 0.0, 4.0, 1.0, 1.0, 0.0]);
        assert!(close(&[m[0], m[3], m[6]], &[0.6, 0.0, 0.8]));
        assert!(close(&wilor_6d_to_matrix(d), &r));
        // PyTorch3D's 6D of the same matrix is different numbers (rows, not columns).
        assert!(!close(&rc::matrix_to_rot6d(r), &d));
    }

    #[test]
    fn row_vector_convention_gives_the_same_rotated_points() {
        let r = rc::axis_angle_to_matrix([1.1, 0.2, -0.5]);
        let m = to_row_vector_convention(&r);
        let v = [0.3, -0.2, 0.9];
        // v @ M, as EC-fit computes it.
        let vm = [
            v[0] * m[0] + v[1] * m[3] + v[2] * m[6],
            v[0] * m[1] + v[1] * m[4] + v[2] * m[7],
            v[0] * m[2] + v[1] * m[5] + v[2] * m[8],
        ];
        assert!(close(&vm, &apply(&r, v)));
        assert!(close(&from_row_vector_convention(&m), &r));
    }
}
