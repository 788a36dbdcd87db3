//! Name maps (`hopgpu::nn::namemap`) on checkpoints written by torch under upstream names
//! (kernels-tests/namemap/, written by make_fixtures.py there): each mapped store equals its
//! twin — converted in Python the way the upstream projects convert — bit for bit, a mapped
//! DINOv2 runs exactly like the directly loaded one, and bad checkpoints or bad maps fail with
//! every problem named at once.

use std::collections::{BTreeSet, HashMap};
use std::path::PathBuf;

use hopgpu::gpu::{DType, PlanBuilder};
use hopgpu::hopformer::dinov2::{Dinov2, Dinov2Config};
use hopgpu::hopformer::model::HopformerConfig;
use hopgpu::hopformer::wilor::WilorVitConfig;
use hopgpu::io::torch;
use hopgpu::nn::{HostTensor, Loader, NameMap, WeightStore};

use crate::common::{gpu, Rng};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("kernels-tests/namemap")
        .join(name)
}

/// Same names, and per name the same dtype, shape and bytes.
fn assert_same_store(got: &WeightStore, want: &WeightStore, what: &str) {
    assert_eq!(got.names(), want.names(), "{what}: tensor names");
    for n in want.names() {
        let (a, b) = (got.get(n).unwrap(), want.get(n).unwrap());
        assert_eq!(a.dtype, b.dtype, "{what}: `{n}` dtype");
        assert_eq!(a.shape, b.shape, "{what}: `{n}` shape");
        assert!(a.bytes == b.bytes, "{what}: `{n}` bytes differ");
    }
}

fn err_text<T>(r: hopgpu::Result<T>) -> String {
    match r {
        Ok(_) => panic!("expected an error"),
        Err(e) => e.to_string(),
    }
}

fn swiglu_config() -> Dinov2Config {
    HopformerConfig::tiny().object_backbone
}

/// The chunked, registers, GELU-MLP fixture's config (make_fixtures.py, fixture 2).
fn chunked_config() -> Dinov2Config {
    Dinov2Config {
        hidden_size: 32,
        num_hidden_layers: 2,
        num_attention_heads: 2,
        mlp_ratio: 4.0,
        patch_size: 14,
        image_size: 42,
        num_channels: 3,
        layer_norm_eps: 1e-6,
        use_swiglu_ffn: false,
        hidden_act: "gelu".into(),
        qkv_bias: true,
        num_register_tokens: 2,
        model_type: "dinov2_with_registers".into(),
    }
}

const DINOV2_CASES: [(&str, &str); 2] = [
    ("dinov2_hub_swiglu.pth", "dinov2_hub_swiglu.hf.safetensors"),
    (
        "dinov2_hub_chunked_mlp_bf16.pth",
        "dinov2_hub_chunked_mlp_bf16.hf.safetensors",
    ),
];

#[test]
fn dinov2_hub_names_map_to_transformers_names_bit_for_bit() {
    let map = NameMap::builtin("dinov2-hub").unwrap();
    for ((hub, hf), config) in DINOV2_CASES.iter().zip([swiglu_config(), chunked_config()]) {
        let upstream = torch::open_weights(fixture(hub)).unwrap();
        assert!(upstream.get("cls_token").is_some(), "{hub}: hub names");
        let mapped = map
            .apply_expecting(upstream, &config.tensor_specs())
            .unwrap_or_else(|e| panic!("{hub}: {e}"));
        let want = WeightStore::open(fixture(hf)).unwrap();
        assert_same_store(&mapped, &want, hub);
        assert_eq!(mapped.metadata("name_map"), Some("dinov2-hub"));
    }
    // The chunked one is bf16 with an f16 mask token: both dtypes come through.
    let m = map
        .apply(torch::open_weights(fixture(DINOV2_CASES[1].0)).unwrap())
        .unwrap();
    assert_eq!(
        m.get("encoder.layer.1.attention.attention.value.weight")
            .unwrap()
            .dtype,
        DType::BF16
    );
    assert_eq!(m.get("embeddings.mask_token").unwrap().dtype, DType::F16);
}

#[test]
fn mapped_dinov2_runs_exactly_like_the_transformers_named_one() {
    let g = gpu();
    let map = NameMap::builtin("dinov2-hub").unwrap();
    for ((hub, hf), config) in DINOV2_CASES.iter().zip([swiglu_config(), chunked_config()]) {
        let mapped = map
            .apply(torch::open_weights(fixture(hub)).unwrap())
            .unwrap();
        let direct = WeightStore::open(fixture(hf)).unwrap();
        let side = config.image_size;
        let px = Rng::new(77).vec(2 * 3 * side * side, 1.0);
        let mut outs = Vec::new();
        for store in [&mapped, &direct] {
            let mut l = Loader::new(g, store, "");
            let model = Dinov2::load(&mut l, "", &config).unwrap();
            l.finish("").unwrap_or_else(|e| panic!("{hub}: {e}"));
            let t = g.upload("pixels", &[2, 3, side, side], &px).unwrap();
            let mut plan = PlanBuilder::new(g);
            let x = plan.external(&t);
            let y = model.forward(&mut plan, x).unwrap();
            plan.keep(y);
            let plan = plan.build().unwrap();
            plan.run(g).unwrap();
            outs.push(g.download(plan.output(y).unwrap()).unwrap());
        }
        assert!(outs[0].iter().all(|v| v.is_finite()), "{hub}: finite");
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&outs[0]), bits(&outs[1]), "{hub}: outputs differ");
    }
}

#[test]
fn wilor_checkpoint_maps_for_hopformer_and_for_a_standalone_wilor() {
    let ckpt = fixture("wilor_final_tiny.ckpt");
    // Read as is, the checkpoint cannot become a weight store (int64 and bool tensors) ...
    let e = err_text(torch::open_weights(&ckpt));
    assert!(e.contains("refine_net.deconv.1.num_batches_tracked"), "{e}");
    let all: BTreeSet<String> = torch::load(&ckpt).unwrap().tensors.into_keys().collect();

    // ... through the map, the tensors it drops are left out first.
    let m = NameMap::builtin("wilor-hopformer")
        .unwrap()
        .map_file(&ckpt)
        .unwrap();
    let mut m = m;
    let specs: Vec<(String, Vec<usize>)> = WilorVitConfig::tiny()
        .tensor_specs()
        .into_iter()
        .map(|(n, s)| (format!("hand_backbone.{n}"), s))
        .collect();
    m.expect(&specs);
    assert!(m.report.is_clean(), "{:?}", m.report.problems());
    let dropped: BTreeSet<String> = m.report.dropped.iter().map(|(n, _)| n.clone()).collect();
    let not_backbone: BTreeSet<String> = all
        .iter()
        .filter(|n| !n.starts_with("backbone."))
        .cloned()
        .collect();
    assert_eq!(dropped, not_backbone);
    assert!(dropped.contains("initialized") && dropped.contains("mano.faces_tensor"));
    let want = WeightStore::open(fixture("wilor_final_tiny.hopformer.safetensors")).unwrap();
    assert_same_store(&m.store, &want, "wilor-hopformer");
    assert_eq!(m.store.metadata("global_step"), Some("777"));

    let s = NameMap::builtin("wilor").unwrap().map_file(&ckpt).unwrap();
    assert!(s.report.is_clean(), "{:?}", s.report.problems());
    let dropped: BTreeSet<&str> = s.report.dropped.iter().map(|(n, _)| n.as_str()).collect();
    let expected_drops: BTreeSet<&str> = all
        .iter()
        .map(String::as_str)
        .filter(|n| {
            n.starts_with("discriminator.")
                || n.starts_with("mano.")
                || *n == "initialized"
                || n.ends_with(".num_batches_tracked")
        })
        .collect();
    assert_eq!(dropped, expected_drops);
    let want = WeightStore::open(fixture("wilor_final_tiny.standalone.safetensors")).unwrap();
    assert_same_store(&s.store, &want, "wilor");
}

#[test]
fn jointtransformer_maps_what_corresponds_and_reports_the_rest() {
    let map = NameMap::builtin("jointtransformer-hopformer").unwrap();
    let mut m = map.map_file(fixture("jointtransformer_tiny.ckpt")).unwrap();
    let config = HopformerConfig::tiny();
    let specs = hopgpu::hopformer::weights::tensor_specs(&config);
    m.expect(&specs);
    let r = &m.report;
    assert!(r.unmapped.is_empty(), "{:?}", r.unmapped);
    assert!(r.invalid.is_empty(), "{:?}", r.invalid);
    assert!(r.unexpected.is_empty(), "{:?}", r.unexpected);
    assert!(r.misshaped.is_empty(), "{:?}", r.misshaped);
    // The upstream tensors without a hopgpu counterpart, all of them by name.
    let mut want_unsupported = vec!["model.head.embedding".to_string()];
    for h in [
        "pose_r_head",
        "root_r_head",
        "shape_r_head",
        "pose_l_head",
        "root_l_head",
        "shape_l_head",
        "rot_o_head",
        "root_o_head",
        "radian_o_head",
    ] {
        want_unsupported.push(format!("model.head.{h}.weight"));
        want_unsupported.push(format!("model.head.{h}.bias"));
    }
    want_unsupported.sort();
    let got: Vec<String> = r.unsupported.iter().map(|(n, _)| n.clone()).collect();
    assert_eq!(got, want_unsupported);
    // The hopgpu tensors JointTransformer has nothing for: the hand backbone, the hand MLP, the
    // aggregation, the final LayerNorm, the per-token heads and the class head.
    let absent = [
        "hand_backbone.",
        "head.hand_mlp.",
        "head.aggregation.",
        "head.norm.",
        "head.heads.",
        "head.class_head.",
    ];
    let missing: BTreeSet<&str> = r.missing.iter().map(|(n, _)| n.as_str()).collect();
    let want_missing: BTreeSet<&str> = specs
        .iter()
        .map(|(n, _)| n.as_str())
        .filter(|n| absent.iter().any(|p| n.starts_with(p)))
        .collect();
    assert_eq!(missing, want_missing);
    assert!(missing.contains("head.heads.right_pose.fc1.weight"));
    // MANO's buffers (int64 among them) are dropped, not refused.
    assert!(r
        .dropped
        .iter()
        .any(|(n, _)| n == "model.mano_r.mano.faces_tensor"));
    assert!(r.dropped.iter().any(|(n, _)| n == "mano_l.parents"));
    // What corresponds is there, bit for bit.
    let want = WeightStore::open(fixture("jointtransformer_tiny.hopformer.safetensors")).unwrap();
    assert_same_store(&m.store, &want, "jointtransformer");
    // And the strict form reports both kinds in one error.
    let e = err_text(m.into_store());
    assert!(
        e.contains("`model.head.rot_o_head.weight` has no hopgpu counterpart"),
        "{e}"
    );
    assert!(e.contains("axis-angle"), "{e}");
    assert!(
        e.contains("missing tensor `head.class_head.fc2.bias`"),
        "{e}"
    );
}

/// The SwiGLU hub fixture's tensors, to edit.
fn hub_tensors() -> (HashMap<String, HostTensor>, HashMap<String, String>) {
    let (_, t, m) = torch::open_weights(fixture("dinov2_hub_swiglu.pth"))
        .unwrap()
        .into_parts();
    (t, m)
}

#[test]
fn unmapped_and_missing_tensors_are_reported_together() {
    let (mut t, meta) = hub_tensors();
    t.remove("blocks.1.attn.qkv.bias").unwrap();
    t.remove("norm.weight").unwrap();
    let extra = t["blocks.0.norm1.weight"].clone();
    t.insert("blocks.0.attn.rel_pos_h".into(), extra.clone());
    t.insert("head.weight".into(), extra);
    let store = WeightStore::from_tensors("edited.pth", t, meta);
    let e = err_text(
        NameMap::builtin("dinov2-hub")
            .unwrap()
            .apply_expecting(store, &swiglu_config().tensor_specs()),
    );
    assert!(
        e.starts_with("edited.pth through built-in name map `dinov2-hub`"),
        "{e}"
    );
    for want in [
        "`blocks.0.attn.rel_pos_h`: no rule of the name map matches it",
        "`head.weight`: no rule of the name map matches it",
        "missing tensor `encoder.layer.1.attention.attention.query.bias`",
        "missing tensor `encoder.layer.1.attention.attention.key.bias`",
        "missing tensor `encoder.layer.1.attention.attention.value.bias`",
        "missing tensor `layernorm.weight` (expected shape [48])",
        "6 problem(s)",
    ] {
        assert!(e.contains(want), "`{want}` not in: {e}");
    }
}

#[test]
fn a_split_of_the_wrong_size_names_the_tensor_and_its_shape() {
    let (mut t, meta) = hub_tensors();
    // One row too many: 145 rows do not split into q, k, v.
    let mut w = t["blocks.0.attn.qkv.weight"].clone();
    w.shape = vec![145, 48];
    w.bytes.extend(std::iter::repeat_n(0u8, 48 * 4));
    t.insert("blocks.0.attn.qkv.weight".into(), w);
    // A bias of rank 0 cannot be split at all.
    t.insert(
        "blocks.1.attn.qkv.bias".into(),
        HostTensor {
            shape: vec![],
            dtype: DType::F32,
            bytes: 1f32.to_le_bytes().to_vec(),
        },
    );
    let store = WeightStore::from_tensors("bad_qkv.pth", t, meta);
    let e = err_text(NameMap::builtin("dinov2-hub").unwrap().apply(store));
    assert!(
        e.contains("`blocks.0.attn.qkv.weight` has shape [145, 48]")
            && e.contains("into 3 equal parts, and 145 does not divide"),
        "{e}"
    );
    assert!(
        e.contains("`blocks.1.attn.qkv.bias` has shape []") && e.contains("of a tensor with 0 dim"),
        "{e}"
    );
    assert!(e.contains("dinov2-hub rule"), "names the rule: {e}");
}

fn f32_tensor(shape: &[usize], vals: &[f32]) -> HostTensor {
    HostTensor {
        shape: shape.to_vec(),
        dtype: DType::F32,
        bytes: vals.iter().flat_map(|v| v.to_le_bytes()).collect(),
    }
}

fn store_of(items: Vec<(&str, HostTensor)>) -> WeightStore {
    WeightStore::from_tensors(
        "custom",
        items.into_iter().map(|(n, t)| (n.to_string(), t)),
        HashMap::new(),
    )
}

#[test]
fn a_custom_map_file_transposes_splits_unequally_and_includes_with_prefixes() {
    let dir = std::env::temp_dir().join(format!("hopgpu-namemap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("custom.json");
    std::fs::write(
        &path,
        r#"{"format": "hopgpu name map v1", "name": "custom", "rules": [
            {"match": "enc.{i}.w", "to": "layers.{i}.w_t", "transpose": [0, 1]},
            {"match": "enc.{i}.kv", "split": {"dim": 1, "into": ["layers.{i}.k", "layers.{i}.v"], "sizes": [1, 2]}},
            {"match": "extra.{*}", "drop": "not needed"},
            {"include": "dinov2-hub", "from_prefix": "dino.", "to_prefix": "object_backbone."}
        ]}"#,
    )
    .unwrap();
    let map = NameMap::resolve(path.to_str().unwrap()).unwrap();
    let half = HostTensor {
        shape: vec![2],
        dtype: DType::BF16,
        bytes: vec![1, 2, 3, 4],
    };
    let store = store_of(vec![
        // [[1, 2, 3], [4, 5, 6]]
        ("enc.0.w", f32_tensor(&[2, 3], &[1., 2., 3., 4., 5., 6.])),
        // [[1, 2, 3], [4, 5, 6]] cut after column 1
        ("enc.7.kv", f32_tensor(&[2, 3], &[1., 2., 3., 4., 5., 6.])),
        ("extra.anything.at.all", f32_tensor(&[1], &[0.])),
        ("dino.norm.bias", half.clone()),
    ]);
    let out = map.apply(store).unwrap();
    let w = out.get("layers.0.w_t").unwrap();
    assert_eq!(w.shape, vec![3, 2]);
    assert_eq!(w.to_f32(), vec![1., 4., 2., 5., 3., 6.]);
    assert_eq!(out.get("layers.7.k").unwrap().to_f32(), vec![1., 4.]);
    let v = out.get("layers.7.v").unwrap();
    assert_eq!(
        (v.shape.clone(), v.to_f32()),
        (vec![2, 2], vec![2., 3., 5., 6.])
    );
    let b = out.get("object_backbone.layernorm.bias").unwrap();
    assert_eq!((b.dtype, &b.bytes), (DType::BF16, &half.bytes));
    assert_eq!(out.names().len(), 4);
    // A transpose of a tensor without the dims, and two tensors onto one name.
    let map2 = NameMap::parse(
        "two.json",
        r#"{"format": "hopgpu name map v1", "name": "two", "rules": [
            {"match": "a.{n}", "to": "same", "transpose": [0, 1]},
            {"match": "b", "to": "same"}
        ]}"#,
    )
    .unwrap();
    let e = err_text(map2.apply(store_of(vec![
        ("a.1", f32_tensor(&[3], &[1., 2., 3.])),
        ("b", f32_tensor(&[1], &[1.])),
    ])));
    assert!(
        e.contains("`a.1` has shape [3]; two rule 1 transposes dims 0 and 1"),
        "{e}"
    );
    let e = err_text(map2.apply(store_of(vec![
        ("a.1", f32_tensor(&[1, 2], &[1., 2.])),
        ("b", f32_tensor(&[1], &[1.])),
    ])));
    assert!(
        e.contains("`same` would come from both `a.1` (two rule 1) and `b` (two rule 2)"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn malformed_maps_fail_naming_the_file_and_every_bad_rule() {
    let e = err_text(NameMap::parse("broken.json", "{\"format\": "));
    assert!(e.starts_with("broken.json: not valid JSON"), "{e}");
    let e = err_text(NameMap::parse(
        "old.json",
        r#"{"format": "hopgpu name map v0", "name": "x", "rules": []}"#,
    ));
    assert!(
        e.contains("old.json") && e.contains("`format` is `hopgpu name map v0`"),
        "{e}"
    );
    let e = err_text(NameMap::parse(
        "bad.json",
        r#"{"format": "hopgpu name map v1", "name": "bad", "extra": 1, "rules": [
            {"match": "ok.{n}", "to": "fine.{n}"},
            {"match": "a.{n}", "to": "b.{m}"},
            {"match": "c", "to": "d", "drop": "both"},
            {"match": "e", "too": "f"},
            {"match": "g.{n}", "split": {"dim": 0, "into": ["h.{n}"]}},
            {"include": "no-such-map"},
            {"match": "ok.{n}", "to": "again.{n}"},
            {"match": "i", "drop": "x", "transpose": [0, 1]},
            {"match": "j.{n", "to": "k"},
            {"match": "l", "split": {"dim": 0, "into": ["m", "n"], "sizes": [1]}}
        ]}"#,
    ));
    for want in [
        "bad.json: bad name map (10 problem(s))",
        "unknown top-level key `extra`",
        "rule 2 (`a.{n}`): target `b.{m}` uses `{m}`, which pattern `a.{n}` does not capture",
        "rule 3 (`c`): needs exactly one of",
        "rule 4 (`e`): unknown field `too`",
        "rule 5 (`g.{n}`): split `into` has 1 name(s)",
        "rule 6: `include` names `no-such-map`, not a built-in map",
        "bad rule 7 repeats the pattern `ok.{n}` of bad rule 1",
        "rule 8 (`i`): `transpose` goes only with `to`",
        "rule 9 (`j.{n`): `j.{n`: `{` without `}`",
        "rule 10 (`l`): split `sizes` [1] must give one positive size per name",
    ] {
        assert!(e.contains(want), "`{want}` not in: {e}");
    }
    // Not a built-in and not a file.
    let e = err_text(NameMap::resolve("/nonexistent/map.json"));
    assert!(e.contains("/nonexistent/map.json"), "{e}");
    let e = err_text(NameMap::builtin("dinov3"));
    assert!(
        e.contains("no built-in name map `dinov3`") && e.contains("dinov2-hub"),
        "{e}"
    );
}
