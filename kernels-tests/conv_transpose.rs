use crate::common::*;
use hopgpu::kernels::conv_transpose::{self, cpu, pack_weight, ConvTransposeDesc};

fn run(d: &ConvTransposeDesc, seed: u64, with_bias: bool) -> (Vec<f32>, Vec<f32>) {
    let mut rng = Rng::new(seed);
    let x = rng.vec(d.batch * d.in_h * d.in_w * d.cin, 1.0);
    let w = rng.vec(d.cin * d.cout * d.kh * d.kw, 0.5);
    let b = rng.vec(d.cout, 0.5);
    let tx = upload("x", &[d.batch, d.in_h, d.in_w, d.cin], &x);
    let tw = upload(
        "w packed",
        &[d.kh, d.kw, d.cin, d.cout],
        &pack_weight(&w, d.cin, d.cout, d.kh, d.kw),
    );
    let tb = upload("b", &[d.cout], &b);
    let out = poisoned("y", &[d.batch, d.out_h(), d.out_w(), d.cout]);
    let got = run_one(&out, |p, o| {
        let (xv, wv, bv) = (p.external(&tx), p.external(&tw), p.external(&tb));
        conv_transpose::conv_transpose2d(p, d, xv, wv, with_bias.then_some(bv), o)
    });
    let want = cpu::conv_transpose2d(d, &x, &w, with_bias.then_some(&b[..]));
    (got, want)
}

#[test]
fn wilor_deconvolution_matches_twin() {
    // WiLoR's k4 s2 p1 at awkward channel counts and maps, ReLU on and off.
    for (i, &(b, h, w, cin, cout)) in [
        (1usize, 1usize, 1usize, 1usize, 1usize),
        (2, 7, 5, 33, 7),
        (1, 4, 3, 7, 257),
        (3, 5, 2, 257, 33),
    ]
    .iter()
    .enumerate()
    {
        for relu in [false, true] {
            let mut d = ConvTransposeDesc::k4s2p1(b, h, w, cin, cout);
            d.relu = relu;
            assert_eq!((d.out_h(), d.out_w()), (2 * h, 2 * w));
            let (got, want) = run(&d, 10 + i as u64, true);
            assert_close(&format!("k4s2p1 {d:?}"), &got, &want, 1e-5);
            if relu {
                assert!(want.contains(&0.0) || want.len() <= 4);
            }
        }
    }
}

#[test]
fn general_transposed_convolutions_match_twin() {
    for (i, &(kh, kw, stride, padding, cin, cout)) in [
        (1usize, 1usize, 1usize, 0usize, 7usize, 33usize),
        (3, 3, 1, 1, 33, 7),
        (2, 3, 3, 0, 7, 1),
        (5, 4, 2, 2, 1, 7),
        (4, 4, 4, 0, 7, 7),
    ]
    .iter()
    .enumerate()
    {
        let d = ConvTransposeDesc {
            batch: 2,
            in_h: 7,
            in_w: 3,
            cin,
            cout,
            kh,
            kw,
            stride,
            padding,
            relu: false,
        };
        let (got, want) = run(&d, 40 + i as u64, i % 2 == 0);
        assert_close(&format!("{d:?}"), &got, &want, 1e-5);
    }
}

#[test]
fn transposed_convolution_known_values() {
    // One input pixel through k4 s2 p1 → the kernel's centre 2 × 2 (rows/cols 1..3), scaled.
    let d = ConvTransposeDesc {
        relu: false,
        ..ConvTransposeDesc::k4s2p1(1, 1, 1, 1, 1)
    };
    let w: Vec<f32> = (0..16).map(|i| i as f32).collect();
    let y = cpu::conv_transpose2d(&d, &[2.0], &w, Some(&[0.5]));
    assert_eq!(
        y,
        vec![
            2.0 * 5.0 + 0.5,
            2.0 * 6.0 + 0.5,
            2.0 * 9.0 + 0.5,
            2.0 * 10.0 + 0.5
        ]
    );
    // Stride 2 without padding, kernel 2: every output pixel sees exactly one input pixel.
    let d = ConvTransposeDesc {
        batch: 1,
        in_h: 2,
        in_w: 2,
        cin: 1,
        cout: 1,
        kh: 2,
        kw: 2,
        stride: 2,
        padding: 0,
        relu: true,
    };
    let y = cpu::conv_transpose2d(&d, &[1.0, -1.0, 2.0, 3.0], &[1.0, 2.0, 3.0, 4.0], None);
    #[rustfmt::skip]
    let want = vec![
        1.0, 2.0, 0.0, 0.0,
        3.0, 4.0, 0.0, 0.0,
        2.0, 4.0, 3.0, 6.0,
        6.0, 8.0, 9.0, 12.0,
    ];
    assert_eq!(y, want);
}

#[test]
fn transposed_convolution_refuses_bad_shapes() {
    let d = ConvTransposeDesc::k4s2p1(1, 3, 3, 4, 2);
    let tx = upload("x", &[1, 3, 3, 5], &[0.0; 45]);
    let tw = upload("w", &[4, 4, 4, 2], &[0.0; 128]);
    let out = poisoned("y", &[1, 6, 6, 2]);
    let g = gpu();
    let mut plan = hopgpu::PlanBuilder::new(g);
    let (x, w, o) = (plan.external(&tx), plan.external(&tw), plan.external(&out));
    let e = conv_transpose::conv_transpose2d(&mut plan, &d, x, w, None, o).unwrap_err();
    assert!(e.to_string().contains("input"), "{e}");
    let bad = ConvTransposeDesc {
        padding: 3,
        ..ConvTransposeDesc::k4s2p1(1, 1, 1, 1, 1)
    };
    assert!(bad.validate().is_err());
    assert!(ConvTransposeDesc { cin: 0, ..d }.validate().is_err());
}
