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

#[test]
fn projection_backward_matches_twin_and_differences() {
    // 1920×1080-sized intrinsics; points 0.2–2 m deep.
    let k = [1400.0f32, 1380.0, 960.0, 540.0];
    for &n in &[1usize, 7, 33, 257] {
        let mut rng = Rng::new(n as u64 + 40);
        let pts: Vec<f32> = (0..n)
            .flat_map(|_| {
                let z = 1.1 + 0.9 * rng.uniform();
                [0.5 * rng.uniform(), 0.3 * rng.uniform(), z]
            })
            .collect();
        let g = rng.vec(n * 2, 1.0);
        let (tp, tg) = (upload("p", &[n, 3], &pts), upload("g", &[n, 2], &g));
        let out = poisoned("out", &[n, 3]);
        let mut plan = hopgpu::PlanBuilder::new(gpu());
        let (a, b, c) = (plan.external(&tp), plan.external(&tg), plan.external(&out));
        camera::project_backward(&mut plan, a, k, b, c).unwrap();
        plan.build().unwrap().run(gpu()).unwrap();
        let want: Vec<f32> = (0..n)
            .flat_map(|i| {
                let p = [
                    pts[i * 3] as f64,
                    pts[i * 3 + 1] as f64,
                    pts[i * 3 + 2] as f64,
                ];
                cpu::project_backward(p, k, [g[i * 2] as f64, g[i * 2 + 1] as f64])
            })
            .map(|v| v as f32)
            .collect();
        assert_close(
            &format!("projection backward n={n}"),
            &gpu().download(&out).unwrap(),
            &want,
            1e-6,
        );
    }
    // The twin against central differences of L = g · project(p), in f64.
    let p = [0.13f64, -0.07, 0.61];
    let g = [0.7f64, -1.3];
    let loss = |q: [f64; 3]| {
        let (fx, fy) = (k[0] as f64, k[1] as f64);
        g[0] * (fx * q[0] / q[2] + k[2] as f64) + g[1] * (fy * q[1] / q[2] + k[3] as f64)
    };
    let ana = cpu::project_backward(p, k, g);
    for c in 0..3 {
        let (mut a, mut b) = (p, p);
        a[c] += 1e-7;
        b[c] -= 1e-7;
        let num = (loss(a) - loss(b)) / 2e-7;
        assert!(
            (num - ana[c]).abs() <= 1e-6 * ana[c].abs().max(1.0),
            "{c}: {num} vs {}",
            ana[c]
        );
    }
}
