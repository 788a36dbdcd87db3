use crate::common::*;
use hopgpu::kernels::resize::{self, cpu, ResizeDesc};

#[test]
fn twin_is_identity_at_the_same_size_keeps_constants_and_has_keys_weights() {
    let mut rng = Rng::new(60);
    let src = rng.vec(5 * 6 * 3, 1.0);
    assert_close(
        "identity",
        &cpu::bicubic(&ResizeDesc::to_size(5, 6, 5, 6, 3), &src),
        &src,
        1e-7,
    );
    let ones = vec![2.5f32; 7 * 4];
    assert_close(
        "constant",
        &cpu::bicubic(&ResizeDesc::to_size(7, 4, 3, 9, 1), &ones),
        &[2.5; 27],
        1e-7,
    );
    // 4 → 2 samples at source 0.5 and 2.5, fraction t = 0.5. Keys' cubic with a = −0.75 gives
    // taps (−0.09375, 0.59375, 0.59375, −0.09375) there (worked by hand); the taps fall on
    // pixels (0, 0, 1, 2) and (1, 2, 3, 3) after border clamping.
    let d = ResizeDesc::to_size(1, 4, 1, 2, 1);
    let cases: [([f32; 4], [f32; 2]); 3] = [
        ([1.0, 0.0, 0.0, 0.0], [0.5, 0.0]),
        ([0.0, 1.0, 0.0, 0.0], [0.59375, -0.09375]),
        ([0.0, 0.0, 0.0, 1.0], [0.0, 0.5]),
    ];
    for (x, want) in cases {
        assert_close(
            &format!("keys taps {x:?}"),
            &cpu::bicubic(&d, &x),
            &want,
            1e-12,
        );
    }
}

#[test]
fn gpu_matches_twin_up_and_down() {
    let mut rng = Rng::new(61);
    for &(hi, wi, ho, wo, c) in &[
        (1usize, 1usize, 3usize, 2usize, 1usize),
        (37, 37, 16, 16, 7),
        (4, 4, 33, 7, 3),
        (16, 16, 37, 37, 33),
    ] {
        let src = rng.vec(hi * wi * c, 1.0);
        let ts = upload("grid", &[hi, wi, c], &src);
        let out = poisoned("out", &[ho, wo, c]);
        let d = ResizeDesc::to_size(hi, wi, ho, wo, c);
        let got = run_one(&out, |p, o| {
            let sv = p.external(&ts);
            resize::bicubic(p, &d, sv, o)
        });
        assert_close(
            &format!("bicubic {hi}x{wi}->{ho}x{wo}x{c}"),
            &got,
            &cpu::bicubic(&d, &src),
            1e-5,
        );
    }
}

#[test]
fn antialiased_path_matches_twin_and_keeps_constants() {
    let mut rng = Rng::new(62);
    for &(hi, wi, ho, wo, c) in &[
        (3usize, 3usize, 4usize, 3usize, 5usize),
        (37, 37, 16, 16, 7),
        (4, 4, 33, 7, 3),
        (1, 1, 2, 2, 1),
    ] {
        let mut d = ResizeDesc::to_size(hi, wi, ho, wo, c);
        d.antialias = true;
        let src = rng.vec(hi * wi * c, 1.0);
        let ts = upload("grid", &[hi, wi, c], &src);
        let out = poisoned("out", &[ho, wo, c]);
        let got = run_one(&out, |p, o| {
            let sv = p.external(&ts);
            resize::bicubic(p, &d, sv, o)
        });
        assert_close(
            &format!("bicubic aa {hi}x{wi}->{ho}x{wo}x{c}"),
            &got,
            &cpu::bicubic(&d, &src),
            1e-5,
        );
        // Renormalised taps keep a constant grid constant, borders included.
        let ones = vec![1.5f32; hi * wi * c];
        assert_close(
            "aa constant",
            &cpu::bicubic(&d, &ones),
            &vec![1.5; ho * wo * c],
            1e-6,
        );
    }
    // Same size: the a = −0.5 filter at integer offsets is 1, 0, 0 — the identity.
    let mut d = ResizeDesc::to_size(5, 4, 5, 4, 2);
    d.antialias = true;
    let src = rng.vec(40, 1.0);
    assert_close("aa identity", &cpu::bicubic(&d, &src), &src, 1e-7);
}
