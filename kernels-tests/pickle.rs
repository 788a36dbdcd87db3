//! The restricted pickle reader on files written by Python's pickle (kernels-tests/pickles/,
//! made by make_fixtures.py there with numpy, scipy and a chumpy stand-in), and MANO read
//! from its official pickle layout.

use std::path::PathBuf;

use hopgpu::hand::{ManoModel, Side};
use hopgpu::io::pickle::{Allow, Node, Pickle};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("kernels-tests/pickles")
        .join(name)
}

/// Equal to within 2 ulp: serde_json's float parsing may round the JSON's shortest decimal
/// forms one ulp off.
#[track_caller]
fn assert_same(got: &[f64], want: &[f64], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (a, b)) in got.iter().zip(want).enumerate() {
        assert!(
            (a - b).abs() <= 4.5e-16 * b.abs(),
            "{what}[{i}]: {a} vs {b}"
        );
    }
}

fn json(name: &str) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(fixture(name)).unwrap()).unwrap()
}

#[test]
fn numpy_arrays_and_containers_read_alike_at_protocols_0_2_4_5() {
    let want = json("expected_values.json");
    for proto in [0, 2, 4, 5] {
        let p = Pickle::open(fixture(&format!("values_p{proto}.pkl")), &Allow::default())
            .unwrap_or_else(|e| panic!("protocol {proto}: {e}"));
        let root = p.root;
        for (key, w) in want.as_object().unwrap() {
            let id = p
                .get(root, key)
                .unwrap_or_else(|| panic!("p{proto}: no `{key}`"));
            if let Some(shape) = w.get("shape") {
                let a = p.array(id, key).unwrap();
                let shape: Vec<usize> = shape
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|d| d.as_u64().unwrap() as usize)
                    .collect();
                assert_eq!(a.shape, shape, "p{proto} `{key}` shape");
                let got = a.to_f64();
                let exp: Vec<f64> = w["values"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_f64().unwrap())
                    .collect();
                assert_same(&got, &exp, &format!("p{proto} `{key}`"));
            }
        }
        assert_eq!(
            p.int(p.get(root, "big_int").unwrap()),
            want["big_int"].as_i64()
        );
        assert_eq!(p.int(p.get(root, "negative").unwrap()), Some(-123456));
        assert_eq!(
            p.str(p.get(root, "text").unwrap()).as_deref(),
            want["text"].as_str()
        );
        // One array referenced twice is one node, as in Python.
        assert_eq!(p.get(root, "shared_a"), p.get(root, "shared_b"), "p{proto}");
        let nested = p.get(root, "nested").unwrap();
        let list = p.items(p.get(nested, "list").unwrap()).unwrap().to_vec();
        let nodes: Vec<&Node> = list.iter().map(|&i| p.node(i)).collect();
        assert_eq!(
            nodes,
            [
                &Node::Int(1),
                &Node::Int(-2),
                &Node::Float(3.5),
                &Node::None,
                &Node::Bool(true),
                &Node::Bool(false)
            ],
            "p{proto}"
        );
        let tuple = p.items(p.get(nested, "tuple").unwrap()).unwrap().to_vec();
        assert_eq!(p.str(tuple[1]).as_deref(), Some("two"));
        assert_eq!(p.node(tuple[2]), &Node::Bytes(b"three".to_vec()));
    }
}

#[test]
fn chumpy_arrays_and_scipy_csc_matrices_become_arrays() {
    let want = json("expected_small.json");
    let as_f64 = |v: &serde_json::Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let p = Pickle::open(fixture("chumpy_scipy_py2.pkl"), &Allow::default()).unwrap();
    let v = p
        .array(p.get(p.root, "v_template").unwrap(), "v_template")
        .unwrap();
    assert_eq!(v.shape, [9, 3]);
    assert_same(&v.to_f64(), &as_f64(&want["v_template"]), "v_template");
    let j = p
        .array(p.get(p.root, "J_regressor").unwrap(), "J_regressor")
        .unwrap();
    assert_eq!(j.shape, [4, 9]);
    assert_same(
        &j.to_f64(),
        &as_f64(&want["J_regressor_dense"]),
        "J_regressor",
    );
    let k = p
        .array(p.get(p.root, "kintree_table").unwrap(), "kintree_table")
        .unwrap();
    assert_eq!(k.to_f64()[..2], [4294967295.0, 0.0]);
    assert_eq!(
        p.str(p.get(p.root, "bs_style").unwrap()).as_deref(),
        Some("lbs")
    );
    // Protocol 0 writes objects through copy_reg._reconstructor.
    let p = Pickle::open(fixture("chumpy_scipy_p0.pkl"), &Allow::default()).unwrap();
    let v = p
        .array(p.get(p.root, "v_template").unwrap(), "v_template")
        .unwrap();
    assert_eq!(v.to_f64(), [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
}

#[test]
fn code_is_never_run_and_bad_pickles_are_errors_naming_the_file() {
    let e = Pickle::open(fixture("not_allowed.pkl"), &Allow::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("not_allowed.pkl") && e.contains("system"), "{e}");
    // With inert classes the same call is a record of what it would have called, never run.
    let inert = Allow {
        inert_classes: true,
        ..Allow::default()
    };
    let p = Pickle::open(fixture("not_allowed.pkl"), &inert).unwrap();
    match p.node(p.get(p.root, "a").unwrap()) {
        hopgpu::io::pickle::Node::Object { class, args, .. } => {
            assert!(class.ends_with(".system"), "{class}");
            assert_eq!(p.str(args[0]).as_deref(), Some("echo pwned"));
        }
        other => panic!("expected an inert record, got {other:?}"),
    }
    // Every truncation of a valid pickle, and every single-byte corruption at a few places,
    // is an error or a value — never a panic.
    let bytes = std::fs::read(fixture("values_p2.pkl")).unwrap();
    for n in 0..bytes.len() {
        assert!(
            Pickle::parse("cut.pkl", &bytes[..n], &Allow::default()).is_err(),
            "cut at {n}"
        );
    }
    let e = Pickle::parse("op.pkl", b"\x80\x02\xff.", &Allow::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("op.pkl") && e.contains("unknown opcode 0xff"),
        "{e}"
    );
    let e = Pickle::parse("big.pkl", b"\x80\x02B\xff\xff\xff\x7f", &Allow::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("past the end"), "{e}");
    let e = Pickle::parse("memo.pkl", b"\x80\x02h\x05.", &Allow::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("memo key 5"), "{e}");
    for i in 0..bytes.len() {
        for v in [0x00u8, 0x7f, 0xff, b'(', b'.'] {
            let mut b = bytes.clone();
            b[i] = v;
            let _ = Pickle::parse("mutated.pkl", &b, &Allow::default());
        }
    }
}

#[test]
fn mano_reads_from_its_official_pickle_layout_as_from_safetensors() {
    // mano_like.pkl holds the golden synthetic MANO case in the pickle's layout: chumpy
    // arrays, a scipy CSC J_regressor, Python 2 byte strings.
    let from_pickle = ManoModel::open(fixture("mano_like.pkl"), Side::Right).unwrap();
    let golden = hopgpu::nn::WeightStore::open(
        crate::common::golden_dir().join("mano_full_flat.safetensors"),
    )
    .unwrap();
    let from_st = ManoModel::from_store(&golden, "weights.", Side::Right).unwrap();
    assert_eq!(from_pickle.v_template, from_st.v_template);
    assert_eq!(from_pickle.shapedirs, from_st.shapedirs);
    assert_eq!(from_pickle.posedirs, from_st.posedirs);
    assert_eq!(from_pickle.j_regressor, from_st.j_regressor);
    assert_eq!(from_pickle.weights, from_st.weights);
    assert_eq!(from_pickle.parents, from_st.parents);
    assert_eq!(from_pickle.faces, from_st.faces);
    assert_eq!(from_pickle.hands_components, from_st.hands_components);
    assert_eq!(from_pickle.hands_mean, from_st.hands_mean);
    // A pickle without some keys names them all.
    let e = ManoModel::open(fixture("chumpy_scipy_py2.pkl"), Side::Right)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("missing `posedirs`") && e.contains("`v_template` has shape [9, 3]"),
        "{e}"
    );
}

#[test]
fn wilor_output_becomes_the_mano_parameters_ecfit_derives() {
    use hopgpu::fit::wilor_output::WilorOutput;
    let w = WilorOutput::load(&fixture("wilor_output.pkl")).unwrap();
    let want = json("expected_wilor.json");
    for (side, name) in [(Side::Right, "right"), (Side::Left, "left")] {
        let hand = w.side(side).unwrap();
        assert_eq!(hand.focal_length, 8906.25);
        assert_eq!(hand.img_size, [456.0, 256.0]);
        assert_eq!(hand.box_size, 96.0);
        assert_eq!(hand.vertices.len(), 778 * 3);
        let m = hand.mano_params(side);
        let go: Vec<f64> = want[name]["global_orient"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        for (k, (got, want)) in m.global_orient.iter().zip(&go).enumerate() {
            assert!((*got as f64 - want).abs() < 1e-5, "{name} {k}");
        }
        let hp: Vec<f32> = want[name]["hand_pose"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() as f32)
            .collect();
        assert_eq!(m.hand_pose, hp);
        assert_eq!(m.transl, [0.05, -0.02, 0.6]);
        assert!(m.flat_hand_mean);
    }
    // The values pickle is no wilor_output: the error names the file and what is missing.
    let e = WilorOutput::load(&fixture("values_p4.pkl"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("values_p4.pkl") && e.contains("neither"), "{e}");
}
