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

/// Distance in pixels from a pixel centre to the nearest projected edge of any face.
fn edge_distance_px(s: &SoftSettings, v: &[f32], f: &[[u32; 3]], x: f64, y: f64) -> f64 {
    let pr = |i: u32| {
        let p = &v[i as usize * 3..i as usize * 3 + 3];
        [
            s.fx as f64 * p[0] as f64 / p[2] as f64 + s.cx as f64,
            s.fy as f64 * p[1] as f64 / p[2] as f64 + s.cy as f64,
        ]
    };
    let mut best = f64::INFINITY;
    for t in f {
        for e in 0..3 {
            let (a, b) = (pr(t[e]), pr(t[(e + 1) % 3]));
            let ab = [b[0] - a[0], b[1] - a[1]];
            let l = ab[0] * ab[0] + ab[1] * ab[1];
            let u = if l > 0.0 {
                (((x - a[0]) * ab[0] + (y - a[1]) * ab[1]) / l).clamp(0.0, 1.0)
            } else {
                0.0
            };
            best =
                best.min(((x - a[0] - u * ab[0]).powi(2) + (y - a[1] - u * ab[1]).powi(2)).sqrt());
        }
    }
    best
}

/// Two octahedra, the second nearer and overlapping the first.
fn two_octahedra() -> (Vec<f32>, Vec<[u32; 3]>) {
    let (mut v, mut f) = octahedron(0.12);
    let (v2, f2) = octahedron(0.06);
    v.extend(
        v2.chunks_exact(3)
            .flat_map(|p| [p[0] + 0.05, p[1] + 0.03, p[2] - 0.2]),
    );
    f.extend(f2.iter().map(|t| t.map(|i| i + 6)));
    (v, f)
}

#[test]
fn hard_mask_matches_the_scanline_twin_away_from_edges() {
    let (v, f) = two_octahedra();
    for &(w, h) in &[(7usize, 5usize), (33, 17), (64, 48)] {
        let s = settings(w, h, 1);
        let (tv, tf) = (
            upload("v", &[v.len() / 3, 3], &v),
            upload(
                "f",
                &[f.len(), 3],
                &sdf::face_words(&f, v.len() / 3).unwrap(),
            ),
        );
        let out = poisoned("mask", &[h, w, 3]);
        let got = run_one(&out, |p, o| {
            let (a, b) = (p.external(&tv), p.external(&tf));
            soft::hard_mask(p, &s.kernel_params(), a, b, o)
        });
        let (cov, face) = cpu::hard_mask(&s, &v, &f);
        let mut compared = 0;
        for i in 0..h {
            for j in 0..w {
                if edge_distance_px(&s, &v, &f, j as f64 + 0.5, i as f64 + 0.5) < 0.01 {
                    continue;
                }
                let k = i * w + j;
                assert_eq!(
                    got[3 * k] as u8,
                    cov[k],
                    "coverage at ({i}, {j}) of {w}x{h}"
                );
                let gf = got[3 * k + 1].to_bits();
                assert_eq!(
                    if gf == u32::MAX { -1 } else { gf as i64 },
                    face[k],
                    "face at ({i}, {j}) of {w}x{h}"
                );
                compared += 1;
            }
        }
        assert!(compared > w * h / 2);
    }
}

#[test]
fn soft_silhouette_tends_to_the_hard_mask_as_sigma_shrinks() {
    let (v, f) = two_octahedra();
    let (w, h) = (40usize, 30usize);
    let (cov, _) = cpu::hard_mask(&settings(w, h, 1), &v, &f);
    let mut last = f64::INFINITY;
    for sigma in [1e-3f32, 1e-4, 1e-5, 1e-6] {
        let mut s = settings(w, h, 50);
        s.sigma_ndc2 = sigma;
        s.blur_radius_ndc = (1.0f32 / 1e-4 - 1.0).ln() * sigma;
        let (alpha, _) = cpu::soft_silhouette(&s, &v, &f, None);
        let mut worst = 0.0f64;
        for i in 0..h {
            for j in 0..w {
                if edge_distance_px(&s, &v, &f, j as f64 + 0.5, i as f64 + 0.5) >= 0.5 {
                    worst = worst.max((alpha[i * w + j] - cov[i * w + j] as f64).abs());
                }
            }
        }
        assert!(
            worst <= last + 1e-12,
            "σ {sigma}: max |α − mask| {worst} grew from {last}"
        );
        last = worst;
    }
    assert!(
        last < 1e-3,
        "at σ = 1e-6 the soft silhouette is {last} away from the hard mask"
    );
}

#[test]
fn winding_number_is_right_inside_and_outside_the_pool_templates() {
    use hopgpu::kernels::sdf::cpu::winding_number;
    use hopgpu::object::{Category, Template};
    let w = |c: Category, q: [f64; 3]| {
        let t = Template::procedural(&c).unwrap();
        let v: Vec<f32> = t.mesh.vertices.iter().flatten().copied().collect();
        winding_number(q, &v, &t.mesh.faces)
    };
    // Solid bodies: inside on the axis, outside beside and above.
    for (c, inside, outside) in [
        (Category::Bottle, [0.0, 0.08, 0.0], [0.06, 0.08, 0.0]),
        (Category::Can, [0.0, 0.06, 0.01], [0.0, 0.2, 0.0]),
        (Category::Box, [0.0, 0.04, 0.0], [0.0, 0.04, 0.2]),
    ] {
        assert!(
            (w(c.clone(), inside) - 1.0).abs() < 1e-6,
            "{} inside",
            c.name()
        );
        assert!(w(c.clone(), outside).abs() < 1e-6, "{} outside", c.name());
    }
    // A mug is a shell: its cavity is outside, its wall inside.
    assert!(
        w(Category::Mug, [0.0, 0.06, 0.0]).abs() < 1e-6,
        "the mug's cavity"
    );
    let wall = 0.0425 - 0.0015;
    assert!(
        (w(Category::Mug, [0.0, 0.05, wall]) - 1.0).abs() < 1e-6,
        "the mug's wall"
    );
}
