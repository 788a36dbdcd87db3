//! The soft rasteriser families — soft_common.wgsl (the shared prelude), soft_bin (binning,
//! see soft_bin.rs), soft (forward, hard mask) and soft_grad (backward) — against the f64 twins.

use crate::common::*;
use hopgpu::kernels::{sdf, soft, soft_grad};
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
        ndc_side: None,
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
        (257, 33, 8),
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

/// ∂Σ gα/∂v on the GPU through the single-mesh entry point (which runs its own forward).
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
        soft_grad::soft_backward(p, &s.kernel_params(), x[0], x[1], x[2], x[3], x[4], o)
    })
}

/// α [B, H, W] and ∂Σ gα/∂v [B, V, 3] of B meshes in one plan (batched forward, its state
/// reused by the batched backward), both outputs NaN-poisoned.
fn gpu_batch(
    kp: &soft::SoftParams,
    batch: usize,
    v: &[f32],
    f: &[[u32; 3]],
    g: &[f32],
) -> (Vec<f32>, Vec<f32>) {
    let nv = v.len() / 3 / batch;
    let (start, corners) = soft::vertex_corners(f, nv);
    let t = [
        upload("v", &[batch, nv, 3], v),
        upload("f", &[f.len(), 3], &sdf::face_words(f, nv).unwrap()),
        upload("start", &[start.len()], &start),
        upload("corners", &[corners.len()], &corners),
        upload("g", &[batch, kp.height, kp.width], g),
    ];
    let alpha = poisoned("alpha", &[batch, kp.height, kp.width]);
    let grad = poisoned("grad", &[batch, nv, 3]);
    let gp = gpu();
    let mut plan = hopgpu::PlanBuilder::new(gp);
    let x: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
    let (a, gr) = (plan.external(&alpha), plan.external(&grad));
    let fwd = soft::soft_silhouette_batch(&mut plan, kp, batch, x[0], x[1], a).unwrap();
    soft_grad::soft_backward_batch(&mut plan, &fwd, x[2], x[3], x[4], gr).unwrap();
    plan.build().unwrap().run(gp).unwrap();
    (gp.download(&alpha).unwrap(), gp.download(&grad).unwrap())
}

fn twin(s: &SoftSettings, v: &[f32], f: &[[u32; 3]], g: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let (a, gr) = cpu::soft_silhouette(s, v, f, Some(g));
    (
        a.iter().map(|&x| x as f32).collect(),
        gr.iter().map(|&x| x as f32).collect(),
    )
}

#[test]
fn gpu_backward_matches_twin() {
    let (v, f) = octahedron(0.12);
    let mut rng = Rng::new(201);
    for &(w, h, k) in &[
        (1usize, 1usize, 1usize),
        (7, 5, 3),
        (33, 17, 8),
        (48, 40, 128),
        (257, 33, 8),
    ] {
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
    // Default tile lists, and lists too small for any tile or for most.
    for &(w, h, cap) in &[
        (7usize, 5usize, None),
        (33, 17, None),
        (64, 48, None),
        (33, 17, Some(0)),
        (64, 48, Some(9)),
    ] {
        let s = settings(w, h, 1);
        let mut kp = s.kernel_params();
        kp.bin_capacity = cap;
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
            soft::hard_mask(p, &kp, a, b, o)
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

/// `v` scaled by `k` about its centroid and moved by `d`.
fn moved(v: &[f32], k: f32, d: [f32; 3]) -> Vec<f32> {
    let n = (v.len() / 3) as f32;
    let c: Vec<f32> = (0..3)
        .map(|i| v.iter().skip(i).step_by(3).sum::<f32>() / n)
        .collect();
    v.chunks_exact(3)
        .flat_map(|p| [0, 1, 2].map(|i| c[i] + k * (p[i] - c[i]) + d[i]))
        .collect()
}

/// `layers` octahedra one behind the other (2 mm apart, slightly shifted and turned), so that
/// central pixels have up to 8 · layers candidates.
fn layered(layers: usize) -> (Vec<f32>, Vec<[u32; 3]>) {
    let (mut v, mut f) = (Vec::new(), Vec::new());
    for l in 0..layers {
        let (o, of) = octahedron(0.1 + 0.0007 * l as f32);
        let (sn, cs) = (0.3 * l as f32).sin_cos();
        let base = (v.len() / 3) as u32;
        v.extend(o.chunks_exact(3).flat_map(|p| {
            [
                cs * p[0] - sn * p[1] + 0.002 * (l % 5) as f32,
                sn * p[0] + cs * p[1] - 0.0015 * (l % 3) as f32,
                p[2] + 0.002 * l as f32,
            ]
        }));
        f.extend(of.iter().map(|t| t.map(|i| i + base)));
    }
    (v, f)
}

#[test]
fn batched_meshes_match_single_mesh_runs_and_the_twin() {
    let (v, f) = octahedron(0.12);
    let mut rng = Rng::new(202);
    for &(w, h, k) in &[(33usize, 17usize, 8usize), (13, 21, 3)] {
        let s = settings(w, h, k);
        let meshes = [
            v.clone(),
            moved(&v, 0.7, [0.03, -0.02, 0.05]),
            moved(&v, 1.3, [-0.02, 0.01, -0.05]),
        ];
        let all: Vec<f32> = meshes.iter().flatten().copied().collect();
        let g = rng.vec(3 * w * h, 1.0);
        let (alpha, grad) = gpu_batch(&s.kernel_params(), 3, &all, &f, &g);
        for (b, m) in meshes.iter().enumerate() {
            let gb = &g[b * w * h..(b + 1) * w * h];
            let (ta, tg) = twin(&s, m, &f, gb);
            let (ga, gg) = (
                &alpha[b * w * h..(b + 1) * w * h],
                &grad[b * 18..(b + 1) * 18],
            );
            assert_close(&format!("batch α[{b}] {w}x{h} k{k}"), ga, &ta, 1e-4);
            assert_close(&format!("batch ∂v[{b}] {w}x{h} k{k}"), gg, &tg, 1e-4);
            let (sa, sg) = gpu_batch(&s.kernel_params(), 1, m, &f, gb);
            assert_close(&format!("batch vs single α[{b}]"), ga, &sa, 1e-5);
            assert_close(&format!("batch vs single ∂v[{b}]"), gg, &sg, 1e-5);
        }
    }
}

#[test]
fn more_than_k_candidates_keep_exactly_the_k_nearest() {
    // 40 layers: up to ~320 candidates per pixel, past the 256-entry selection buffer (so it
    // compacts), with k = 100 and k = 5.
    let (v, f) = layered(40);
    let mut rng = Rng::new(203);
    for &(w, h, k) in &[(24usize, 20usize, 100usize), (9, 7, 5)] {
        let s = settings(w, h, k);
        let g = rng.vec(w * h, 1.0);
        let (ta, tg) = twin(&s, &v, &f, &g);
        let (ga, gg) = gpu_batch(&s.kernel_params(), 1, &v, &f, &g);
        assert_close(&format!("truncated α {w}x{h} k{k}"), &ga, &ta, 1e-4);
        assert_close(&format!("truncated ∂v {w}x{h} k{k}"), &gg, &tg, 1e-4);
    }
}

#[test]
fn tiles_past_the_list_capacity_search_all_faces() {
    let (v, f) = layered(3);
    let mut rng = Rng::new(204);
    let s = settings(40, 28, 10);
    let g = rng.vec(40 * 28, 1.0);
    let (ta, tg) = twin(&s, &v, &f, &g);
    for cap in [0usize, 7, 60] {
        let mut kp = s.kernel_params();
        kp.bin_capacity = Some(cap);
        let (ga, gg) = gpu_batch(&kp, 1, &v, &f, &g);
        assert_close(&format!("α with list capacity {cap}"), &ga, &ta, 1e-4);
        assert_close(&format!("∂v with list capacity {cap}"), &gg, &tg, 1e-4);
    }
}

#[test]
fn plans_fit_the_binding_limits_at_1080p_and_say_when_not() {
    let (v, f) = layered(2);
    let nv = v.len() / 3;
    let s = settings(1920, 1080, 100).kernel_params();
    let (start, corners) = soft::vertex_corners(&f, nv);
    let record = |batch: usize| -> hopgpu::Result<()> {
        let vb: Vec<f32> = (0..batch).flat_map(|_| v.iter().copied()).collect();
        let gp = gpu();
        let t = [
            gp.upload("v", &[batch, nv, 3], &vb)?,
            gp.upload("f", &[f.len(), 3], &sdf::face_words(&f, nv)?)?,
            gp.upload("start", &[start.len()], &start)?,
            gp.upload("corners", &[corners.len()], &corners)?,
        ];
        let mut plan = hopgpu::PlanBuilder::new(gp);
        let x: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
        let alpha = plan.temp("alpha", &[batch, 1080, 1920])?;
        let g = plan.temp("g", &[batch, 1080, 1920])?;
        let grad = plan.temp("grad", &[batch, nv, 3])?;
        let fwd = soft::soft_silhouette_batch(&mut plan, &s, batch, x[0], x[1], alpha)?;
        soft_grad::soft_backward_batch(&mut plan, &fwd, x[2], x[3], g, grad)?;
        plan.build().map(|_| ())
    };
    record(1).expect("forward + backward at 1920×1080 fits one binding per tensor");
    let big = gpu().max_binding_bytes() as usize / (1920 * 1080 * 4) + 1;
    let e = record(big).expect_err("a batch past the binding limit is an error");
    assert!(e.to_string().contains("bytes"), "{e}");
}

#[test]
fn bad_batches_and_k_are_errors() {
    let (v, f) = octahedron(0.12);
    let gp = gpu();
    let tv = upload("v", &[6, 3], &v);
    let tf = upload("f", &[8, 3], &sdf::face_words(&f, 6).unwrap());
    let mut plan = hopgpu::PlanBuilder::new(gp);
    let (a, b) = (plan.external(&tv), plan.external(&tf));
    let alpha = plan.temp("alpha", &[4, 8, 8]).unwrap();
    let s = settings(8, 8, 4).kernel_params();
    let e = soft::soft_silhouette_batch(&mut plan, &s, 4, a, b, alpha).unwrap_err();
    assert!(e.to_string().contains("vertices"), "{e}");
    let s = settings(8, 8, 129).kernel_params();
    let e = soft::soft_silhouette_batch(&mut plan, &s, 1, a, b, alpha).unwrap_err();
    assert!(e.to_string().contains("faces_per_pixel"), "{e}");
}
