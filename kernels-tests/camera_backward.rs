use crate::common::*;
use hopgpu::kernels::camera;
use hopgpu::kernels::camera_backward::{self, cpu};
use hopgpu::PlanBuilder;

#[test]
fn twin_forward_is_the_forward_twin() {
    let mut rng = Rng::new(1500);
    for _ in 0..100 {
        let c = [rng.uniform() * 0.6, rng.uniform(), rng.uniform()];
        let a = camera::cpu::cam_to_translation(c, 1000.0, 224.0);
        let b = cpu::cam_to_translation_f64(c.map(|x| x as f64), 1000.0, 224.0);
        for k in 0..3 {
            assert!(
                (a[k] as f64 - b[k]).abs() <= 1e-6 * b[k].abs().max(1.0),
                "{c:?}"
            );
        }
    }
}

#[test]
fn twin_matches_central_differences_and_the_clamp() {
    let mut rng = Rng::new(1501);
    let (f, res) = (5000.0, 224.0);
    let mut worst = 0.0f64;
    for trial in 0..200 {
        let g = [
            rng.uniform() as f64,
            rng.uniform() as f64,
            rng.uniform() as f64,
        ];
        // Half above the floor, half below it, none within a step of it.
        let s = if trial % 2 == 0 {
            0.1 + 0.01 + rng.uniform().abs() as f64 * 2.0
        } else {
            0.1 - 0.01 - rng.uniform().abs() as f64 * 0.5
        };
        let c = [s, rng.uniform() as f64, rng.uniform() as f64];
        let loss = |c: [f64; 3]| -> f64 {
            let t = cpu::cam_to_translation_f64(c, f, res);
            (0..3).map(|k| t[k] * g[k]).sum()
        };
        let an = cpu::cam_to_translation_backward(c, f, res, g);
        let h = 1e-6;
        for k in 0..3 {
            let (mut a, mut b) = (c, c);
            a[k] += h;
            b[k] -= h;
            let fd = (loss(a) - loss(b)) / (2.0 * h);
            let e = (fd - an[k]).abs() / (1.0 + fd.abs());
            worst = worst.max(e);
            assert!(
                e <= 1e-6,
                "trial {trial} cam {c:?} ∂/∂c[{k}]: fd {fd} twin {}",
                an[k]
            );
        }
    }
    eprintln!("cam backward twin vs central differences: worst {worst:.2e}");
    // Below the floor the depth does not depend on s; at s = 0.1 the gradient passes (torch).
    let g = [0.3, -0.2, 0.7];
    assert_eq!(
        cpu::cam_to_translation_backward([0.05, 0.0, 0.0], f, res, g)[0],
        0.0
    );
    let at = cpu::cam_to_translation_backward([0.1, 0.0, 0.0], f, res, g)[0];
    assert!((at - -0.7 * 2.0 * f / (res * 0.01)).abs() < 1e-9 * at.abs());
}

#[test]
fn gpu_matches_twin_at_awkward_sizes() {
    let mut rng = Rng::new(1502);
    let (f, res) = (1000.0f32, 224.0f32);
    for &n in AWKWARD.iter().chain(&[4099usize]) {
        // Every fourth below the floor, one exactly at it.
        let cam: Vec<f32> = (0..n)
            .flat_map(|i| {
                let s = match i % 4 {
                    0 => 0.05 * rng.uniform().abs(),
                    1 if i == 1 => 0.1,
                    _ => 0.12 + rng.uniform().abs(),
                };
                [s, rng.uniform(), rng.uniform()]
            })
            .collect();
        let g = rng.vec(3 * n, 1.0);
        let (tc, tg) = (upload("cam", &[n, 3], &cam), upload("grad_t", &[n, 3], &g));
        let out = poisoned("grad_cam", &[n, 3]);
        let got = run_one(&out, |p, o| {
            let (c, gt) = (p.external(&tc), p.external(&tg));
            camera_backward::cam_to_translation_backward(p, c, f, res, gt, o)
        });
        let want: Vec<f32> = cam
            .chunks_exact(3)
            .zip(g.chunks_exact(3))
            .flat_map(|(c, g)| {
                let d = |v: &[f32]| [v[0] as f64, v[1] as f64, v[2] as f64];
                cpu::cam_to_translation_backward(d(c), f as f64, res as f64, d(g))
            })
            .map(|x| x as f32)
            .collect();
        assert_close(&format!("cam backward N={n}"), &got, &want, 1e-5);
        for i in (0..n).step_by(4) {
            assert_eq!(got[3 * i], 0.0, "camera {i} below the floor");
        }
    }
}

#[test]
fn bad_shapes_name_the_tensor() {
    let g = gpu();
    let c = upload("my_cam", &[4, 2], &[0.5; 8]);
    let t = upload("my_grad_t", &[4, 3], &[0.0; 12]);
    let o = upload("my_grad_cam", &[4, 3], &[0.0; 12]);
    let mut plan = PlanBuilder::new(g);
    let (vc, vt, vo) = (plan.external(&c), plan.external(&t), plan.external(&o));
    let e = camera_backward::cam_to_translation_backward(&mut plan, vc, 1e3, 224.0, vt, vo)
        .unwrap_err();
    assert!(e.to_string().contains("my_cam"), "{e}");
    let c = upload("cam_ok", &[4, 3], &[0.5; 12]);
    let o = upload("my_grad_cam", &[5, 3], &[0.0; 15]);
    let mut plan = PlanBuilder::new(g);
    let (vc, vt, vo) = (plan.external(&c), plan.external(&t), plan.external(&o));
    let e = camera_backward::cam_to_translation_backward(&mut plan, vc, 1e3, 224.0, vt, vo)
        .unwrap_err();
    assert!(e.to_string().contains("my_grad_cam"), "{e}");
}
