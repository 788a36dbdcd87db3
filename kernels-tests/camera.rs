use crate::common::*;
use hopgpu::kernels::camera::{self, cpu};

#[test]
fn cameras_and_projection_match_twins() {
    let mut rng = Rng::new(180);
    for &n in &[1usize, 7, 33, 257] {
        // Include scales under the 0.1 floor.
        let cam: Vec<f32> = (0..n)
            .flat_map(|i| {
                [
                    if i % 4 == 0 {
                        0.01
                    } else {
                        rng.uniform().abs() + 0.2
                    },
                    rng.uniform(),
                    rng.uniform(),
                ]
            })
            .collect();
        let tc = upload("cam", &[n, 3], &cam);
        let out = poisoned("t", &[n, 3]);
        let got = run_one(&out, |p, o| {
            let c = p.external(&tc);
            camera::cam_to_translation(p, c, 5000.0, 224.0, o)
        });
        let want: Vec<f32> = cam
            .chunks_exact(3)
            .flat_map(|c| cpu::cam_to_translation([c[0], c[1], c[2]], 5000.0, 224.0))
            .collect();
        assert_close("cam → translation", &got, &want, 1e-6);
        let pts: Vec<f32> = (0..n)
            .flat_map(|_| {
                [
                    rng.uniform() * 0.2,
                    rng.uniform() * 0.2,
                    0.5 + rng.uniform().abs(),
                ]
            })
            .collect();
        let tp = upload("pts", &[n, 3], &pts);
        let out = poisoned("uv", &[n, 2]);
        let k = [600.0, 610.0, 228.0, 128.0];
        let got = run_one(&out, |p, o| {
            let v = p.external(&tp);
            camera::project(p, v, k, o)
        });
        let want: Vec<f32> = pts
            .chunks_exact(3)
            .flat_map(|q| cpu::project([q[0], q[1], q[2]], k))
            .collect();
        assert_close("projection", &got, &want, 1e-6);
    }
    // Known value: s = 1 at f = 1000, res = 224 → depth 2000/224.
    assert!(
        (cpu::cam_to_translation([1.0, 0.0, 0.0], 1000.0, 224.0)[2] - 2000.0 / 224.0).abs() < 1e-5
    );
    // A point on the optical axis projects to the principal point.
    assert_eq!(
        cpu::project([0.0, 0.0, 2.0], [500.0, 500.0, 100.0, 50.0]),
        [100.0, 50.0]
    );
}
