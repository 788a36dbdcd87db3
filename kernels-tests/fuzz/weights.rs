//! Targets: safetensors weight files (`nn::WeightStore::from_bytes`), MANO model files
//! (`hand::ManoModel::from_store`) and the HOPformer config JSON (parse +
//! `HopformerConfig::validate`, whose panics are reported as known: validation is owned
//! elsewhere).

use super::mutate;
use super::{rejected_naming, Ctx, Outcome, Rng, Target};
use hopgpu::hand::model::{NUM_BETAS, NUM_FACES, NUM_JOINTS, NUM_POSE_FEATURES, NUM_VERTS};
use hopgpu::hand::{ManoModel, Side};
use hopgpu::hopformer::model::HopformerConfig;
use hopgpu::nn::WeightStore;
use serde_json::{json, Map, Value};

/// A safetensors file from (name, dtype, shape, little-endian bytes) and string metadata.
pub fn st_file(tensors: &[(String, &str, Vec<usize>, Vec<u8>)], meta: &[(&str, &str)]) -> Vec<u8> {
    let mut header = Map::new();
    if !meta.is_empty() {
        let m: Map<String, Value> = meta
            .iter()
            .map(|(k, v)| (k.to_string(), json!(v)))
            .collect();
        header.insert("__metadata__".into(), Value::Object(m));
    }
    let mut body = Vec::new();
    for (name, dtype, shape, bytes) in tensors {
        let a = body.len();
        body.extend_from_slice(bytes);
        header.insert(
            name.clone(),
            json!({"dtype": dtype, "shape": shape, "data_offsets": [a, body.len()]}),
        );
    }
    mutate::join_safetensors(&Value::Object(header), &body)
}

pub fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

// ------------------------------------------------------------------------------------------

fn weights_seeds() -> Vec<Vec<u8>> {
    let t = |n: &str, d: &'static str, s: Vec<usize>, b: Vec<u8>| (n.to_string(), d, s, b);
    let half_one = 0x3c00u16.to_le_bytes();
    vec![
        st_file(
            &[
                t(
                    "a.weight",
                    "F32",
                    vec![2, 3],
                    f32_bytes(&[1.0, -2.0, 3.5, 0.0, 1e-3, 7.0]),
                ),
                t("a.bias", "F16", vec![4], half_one.repeat(4)),
                t("b", "BF16", vec![1, 1, 2], vec![0x80, 0x3f, 0x00, 0xc0]),
                t("scalar", "F32", vec![], f32_bytes(&[2.5])),
                t("empty", "F32", vec![0, 3], vec![]),
            ],
            &[("config", "{\"name\": \"tiny\"}"), ("format", "pt")],
        ),
        st_file(&[], &[("side", "right")]),
        st_file(&[t("x", "F32", vec![3], f32_bytes(&[1.0, 2.0, 3.0]))], &[]),
    ]
}

fn weights_mutate(rng: &mut Rng, data: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
    mutate::safetensors(
        rng,
        data,
        others,
        &["a.weight", "a.bias", "b", "x", "scalar"],
    )
}

fn weights_run(_: &mut Ctx, input: &[u8]) -> Outcome {
    const SOURCE: &str = "fuzz-weights.safetensors";
    let store = match WeightStore::from_bytes(SOURCE, input) {
        Ok(s) => s,
        Err(e) => return rejected_naming(&e, SOURCE),
    };
    for name in store.names() {
        let Some(t) = store.get(name) else {
            return Outcome::Bug(format!("`{name}` is listed but not found"));
        };
        let values = t.to_f32();
        if values.len() != t.numel() {
            return Outcome::Bug(format!(
                "`{name}`: {} values for shape {:?}",
                values.len(),
                t.shape
            ));
        }
        let shape = t.shape.clone();
        if let Err(e) = store.f32(name, Some(&shape)) {
            return Outcome::Bug(format!("f32() of a stored tensor fails: {e}"));
        }
    }
    let _ = store.metadata("config");
    Outcome::Accepted
}

pub static WEIGHTS: Target = Target {
    name: "weights",
    about: "safetensors weight files: nn::WeightStore::from_bytes, every tensor widened to f32",
    seeds: weights_seeds,
    mutate: weights_mutate,
    run: weights_run,
    max_len: 1 << 16,
    alloc_limit: 64 << 20,
    test_iterations: 30000,
};

// ------------------------------------------------------------------------------------------

/// A MANO safetensors file as `weights-format/MANO.md` describes it, keys under `prefix`.
pub fn mano_file(m: &ManoModel, prefix: &str) -> Vec<u8> {
    let mut kintree = vec![0f32; 2 * NUM_JOINTS];
    for j in 0..NUM_JOINTS {
        kintree[j] = m.parents[j].map_or(-1.0, |p| p as f32);
        kintree[NUM_JOINTS + j] = j as f32;
    }
    let faces: Vec<f32> = m.faces.iter().flatten().map(|&v| v as f32).collect();
    let t = |k: &str, s: Vec<usize>, v: &[f32]| (format!("{prefix}{k}"), "F32", s, f32_bytes(v));
    let side = match m.side {
        Side::Right => "right",
        Side::Left => "left",
    };
    st_file(
        &[
            t("v_template", vec![NUM_VERTS, 3], &m.v_template),
            t("shapedirs", vec![NUM_VERTS, 3, NUM_BETAS], &m.shapedirs),
            t(
                "posedirs",
                vec![NUM_VERTS, 3, NUM_POSE_FEATURES],
                &m.posedirs,
            ),
            t("J_regressor", vec![NUM_JOINTS, NUM_VERTS], &m.j_regressor),
            t("weights", vec![NUM_VERTS, NUM_JOINTS], &m.weights),
            t("kintree_table", vec![2, NUM_JOINTS], &kintree),
            t("f", vec![NUM_FACES, 3], &faces),
            t("hands_components", vec![45, 45], &m.hands_components),
            t("hands_mean", vec![45], &m.hands_mean),
        ],
        &[("side", side), ("synthetic", "true")],
    )
}

fn mano_seeds() -> Vec<Vec<u8>> {
    use hopgpu::hand::synthetic::synthetic_hand;
    let mut seeds = vec![
        mano_file(&synthetic_hand(Side::Right), ""),
        mano_file(&synthetic_hand(Side::Left), ""),
    ];
    let golden = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("kernels-tests/golden/mano_full_flat.safetensors");
    if let Ok(b) = std::fs::read(golden) {
        seeds.push(b);
    }
    seeds
}

const MANO_KEYS: [&str; 11] = [
    "v_template",
    "shapedirs",
    "posedirs",
    "J_regressor",
    "weights",
    "kintree_table",
    "f",
    "hands_components",
    "hands_mean",
    "weights.f",
    "weights.kintree_table",
];

fn mano_mutate(rng: &mut Rng, data: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
    // Most byte mutations would land in the 1.3 MB of posedirs: stay structure-aware.
    if rng.one_in(20) {
        return mutate::bytes(rng, data, others);
    }
    mutate::safetensors(rng, data, &[], &MANO_KEYS)
}

fn mano_run(_: &mut Ctx, input: &[u8]) -> Outcome {
    const SOURCE: &str = "fuzz-mano.safetensors";
    let store = match WeightStore::from_bytes(SOURCE, input) {
        Ok(s) => s,
        Err(e) => return rejected_naming(&e, SOURCE),
    };
    let prefix = if store.names().iter().any(|n| n.starts_with("weights.")) {
        "weights."
    } else {
        ""
    };
    let side = if store.metadata("side") == Some("left") {
        Side::Left
    } else {
        Side::Right
    };
    match ManoModel::from_store(&store, prefix, side) {
        Err(e) => rejected_naming(&e, SOURCE),
        Ok(m) => {
            if m.faces.iter().flatten().any(|&v| v as usize >= NUM_VERTS) {
                return Outcome::Bug("a face refers past the 778 vertices".into());
            }
            for (j, p) in m.parents.iter().enumerate() {
                if p.is_some_and(|p| p >= j) {
                    return Outcome::Bug(format!("joint {j} has parent {p:?}"));
                }
            }
            let closed = m.closed_faces();
            if closed.len() != NUM_FACES + 14 {
                return Outcome::Bug(format!("{} closed faces", closed.len()));
            }
            Outcome::Accepted
        }
    }
}

pub static MANO: Target = Target {
    name: "mano",
    about: "MANO model files: hand::ManoModel::from_store on fuzzed synthetic and golden MANO safetensors",
    seeds: mano_seeds,
    mutate: mano_mutate,
    run: mano_run,
    max_len: 4 << 20,
    alloc_limit: 64 << 20,
    test_iterations: 4000,
};

// ------------------------------------------------------------------------------------------

fn config_seeds() -> Vec<Vec<u8>> {
    [HopformerConfig::tiny(), HopformerConfig::full()]
        .iter()
        .map(|c| serde_json::to_vec_pretty(c).unwrap_or_default())
        .collect()
}

const CONFIG_WORDS: [&str; 16] = [
    "name",
    "object_backbone",
    "hand_backbone",
    "head",
    "object_input",
    "focal_length",
    "classes",
    "patch_size",
    "hidden_size",
    "num_register_tokens",
    "img_h",
    "img_w",
    "dim",
    "object_tokens",
    "num_classes",
    "object_dim",
];

fn config_mutate(rng: &mut Rng, data: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
    mutate::json_mutate(rng, data, others, &CONFIG_WORDS)
}

fn config_run(_: &mut Ctx, input: &[u8]) -> Outcome {
    let c: HopformerConfig = match serde_json::from_slice(input) {
        Ok(c) => c,
        Err(e) => return Outcome::Rejected(e.to_string()),
    };
    // A panic here is a finding like any other (the run catches it); a refusal must name a
    // field, and an accepted config must describe a model of bounded size.
    match c.validate() {
        Ok(()) => {
            let params: u64 = hopgpu::hopformer::weights::tensor_specs(&c)
                .iter()
                .map(|(_, s)| s.iter().map(|&d| d as u64).product::<u64>())
                .sum();
            if params > 1 << 33 {
                Outcome::Bug(format!("validate accepted {params} parameters"))
            } else {
                Outcome::Accepted
            }
        }
        Err(e) => Outcome::Rejected(e.to_string()),
    }
}

pub static HOPFORMER_CONFIG: Target = Target {
    name: "hopformer_config",
    about:
        "the HOPformer config JSON: serde parse + HopformerConfig::validate (every field bounded)",
    seeds: config_seeds,
    mutate: config_mutate,
    run: config_run,
    max_len: 1 << 16,
    alloc_limit: 64 << 20,
    test_iterations: 30000,
};
