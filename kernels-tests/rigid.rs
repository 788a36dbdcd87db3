use crate::common::*;
use hopgpu::kernels::rigid::{self, cpu, RigidOptions, Scale, Template};
use hopgpu::PlanBuilder;

const BATCHES: &[usize] = &[1, 3, 7];
const POINTS: &[usize] = &[1, 7, 33, 257, 2001];
const DEFAULT: RigidOptions = RigidOptions {
    scale: Scale::Log,
    template: Template::Shared,
};

/// A random hypothesis: a 6D rotation well away from degenerate, t of ±0.3 m, scale e^±0.3.
fn hypothesis(rng: &mut Rng) -> [f64; 10] {
    let mut p = [0.0; 10];
    for (k, x) in p.iter_mut().enumerate() {
        let s = if k < 6 { 1.0 } else { 0.3 };
        *x = (rng.uniform() * s) as f64;
    }
    p[0] += 1.5; // keep ‖a1‖ and the part of a2 orthogonal to it away from 0
    p[4] += 1.5;
    p
}

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

#[test]
fn twin_forward_is_scaled_rotation_plus_translation() {
    // Identity 6D rows, t = (1, 2, 3), scale 2: p ↦ 2p + t.
    let params = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 2.0, 3.0, 2f64.ln()];
    let out = cpu::rigid_forward(&params, &[0.5, -1.0, 0.25], Scale::Log);
    let want = [2.0, 0.0, 3.5];
    for k in 0..3 {
        assert!((out[k] - want[k]).abs() < 1e-12, "{out:?}");
    }
    // A rotation by 90° about z: rows (0, −1, 0), (1, 0, 0) — un-normalised input.
    let params = [0.0, -3.0, 0.0, 2.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0];
    let out = cpu::rigid_forward(&params, &[1.0, 2.0, 3.0], Scale::Log);
    let want = [-2.0, 1.0, 3.0];
    for k in 0..3 {
        assert!((out[k] - want[k]).abs() < 1e-12, "{out:?}");
    }
}

#[test]
fn twin_backward_matches_central_differences() {
    let mut rng = Rng::new(300);
    for trial in 0..20 {
        let params = hypothesis(&mut rng);
        let n = 1 + trial % 9;
        let pts: Vec<f64> = f64s(&rng.vec(3 * n, 0.1));
        let g: Vec<f64> = f64s(&rng.vec(3 * n, 1.0));
        let loss = |p: &[f64; 10]| -> f64 {
            cpu::rigid_forward(p, &pts, Scale::Log)
                .iter()
                .zip(&g)
                .map(|(a, b)| a * b)
                .sum()
        };
        let grad = cpu::rigid_backward(&params, &pts, &g, Scale::Log);
        let h = 1e-6;
        for k in 0..10 {
            let (mut a, mut b) = (params, params);
            a[k] += h;
            b[k] -= h;
            let fd = (loss(&a) - loss(&b)) / (2.0 * h);
            assert!(
                (fd - grad[k]).abs() <= 1e-7 * (1.0 + fd.abs()),
                "trial {trial} ∂L/∂params[{k}]: central difference {fd} vs twin {}",
                grad[k]
            );
        }
    }
}

#[test]
fn forward_matches_twin_at_awkward_sizes() {
    let mut rng = Rng::new(301);
    for &b in BATCHES {
        for &n in POINTS {
            let params: Vec<[f64; 10]> = (0..b).map(|_| hypothesis(&mut rng)).collect();
            let flat: Vec<f32> = params.iter().flatten().map(|&x| x as f32).collect();
            let pts = rng.vec(3 * n, 0.15);
            let (tp, tq) = (
                upload("params", &[b, 10], &flat),
                upload("pts", &[n, 3], &pts),
            );
            // The twin on the values the GPU saw.
            let want: Vec<f32> = flat
                .chunks_exact(10)
                .flat_map(|h| {
                    cpu::rigid_forward(&f64s(h).try_into().unwrap(), &f64s(&pts), Scale::Log)
                })
                .map(|x| x as f32)
                .collect();
            // Both adapters' tilings (64 points per workgroup on GPUs, 2048 on CPUs) and one
            // in between, so the lanes stride over a partial chunk.
            for chunk in [64, 192, 2048] {
                let out = poisoned("out", &[b, n, 3]);
                let got = run_one(&out, |p, o| {
                    let (a, q) = (p.external(&tp), p.external(&tq));
                    rigid::rigid_forward_with_chunk(p, b, a, q, o, RigidOptions::default(), chunk)
                });
                let what = format!("rigid forward B={b} N={n} chunk {chunk}");
                assert_close(&what, &got, &want, 1e-6);
            }
        }
    }
}

#[test]
fn backward_matches_twin_and_accumulates() {
    let mut rng = Rng::new(302);
    for &b in BATCHES {
        for &n in POINTS {
            let params: Vec<f32> = (0..b)
                .flat_map(|_| hypothesis(&mut rng))
                .map(|x| x as f32)
                .collect();
            let (pts1, pts2) = (rng.vec(3 * n, 0.15), rng.vec(3 * 5, 0.15));
            let (g1, g2) = (rng.vec(3 * n * b, 1.0), rng.vec(3 * 5 * b, 1.0));
            let tp = upload("params", &[b, 10], &params);
            let (tq1, tq2) = (
                upload("pts1", &[n, 3], &pts1),
                upload("pts2", &[5, 3], &pts2),
            );
            let (tg1, tg2) = (
                upload("grads1", &[b, n, 3], &g1),
                upload("grads2", &[b, 5, 3], &g2),
            );
            let twin = |pts: &[f32], g: &[f32], k: usize| {
                let m = pts.len() / 3;
                cpu::rigid_backward(
                    &f64s(&params[10 * k..10 * k + 10]).try_into().unwrap(),
                    &f64s(pts),
                    &f64s(&g[3 * m * k..3 * m * (k + 1)]),
                    Scale::Log,
                )
            };
            let want: Vec<f32> = (0..b)
                .flat_map(|k| twin(&pts1, &g1, k))
                .map(|x| x as f32)
                .collect();
            // 16 lanes per hypothesis on CPUs, 128 on GPUs; 1 (no tree) as the edge case.
            for lanes in [1, 16, 128] {
                let out = poisoned("param_grad", &[b, 10]);
                let got = run_one(&out, |p, o| {
                    let (a, q, g) = (p.external(&tp), p.external(&tq1), p.external(&tg1));
                    rigid::rigid_backward_with_lanes(p, b, a, q, g, o, false, DEFAULT, lanes)
                });
                let what = format!("rigid backward B={b} N={n} lanes {lanes}");
                assert_close(&what, &got, &want, 1e-4);
            }

            // Two point sets into one gradient: overwrite, then accumulate.
            let out = poisoned("param_grad", &[b, 10]);
            let got = run_one(&out, |p, o| {
                let a = p.external(&tp);
                let (q1, q2) = (p.external(&tq1), p.external(&tq2));
                let (h1, h2) = (p.external(&tg1), p.external(&tg2));
                rigid::rigid_backward(p, b, a, q1, h1, o, false, DEFAULT)?;
                rigid::rigid_backward(p, b, a, q2, h2, o, true, DEFAULT)
            });
            let want: Vec<f32> = (0..b)
                .flat_map(|k| {
                    let (x, y) = (twin(&pts1, &g1, k), twin(&pts2, &g2, k));
                    (0..10).map(move |i| (x[i] + y[i]) as f32)
                })
                .collect();
            assert_close(&format!("rigid accumulate B={b} N={n}"), &got, &want, 1e-4);
        }
    }
}

#[test]
fn forward_then_backward_in_one_plan_gives_the_gradient_of_a_squared_loss() {
    // L = ½‖out − target‖², so ∂L/∂out = out − target: recorded as forward, subtract, backward.
    use hopgpu::kernels::elementwise;
    let mut rng = Rng::new(303);
    let (b, n) = (3, 33);
    let params: Vec<f32> = (0..b)
        .flat_map(|_| hypothesis(&mut rng))
        .map(|x| x as f32)
        .collect();
    let pts = rng.vec(3 * n, 0.15);
    let target = rng.vec(3 * n * b, 0.3);
    let neg: Vec<f32> = target.iter().map(|x| -x).collect();
    let g = gpu();
    let (tp, tq, tn) = (
        upload("params", &[b, 10], &params),
        upload("pts", &[n, 3], &pts),
        upload("-target", &[b, n, 3], &neg),
    );
    let out = poisoned("param_grad", &[b, 10]);
    let mut plan = PlanBuilder::new(g);
    let (a, q, m, o) = (
        plan.external(&tp),
        plan.external(&tq),
        plan.external(&tn),
        plan.external(&out),
    );
    let y = plan.temp("y", &[b, n, 3]).unwrap();
    let dy = plan.temp("dy", &[b, n, 3]).unwrap();
    rigid::rigid_forward(&mut plan, b, a, q, y, DEFAULT).unwrap();
    elementwise::add(&mut plan, y, m, dy).unwrap();
    rigid::rigid_backward(&mut plan, b, a, q, dy, o, false, DEFAULT).unwrap();
    plan.build().unwrap().run(g).unwrap();
    let got = g.download(&out).unwrap();
    let want: Vec<f32> = (0..b)
        .flat_map(|k| {
            let h: [f64; 10] = f64s(&params[10 * k..10 * k + 10]).try_into().unwrap();
            let y = cpu::rigid_forward(&h, &f64s(&pts), Scale::Log);
            let dy: Vec<f64> = y
                .iter()
                .zip(&target[3 * n * k..3 * n * (k + 1)])
                .map(|(a, t)| a - *t as f64)
                .collect();
            cpu::rigid_backward(&h, &f64s(&pts), &dy, Scale::Log)
        })
        .map(|x| x as f32)
        .collect();
    assert_close("forward → backward", &got, &want, 1e-4);
}

#[test]
fn bad_shapes_are_errors_naming_the_tensor() {
    let g = gpu();
    let tp = upload("hyp", &[2, 9], &[0.0; 18]);
    let tq = upload("cloud", &[4, 3], &[0.0; 12]);
    let tq_bad = upload("ragged", &[7], &[0.0; 7]);
    let out = upload("out", &[2, 4, 3], &[0.0; 24]);
    let tp_ok = upload("hyp10", &[2, 10], &[0.0; 20]);
    let mut plan = PlanBuilder::new(g);
    let (a, q, qb, o, a10) = (
        plan.external(&tp),
        plan.external(&tq),
        plan.external(&tq_bad),
        plan.external(&out),
        plan.external(&tp_ok),
    );
    let e = rigid::rigid_forward(&mut plan, 2, a, q, o, DEFAULT).unwrap_err();
    assert!(e.to_string().contains("hyp"), "{e}");
    let e = rigid::rigid_forward(&mut plan, 2, a10, qb, o, DEFAULT).unwrap_err();
    assert!(e.to_string().contains("ragged"), "{e}");
    let e = rigid::rigid_forward(&mut plan, 3, a10, q, o, DEFAULT).unwrap_err();
    assert!(e.to_string().contains("hyp10"), "{e}");
    let e = rigid::rigid_backward(&mut plan, 2, a10, q, q, a10, false, DEFAULT).unwrap_err();
    assert!(e.to_string().contains("cloud"), "{e}");
    let e = rigid::rigid_backward(&mut plan, 2, a10, q, o, o, false, DEFAULT).unwrap_err();
    assert!(e.to_string().contains("parameter gradient"), "{e}");
    assert!(rigid::rigid_forward(&mut plan, 0, a10, q, o, DEFAULT).is_err());
    assert!(rigid::rigid_forward_with_chunk(&mut plan, 2, a10, q, o, DEFAULT, 100).is_err());
    let o10 = a10;
    for lanes in [0, 3, 256] {
        let e =
            rigid::rigid_backward_with_lanes(&mut plan, 2, a10, q, o, o10, false, DEFAULT, lanes);
        assert!(e.is_err(), "{lanes} lanes");
    }
    assert_eq!(plan.dispatch_count(), 0);
}

/// A random hypothesis for the linear scale: params[9] = s in [0.7, 1.3] (EC-fit's s near 1).
fn linear_hypothesis(rng: &mut Rng) -> [f64; 10] {
    let mut p = hypothesis(rng);
    p[9] += 1.0;
    p
}

#[test]
fn default_options_are_log_scale_and_a_shared_template() {
    assert_eq!(RigidOptions::default(), DEFAULT);
    // Linear scale s is log scale ln s, in the twin.
    let mut rng = Rng::new(304);
    let lin = linear_hypothesis(&mut rng);
    let mut log = lin;
    log[9] = lin[9].ln();
    let pts = f64s(&rng.vec(3 * 4, 0.1));
    let (a, b) = (
        cpu::rigid_forward(&lin, &pts, Scale::Linear),
        cpu::rigid_forward(&log, &pts, Scale::Log),
    );
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() < 1e-12, "{a:?} vs {b:?}");
    }
    // ∂L/∂log s = s ∂L/∂s; the other entries agree.
    let g = f64s(&rng.vec(3 * 4, 1.0));
    let (ga, gb) = (
        cpu::rigid_backward(&lin, &pts, &g, Scale::Linear),
        cpu::rigid_backward(&log, &pts, &g, Scale::Log),
    );
    for k in 0..9 {
        assert!((ga[k] - gb[k]).abs() < 1e-12, "{k}: {ga:?} vs {gb:?}");
    }
    assert!((ga[9] * lin[9] - gb[9]).abs() < 1e-12, "{ga:?} vs {gb:?}");
}

#[test]
fn twin_linear_scale_backward_matches_central_differences() {
    let mut rng = Rng::new(305);
    for trial in 0..20 {
        let params = linear_hypothesis(&mut rng);
        let n = 1 + trial % 9;
        let pts: Vec<f64> = f64s(&rng.vec(3 * n, 0.1));
        let g: Vec<f64> = f64s(&rng.vec(3 * n, 1.0));
        let loss = |p: &[f64; 10]| -> f64 {
            cpu::rigid_forward(p, &pts, Scale::Linear)
                .iter()
                .zip(&g)
                .map(|(a, b)| a * b)
                .sum()
        };
        let grad = cpu::rigid_backward(&params, &pts, &g, Scale::Linear);
        let h = 1e-6;
        for k in 0..10 {
            let (mut a, mut b) = (params, params);
            a[k] += h;
            b[k] -= h;
            let fd = (loss(&a) - loss(&b)) / (2.0 * h);
            assert!(
                (fd - grad[k]).abs() <= 1e-7 * (1.0 + fd.abs()),
                "trial {trial} ∂L/∂params[{k}] (linear scale): central difference {fd} vs \
                 twin {}",
                grad[k]
            );
        }
    }
}

/// Every option pair, forward and backward, against the twin (per-hypothesis templates are
/// distinct random point sets).
#[test]
fn variants_match_twin_at_awkward_sizes() {
    let mut rng = Rng::new(306);
    for scale in [Scale::Log, Scale::Linear] {
        for template in [Template::Shared, Template::PerHypothesis] {
            let opts = RigidOptions { scale, template };
            for &b in BATCHES {
                for &n in &[1, 33, 2001] {
                    let params: Vec<f32> = (0..b)
                        .flat_map(|_| match scale {
                            Scale::Log => hypothesis(&mut rng),
                            Scale::Linear => linear_hypothesis(&mut rng),
                        })
                        .map(|x| x as f32)
                        .collect();
                    let rows = if template == Template::PerHypothesis {
                        b
                    } else {
                        1
                    };
                    let pts = rng.vec(3 * n * rows, 0.15);
                    let grads = rng.vec(3 * n * b, 1.0);
                    let pts_shape: Vec<usize> = if rows == 1 { vec![n, 3] } else { vec![b, n, 3] };
                    let (tp, tq, tg) = (
                        upload("params", &[b, 10], &params),
                        upload("pts", &pts_shape, &pts),
                        upload("grads", &[b, n, 3], &grads),
                    );
                    let hyp = |k: usize| -> [f64; 10] {
                        f64s(&params[10 * k..10 * k + 10]).try_into().unwrap()
                    };
                    let row = |k: usize| {
                        let r = if rows == 1 { 0 } else { k };
                        f64s(&pts[3 * n * r..3 * n * (r + 1)])
                    };
                    let want_fwd: Vec<f32> = (0..b)
                        .flat_map(|k| cpu::rigid_forward(&hyp(k), &row(k), scale))
                        .map(|x| x as f32)
                        .collect();
                    let want_bwd: Vec<f32> = (0..b)
                        .flat_map(|k| {
                            let g = f64s(&grads[3 * n * k..3 * n * (k + 1)]);
                            cpu::rigid_backward(&hyp(k), &row(k), &g, scale)
                        })
                        .map(|x| x as f32)
                        .collect();
                    let what = format!("rigid {opts:?} B={b} N={n}");
                    for chunk in [64, 2048] {
                        let out = poisoned("out", &[b, n, 3]);
                        let got = run_one(&out, |p, o| {
                            let (a, q) = (p.external(&tp), p.external(&tq));
                            rigid::rigid_forward_with_chunk(p, b, a, q, o, opts, chunk)
                        });
                        assert_close(
                            &format!("{what} forward chunk {chunk}"),
                            &got,
                            &want_fwd,
                            1e-6,
                        );
                    }
                    for lanes in [1, 16, 128] {
                        let out = poisoned("param_grad", &[b, 10]);
                        let got = run_one(&out, |p, o| {
                            let (a, q, g) = (p.external(&tp), p.external(&tq), p.external(&tg));
                            rigid::rigid_backward_with_lanes(p, b, a, q, g, o, false, opts, lanes)
                        });
                        assert_close(
                            &format!("{what} backward lanes {lanes}"),
                            &got,
                            &want_bwd,
                            1e-4,
                        );
                    }
                    // Accumulate: twice the gradient.
                    let out = poisoned("param_grad", &[b, 10]);
                    let got = run_one(&out, |p, o| {
                        let (a, q, g) = (p.external(&tp), p.external(&tq), p.external(&tg));
                        rigid::rigid_backward(p, b, a, q, g, o, false, opts)?;
                        rigid::rigid_backward(p, b, a, q, g, o, true, opts)
                    });
                    let twice: Vec<f32> = want_bwd.iter().map(|x| 2.0 * x).collect();
                    assert_close(&format!("{what} accumulate"), &got, &twice, 1e-4);
                }
            }
        }
    }
}

/// A shared template and the same template repeated per hypothesis give the same bits, forward
/// and backward, at both scales: the per-hypothesis path reads the same values in the same
/// order.
#[test]
fn per_hypothesis_copies_of_one_template_are_bit_identical_to_the_shared_template() {
    let mut rng = Rng::new(307);
    let (b, n) = (3, 257);
    for scale in [Scale::Log, Scale::Linear] {
        let params: Vec<f32> = (0..b)
            .flat_map(|_| linear_hypothesis(&mut rng))
            .map(|x| x as f32)
            .collect();
        let pts = rng.vec(3 * n, 0.15);
        let tiled: Vec<f32> = (0..b).flat_map(|_| pts.iter().copied()).collect();
        let grads = rng.vec(3 * n * b, 1.0);
        let (tp, tq, tt, tg) = (
            upload("params", &[b, 10], &params),
            upload("pts", &[n, 3], &pts),
            upload("tiled", &[b, n, 3], &tiled),
            upload("grads", &[b, n, 3], &grads),
        );
        let run = |template: Template| {
            let opts = RigidOptions { scale, template };
            let src = if template == Template::Shared {
                &tq
            } else {
                &tt
            };
            let out = poisoned("out", &[b, n, 3]);
            let fwd = run_one(&out, |p, o| {
                let (a, q) = (p.external(&tp), p.external(src));
                rigid::rigid_forward(p, b, a, q, o, opts)
            });
            let out = poisoned("param_grad", &[b, 10]);
            let bwd = run_one(&out, |p, o| {
                let (a, q, g) = (p.external(&tp), p.external(src), p.external(&tg));
                rigid::rigid_backward(p, b, a, q, g, o, false, opts)
            });
            (fwd, bwd)
        };
        let (shared, per) = (run(Template::Shared), run(Template::PerHypothesis));
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert!(shared.0.iter().all(|x| x.is_finite()));
        assert_eq!(bits(&shared.0), bits(&per.0), "{scale:?} forward");
        assert_eq!(bits(&shared.1), bits(&per.1), "{scale:?} backward");
    }
}

#[test]
fn per_hypothesis_points_of_the_wrong_shape_are_errors_naming_the_tensor() {
    let g = gpu();
    let tp = upload("hyp10", &[2, 10], &[0.0; 20]);
    let shared = upload("one_template", &[5, 3], &[0.0; 15]);
    let odd = upload("odd_rows", &[3, 5, 3], &[0.0; 45]);
    let out = upload("out", &[2, 5, 3], &[0.0; 30]);
    let pg = upload("pg", &[2, 10], &[0.0; 20]);
    let mut plan = PlanBuilder::new(g);
    let (a, q1, q3, o, gp) = (
        plan.external(&tp),
        plan.external(&shared),
        plan.external(&odd),
        plan.external(&out),
        plan.external(&pg),
    );
    let per = RigidOptions {
        template: Template::PerHypothesis,
        ..DEFAULT
    };
    // [5, 3] read as [B = 2, N, 3]: 15 values do not split into 2 rows of points.
    let e = rigid::rigid_forward(&mut plan, 2, a, q1, o, per).unwrap_err();
    assert!(e.to_string().contains("one_template"), "{e}");
    // [3, 5, 3] as [B = 2, N, 3]: N would be 7.5.
    let e = rigid::rigid_forward(&mut plan, 2, a, q3, o, per).unwrap_err();
    assert!(e.to_string().contains("odd_rows"), "{e}");
    let e = rigid::rigid_backward(&mut plan, 2, a, q3, o, gp, false, per).unwrap_err();
    assert!(e.to_string().contains("odd_rows"), "{e}");
    // A shared [5, 3] template is fine for B = 2 in the default layout.
    rigid::rigid_forward(&mut plan, 2, a, q1, o, DEFAULT).unwrap();
    assert_eq!(plan.dispatch_count(), 1);
}
