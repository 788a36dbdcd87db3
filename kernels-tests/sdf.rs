use crate::common::*;
use hopgpu::kernels::sdf::{self, cpu};

/// A unit cube [0,1]³, outward-oriented.
fn cube() -> (Vec<f32>, Vec<[u32; 3]>) {
    let v: Vec<f32> = (0..8)
        .flat_map(|i| [(i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32])
        .collect();
    let f = vec![
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7],
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5],
    ];
    (v, f)
}

#[test]
fn twin_gives_known_distances_signs_and_gradients_on_a_cube() {
    let (v, f) = cube();
    assert!((cpu::winding_number([0.5, 0.5, 0.5], &v, &f) - 1.0).abs() < 1e-12);
    assert!(cpu::winding_number([2.0, 0.5, 0.5], &v, &f).abs() < 1e-12);
    let inside = cpu::signed_distance([0.5, 0.5, 0.2], &v, &f);
    assert!(
        (inside[0] - 0.2).abs() < 1e-7 && (inside[3] - 1.0).abs() < 1e-7,
        "{inside:?}"
    );
    let outside = cpu::signed_distance([0.5, 0.5, -0.3], &v, &f);
    assert!(
        (outside[0] + 0.3).abs() < 1e-7 && (outside[3] - 1.0).abs() < 1e-7,
        "{outside:?}"
    );
    // Outside a corner: distance to the corner point.
    let corner = cpu::signed_distance([1.3, 1.4, 1.0], &v, &f);
    assert!((corner[0] + 0.5).abs() < 1e-7, "{corner:?}");
}

#[test]
fn twin_gradient_matches_central_differences() {
    // Outside a convex mesh the distance is C¹, so central differences must match everywhere;
    // inside, points whose nearest cube face is unique by a margin (away from the medial axis).
    let (v, f) = cube();
    let mut rng = Rng::new(190);
    let mut checked = 0;
    for _ in 0..200 {
        let q = [
            0.5 + rng.uniform() * 1.2,
            0.5 + rng.uniform() * 1.2,
            0.5 + rng.uniform() * 1.2,
        ];
        let g = cpu::signed_distance(q, &v, &f);
        if g[0].abs() < 1e-3 {
            continue; // ψ jumps in sign across the surface
        }
        if g[0] > 0.0 {
            let mut d: Vec<f64> = q.iter().flat_map(|&x| [x as f64, 1.0 - x as f64]).collect();
            d.sort_by(f64::total_cmp);
            if d[1] - d[0] < 0.01 {
                continue; // near the medial axis: two faces equally close
            }
        }
        let h = 1e-4f32;
        for k in 0..3 {
            let (mut a, mut b) = (q, q);
            a[k] += h;
            b[k] -= h;
            // Divide by the step actually taken in f32.
            let fd = (cpu::signed_distance(a, &v, &f)[0] - cpu::signed_distance(b, &v, &f)[0])
                / (a[k] as f64 - b[k] as f64);
            assert!(
                (fd - g[1 + k]).abs() < 1e-3,
                "∂ψ/∂x{k} at {q:?}: central difference {fd} vs {}",
                g[1 + k]
            );
            checked += 1;
        }
    }
    assert!(checked >= 300, "only {checked} gradient components checked");
}

#[test]
fn gpu_matches_twin_on_the_synthetic_hand() {
    let hand = hopgpu::hand::synthetic_hand(hopgpu::hand::Side::Right);
    let faces = hand.closed_faces();
    let mut rng = Rng::new(191);
    for &n in &[1usize, 7, 33, 257] {
        let pts: Vec<f32> = (0..n)
            .flat_map(|_| {
                [
                    -0.1 + rng.uniform() * 0.1,
                    rng.uniform() * 0.03,
                    rng.uniform() * 0.05,
                ]
            })
            .collect();
        let (tp, tv, tf) = (
            upload("pts", &[n, 3], &pts),
            upload("verts", &[778, 3], &hand.v_template),
            upload(
                "faces",
                &[faces.len(), 3],
                &sdf::face_words(&faces, 778).unwrap(),
            ),
        );
        let out = poisoned("sdf", &[n, 4]);
        let got = run_one(&out, |p, o| {
            let (a, b, c) = (p.external(&tp), p.external(&tv), p.external(&tf));
            sdf::signed_distance(p, a, b, c, o)
        });
        let (mut g, mut w) = (Vec::new(), Vec::new());
        for i in 0..n {
            let t = cpu::signed_distance(
                [pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]],
                &hand.v_template,
                &faces,
            );
            if t[0].abs() > 1e-3 {
                g.extend_from_slice(&got[4 * i..4 * i + 4]);
                w.extend(t.iter().map(|&x| x as f32));
            }
        }
        assert_close(&format!("sdf n={n}"), &g, &w, 1e-4);
    }
    assert!(sdf::face_words(&[[0, 1, 900]], 778)
        .unwrap_err()
        .to_string()
        .contains("900"));
}

#[test]
fn penetration_terms_match_twin() {
    let mut rng = Rng::new(192);
    for &n in &[1usize, 7, 33, 257] {
        let rows: Vec<[f64; 4]> = (0..n)
            .map(|_| {
                [
                    rng.uniform() as f64 * 0.01,
                    rng.uniform() as f64,
                    rng.uniform() as f64,
                    rng.uniform() as f64,
                ]
            })
            .collect();
        let flat: Vec<f32> = rows.iter().flatten().map(|&x| x as f32).collect();
        let t = upload("sd", &[n, 4], &flat);
        let out = poisoned("terms", &[n, 4]);
        let got = run_one(&out, |p, o| {
            let s = p.external(&t);
            sdf::penetration_terms(p, s, o)
        });
        let rows32: Vec<[f64; 4]> = flat
            .chunks_exact(4)
            .map(|r| [r[0] as f64, r[1] as f64, r[2] as f64, r[3] as f64])
            .collect();
        let (loss, grad) = cpu::penetration(&rows32);
        let got_loss: f64 = got.chunks_exact(4).map(|r| r[0] as f64).sum();
        assert!(
            (got_loss - loss).abs() <= 1e-6 * loss.abs().max(1e-6),
            "loss {got_loss} vs {loss}"
        );
        let g: Vec<f32> = got
            .chunks_exact(4)
            .flat_map(|r| [r[1], r[2], r[3]])
            .collect();
        let w: Vec<f32> = grad.iter().flatten().map(|&x| x as f32).collect();
        assert_close("penetration gradient", &g, &w, 1e-6);
    }
}

#[test]
fn penetration_depth_and_volume_of_overlapping_cubes() {
    use hopgpu::render::penetration::{self as pen, MeshRef};
    let (v, f) = cube();
    let obj: Vec<f32> = v.iter().map(|x| x * 0.1).collect(); // a 10 cm cube
    let hand: Vec<f32> = obj
        .chunks_exact(3)
        .flat_map(|p| [p[0] + 0.05, p[1], p[2]])
        .collect(); // shifted by half
    let (o, h) = (
        MeshRef {
            vertices: &obj,
            faces: &f,
        },
        MeshRef {
            vertices: &hand,
            faces: &f,
        },
    );
    // The overlap is 5 × 10 × 10 cm = 500 cm³, exactly 4000 voxel centres of 5 mm.
    let cpu_vol = pen::cpu::volume_cm3(h, o);
    assert!((cpu_vol - 500.0).abs() < 1e-9, "cpu volume {cpu_vol}");
    assert!((pen::volume_cm3(gpu(), h, o).unwrap() - 500.0).abs() < 1e-9);
    // Hand "vertices": one 2 cm deep inside the object, one outside.
    let pts = [0.05, 0.05, 0.02, 0.3, 0.3, 0.3];
    assert!((pen::cpu::max_depth(&pts, o) - 0.02).abs() < 1e-7);
    assert!((pen::max_depth(gpu(), &pts, o).unwrap() - 0.02).abs() < 1e-6);
    assert_eq!(pen::max_depth(gpu(), &[0.3, 0.3, 0.3], o).unwrap(), 0.0);
}

#[test]
fn metrics_measure_penetration_from_posed_meshes() {
    use hopgpu::metrics::aggregate::{keys, SequenceMetrics};
    use hopgpu::metrics::penetration::add_penetration_from_meshes;
    let (v, f) = cube();
    let obj: Vec<f32> = v.iter().map(|x| x * 0.1).collect();
    // Frame 0: the "hand" cube overlaps the object by half (its corners 5 cm deep in x);
    // frame 1: apart; frame 2: invalid (not measured).
    let shifted = |dx: f32| -> Vec<f32> {
        obj.chunks_exact(3)
            .flat_map(|p| [p[0] + dx, p[1], p[2]])
            .collect()
    };
    let hands = vec![shifted(0.05), shifted(0.3), shifted(0.0)];
    let objects = vec![obj.clone(), obj.clone(), obj.clone()];
    let mut m = SequenceMetrics {
        name: "cubes".into(),
        num_frames: 3,
        ..Default::default()
    };
    add_penetration_from_meshes(
        gpu(),
        &mut m,
        &f,
        &f,
        &hands,
        &objects,
        &[true, true, false],
    )
    .unwrap();
    let depth = &m.series[keys::PEN_DEPTH];
    let volume = &m.series[keys::PEN_VOLUME];
    // Against the CPU twins of the two measures (mm and cm³ in the series).
    use hopgpu::render::penetration::{cpu as pen, MeshRef};
    let (o, h) = (
        MeshRef {
            vertices: &obj,
            faces: &f,
        },
        MeshRef {
            vertices: &hands[0],
            faces: &f,
        },
    );
    let want_depth = 1e3 * pen::max_depth(&hands[0], o);
    assert!(
        (depth[0] - want_depth).abs() < 1e-3,
        "depth {} mm vs {want_depth}",
        depth[0]
    );
    assert!(
        (volume[0] - pen::volume_cm3(h, o)).abs() < 1e-6,
        "volume {} cm³",
        volume[0]
    );
    assert!((volume[0] - 500.0).abs() < 1e-6, "volume {} cm³", volume[0]);
    assert_eq!((depth[1], volume[1]), (0.0, 0.0));
    assert!(depth[2].is_nan() && volume[2].is_nan());
    // Mismatched lengths are errors.
    assert!(
        add_penetration_from_meshes(gpu(), &mut m, &f, &f, &hands[..2], &objects, &[true; 3])
            .is_err()
    );
}

#[test]
fn more_than_65535_faces_are_all_visited() {
    // llvmpipe ends loops after 65535 iterations without an error: 70000 tiny faces far away,
    // then the unit cube's faces, must still put a point inside the cube.
    let (cv, cf) = cube();
    let mut verts: Vec<f32> = vec![10.0, 10.0, 10.0, 10.001, 10.0, 10.0, 10.0, 10.001, 10.0];
    let base = 3u32;
    verts.extend(cv.iter());
    let mut faces = vec![[0u32, 1, 2]; 70_000];
    faces.extend(cf.iter().map(|f| f.map(|v| v + base)));
    let q = [0.5f32, 0.4, 0.3];
    let want = cpu::signed_distance(q, &verts, &faces);
    assert!(want[0] > 0.29, "twin: {want:?}");
    let t = [
        upload("q", &[1, 3], &q),
        upload("v", &[verts.len() / 3, 3], &verts),
        upload(
            "f",
            &[faces.len(), 3],
            &sdf::face_words(&faces, verts.len() / 3).unwrap(),
        ),
    ];
    let out = poisoned("out", &[1, 4]);
    let mut plan = hopgpu::PlanBuilder::new(gpu());
    let v: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
    let o = plan.external(&out);
    sdf::signed_distance(&mut plan, v[0], v[1], v[2], o).unwrap();
    plan.build().unwrap().run(gpu()).unwrap();
    let got = gpu().download(&out).unwrap();
    let want32: Vec<f32> = want.iter().map(|&x| x as f32).collect();
    assert_close("signed distance past 65535 faces", &got, &want32, 1e-4);
    // Past what one invocation can visit on a CPU adapter: an error naming the mesh, not a
    // silently wrong distance.
    if gpu().adapter_info().device_type == wgpu::DeviceType::Cpu {
        let many = vec![[0u32, 1, 2]; sdf::CPU_MAX_FACES + 1];
        let tf = upload(
            "big mesh",
            &[many.len(), 3],
            &sdf::face_words(&many, 3).unwrap(),
        );
        let mut plan = hopgpu::PlanBuilder::new(gpu());
        let (a, b, c, o) = (
            plan.external(&t[0]),
            plan.external(&t[1]),
            plan.external(&tf),
            plan.external(&out),
        );
        let e = sdf::signed_distance(&mut plan, a, b, c, o)
            .unwrap_err()
            .to_string();
        assert!(e.contains("big mesh") && e.contains("262141"), "{e}");
    }
}
