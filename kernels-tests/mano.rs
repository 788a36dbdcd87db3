use crate::common::*;
use hopgpu::kernels::mano::{self as k, cpu, ManoTopology};
use hopgpu::kernels::rotations::cpu as rc;

const PARENTS: [u32; 16] = [0, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14];

fn topo(verts: usize) -> ManoTopology {
    let order = [
        0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20,
    ];
    let tips = [0, 1, 2, 3, 4].map(|i| ((i * 7 + 3) % verts) as u32);
    ManoTopology {
        parents: PARENTS,
        verts,
        order,
        tips,
    }
}

fn random_rotations(rng: &mut Rng, batch: usize) -> Vec<f64> {
    (0..batch * 16)
        .flat_map(|_| {
            rc::axis_angle_to_matrix([
                rng.uniform() as f64 * 2.0,
                rng.uniform() as f64 * 2.0,
                rng.uniform() as f64 * 2.0,
            ])
        })
        .collect()
}

#[test]
fn chain_skin_joints_keypoints_match_twins() {
    let mut rng = Rng::new(110);
    for &(batch, verts) in &[(1usize, 5usize), (7, 33), (3, 257)] {
        let t = topo(verts);
        let rot64 = random_rotations(&mut rng, batch);
        let joints: Vec<f32> = rng.vec(batch * 48, 0.1);
        let v_posed = rng.vec(batch * verts * 3, 0.1);
        // Sparse like real skinning weights: about a third of the joints, at least one.
        let weights = sparse_weights(&mut rng, verts, 0.3);
        let transl = rng.vec(batch * 3, 0.5);
        let rot: Vec<f32> = rot64.iter().map(|&x| x as f32).collect();
        let (tr, tj, tv, tw, tt) = (
            upload("rot", &[batch, 16, 9], &rot),
            upload("joints", &[batch, 16, 3], &joints),
            upload("v_posed", &[batch, verts, 3], &v_posed),
            upload("w", &[verts, 33], &k::pack_skin_weights(&weights)),
            upload("transl", &[batch, 3], &transl),
        );
        let (oa, op, ov, oj, ok, of) = (
            poisoned("A", &[batch, 16, 12]),
            poisoned("posed", &[batch, 16, 3]),
            poisoned("verts", &[batch, verts, 3]),
            poisoned("joints_t", &[batch, 16, 3]),
            poisoned("kp", &[batch, 21, 3]),
            poisoned("feats", &[batch, 135]),
        );
        let g = gpu();
        let mut plan = hopgpu::PlanBuilder::new(g);
        let v: Vec<_> = [&tr, &tj, &tv, &tw, &tt, &oa, &op, &ov, &oj, &ok, &of]
            .iter()
            .map(|x| plan.external(x))
            .collect();
        k::pose_features(&mut plan, &t, batch, v[0], v[10]).unwrap();
        k::kinematic_chain(&mut plan, &t, batch, v[0], v[1], v[5], v[6]).unwrap();
        k::skin(&mut plan, &t, batch, v[5], v[2], v[3], v[4], v[7]).unwrap();
        k::finish_joints(&mut plan, &t, batch, v[6], v[4], v[8]).unwrap();
        k::keypoints(&mut plan, &t, batch, v[8], v[7], v[9]).unwrap();
        plan.build().unwrap().run(g).unwrap();
        let (mut wa, mut wp, mut wv, mut wj, mut wk, mut wf) =
            (vec![], vec![], vec![], vec![], vec![], vec![]);
        let f = |s: &[f32]| s.iter().map(|&x| x as f64).collect::<Vec<f64>>();
        for b in 0..batch {
            let r = &rot64[b * 144..(b + 1) * 144];
            wf.extend(cpu::pose_features(r));
            let (a, p) = cpu::kinematic_chain(&t, r, &f(&joints[b * 48..(b + 1) * 48]));
            let tb = [
                transl[b * 3] as f64,
                transl[b * 3 + 1] as f64,
                transl[b * 3 + 2] as f64,
            ];
            let verts_b = cpu::skin(
                &a,
                &f(&v_posed[b * verts * 3..(b + 1) * verts * 3]),
                &f(&weights),
                tb,
            );
            let jt: Vec<f64> = p.iter().enumerate().map(|(i, x)| x + tb[i % 3]).collect();
            wk.extend(cpu::keypoints(&t, &jt, &verts_b));
            wa.extend(a);
            wp.extend(p);
            wv.extend(verts_b);
            wj.extend(jt);
        }
        let f32s = |v: Vec<f64>| v.into_iter().map(|x| x as f32).collect::<Vec<f32>>();
        assert_close("pose features", &g.download(&of).unwrap(), &f32s(wf), 1e-6);
        assert_close("transforms", &g.download(&oa).unwrap(), &f32s(wa), 1e-5);
        assert_close("posed joints", &g.download(&op).unwrap(), &f32s(wp), 1e-5);
        assert_close(
            "skinned vertices",
            &g.download(&ov).unwrap(),
            &f32s(wv),
            1e-5,
        );
        assert_close(
            "joints + transl",
            &g.download(&oj).unwrap(),
            &f32s(wj),
            1e-5,
        );
        assert_close("keypoints", &g.download(&ok).unwrap(), &f32s(wk), 1e-5);
    }
}

#[test]
fn identity_pose_leaves_rest_vertices_and_out_of_range_tips_are_errors() {
    // With identity rotations every A_j is the identity: skinning returns v_posed + transl.
    let t = topo(9);
    let ident: Vec<f64> = (0..16)
        .flat_map(|_| [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
        .collect();
    let joints: Vec<f64> = (0..48).map(|i| i as f64 * 0.01).collect();
    let (a, posed) = cpu::kinematic_chain(&t, &ident, &joints);
    let v: Vec<f64> = (0..27).map(|i| (i as f64).sin()).collect();
    let mut w = vec![0.0; 9 * 16];
    for (i, row) in w.chunks_mut(16).enumerate() {
        row[i % 16] = 1.0;
    }
    let out = cpu::skin(&a, &v, &w, [0.1, 0.2, 0.3]);
    for i in 0..27 {
        assert!((out[i] - v[i] - [0.1, 0.2, 0.3][i % 3]).abs() < 1e-12);
    }
    assert!(posed
        .iter()
        .zip(&joints)
        .all(|(p, j)| (p - j).abs() < 1e-12));
    let mut bad = topo(9);
    bad.tips[2] = 9;
    let tj = upload("j", &[1, 16, 3], &[0.0; 48]);
    let tv = upload("v", &[1, 9, 3], &[0.0; 27]);
    let o = poisoned("kp", &[1, 21, 3]);
    let mut plan = hopgpu::PlanBuilder::new(gpu());
    let (j, vv, ov) = (plan.external(&tj), plan.external(&tv), plan.external(&o));
    let e = k::keypoints(&mut plan, &bad, 1, j, vv, ov)
        .unwrap_err()
        .to_string();
    assert!(e.contains("fingertip vertex id 9"), "{e}");
}
