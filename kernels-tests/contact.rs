use crate::common::*;
use hopgpu::kernels::contact::{self, cpu, Csr};

/// A random sparse map with some empty rows and repeated columns.
fn random_csr(rows: usize, cols: usize, seed: u64) -> Csr {
    let mut rng = Rng::new(seed);
    let lists: Vec<Vec<(u32, f32)>> = (0..rows)
        .map(|r| {
            let n = (rng.next_u64() % 4) as usize * usize::from(r % 5 != 3);
            (0..n)
                .map(|_| ((rng.next_u64() % cols as u64) as u32, rng.uniform()))
                .collect()
        })
        .collect();
    Csr::from_rows(&lists, cols).unwrap()
}

#[test]
fn sparse_gather_and_its_transpose_match_twin() {
    for &(rows, cols, batch) in &[(1usize, 1usize, 1usize), (7, 33, 3), (257, 65, 2)] {
        let m = random_csr(rows, cols, rows as u64 * 31 + cols as u64);
        for (map, n_in) in [(m.clone(), cols), (m.transpose(), rows)] {
            let x = Rng::new(7 + n_in as u64).vec(batch * n_in * 3, 1.0);
            let dev = map.upload(gpu(), "map").unwrap();
            let tx = upload("x", &[batch, n_in, 3], &x);
            let out = poisoned("out", &[batch, map.rows, 3]);
            let mut plan = hopgpu::PlanBuilder::new(gpu());
            let (xv, ov) = (plan.external(&tx), plan.external(&out));
            contact::sparse_gather(&mut plan, batch, &dev, xv, ov).unwrap();
            plan.build().unwrap().run(gpu()).unwrap();
            let got = gpu().download(&out).unwrap();
            let want: Vec<f32> = (0..batch)
                .flat_map(|b| {
                    let xb: Vec<f64> = x[b * n_in * 3..(b + 1) * n_in * 3]
                        .iter()
                        .map(|&v| v as f64)
                        .collect();
                    cpu::sparse_gather(&map, &xb)
                })
                .map(|v| v as f32)
                .collect();
            assert_close(&format!("gather {rows}x{cols} b{batch}"), &got, &want, 1e-6);
        }
    }
}

#[test]
fn transpose_is_the_adjoint() {
    // ⟨M x, y⟩ = ⟨x, Mᵀ y⟩ on the twin: the transpose carries gradients exactly.
    let m = random_csr(40, 23, 5);
    let x: Vec<f64> = Rng::new(1)
        .vec(23 * 3, 1.0)
        .iter()
        .map(|&v| v as f64)
        .collect();
    let y: Vec<f64> = Rng::new(2)
        .vec(40 * 3, 1.0)
        .iter()
        .map(|&v| v as f64)
        .collect();
    let mx = cpu::sparse_gather(&m, &x);
    let mty = cpu::sparse_gather(&m.transpose(), &y);
    let a: f64 = mx.iter().zip(&y).map(|(p, q)| p * q).sum();
    let b: f64 = x.iter().zip(&mty).map(|(p, q)| p * q).sum();
    assert!((a - b).abs() < 1e-9 * a.abs().max(1.0), "{a} vs {b}");
}

#[test]
fn out_of_range_columns_are_errors() {
    let e = Csr::from_rows(&[vec![(0, 1.0)], vec![(9, 0.5)]], 4).unwrap_err();
    assert!(e.to_string().contains("row 1"), "{e}");
    assert!(Csr::from_rows(&[vec![(0, f32::NAN)]], 4).is_err());
}

#[test]
fn contact_loss_matches_twin_shared_and_per_batch_hands() {
    for &(c, batch) in &[(1usize, 1usize), (7, 3), (257, 2), (33, 7)] {
        let mut rng = Rng::new(c as u64 * 3 + batch as u64);
        let object = rng.vec(batch * c * 3, 0.05);
        for per_batch in [false, true] {
            let nh = if per_batch { batch } else { 1 };
            let mut hand = rng.vec(nh * c * 3, 0.05);
            // One coincident pair: its subgradient is 0, not NaN.
            hand[..3].copy_from_slice(&object[..3]);
            let (stride, slot, weight) = (3usize, 1usize, 2.5f32);
            let th = upload("hand", &[nh, c, 3], &hand);
            let to = upload("obj", &[batch, c, 3], &object);
            let go = poisoned("go", &[batch, c, 3]);
            let gh = poisoned("gh", &[batch, c, 3]);
            let losses = upload("losses", &[batch, stride], &vec![0.0; batch * stride]);
            let mut plan = hopgpu::PlanBuilder::new(gpu());
            let v: Vec<_> = [&th, &to, &go, &gh, &losses]
                .iter()
                .map(|t| plan.external(t))
                .collect();
            contact::contact_loss(
                &mut plan,
                batch,
                weight,
                contact::ContactForm::MeanDistance,
                v[0],
                v[1],
                v[2],
                v[3],
                v[4],
                (stride, slot),
            )
            .unwrap();
            plan.build().unwrap().run(gpu()).unwrap();
            let (got_l, got_go, got_gh) = (
                gpu().download(&losses).unwrap(),
                gpu().download(&go).unwrap(),
                gpu().download(&gh).unwrap(),
            );
            for b in 0..batch {
                let f = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
                let hb = if per_batch { b } else { 0 };
                let (l, g) = cpu::contact_loss(
                    &f(&hand[hb * c * 3..(hb + 1) * c * 3]),
                    &f(&object[b * c * 3..(b + 1) * c * 3]),
                );
                let want_go: Vec<f32> = g.iter().map(|&x| (x * weight as f64) as f32).collect();
                let want_gh: Vec<f32> = want_go.iter().map(|&x| -x).collect();
                let r = b * c * 3..(b + 1) * c * 3;
                assert_close(
                    "contact loss",
                    &got_l[b * stride + slot..][..1],
                    &[l as f32],
                    1e-5,
                );
                assert_close("∂L/∂o", &got_go[r.clone()], &want_go, 1e-5);
                assert_close("∂L/∂h", &got_gh[r], &want_gh, 1e-5);
            }
        }
    }
}

#[test]
fn contact_twin_gradient_matches_central_differences() {
    let c = 9;
    let mut rng = Rng::new(77);
    let hand: Vec<f64> = rng.vec(c * 3, 0.05).iter().map(|&v| v as f64).collect();
    let object: Vec<f64> = rng.vec(c * 3, 0.05).iter().map(|&v| v as f64).collect();
    let (_, g) = cpu::contact_loss(&hand, &object);
    let eps = 1e-7;
    for i in 0..c * 3 {
        let (mut p, mut m) = (object.clone(), object.clone());
        p[i] += eps;
        m[i] -= eps;
        let num = (cpu::contact_loss(&hand, &p).0 - cpu::contact_loss(&hand, &m).0) / (2.0 * eps);
        assert!(
            (num - g[i]).abs() < 1e-6,
            "component {i}: {num} vs {}",
            g[i]
        );
    }
}

#[test]
fn contact_loss_mean_squared_matches_twin_shared_and_per_batch_hands() {
    for &(c, batch) in &[(1usize, 1usize), (7, 3), (257, 2), (33, 7)] {
        let mut rng = Rng::new(c as u64 * 5 + batch as u64);
        let object = rng.vec(batch * c * 3, 0.05);
        for per_batch in [false, true] {
            let nh = if per_batch { batch } else { 1 };
            let mut hand = rng.vec(nh * c * 3, 0.05);
            // A coincident pair contributes 0 and has gradient 0.
            hand[..3].copy_from_slice(&object[..3]);
            let (stride, slot, weight) = (4usize, 3usize, 1.5f32);
            let th = upload("hand", &[nh, c, 3], &hand);
            let to = upload("obj", &[batch, c, 3], &object);
            let go = poisoned("go", &[batch, c, 3]);
            let gh = poisoned("gh", &[batch, c, 3]);
            let losses = poisoned("losses", &[batch, stride]);
            let mut plan = hopgpu::PlanBuilder::new(gpu());
            let v: Vec<_> = [&th, &to, &go, &gh, &losses]
                .iter()
                .map(|t| plan.external(t))
                .collect();
            contact::contact_loss(
                &mut plan,
                batch,
                weight,
                contact::ContactForm::MeanSquared,
                v[0],
                v[1],
                v[2],
                v[3],
                v[4],
                (stride, slot),
            )
            .unwrap();
            plan.build().unwrap().run(gpu()).unwrap();
            let (got_l, got_go, got_gh) = (
                gpu().download(&losses).unwrap(),
                gpu().download(&go).unwrap(),
                gpu().download(&gh).unwrap(),
            );
            for b in 0..batch {
                let f = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
                let hb = if per_batch { b } else { 0 };
                let (hs, os) = (
                    f(&hand[hb * c * 3..(hb + 1) * c * 3]),
                    f(&object[b * c * 3..(b + 1) * c * 3]),
                );
                let (l, g) = cpu::contact_loss_mean_squared(&hs, &os);
                // Independent of the twin: the mean of the squared components, as torch's
                // mse_loss takes it.
                let m = hs
                    .iter()
                    .zip(&os)
                    .map(|(h, o)| (h - o).powi(2))
                    .sum::<f64>()
                    / (3 * c) as f64;
                assert!((l - m).abs() <= 1e-12 * m.max(1e-30), "{l} vs {m}");
                let want_go: Vec<f32> = g.iter().map(|&x| (x * weight as f64) as f32).collect();
                let want_gh: Vec<f32> = want_go.iter().map(|&x| -x).collect();
                let r = b * c * 3..(b + 1) * c * 3;
                let what = format!("mean squared C {c} batch {b}/{batch} per-batch {per_batch}");
                assert_close(
                    &format!("{what} loss"),
                    &got_l[b * stride + slot..][..1],
                    &[l as f32],
                    1e-5,
                );
                assert_close(&format!("{what} ∂L/∂o"), &got_go[r.clone()], &want_go, 1e-5);
                assert_close(&format!("{what} ∂L/∂h"), &got_gh[r], &want_gh, 1e-5);
            }
        }
    }
}

#[test]
fn contact_mean_squared_twin_gradient_matches_central_differences() {
    let c = 9;
    let mut rng = Rng::new(78);
    let hand: Vec<f64> = rng.vec(c * 3, 0.05).iter().map(|&v| v as f64).collect();
    let object: Vec<f64> = rng.vec(c * 3, 0.05).iter().map(|&v| v as f64).collect();
    let (_, g) = cpu::contact_loss_mean_squared(&hand, &object);
    let loss = |h: &[f64], o: &[f64]| cpu::contact_loss_mean_squared(h, o).0;
    let eps = 1e-6;
    for i in 0..c * 3 {
        let (mut p, mut m) = (object.clone(), object.clone());
        p[i] += eps;
        m[i] -= eps;
        let num_o = (loss(&hand, &p) - loss(&hand, &m)) / (2.0 * eps);
        let (mut p, mut m) = (hand.clone(), hand.clone());
        p[i] += eps;
        m[i] -= eps;
        let num_h = (loss(&p, &object) - loss(&m, &object)) / (2.0 * eps);
        assert!((num_o - g[i]).abs() < 1e-9, "∂/∂o {i}: {num_o} vs {}", g[i]);
        assert!(
            (num_h + g[i]).abs() < 1e-9,
            "∂/∂h {i}: {num_h} vs {}",
            -g[i]
        );
    }
}
