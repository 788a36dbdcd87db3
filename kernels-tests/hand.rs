//! The hand layer end to end: the synthetic default through the GPU forward, its dense hand,
//! finger independence on the GPU, and precise errors for bad model files and inputs.

use crate::common::*;
use hopgpu::hand::dense::{DenseHand, NUM_DENSE_VERTS};
use hopgpu::hand::model::{fix_left_shapedirs, FINGERTIP_VERTS, NUM_VERTS};
use hopgpu::hand::synthetic::{flexion_axes, wrist_seal_faces};
use hopgpu::hand::{
    forward_cpu, model_or_synthetic, synthetic_hand, HandPose, ManoInputs, ManoLayer, ManoModel,
    Side,
};
use hopgpu::nn::WeightStore;
use hopgpu::PlanBuilder;

/// Runs the GPU forward for `batch` hands; returns (vertices, joints, keypoints).
fn gpu_forward(
    model: &ManoModel,
    pose: HandPose,
    flat: bool,
    betas: &[f32],
    go: &[f32],
    hp: &[f32],
    tr: &[f32],
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let g = gpu();
    let batch = betas.len() / 10;
    let layer = ManoLayer::new(g, model).unwrap();
    let t = [
        upload("betas", &[batch, 10], betas),
        upload("global_orient", &[batch, go.len() / batch], go),
        upload("hand_pose", &[batch, hp.len() / batch], hp),
        upload("transl", &[batch, 3], tr),
    ];
    let mut plan = PlanBuilder::new(g);
    let v: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
    let out = layer
        .forward(
            &mut plan,
            pose,
            flat,
            batch,
            &ManoInputs {
                betas: v[0],
                global_orient: v[1],
                hand_pose: v[2],
                transl: v[3],
            },
        )
        .unwrap();
    for x in [out.vertices, out.joints, out.keypoints] {
        plan.keep(x);
    }
    let plan = plan.build().unwrap();
    plan.run(g).unwrap();
    let get = |x| g.download(plan.output(x).unwrap()).unwrap();
    (get(out.vertices), get(out.joints), get(out.keypoints))
}

#[test]
fn synthetic_default_gpu_forward_matches_twin_in_every_pose_form() {
    let mut rng = Rng::new(140);
    for side in [Side::Right, Side::Left] {
        let model = model_or_synthetic(None, side).unwrap();
        assert!(
            model.synthetic && model.source.contains("synthetic"),
            "{}",
            model.source
        );
        let batch = 3;
        let betas = rng.vec(batch * 10, 1.0);
        let tr = rng.vec(batch * 3, 0.3);
        let aa_go = rng.vec(batch * 3, 1.0);
        let aa_hp = rng.vec(batch * 45, 0.5);
        let cases: Vec<(HandPose, Vec<f32>, Vec<f32>)> = vec![
            (HandPose::AxisAngle, aa_go.clone(), aa_hp.clone()),
            (HandPose::Pca(12), aa_go.clone(), rng.vec(batch * 12, 1.0)),
            (
                HandPose::Rot6d,
                rng.vec(batch * 6, 1.0),
                rng.vec(batch * 90, 1.0),
            ),
        ];
        for (pose, go, hp) in cases {
            for flat in [true, false] {
                let (v, j, k) = gpu_forward(&model, pose, flat, &betas, &go, &hp, &tr);
                let (ng, nh) = (go.len() / batch, hp.len() / batch);
                let (mut cv, mut cj, mut ck) = (vec![], vec![], vec![]);
                for b in 0..batch {
                    let h = forward_cpu(
                        &model,
                        pose,
                        flat,
                        &betas[b * 10..b * 10 + 10],
                        &go[b * ng..(b + 1) * ng],
                        &hp[b * nh..(b + 1) * nh],
                        [tr[b * 3], tr[b * 3 + 1], tr[b * 3 + 2]],
                    );
                    cv.extend(h.vertices.iter().map(|&x| x as f32));
                    cj.extend(h.joints.iter().map(|&x| x as f32));
                    ck.extend(h.keypoints.iter().map(|&x| x as f32));
                }
                let what = format!("{side:?} {pose:?} flat={flat}");
                assert_close(&format!("{what} vertices"), &v, &cv, 1e-5);
                assert_close(&format!("{what} joints"), &j, &cj, 1e-5);
                assert_close(&format!("{what} keypoints"), &k, &ck, 1e-5);
            }
        }
    }
}

#[test]
fn rotation_matrices_equal_their_axis_angle() {
    use hopgpu::kernels::rotations::cpu::axis_angle_to_matrix;
    let model = synthetic_hand(Side::Right);
    let mut rng = Rng::new(141);
    let aa = rng.vec(48, 0.7);
    let mats: Vec<f32> = (0..16)
        .flat_map(|j| {
            axis_angle_to_matrix([aa[j * 3] as f64, aa[j * 3 + 1] as f64, aa[j * 3 + 2] as f64])
        })
        .map(|x| x as f32)
        .collect();
    let (betas, tr) = (vec![0.0; 10], vec![0.0; 3]);
    let (va, _, _) = gpu_forward(
        &model,
        HandPose::AxisAngle,
        true,
        &betas,
        &aa[..3],
        &aa[3..],
        &tr,
    );
    let (vm, _, _) = gpu_forward(
        &model,
        HandPose::Matrices,
        true,
        &betas,
        &mats[..9],
        &mats[9..],
        &tr,
    );
    assert_close("matrices vs axis-angle", &vm, &va, 1e-5);
}

#[test]
fn bending_the_index_finger_on_the_gpu_moves_only_that_finger() {
    let model = synthetic_hand(Side::Right);
    let axes = flexion_axes(Side::Right);
    let mut hp = vec![0.0f32; 45];
    // Joint 2 (index PIP) is hand-pose joint index 1: values 3..6.
    for c in 0..3 {
        hp[3 + c] = axes[1][c] * 1.0;
    }
    let zero = vec![0.0; 45];
    let (betas, go, tr) = (vec![0.0; 10], vec![0.0; 3], vec![0.0; 3]);
    let (rest, _, _) = gpu_forward(&model, HandPose::AxisAngle, true, &betas, &go, &zero, &tr);
    let (bent, _, _) = gpu_forward(&model, HandPose::AxisAngle, true, &betas, &go, &hp, &tr);
    let mut moved_outside = 0;
    for v in 0..NUM_VERTS {
        let d = (0..3)
            .map(|c| (bent[v * 3 + c] - rest[v * 3 + c]).powi(2))
            .sum::<f32>()
            .sqrt();
        let w_index_tip = model.weights[v * 16 + 2] + model.weights[v * 16 + 3];
        if w_index_tip == 0.0 && d > 1e-6 {
            moved_outside += 1;
        }
    }
    assert_eq!(
        moved_outside, 0,
        "vertices not skinned to the index PIP/DIP moved"
    );
    let tip = FINGERTIP_VERTS[1];
    let d = (0..3)
        .map(|c| (bent[tip * 3 + c] - rest[tip * 3 + c]).powi(2))
        .sum::<f32>()
        .sqrt();
    assert!(d > 0.01, "index fingertip moved only {d} m");
}

#[test]
fn dense_hand_of_the_synthetic_hand_has_3106_vertices_and_closed_seal_for_both_sides() {
    for side in [Side::Right, Side::Left] {
        let m = synthetic_hand(side);
        assert_eq!(
            &m.closed_faces()[m.faces.len()..],
            &wrist_seal_faces(side)[..],
            "{side:?} seal orientation"
        );
        let d = DenseHand::new(&m).unwrap();
        let dense = d.pose(&m.v_template).unwrap();
        assert_eq!(dense.len(), NUM_DENSE_VERTS * 3);
        assert_eq!(d.faces.len(), 4 * 1552);
        // Maps: a MANO vertex maps to itself, and the inverse lists it first.
        assert!((0..NUM_VERTS)
            .all(|v| d.dense_to_sparse[v] as usize == v && d.sparse_to_dense[v][0] as usize == v));
        assert_eq!(
            d.sparse_to_dense.iter().map(Vec::len).sum::<usize>(),
            NUM_DENSE_VERTS
        );
    }
}

#[test]
fn left_shapedirs_fix_negates_a_copied_x_row_once() {
    let right = synthetic_hand(Side::Right);
    let mut left = synthetic_hand(Side::Left);
    // The synthetic left is already mirrored: no change.
    assert!(!fix_left_shapedirs(&mut left, &right));
    // Simulate MANO_LEFT's defect: the right hand's x row copied into the left.
    for v in 0..NUM_VERTS {
        for l in 0..10 {
            left.shapedirs[v * 30 + l] = right.shapedirs[v * 30 + l];
        }
    }
    assert!(fix_left_shapedirs(&mut left, &right));
    assert_eq!(left.shapedirs[0], -right.shapedirs[0]);
}

fn store_with(
    model: &ManoModel,
    edit: impl Fn(&mut Vec<(String, Vec<usize>, Vec<f32>)>),
) -> WeightStore {
    let f: Vec<f32> = model.faces.iter().flatten().map(|&i| i as f32).collect();
    let mut kt = vec![-1.0f32];
    kt.extend(model.parents[1..].iter().map(|p| p.unwrap() as f32));
    kt.extend((0..16).map(|i| i as f32));
    let mut t: Vec<(String, Vec<usize>, Vec<f32>)> = vec![
        ("v_template".into(), vec![778, 3], model.v_template.clone()),
        (
            "shapedirs".into(),
            vec![778, 3, 10],
            model.shapedirs.clone(),
        ),
        ("posedirs".into(), vec![778, 3, 135], model.posedirs.clone()),
        (
            "J_regressor".into(),
            vec![16, 778],
            model.j_regressor.clone(),
        ),
        ("weights".into(), vec![778, 16], model.weights.clone()),
        ("kintree_table".into(), vec![2, 16], kt),
        ("f".into(), vec![1538, 3], f),
        (
            "hands_components".into(),
            vec![45, 45],
            model.hands_components.clone(),
        ),
        ("hands_mean".into(), vec![45], model.hands_mean.clone()),
    ];
    edit(&mut t);
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = t
        .into_iter()
        .map(|(n, s, v)| (n, s, v.iter().flat_map(|x| x.to_le_bytes()).collect()))
        .collect();
    let views: Vec<(String, safetensors::tensor::TensorView)> = bytes
        .iter()
        .map(|(n, s, b)| {
            (
                n.clone(),
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b)
                    .unwrap(),
            )
        })
        .collect();
    let file = safetensors::serialize(views, None).unwrap();
    WeightStore::from_bytes("hand.safetensors", &file).unwrap()
}

#[test]
fn bad_model_files_name_the_key() {
    let m = synthetic_hand(Side::Right);
    let ok = store_with(&m, |_| {});
    assert!(ManoModel::from_store(&ok, "", Side::Right).is_ok());
    let e = ManoModel::from_store(
        &store_with(&m, |t| t.retain(|x| x.0 != "posedirs")),
        "",
        Side::Right,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("missing `posedirs`"), "{e}");
    let e = ManoModel::from_store(&store_with(&m, |t| t[0].1 = vec![3, 778]), "", Side::Right)
        .unwrap_err()
        .to_string();
    assert!(e.contains("`v_template` has shape [3, 778]"), "{e}");
    let e = ManoModel::from_store(&store_with(&m, |t| t[4].2[7] = f32::NAN), "", Side::Right)
        .unwrap_err()
        .to_string();
    assert!(e.contains("`weights` holds 1 NaN"), "{e}");
    let e = ManoModel::from_store(&store_with(&m, |t| t[6].2[5] = 900.0), "", Side::Right)
        .unwrap_err()
        .to_string();
    assert!(e.contains("f[1]") && e.contains("900"), "{e}");
    // An all-zero J_regressor (every joint at the origin) and a vertex that follows no joint.
    let e = ManoModel::from_store(&store_with(&m, |t| t[3].2.fill(0.0)), "", Side::Right)
        .unwrap_err()
        .to_string();
    assert!(e.contains("`J_regressor` row 0"), "{e}");
    let e = ManoModel::from_store(
        &store_with(&m, |t| t[4].2[16 * 5..16 * 6].fill(0.0)),
        "",
        Side::Right,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("`weights` of vertex 5"), "{e}");
}

#[test]
fn bad_inputs_name_the_field() {
    let g = gpu();
    let layer = ManoLayer::new(g, &synthetic_hand(Side::Right)).unwrap();
    let t = [
        upload("betas", &[2, 10], &[0.0; 20]),
        upload("my_orient", &[2, 3], &[0.0; 6]),
        upload("my_pose", &[2, 44], &[0.0; 88]),
        upload("transl", &[2, 3], &[0.0; 6]),
    ];
    let mut plan = PlanBuilder::new(g);
    let v: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
    let e = layer
        .forward(
            &mut plan,
            HandPose::AxisAngle,
            true,
            2,
            &ManoInputs {
                betas: v[0],
                global_orient: v[1],
                hand_pose: v[2],
                transl: v[3],
            },
        )
        .unwrap_err()
        .to_string();
    assert!(e.contains("hand_pose") && e.contains("my_pose"), "{e}");
    let e = layer
        .forward(
            &mut plan,
            HandPose::Pca(50),
            true,
            2,
            &ManoInputs {
                betas: v[0],
                global_orient: v[1],
                hand_pose: v[2],
                transl: v[3],
            },
        )
        .unwrap_err()
        .to_string();
    assert!(e.contains("hand_pose") || e.contains("components"), "{e}");
}

#[test]
fn dense_hand_numbering_is_trimeshs_with_ecfits_seal_for_both_sides() {
    // kernels-tests/dense/trimesh_edges.json: trimesh.remesh.subdivide of the synthetic
    // hand's 1538 faces plus published EC-fit's seal, typed independently in the generator;
    // dense vertex 778 + e is the midpoint of edge e (EPIC-Contact's numbering).
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("kernels-tests/dense/trimesh_edges.json");
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let want: Vec<[u32; 2]> = j["edges"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| [e[0].as_u64().unwrap() as u32, e[1].as_u64().unwrap() as u32])
        .collect();
    assert_eq!(want.len(), 2328);
    for side in [Side::Right, Side::Left] {
        let m = synthetic_hand(side);
        let dense = hopgpu::hand::dense::DenseHand::new(&m).unwrap();
        let differ = dense
            .edges
            .iter()
            .zip(&want)
            .filter(|(a, b)| a != b)
            .count();
        assert_eq!(
            differ, 0,
            "{side:?}: {differ} of 2328 midpoints numbered unlike trimesh"
        );
    }
    // The left seal is the right one's triangles reversed: the same triangulation.
    use hopgpu::hand::model::{WRIST_SEAL_FACES, WRIST_SEAL_FACES_LEFT};
    let mut right: Vec<[u32; 3]> = WRIST_SEAL_FACES
        .iter()
        .map(|&[a, b, c]| [a, c, b])
        .collect();
    let canon = |f: &mut Vec<[u32; 3]>| {
        for t in f.iter_mut() {
            let k = (0..3).min_by_key(|&i| t[i]).unwrap();
            t.rotate_left(k);
        }
        f.sort();
    };
    let mut left = WRIST_SEAL_FACES_LEFT.to_vec();
    canon(&mut right);
    canon(&mut left);
    assert_eq!(right, left);
}
