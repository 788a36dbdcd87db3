use crate::common::*;
use hopgpu::kernels::vertex_sample::{self, cpu, SampleDesc};

const F: f32 = 5000.0;

/// Cameras and points whose projections on an H × W map fall mostly inside it (some outside,
/// some near the border): u ≈ s·(x + tx)/2 for points near the origin.
fn scene(rng: &mut Rng, b: usize, n: usize, h: usize, w: usize) -> (Vec<f32>, Vec<f32>) {
    let cam: Vec<f32> = (0..b)
        .flat_map(|_| {
            [
                0.8 + 0.4 * rng.uniform().abs(),
                0.05 * rng.uniform(),
                0.05 * rng.uniform(),
            ]
        })
        .collect();
    let pts: Vec<f32> = (0..b * n)
        .flat_map(|_| {
            [
                (w as f32) * (1.2 * rng.uniform() + 1.0),
                (h as f32) * (1.2 * rng.uniform() + 1.0),
                0.2 * rng.uniform(),
            ]
        })
        .collect();
    (cam, pts)
}

#[test]
fn sample_max_matches_twin() {
    let mut rng = Rng::new(77);
    for &(b, n, h, w, c) in &[
        (1usize, 1usize, 2usize, 2usize, 1usize),
        (2, 7, 5, 3, 33),
        (1, 778, 16, 12, 7),
        (3, 257, 9, 6, 257),
    ] {
        let (cam, pts) = scene(&mut rng, b, n, h, w);
        let feat = rng.vec(b * h * w * c, 1.0);
        let (stride, off) = (c + 5, 3);
        let d = SampleDesc {
            batch: b,
            points: n,
            h,
            w,
            c,
            out_stride: stride,
            out_off: off,
        };
        let (tf, tp, tc) = (
            upload("feat", &[b, h, w, c], &feat),
            upload("pts", &[b, n, 3], &pts),
            upload("cam", &[b, 3], &cam),
        );
        // Columns outside [off, off + c) must be left alone: start them at a known value.
        let init: Vec<f32> = (0..b * stride).map(|i| i as f32).collect();
        let mut nanned = init.clone();
        for bi in 0..b {
            for ci in 0..c {
                nanned[bi * stride + off + ci] = f32::NAN;
            }
        }
        let out = upload("out", &[b, stride], &nanned);
        let got = run_one(&out, |p, o| {
            let (fv, pv, cv) = (p.external(&tf), p.external(&tp), p.external(&tc));
            vertex_sample::sample_max(p, &d, fv, pv, cv, F, o)
        });
        let mut want = init.clone();
        cpu::sample_max(&d, &feat, &pts, &cam, F as f64, &mut want);
        assert_close(&format!("sample_max {d:?}"), &got, &want, 1e-5);
    }
}

#[test]
fn sample_max_known_values() {
    // Channel 0 holds the column index, channel 1 the row, so bilinear sampling inside the map
    // returns the sampled coordinates; points at (2u/s, 2v/s, 0) with tx = ty = 0 project to
    // (u, v) up to the 1e-9 of the depth.
    let (h, w) = (6usize, 5usize);
    let feat: Vec<f32> = (0..h * w)
        .flat_map(|i| [(i % w) as f32, (i / w) as f32])
        .collect();
    let s = 1.25f64;
    let targets = [[0.5f64, 1.0], [3.25, 2.5], [1.0, 4.75]];
    let pts: Vec<f32> = targets
        .iter()
        .flat_map(|t| [(2.0 * t[0] / s) as f32, (2.0 * t[1] / s) as f32, 0.0])
        .collect();
    let cam = [s as f32, 0.0, 0.0];
    let d = SampleDesc {
        batch: 1,
        points: 3,
        h,
        w,
        c: 2,
        out_stride: 2,
        out_off: 0,
    };
    let mut want = vec![0.0; 2];
    cpu::sample_max(&d, &feat, &pts, &cam, F as f64, &mut want);
    assert!(
        (want[0] - 3.25).abs() < 1e-5 && (want[1] - 4.75).abs() < 1e-5,
        "{want:?}"
    );
    let (tf, tp, tc) = (
        upload("feat", &[1, h, w, 2], &feat),
        upload("pts", &[1, 3, 3], &pts),
        upload("cam", &[1, 3], &cam),
    );
    let out = poisoned("out", &[1, 2]);
    let got = run_one(&out, |p, o| {
        let (fv, pv, cv) = (p.external(&tf), p.external(&tp), p.external(&tc));
        vertex_sample::sample_max(p, &d, fv, pv, cv, F, o)
    });
    assert_close("known samples", &got, &[3.25, 4.75], 1e-5);
    // Off the map every tap reads zero; half a pixel outside the last column the taps blend
    // with zero: channel 0 at u = W − 0.5 is (W − 1) / 2.
    let far = [-40.0f32, -40.0, 0.0];
    let edge = [(2.0 * (w as f64 - 0.5) / s) as f32, 0.0, 0.0];
    let mut o = vec![0.0; 2];
    cpu::sample_max(
        &SampleDesc { points: 1, ..d },
        &feat,
        &far,
        &cam,
        F as f64,
        &mut o,
    );
    assert_eq!(o, vec![0.0, 0.0]);
    cpu::sample_max(
        &SampleDesc { points: 1, ..d },
        &feat,
        &edge,
        &cam,
        F as f64,
        &mut o,
    );
    assert!((o[0] - (w as f32 - 1.0) / 2.0).abs() < 1e-4, "{o:?}");
}

#[test]
fn wilor_camera_and_projection_match_twin() {
    let mut rng = Rng::new(5);
    for &n in AWKWARD {
        let b = 2;
        let (cam, pts) = scene(&mut rng, b, n, 16, 12);
        let (tc, tp) = (
            upload("cam", &[b, 3], &cam),
            upload("pts", &[b, n, 3], &pts),
        );
        let out = poisoned("t", &[b, 3]);
        let got = run_one(&out, |p, o| {
            let c = p.external(&tc);
            vertex_sample::cam_translation(p, c, F, 256.0, o)
        });
        let want: Vec<f32> = cam
            .chunks_exact(3)
            .flat_map(|c| {
                cpu::cam_translation([c[0] as f64, c[1] as f64, c[2] as f64], 5000.0, 256.0)
            })
            .map(|x| x as f32)
            .collect();
        assert_close("cam translation", &got, &want, 1e-6);
        let out = poisoned("uv", &[b, n, 2]);
        let got = run_one(&out, |p, o| {
            let (c, v) = (p.external(&tc), p.external(&tp));
            vertex_sample::project_weak(p, b, v, c, F, 256.0, o)
        });
        let want: Vec<f32> = (0..b * n)
            .flat_map(|i| {
                let c = &cam[3 * (i / n)..3 * (i / n) + 3];
                let q = &pts[3 * i..3 * i + 3];
                cpu::project_weak(
                    [q[0] as f64, q[1] as f64, q[2] as f64],
                    [c[0] as f64, c[1] as f64, c[2] as f64],
                    5000.0,
                    256.0,
                )
            })
            .map(|x| x as f32)
            .collect();
        assert_close("weak projection", &got, &want, 1e-5);
    }
    // Known value: s = 1 at R = 256 → depth 2·5000/256 (+1e-9 in the denominator).
    let t = cpu::cam_translation([1.0, 0.1, -0.2], 5000.0, 256.0);
    assert_eq!([t[0], t[1]], [0.1, -0.2]);
    assert!((t[2] - 10000.0 / 256.0).abs() < 1e-9);
}
