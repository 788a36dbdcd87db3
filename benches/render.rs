//! Rendering and contact geometry timings: signed distance of the 3106 dense-hand points
//! against a ~2000-face object (and the reverse), ms per iteration, one submit each.
//! Soft silhouette forward + backward (brute force over faces) of the 778-vertex hand and a
//! mug at 456×256 and 854×480. `cargo bench --bench render [-- quick]`

use std::time::Instant;

use hopgpu::hand::dense::DenseHand;
use hopgpu::hand::{synthetic_hand, Side};
use hopgpu::kernels::sdf;
use hopgpu::object::{Category, Template};
use hopgpu::{Gpu, PlanBuilder};

fn main() -> hopgpu::Result<()> {
    let quick = std::env::args().any(|a| a == "quick");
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
    for (name, pts, verts, faces) in cases {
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
    // Soft silhouette forward + backward of the hand and the mug (a 778-vertex hand plus an
    // object of ~2000 faces, as the issue asks) 0.5 m in front of an EPIC-sized camera.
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
    let nv = verts.len() / 3;
    let (start, corners) = hopgpu::kernels::soft::vertex_corners(&faces, nv);
    for (w, h) in [(456usize, 256usize), (854, 480)] {
        let s = hopgpu::render::soft::SoftSettings {
            width: w,
            height: h,
            fx: 1.2 * w as f32,
            fy: 1.2 * w as f32,
            cx: w as f32 / 2.0,
            cy: h as f32 / 2.0,
            sigma_ndc2: 1e-4,
            blur_radius_ndc: 9.21e-4,
            faces_per_pixel: 100,
        };
        let t = [
            gpu.upload("verts", &[nv, 3], &verts)?,
            gpu.upload("faces", &[faces.len(), 3], &sdf::face_words(&faces, nv)?)?,
            gpu.upload("start", &[start.len()], &start)?,
            gpu.upload("corners", &[corners.len()], &corners)?,
            gpu.upload("g", &[h, w], &vec![1.0; w * h])?,
        ];
        let mut plan = PlanBuilder::new(&gpu);
        let v: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
        let alpha = plan.temp("alpha", &[h, w])?;
        hopgpu::kernels::soft::soft_silhouette(&mut plan, &s.kernel_params(), v[0], v[1], alpha)?;
        let grad = plan.temp("grad", &[nv, 3])?;
        if let Err(e) = hopgpu::kernels::soft::soft_backward(
            &mut plan,
            &s.kernel_params(),
            v[0],
            v[1],
            v[2],
            v[3],
            v[4],
            grad,
        ) {
            // The backward's per-pixel record (H·W·k·2 floats) must fit one binding.
            println!("soft_silhouette_fwd_bwd_hand_mug_{w}x{h} skipped ({e})");
            continue;
        }
        plan.keep(grad);
        let plan = plan.build()?;
        plan.run(&gpu)?;
        let iters = if quick { 1 } else { 3 };
        let mut times: Vec<f64> = (0..iters)
            .map(|_| {
                let st = Instant::now();
                plan.run(&gpu).map(|_| st.elapsed().as_secs_f64())
            })
            .collect::<hopgpu::Result<_>>()?;
        times.sort_by(f64::total_cmp);
        println!("soft_silhouette_fwd_bwd_hand_mug_{w}x{h} {:.1} ms ({} faces, 100 per pixel, one submit, p50)", times[times.len() / 2] * 1e3, faces.len());
        if let Some(p) = plan.last_profile() {
            eprintln!("{}", p.table());
        }
    }
    Ok(())
}
