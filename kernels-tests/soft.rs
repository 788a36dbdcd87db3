use crate::common::*;
use hopgpu::kernels::{sdf, soft};
use hopgpu::render::soft::{cpu, SoftSettings};

/// A small closed mesh (an octahedron) 0.5 m in front of the camera.
fn octahedron(r: f32) -> (Vec<f32>, Vec<[u32; 3]>) {
    let v = vec![
        r,
        0.0,
        0.5,
        -r,
        0.0,
        0.5,
        0.0,
        r,
        0.5,
        0.0,
        -r,
        0.5,
        0.0,
        0.0,
        0.5 + r,
        0.0,
        0.0,
        0.5 - r,
    ];
    let f = vec![
        [0, 2, 4],
        [2, 1, 4],
        [1, 3, 4],
        [3, 0, 4],
        [2, 0, 5],
        [1, 2, 5],
        [3, 1, 5],
        [0, 3, 5],
    ];
    (v, f)
}

fn settings(w: usize, h: usize, k: usize) -> SoftSettings {
    SoftSettings {
        width: w,
        height: h,
        fx: 1.1 * w as f32,
        fy: 1.1 * w as f32,
        cx: w as f32 / 2.0 + 0.3,
        cy: h as f32 / 2.0 - 0.2,
        sigma_ndc2: 1e-3,
        blur_radius_ndc: 9.21e-3,
        faces_per_pixel: k,
    }
}

#[test]
fn gpu_forward_matches_twin_at_awkward_sizes() {
    let (v, f) = octahedron(0.12);
    for &(w, h, k) in &[
        (1usize, 1usize, 1usize),
        (7, 5, 3),
        (33, 17, 8),
        (64, 48, 128),
    ] {
        let s = settings(w, h, k);
        let (tv, tf) = (
            upload("v", &[6, 3], &v),
            upload("f", &[8, 3], &sdf::face_words(&f, 6).unwrap()),
        );
        let out = poisoned("alpha", &[h, w]);
        let got = run_one(&out, |p, o| {
            let (a, b) = (p.external(&tv), p.external(&tf));
            soft::soft_silhouette(p, &s.kernel_params(), a, b, o)
        });
        let want: Vec<f32> = cpu::soft_silhouette(&s, &v, &f, None)
            .0
            .iter()
            .map(|&x| x as f32)
            .collect();
        assert_close(&format!("soft silhouette {w}x{h} k{k}"), &got, &want, 1e-4);
    }
}

#[test]
fn twin_backward_matches_central_differences() {
    let (v, f) = octahedron(0.12);
    let s = settings(24, 20, 8);
    let mut rng = Rng::new(200);
    let weights = rng.vec(24 * 20, 1.0);
    let (_, grad) = cpu::soft_silhouette(&s, &v, &f, Some(&weights));
    let loss = |vv: &[f32]| -> f64 {
        cpu::soft_silhouette(&s, vv, &f, None)
            .0
            .iter()
            .zip(&weights)
            .map(|(a, w)| a * *w as f64)
            .sum()
    };
    let h = 2e-5f32;
    let mut num = Vec::new();
    for i in 0..v.len() {
        let (mut a, mut b) = (v.clone(), v.clone());
        a[i] += h;
        b[i] -= h;
        num.push(((loss(&a) - loss(&b)) / (a[i] as f64 - b[i] as f64)) as f32);
    }
    let ana: Vec<f32> = grad.iter().map(|&x| x as f32).collect();
    assert_close("∂Σαw/∂v: analytic vs central differences", &ana, &num, 2e-3);
}

#[test]
fn bad_settings_name_the_field() {
    let mut s = settings(8, 8, 4);
    s.sigma_ndc2 = 0.0;
    assert!(s.validate().unwrap_err().to_string().contains("sigma_ndc2"));
    let mut s = settings(8, 8, 4);
    s.faces_per_pixel = 500;
    assert!(s
        .validate()
        .unwrap_err()
        .to_string()
        .contains("faces_per_pixel"));
}

/// ∂Σ gα/∂v on the GPU (three passes, one submit).
pub fn gpu_backward(s: &SoftSettings, v: &[f32], f: &[[u32; 3]], g: &[f32]) -> Vec<f32> {
    let nv = v.len() / 3;
    let (start, corners) = soft::vertex_corners(f, nv);
    let t = [
        upload("v", &[nv, 3], v),
        upload("f", &[f.len(), 3], &sdf::face_words(f, nv).unwrap()),
        upload("start", &[start.len()], &start),
        upload("corners", &[corners.len()], &corners),
        upload("g", &[s.height, s.width], g),
    ];
    let out = poisoned("grad", &[nv, 3]);
    run_one(&out, |p, o| {
        let x: Vec<_> = t.iter().map(|x| p.external(x)).collect();
        soft::soft_backward(p, &s.kernel_params(), x[0], x[1], x[2], x[3], x[4], o)
    })
}

#[test]
fn gpu_backward_matches_twin() {
    let (v, f) = octahedron(0.12);
    let mut rng = Rng::new(201);
    for &(w, h, k) in &[(7usize, 5usize, 3usize), (33, 17, 8), (48, 40, 128)] {
        let s = settings(w, h, k);
        let g = rng.vec(w * h, 1.0);
        let got = gpu_backward(&s, &v, &f, &g);
        let want: Vec<f32> = cpu::soft_silhouette(&s, &v, &f, Some(&g))
            .1
            .iter()
            .map(|&x| x as f32)
            .collect();
        assert_close(&format!("soft backward {w}x{h} k{k}"), &got, &want, 1e-4);
    }
}
