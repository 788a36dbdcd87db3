use crate::common::*;
use hopgpu::gpu::PlanBuilder;
use hopgpu::kernels::preprocess::{self, cpu, CropDesc, IMAGENET_MEAN, IMAGENET_STD};

fn random_rgb(rng: &mut Rng, w: usize, h: usize) -> Vec<u8> {
    (0..w * h * 3)
        .map(|_| (rng.next_u64() >> 56) as u8)
        .collect()
}

/// Runs the kernel on `rgb` with a NaN-poisoned output.
fn gpu_run(d: &CropDesc, rgb: &[u8]) -> Vec<f32> {
    let ti = upload("image", &[d.height, d.width], &preprocess::pack_rgb8(rgb));
    let out = poisoned("pixel_values", &[1, 3, d.out_h, d.out_w]);
    run_one(&out, |p, o| {
        let iv = p.external(&ti);
        preprocess::crop_resize_normalize(p, d, iv, o)
    })
}

/// `(0 − mean) / std` and `(c / 255 − mean) / std` per channel, in f64.
fn normalised(v: f64, c: usize) -> f32 {
    ((v / 255.0 - IMAGENET_MEAN[c] as f64) / IMAGENET_STD[c] as f64) as f32
}

#[test]
fn pack_rgb8_puts_red_in_the_low_byte_and_keeps_a_partial_pixel() {
    let w = preprocess::pack_rgb8(&[1, 2, 3, 250, 251, 252, 9]);
    let bits: Vec<u32> = w.iter().map(|v| v.to_bits()).collect();
    assert_eq!(bits, [0x0003_0201, 0x00fc_fbfa, 0x0000_0009]);
}

#[test]
fn gpu_matches_twin_on_random_images_crops_and_sizes() {
    let mut rng = Rng::new(140);
    for &(w, h) in &[(1usize, 1usize), (7, 5), (33, 257), (257, 33)] {
        let rgb = random_rgb(&mut rng, w, h);
        let (wf, hf) = (w as f32, h as f32);
        let side = 1.6 * wf.max(hf);
        let crops: [(&str, [f32; 4]); 6] = [
            // Non-square, fully inside, at fractional offsets.
            ("inside", [0.21 * wf, 0.13 * hf, 0.55 * wf, 0.7 * hf]),
            // Extends past the left and bottom edges.
            ("partly outside", [-0.3 * wf, 0.4 * hf, 1.1 * wf, 0.9 * hf]),
            ("whole image", [0.0, 0.0, wf, hf]),
            // The usual square crop around a box, larger than the image (padded all round).
            (
                "square padded",
                [0.5 * wf - 0.5 * side, 0.5 * hf - 0.5 * side, side, side],
            ),
            // A few source pixels blown up (upscaling at every output size but 1×1).
            (
                "small upscale",
                [0.37 * wf + 0.13, 0.41 * hf - 0.07, 2.5, 1.75],
            ),
            // Nowhere near the image: all padding.
            ("outside", [wf + 3.0, -hf - 10.0, 4.0, 6.0]),
        ];
        for (what, c) in crops {
            for &(oh, ow) in &[(1usize, 1usize), (7, 3), (224, 224)] {
                let d = CropDesc::imagenet(w, h, c, oh, ow);
                let got = gpu_run(&d, &rgb);
                assert_close(
                    &format!("{w}x{h} image, {what} crop {c:?} -> {oh}x{ow}"),
                    &got,
                    &cpu::crop_resize_normalize(&d, &rgb),
                    1e-5,
                );
            }
        }
    }
}

#[test]
fn constant_image_gives_normalised_constant_inside_and_normalised_black_in_the_padding() {
    // 7×5 image of (200, 100, 30); crop starting 2 px left and 1 px above, 4 px wider and 3 px
    // taller, output at one pixel per source pixel: src_x = ox − 2 and src_y = oy − 1 exactly
    // (integers, so no blending), so output (ox, oy) is the image iff 2 ≤ ox < 9, 1 ≤ oy < 6.
    let (w, h) = (7usize, 5usize);
    let colour = [200u8, 100, 30];
    let rgb: Vec<u8> = (0..w * h).flat_map(|_| colour).collect();
    let d = CropDesc::imagenet(w, h, [-2.0, -1.0, 11.0, 8.0], 8, 11);
    let mut want = vec![0f32; 3 * 8 * 11];
    for c in 0..3 {
        for oy in 0..8 {
            for ox in 0..11 {
                let inside = (2..9).contains(&ox) && (1..6).contains(&oy);
                let v = if inside { colour[c] as f64 } else { 0.0 };
                want[(c * 8 + oy) * 11 + ox] = normalised(v, c);
            }
        }
    }
    assert_close(
        "constant twin",
        &cpu::crop_resize_normalize(&d, &rgb),
        &want,
        1e-7,
    );
    assert_close("constant gpu", &gpu_run(&d, &rgb), &want, 1e-6);
}

#[test]
fn identity_crop_returns_each_pixel_normalised_channels_first() {
    let mut rng = Rng::new(141);
    let (w, h) = (33usize, 7usize);
    let rgb = random_rgb(&mut rng, w, h);
    let d = CropDesc::imagenet(w, h, [0.0, 0.0, w as f32, h as f32], h, w);
    let want: Vec<f32> = (0..3)
        .flat_map(|c| {
            let rgb = &rgb;
            (0..h * w).map(move |i| normalised(rgb[i * 3 + c] as f64, c))
        })
        .collect();
    assert_close(
        "identity twin",
        &cpu::crop_resize_normalize(&d, &rgb),
        &want,
        1e-7,
    );
    assert_close("identity gpu", &gpu_run(&d, &rgb), &want, 1e-6);
}

#[test]
fn two_times_upscale_blends_by_quarters_and_fades_to_black_past_the_border() {
    // A 2×1 image, red 100 then 200, upscaled to 4×1 over the whole image: src_x = (ox + 0.5)/2
    // − 0.5 = −0.25, 0.25, 0.75, 1.25. By hand (weight 1 − distance to each pixel centre):
    // ox 0 → 0.25·black + 0.75·100 = 75; ox 1 → 0.75·100 + 0.25·200 = 125;
    // ox 2 → 0.25·100 + 0.75·200 = 175; ox 3 → 0.75·200 + 0.25·black = 150.
    // (F.interpolate on the image alone would clamp and give 100 and 200 at the ends; the crop
    // kernel pads with black instead.) Rows: src_y = 0 exactly, no vertical blend.
    let rgb = [100u8, 0, 0, 200, 0, 0];
    let d = CropDesc::imagenet(2, 1, [0.0, 0.0, 2.0, 1.0], 1, 4);
    let red = [75.0, 125.0, 175.0, 150.0];
    let mut want: Vec<f32> = red.iter().map(|&v| normalised(v, 0)).collect();
    want.extend((0..4).map(|_| normalised(0.0, 1)));
    want.extend((0..4).map(|_| normalised(0.0, 2)));
    assert_close(
        "quarters twin",
        &cpu::crop_resize_normalize(&d, &rgb),
        &want,
        1e-7,
    );
    assert_close("quarters gpu", &gpu_run(&d, &rgb), &want, 1e-6);
}

#[test]
fn high_contrast_far_from_the_origin_stays_within_tolerance() {
    // Alternating black/white columns, sampled at fractional positions near x ≈ 250: the case
    // where one f32 rounding of the source coordinate would already cost 1.7e-5 (measured with
    // numpy); the split coordinate of the kernel keeps it an order of magnitude below 1e-5.
    let (w, h) = (257usize, 2usize);
    let rgb: Vec<u8> = (0..w * h)
        .flat_map(|i| {
            let v = if i % 2 == 0 { 255 } else { 0 };
            [v, v, v]
        })
        .collect();
    let d = CropDesc::imagenet(w, h, [200.123, 0.0, 56.789, 2.0], 2, 224);
    assert_close(
        "stripes",
        &gpu_run(&d, &rgb),
        &cpu::crop_resize_normalize(&d, &rgb),
        1e-6,
    );
}

#[test]
fn bad_descriptions_and_shapes_are_errors_naming_the_field() {
    let g = gpu();
    let (w, h) = (7usize, 5usize);
    let img = upload(
        "img",
        &[h, w],
        &preprocess::pack_rgb8(&vec![0u8; w * h * 3]),
    );
    let short = upload("short_img", &[h, w - 1], &vec![0.0; h * (w - 1)]);
    let out = poisoned("pv", &[1, 3, 4, 4]);
    let good = CropDesc::imagenet(w, h, [0.0, 0.0, 7.0, 5.0], 4, 4);
    let attempt = |d: &CropDesc, image: &hopgpu::gpu::Tensor| {
        let mut p = PlanBuilder::new(g);
        let (i, o) = (p.external(image), p.external(&out));
        preprocess::crop_resize_normalize(&mut p, d, i, o)
    };
    attempt(&good, &img).expect("the good description records");
    let with = |f: &dyn Fn(&mut CropDesc)| {
        let mut d = good;
        f(&mut d);
        d
    };
    let cases: Vec<(CropDesc, &str)> = vec![
        (with(&|d| d.crop_w = 0.0), "crop_w"),
        (with(&|d| d.crop_h = -3.0), "crop_h"),
        (with(&|d| d.crop_w = f32::NAN), "crop_w"),
        (with(&|d| d.x0 = f32::INFINITY), "x0"),
        (with(&|d| d.y0 = 1e30), "y0"),
        (with(&|d| d.std[1] = 0.0), "std[1]"),
        (with(&|d| d.mean[2] = f32::NAN), "mean[2]"),
        (with(&|d| d.out_w = 0), "out_w"),
        (with(&|d| d.width = 0), "width"),
        // Right fields, wrong tensor sizes.
        (with(&|d| d.out_h = 5), "pv"),
        (with(&|d| d.height = 4), "img"),
    ];
    for (d, field) in cases {
        let msg = attempt(&d, &img).unwrap_err().to_string();
        assert!(msg.contains(field), "{field}: {msg}");
    }
    let msg = attempt(&good, &short).unwrap_err().to_string();
    assert!(
        msg.contains("short_img") && msg.contains("7×5") && msg.contains("35"),
        "{msg}"
    );
}

/// Runs the batched kernel on `images` (concatenated RGB8) with a NaN-poisoned output.
fn gpu_boxes(
    d: &preprocess::BoxCropDesc,
    images: &[u8],
    crops: &[preprocess::BoxCrop],
) -> Vec<f32> {
    let packed = preprocess::pack_rgb8(images);
    let ti = upload("images", &[d.images, d.height, d.width], &packed);
    let table = preprocess::pack_boxes(d, crops).expect("boxes");
    let tb = upload("boxes", &[d.items, preprocess::BOX_WORDS], &table);
    let out = poisoned("crops", &[d.items, 3, d.out_h, d.out_w]);
    run_one(&out, |p, o| {
        let iv = p.external(&ti);
        let bv = p.external(&tb);
        preprocess::crop_boxes_normalize(p, d, iv, bv, o)
    })
}

#[test]
fn batched_boxes_match_twin_and_the_single_crop_kernel_mirrored_and_missing() {
    use preprocess::{BoxCrop, BoxCropDesc};
    let mut rng = Rng::new(142);
    for &(w, h, oh, ow) in &[
        (7usize, 5usize, 3usize, 1usize),
        (33, 257, 9, 7),
        (64, 48, 33, 24),
    ] {
        let images = 3;
        let rgb: Vec<u8> = (0..images)
            .flat_map(|_| random_rgb(&mut rng, w, h))
            .collect();
        let (wf, hf) = (w as f32, h as f32);
        let crops = [
            BoxCrop {
                image: 0,
                rect: Some([0.21 * wf, 0.13 * hf, 0.55 * wf, 0.7 * hf]),
                mirror: false,
                blur_sigma: 0.0,
            },
            BoxCrop {
                image: 2,
                rect: Some([-0.3 * wf, 0.4 * hf, 1.1 * wf, 0.9 * hf]),
                mirror: true,
                blur_sigma: 0.0,
            },
            BoxCrop {
                image: 1,
                rect: None,
                mirror: false,
                blur_sigma: 0.0,
            },
            BoxCrop {
                image: 1,
                rect: Some([0.37 * wf + 0.13, 0.41 * hf - 0.07, 2.5, 1.75]),
                mirror: true,
                blur_sigma: 0.0,
            },
            BoxCrop {
                image: 2,
                rect: Some([0.0, 0.0, wf, hf]),
                mirror: false,
                blur_sigma: 0.0,
            },
        ];
        let d = BoxCropDesc::imagenet(w, h, images, crops.len(), oh, ow);
        let got = gpu_boxes(&d, &rgb, &crops);
        let what = format!("{w}x{h} -> {oh}x{ow}");
        assert_close(
            &what,
            &got,
            &cpu::crop_boxes_normalize(&d, &rgb, &crops),
            1e-5,
        );
        // Each item against the single-crop GPU kernel on its own image: the same pixels,
        // the columns reversed when mirrored, zeros for the missing box.
        let n = oh * ow;
        for (k, c) in crops.iter().enumerate() {
            let item = &got[k * 3 * n..(k + 1) * 3 * n];
            let Some(r) = c.rect else {
                assert!(
                    item.iter().all(|&v| v == 0.0),
                    "{what}: missing box {k} not zero"
                );
                continue;
            };
            let one = &rgb[c.image * w * h * 3..(c.image + 1) * w * h * 3];
            let single = gpu_run(&CropDesc::imagenet(w, h, r, oh, ow), one);
            let want: Vec<f32> = if c.mirror {
                single
                    .chunks_exact(ow)
                    .flat_map(|row| row.iter().rev().copied())
                    .collect()
            } else {
                single
            };
            assert_eq!(
                item,
                &want[..],
                "{what}: item {k} differs from the single-crop kernel"
            );
        }
    }
}

#[test]
fn batched_boxes_refuse_bad_tables() {
    use preprocess::{BoxCrop, BoxCropDesc};
    let d = BoxCropDesc::imagenet(8, 8, 2, 2, 4, 4);
    let ok = BoxCrop {
        image: 0,
        rect: Some([0.0, 0.0, 4.0, 4.0]),
        mirror: false,
        blur_sigma: 0.0,
    };
    let e = preprocess::pack_boxes(&d, &[ok]).unwrap_err().to_string();
    assert!(e.contains("crop boxes") && e.contains('2'), "{e}");
    let far = BoxCrop { image: 2, ..ok };
    let e = preprocess::pack_boxes(&d, &[ok, far])
        .unwrap_err()
        .to_string();
    assert!(e.contains("crop 1") && e.contains("image index 2"), "{e}");
    let nan = BoxCrop {
        rect: Some([0.0, f32::NAN, 4.0, 4.0]),
        ..ok
    };
    let e = preprocess::pack_boxes(&d, &[nan, ok])
        .unwrap_err()
        .to_string();
    assert!(e.contains("crop 0") && e.contains("y0"), "{e}");
    let empty = BoxCrop {
        rect: Some([0.0, 0.0, 0.0, 4.0]),
        ..ok
    };
    let e = preprocess::pack_boxes(&d, &[ok, empty])
        .unwrap_err()
        .to_string();
    assert!(e.contains("crop 1") && e.contains("crop_w"), "{e}");
}

#[test]
fn gaussian_blur_twin_matches_scipy() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("kernels-tests/blur/gaussian_filter.safetensors");
    let store = hopgpu::nn::WeightStore::open(&path).unwrap();
    let img: Vec<u8> = store
        .f32("image", None)
        .unwrap()
        .iter()
        .map(|&v| v as u8)
        .collect();
    for sigma in [0.1f64, 0.3, 0.9, 2.5] {
        let want = store.f32(&format!("blur_{sigma}"), None).unwrap();
        let got: Vec<f32> = cpu::gaussian_blur(&img, 17, 13, sigma)
            .iter()
            .map(|&v| v as f32)
            .collect();
        assert_close(&format!("σ {sigma}"), &got, &want, 1e-6);
    }
}

/// The antialias kernel on the GPU with a NaN-poisoned output.
fn gpu_antialias(
    d: &preprocess::BoxCropDesc,
    images: &[u8],
    crops: &[preprocess::BoxCrop],
) -> Vec<f32> {
    let ti = upload(
        "images",
        &[d.images, d.height, d.width],
        &preprocess::pack_rgb8(images),
    );
    let tb = upload(
        "boxes",
        &[d.items, preprocess::BOX_WORDS],
        &preprocess::pack_boxes(d, crops).unwrap(),
    );
    let out = poisoned("crops", &[d.items, 3, d.out_h, d.out_w]);
    run_one(&out, |p, o| {
        let (iv, bv) = (p.external(&ti), p.external(&tb));
        preprocess::crop_boxes_antialias(p, d, iv, bv, o)
    })
}

#[test]
fn antialias_crops_match_the_blur_then_crop_twin() {
    use preprocess::{BoxCrop, BoxCropDesc};
    let mut rng = Rng::new(143);
    for &(w, h, oh, ow) in &[
        (7usize, 5usize, 3usize, 2usize),
        (33, 41, 9, 7),
        (64, 48, 17, 24),
    ] {
        let rgb: Vec<u8> = (0..2).flat_map(|_| random_rgb(&mut rng, w, h)).collect();
        let (wf, hf) = (w as f32, h as f32);
        let crops = [
            // Downscaling with blur, partly outside the image, mirrored.
            BoxCrop {
                image: 1,
                rect: Some([-0.2 * wf, 0.1 * hf, 1.1 * wf, 0.9 * hf]),
                mirror: true,
                blur_sigma: 0.9,
            },
            // No blur: the plain crop.
            BoxCrop {
                image: 0,
                rect: Some([0.21 * wf, 0.13 * hf, 0.55 * wf, 0.7 * hf]),
                mirror: false,
                blur_sigma: 0.0,
            },
            // σ below 1/8: radius 0.
            BoxCrop {
                image: 0,
                rect: Some([0.0, 0.0, wf, hf]),
                mirror: false,
                blur_sigma: 0.1,
            },
            // A wide kernel, wider than the small images.
            BoxCrop {
                image: 1,
                rect: Some([0.3 * wf, 0.2 * hf, 0.5 * wf, 0.5 * hf]),
                mirror: false,
                blur_sigma: 2.5,
            },
            BoxCrop {
                image: 0,
                rect: None,
                mirror: false,
                blur_sigma: 3.0,
            },
        ];
        let d = BoxCropDesc::imagenet(w, h, 2, crops.len(), oh, ow);
        let got = gpu_antialias(&d, &rgb, &crops);
        let what = format!("{w}x{h} -> {oh}x{ow}");
        assert_close(
            &what,
            &got,
            &cpu::crop_boxes_antialias(&d, &rgb, &crops),
            1e-5,
        );
        // σ = 0 is the plain crop.
        let n = 3 * oh * ow;
        let plain = gpu_boxes(&d, &rgb, &crops);
        assert_close(
            &format!("{what}: σ = 0"),
            &got[n..2 * n],
            &plain[n..2 * n],
            1e-6,
        );
        assert!(
            got[4 * n..].iter().all(|&v| v == 0.0),
            "{what}: missing box not zero"
        );
    }
    // σ out of range is an error naming the crop.
    let d = BoxCropDesc::imagenet(8, 8, 1, 1, 4, 4);
    let bad = BoxCrop {
        image: 0,
        rect: Some([0.0, 0.0, 8.0, 8.0]),
        mirror: false,
        blur_sigma: 17.0,
    };
    let e = preprocess::pack_boxes(&d, &[bad]).unwrap_err().to_string();
    assert!(e.contains("crop 0") && e.contains("blur"), "{e}");
}
