use crate::common::*;
use hopgpu::kernels::patch_embed::{self, cpu};

#[test]
fn im2col_then_linear_equals_direct_convolution() {
    let mut rng = Rng::new(50);
    // (batch, channels, h, w, patch, dim): remainders that Conv2d drops, odd dims.
    for &(b, c, h, w, p, d) in &[
        (1usize, 3usize, 14usize, 14usize, 14usize, 1usize),
        (2, 3, 33, 47, 7, 33),
        (1, 1, 16, 9, 4, 7),
        (1, 2, 5, 5, 1, 3),
    ] {
        let img = rng.vec(b * c * h * w, 1.0);
        let wt = rng.vec(d * c * p * p, 1.0);
        let bias = rng.vec(d, 1.0);
        let (ti, tw, tb) = (
            upload("img", &[b, c, h, w], &img),
            upload("w", &[d, c, p, p], &wt),
            upload("bias", &[d], &bias),
        );
        let (gh, gw) = (h / p, w / p);
        let cols = poisoned("cols", &[b * gh * gw, c * p * p]);
        let got = run_one(&cols, |pl, o| {
            let iv = pl.external(&ti);
            patch_embed::im2col(pl, iv, p, o)
        });
        assert_close("im2col", &got, &cpu::im2col(&img, b, c, h, w, p), 0.0);
        let out = poisoned("out", &[b, gh * gw, d]);
        let got = run_one(&out, |pl, o| {
            let (iv, wv, bv) = (pl.external(&ti), pl.external(&tw), pl.external(&tb));
            patch_embed::patch_embed(pl, iv, wv, Some(bv), p, o)
        });
        assert_close(
            &format!("patch embed {b}x{c}x{h}x{w}/{p}"),
            &got,
            &cpu::patch_embed(&img, b, c, h, w, p, &wt, Some(&bias)),
            1e-4,
        );
    }
}

#[test]
fn weight_of_the_wrong_patch_size_is_an_error() {
    let ti = upload("img", &[1, 3, 28, 28], &vec![0.0; 3 * 28 * 28]);
    let tw = upload(
        "patch_embeddings.projection.weight",
        &[8, 3, 16, 16],
        &vec![0.0; 8 * 3 * 256],
    );
    let out = poisoned("out", &[1, 4, 8]);
    let mut plan = hopgpu::PlanBuilder::new(gpu());
    let (i, w, o) = (plan.external(&ti), plan.external(&tw), plan.external(&out));
    let e = patch_embed::patch_embed(&mut plan, i, w, None, 14, o)
        .unwrap_err()
        .to_string();
    assert!(e.contains("patch_embeddings.projection.weight"), "{e}");
}
