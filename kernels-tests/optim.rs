use crate::common::*;
use hopgpu::kernels::elementwise;
use hopgpu::kernels::optim::{self, cpu, step_bits};
use hopgpu::PlanBuilder;

const B1: f32 = 0.9;
const B2: f32 = 0.999;
const EPS: f32 = 1e-8;

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

/// The step counter as the host sees it.
fn read_step(t: &hopgpu::Tensor) -> u32 {
    gpu().download(t).unwrap()[0].to_bits()
}

#[test]
fn one_step_matches_twin_at_awkward_sizes() {
    let mut rng = Rng::new(500);
    for &b in &[1usize, 3, 7] {
        for &p in &[1usize, 7, 33, 257, 2001] {
            let n = b * p;
            // Parameters of the size of a few updates, so that f32 rounding of θ does not mask
            // the update's error.
            let params = rng.vec(n, 0.05);
            let grads = rng.vec(n, 0.5);
            // lr with some frozen entries (always entry 0 when P > 1).
            let lr: Vec<f32> = (0..p)
                .map(|i| {
                    if (i % 5 == 0 && p > 1) || rng.uniform() < -0.8 {
                        0.0
                    } else {
                        0.01 + 0.01 * rng.uniform()
                    }
                })
                .collect();
            // Mid-run moments (v ≥ 0) after 4 completed steps.
            let moments: Vec<f32> = (0..n)
                .flat_map(|_| [rng.uniform() * 0.1, 0.01 * (1.0 + rng.uniform())])
                .collect();
            let step0 = 4u32;
            let (tp, tg, tl, tm, ts) = (
                upload("params", &[b, p], &params),
                upload("grads", &[b, p], &grads),
                upload("lr", &[p], &lr),
                upload("moments", &[b, p, 2], &moments),
                upload("step", &[1], &[step_bits(step0)]),
            );
            let g = gpu();
            let mut plan = PlanBuilder::new(g);
            let v = [&tp, &tg, &tl, &tm, &ts].map(|t| plan.external(t));
            optim::adam(&mut plan, b, B1, B2, EPS, v[0], v[1], v[2], v[3], v[4]).unwrap();
            plan.build().unwrap().run(g).unwrap();
            let (got_p, got_m) = (g.download(&tp).unwrap(), g.download(&tm).unwrap());
            assert_eq!(read_step(&ts), step0, "adam only reads the step");
            let (mut want_p, mut want_m) = (f64s(&params), f64s(&moments));
            cpu::adam(
                B1 as f64,
                B2 as f64,
                EPS as f64,
                step0,
                &mut want_p,
                &f64s(&grads),
                &f64s(&lr),
                &mut want_m,
            );
            // Compare the updates, not the parameters (the update is small beside them).
            let du: Vec<f32> = got_p.iter().zip(&params).map(|(a, b)| a - b).collect();
            let dw: Vec<f32> = want_p
                .iter()
                .zip(&params)
                .map(|(a, b)| (a - *b as f64) as f32)
                .collect();
            assert_close(&format!("Adam update B={b} P={p}"), &du, &dw, 1e-5);
            let wm: Vec<f32> = want_m.iter().map(|&x| x as f32).collect();
            assert_close(&format!("Adam moments B={b} P={p}"), &got_m, &wm, 1e-6);
            for i in 0..n {
                if lr[i % p] == 0.0 {
                    assert_eq!(got_p[i], params[i], "frozen parameter {i} moved");
                }
            }
        }
    }
}

#[test]
fn five_steps_in_one_plan_run_twice_match_ten_twin_steps() {
    // Loss ½‖θ − c‖² per hypothesis: ∂L/∂θ = θ − c, recorded on the GPU as θ + (−c).
    let (b, p) = (3usize, 7usize);
    let mut rng = Rng::new(501);
    let params = rng.vec(b * p, 1.0);
    let target = rng.vec(b * p, 1.0);
    let neg: Vec<f32> = target.iter().map(|x| -x).collect();
    let lr: Vec<f32> = (0..p)
        .map(|i| if i == 3 { 0.0 } else { 0.05 + 0.01 * i as f32 })
        .collect();
    let (tp, tn, tl, tm, ts) = (
        upload("params", &[b, p], &params),
        upload("-target", &[b, p], &neg),
        upload("lr", &[p], &lr),
        upload("moments", &[b, p, 2], &vec![0.0; 2 * b * p]),
        upload("step", &[1], &[step_bits(0)]),
    );
    let g = gpu();
    let mut plan = PlanBuilder::new(g);
    let [vp, vn, vl, vm, vs] = [&tp, &tn, &tl, &tm, &ts].map(|t| plan.external(t));
    for k in 0..5 {
        let grads = plan.temp(&format!("grads {k}"), &[b, p]).unwrap();
        elementwise::add(&mut plan, vp, vn, grads).unwrap();
        optim::adam(&mut plan, b, B1, B2, EPS, vp, grads, vl, vm, vs).unwrap();
        optim::adam_tick(&mut plan, vs).unwrap();
    }
    let plan = plan.build().unwrap();
    plan.run(g).unwrap();
    assert_eq!(read_step(&ts), 5);
    plan.run(g).unwrap();
    assert_eq!(read_step(&ts), 10);

    let (mut wp, mut wm) = (f64s(&params), vec![0.0; 2 * b * p]);
    let c = f64s(&target);
    for step in 0..10 {
        let grads: Vec<f64> = wp.iter().zip(&c).map(|(x, c)| x - c).collect();
        cpu::adam(
            B1 as f64,
            B2 as f64,
            EPS as f64,
            step,
            &mut wp,
            &grads,
            &f64s(&lr),
            &mut wm,
        );
    }
    let got_p = g.download(&tp).unwrap();
    let du: Vec<f32> = got_p.iter().zip(&params).map(|(a, b)| a - b).collect();
    let dw: Vec<f32> = wp
        .iter()
        .zip(&params)
        .map(|(a, b)| (a - *b as f64) as f32)
        .collect();
    assert_close("10 Adam steps: θ − θ0", &du, &dw, 1e-5);
    let wm32: Vec<f32> = wm.iter().map(|&x| x as f32).collect();
    assert_close(
        "10 Adam steps: moments",
        &g.download(&tm).unwrap(),
        &wm32,
        1e-5,
    );
    for h in 0..b {
        assert_eq!(
            got_p[h * p + 3],
            params[h * p + 3],
            "frozen parameter moved"
        );
    }
}

#[test]
fn adam_on_a_quadratic_follows_pytorchs_documented_formulas() {
    // f(x) = (x − 3)², x0 = 0, lr 0.1, β = (0.9, 0.999), ε = 1e-8; the gradient 2(x − 3) is
    // computed on the host between steps, one plan run per step. PyTorch's documented update:
    //   m_t = β1 m + (1 − β1) g,  v_t = β2 v + (1 − β2) g²,
    //   m̂ = m_t / (1 − β1ᵗ),  v̂ = v_t / (1 − β2ᵗ),  x ← x − lr m̂ / (√v̂ + ε).
    // Written out for the first steps: t = 1: g = −6, m̂ = −6, v̂ = 36, x = 0.6 / (6 + 1e-8);
    // the values below are that recursion evaluated in f64.
    const WANT: [f64; 10] = [
        0.09999999983333335,
        0.19989729258521102,
        0.29961847654925267,
        0.3990864689442145,
        0.4982205437727129,
        0.5969363926185332,
        0.6951462106969352,
        0.7927588106102016,
        0.8896797663766276,
        0.9858115903830454,
    ];
    // The same recursion, independently of the crate's twin.
    let (mut x, mut m, mut v) = (0f64, 0f64, 0f64);
    for (t, want) in WANT.iter().enumerate() {
        let t = t as i32 + 1;
        let g = 2.0 * (x - 3.0);
        m = 0.9 * m + 0.1 * g;
        v = 0.999 * v + 0.001 * g * g;
        let (mh, vh) = (m / (1.0 - 0.9f64.powi(t)), v / (1.0 - 0.999f64.powi(t)));
        x -= 0.1 * mh / (vh.sqrt() + 1e-8);
        assert!((x - want).abs() < 1e-15, "step {t}: {x} vs {want}");
    }

    // Three hypotheses (x0 = 0, 1, −2) and a frozen second parameter.
    let (b, p) = (3usize, 2usize);
    let starts = [0.0f32, 1.0, -2.0];
    let init: Vec<f32> = starts.iter().flat_map(|&s| [s, 5.0]).collect();
    let (tp, tg, tl, tm, ts) = (
        upload("x", &[b, p], &init),
        upload("g", &[b, p], &[0.0; 6]),
        upload("lr", &[p], &[0.1, 0.0]),
        upload("moments", &[b, p, 2], &[0.0; 12]),
        upload("step", &[1], &[step_bits(0)]),
    );
    let g = gpu();
    let mut plan = PlanBuilder::new(g);
    let [vp, vg, vl, vm, vs] = [&tp, &tg, &tl, &tm, &ts].map(|t| plan.external(t));
    optim::adam(&mut plan, b, 0.9, 0.999, 1e-8, vp, vg, vl, vm, vs).unwrap();
    optim::adam_tick(&mut plan, vs).unwrap();
    let plan = plan.build().unwrap();
    // Reference trajectories for the other starts, from the formulas above.
    let mut refs: Vec<(f64, f64, f64)> = starts.iter().map(|&s| (s as f64, 0.0, 0.0)).collect();
    let mut xs = init.clone();
    for (step, want0) in WANT.iter().enumerate() {
        let grads: Vec<f32> = xs
            .chunks_exact(2)
            .flat_map(|h| [2.0 * (h[0] - 3.0), 1.0])
            .collect();
        g.write(&tg, &grads).unwrap();
        plan.run(g).unwrap();
        xs = g.download(&tp).unwrap();
        let t = step as i32 + 1;
        for (h, r) in refs.iter_mut().enumerate() {
            let gr = 2.0 * (r.0 - 3.0);
            r.1 = 0.9 * r.1 + 0.1 * gr;
            r.2 = 0.999 * r.2 + 0.001 * gr * gr;
            let (mh, vh) = (r.1 / (1.0 - 0.9f64.powi(t)), r.2 / (1.0 - 0.999f64.powi(t)));
            r.0 -= 0.1 * mh / (vh.sqrt() + 1e-8);
            assert!(
                (xs[2 * h] as f64 - r.0).abs() < 2e-6,
                "hypothesis {h} step {t}: {} vs {}",
                xs[2 * h],
                r.0
            );
            assert_eq!(xs[2 * h + 1], 5.0, "lr 0 must freeze");
        }
        assert!(
            (xs[0] as f64 - want0).abs() < 2e-6,
            "step {t}: {} vs {want0}",
            xs[0]
        );
    }
    assert_eq!(read_step(&ts), 10);
}

#[test]
fn first_step_moves_every_parameter_by_lr() {
    // At t = 1, m̂ = g and v̂ = g², so the update is lr · g / (|g| + ε) ≈ lr · sign(g) whatever β2:
    // a check that 1 − β2ᵗ is formed without cancellation.
    let mut rng = Rng::new(502);
    let n = 33;
    let grads: Vec<f32> = (0..n).map(|_| rng.uniform() + 2.0).collect();
    for beta2 in [0.999f32, 0.9999, 0.5, 0.0] {
        let (tp, tg, tl, tm, ts) = (
            upload("x", &[1, n], &vec![0.0; n]),
            upload("g", &[1, n], &grads),
            upload("lr", &[n], &vec![0.01; n]),
            upload("moments", &[1, n, 2], &vec![0.0; 2 * n]),
            upload("step", &[1], &[step_bits(0)]),
        );
        let g = gpu();
        let mut plan = PlanBuilder::new(g);
        let [vp, vg, vl, vm, vs] = [&tp, &tg, &tl, &tm, &ts].map(|t| plan.external(t));
        optim::adam(&mut plan, 1, 0.9, beta2, 0.0, vp, vg, vl, vm, vs).unwrap();
        plan.build().unwrap().run(g).unwrap();
        for (i, x) in g.download(&tp).unwrap().iter().enumerate() {
            assert!(
                (x + 0.01).abs() < 1e-8,
                "β2 = {beta2}: parameter {i} moved to {x}, want −0.01"
            );
        }
    }
}

#[test]
fn bad_arguments_are_errors_naming_the_tensor() {
    let g = gpu();
    let (tp, tg, tl, tm, ts) = (
        upload("theta", &[2, 3], &[0.0; 6]),
        upload("dtheta", &[2, 3], &[0.0; 6]),
        upload("rates", &[3], &[0.1; 3]),
        upload("mv", &[2, 3, 2], &[0.0; 12]),
        upload("t", &[1], &[step_bits(0)]),
    );
    let (tl_bad, tm_bad, ts_bad) = (
        upload("rates4", &[4], &[0.1; 4]),
        upload("mv-short", &[2, 3], &[0.0; 6]),
        upload("t2", &[2], &[0.0; 2]),
    );
    let mut plan = PlanBuilder::new(g);
    let [p, gr, l, m, s, lb, mb, sb] =
        [&tp, &tg, &tl, &tm, &ts, &tl_bad, &tm_bad, &ts_bad].map(|t| plan.external(t));
    let err = |r: hopgpu::Result<()>| r.unwrap_err().to_string();
    assert!(err(optim::adam(&mut plan, 2, 0.9, 0.999, 1e-8, p, gr, lb, m, s)).contains("rates4"));
    assert!(err(optim::adam(&mut plan, 2, 0.9, 0.999, 1e-8, p, gr, l, mb, s)).contains("mv-short"));
    assert!(err(optim::adam(&mut plan, 2, 0.9, 0.999, 1e-8, p, gr, l, m, sb)).contains("t2"));
    assert!(err(optim::adam(&mut plan, 4, 0.9, 0.999, 1e-8, p, gr, l, m, s)).contains("theta"));
    assert!(err(optim::adam(&mut plan, 2, 1.0, 0.999, 1e-8, p, gr, l, m, s)).contains("beta1"));
    assert!(err(optim::adam(&mut plan, 2, 0.9, -0.1, 1e-8, p, gr, l, m, s)).contains("beta2"));
    assert!(err(optim::adam(&mut plan, 2, 0.9, 0.999, -1.0, p, gr, l, m, s)).contains("eps"));
    assert!(err(optim::adam_tick(&mut plan, sb)).contains("t2"));
    assert_eq!(plan.dispatch_count(), 0);
    optim::adam(&mut plan, 2, 0.9, 0.999, 1e-8, p, gr, l, m, s).unwrap();
    optim::adam_tick(&mut plan, s).unwrap();
    assert_eq!(plan.dispatch_count(), 2);
}

// ---------------------------------------------------------------------------------------------
// AdamW (HOPformer training): schedule on the device, groups, accumulation scale, clipping.

use optim::{AdamWConfig, ParamGroup, Schedule};

fn three_groups(p: usize) -> Vec<ParamGroup> {
    // weights (decay), norms/biases (no decay), a half-rate head with its own decay.
    let a = p.div_ceil(2);
    let b = (p - a) / 2;
    [
        ("weights", a, 1.0, 0.1),
        ("norms", b, 1.0, 0.0),
        ("head", p - a - b, 0.5, 0.05),
    ]
    .into_iter()
    .map(|(n, len, lr_scale, weight_decay)| ParamGroup {
        name: n.into(),
        len,
        lr_scale,
        weight_decay,
    })
    .collect()
}

/// θ, moments and the step after `submits` runs of a plan of `k` AdamW steps on the loss
/// ½‖θ − c‖² (∂/∂θ = θ − c on the GPU), the twin's after as many steps; compared per submit.
/// `scale`: of θ0 and c, small beside the rates so that f32 rounding of θ does not mask the
/// updates' error.
fn run_quadratic_vs_twin(
    p: usize,
    cfg: &AdamWConfig,
    k: usize,
    submits: usize,
    seed: u64,
    scale: f32,
) {
    let mut rng = Rng::new(seed);
    let params = rng.vec(p, scale);
    let target = rng.vec(p, scale);
    let neg: Vec<f32> = target.iter().map(|x| -x).collect();
    let table = optim::group_table(&three_groups(p)).unwrap();
    let (tp, tn, tg, tm, ts) = (
        upload("theta", &[p], &params),
        upload("-c", &[p], &neg),
        upload("groups", &[p, 2], &table),
        upload("moments", &[p, 2], &vec![0.0; 2 * p]),
        upload("step", &[1], &[step_bits(0)]),
    );
    let g = gpu();
    let mut plan = PlanBuilder::new(g);
    let [vp, vn, vg, vm, vs] = [&tp, &tn, &tg, &tm, &ts].map(|t| plan.external(t));
    for s in 0..k {
        let grads = plan.temp(&format!("grads {s}"), &[p]).unwrap();
        elementwise::add(&mut plan, vp, vn, grads).unwrap();
        optim::adamw(&mut plan, cfg, vp, grads, vg, vm, vs).unwrap();
        optim::adam_tick(&mut plan, vs).unwrap();
    }
    let plan = plan.build().unwrap();
    let (mut wp, mut wm) = (f64s(&params), vec![0.0; 2 * p]);
    let (c, tab) = (f64s(&target), f64s(&table));
    let mut step = 0u32;
    for run in 0..submits {
        plan.run(g).unwrap();
        for _ in 0..k {
            let grads: Vec<f64> = wp.iter().zip(&c).map(|(x, c)| x - c).collect();
            cpu::adamw(cfg, step, &mut wp, &grads, &tab, &mut wm);
            step += 1;
        }
        assert_eq!(read_step(&ts), step);
        let got = g.download(&tp).unwrap();
        let du: Vec<f32> = got.iter().zip(&params).map(|(a, b)| a - b).collect();
        let dw: Vec<f32> = wp
            .iter()
            .zip(&params)
            .map(|(a, b)| (a - *b as f64) as f32)
            .collect();
        let what = format!(
            "AdamW P={p} clip={:?} after step {step} (submit {run})",
            cfg.max_grad_norm
        );
        assert_close(&format!("{what}: θ − θ0"), &du, &dw, 2e-5);
        let wm32: Vec<f32> = wm.iter().map(|&x| x as f32).collect();
        assert_close(
            &format!("{what}: moments"),
            &g.download(&tm).unwrap(),
            &wm32,
            2e-5,
        );
    }
}

#[test]
fn adamw_matches_twin_through_warmup_cosine_and_after() {
    // W = 3, T = 12: 4 submits of 4 steps cover the warm-up, the cosine, its end and beyond.
    let sched = Schedule {
        lr_start: 0.001,
        lr_max: 0.05,
        lr_min: 0.002,
        warmup: 3,
        total: 12,
    };
    for &p in &[1usize, 7, 257, 20001] {
        let mut cfg = AdamWConfig::new(sched);
        cfg.grad_scale = 0.5;
        run_quadratic_vs_twin(p, &cfg, 4, 4, 600 + p as u64, 1.0);
        // Clipping that binds (‖g‖ ~ √P / 2 ≫ 0.3) on most steps.
        cfg.max_grad_norm = Some(0.3);
        run_quadratic_vs_twin(p, &cfg, 4, 4, 700 + p as u64, 1.0);
    }
    // No warm-up, and the paper's schedule at its own tiny rates.
    let mut cfg = AdamWConfig::new(Schedule { warmup: 0, ..sched });
    cfg.max_grad_norm = Some(1.0);
    run_quadratic_vs_twin(33, &cfg, 5, 3, 801, 1.0);
    run_quadratic_vs_twin(33, &AdamWConfig::new(Schedule::paper(20)), 5, 5, 802, 1e-4);
}

#[test]
fn adamw_schedule_twin_follows_the_stated_formula() {
    // Warm-up endpoints, the cosine's midpoint and end, checked against the formula by hand.
    let s = Schedule::paper(100);
    assert_eq!(s.warmup, 5);
    assert_eq!(cpu::scheduled_lr(&s, 0), 1e-7f32 as f64);
    assert_eq!(cpu::scheduled_lr(&s, 5), 5e-5f32 as f64);
    let mid = cpu::scheduled_lr(&s, 5 + 95 / 2);
    let want_mid = 1e-7f32 as f64
        + 0.5
            * (5e-5f32 as f64 - 1e-7f32 as f64)
            * (1.0 + (std::f64::consts::PI * 47.0 / 95.0).cos());
    assert!((mid - want_mid).abs() < 1e-18);
    assert_eq!(cpu::scheduled_lr(&s, 100), 1e-7f32 as f64);
    assert_eq!(cpu::scheduled_lr(&s, 1000), 1e-7f32 as f64);
}

#[test]
fn adamw_two_steps_follow_torchs_documented_formulas() {
    // torch.optim.AdamW's documented algorithm with two groups (λ = 0.1 at lr × 1; λ = 0 at
    // lr × 0.5), grads of an accumulation of 2 (scale 0.5), clip_grad_norm_(1.0), scheduled lr
    // 0.01 at step 0 (lr_start) and 0.1 at step 1 (end of a 1-step warm-up):
    //   g ← 0.5 g;  n = ‖g‖;  g ← g · min(1 / (n + 1e-6), 1)
    //   θ ← θ (1 − lr λ);  m ← 0.9 m + 0.1 g;  v ← 0.999 v + 0.001 g²
    //   θ ← θ − lr (m / (1 − 0.9ᵗ)) / (√(v / (1 − 0.999ᵗ)) + 1e-8)
    // Step 1: g = (0.25, −1.5)/1.5206906, so m̂ = g, v̂ = g², θ0 = 1·(1 − 0.001) − 0.01 = 0.989,
    // θ1 = −2 − 0.005 = −1.995 (up to ε); step 2: ‖(−0.1, 0.5)‖ < 1, no clip. The values are
    // that recursion evaluated in f64 (Python, independently of the crate) with the decimal
    // hyper-parameters; the crate's are f32 (β1 = 0.9 is 0.89999998), hence 1e-7 for the twin.
    const WANT: [[f64; 2]; 2] = [
        [0.9890000006082766, -1.9950000000506898],
        [0.9605566585848466, -1.9819490043352537],
    ];
    const WANT_M: [f64; 2] = [0.004795899127758825, -0.03877539476655295];
    const WANT_V: [f64; 2] = [3.699996448985381e-05, 0.001221998721634737];
    let grads = [[0.5f32, -3.0], [-0.2, 1.0]];
    let mut cfg = AdamWConfig::new(Schedule {
        lr_start: 0.01,
        lr_max: 0.1,
        lr_min: 0.0,
        warmup: 1,
        total: 2,
    });
    cfg.grad_scale = 0.5;
    cfg.max_grad_norm = Some(1.0);
    let groups = [
        ParamGroup {
            name: "w".into(),
            len: 1,
            lr_scale: 1.0,
            weight_decay: 0.1,
        },
        ParamGroup {
            name: "b".into(),
            len: 1,
            lr_scale: 0.5,
            weight_decay: 0.0,
        },
    ];
    let table = optim::group_table(&groups).unwrap();
    let (tp, tgr, tg, tm, ts) = (
        upload("theta", &[2], &[1.0, -2.0]),
        upload("grads", &[2], &[0.0; 2]),
        upload("groups", &[2, 2], &table),
        upload("moments", &[2, 2], &[f32::NAN; 4]),
        upload("step", &[1], &[step_bits(0)]),
    );
    let g = gpu();
    g.write(&tm, &[0.0; 4]).unwrap();
    let mut plan = PlanBuilder::new(g);
    let [vp, vgr, vg, vm, vs] = [&tp, &tgr, &tg, &tm, &ts].map(|t| plan.external(t));
    optim::adamw(&mut plan, &cfg, vp, vgr, vg, vm, vs).unwrap();
    optim::adam_tick(&mut plan, vs).unwrap();
    let plan = plan.build().unwrap();
    let mut twin = ([1.0f64, -2.0], [0.0f64; 4]);
    for (t, gr) in grads.iter().enumerate() {
        g.write(&tgr, gr).unwrap();
        plan.run(g).unwrap();
        let got = g.download(&tp).unwrap();
        for i in 0..2 {
            assert!(
                (got[i] as f64 - WANT[t][i]).abs() < 1e-6,
                "step {}: θ{i} = {} vs torch's {}",
                t + 1,
                got[i],
                WANT[t][i]
            );
        }
        cpu::adamw(
            &cfg,
            t as u32,
            &mut twin.0,
            &f64s(gr),
            &f64s(&table),
            &mut twin.1,
        );
        for (x, want) in twin.0.iter().zip(&WANT[t]) {
            assert!((x - want).abs() < 1e-7, "twin step {}", t + 1);
        }
    }
    // v carries 1 − β2 with β2 = 0.999 as f32 (1 − β2 = 0.00099998713): 1.3e-5 relative.
    let m = g.download(&tm).unwrap();
    for i in 0..2 {
        assert!((m[2 * i] as f64 - WANT_M[i]).abs() < 1e-5 * WANT_M[i].abs());
        assert!((m[2 * i + 1] as f64 - WANT_V[i]).abs() < 3e-5 * WANT_V[i]);
        assert!((twin.1[2 * i] - WANT_M[i]).abs() < 1e-6 * WANT_M[i].abs());
        assert!((twin.1[2 * i + 1] - WANT_V[i]).abs() < 3e-5 * WANT_V[i]);
    }
}

#[test]
fn grad_norm_matches_twin_and_zero_grads_clears() {
    let mut rng = Rng::new(603);
    for &n in &[1usize, 7, 257, 16384, 16385, 70001] {
        let grads = rng.vec(n, 2.0);
        let (tgr, tn) = (upload("grads", &[n], &grads), poisoned("norm", &[2]));
        let g = gpu();
        for (scale, max_norm) in [(1.0f32, 1e6f32), (0.25, 0.5)] {
            let mut plan = PlanBuilder::new(g);
            let [vg, vn] = [&tgr, &tn].map(|t| plan.external(t));
            optim::grad_norm(&mut plan, vg, scale, max_norm, vn).unwrap();
            plan.build().unwrap().run(g).unwrap();
            let got = g.download(&tn).unwrap();
            let (norm, coef) = cpu::grad_norm(&f64s(&grads), scale as f64, max_norm as f64);
            assert_close(&format!("norm n={n}"), &got[..1], &[norm as f32], 1e-5);
            assert_close(&format!("clip n={n}"), &got[1..], &[coef as f32], 1e-5);
        }
        let tz = poisoned("to zero", &[n]);
        let mut plan = PlanBuilder::new(g);
        let vz = plan.external(&tz);
        optim::zero_grads(&mut plan, vz).unwrap();
        plan.build().unwrap().run(g).unwrap();
        assert!(g.download(&tz).unwrap().iter().all(|&x| x == 0.0), "n={n}");
    }
}

#[test]
fn adamw_is_bit_identical_run_to_run() {
    let p = 40000;
    let mut rng = Rng::new(604);
    let init = rng.vec(p, 1.0);
    let grads = rng.vec(p, 3.0);
    let table = optim::group_table(&three_groups(p)).unwrap();
    let mut cfg = AdamWConfig::new(Schedule::paper(40));
    cfg.max_grad_norm = Some(1.0);
    cfg.grad_scale = 0.25;
    let g = gpu();
    let run = || {
        let (tp, tgr, tg, tm, ts) = (
            upload("theta", &[p], &init),
            upload("grads", &[p], &grads),
            upload("groups", &[p, 2], &table),
            upload("moments", &[p, 2], &vec![0.0; 2 * p]),
            upload("step", &[1], &[step_bits(0)]),
        );
        let mut plan = PlanBuilder::new(g);
        let [vp, vgr, vg, vm, vs] = [&tp, &tgr, &tg, &tm, &ts].map(|t| plan.external(t));
        for _ in 0..6 {
            optim::adamw(&mut plan, &cfg, vp, vgr, vg, vm, vs).unwrap();
            optim::adam_tick(&mut plan, vs).unwrap();
        }
        plan.build().unwrap().run(g).unwrap();
        let bits = |t: &hopgpu::Tensor| -> Vec<u32> {
            g.download(t).unwrap().iter().map(|x| x.to_bits()).collect()
        };
        (bits(&tp), bits(&tm))
    };
    let (a, b) = (run(), run());
    assert!(a.0 != init.iter().map(|x| x.to_bits()).collect::<Vec<_>>());
    assert!(a == b, "two identical AdamW runs differ");
}

#[test]
fn adamw_bad_arguments_are_errors_naming_the_tensor() {
    let g = gpu();
    let (tp, tgr, tg, tm, ts, tgb) = (
        upload("theta", &[3], &[0.0; 3]),
        upload("dtheta", &[3], &[0.0; 3]),
        upload("tab", &[3, 2], &[0.0; 6]),
        upload("mv", &[3, 2], &[0.0; 6]),
        upload("t", &[1], &[step_bits(0)]),
        upload("tab-short", &[3], &[0.0; 3]),
    );
    let mut plan = PlanBuilder::new(g);
    let [p, gr, gt, m, s, gb] = [&tp, &tgr, &tg, &tm, &ts, &tgb].map(|t| plan.external(t));
    let ok = AdamWConfig::new(Schedule::paper(10));
    let err = |plan: &mut PlanBuilder, cfg: &AdamWConfig, gt| {
        optim::adamw(plan, cfg, p, gr, gt, m, s)
            .unwrap_err()
            .to_string()
    };
    assert!(err(&mut plan, &ok, gb).contains("tab-short"));
    let bad = |f: &dyn Fn(&mut AdamWConfig)| {
        let mut c = ok;
        f(&mut c);
        c
    };
    assert!(err(&mut plan, &bad(&|c| c.beta2 = 1.0), gt).contains("beta2"));
    assert!(err(&mut plan, &bad(&|c| c.grad_scale = 0.0), gt).contains("grad_scale"));
    assert!(err(&mut plan, &bad(&|c| c.max_grad_norm = Some(-1.0)), gt).contains("max_grad_norm"));
    assert!(err(&mut plan, &bad(&|c| c.schedule.warmup = 11), gt).contains("warmup"));
    assert!(err(&mut plan, &bad(&|c| c.schedule.lr_max = f32::NAN), gt).contains("lr_max"));
    let neg = ParamGroup {
        name: "oops".into(),
        len: 1,
        lr_scale: -1.0,
        weight_decay: 0.0,
    };
    assert!(optim::group_table(&[neg])
        .unwrap_err()
        .to_string()
        .contains("oops"));
    assert_eq!(plan.dispatch_count(), 0);
    optim::adamw(&mut plan, &ok, p, gr, gt, m, s).unwrap();
    assert_eq!(plan.dispatch_count(), 1);
}
