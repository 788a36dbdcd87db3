//! The bicubic resize backward: the twin against central differences of the f64 forward twin,
//! the GPU against the twin up, down, at awkward sizes and at mappings that clamp many outputs
//! onto the border (outputs poisoned with NaN), and errors.

use crate::common::*;
use hopgpu::kernels::resize::{cpu as fwd, ResizeDesc};
use hopgpu::kernels::resize_backward::{self as rb, cpu};
use hopgpu::PlanBuilder;

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

fn f32s(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

/// `ResizeDesc::to_size`, or torch's `scale_factor=` mapping (scale = 1 / factor) when
/// `factor` is given, the output size `floor(in · factor)`.
fn desc(hi: usize, wi: usize, ho: usize, wo: usize, c: usize, factor: Option<f32>) -> ResizeDesc {
    let mut d = ResizeDesc::to_size(hi, wi, ho, wo, c);
    if let Some(f) = factor {
        d.scale_h = 1.0 / f;
        d.scale_w = 1.0 / f;
    }
    d
}

/// Sizes: 1 × 1 sources, the DINOv2 shapes (37 → 16, 16 → 37), odd ratios, a scale factor
/// whose last outputs map past the source (clamped onto the border), and a source row of one
/// pixel every one of 20,000 outputs reads (a range longer than one loop chunk).
/// (h_in, w_in, h_out, w_out, channels, scale factor).
type Case = (usize, usize, usize, usize, usize, Option<f32>);

const CASES: &[Case] = &[
    (1, 1, 3, 2, 5, None),
    (37, 37, 16, 16, 7, None),
    (4, 4, 33, 7, 3, None),
    (16, 16, 37, 37, 33, None),
    (7, 5, 1, 257, 2, None),
    (5, 6, 8, 9, 3, Some(1.7)),
    (4, 4, 9, 9, 1, Some(1.0 / 0.9)),
    (2, 1, 1, 20000, 1, None),
];

#[test]
fn twin_matches_central_differences_of_the_forward() {
    let mut rng = Rng::new(1410);
    for &(hi, wi, ho, wo, c, f) in CASES.iter().filter(|c| c.3 < 1000) {
        let d = desc(hi, wi, ho, wo, c, f);
        let src = f64s(&rng.vec(hi * wi * c, 1.0));
        let g = f64s(&rng.vec(ho * wo * c, 1.0));
        let loss = |s: &[f64]| {
            fwd::bicubic_f64(&d, s)
                .iter()
                .zip(&g)
                .map(|(x, y)| x * y)
                .sum::<f64>()
        };
        let step = 1e-4;
        let numeric: Vec<f64> = (0..src.len())
            .map(|k| {
                let at = |s: f64| {
                    let mut s2 = src.clone();
                    s2[k] += s;
                    loss(&s2)
                };
                (at(step) - at(-step)) / (2.0 * step)
            })
            .collect();
        let analytic = cpu::bicubic_backward(&d, &g);
        let num: f64 = analytic
            .iter()
            .zip(&numeric)
            .map(|(a, b)| (a - b).powi(2))
            .sum();
        let e = (num / numeric.iter().map(|x| x * x).sum::<f64>()).sqrt();
        eprintln!("resize twin vs central differences {hi}x{wi}->{ho}x{wo}x{c} {f:?}: {e:.2e}");
        assert!(e <= 1e-6, "{hi}x{wi}->{ho}x{wo}: relative error {e:.3e}");
    }
}

#[test]
fn gpu_matches_twin() {
    let mut rng = Rng::new(1411);
    for &(hi, wi, ho, wo, c, f) in CASES {
        let d = desc(hi, wi, ho, wo, c, f);
        let g = rng.vec(ho * wo * c, 1.0);
        let tg = upload("d_out", &[ho, wo, c], &g);
        let out = poisoned("d_src", &[hi, wi, c]);
        let got = run_one(&out, |p, o| {
            let gv = p.external(&tg);
            rb::bicubic_backward(p, &d, gv, o)
        });
        let want = f32s(&cpu::bicubic_backward(&d, &f64s(&g)));
        // A pixel that gathers thousands of outputs is a long reduction.
        let tol = if ho * wo > 1000 { 1e-4 } else { 1e-5 };
        let e = rel_err(&got, &want);
        eprintln!("resize backward {hi}x{wi}->{ho}x{wo}x{c} {f:?}: {e:.2e}");
        assert_close(
            &format!("bicubic backward {hi}x{wi}->{ho}x{wo}x{c} {f:?}"),
            &got,
            &want,
            tol,
        );
    }
}

#[test]
fn bad_inputs_are_errors() {
    let g = gpu();
    let tg = upload("rb_d_out", &[4, 4, 2], &[0.0; 32]);
    let out = poisoned("rb_d_src", &[3, 3, 2]);
    let err = |d: ResizeDesc| {
        let mut plan = PlanBuilder::new(g);
        let (gv, o) = (plan.external(&tg), plan.external(&out));
        rb::bicubic_backward(&mut plan, &d, gv, o)
            .unwrap_err()
            .to_string()
    };
    // d_out of the wrong size, d_src of the wrong size: each named.
    let e = err(ResizeDesc::to_size(3, 3, 5, 4, 2));
    assert!(e.contains("rb_d_out"), "{e}");
    let e = err(ResizeDesc::to_size(3, 4, 4, 4, 2));
    assert!(e.contains("rb_d_src"), "{e}");
    let mut d = ResizeDesc::to_size(3, 3, 4, 4, 2);
    d.antialias = true;
    assert!(err(d).contains("antialias"));
    let mut d = ResizeDesc::to_size(3, 3, 4, 4, 2);
    d.scale_w = f32::NAN;
    assert!(err(d).contains("scale_w"));
}
