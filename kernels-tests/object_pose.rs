use crate::common::*;
use hopgpu::kernels::object_pose::{self, cpu, Hinge};
use hopgpu::kernels::rotations::cpu::axis_angle_to_matrix;

#[test]
fn pose_matches_twin_batched_with_articulation() {
    let mut rng = Rng::new(150);
    let hinge = Hinge {
        pivot: [-0.08, 0.1, 0.0],
        axis: [0.0, 0.0, -1.0],
    };
    for &(batch, n) in &[(1usize, 1usize), (7, 33), (3, 257)] {
        let pts = rng.vec(n * 3, 0.1);
        let top: Vec<f32> = (0..n).map(|i| (i % 3 == 0) as u8 as f32).collect();
        let rots: Vec<f32> = (0..batch)
            .flat_map(|_| {
                axis_angle_to_matrix([
                    rng.uniform() as f64 * 2.0,
                    rng.uniform() as f64,
                    rng.uniform() as f64,
                ])
                .map(|x| x as f32)
            })
            .collect();
        let tr = rng.vec(batch * 3, 0.5);
        let ang = rng.vec(batch, 1.5);
        let t = [
            upload("pts", &[n, 3], &pts),
            upload("top", &[n], &top),
            upload("rot", &[batch, 9], &rots),
            upload("tr", &[batch, 3], &tr),
            upload("ang", &[batch], &ang),
        ];
        let out = poisoned("posed", &[batch, n, 3]);
        let got = run_one(&out, |p, o| {
            let v: Vec<_> = t.iter().map(|x| p.external(x)).collect();
            object_pose::pose(p, &hinge, batch, v[0], v[1], v[2], v[3], v[4], o)
        });
        let want: Vec<f32> = (0..batch)
            .flat_map(|b| {
                cpu::pose(
                    &hinge,
                    &pts,
                    &top,
                    rots[b * 9..b * 9 + 9].try_into().unwrap(),
                    [tr[b * 3], tr[b * 3 + 1], tr[b * 3 + 2]],
                    ang[b],
                )
            })
            .collect();
        assert_close(&format!("object pose b{batch} n{n}"), &got, &want, 1e-5);
    }
}

#[test]
fn twin_opens_about_minus_z_and_keeps_the_hinge_fixed() {
    let hinge = Hinge {
        pivot: [0.0, 0.0, 0.0],
        axis: [0.0, 0.0, -1.0],
    };
    let ident = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    // A point on +x rotated by +90° about −z goes to −y; the pivot itself stays.
    let out = cpu::pose(
        &hinge,
        &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        &[1.0, 1.0],
        &ident,
        [0.0; 3],
        std::f32::consts::FRAC_PI_2,
    );
    assert!(
        (out[0]).abs() < 1e-6 && (out[1] + 1.0).abs() < 1e-6,
        "{out:?}"
    );
    assert!(out[3..].iter().all(|v| v.abs() < 1e-7));
    // Bottom-part points ignore the angle.
    let out = cpu::pose(&hinge, &[1.0, 0.0, 0.0], &[0.0], &ident, [0.0; 3], 1.0);
    assert_eq!(out, vec![1.0, 0.0, 0.0]);
}
