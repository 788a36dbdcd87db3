//! Published EC-fit's way of parameterising the object, stage by stage (host side).
//!
//! EC-fit moves the hand to its centroid, and in each stage optimises a fresh rotation
//! (6D, started at `[1.01, .01, .01, 1.01, .01, .01]`), translation (0) and, in stage 2, a
//! linear scale (1) of the vertices the stage before left: `v' = (s·v) @ R + t` in the
//! hand-centred frame. Its 6D is read as columns (`view(3, 2)`) and applied to row vectors,
//! which is PyTorch3D's row 6D applied to column vectors after a permutation of the six
//! numbers — and Adam, working number by number, does not see a permutation. So each stage is
//! kernel `rigid` with per-hypothesis templates (the vertices of the stage before, less the
//! hand's centroid), [`ECFIT_START_6D`], translation = the hand's centroid, scale 1.
//!
//! [`Similarity`] keeps each hypothesis's pose over the template (camera = s·R·v + t) across
//! the stages, to report results in the single-frame convention of [`super::FitResult`].

use crate::kernels::rotations::cpu as rot;

/// EC-fit's 6D start `[1.01, .01, .01, 1.01, .01, .01]` (columns of `view(3, 2)`) in PyTorch3D's
/// row order: (a₁, a₂) = ((1.01, .01, .01), (.01, 1.01, .01)).
pub const ECFIT_START_6D: [f32; 6] = [1.01, 0.01, 0.01, 0.01, 1.01, 0.01];

/// A pose over template points: camera = s·R·v + t (R row-major, metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity {
    /// Uniform scale.
    pub s: f64,
    /// Rotation, row-major.
    pub r: [f64; 9],
    /// Translation, metres.
    pub t: [f64; 3],
}

impl Similarity {
    /// The identity.
    pub const IDENTITY: Similarity = Similarity {
        s: 1.0,
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        t: [0.0; 3],
    };

    /// s·R·p + t of one point.
    pub fn point(&self, p: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|i| {
            self.s * (0..3).map(|k| self.r[i * 3 + k] * p[k]).sum::<f64>() + self.t[i]
        })
    }

    /// Applies the pose to points [N × 3].
    pub fn apply(&self, points: &[f32]) -> Vec<f32> {
        points
            .chunks_exact(3)
            .flat_map(|q| {
                self.point([q[0] as f64, q[1] as f64, q[2] as f64])
                    .map(|x| x as f32)
            })
            .collect()
    }

    /// `next` after `self`: p ↦ next(self(p)).
    pub fn then(&self, next: &Similarity) -> Similarity {
        Similarity {
            s: next.s * self.s,
            r: rot::matmul3(&next.r, &self.r),
            t: next.point(self.t),
        }
    }

    /// A translation by `t`.
    pub fn translation(t: [f64; 3]) -> Similarity {
        Similarity {
            t,
            ..Similarity::IDENTITY
        }
    }

    /// The pose of kernel `rigid`'s parameters (6D rows, translation, scale — `ln s` when
    /// `log_scale`, else s) over points taken relative to `origin`.
    pub fn from_params(p: &[f32], origin: [f32; 3], log_scale: bool) -> Similarity {
        let d6: [f64; 6] = std::array::from_fn(|i| p[i] as f64);
        let s = if log_scale {
            (p[9] as f64).exp()
        } else {
            p[9] as f64
        };
        let m = Similarity {
            s,
            r: rot::rot6d_to_matrix(d6),
            t: [p[6] as f64, p[7] as f64, p[8] as f64],
        };
        Similarity::translation(origin.map(|x| -(x as f64))).then(&m)
    }

    /// Kernel `rigid`'s parameters (log-scale) of this pose over points relative to `origin`.
    pub fn to_params(&self, origin: [f32; 3]) -> [f32; 10] {
        let d6 = rot::matrix_to_rot6d(self.r);
        // camera = s R (v − o) + t′ with t′ = t + s R o.
        let t = self.point(origin.map(|x| x as f64));
        let mut p = [0.0f32; 10];
        for i in 0..6 {
            p[i] = d6[i] as f32;
        }
        for i in 0..3 {
            p[6 + i] = t[i] as f32;
        }
        p[9] = self.s.ln() as f32;
        p
    }
}

/// The centroid trimesh gives a mesh (`Trimesh.centroid`): the mean of its triangles'
/// centroids weighted by their areas (the vertex mean when every face is degenerate or there
/// are none).
pub fn area_centroid(vertices: &[f32], faces: &[[u32; 3]]) -> [f64; 3] {
    let p = |i: u32| {
        let i = i as usize * 3;
        [
            vertices[i] as f64,
            vertices[i + 1] as f64,
            vertices[i + 2] as f64,
        ]
    };
    let (mut acc, mut total) = ([0.0f64; 3], 0.0f64);
    for f in faces {
        let (a, b, c) = (p(f[0]), p(f[1]), p(f[2]));
        let u: [f64; 3] = std::array::from_fn(|k| b[k] - a[k]);
        let v: [f64; 3] = std::array::from_fn(|k| c[k] - a[k]);
        let n = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        let area = 0.5 * (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        for k in 0..3 {
            acc[k] += area * (a[k] + b[k] + c[k]) / 3.0;
        }
        total += area;
    }
    if total > 0.0 {
        return acc.map(|x| x / total);
    }
    let n = (vertices.len() / 3).max(1) as f64;
    let mut m = [0.0; 3];
    for q in vertices.chunks_exact(3) {
        for k in 0..3 {
            m[k] += q[k] as f64 / n;
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    /// EC-fit's `rot6d_to_matrix`: `view(3, 2)` columns a₁, a₂ → the matrix with columns
    /// b₁, b₂, b₃; applied as `v @ R`.
    fn ecfit_v_at_r(d: [f64; 6], v: [f64; 3]) -> [f64; 3] {
        let a1 = [d[0], d[2], d[4]];
        let a2 = [d[1], d[3], d[5]];
        let norm = |x: [f64; 3]| {
            let n = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt();
            x.map(|c| c / n)
        };
        let b1 = norm(a1);
        let dot = b1[0] * a2[0] + b1[1] * a2[1] + b1[2] * a2[2];
        let b2 = norm([
            a2[0] - dot * b1[0],
            a2[1] - dot * b1[1],
            a2[2] - dot * b1[2],
        ]);
        let b3 = [
            b1[1] * b2[2] - b1[2] * b2[1],
            b1[2] * b2[0] - b1[0] * b2[2],
            b1[0] * b2[1] - b1[1] * b2[0],
        ];
        // (v @ R)_j = Σ_i v_i R_ij, R's column j is b_j.
        let cols = [b1, b2, b3];
        std::array::from_fn(|j| (0..3).map(|i| v[i] * cols[j][i]).sum())
    }

    #[test]
    fn the_start_is_ecfits_six_numbers_applied_as_v_at_r() {
        let ecfit = [1.01, 0.01, 0.01, 1.01, 0.01, 0.01];
        let ours = rot::rot6d_to_matrix(ECFIT_START_6D.map(|x| x as f64));
        for v in [[0.3, -0.2, 0.9], [1.0, 0.0, 0.0], [-0.5, 2.0, 0.25]] {
            let a = ecfit_v_at_r(ecfit, v);
            let b: [f64; 3] = std::array::from_fn(|i| (0..3).map(|k| ours[i * 3 + k] * v[k]).sum());
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() < 1e-6, "{a:?} vs {b:?}");
            }
        }
        // Any 6D: EC-fit's numbers (d0..d5) are ours permuted as (d0, d2, d4, d1, d3, d5).
        let d = [0.3, -1.2, 0.7, 0.4, -0.2, 0.9];
        let perm = [d[0], d[2], d[4], d[1], d[3], d[5]];
        let r = rot::rot6d_to_matrix(perm);
        let v = [0.1, 0.2, -0.3];
        let a = ecfit_v_at_r(d, v);
        let b: [f64; 3] = std::array::from_fn(|i| (0..3).map(|k| r[i * 3 + k] * v[k]).sum());
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() < 1e-9);
        }
    }

    #[test]
    fn poses_compose_and_round_trip_through_parameters() {
        let a = Similarity::from_params(
            &[0.9, 0.1, -0.2, 0.05, 1.1, 0.3, 0.1, -0.2, 0.5, 0.2],
            [0.01, 0.02, -0.03],
            true,
        );
        let b = Similarity::from_params(
            &[1.0, 0.3, 0.0, -0.2, 0.8, 0.1, -0.4, 0.1, 0.2, 1.3],
            [0.0; 3],
            false,
        );
        let pts = [0.05f32, -0.02, 0.1, 0.3, 0.2, -0.1];
        let two = b.apply(&a.apply(&pts));
        let once = a.then(&b).apply(&pts);
        for (x, y) in two.iter().zip(&once) {
            assert!((x - y).abs() < 1e-6);
        }
        let o = [0.2, -0.1, 0.05];
        let back = Similarity::from_params(&a.then(&b).to_params(o), o, true);
        let again = back.apply(&pts);
        for (x, y) in again.iter().zip(&once) {
            assert!((x - y).abs() < 1e-5, "{x} vs {y}");
        }
    }

    #[test]
    fn area_centroid_weights_triangles_by_area() {
        // A big and a tiny triangle: the centroid sits near the big one's.
        let v = [
            0.0f32, 0.0, 0.0, 3.0, 0.0, 0.0, 0.0, 3.0, 0.0, 10.0, 10.0, 0.0, 10.1, 10.0, 0.0, 10.0,
            10.1, 0.0,
        ];
        let c = area_centroid(&v, &[[0, 1, 2], [3, 4, 5]]);
        let big = 4.5;
        let small = 0.005;
        let want_x = (big * 1.0 + small * (30.1 / 3.0)) / (big + small);
        assert!((c[0] - want_x).abs() < 1e-6, "{c:?}");
    }
}
