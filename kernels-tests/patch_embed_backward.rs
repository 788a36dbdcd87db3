//! The patch-embedding backward: the twin against central differences of the f64 forward
//! twin, the GPU against the twin at awkward sizes (outputs poisoned with NaN), bit-identical
//! reruns, and shape errors that name the tensor.

use crate::common::*;
use hopgpu::kernels::patch_embed::{self, cpu as fwd};
use hopgpu::kernels::patch_embed_backward::{self as pb, cpu, PatchEmbedGrads};
use hopgpu::PlanBuilder;

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

fn f32s(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

fn rel(a: &[f64], b: &[f64]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum();
    let den: f64 = b.iter().map(|y| y * y).sum();
    (num / den).sqrt()
}

#[test]
fn twin_matches_central_differences_of_the_forward() {
    let mut rng = Rng::new(1400);
    // (b, c, h, w, p, pad, d): no padding with dropped remainders, WiLoR-style padding,
    // padding wider than a patch (whole patches of zeros).
    for &(b, c, h, w, p, pad, d) in &[
        (2usize, 3usize, 9usize, 11usize, 4usize, 0usize, 5usize),
        (1, 2, 10, 7, 4, 2, 3),
        (1, 1, 3, 3, 2, 3, 2),
    ] {
        let img = f64s(&rng.vec(b * c * h * w, 1.0));
        let wt = f64s(&rng.vec(d * c * p * p, 1.0));
        let bias = f64s(&rng.vec(d, 1.0));
        let (gh, gw) = patch_embed::grid_size_padded(h, w, p, pad);
        let g = f64s(&rng.vec(b * gh * gw * d, 1.0));
        let loss = |img: &[f64], wt: &[f64], bias: &[f64]| {
            let t = fwd::patch_embed_f64(img, b, c, h, w, p, pad, wt, Some(bias));
            t.iter().zip(&g).map(|(x, y)| x * y).sum::<f64>()
        };
        let step = 1e-4;
        let central = |k: usize, which: u8| {
            let at = |s: f64| {
                let (mut i2, mut w2, mut b2) = (img.clone(), wt.clone(), bias.clone());
                match which {
                    0 => w2[k] += s,
                    1 => b2[k] += s,
                    _ => i2[k] += s,
                }
                loss(&i2, &w2, &b2)
            };
            (at(step) - at(-step)) / (2.0 * step)
        };
        let (dw, db, di) = cpu::patch_embed_backward(&g, &img, &wt, b, c, h, w, p, pad);
        let nw: Vec<f64> = (0..wt.len()).map(|k| central(k, 0)).collect();
        let nb: Vec<f64> = (0..d).map(|k| central(k, 1)).collect();
        let ni: Vec<f64> = (0..img.len()).map(|k| central(k, 2)).collect();
        let what = format!("{b}x{c}x{h}x{w}/{p} pad {pad} d {d}");
        for (name, a, n) in [("dW", &dw, &nw), ("db", &db, &nb), ("dimage", &di, &ni)] {
            let e = rel(a, n);
            eprintln!("patch embed twin vs central differences {what} {name}: {e:.2e}");
            assert!(e <= 1e-6, "{what} {name}: relative error {e:.3e}");
        }
        // Pixels that Conv2d drops (past the last whole patch) get no gradient, and some
        // pixels are kept: the check above is not vacuous.
        assert!(
            di.iter().any(|&v| v != 0.0),
            "{what}: image gradient all zero"
        );
    }
}

#[test]
fn gpu_matches_twin_at_awkward_sizes() {
    let mut rng = Rng::new(1401);
    // D over the awkward sizes; grids with remainders, padding, a 1-pixel patch, and one case
    // with more token rows (2 · 10,000) than one loop chunk of the bias sum.
    for &(b, c, h, w, p, pad, d) in &[
        (1usize, 1usize, 1usize, 1usize, 1usize, 0usize, 1usize),
        (2, 3, 33, 47, 7, 0, 7),
        (1, 3, 33, 47, 7, 3, 33),
        (3, 2, 20, 13, 4, 2, 257),
        (1, 1, 2, 3, 8, 3, 2),
        (2, 3, 64, 48, 16, 2, 7),
        (2, 1, 100, 100, 1, 0, 3),
    ] {
        let img = rng.vec(b * c * h * w, 1.0);
        let wt = rng.vec(d * c * p * p, 1.0);
        let (gh, gw) = patch_embed::grid_size_padded(h, w, p, pad);
        let g = rng.vec(b * gh * gw * d, 1.0);
        let (ti, tw, tg) = (
            upload("img", &[b, c, h, w], &img),
            upload("w", &[d, c, p, p], &wt),
            upload("d_tokens", &[b, gh * gw, d], &g),
        );
        let outs = [
            poisoned("dW", &[d, c, p, p]),
            poisoned("db", &[d]),
            poisoned("dimg", &[b, c, h, w]),
        ];
        let run = || {
            let gpu = gpu();
            let mut plan = PlanBuilder::new(gpu);
            let (iv, wv, gv) = (plan.external(&ti), plan.external(&tw), plan.external(&tg));
            let o: Vec<_> = outs.iter().map(|t| plan.external(t)).collect();
            let grads = PatchEmbedGrads {
                weight: Some(o[0]),
                bias: Some(o[1]),
                image: Some(o[2]),
            };
            pb::patch_embed_backward(&mut plan, gv, iv, wv, p, pad, grads).expect("record");
            plan.build().expect("build").run(gpu).expect("run");
            outs.iter()
                .map(|t| gpu.download(t).expect("download"))
                .collect::<Vec<_>>()
        };
        let got = run();
        let (dw, db, di) =
            cpu::patch_embed_backward(&f64s(&g), &f64s(&img), &f64s(&wt), b, c, h, w, p, pad);
        let what = format!("{b}x{c}x{h}x{w}/{p} pad {pad} d {d}");
        for (k, (name, want, tol)) in [("dW", dw, 1e-4), ("db", db, 1e-4), ("dimage", di, 1e-5)]
            .into_iter()
            .enumerate()
        {
            let e = rel_err(&got[k], &f32s(&want));
            eprintln!("patch embed backward {what} {name}: {e:.2e}");
            assert_close(&format!("{what} {name}"), &got[k], &f32s(&want), tol);
        }
        // Rerun (outputs still hold the first results): bit for bit the same.
        let again = run();
        for k in 0..3 {
            let same = got[k]
                .iter()
                .zip(&again[k])
                .all(|(x, y)| x.to_bits() == y.to_bits());
            assert!(same, "{what}: output {k} differs between runs");
        }
    }
}

#[test]
fn bad_shapes_are_errors_naming_the_tensor() {
    let g = gpu();
    let ti = upload("pe_img", &[1, 3, 28, 28], &vec![0.0; 3 * 28 * 28]);
    let tw = upload("pe_weight", &[8, 3, 14, 14], &vec![0.0; 8 * 3 * 196]);
    let good_tokens = upload("pe_tokens", &[1, 4, 8], &[0.0; 32]);
    let bad_tokens = upload("pe_tokens_bad", &[1, 5, 8], &[0.0; 40]);
    let dw = poisoned("pe_dw", &[8, 3, 14, 14]);
    let dw_bad = poisoned("pe_dw_bad", &[8, 3, 14, 13]);
    let db_bad = poisoned("pe_db_bad", &[7]);
    let di_bad = poisoned("pe_di_bad", &[1, 3, 28, 27]);
    let tw_bad = upload("pe_weight_bad", &[8, 3, 16, 16], &vec![0.0; 8 * 3 * 256]);
    let err = |f: &dyn Fn(&mut PlanBuilder) -> hopgpu::Result<()>| {
        let mut plan = PlanBuilder::new(g);
        f(&mut plan).unwrap_err().to_string()
    };
    let e = err(&|pl| {
        let (t, i, o) = (pl.external(&bad_tokens), pl.external(&ti), pl.external(&dw));
        pb::weight_grad(pl, t, i, 14, 0, o)
    });
    assert!(e.contains("pe_tokens_bad"), "{e}");
    let e = err(&|pl| {
        let (t, i, o) = (
            pl.external(&good_tokens),
            pl.external(&ti),
            pl.external(&dw_bad),
        );
        pb::weight_grad(pl, t, i, 14, 0, o)
    });
    assert!(e.contains("pe_dw_bad"), "{e}");
    let e = err(&|pl| {
        let (t, o) = (pl.external(&good_tokens), pl.external(&db_bad));
        pb::bias_grad(pl, t, o)
    });
    assert!(e.contains("pe_db_bad"), "{e}");
    let e = err(&|pl| {
        let (t, w, o) = (
            pl.external(&good_tokens),
            pl.external(&tw),
            pl.external(&di_bad),
        );
        pb::image_grad(pl, t, w, &[1, 3, 28, 28], 14, 0, o)
    });
    assert!(e.contains("pe_di_bad"), "{e}");
    let e = err(&|pl| {
        let (t, i, w) = (
            pl.external(&good_tokens),
            pl.external(&ti),
            pl.external(&tw_bad),
        );
        let o = pl.external(&dw);
        let grads = PatchEmbedGrads {
            weight: Some(o),
            ..Default::default()
        };
        pb::patch_embed_backward(pl, t, i, w, 14, 0, grads)
    });
    assert!(e.contains("pe_weight_bad"), "{e}");
    // A weight whose D is not the token gradient's, even when only ∂W is asked for.
    let tw_d = upload("pe_weight_d9", &[9, 3, 14, 14], &vec![0.0; 9 * 3 * 196]);
    let e = err(&|pl| {
        let (t, i, w) = (
            pl.external(&good_tokens),
            pl.external(&ti),
            pl.external(&tw_d),
        );
        let o = pl.external(&dw);
        let grads = PatchEmbedGrads {
            weight: Some(o),
            ..Default::default()
        };
        pb::patch_embed_backward(pl, t, i, w, 14, 0, grads)
    });
    assert!(e.contains("pe_weight_d9"), "{e}");
    // An image smaller than one padded patch.
    let tiny = upload("pe_tiny", &[1, 1, 2, 2], &[0.0; 4]);
    let e = err(&|pl| {
        let (t, i, o) = (
            pl.external(&good_tokens),
            pl.external(&tiny),
            pl.external(&dw),
        );
        pb::weight_grad(pl, t, i, 8, 2, o)
    });
    assert!(e.contains("pe_tiny"), "{e}");
}
