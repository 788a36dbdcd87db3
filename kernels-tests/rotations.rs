use crate::common::*;
use hopgpu::kernels::rotations::{self, cpu};

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

#[test]
fn conversions_match_twins_at_awkward_counts() {
    let mut rng = Rng::new(100);
    for &n in &[1usize, 7, 33, 257] {
        // Include tiny angles: the first-order branch must agree with the exact one.
        let mut aa = rng.vec(n * 3, 3.0);
        aa[0] = 1e-9;
        let d6 = rng.vec(n * 6, 1.0);
        let (ta, t6) = (upload("aa", &[n, 3], &aa), upload("d6", &[n, 6], &d6));
        let out9 = poisoned("m", &[n, 3, 3]);
        let got = run_one(&out9, |p, o| {
            let a = p.external(&ta);
            rotations::axis_angle_to_matrix(p, a, o)
        });
        let a64 = f64s(&aa);
        let want: Vec<f32> = (0..n)
            .flat_map(|i| cpu::axis_angle_to_matrix(a64[i * 3..i * 3 + 3].try_into().unwrap()))
            .map(|x| x as f32)
            .collect();
        assert_close(&format!("axis-angle n={n}"), &got, &want, 1e-6);
        let got = run_one(&out9, |p, o| {
            let a = p.external(&t6);
            rotations::rot6d_to_matrix(p, a, o)
        });
        let d64 = f64s(&d6);
        let want6: Vec<[f64; 9]> = (0..n)
            .map(|i| cpu::rot6d_to_matrix(d64[i * 6..i * 6 + 6].try_into().unwrap()))
            .collect();
        let want: Vec<f32> = want6.iter().flatten().map(|&x| x as f32).collect();
        assert_close(&format!("6d n={n}"), &got, &want, 1e-6);
        let tm = upload("m", &[n, 3, 3], &want);
        let out6 = poisoned("d6", &[n, 6]);
        let got = run_one(&out6, |p, o| {
            let m = p.external(&tm);
            rotations::matrix_to_rot6d(p, m, o)
        });
        let want: Vec<f32> = want6
            .iter()
            .flat_map(|m| cpu::matrix_to_rot6d(*m))
            .map(|x| x as f32)
            .collect();
        assert_close(&format!("matrix→6d n={n}"), &got, &want, 0.0);
    }
}

#[test]
fn twins_give_proper_rotations_with_known_values() {
    // 90° about z maps x to y: rows (0,-1,0), (1,0,0), (0,0,1).
    let r = cpu::axis_angle_to_matrix([0.0, 0.0, std::f64::consts::FRAC_PI_2]);
    let want = [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0];
    assert!(
        r.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-15),
        "{r:?}"
    );
    // 6D of a rotation's first two rows gives that rotation back.
    let m = cpu::axis_angle_to_matrix([0.3, -1.2, 0.7]);
    let back = cpu::rot6d_to_matrix(cpu::matrix_to_rot6d(m));
    assert!(m.iter().zip(back).all(|(a, b)| (a - b).abs() < 1e-12));
    // Orthonormal with determinant 1 from arbitrary 6D input.
    let q = cpu::rot6d_to_matrix([2.0, 0.1, -0.3, 0.5, 1.5, 0.2]);
    let qtq = cpu::matmul3(&[q[0], q[3], q[6], q[1], q[4], q[7], q[2], q[5], q[8]], &q);
    for i in 0..3 {
        for j in 0..3 {
            assert!((qtq[i * 3 + j] - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12);
        }
    }
}
