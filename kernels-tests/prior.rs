use crate::common::*;
use hopgpu::kernels::prior::{self, cpu, Prior};

#[test]
fn gpu_matches_twin_and_accumulates() {
    for &(count, batch, per_batch) in &[
        (1usize, 1usize, false),
        (10, 3, true),
        (51, 7, false),
        (257, 2, true),
    ] {
        let mut rng = Rng::new(count as u64 + 10 * batch as u64);
        let params = rng.vec(batch * count, 1.0);
        let nref = if per_batch { batch } else { 1 };
        let reference = rng.vec(nref * count, 1.0);
        let quad: Vec<f32> = (0..count).map(|j| (j % 3) as f32 * 0.5).collect();
        let norm: Vec<f32> = (0..count).map(|j| ((j + 1) % 2) as f32).collect();
        let grads0 = rng.vec(batch * count, 1.0);
        let t = [
            upload("params", &[batch, count], &params),
            upload("ref", &[nref, count], &reference),
            upload("quad", &[count], &quad),
            upload("norm", &[count], &norm),
            upload("grads", &[batch, count], &grads0),
            upload("losses", &[batch, 4], &vec![0.0; batch * 4]),
        ];
        let mut plan = hopgpu::PlanBuilder::new(gpu());
        let v: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
        let pr = Prior {
            reference: v[1],
            quad: v[2],
            norm: v[3],
        };
        prior::param_prior(&mut plan, batch, v[0], &pr, v[4], v[5], (4, 1)).unwrap();
        plan.build().unwrap().run(gpu()).unwrap();
        let got_g = gpu().download(&t[4]).unwrap();
        let got_l = gpu().download(&t[5]).unwrap();
        let f = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
        for b in 0..batch {
            let rb = if per_batch { b } else { 0 };
            let (lq, ln, g) = cpu::param_prior(
                &f(&params[b * count..(b + 1) * count]),
                &f(&reference[rb * count..(rb + 1) * count]),
                &f(&quad),
                &f(&norm),
            );
            let want: Vec<f32> = g
                .iter()
                .zip(&grads0[b * count..])
                .map(|(g, g0)| (g + *g0 as f64) as f32)
                .collect();
            assert_close(
                "prior grads",
                &got_g[b * count..(b + 1) * count],
                &want,
                1e-5,
            );
            assert_close(
                "prior losses",
                &got_l[b * 4 + 1..b * 4 + 3],
                &[lq as f32, ln as f32],
                1e-5,
            );
        }
    }
}

#[test]
fn twin_gradient_matches_central_differences() {
    let mut rng = Rng::new(3);
    let f = |v: Vec<f32>| v.into_iter().map(|x| x as f64).collect::<Vec<f64>>();
    let (p, r) = (f(rng.vec(12, 1.0)), f(rng.vec(12, 1.0)));
    let quad: Vec<f64> = (0..12).map(|j| (j % 4) as f64 * 0.3).collect();
    let norm: Vec<f64> = (0..12).map(|j| (j % 3 != 0) as u8 as f64 * 0.7).collect();
    let total = |p: &[f64]| {
        let (a, b, _) = cpu::param_prior(p, &r, &quad, &norm);
        a + b
    };
    let (_, _, g) = cpu::param_prior(&p, &r, &quad, &norm);
    for i in 0..12 {
        let (mut a, mut b) = (p.clone(), p.clone());
        a[i] += 1e-6;
        b[i] -= 1e-6;
        let num = (total(&a) - total(&b)) / 2e-6;
        assert!((num - g[i]).abs() < 1e-7, "{i}: {num} vs {}", g[i]);
    }
}
