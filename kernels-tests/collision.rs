use crate::common::*;
use hopgpu::kernels::collision::{self, cpu, CollisionGrid, GRID_SIZE};
use hopgpu::PlanBuilder;

/// A closed, outward-oriented, lumpy sphere (an icosahedron subdivided once, 42 vertices, 80
/// faces, radii 4–5 cm), rotated and centred at `centre` — generic enough that no ray from a
/// grid node runs exactly through an edge.
fn lumpy_sphere(rng: &mut Rng, centre: [f32; 3]) -> (Vec<f32>, Vec<[u32; 3]>) {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut v: Vec<[f64; 3]> = vec![
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ];
    let ico: [[usize; 3]; 20] = [
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    let mut mid = std::collections::HashMap::new();
    let mut faces = Vec::new();
    for f in ico {
        let mut m = [0usize; 3];
        for e in 0..3 {
            let (a, b) = (f[e].min(f[(e + 1) % 3]), f[e].max(f[(e + 1) % 3]));
            let half = [0, 1, 2].map(|k| (v[a][k] + v[b][k]) / 2.0);
            m[e] = *mid.entry((a, b)).or_insert_with(|| {
                v.push(half);
                v.len() - 1
            });
        }
        faces.extend([
            [f[0], m[0], m[2]],
            [f[1], m[1], m[0]],
            [f[2], m[2], m[1]],
            [m[0], m[1], m[2]],
        ]);
    }
    // Radii 4–5 cm, then a rotation (two axis angles) and the centre.
    let (ca, sa, cb, sb) = (0.6f64.cos(), 0.6f64.sin(), 1.1f64.cos(), 1.1f64.sin());
    let pts: Vec<[f64; 3]> = v
        .iter()
        .map(|p| {
            let n = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            let r = 0.045 + 0.005 * rng.uniform() as f64;
            let q = p.map(|x| x / n * r);
            let q = [ca * q[0] - sa * q[1], sa * q[0] + ca * q[1], q[2]];
            [q[0], cb * q[1] - sb * q[2], sb * q[1] + cb * q[2]]
        })
        .collect();
    // Orient every face outwards (the mesh is star-shaped about its centre).
    let faces: Vec<[u32; 3]> = faces
        .into_iter()
        .map(|f| {
            let (a, b, c) = (pts[f[0]], pts[f[1]], pts[f[2]]);
            let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
            let nrm = [
                e1[1] * e2[2] - e1[2] * e2[1],
                e1[2] * e2[0] - e1[0] * e2[2],
                e1[0] * e2[1] - e1[1] * e2[0],
            ];
            let out = nrm[0] * (a[0] + b[0] + c[0])
                + nrm[1] * (a[1] + b[1] + c[1])
                + nrm[2] * (a[2] + b[2] + c[2]);
            if out > 0.0 {
                [f[0] as u32, f[1] as u32, f[2] as u32]
            } else {
                [f[0] as u32, f[2] as u32, f[1] as u32]
            }
        })
        .collect();
    let verts = pts
        .iter()
        .flat_map(|p| [0, 1, 2].map(|k| (p[k] + centre[k] as f64) as f32))
        .collect();
    (verts, faces)
}

const CENTRE: [f32; 3] = [0.1, -0.05, 0.4];

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

/// `n` points about `CENTRE`, within `radius` metres of it per axis, shifted by `shift`.
fn cloud(rng: &mut Rng, n: usize, radius: f32, shift: [f32; 3]) -> Vec<f32> {
    (0..n)
        .flat_map(|_| [0, 1, 2].map(|k| CENTRE[k] + shift[k]))
        .zip(rng.vec(3 * n, radius))
        .map(|(c, d)| c + d)
        .collect()
}

#[test]
fn spec_is_ec_fits_cube_and_rejects_bad_input() {
    let verts = [0.0f32, 0.0, 0.0, 0.1, 0.05, 0.02, -0.02, 0.01, 0.0];
    let s = CollisionGrid::new(&verts, 0.2).unwrap();
    assert_eq!(s.size, GRID_SIZE);
    assert_eq!((s.lo, s.hi), ([-0.02, 0.0, 0.0], [0.1, 0.05, 0.02]));
    for k in 0..3 {
        assert!((s.center[k] - [0.04, 0.025, 0.01][k]).abs() < 1e-7, "{s:?}");
    }
    // (1 + 0.2) · ½ · max extent (0.12 m along x).
    assert!((s.half - 0.072).abs() < 1e-7, "{s:?}");
    // Values are computed at cell centres −1 + (i + ½) dx: node 0 half a step above −1, and the
    // last half a step beyond +1.
    let nodes = s.node_points();
    assert_eq!(nodes.len(), 3 * 32 * 32 * 32);
    let dx = 2.0 / 31.0;
    let at = |q: f64, k: usize| (s.center[k] as f64 + s.half as f64 * q) as f32;
    assert_eq!(nodes[0], at(-1.0 + 0.5 * dx, 0));
    assert_eq!(nodes[3], at(-1.0 + 1.5 * dx, 0));
    assert_eq!(nodes[3 * 32 + 1], at(-1.0 + 1.5 * dx, 1));
    assert_eq!(nodes[nodes.len() - 1], at(-1.0 + 31.5 * dx, 2));
    for (v, sf, what) in [
        (&[][..], 0.2, "values"),
        (&verts[..4], 0.2, "values"),
        (&[0.0, f32::NAN, 0.0][..], 0.2, "non-finite"),
        (&verts[..], -0.1, "scale factor"),
        (&verts[..], f32::INFINITY, "scale factor"),
        (&[1.0, 2.0, 3.0, 1.0, 2.0, 3.0][..], 0.2, "half-side"),
    ] {
        let e = CollisionGrid::new(v, sf).unwrap_err().to_string();
        assert!(e.contains(what), "{what}: {e}");
    }
    assert!(CollisionGrid::with_size(&verts, 0.2, 1).is_err());
    assert!(CollisionGrid::with_size(&verts, 0.2, 129).is_err());
}

#[test]
fn twin_samples_like_grid_sample_with_align_corners_and_zero_padding() {
    let verts = [0.0f32, 0.0, 0.0, 0.3, 0.2, 0.1];
    let spec = CollisionGrid::with_size(&verts, 0.0, 4).unwrap();
    let mut rng = Rng::new(500);
    let grid: Vec<f32> = (0..64).map(|_| 0.5 + 0.5 * rng.uniform()).collect();
    let (c, h) = (spec.center.map(|x| x as f64), spec.half as f64);
    // Index coordinates x → metres: u = 2x / (G − 1) − 1, p = c + h u.
    let p = |x: [f64; 3]| [0, 1, 2].map(|k| c[k] + h * (2.0 * x[k] / 3.0 - 1.0));
    let g = |i: usize, j: usize, k: usize| grid[i + 4 * (j + 4 * k)] as f64;
    // Value i sits at index i (u = −1 + i dx), not at the cell centre it was computed at.
    for (i, j, k) in [(0, 0, 0), (3, 3, 3), (1, 2, 3), (2, 0, 1)] {
        let (phi, _) = cpu::sample(&spec, &grid, p([i as f64, j as f64, k as f64]));
        assert!((phi - g(i, j, k)).abs() < 1e-9, "{i},{j},{k}: {phi}");
    }
    // Half a cell beyond the last value (x = 3.5) the zero padding halves it, and the
    // gradient along x is (0 − v) per index unit, times (G − 1) / (2h) per metre.
    let (phi, d) = cpu::sample(&spec, &grid, p([3.5, 1.0, 2.0]));
    assert!((phi - 0.5 * g(3, 1, 2)).abs() < 1e-9, "{phi}");
    assert!((d[0] + g(3, 1, 2) * 1.5 / h).abs() < 1e-6, "{d:?}");
    // Half a cell before the first: half of value 0, slope +v.
    let (phi, d) = cpu::sample(&spec, &grid, p([1.0, -0.5, 0.0]));
    assert!((phi - 0.5 * g(1, 0, 0)).abs() < 1e-9, "{phi}");
    assert!((d[1] - g(1, 0, 0) * 1.5 / h).abs() < 1e-6, "{d:?}");
    // A whole cell out, or NaN: nothing.
    for x in [[4.2, 1.0, 1.0], [1.0, -1.7, 1.0], [f64::NAN, 1.0, 1.0]] {
        assert_eq!(cpu::sample(&spec, &grid, p(x)), (0.0, [0.0; 3]), "{x:?}");
    }
    // ρ(1) = ½, ρ'(1) = 2 / 4.
    assert_eq!(cpu::robust(1.0), (0.5, 0.5));
}

#[test]
fn winding_number_grid_equals_ec_fits_ray_parity_grid_on_a_closed_mesh() {
    let mut rng = Rng::new(501);
    let (v, f) = lumpy_sphere(&mut rng, CENTRE);
    for sf in [0.2, 0.01] {
        let spec = CollisionGrid::new(&v, sf).unwrap();
        let ours = cpu::build(&spec, &v, &f);
        let theirs = cpu::build_ray_parity(&spec, &v, &f);
        let inside = ours.iter().filter(|&&x| x > 0.0).count();
        assert!(inside > 1000, "{inside} nodes inside");
        let differ = ours
            .iter()
            .zip(&theirs)
            .filter(|(a, b)| (*a > &0.0) != (*b > &0.0))
            .count();
        assert_eq!(
            differ, 0,
            "scale factor {sf}: inside tests differ at {differ} nodes"
        );
        let worst = ours
            .iter()
            .zip(&theirs)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        // Metres / h against normalised units from f32 node points: rounding only.
        assert!(
            worst < 1e-6,
            "scale factor {sf}: distances differ by {worst}"
        );
    }
}

#[test]
fn grid_build_matches_twin_in_one_submit() {
    let mut rng = Rng::new(502);
    let (v, f) = lumpy_sphere(&mut rng, CENTRE);
    // A device of its own: the submit counter is per device and other tests run meanwhile.
    let own = hopgpu::Gpu::new().unwrap();
    let g = &own;
    for sf in [0.2, 0.01] {
        let spec = CollisionGrid::new(&v, sf).unwrap();
        let before = g.submit_count();
        let grid = collision::build(g, &spec, &v, &f, "sphere").unwrap();
        assert_eq!(g.submit_count() - before, 1, "one submit");
        let got = g.download(&grid).unwrap();
        let want: Vec<f32> = cpu::build(&spec, &v, &f)
            .iter()
            .map(|&x| x as f32)
            .collect();
        assert_close(&format!("collision grid sf {sf}"), &got, &want, 1e-5);
        assert!(got.iter().all(|&x| x >= 0.0));
    }
    // The spec must come from these vertices.
    let spec = CollisionGrid::new(&v, 0.2).unwrap();
    let moved: Vec<f32> = v.iter().map(|x| x + 0.01).collect();
    let e = collision::build(g, &spec, &moved, &f, "moved").unwrap_err();
    assert!(e.to_string().contains("not the spec"), "{e}");
    let e = collision::build(g, &spec, &v, &[[0, 1, 999]], "bad").unwrap_err();
    assert!(e.to_string().contains("999"), "{e}");
}

/// The three hypotheses of the batch tests: points mostly inside M, points around M (boxes
/// overlap, many outside M, some outside the cube), and the same cloud 0.5 m away (no overlap).
fn three_hypotheses(rng: &mut Rng, n: usize) -> Vec<f32> {
    let mut p = cloud(rng, n, 0.03, [0.0; 3]);
    p.extend(cloud(rng, n, 0.08, [0.01, 0.0, -0.01]));
    p.extend(cloud(rng, n, 0.03, [0.5, 0.0, 0.0]));
    p
}

#[test]
fn loss_and_gradient_match_twin_inside_outside_and_without_overlap() {
    let mut rng = Rng::new(503);
    let (v, f) = lumpy_sphere(&mut rng, CENTRE);
    let g = gpu();
    let spec = CollisionGrid::new(&v, 0.2).unwrap();
    let grid_t = collision::build(g, &spec, &v, &f, "sphere").unwrap();
    let grid = g.download(&grid_t).unwrap();
    let (b, stride, slot, weight) = (3, 4, 2, 0.7f32);
    for &n in &[1, 7, 33, 257, 3106] {
        let pts = three_hypotheses(&mut rng, n);
        let tp = upload("points", &[b, n, 3], &pts);
        let sentinel = 7.25f32;
        let mut want_losses = vec![sentinel; b * stride];
        let mut want_grad = Vec::new();
        for k in 0..b {
            let (l, gr) = cpu::collision(
                &spec,
                &grid,
                &f64s(&pts[3 * n * k..3 * n * (k + 1)]),
                weight as f64,
            );
            want_losses[k * stride + slot] = l as f32;
            want_grad.extend(gr.iter().map(|&x| x as f32));
        }
        // The cases are what they claim: a positive loss inside, and exactly 0 without overlap.
        assert!(want_losses[slot] > 0.0, "N={n}: {want_losses:?}");
        assert_eq!(want_losses[2 * stride + slot], 0.0);
        for lanes in [1, 16, 128] {
            let grad = poisoned("grad", &[b, n, 3]);
            let losses = upload("losses", &[b, stride], &vec![sentinel; b * stride]);
            let mut plan = PlanBuilder::new(g);
            let (gv, pv, go, lv) = (
                plan.external(&grid_t),
                plan.external(&tp),
                plan.external(&grad),
                plan.external(&losses),
            );
            collision::collision_with_lanes(
                &mut plan, &spec, b, gv, pv, weight, go, lv, stride, slot, lanes,
            )
            .unwrap();
            plan.build().unwrap().run(g).unwrap();
            let (got_g, got_l) = (g.download(&grad).unwrap(), g.download(&losses).unwrap());
            let what = format!("collision N={n} lanes {lanes}");
            for k in 0..2 {
                let row = |v: &[f32]| v[3 * n * k..3 * n * (k + 1)].to_vec();
                assert_close(
                    &format!("{what} hypothesis {k} gradient"),
                    &row(&got_g),
                    &row(&want_grad),
                    1e-4,
                );
                let (a, w) = (got_l[k * stride + slot], want_losses[k * stride + slot]);
                assert!(
                    (a as f64 - w as f64).abs() <= 1e-4 * (w as f64).abs() + 1e-12,
                    "{what} hypothesis {k} loss {a} vs {w}"
                );
            }
            // No overlap: exactly zero, bit for bit (no NaN either).
            assert_eq!(got_l[2 * stride + slot], 0.0, "{what}");
            assert!(
                got_g[6 * n..].iter().all(|&x| x == 0.0),
                "{what}: gradient without overlap"
            );
            // The rest of the loss rows is untouched.
            for (i, x) in got_l.iter().enumerate() {
                if i % stride != slot {
                    assert_eq!(*x, sentinel, "{what}: loss entry {i}");
                }
            }
        }
    }
}

#[test]
fn stage_three_cube_and_non_finite_points() {
    // scale factor 0.01: the last grid values lie just beyond M's box, and points beyond the
    // cube hit the zero padding; a NaN point samples nothing and stays out of the box.
    let mut rng = Rng::new(504);
    let (v, f) = lumpy_sphere(&mut rng, CENTRE);
    let g = gpu();
    let spec = CollisionGrid::new(&v, 0.01).unwrap();
    let grid_t = collision::build(g, &spec, &v, &f, "sphere").unwrap();
    let grid = g.download(&grid_t).unwrap();
    let n = 65;
    let mut pts = cloud(&mut rng, n, 0.06, [0.0; 3]);
    pts[3 * 5] = f32::NAN;
    pts[3 * 9 + 1] = f32::INFINITY;
    let tp = upload("points", &[1, n, 3], &pts);
    let grad = poisoned("grad", &[1, n, 3]);
    let losses = poisoned("losses", &[1]);
    let mut plan = PlanBuilder::new(g);
    let (gv, pv, go, lv) = (
        plan.external(&grid_t),
        plan.external(&tp),
        plan.external(&grad),
        plan.external(&losses),
    );
    collision::collision(&mut plan, &spec, 1, gv, pv, 1.0, go, lv, 1, 0).unwrap();
    plan.build().unwrap().run(g).unwrap();
    let (l, gr) = cpu::collision(&spec, &grid, &f64s(&pts), 1.0);
    assert!(l > 0.0);
    let want: Vec<f32> = gr.iter().map(|&x| x as f32).collect();
    assert_close("stage 3 gradient", &g.download(&grad).unwrap(), &want, 1e-4);
    let got = g.download(&losses).unwrap()[0] as f64;
    assert!((got - l).abs() <= 1e-4 * l, "{got} vs {l}");
}

#[test]
fn boxes_that_only_touch_overlap_and_boxes_a_hair_apart_do_not() {
    let mut rng = Rng::new(505);
    let (v, _) = lumpy_sphere(&mut rng, CENTRE);
    let spec = CollisionGrid::new(&v, 0.2).unwrap();
    let x = spec.hi[0] as f64;
    let mut pts = vec![x, CENTRE[1] as f64, CENTRE[2] as f64, x + 0.1, 0.0, 0.4];
    assert!(cpu::boxes_overlap(&spec, &pts));
    pts[0] = x + 1e-9;
    assert!(!cpu::boxes_overlap(&spec, &pts));
    assert!(!cpu::boxes_overlap(&spec, &[f64::NAN; 3]));
}

#[test]
fn twin_gradient_matches_central_differences() {
    let mut rng = Rng::new(506);
    let (v, _) = lumpy_sphere(&mut rng, CENTRE);
    let spec = CollisionGrid::new(&v, 0.2).unwrap();
    // A rough grid (values 0–1.5, a third of them 0) so that ρ is far from linear.
    let grid: Vec<f32> = (0..spec.nodes())
        .map(|_| (rng.uniform() * 1.5).max(0.0))
        .collect();
    let weight = 0.3;
    let per_metre = (spec.size - 1) as f64 / (2.0 * spec.half as f64);
    let mut checked = 0;
    for trial in 0..20 {
        let n = 1 + trial % 7;
        // Some points outside the cube, in the padding half-cell or beyond.
        let pts = f64s(&cloud(&mut rng, n, 0.09, [0.0; 3]));
        let loss = |p: &[f64]| cpu::collision(&spec, &grid, p, weight).0;
        let (_, grad) = cpu::collision(&spec, &grid, &pts, weight);
        let h = 1e-7;
        for i in 0..pts.len() {
            // Away from cell faces, where the trilinear gradient jumps.
            let x = (pts[i] - spec.center[i % 3] as f64) * per_metre + 15.5;
            if (x - x.round()).abs() < 1e-3 {
                continue;
            }
            let (mut a, mut b) = (pts.clone(), pts.clone());
            a[i] += h;
            b[i] -= h;
            let fd = (loss(&a) - loss(&b)) / (2.0 * h);
            assert!(
                (fd - grad[i]).abs() <= 1e-5 * (1.0 + fd.abs()),
                "trial {trial} coordinate {i}: central difference {fd} vs twin {}",
                grad[i]
            );
            checked += 1;
        }
    }
    assert!(checked > 100, "{checked}");
}

#[test]
fn bad_shapes_are_errors_naming_the_tensor() {
    let g = gpu();
    let verts = [0.0f32, 0.0, 0.0, 0.1, 0.1, 0.1];
    let spec = CollisionGrid::new(&verts, 0.2).unwrap();
    let grid = upload("phi", &[spec.nodes()], &vec![0.0; spec.nodes()]);
    let short = upload("short_phi", &[100], &[0.0; 100]);
    let pts = upload("pts", &[2, 5, 3], &[0.0; 30]);
    let ragged = upload("ragged", &[31], &[0.0; 31]);
    let losses = upload("losses", &[2, 3], &[0.0; 6]);
    let mut plan = PlanBuilder::new(g);
    let (gv, sv, pv, rv, lv) = (
        plan.external(&grid),
        plan.external(&short),
        plan.external(&pts),
        plan.external(&ragged),
        plan.external(&losses),
    );
    let go = plan.temp("grad", &[2, 5, 3]).unwrap();
    let e = collision::collision(&mut plan, &spec, 2, sv, pv, 1.0, go, lv, 3, 0).unwrap_err();
    assert!(e.to_string().contains("short_phi"), "{e}");
    let e = collision::collision(&mut plan, &spec, 2, gv, rv, 1.0, go, lv, 3, 0).unwrap_err();
    assert!(e.to_string().contains("ragged"), "{e}");
    let e = collision::collision(&mut plan, &spec, 2, gv, pv, 1.0, go, lv, 4, 3).unwrap_err();
    assert!(e.to_string().contains("losses"), "{e}");
    assert!(collision::collision(&mut plan, &spec, 2, gv, pv, 1.0, go, lv, 3, 3).is_err());
    assert!(collision::collision(&mut plan, &spec, 0, gv, pv, 1.0, go, lv, 3, 0).is_err());
    assert!(collision::collision(&mut plan, &spec, 2, gv, pv, f32::NAN, go, lv, 3, 0).is_err());
    for lanes in [0, 3, 512] {
        let e =
            collision::collision_with_lanes(&mut plan, &spec, 2, gv, pv, 1.0, go, lv, 3, 0, lanes);
        assert!(e.is_err(), "{lanes} lanes");
    }
    let bad = CollisionGrid { half: 0.0, ..spec };
    assert!(collision::collision(&mut plan, &bad, 2, gv, pv, 1.0, go, lv, 3, 0).is_err());
    assert_eq!(plan.dispatch_count(), 0);
    // And the one that fits.
    collision::collision(&mut plan, &spec, 2, gv, pv, 1.0, go, lv, 3, 0).unwrap();
    assert_eq!(plan.dispatch_count(), 1);
}

#[test]
fn loss_matches_twin_on_a_random_grid_with_nonzero_borders() {
    // A built grid is 0 on its border (nodes there lie outside M), so zero padding and the
    // half-cell shift only show on a grid that is not: random values everywhere, points over
    // the whole cube and half a cell beyond it, for both the sampled value and its gradient.
    let mut rng = Rng::new(507);
    let (v, _) = lumpy_sphere(&mut rng, CENTRE);
    let spec = CollisionGrid::new(&v, 0.2).unwrap();
    let grid: Vec<f32> = (0..spec.nodes()).map(|_| rng.uniform().abs()).collect();
    let (b, n) = (2, 513);
    let reach = spec.half * (1.0 + 1.5 / 31.0);
    let pts: Vec<f32> = (0..b * n)
        .flat_map(|_| [0, 1, 2].map(|k| spec.center[k] + rng.uniform() * reach))
        .collect();
    let (tg, tp) = (
        upload("phi", &[spec.nodes()], &grid),
        upload("points", &[b, n, 3], &pts),
    );
    let grad = poisoned("grad", &[b, n, 3]);
    let losses = poisoned("losses", &[b]);
    let g = gpu();
    let mut plan = PlanBuilder::new(g);
    let (gv, pv, go, lv) = (
        plan.external(&tg),
        plan.external(&tp),
        plan.external(&grad),
        plan.external(&losses),
    );
    collision::collision(&mut plan, &spec, b, gv, pv, 1.0, go, lv, 1, 0).unwrap();
    plan.build().unwrap().run(g).unwrap();
    let (got_g, got_l) = (g.download(&grad).unwrap(), g.download(&losses).unwrap());
    let mut want_g = Vec::new();
    for k in 0..b {
        let (l, gr) = cpu::collision(&spec, &grid, &f64s(&pts[3 * n * k..3 * n * (k + 1)]), 1.0);
        assert!(
            (got_l[k] as f64 - l).abs() <= 1e-4 * l,
            "hypothesis {k}: loss {} vs {l}",
            got_l[k]
        );
        want_g.extend(gr.iter().map(|&x| x as f32));
    }
    assert_close("collision gradient, random grid", &got_g, &want_g, 1e-4);
}
