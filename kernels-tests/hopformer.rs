//! The HOPformer head against its CPU twin on random weights written from the tensor spec.

use crate::common::*;
use hopgpu::hopformer::head::{cpu, tensor_specs, HeadConfig, HopformerHead};
use hopgpu::nn::{Loader, WeightStore};
use hopgpu::PlanBuilder;

pub fn tiny_head() -> HeadConfig {
    HeadConfig {
        object_dim: 24,
        hand_dim: 20,
        object_tokens: 16,
        width: 32,
        heads: 4,
        ffn: 48,
        layers: 2,
        norm_first: false,
        activation: "gelu".into(),
        hand_mlp_hidden: 40,
        aggregation_hidden: None,
        head_hidden: 16,
        num_classes: 10,
        layer_norm_eps: 1e-5,
    }
}

/// Random safetensors bytes for `specs` (norm weights near 1 so LayerNorms stay well-scaled).
pub fn random_file(specs: &[(String, Vec<usize>)], seed: u64) -> Vec<u8> {
    let mut rng = Rng::new(seed);
    let data: Vec<(String, Vec<usize>, Vec<u8>)> = specs
        .iter()
        .map(|(n, s)| {
            let numel: usize = s.iter().product();
            let fan_in = *s.last().unwrap_or(&1) as f32;
            let v: Vec<f32> = if n.contains("norm") && n.ends_with("weight") {
                (0..numel).map(|_| 1.0 + 0.1 * rng.uniform()).collect()
            } else {
                rng.vec(numel, 1.0 / fan_in.sqrt())
            };
            (
                n.clone(),
                s.clone(),
                v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            )
        })
        .collect();
    let views: Vec<(String, safetensors::tensor::TensorView)> = data
        .iter()
        .map(|(n, s, b)| {
            (
                n.clone(),
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b)
                    .unwrap(),
            )
        })
        .collect();
    safetensors::serialize(views, None).unwrap()
}

#[test]
fn head_matches_its_twin_with_one_and_two_layer_aggregation() {
    for agg in [None, Some(24)] {
        let mut c = tiny_head();
        c.aggregation_hidden = agg;
        let bytes = random_file(&tensor_specs(&c), 170);
        let store = WeightStore::from_bytes("tiny head", &bytes).unwrap();
        let g = gpu();
        let mut l = Loader::new(g, &store, "");
        let head = HopformerHead::load(&mut l, "", &c).unwrap();
        l.finish("").unwrap();
        let (b, s) = (2, 7);
        let mut rng = Rng::new(171);
        let obj = rng.vec(b * c.object_tokens * c.object_dim, 1.0);
        let hand = rng.vec(b * s * c.hand_dim, 1.0);
        let (to, th) = (
            upload("object_tokens", &[b, c.object_tokens, c.object_dim], &obj),
            upload("hand_tokens", &[b, s, c.hand_dim], &hand),
        );
        let mut plan = PlanBuilder::new(g);
        let (ov, hv) = (plan.external(&to), plan.external(&th));
        let out = head.forward(&mut plan, ov, hv).unwrap();
        for v in out.tokens.iter().chain([&out.class_logits]) {
            plan.keep(*v);
        }
        let plan = plan.build().unwrap();
        plan.run(g).unwrap();
        let (want_tokens, want_logits) = cpu::forward(&store, "", &c, &obj, &hand, b, s).unwrap();
        for (i, (v, want)) in out.tokens.iter().zip(&want_tokens).enumerate() {
            assert_close(
                &format!("head output {i} (aggregation {agg:?})"),
                &g.download(plan.output(*v).unwrap()).unwrap(),
                want,
                1e-4,
            );
        }
        assert_close(
            "class logits",
            &g.download(plan.output(out.class_logits).unwrap()).unwrap(),
            &want_logits,
            1e-4,
        );
    }
}
