//! Rendering and contact geometry timings: signed distance of the 3106 dense-hand points
//! against a ~2000-face object (and the reverse), ms per iteration, one submit each.
//! Soft silhouette forward, and forward + backward, of the 778-vertex hand and a mug (5192
//! faces, 100 per pixel) at 456×256 and 854×480, and of a batch of 8 copies in a 128×128 crop.
//! `cargo bench --bench render [-- quick]`; `HOPGPU_PROFILE=1` adds per-dispatch tables.

use std::time::Instant;

use hopgpu::hand::dense::DenseHand;
use hopgpu::hand::{synthetic_hand, Side};
use hopgpu::kernels::sdf;
use hopgpu::object::{Category, Template};
use hopgpu::{Gpu, PlanBuilder};

fn main() -> hopgpu::Result<()> {
    let quick = std::env::args().any(|a| a == "quick");
    // `cargo bench --bench render -- [quick] [soft]`: only the figures whose name has "soft".
    let only_soft = std::env::args().any(|a| a == "soft");
    let gpu = Gpu::new()?;
    println!(
        "adapter {} ({:?})",
        gpu.adapter_name(),
        gpu.adapter_info().backend
    );
    let hand = synthetic_hand(Side::Right);
    let dense = DenseHand::new(&hand)?;
    let points = dense.pose(&hand.v_template)?;
    let obj = Template::procedural(&Category::Mug)?;
    let ov: Vec<f32> = obj.mesh.vertices.iter().flatten().copied().collect();
    let cases = [
        (
            "sdf_dense_hand_vs_mug",
            points.clone(),
            ov.clone(),
            obj.mesh.faces.clone(),
        ),
        (
            "sdf_mug_vs_hand",
            ov.clone(),
            hand.v_template.clone(),
            hand.closed_faces(),
        ),
    ];
    for (name, pts, verts, faces) in cases.into_iter().filter(|_| !only_soft) {
        let n = pts.len() / 3;
        let tp = gpu.upload("points", &[n, 3], &pts)?;
        let tv = gpu.upload("verts", &[verts.len() / 3, 3], &verts)?;
        let tf = gpu.upload(
            "faces",
            &[faces.len(), 3],
            &sdf::face_words(&faces, verts.len() / 3)?,
        )?;
        let mut plan = PlanBuilder::new(&gpu);
        let (a, b, c) = (plan.external(&tp), plan.external(&tv), plan.external(&tf));
        let out = plan.temp("sd", &[n, 4])?;
        sdf::signed_distance(&mut plan, a, b, c, out)?;
        plan.keep(out);
        let plan = plan.build()?;
        plan.run(&gpu)?;
        let iters = if quick { 3 } else { 10 };
        let mut t: Vec<f64> = (0..iters)
            .map(|_| {
                let s = Instant::now();
                plan.run(&gpu).map(|_| s.elapsed().as_secs_f64())
            })
            .collect::<hopgpu::Result<_>>()?;
        t.sort_by(f64::total_cmp);
        println!(
            "{name} {:.2} ms ({n} points × {} faces, p50)",
            t[t.len() / 2] * 1e3,
            faces.len()
        );
    }
    // Soft silhouette of the hand and the mug (a 778-vertex hand plus an object of ~2000
    // faces, as the issue asks) 0.5 m in front of an EPIC-sized camera, then a batch of 8
    // perturbed copies in a 128 × 128 crop, as EC-fit renders them.
    let mut verts: Vec<f32> = hand
        .v_template
        .chunks_exact(3)
        .flat_map(|p| [p[0] + 0.09, p[1], p[2] + 0.5])
        .collect();
    let mut faces = hand.closed_faces();
    let base = (verts.len() / 3) as u32;
    verts.extend(
        ov.chunks_exact(3)
            .flat_map(|p| [p[0] - 0.04, -p[1] + 0.05, p[2] + 0.52]),
    );
    faces.extend(
        obj.mesh
            .faces
            .iter()
            .map(|f| [f[0] + base, f[2] + base, f[1] + base]),
    );
    let iters = if quick { 3 } else { 10 };
    for (w, h, batch, focal) in [
        (456usize, 256usize, 1usize, 1.2f32),
        (854, 480, 1, 1.2),
        (128, 128, 8, 2.0),
    ] {
        let s = hopgpu::render::soft::SoftSettings {
            width: w,
            height: h,
            fx: focal * w as f32,
            fy: focal * w as f32,
            cx: w as f32 / 2.0,
            cy: h as f32 / 2.0,
            sigma_ndc2: 1e-4,
            blur_radius_ndc: 9.21e-4,
            faces_per_pixel: 100,
            ndc_side: None,
        };
        // Copy i is shifted by i mm and turned a little about the camera axis.
        let batch_verts: Vec<f32> = (0..batch)
            .flat_map(|i| {
                let (sn, cs) = (0.02 * i as f32).sin_cos();
                verts.chunks_exact(3).flat_map(move |p| {
                    let (x, y) = (p[0] - 0.05, p[1]);
                    [
                        cs * x - sn * y + 0.05 + 1e-3 * i as f32,
                        sn * x + cs * y,
                        p[2],
                    ]
                })
            })
            .collect();
        let name = if batch == 1 {
            format!("hand_mug_{w}x{h}")
        } else {
            format!("hand_mug_crop{w}x{h}_b{batch}")
        };
        for backward in [false, true] {
            let t = soft_plan(&gpu, &s, batch, &batch_verts, &faces, backward, iters)?;
            let what = if backward { "fwd_bwd" } else { "fwd" };
            println!("soft_silhouette_{what}_{name} {:.1} ms", t);
        }
    }
    eprintln!(
        "(soft: {} faces, 100 per pixel, one submit per run, p50)",
        faces.len()
    );
    Ok(())
}

/// p50 ms of one plan: the forward, or forward + backward of Σ α (batched).
fn soft_plan(
    gpu: &Gpu,
    s: &hopgpu::render::soft::SoftSettings,
    batch: usize,
    verts: &[f32],
    faces: &[[u32; 3]],
    backward: bool,
    iters: usize,
) -> hopgpu::Result<f64> {
    use hopgpu::kernels::{soft, soft_grad};
    let nv = verts.len() / 3 / batch;
    let (w, h) = (s.width, s.height);
    let (start, corners) = soft::vertex_corners(faces, nv);
    let t = [
        gpu.upload("verts", &[batch, nv, 3], verts)?,
        gpu.upload("faces", &[faces.len(), 3], &sdf::face_words(faces, nv)?)?,
        gpu.upload("start", &[start.len()], &start)?,
        gpu.upload("corners", &[corners.len()], &corners)?,
        gpu.upload("g", &[batch, h, w], &vec![1.0; batch * w * h])?,
    ];
    let mut plan = PlanBuilder::new(gpu);
    let v: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
    let kp = s.kernel_params();
    let alpha = plan.temp("alpha", &[batch, h, w])?;
    let fwd = soft::soft_silhouette_batch(&mut plan, &kp, batch, v[0], v[1], alpha)?;
    plan.keep(alpha);
    if backward {
        let grad = plan.temp("grad", &[batch, nv, 3])?;
        soft_grad::soft_backward_batch(&mut plan, &fwd, v[2], v[3], v[4], grad)?;
        plan.keep(grad);
    }
    let plan = plan.build()?;
    plan.run(gpu)?;
    let mut times: Vec<f64> = (0..iters)
        .map(|_| {
            let st = Instant::now();
            plan.run(gpu).map(|_| st.elapsed().as_secs_f64() * 1e3)
        })
        .collect::<hopgpu::Result<_>>()?;
    times.sort_by(f64::total_cmp);
    if let Some(p) = plan.last_profile() {
        eprintln!("{}", p.table());
    }
    Ok(times[times.len() / 2])
}
