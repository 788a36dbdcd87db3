//! nn layers: the decoder layer is one submit; loaders report every weight problem at once.

use crate::common::*;
use hopgpu::gpu::Gpu;
use hopgpu::nn::{DecoderConfig, Loader, TransformerDecoder, WeightStore};
use hopgpu::PlanBuilder;

fn config(d: usize, layers: usize) -> DecoderConfig {
    serde_json::from_str(&format!(r#"{{"d_model": {d}, "nhead": 4, "dim_feedforward": {}, "num_layers": {layers}, "activation": "gelu"}}"#, 2 * d)).unwrap()
}

/// Writes a random decoder state_dict as safetensors bytes (torch names), dropping `skip`
/// and adding `extra`.
fn random_state_dict(
    d: usize,
    layers: usize,
    skip: &str,
    extra: Option<&str>,
    nan_in: Option<&str>,
) -> Vec<u8> {
    let mut rng = Rng::new(90);
    let mut tensors: Vec<(String, Vec<usize>)> = Vec::new();
    for i in 0..layers {
        let p = format!("layers.{i}.");
        for a in ["self_attn.", "multihead_attn."] {
            tensors.push((format!("{p}{a}in_proj_weight"), vec![3 * d, d]));
            tensors.push((format!("{p}{a}in_proj_bias"), vec![3 * d]));
            tensors.push((format!("{p}{a}out_proj.weight"), vec![d, d]));
            tensors.push((format!("{p}{a}out_proj.bias"), vec![d]));
        }
        tensors.push((format!("{p}linear1.weight"), vec![2 * d, d]));
        tensors.push((format!("{p}linear1.bias"), vec![2 * d]));
        tensors.push((format!("{p}linear2.weight"), vec![d, 2 * d]));
        tensors.push((format!("{p}linear2.bias"), vec![d]));
        for n in 1..=3 {
            tensors.push((format!("{p}norm{n}.weight"), vec![d]));
            tensors.push((format!("{p}norm{n}.bias"), vec![d]));
        }
    }
    if let Some(e) = extra {
        tensors.push((e.to_string(), vec![2]));
    }
    let data: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .into_iter()
        .filter(|(n, _)| n != skip)
        .map(|(n, s)| {
            let mut v = rng.vec(s.iter().product(), 0.3);
            if nan_in == Some(n.as_str()) {
                v[0] = f32::NAN;
            }
            let bytes = v.iter().flat_map(|x| x.to_le_bytes()).collect();
            (n, s, bytes)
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
fn one_decoder_layer_forward_is_one_submit() {
    let gpu = Gpu::new().unwrap(); // own device: an exact submit count
    let (d, t, s) = (32, 10, 6);
    let bytes = random_state_dict(d, 1, "", None, None);
    let store = WeightStore::from_bytes("random decoder", &bytes).unwrap();
    let mut l = Loader::new(&gpu, &store, "");
    let dec = TransformerDecoder::load(&mut l, "", &config(d, 1)).unwrap();
    l.finish("").unwrap();
    let mut rng = Rng::new(91);
    let tgt = rng.vec(t * d, 1.0);
    let mem = rng.vec(s * d, 1.0);
    let (tt, tm) = (
        gpu.upload("tgt", &[1, t, d], &tgt).unwrap(),
        gpu.upload("mem", &[1, s, d], &mem).unwrap(),
    );
    let mut plan = PlanBuilder::new(&gpu);
    let (tv, mv) = (plan.external(&tt), plan.external(&tm));
    let y = dec.forward(&mut plan, tv, mv).unwrap();
    plan.keep(y);
    let plan = plan.build().unwrap();
    // Poison the result buffer: every element must be written by the run.
    gpu.write(plan.output(y).unwrap(), &vec![f32::NAN; t * d])
        .unwrap();
    let before = gpu.submit_count();
    plan.run(&gpu).unwrap();
    assert_eq!(
        gpu.submit_count() - before,
        1,
        "a decoder layer forward must be one submit"
    );
    println!(
        "decoder layer: {} dispatches, one submit, {} bytes of intermediates",
        plan.dispatch_count(),
        plan.peak_bytes()
    );
    let got = gpu.download(plan.output(y).unwrap()).unwrap();
    let want =
        hopgpu::nn::decoder::cpu::forward(&store, "", &config(d, 1), &tgt, &mem, 1, t, s).unwrap();
    assert_close("decoder layer vs twin", &got, &want, 1e-4);
}

#[test]
fn loader_reports_missing_unexpected_misshaped_and_nan_tensors_together() {
    let bytes = random_state_dict(
        16,
        2,
        "layers.1.linear2.bias",
        Some("layers.0.surprise"),
        Some("layers.0.norm2.weight"),
    );
    let store = WeightStore::from_bytes("broken.safetensors", &bytes).unwrap();
    let mut l = Loader::new(gpu(), &store, "");
    // d_model 16 but the file is consistent with 16; ask for 3 layers to get a missing layer.
    let _ = TransformerDecoder::load(&mut l, "", &config(16, 2)).unwrap();
    let e = l.finish("").unwrap_err().to_string();
    for needle in [
        "broken.safetensors",
        "missing tensor `layers.1.linear2.bias`",
        "unexpected tensor `layers.0.surprise`",
        "`layers.0.norm2.weight` holds 1 NaN",
    ] {
        assert!(e.contains(needle), "`{needle}` not in: {e}");
    }
    // Mis-shaped: load the same file as d_model 8.
    let mut l = Loader::new(gpu(), &store, "");
    let _ = TransformerDecoder::load(&mut l, "", &config(8, 2)).unwrap();
    let e = l.finish("").unwrap_err().to_string();
    assert!(
        e.contains("`layers.0.linear1.weight` has shape [32, 16], expected [16, 8]"),
        "{e}"
    );
}

#[test]
fn malformed_safetensors_is_an_error_naming_the_source() {
    let e = WeightStore::from_bytes(
        "garbage.safetensors",
        b"\x10\x00\x00\x00\x00\x00\x00\x00{not json}",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("garbage.safetensors"), "{e}");
    let e = WeightStore::open("/nonexistent/model.safetensors")
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/model.safetensors"), "{e}");
}
