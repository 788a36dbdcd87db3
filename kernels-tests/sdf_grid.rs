use crate::common::*;
use hopgpu::kernels::sdf;
use hopgpu::kernels::sdf_grid::{self, cpu, GridSpec, MAX_NODES};
use hopgpu::PlanBuilder;

/// A grid of random ψ (metres, ±1 cm around a 5 mm offset so that about two thirds penetrate).
fn random_grid(rng: &mut Rng, spec: &GridSpec) -> Vec<f32> {
    (0..spec.nodes())
        .flat_map(|_| [0.005 + rng.uniform() * 0.01, 0.0, 0.0, 0.0])
        .collect()
}

/// Grid coordinates of p (for the distance to the nearest cell face).
fn grid_coords(spec: &GridSpec, p: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|k| (p[k] - spec.origin[k] as f64) / spec.pitch as f64)
}

/// Whether p is within `tol` (grid units) of a cell face, or its ψ̃ within `psi_tol` of the
/// kink of max(ψ̃, 0): there the gradient jumps and f32/f64 may fall on different sides.
fn near_a_kink(spec: &GridSpec, grid: &[f32], p: [f64; 3], tol: f64, psi_tol: f64) -> bool {
    let u = grid_coords(spec, p);
    if u.iter().any(|x| (x - x.round()).abs() < tol) {
        return true;
    }
    matches!(cpu::sample(spec, grid, p), Some((psi, _)) if psi.abs() < psi_tol)
}

#[test]
fn grid_spec_covers_the_grown_box_and_rejects_bad_input() {
    let verts = [0.0f32, 0.0, 0.0, 0.1, 0.05, 0.021, -0.02, 0.01, 0.0];
    let s = GridSpec::around(&verts, 0.01, 0.005).unwrap();
    for k in 0..3 {
        let lo = [-0.02f32, 0.0, 0.0][k] - 0.01;
        let hi = [0.1f32, 0.05, 0.021][k] + 0.01;
        assert!((s.origin[k] - lo).abs() < 1e-7, "{s:?}");
        let last = s.origin[k] + s.pitch * (s.dims[k] - 1) as f32;
        assert!(
            last >= hi - 1e-6 && last < hi + s.pitch,
            "axis {k}: {last} vs {hi} ({s:?})"
        );
    }
    assert_eq!(s.dims, [29, 15, 10]);
    let nodes = s.node_points();
    assert_eq!(nodes.len(), 3 * s.nodes());
    // x fastest: node 1 is one pitch along x, node nx one pitch along y.
    assert!((nodes[3] - nodes[0] - s.pitch).abs() < 1e-7 && nodes[4] == nodes[1]);
    let nx = s.dims[0];
    assert!((nodes[3 * nx + 1] - nodes[1] - s.pitch).abs() < 1e-7 && nodes[3 * nx] == nodes[0]);
    let last = &nodes[nodes.len() - 3..];
    for (k, x) in last.iter().enumerate() {
        assert!((x - (s.origin[k] + s.pitch * (s.dims[k] - 1) as f32)).abs() < 1e-6);
    }
    // A single point with no margin still gets one cell per axis.
    assert_eq!(
        GridSpec::around(&[1.0, 2.0, 3.0], 0.0, 0.1).unwrap().dims,
        [2, 2, 2]
    );
    for (v, m, p, what) in [
        (&[][..], 0.01, 0.005, "values"),
        (&verts[..4], 0.01, 0.005, "values"),
        (&[0.0, f32::NAN, 0.0][..], 0.01, 0.005, "non-finite"),
        (&verts[..], 0.01, 0.0, "pitch"),
        (&verts[..], 0.01, f32::NAN, "pitch"),
        (&verts[..], -0.01, 0.005, "margin"),
        (&verts[..], 0.01, 1e-5, "limit"),
    ] {
        let e = GridSpec::around(v, m, p).unwrap_err().to_string();
        assert!(e.contains(what), "{what}: {e}");
    }
    let bad = GridSpec {
        origin: [0.0; 3],
        pitch: 0.01,
        dims: [1, 5, 5],
    };
    assert!(bad.validate().is_err());
    let huge = GridSpec {
        dims: [MAX_NODES, 2, 2],
        ..bad
    };
    assert!(huge.validate().is_err());
}

#[test]
fn twin_is_exact_at_nodes_and_linear_along_edges() {
    let spec = GridSpec {
        origin: [0.1, -0.2, 0.3],
        pitch: 0.01,
        dims: [3, 4, 2],
    };
    let mut rng = Rng::new(400);
    let grid = random_grid(&mut rng, &spec);
    let node = |i: usize, j: usize, k: usize| {
        [0, 1, 2].map(|a| spec.origin[a] as f64 + 0.01f32 as f64 * [i, j, k][a] as f64)
    };
    for (i, j, k) in [(0, 0, 0), (2, 3, 1), (1, 2, 0), (2, 0, 1)] {
        let (psi, _) = cpu::sample(&spec, &grid, node(i, j, k)).unwrap();
        let want = grid[4 * (i + 3 * (j + 4 * k))] as f64;
        assert!(
            (psi - want).abs() < 1e-12,
            "node {i},{j},{k}: {psi} vs {want}"
        );
    }
    // Midway along an x edge: the mean of its two nodes, gradient their difference / pitch.
    let p = node(0, 1, 1);
    let p = [p[0] + 0.005f32 as f64, p[1], p[2]];
    let (psi, g) = cpu::sample(&spec, &grid, p).unwrap();
    let (a, b) = (grid[4 * (3 + 12)] as f64, grid[4 * (1 + 3 + 12)] as f64);
    assert!((psi - 0.5 * (a + b)).abs() < 1e-6, "{psi}");
    assert!((g[0] - (b - a) / 0.01f32 as f64).abs() < 1e-4, "{g:?}");
    // Outside: none.
    assert!(cpu::sample(&spec, &grid, [0.0, 0.0, 0.0]).is_none());
    assert!(cpu::sample(&spec, &grid, [0.1201, -0.19, 0.305]).is_none());
}

#[test]
fn twin_gradient_matches_central_differences() {
    let spec = GridSpec {
        origin: [-0.02, 0.01, -0.015],
        pitch: 0.007,
        dims: [5, 4, 6],
    };
    let mut rng = Rng::new(401);
    let grid = random_grid(&mut rng, &spec);
    let extent: Vec<f64> = (0..3)
        .map(|k| spec.pitch as f64 * (spec.dims[k] - 1) as f64)
        .collect();
    let mut pts = Vec::new();
    while pts.len() < 3 * 200 {
        let p = [0, 1, 2]
            .map(|k| spec.origin[k] as f64 + extent[k] * (0.5 + 0.5 * rng.uniform() as f64));
        if !near_a_kink(&spec, &grid, p, 1e-3, 1e-5) {
            pts.extend(p);
        }
    }
    let w = 1.7;
    let (_, grad) = cpu::penetration(&spec, &grid, &pts, w);
    let mut fd = vec![0.0; pts.len()];
    let h = 1e-7; // 1.4e-5 grid units, well inside the 1e-3 margin from faces
    for i in 0..pts.len() {
        let (mut a, mut b) = (pts.clone(), pts.clone());
        a[i] += h;
        b[i] -= h;
        fd[i] = (cpu::penetration(&spec, &grid, &a, w).0 - cpu::penetration(&spec, &grid, &b, w).0)
            / (2.0 * h);
    }
    let num: f64 = fd.iter().zip(&grad).map(|(a, b)| (a - b).powi(2)).sum();
    let den: f64 = grad.iter().map(|b| b * b).sum();
    assert!(
        den > 0.0 && (num / den).sqrt() < 1e-6,
        "{}",
        (num / den).sqrt()
    );
    assert!(
        grad.iter().filter(|&&g| g == 0.0).count() > 10,
        "some points must not penetrate"
    );
}

#[test]
fn gpu_matches_twin_at_awkward_sizes() {
    let spec = GridSpec {
        origin: [-0.05, -0.03, 0.02],
        pitch: 0.006,
        dims: [13, 9, 11],
    };
    let mut rng = Rng::new(402);
    let grid = random_grid(&mut rng, &spec);
    let tgrid = upload("grid", &[spec.nodes(), 4], &grid);
    let extent: Vec<f32> = (0..3)
        .map(|k| spec.pitch * (spec.dims[k] - 1) as f32)
        .collect();
    let (stride, slot, w) = (3usize, 1usize, 2.5f32);
    for &b in &[1usize, 3, 7] {
        for &n in &[1usize, 7, 33, 257, 2001] {
            // 10 % beyond the grid on every side, so some points fall outside.
            let mut pts = Vec::with_capacity(3 * b * n);
            while pts.len() < 3 * b * n {
                let p = [0, 1, 2].map(|k| spec.origin[k] + extent[k] * (0.5 + 0.6 * rng.uniform()));
                if !near_a_kink(&spec, &grid, p.map(|x| x as f64), 1e-4, 1e-6) {
                    pts.extend(p);
                }
            }
            let tp = upload("pts", &[b, n, 3], &pts);
            let mut want_g = Vec::new();
            let mut want_l = Vec::new();
            for k in 0..b {
                let mine: Vec<f64> = pts[3 * n * k..3 * n * (k + 1)]
                    .iter()
                    .map(|&x| x as f64)
                    .collect();
                let (loss, grad) = cpu::penetration(&spec, &grid, &mine, w as f64);
                want_g.extend(grad.iter().map(|&x| x as f32));
                want_l.push(loss);
            }
            // 16 lanes per hypothesis on CPUs, 128 on GPUs; 1 (no tree) as the edge case.
            for lanes in [1, 16, 128] {
                let gout = poisoned("grad", &[b, n, 3]);
                let losses = upload("losses", &[b * stride + 2], &vec![7.0; b * stride + 2]);
                let g = gpu();
                let mut plan = PlanBuilder::new(g);
                let (tg, p, go, lo) = (
                    plan.external(&tgrid),
                    plan.external(&tp),
                    plan.external(&gout),
                    plan.external(&losses),
                );
                sdf_grid::penetration_with_lanes(
                    &mut plan, &spec, b, tg, p, w, go, lo, stride, slot, lanes,
                )
                .unwrap();
                plan.build().unwrap().run(g).unwrap();
                let (got_g, got_l) = (g.download(&gout).unwrap(), g.download(&losses).unwrap());
                for (k, loss) in want_l.iter().enumerate() {
                    let got = got_l[k * stride + slot] as f64;
                    assert!(
                        (got - loss).abs() <= 1e-5 * loss.abs().max(1e-6),
                        "B={b} N={n} lanes {lanes} loss {k}: {got} vs {loss}"
                    );
                }
                let what = format!("grid gradient B={b} N={n} lanes {lanes}");
                assert_close(&what, &got_g, &want_g, 1e-5);
                for (i, &l) in got_l.iter().enumerate() {
                    if i % stride != slot || i >= b * stride {
                        assert_eq!(l, 7.0, "losses[{i}] must be left alone");
                    }
                }
            }
        }
    }
}

#[test]
fn grid_of_the_mug_agrees_with_direct_signed_distance() {
    let t = hopgpu::object::Template::procedural(&hopgpu::object::Category::Mug).unwrap();
    let verts: Vec<f32> = t.mesh.vertices.iter().flatten().copied().collect();
    let faces = &t.mesh.faces;
    let pitch = 0.005;
    let spec = GridSpec::around(&verts, 0.01, pitch).unwrap();
    let g = gpu();
    // Build the grid on the GPU with the brute-force kernel.
    let nodes = spec.node_points();
    let (tn, tv, tf) = (
        upload("nodes", &[spec.nodes(), 3], &nodes),
        upload("verts", &[verts.len() / 3, 3], &verts),
        upload(
            "faces",
            &[faces.len(), 3],
            &sdf::face_words(faces, verts.len() / 3).unwrap(),
        ),
    );
    let tgrid = poisoned("grid", &[spec.nodes(), 4]);
    let grid = run_one(&tgrid, |p, o| {
        let (a, b, c) = (p.external(&tn), p.external(&tv), p.external(&tf));
        sdf::signed_distance(p, a, b, c, o)
    });
    // Random points inside the grid, half of them near the mug's surface.
    let mut rng = Rng::new(403);
    let extent: Vec<f32> = (0..3)
        .map(|k| spec.pitch * (spec.dims[k] - 1) as f32)
        .collect();
    let m = 300;
    let pts: Vec<f32> = (0..m)
        .flat_map(|i| {
            if i % 2 == 0 {
                [0, 1, 2].map(|k| spec.origin[k] + extent[k] * (0.5 + 0.5 * rng.uniform()))
            } else {
                let v = (rng.next_u64() % (verts.len() as u64 / 3)) as usize;
                [0, 1, 2].map(|k| verts[3 * v + k] + 0.008 * rng.uniform())
            }
        })
        .collect();
    let (mut max_err, mut sum_err, mut inside) = (0f64, 0f64, 0);
    let mut direct = Vec::new();
    for q in pts.chunks_exact(3) {
        let d = sdf::cpu::signed_distance([q[0], q[1], q[2]], &verts, faces)[0];
        let (s, _) = cpu::sample(&spec, &grid, [0, 1, 2].map(|k| q[k] as f64)).unwrap();
        let e = (s - d).abs();
        max_err = max_err.max(e);
        sum_err += e;
        inside += (d > 0.0) as usize;
        direct.push(d);
    }
    let mean = sum_err / m as f64;
    eprintln!(
        "mug grid: {:?} nodes, max err {max_err}, mean {mean}, inside {inside}",
        spec.dims
    );
    // ψ is 1-Lipschitz, so the interpolant is within the cell diagonal √3·pitch of it anywhere;
    // on average it is far closer.
    let bound = 3f64.sqrt() * pitch as f64;
    assert!(max_err <= bound, "max |ψ̃ − ψ| = {max_err} > {bound}");
    assert!(mean <= 0.1 * pitch as f64, "mean |ψ̃ − ψ| = {mean}");
    assert!(inside >= 20, "only {inside} of {m} points inside the mug");

    // The GPU penetration of these points: the loss is within the same bound of the direct one.
    let tp = upload("pts", &[1, m, 3], &pts);
    let gout = poisoned("grad", &[1, m, 3]);
    let losses = poisoned("loss", &[1]);
    let mut plan = PlanBuilder::new(g);
    let (a, b, c, d) = (
        plan.external(&tgrid),
        plan.external(&tp),
        plan.external(&gout),
        plan.external(&losses),
    );
    sdf_grid::penetration(&mut plan, &spec, 1, a, b, 1.0, c, d, 1, 0).unwrap();
    plan.build().unwrap().run(g).unwrap();
    let got = g.download(&losses).unwrap()[0] as f64;
    let want = direct.iter().map(|d| d.max(0.0)).sum::<f64>() / m as f64;
    assert!(
        (got - want).abs() <= mean.max(1e-4) * 2.0,
        "grid penetration {got} vs direct {want}"
    );
    assert!(g.download(&gout).unwrap().iter().all(|x| x.is_finite()));
}

#[test]
fn bad_inputs_are_errors_naming_the_tensor() {
    let spec = GridSpec {
        origin: [0.0; 3],
        pitch: 0.01,
        dims: [2, 3, 4],
    };
    let g = gpu();
    let tgrid = upload("sdf grid", &[24, 4], &[0.0; 96]);
    let tshort = upload("short grid", &[23, 4], &[0.0; 92]);
    let tp = upload("hand pts", &[2, 5, 3], &[0.0; 30]);
    let tg = upload("grad", &[2, 5, 3], &[0.0; 30]);
    let tl = upload("loss row", &[5], &[0.0; 5]);
    let mut plan = PlanBuilder::new(g);
    let (a, s, p, o, l) = (
        plan.external(&tgrid),
        plan.external(&tshort),
        plan.external(&tp),
        plan.external(&tg),
        plan.external(&tl),
    );
    let e = sdf_grid::penetration(&mut plan, &spec, 2, s, p, 1.0, o, l, 2, 0).unwrap_err();
    assert!(e.to_string().contains("short grid"), "{e}");
    let e = sdf_grid::penetration(&mut plan, &spec, 3, a, p, 1.0, o, l, 1, 0).unwrap_err();
    assert!(e.to_string().contains("hand pts"), "{e}");
    // B = 2, stride 3, slot 2 needs 6 losses.
    let e = sdf_grid::penetration(&mut plan, &spec, 2, a, p, 1.0, o, l, 3, 2).unwrap_err();
    assert!(e.to_string().contains("loss row"), "{e}");
    let e = sdf_grid::penetration(&mut plan, &spec, 2, a, p, 1.0, o, l, 2, 2).unwrap_err();
    assert!(e.to_string().contains("slot"), "{e}");
    let flat = GridSpec {
        dims: [1, 24, 1],
        ..spec
    };
    assert!(sdf_grid::penetration(&mut plan, &flat, 2, a, p, 1.0, o, l, 2, 0).is_err());
    sdf_grid::penetration(&mut plan, &spec, 2, a, p, 1.0, o, l, 2, 1).unwrap();
    assert_eq!(plan.dispatch_count(), 1);
}
