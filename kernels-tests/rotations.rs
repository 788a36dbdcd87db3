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
fn matrix_to_axis_angle_inverts_rodrigues_including_near_zero_and_pi() {
    let mut rng = Rng::new(101);
    let mut aa: Vec<[f64; 3]> = (0..64)
        .map(|_| {
            // Random axis, angle in [0, π).
            let v = [
                rng.uniform() as f64,
                rng.uniform() as f64,
                rng.uniform() as f64,
            ];
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-9);
            let t = (rng.uniform() as f64 * 0.5 + 0.5) * 3.1;
            [v[0] / n * t, v[1] / n * t, v[2] / n * t]
        })
        .collect();
    aa.push([0.0, 0.0, 0.0]);
    aa.push([1e-5, -2e-5, 0.0]);
    aa.push([0.0, std::f64::consts::PI - 1e-4, 0.0]);
    aa.push([0.3, 0.2, 2.9]);
    let mats: Vec<[f64; 9]> = aa.iter().map(|v| cpu::axis_angle_to_matrix(*v)).collect();
    for (v, m) in aa.iter().zip(&mats) {
        let back = cpu::matrix_to_axis_angle(*m);
        assert!(
            v.iter().zip(back).all(|(a, b)| (a - b).abs() < 1e-9),
            "{v:?} -> {back:?}"
        );
    }
    let n = mats.len();
    let flat: Vec<f32> = mats.iter().flatten().map(|&x| x as f32).collect();
    let tm = upload("m", &[n, 3, 3], &flat);
    let out = poisoned("aa", &[n, 3]);
    let got = run_one(&out, |p, o| {
        let m = p.external(&tm);
        rotations::matrix_to_axis_angle(p, m, o)
    });
    let want: Vec<f32> = flat
        .chunks_exact(9)
        .flat_map(|m| cpu::matrix_to_axis_angle(std::array::from_fn(|i| m[i] as f64)))
        .map(|x| x as f32)
        .collect();
    assert_close("matrix → axis-angle", &got, &want, 1e-5);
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
