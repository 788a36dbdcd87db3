use crate::common::*;
use hopgpu::gpu::{PlanBuilder, Tensor};
use hopgpu::kernels::rotations::cpu::axis_angle_to_matrix;
use hopgpu::kernels::train_loss::{self as tl, cpu, Contact, Grad, Mse, Norm, Reference, Slot};

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}
fn f32s(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

/// Mask with sample 1 (when there is one) and every fifth sample masked out.
fn mask(batch: usize) -> Vec<f32> {
    (0..batch)
        .map(|b| if b == 1 || b % 5 == 4 { 0.0 } else { 1.0 })
        .collect()
}

const STRIDE: usize = 3;
const SLOT: usize = 1;

fn rows_col(rows: &[f32], batch: usize) -> Vec<f32> {
    (0..batch).map(|b| rows[b * STRIDE + SLOT]).collect()
}

/// Gradient start: random (accumulate) or NaN (overwrite).
fn grad_start(rng: &mut Rng, n: usize, acc: bool) -> Vec<f32> {
    if acc {
        rng.vec(n, 1.0)
    } else {
        vec![f32::NAN; n]
    }
}

fn expect_grad(g0: &[f32], g: &[f64], w: f64, acc: bool) -> Vec<f32> {
    g.iter()
        .zip(g0)
        .map(|(g, g0)| (w * g + if acc { *g0 as f64 } else { 0.0 }) as f32)
        .collect()
}

struct MseCase {
    batch: usize,
    k: usize,
    d: usize,
    root: Option<usize>,
    roww: bool,
    reference: bool,
    mask2: bool,
    norm: Norm,
    acc: bool,
}

fn run_mse(c: &MseCase, seed: u64) {
    let (b, k, d) = (c.batch, c.k, c.d);
    let mut rng = Rng::new(seed);
    let n = b * k * d;
    let pred = rng.vec(n, 1.0);
    let label = rng.vec(n, 1.0);
    let m1 = mask(b);
    let m2: Vec<f32> = (0..b).map(|i| (i % 3 != 2) as u8 as f32).collect();
    let rw: Vec<f32> = (0..b * k).map(|i| ((i % 4) as f32) * 0.4).collect();
    let (rp, rl) = (rng.vec(b * d, 1.0), rng.vec(b * d, 1.0));
    let g0 = grad_start(&mut rng, n, c.acc);
    let gr0 = grad_start(&mut rng, b * d, c.acc);
    let t: Vec<Tensor> = vec![
        upload("pred", &[b, k, d], &pred),
        upload("label", &[b, k, d], &label),
        upload("mask", &[b], &m1),
        upload("mask2", &[b], &m2),
        upload("roww", &[b, k], &rw),
        upload("ref pred", &[b, d], &rp),
        upload("ref label", &[b, d], &rl),
        upload("grad", &[b, k, d], &g0),
        upload("ref grad", &[b, d], &gr0),
        poisoned("rows", &[b, STRIDE]),
    ];
    let mut plan = PlanBuilder::new(gpu());
    let v: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
    let w = 2.5f32;
    let term = Mse {
        rows: k,
        dim: d,
        pred: v[0],
        label: v[1],
        mask: v[2],
        mask2: c.mask2.then_some(v[3]),
        row_weights: c.roww.then_some(v[4]),
        root: c.root,
        reference: c.reference.then_some(Reference {
            pred: v[5],
            label: v[6],
            grad: Grad {
                value: v[8],
                accumulate: c.acc,
            },
        }),
        norm: c.norm,
    };
    let grad = Grad {
        value: v[7],
        accumulate: c.acc,
    };
    let out = Slot {
        rows: v[9],
        stride: STRIDE,
        slot: SLOT,
    };
    tl::mse(&mut plan, b, &term, w, grad, out).unwrap();
    plan.build().unwrap().run(gpu()).unwrap();
    let (m2f, rwf, rpf, rlf) = (f64s(&m2), f64s(&rw), f64s(&rp), f64s(&rl));
    let (rows, g, gr) = cpu::mse(
        b,
        k,
        d,
        &f64s(&pred),
        &f64s(&label),
        &f64s(&m1),
        c.mask2.then_some(&m2f[..]),
        c.roww.then_some(&rwf[..]),
        c.root,
        c.reference.then_some((&rpf[..], &rlf[..])),
        c.norm,
    );
    let got_rows = gpu().download(&t[9]).unwrap();
    assert_close("mse rows", &rows_col(&got_rows, b), &f32s(&rows), 1e-5);
    let got_g = gpu().download(&t[7]).unwrap();
    assert_close(
        "mse grad",
        &got_g,
        &expect_grad(&g0, &g, w as f64, c.acc),
        1e-5,
    );
    if c.reference {
        let got = gpu().download(&t[8]).unwrap();
        assert_close(
            "mse ref grad",
            &got,
            &expect_grad(&gr0, &gr, w as f64, c.acc),
            1e-5,
        );
    } else {
        let got = gpu().download(&t[8]).unwrap();
        assert!(
            got.iter()
                .zip(&gr0)
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "an absent reference's gradient was written"
        );
    }
}

#[test]
fn mse_gpu_matches_twin() {
    let base = MseCase {
        batch: 1,
        k: 1,
        d: 3,
        root: None,
        roww: false,
        reference: false,
        mask2: false,
        norm: Norm::ValidSamples,
        acc: false,
    };
    let cases = [
        MseCase { ..base },
        // hand keypoints 3D: root-relative, joint weights, joints_loss normalisation
        MseCase {
            batch: 7,
            k: 21,
            d: 3,
            root: Some(0),
            roww: true,
            norm: Norm::Batch,
            acc: true,
            ..base
        },
        // MANO pose as rotation matrices, 33 samples
        MseCase {
            batch: 33,
            k: 16,
            d: 9,
            ..base
        },
        // left–right relative translation
        MseCase {
            batch: 6,
            k: 1,
            d: 3,
            reference: true,
            mask2: true,
            acc: true,
            ..base
        },
        MseCase {
            batch: 5,
            k: 1,
            d: 3,
            reference: true,
            mask2: true,
            ..base
        },
        // object keypoints 3D: root = the first bottom keypoint, 257 rows (past 64 lanes)
        MseCase {
            batch: 3,
            k: 257,
            d: 3,
            root: Some(128),
            ..base
        },
        // a reference and a root at once
        MseCase {
            batch: 4,
            k: 5,
            d: 2,
            root: Some(3),
            reference: true,
            roww: true,
            ..base
        },
    ];
    for (i, c) in cases.iter().enumerate() {
        run_mse(c, 100 + i as u64);
    }
}

/// Central differences of Σ rows against the twin's gradients.
fn check_fd(what: &str, x: &[f64], g: &[f64], f: impl Fn(&[f64]) -> f64, tol: f64) {
    let h = 1e-6;
    for i in 0..x.len() {
        let (mut a, mut b) = (x.to_vec(), x.to_vec());
        a[i] += h;
        b[i] -= h;
        let num = (f(&a) - f(&b)) / (2.0 * h);
        assert!(
            (num - g[i]).abs() <= tol * (1.0 + g[i].abs()),
            "{what} [{i}]: central difference {num} vs twin {}",
            g[i]
        );
    }
}

#[test]
fn mse_twin_gradient_matches_central_differences() {
    let (b, k, d) = (4, 5, 3);
    let mut rng = Rng::new(7);
    let pred = f64s(&rng.vec(b * k * d, 1.0));
    let label = f64s(&rng.vec(b * k * d, 1.0));
    let (rp, rl) = (f64s(&rng.vec(b * d, 1.0)), f64s(&rng.vec(b * d, 1.0)));
    let m = f64s(&mask(b));
    let rw: Vec<f64> = (0..b * k).map(|i| 0.3 + (i % 3) as f64).collect();
    for (root, norm) in [(None, Norm::ValidSamples), (Some(2), Norm::Batch)] {
        let run = |p: &[f64], r: &[f64]| {
            cpu::mse(
                b,
                k,
                d,
                p,
                &label,
                &m,
                None,
                Some(&rw),
                root,
                Some((r, &rl)),
                norm,
            )
        };
        let (_, g, gr) = run(&pred, &rp);
        assert!(g.iter().any(|&x| x != 0.0));
        check_fd("mse pred", &pred, &g, |p| run(p, &rp).0.iter().sum(), 1e-7);
        check_fd("mse ref", &rp, &gr, |r| run(&pred, r).0.iter().sum(), 1e-7);
    }
}

#[test]
fn mse_matches_hand_computed_values() {
    // Two samples, one masked; root-relative 2 × 2 keypoints; vector_loss normalisation.
    // sample 0: pred rows (1, 2), (4, 6); label rows (0, 0), (1, 1) → relative pred (3, 4),
    // relative label (1, 1) → residual (2, 3) → Σ r² = 13, over 1 valid sample · 2 · 2 = 3.25.
    let pred = [1.0, 2.0, 4.0, 6.0, 9.0, 9.0, 9.0, 9.0];
    let label = [0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0];
    let (rows, g, _) = cpu::mse(
        2,
        2,
        2,
        &pred,
        &label,
        &[1.0, 0.0],
        None,
        None,
        Some(0),
        None,
        Norm::ValidSamples,
    );
    assert_eq!(rows, vec![3.25, 0.0]);
    // ∂/∂row1 = 2 r / 4 = (1, 1.5); the root row takes the negative.
    assert_eq!(g, vec![-1.0, -1.5, 1.0, 1.5, 0.0, 0.0, 0.0, 0.0]);
}

fn rot(aa: [f64; 3]) -> Vec<f64> {
    axis_angle_to_matrix(aa).to_vec()
}

#[test]
fn geodesic_gpu_matches_twin_near_zero_and_pi() {
    let batch = 9;
    let mut rng = Rng::new(21);
    let mut pred = Vec::new();
    let mut label = Vec::new();
    let pi = std::f64::consts::PI;
    let angles = [0.0, 1e-4, 1e-2, 0.7, 2.0, pi - 1e-2, pi - 1e-4, 1.3, 3.0];
    for &a in &angles {
        let g = [
            rng.uniform() as f64,
            rng.uniform() as f64,
            rng.uniform() as f64,
        ];
        let gr = rot(g);
        let ax = [rng.uniform() as f64, rng.uniform() as f64, 0.5];
        let l = (ax[0] * ax[0] + ax[1] * ax[1] + ax[2] * ax[2]).sqrt();
        let d = rot([a * ax[0] / l, a * ax[1] / l, a * ax[2] / l]);
        // pred = G · D: M = Gᵀ pred = D, an angle of a.
        let p = hopgpu::kernels::rotations::cpu::matmul3(
            &gr.clone().try_into().unwrap(),
            &d.clone().try_into().unwrap(),
        );
        pred.extend_from_slice(&p);
        label.extend_from_slice(&gr);
    }
    let m: Vec<f32> = (0..batch).map(|b| (b != 7) as u8 as f32).collect();
    let pred32 = f32s(&pred);
    let label32 = f32s(&label);
    let t = [
        upload("pred rot", &[batch, 3, 3], &pred32),
        upload("label rot", &[batch, 3, 3], &label32),
        upload("mask", &[batch], &m),
        poisoned("grad", &[batch, 3, 3]),
        poisoned("rows", &[batch, STRIDE]),
    ];
    let mut plan = PlanBuilder::new(gpu());
    let v: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
    let grad = Grad {
        value: v[3],
        accumulate: false,
    };
    let out = Slot {
        rows: v[4],
        stride: STRIDE,
        slot: SLOT,
    };
    tl::geodesic(&mut plan, batch, v[0], v[1], v[2], 1.5, grad, out).unwrap();
    plan.build().unwrap().run(gpu()).unwrap();
    // The twin on the f32-rounded inputs the GPU saw.
    let (rows, g) = cpu::geodesic(batch, &f64s(&pred32), &f64s(&label32), &f64s(&m));
    let got_rows = rows_col(&gpu().download(&t[4]).unwrap(), batch);
    let got_g = gpu().download(&t[3]).unwrap();
    // Angles themselves (the twin on exact rotations is the angle we built).
    let n = 8.0;
    for (b, &a) in angles.iter().enumerate() {
        let want = if b == 7 { 0.0 } else { a / n };
        assert!(
            (got_rows[b] as f64 - want).abs() < 2e-4 / n,
            "sample {b}: θ/n {} vs {want}",
            got_rows[b]
        );
    }
    for b in 0..batch {
        let e = (got_rows[b] as f64 - rows[b]).abs();
        assert!(
            e < 1e-6,
            "sample {b}: rows {} vs twin {}",
            got_rows[b],
            rows[b]
        );
        // Gradients: bounded everywhere, and equal to the twin's where the angle is well
        // conditioned in f32 (θ ≥ 1e-2 from 0 and π).
        let gg = &got_g[b * 9..b * 9 + 9];
        assert!(gg
            .iter()
            .all(|x| x.is_finite() && x.abs() <= 1.5 / n as f32 * 1.01));
        if angles[b] >= 1e-2 && angles[b] <= pi - 1e-2 {
            let want: Vec<f32> = g[b * 9..b * 9 + 9]
                .iter()
                .map(|x| (1.5 * x) as f32)
                .collect();
            assert_close(&format!("geodesic grad {b}"), gg, &want, 2e-3);
        }
    }
}

#[test]
fn geodesic_twin_gradient_matches_central_differences() {
    let mut rng = Rng::new(5);
    let pi = std::f64::consts::PI;
    for &a in &[1e-3, 0.4, 1.9, pi - 1e-3] {
        let g = rot([0.3, -0.2, 0.9]);
        let d = rot([a * 0.6, a * 0.8, 0.0]);
        let mut p: Vec<f64> = hopgpu::kernels::rotations::cpu::matmul3(
            &g.clone().try_into().unwrap(),
            &d.try_into().unwrap(),
        )
        .to_vec();
        // off SO(3) a little, too: the loss is a function of any 3×3 matrix
        for x in p.iter_mut() {
            *x += 1e-4 * rng.uniform() as f64;
        }
        let mask = [1.0, 1.0];
        let pp: Vec<f64> = p.iter().chain(&rot([0.1, 0.2, 0.3])).cloned().collect();
        let gg: Vec<f64> = g.iter().chain(&rot([0.0, 0.0, 0.0])).cloned().collect();
        let (_, grad) = cpu::geodesic(2, &pp, &gg, &mask);
        let tol = if !(1e-2..=3.1).contains(&a) {
            1e-4
        } else {
            1e-7
        };
        check_fd(
            "geodesic",
            &pp,
            &grad,
            |x| cpu::geodesic(2, x, &gg, &mask).0.iter().sum(),
            tol,
        );
    }
    // exactly at 0: value 0, gradient 0 (the subgradient)
    let r = rot([0.2, 0.1, -0.4]);
    let (rows, grad) = cpu::geodesic(1, &r, &r, &[1.0]);
    assert!(rows[0].abs() < 1e-7 && grad.iter().all(|x| x.abs() < 1e-6));
}

#[test]
fn cross_entropy_gpu_matches_twin() {
    for &(batch, c) in &[(1usize, 1usize), (7, 33), (40, 5), (3, 300)] {
        let mut rng = Rng::new(c as u64 * 3 + batch as u64);
        let logits: Vec<f32> = rng.vec(batch * c, 30.0); // large: stability matters
        let labels: Vec<f32> = (0..batch)
            .map(|b| match b % 6 {
                5 => c as f32, // out of range: ignored
                4 => 0.5,      // not integral: ignored
                _ => ((b * 7) % c) as f32,
            })
            .collect();
        let m = mask(batch);
        let g0 = rng.vec(batch * c, 1.0);
        let t = [
            upload("logits", &[batch, c], &logits),
            upload("labels", &[batch], &labels),
            upload("mask", &[batch], &m),
            upload("grad", &[batch, c], &g0),
            poisoned("rows", &[batch, STRIDE]),
        ];
        let mut plan = PlanBuilder::new(gpu());
        let v: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
        let grad = Grad {
            value: v[3],
            accumulate: true,
        };
        let out = Slot {
            rows: v[4],
            stride: STRIDE,
            slot: SLOT,
        };
        tl::cross_entropy(&mut plan, batch, v[0], v[1], v[2], 0.7, grad, out).unwrap();
        plan.build().unwrap().run(gpu()).unwrap();
        let (rows, g) = cpu::cross_entropy(batch, c, &f64s(&logits), &f64s(&labels), &f64s(&m));
        let got_rows = rows_col(&gpu().download(&t[4]).unwrap(), batch);
        assert_close("ce rows", &got_rows, &f32s(&rows), 1e-5);
        let got_g = gpu().download(&t[3]).unwrap();
        assert_close("ce grad", &got_g, &expect_grad(&g0, &g, 0.7, true), 1e-5);
    }
}

#[test]
fn cross_entropy_twin_checks() {
    // uniform logits: ln C
    let (rows, _) = cpu::cross_entropy(1, 4, &[2.0; 4], &[3.0], &[1.0]);
    assert!((rows[0] - 4f64.ln()).abs() < 1e-12);
    let mut rng = Rng::new(9);
    let z = f64s(&rng.vec(3 * 6, 3.0));
    let labels = [2.0, 5.0, 0.0];
    let m = [1.0, 1.0, 0.0];
    let (_, g) = cpu::cross_entropy(3, 6, &z, &labels, &m);
    check_fd(
        "ce",
        &z,
        &g,
        |x| cpu::cross_entropy(3, 6, x, &labels, &m).0.iter().sum(),
        1e-7,
    );
}

struct ContactData {
    hand: Vec<f32>,
    object: Vec<f32>,
    dist: Vec<f32>,
    index: Vec<f32>,
    mask: Vec<f32>,
    hand_mask: Vec<f32>,
}

fn contact_data(batch: usize, v: usize, o: usize, seed: u64) -> ContactData {
    let mut rng = Rng::new(seed);
    ContactData {
        hand: rng.vec(batch * v * 3, 0.1),
        object: rng.vec(batch * o * 3, 0.1),
        // about a third within 3 mm
        dist: (0..batch * v)
            .map(|_| (rng.uniform() + 1.0) * 4.5e-3)
            .collect(),
        index: (0..batch * v)
            .map(|i| {
                if i % 97 == 3 {
                    o as f32
                } else {
                    ((i * 13) % o / 2) as f32
                }
            })
            .collect(),
        mask: mask(batch),
        hand_mask: (0..batch).map(|b| (b % 3 != 2) as u8 as f32).collect(),
    }
}

#[test]
fn contact_gpu_matches_twin() {
    for &(batch, v, o, acc) in &[
        (1usize, 1usize, 1usize, false),
        (7, 778, 257, true),
        (3, 65, 1000, false),
    ] {
        let cd = contact_data(batch, v, o, (v + o) as u64);
        let mut rng = Rng::new(1);
        let gh0 = grad_start(&mut rng, batch * v * 3, acc);
        let go0 = grad_start(&mut rng, batch * o * 3, acc);
        let t = [
            upload("hand", &[batch, v, 3], &cd.hand),
            upload("object", &[batch, o, 3], &cd.object),
            upload("dist", &[batch, v], &cd.dist),
            upload("index", &[batch, v], &cd.index),
            upload("mask", &[batch], &cd.mask),
            upload("hand mask", &[batch], &cd.hand_mask),
            upload("grad hand", &[batch, v, 3], &gh0),
            upload("grad object", &[batch, o, 3], &go0),
            poisoned("rows", &[batch, STRIDE]),
        ];
        let mut plan = PlanBuilder::new(gpu());
        let x: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
        let c = Contact {
            hand: x[0],
            object: x[1],
            dist: x[2],
            index: x[3],
            mask: x[4],
            hand_mask: x[5],
            threshold: 3e-3,
        };
        let g = |value, accumulate| Grad { value, accumulate };
        let out = Slot {
            rows: x[8],
            stride: STRIDE,
            slot: SLOT,
        };
        tl::contact_deviation(&mut plan, batch, &c, 1.3, g(x[6], acc), g(x[7], acc), out).unwrap();
        plan.build().unwrap().run(gpu()).unwrap();
        let (rows, gh, go) = cpu::contact_deviation(
            batch,
            v,
            o,
            &f64s(&cd.hand),
            &f64s(&cd.object),
            &f64s(&cd.dist),
            &f64s(&cd.index),
            &f64s(&cd.mask),
            &f64s(&cd.hand_mask),
            3e-3f32 as f64,
        );
        if batch > 1 {
            assert!(
                rows.iter().sum::<f64>() > 0.0,
                "no contact in the test data"
            );
        }
        let got_rows = rows_col(&gpu().download(&t[8]).unwrap(), batch);
        assert_close("contact rows", &got_rows, &f32s(&rows), 1e-5);
        let got = gpu().download(&t[6]).unwrap();
        assert_close(
            "contact hand grad",
            &got,
            &expect_grad(&gh0, &gh, 1.3, acc),
            1e-5,
        );
        let got = gpu().download(&t[7]).unwrap();
        assert_close(
            "contact object grad",
            &got,
            &expect_grad(&go0, &go, 1.3, acc),
            1e-5,
        );
    }
}

#[test]
fn contact_twin_checks() {
    // one sample, two contact vertices at distances 3 and 5 → mean 4; a third beyond the
    // threshold does not count; a masked sample does not count in the mean over samples.
    let hand = [
        0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 7.0, 7.0, 7.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
    ];
    let object = [3.0, 0.0, 0.0, 1.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let (rows, _, _) = cpu::contact_deviation(
        2,
        3,
        2,
        &hand,
        &object,
        &[0.0, 0.001, 0.01, 0.0, 0.0, 0.0],
        &[0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
        &[1.0, 0.0],
        &[1.0, 1.0],
        3e-3,
    );
    assert_eq!(rows, vec![4.0, 0.0]);
    let (b, v, o) = (3, 9, 4);
    let cd = contact_data(b, v, o, 77);
    let (h, ob) = (f64s(&cd.hand), f64s(&cd.object));
    let dist: Vec<f64> = (0..b * v)
        .map(|i| if i % 3 == 0 { 0.01 } else { 0.001 })
        .collect();
    let (idx, m, hm) = (f64s(&cd.index), vec![1.0; b], vec![1.0, 0.0, 1.0]);
    let f =
        |h: &[f64], ob: &[f64]| cpu::contact_deviation(b, v, o, h, ob, &dist, &idx, &m, &hm, 3e-3);
    let (_, gh, go) = f(&h, &ob);
    assert!(gh.iter().any(|&x| x != 0.0) && go.iter().any(|&x| x != 0.0));
    check_fd("contact hand", &h, &gh, |x| f(x, &ob).0.iter().sum(), 1e-6);
    check_fd(
        "contact object",
        &ob,
        &go,
        |x| f(&h, x).0.iter().sum(),
        1e-6,
    );
}

#[test]
fn all_masked_terms_are_zero_with_zero_gradient() {
    let (rows, g, _) = cpu::mse(
        2,
        3,
        3,
        &[1.0; 18],
        &[0.0; 18],
        &[0.0, 0.0],
        None,
        None,
        None,
        None,
        Norm::ValidSamples,
    );
    assert!(rows.iter().chain(&g).all(|&x| x == 0.0));
    let batch = 3;
    let t = [
        upload("pred", &[batch, 4], &[1.0; 12]),
        upload("label", &[batch, 4], &[0.0; 12]),
        upload("mask", &[batch], &[0.0; 3]),
        poisoned("grad", &[batch, 4]),
        poisoned("rows", &[batch, STRIDE]),
    ];
    let mut plan = PlanBuilder::new(gpu());
    let v: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
    let term = Mse {
        rows: 4,
        dim: 1,
        pred: v[0],
        label: v[1],
        mask: v[2],
        mask2: None,
        row_weights: None,
        root: None,
        reference: None,
        norm: Norm::ValidSamples,
    };
    let out = Slot {
        rows: v[4],
        stride: STRIDE,
        slot: SLOT,
    };
    tl::mse(
        &mut plan,
        batch,
        &term,
        1.0,
        Grad {
            value: v[3],
            accumulate: false,
        },
        out,
    )
    .unwrap();
    plan.build().unwrap().run(gpu()).unwrap();
    assert!(gpu().download(&t[3]).unwrap().iter().all(|&x| x == 0.0));
    assert!(rows_col(&gpu().download(&t[4]).unwrap(), batch)
        .iter()
        .all(|&x| x == 0.0));
}

#[test]
fn loss_total_sums_columns_and_weights() {
    for &(batch, stride, terms) in &[(1usize, 1usize, 1usize), (7, 70, 65), (33, 20, 18)] {
        let mut rng = Rng::new(stride as u64);
        let rows = rng.vec(batch * stride, 1.0);
        let w: Vec<f32> = (0..terms).map(|t| (t % 4) as f32 * 0.5).collect();
        let t = [
            upload("rows", &[batch, stride], &rows),
            upload("weights", &[terms], &w),
            poisoned("terms", &[terms + 1]),
        ];
        let mut plan = PlanBuilder::new(gpu());
        let v: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
        tl::loss_total(&mut plan, batch, v[0], stride, v[1], v[2]).unwrap();
        plan.build().unwrap().run(gpu()).unwrap();
        let mut want: Vec<f64> = (0..terms)
            .map(|j| (0..batch).map(|b| rows[b * stride + j] as f64).sum())
            .collect();
        want.push(want.iter().zip(&w).map(|(a, w)| a * *w as f64).sum());
        assert_close("terms", &gpu().download(&t[2]).unwrap(), &f32s(&want), 1e-5);
    }
}

#[test]
fn bad_shapes_and_weights_are_errors_naming_them() {
    let batch = 2;
    let t = [
        upload("hand kp3d pred", &[batch, 21, 3], &[0.0; 126]),
        upload("hand kp3d label", &[batch, 20, 3], &[0.0; 120]),
        upload("mask", &[batch], &[1.0; 2]),
        upload("grad", &[batch, 21, 3], &[0.0; 126]),
        upload("rows", &[batch, STRIDE], &[0.0; 6]),
    ];
    let mut plan = PlanBuilder::new(gpu());
    let v: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
    let mut term = Mse {
        rows: 21,
        dim: 3,
        pred: v[0],
        label: v[1],
        mask: v[2],
        mask2: None,
        row_weights: None,
        root: Some(0),
        reference: None,
        norm: Norm::Batch,
    };
    let g = Grad {
        value: v[3],
        accumulate: false,
    };
    let out = Slot {
        rows: v[4],
        stride: STRIDE,
        slot: SLOT,
    };
    let e = tl::mse(&mut plan, batch, &term, 1.0, g, out)
        .unwrap_err()
        .to_string();
    assert!(e.contains("hand kp3d label"), "{e}");
    term.label = v[0];
    let e = tl::mse(&mut plan, batch, &term, f32::NAN, g, out)
        .unwrap_err()
        .to_string();
    assert!(e.contains("weight"), "{e}");
    let e = tl::mse(&mut plan, batch, &term, -1.0, g, out)
        .unwrap_err()
        .to_string();
    assert!(e.contains("weight"), "{e}");
    let e = tl::geodesic(&mut plan, batch, v[0], v[0], v[2], 1.0, g, out)
        .unwrap_err()
        .to_string();
    assert!(e.contains("hand kp3d pred"), "{e}");
    let bad = Slot {
        slot: STRIDE,
        ..out
    };
    assert!(tl::mse(&mut plan, batch, &term, 1.0, g, bad).is_err());
    assert!(tl::mse(&mut plan, batch, &term, 1.0, g, out).is_ok());
}

mod full {
    use super::*;
    use hopgpu::hopformer::loss::{self, Hand, LossWeights, Masks, Object, Sample, TERMS};

    #[test]
    fn weights_presets_and_validation() {
        let jt = LossWeights::default();
        assert_eq!(jt, LossWeights::joint_transformer());
        assert_eq!(jt.get("mano/pose/r"), Some(10.0));
        assert_eq!(jt.get("mano/beta/l"), Some(0.001));
        let p = LossWeights::paper();
        assert_eq!(p.get("mano/kp3d/l"), Some(10.0));
        assert_eq!(p.get("object/class"), Some(0.001));
        assert_eq!(p.get("object/rot_geodesic"), Some(1.0));
        let mut w = jt.clone();
        w.set("object/kp3d", f32::NAN).unwrap();
        w.set("cd/lo", -1.0).unwrap();
        let e = w.validate().unwrap_err().to_string();
        assert!(e.contains("object/kp3d") && e.contains("cd/lo"), "{e}");
        assert!(w.set("no/such", 1.0).is_err());
    }

    /// The whole loss on the GPU against the twins composed by hand here.
    #[test]
    fn record_matches_twin_terms_and_a_shared_gradient() {
        let (b, vh, vo, ko, c) = (3usize, 50usize, 40usize, 8usize, 5usize);
        let mut rng = Rng::new(99);
        let mut keep: Vec<(String, Vec<f32>, Tensor)> = Vec::new();
        let mut plan = PlanBuilder::new(gpu());
        let mut t = |name: &str, shape: &[usize], data: Vec<f32>, plan: &mut PlanBuilder| {
            let x = upload(name, shape, &data);
            let v = plan.external(&x);
            keep.push((name.to_string(), data, x));
            v
        };
        let mut sample = |tag: &str, plan: &mut PlanBuilder, rng: &mut Rng| {
            let mut hand = |s: &str, plan: &mut PlanBuilder, rng: &mut Rng| Hand {
                pose: t(
                    &format!("{tag} {s} pose"),
                    &[b, 16, 9],
                    rng.vec(b * 144, 1.0),
                    plan,
                ),
                betas: t(
                    &format!("{tag} {s} betas"),
                    &[b, 10],
                    rng.vec(b * 10, 1.0),
                    plan,
                ),
                kp3d: t(
                    &format!("{tag} {s} kp3d"),
                    &[b, 21, 3],
                    rng.vec(b * 63, 0.1),
                    plan,
                ),
                kp2d: t(
                    &format!("{tag} {s} kp2d"),
                    &[b, 21, 2],
                    rng.vec(b * 42, 1.0),
                    plan,
                ),
                cam_t: t(
                    &format!("{tag} {s} cam_t"),
                    &[b, 3],
                    rng.vec(b * 3, 1.0),
                    plan,
                ),
                verts: t(
                    &format!("{tag} {s} verts"),
                    &[b, vh, 3],
                    rng.vec(b * vh * 3, 0.05),
                    plan,
                ),
            };
            let right = hand("right", plan, rng);
            let left = hand("left", plan, rng);
            let rot: Vec<f32> = (0..b)
                .flat_map(|_| {
                    let a = [
                        rng.uniform() as f64,
                        rng.uniform() as f64,
                        rng.uniform() as f64,
                    ];
                    f32s(&rot(a))
                })
                .collect();
            let class: Vec<f32> = if tag == "pred" {
                rng.vec(b * c, 2.0)
            } else {
                (0..b).map(|i| (i % c) as f32).collect()
            };
            let cshape = if tag == "pred" { vec![b, c] } else { vec![b] };
            let object = Object {
                rot: t(&format!("{tag} rot"), &[b, 9], rot, plan),
                cam_t: t(
                    &format!("{tag} o cam_t"),
                    &[b, 3],
                    rng.vec(b * 3, 1.0),
                    plan,
                ),
                radian: t(&format!("{tag} radian"), &[b, 1], rng.vec(b, 1.0), plan),
                kp3d: t(
                    &format!("{tag} o kp3d"),
                    &[b, ko, 3],
                    rng.vec(b * ko * 3, 0.1),
                    plan,
                ),
                kp2d: t(
                    &format!("{tag} o kp2d"),
                    &[b, ko, 2],
                    rng.vec(b * ko * 2, 1.0),
                    plan,
                ),
                class: t(&format!("{tag} class"), &cshape, class, plan),
                verts: t(
                    &format!("{tag} o verts"),
                    &[b, vo, 3],
                    rng.vec(b * vo * 3, 0.05),
                    plan,
                ),
            };
            Sample {
                right,
                left,
                object,
            }
        };
        let pred = sample("pred", &mut plan, &mut rng);
        let label = sample("label", &mut plan, &mut rng);
        let dist: Vec<f32> = (0..b * vh)
            .map(|i| if i % 3 == 0 { 1e-3 } else { 1e-2 })
            .collect();
        let idx: Vec<f32> = (0..b * vh).map(|i| (i % vo) as f32).collect();
        let masks = Masks {
            right: t("right valid", &[b], vec![1.0, 1.0, 0.0], &mut plan),
            left: t("left valid", &[b], vec![1.0, 0.0, 1.0], &mut plan),
            right_joints: t("right joints", &[b, 21], vec![1.0; b * 21], &mut plan),
            left_joints: t("left joints", &[b, 21], vec![1.0; b * 21], &mut plan),
            object: t("object valid", &[b], vec![1.0; b], &mut plan),
            object_keypoints: t("object kp valid", &[b], vec![1.0, 0.0, 1.0], &mut plan),
            articulated: t("articulated", &[b], vec![0.0, 1.0, 1.0], &mut plan),
            contact_right: (
                t("dist ro", &[b, vh], dist.clone(), &mut plan),
                t("idx ro", &[b, vh], idx.clone(), &mut plan),
            ),
            contact_left: (
                t("dist lo", &[b, vh], dist.clone(), &mut plan),
                t("idx lo", &[b, vh], idx.clone(), &mut plan),
            ),
        };
        let w = LossWeights::paper();
        let out = loss::record(&mut plan, b, &pred, &label, &masks, &w).unwrap();
        let built = plan.build().unwrap();
        built.run(gpu()).unwrap();
        let terms = gpu().download(built.output(out.terms).unwrap()).unwrap();
        let gcam = gpu()
            .download(built.output(out.grads.right.cam_t).unwrap())
            .unwrap();
        let d = |name: &str| -> Vec<f64> { f64s(&keep.iter().find(|k| k.0 == name).unwrap().1) };
        let vs = Norm::ValidSamples;
        let sum = |v: &[f64]| v.iter().sum::<f64>();
        let (mr, ml, mo) = (d("right valid"), d("left valid"), d("object valid"));
        // a few terms through the twins
        let cam_r = cpu::mse(
            b,
            1,
            3,
            &d("pred right cam_t"),
            &d("label right cam_t"),
            &mr,
            None,
            None,
            None,
            None,
            vs,
        );
        let transl_l = cpu::mse(
            b,
            1,
            3,
            &d("pred left cam_t"),
            &d("label left cam_t"),
            &ml,
            Some(&mr),
            None,
            None,
            Some((&d("pred right cam_t"), &d("label right cam_t"))),
            vs,
        );
        let transl_o = cpu::mse(
            b,
            1,
            3,
            &d("pred o cam_t"),
            &d("label o cam_t"),
            &mo,
            Some(&mr),
            None,
            None,
            Some((&d("pred right cam_t"), &d("label right cam_t"))),
            vs,
        );
        let kp3d_o = cpu::mse(
            b,
            ko,
            3,
            &d("pred o kp3d"),
            &d("label o kp3d"),
            &mo,
            Some(&d("object kp valid")),
            None,
            Some(ko / 2),
            None,
            vs,
        );
        let geo = cpu::geodesic(b, &d("pred rot"), &d("label rot"), &mo);
        let ce = cpu::cross_entropy(b, c, &d("pred class"), &d("label class"), &mo);
        let cd = cpu::contact_deviation(
            b,
            vh,
            vo,
            &d("pred left verts"),
            &d("pred o verts"),
            &f64s(&dist),
            &f64s(&idx),
            &mo,
            &ml,
            3e-3f32 as f64,
        );
        let at = |n: &str| TERMS.iter().position(|t| *t == n).unwrap();
        for (name, want) in [
            ("mano/cam_t/r", sum(&cam_r.0)),
            ("mano/transl/l", sum(&transl_l.0)),
            ("object/transl", sum(&transl_o.0)),
            ("object/kp3d", sum(&kp3d_o.0)),
            ("object/rot_geodesic", sum(&geo.0)),
            ("object/class", sum(&ce.0)),
            ("cd/lo", sum(&cd.0)),
        ] {
            let got = terms[at(name)] as f64;
            assert!(
                (got - want).abs() <= 1e-5 * want.abs().max(1e-3),
                "{name}: {got} vs {want}"
            );
        }
        // the total is Σ w_t term_t over the terms read back
        let total: f64 = terms[..TERMS.len()]
            .iter()
            .zip(&w.0)
            .map(|(a, b)| *a as f64 * *b as f64)
            .sum();
        assert!((terms[TERMS.len()] as f64 - total).abs() <= 1e-5 * total.abs());
        // right cam_t: its own term, and the reference of both relative translations
        let wg = |n: &str| w.get(n).unwrap() as f64;
        let want: Vec<f32> = (0..b * 3)
            .map(|i| {
                (wg("mano/cam_t/r") * cam_r.1[i]
                    + wg("mano/transl/l") * transl_l.2[i]
                    + wg("object/transl") * transl_o.2[i]) as f32
            })
            .collect();
        assert_close("d total / d right cam_t", &gcam, &want, 1e-5);
    }
}
