//! Attention backward: the twin against central differences (f64) of attention (cross and
//! packed self-attention), both backward paths against the twin at awkward token counts and
//! head dims, outputs poisoned with NaN; the gradients of a packed projection into one tensor.

use crate::common::*;
use hopgpu::kernels::attention::{self, AttentionDesc, AttentionPath, Rows};
use hopgpu::kernels::attention_backward::{self as ab, cpu, GradRows};
use hopgpu::kernels::linear::LinearVariant;
use hopgpu::PlanBuilder;

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

fn f32s(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

/// Attention from its definition in f64 (softmax(scale · q kᵀ) v per batch and head).
fn attention_f64(d: &AttentionDesc, q: &[f64], k: &[f64], v: &[f64], out: &mut [f64]) {
    let dh = d.head_dim;
    for b in 0..d.batch {
        for h in 0..d.heads {
            let at = |r: &Rows, i: usize| r.off + b * r.batch_stride + i * r.row_stride + h * dh;
            for t in 0..d.t {
                let qb = at(&d.q, t);
                let sc: Vec<f64> = (0..d.s)
                    .map(|s| {
                        let kb = at(&d.k, s);
                        d.scale as f64 * (0..dh).map(|i| q[qb + i] * k[kb + i]).sum::<f64>()
                    })
                    .collect();
                let m = sc.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let e: Vec<f64> = sc.iter().map(|x| (x - m).exp()).collect();
                let z: f64 = e.iter().sum();
                let ob = b * d.out.batch_stride + t * d.out.row_stride + h * dh;
                for i in 0..dh {
                    out[ob + i] = (0..d.s).map(|s| e[s] * v[at(&d.v, s) + i]).sum::<f64>() / z;
                }
            }
        }
    }
}

fn rel64(got: &[f64], want: &[f64]) -> f64 {
    let num: f64 = got.iter().zip(want).map(|(a, b)| (a - b).powi(2)).sum();
    let den: f64 = want.iter().map(|b| b * b).sum();
    if got.len() != want.len() || got.iter().any(|v| !v.is_finite()) {
        return f64::INFINITY;
    }
    if den == 0.0 {
        // One key: q and k do not move the output, both gradients are zero.
        return num.sqrt();
    }
    (num / den).sqrt()
}

fn desc(bsz: usize, t: usize, s: usize, heads: usize, dh: usize, packed: bool) -> AttentionDesc {
    let w = heads * dh;
    let scale = 1.0 / (dh as f32).sqrt();
    if packed {
        AttentionDesc {
            batch: bsz,
            t,
            s: t,
            heads,
            head_dim: dh,
            scale,
            q: Rows::packed(0, t, 3 * w),
            k: Rows::packed(w, t, 3 * w),
            v: Rows::packed(2 * w, t, 3 * w),
            out: Rows::packed(0, t, w),
        }
    } else {
        AttentionDesc {
            batch: bsz,
            t,
            s,
            heads,
            head_dim: dh,
            scale,
            q: Rows::packed(0, t, w),
            k: Rows::packed(0, s, w),
            v: Rows::packed(0, s, w),
            out: Rows::packed(0, t, w),
        }
    }
}

#[test]
fn attention_backward_twin_matches_central_differences() {
    let mut rng = Rng::new(1421);
    for &(bsz, t, s, heads, dh, packed) in &[
        (1usize, 1usize, 1usize, 1usize, 1usize, false),
        (2, 3, 4, 2, 3, false),
        (1, 5, 2, 3, 2, false),
        (2, 4, 4, 2, 3, true),
    ] {
        let d = desc(bsz, t, s, heads, dh, packed);
        let w = heads * dh;
        let (q, k, v) = if packed {
            let qkv = rng.vec(bsz * t * 3 * w, 1.5);
            (qkv.clone(), qkv.clone(), qkv)
        } else {
            (
                rng.vec(bsz * t * w, 1.5),
                rng.vec(bsz * d.s * w, 1.5),
                rng.vec(bsz * d.s * w, 1.5),
            )
        };
        let wts = f64s(&rng.vec(bsz * t * w, 1.0));
        // The f64 forward below is the forward twin's function.
        let mut fwd = vec![0.0; bsz * t * w];
        attention_f64(&d, &f64s(&q), &f64s(&k), &f64s(&v), &mut fwd);
        let mut twin = vec![0.0f32; bsz * t * w];
        attention::cpu::attention(&d, &q, &k, &v, &mut twin);
        assert!(
            rel64(&fwd, &f64s(&twin)) < 1e-6,
            "f64 forward ≠ forward twin"
        );
        let (q, k, v) = (f64s(&q), f64s(&k), f64s(&v));
        let loss = |q: &[f64], k: &[f64], v: &[f64]| -> f64 {
            let mut out = vec![0.0; bsz * t * w];
            attention_f64(&d, q, k, v, &mut out);
            out.iter().zip(&wts).map(|(a, b)| a * b).sum()
        };
        let central = |x: &[f64], f: &dyn Fn(&[f64]) -> f64| -> Vec<f64> {
            let mut p = x.to_vec();
            (0..p.len())
                .map(|i| {
                    let h = 1e-5;
                    let c = p[i];
                    p[i] = c + h;
                    let up = f(&p);
                    p[i] = c - h;
                    let down = f(&p);
                    p[i] = c;
                    (up - down) / (2.0 * h)
                })
                .collect()
        };
        let g = GradRows::like_inputs(&d);
        let (mut dq, mut dk, mut dv) = (vec![0.0; q.len()], vec![0.0; k.len()], vec![0.0; v.len()]);
        cpu::attention_backward(&d, &g, &q, &k, &v, &wts, &mut dq, &mut dk, &mut dv);
        let errs: Vec<f64> = if packed {
            // One tensor: the three gradients fill disjoint columns of ∂L/∂qkv.
            let all: Vec<f64> = (0..q.len()).map(|i| dq[i] + dk[i] + dv[i]).collect();
            let num = central(&q, &|p| loss(p, p, p));
            vec![rel64(&all, &num)]
        } else {
            vec![
                rel64(&dq, &central(&q, &|p| loss(p, &k, &v))),
                rel64(&dk, &central(&k, &|p| loss(&q, p, &v))),
                rel64(&dv, &central(&v, &|p| loss(&q, &k, p))),
            ]
        };
        eprintln!(
            "attention_backward FD b{bsz} t{t} s{} h{heads} dh{dh} packed={packed}: {errs:?}",
            d.s
        );
        for e in errs {
            assert!(
                e <= 1e-6,
                "b{bsz} t{t} h{heads} dh{dh} packed={packed}: {e:.3e}"
            );
        }
    }
}

/// Every backward path this adapter can run.
fn paths() -> Vec<AttentionPath> {
    let mut v = vec![AttentionPath::Fused];
    let lv = LinearVariant::for_adapter(gpu());
    v.push(AttentionPath::Matmul(lv));
    v
}

fn check(bsz: usize, t: usize, s: usize, heads: usize, dh: usize, packed: bool, seed: u64) -> f64 {
    let mut rng = Rng::new(seed);
    let d = desc(bsz, t, s, heads, dh, packed);
    let w = heads * dh;
    let (q, k, v) = if packed {
        let qkv = rng.vec(bsz * t * 3 * w, 2.0);
        (qkv.clone(), qkv.clone(), qkv)
    } else {
        (
            rng.vec(bsz * t * w, 2.0),
            rng.vec(bsz * d.s * w, 2.0),
            rng.vec(bsz * d.s * w, 2.0),
        )
    };
    let d_out = rng.vec(bsz * t * w, 1.0);
    let g = GradRows::like_inputs(&d);
    let (mut wq, mut wk, mut wv) = (vec![0.0; q.len()], vec![0.0; k.len()], vec![0.0; v.len()]);
    let (q64, k64, v64) = (f64s(&q), f64s(&k), f64s(&v));
    cpu::attention_backward(
        &d,
        &g,
        &q64,
        &k64,
        &v64,
        &f64s(&d_out),
        &mut wq,
        &mut wk,
        &mut wv,
    );
    let gp = gpu();
    let ins = [
        upload("q", &[q.len()], &q),
        upload("k", &[k.len()], &k),
        upload("v", &[v.len()], &v),
        upload("d_out", &[bsz, t, w], &d_out),
    ];
    let mut worst = 0.0f64;
    for path in paths() {
        let what = format!(
            "attention_backward {path:?} b{bsz} t{t} s{} h{heads} dh{dh} packed={packed}",
            d.s
        );
        let mut plan = PlanBuilder::new(gp);
        let iv: Vec<_> = ins.iter().map(|x| plan.external(x)).collect();
        if packed {
            // ∂L/∂qkv in one tensor, at the inputs' offsets.
            let out = poisoned("d_qkv", &[q.len()]);
            let o = plan.external(&out);
            ab::attention_backward_with(
                &mut plan, path, &d, &g, iv[0], iv[1], iv[2], iv[3], o, o, o,
            )
            .expect("record");
            plan.build().expect("build").run(gp).expect("run");
            let got = gp.download(&out).expect("download");
            let want: Vec<f32> = (0..q.len())
                .map(|i| (wq[i] + wk[i] + wv[i]) as f32)
                .collect();
            worst = worst.max(rel_err(&got, &want));
            assert_close(&format!("{what} d_qkv"), &got, &want, 1e-4);
        } else {
            let outs = [
                poisoned("dq", &[q.len()]),
                poisoned("dk", &[k.len()]),
                poisoned("dv", &[v.len()]),
            ];
            let o: Vec<_> = outs.iter().map(|x| plan.external(x)).collect();
            ab::attention_backward_with(
                &mut plan, path, &d, &g, iv[0], iv[1], iv[2], iv[3], o[0], o[1], o[2],
            )
            .expect("record");
            plan.build().expect("build").run(gp).expect("run");
            for (t, (want, name)) in outs.iter().zip([(&wq, "dq"), (&wk, "dk"), (&wv, "dv")]) {
                let got = gp.download(t).expect("download");
                worst = worst.max(rel_err(&got, &f32s(want)));
                assert_close(&format!("{what} {name}"), &got, &f32s(want), 1e-4);
            }
        }
    }
    worst
}

#[test]
fn attention_backward_matches_twin_any_token_counts_and_head_dims() {
    let mut seed = 1430;
    let mut worst = 0.0f64;
    for &(t, s) in &[
        (1usize, 1usize),
        (7, 33),
        (33, 7),
        (257, 5),
        (3, 1100),
        (600, 2),
    ] {
        for &dh in &[1usize, 7, 33, 80] {
            seed += 1;
            worst = worst.max(check(2, t, s, 3, dh, false, seed));
        }
    }
    eprintln!("attention_backward cross, worst {worst:.1e}");
}

#[test]
fn attention_backward_packed_self_attention() {
    let mut worst = 0.0f64;
    worst = worst.max(check(1, 257, 257, 2, 64, true, 1450));
    worst = worst.max(check(3, 7, 7, 4, 8, true, 1451));
    worst = worst.max(check(1, 1, 1, 1, 256, true, 1452));
    worst = worst.max(check(1, 33, 33, 1, 256, true, 1453));
    eprintln!("attention_backward packed, worst {worst:.1e}");
}

#[test]
fn attention_backward_bad_shapes_name_the_tensor() {
    let gp = gpu();
    let d = desc(1, 3, 4, 2, 5, false);
    let w = 10;
    let q = upload("q", &[3 * w], &vec![0.0; 3 * w]);
    let k = upload("k", &[4 * w], &vec![0.0; 4 * w]);
    let short_v = upload("short_v", &[4 * w - 1], &vec![0.0; 4 * w - 1]);
    let v = upload("v", &[4 * w], &vec![0.0; 4 * w]);
    let d_out = upload("d_out", &[3 * w], &vec![0.0; 3 * w]);
    let dq = poisoned("dq", &[3 * w]);
    let short_dk = poisoned("short_dk", &[4 * w - 3]);
    let dk = poisoned("dk", &[4 * w]);
    let dv = poisoned("dv", &[4 * w]);
    let g = GradRows::like_inputs(&d);
    for path in paths() {
        for (vt, dkt, name) in [(&short_v, &dk, "short_v"), (&v, &short_dk, "short_dk")] {
            let mut plan = PlanBuilder::new(gp);
            let x: Vec<_> = [&q, &k, vt, &d_out, &dq, dkt, &dv]
                .iter()
                .map(|t| plan.external(t))
                .collect();
            let e = ab::attention_backward_with(
                &mut plan, path, &d, &g, x[0], x[1], x[2], x[3], x[4], x[5], x[6],
            )
            .unwrap_err()
            .to_string();
            assert!(e.contains(name), "{path:?}: {e}");
        }
    }
    let mut big = d;
    big.head_dim = 257;
    let mut plan = PlanBuilder::new(gp);
    let x: Vec<_> = [&q, &k, &v, &d_out, &dq, &dk, &dv]
        .iter()
        .map(|t| plan.external(t))
        .collect();
    let e = ab::attention_backward(
        &mut plan, &big, &g, x[0], x[1], x[2], x[3], x[4], x[5], x[6],
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("257"), "{e}");
}
