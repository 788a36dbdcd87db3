use crate::common::*;
use hopgpu::kernels::patch_embed::{self, cpu};

#[test]
fn im2col_then_linear_equals_direct_convolution() {
    let mut rng = Rng::new(50);
    // (batch, channels, h, w, patch, dim): remainders that Conv2d drops, odd dims.
    // (batch, channels, h, w, patch, padding, dim): remainders that Conv2d drops, odd dims,
    // padding (WiLoR's 2 at patch 16; padding wider than a patch, so whole patches are zeros).
    for &(b, c, h, w, p, pad, d) in &[
        (1usize, 3usize, 14usize, 14usize, 14usize, 0usize, 1usize),
        (2, 3, 33, 47, 7, 0, 33),
        (1, 1, 16, 9, 4, 0, 7),
        (1, 2, 5, 5, 1, 0, 3),
        (2, 3, 64, 48, 16, 2, 7),
        (1, 3, 33, 47, 7, 3, 33),
        (1, 1, 5, 9, 4, 1, 5),
        (1, 2, 3, 3, 2, 3, 3),
        (1, 1, 2, 3, 8, 3, 2),
    ] {
        let img = rng.vec(b * c * h * w, 1.0);
        let wt = rng.vec(d * c * p * p, 1.0);
        let bias = rng.vec(d, 1.0);
        let (ti, tw, tb) = (
            upload("img", &[b, c, h, w], &img),
            upload("w", &[d, c, p, p], &wt),
            upload("bias", &[d], &bias),
        );
        let (gh, gw) = patch_embed::grid_size_padded(h, w, p, pad);
        assert!(gh > 0 && gw > 0);
        let cols = poisoned("cols", &[b * gh * gw, c * p * p]);
        let got = run_one(&cols, |pl, o| {
            let iv = pl.external(&ti);
            patch_embed::im2col(pl, iv, p, pad, o)
        });
        assert_close(
            &format!("im2col {b}x{c}x{h}x{w}/{p} pad {pad}"),
            &got,
            &cpu::im2col(&img, b, c, h, w, p, pad),
            0.0,
        );
        let out = poisoned("out", &[b, gh * gw, d]);
        let got = run_one(&out, |pl, o| {
            let (iv, wv, bv) = (pl.external(&ti), pl.external(&tw), pl.external(&tb));
            patch_embed::patch_embed(pl, iv, wv, Some(bv), p, pad, o)
        });
        assert_close(
            &format!("patch embed {b}x{c}x{h}x{w}/{p} pad {pad}"),
            &got,
            &cpu::patch_embed(&img, b, c, h, w, p, pad, &wt, Some(&bias)),
            1e-4,
        );
    }
}

/// The padded direct convolution equals the unpadded one on an explicitly zero-padded image,
/// so the padded twin is not checked only against the im2col it shares a grid with.
#[test]
fn padded_convolution_equals_convolution_of_the_zero_padded_image() {
    let mut rng = Rng::new(51);
    for &(b, c, h, w, p, pad, d) in &[
        (2usize, 3usize, 20usize, 13usize, 4usize, 2usize, 5usize),
        (1, 1, 3, 3, 2, 3, 2),
    ] {
        let img = rng.vec(b * c * h * w, 1.0);
        let wt = rng.vec(d * c * p * p, 1.0);
        let bias = rng.vec(d, 1.0);
        let (hp, wp) = (h + 2 * pad, w + 2 * pad);
        let mut padded = vec![0.0; b * c * hp * wp];
        for plane in 0..b * c {
            for y in 0..h {
                for x in 0..w {
                    padded[(plane * hp + y + pad) * wp + x + pad] = img[(plane * h + y) * w + x];
                }
            }
        }
        let want = cpu::patch_embed(&padded, b, c, hp, wp, p, 0, &wt, Some(&bias));
        let got = cpu::patch_embed(&img, b, c, h, w, p, pad, &wt, Some(&bias));
        assert_close("padded twin vs padded image", &got, &want, 0.0);
    }
}

#[test]
fn padded_grid_follows_conv2d_arithmetic() {
    // WiLoR: 256 × 192 crop, kernel = stride 16, padding 2 → 16 × 12 = 192 tokens.
    assert_eq!(patch_embed::grid_size_padded(256, 192, 16, 2), (16, 12));
    assert_eq!(patch_embed::grid_size_padded(64, 48, 16, 2), (4, 3));
    assert_eq!(patch_embed::grid_size_padded(224, 224, 14, 0), (16, 16));
    assert_eq!(patch_embed::grid_size(33, 47, 7), (4, 6));
    assert_eq!(patch_embed::grid_size_padded(2, 2, 8, 2), (0, 0));
    assert_eq!(patch_embed::grid_size_padded(2, 2, 8, 3), (1, 1));
}

#[test]
fn image_smaller_than_a_padded_patch_is_an_error() {
    let ti = upload("tiny_img", &[1, 1, 2, 2], &[0.0; 4]);
    let cols = poisoned("cols", &[1, 64]);
    let mut plan = hopgpu::PlanBuilder::new(gpu());
    let (i, o) = (plan.external(&ti), plan.external(&cols));
    let e = patch_embed::im2col(&mut plan, i, 8, 2, o)
        .unwrap_err()
        .to_string();
    assert!(e.contains("tiny_img"), "{e}");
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
    let e = patch_embed::patch_embed(&mut plan, i, w, None, 14, 0, o)
        .unwrap_err()
        .to_string();
    assert!(e.contains("patch_embeddings.projection.weight"), "{e}");
}
