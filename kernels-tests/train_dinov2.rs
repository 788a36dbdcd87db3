//! DINOv2's training forward on the tape against its CPU twin, and its gradient with respect
//! to every parameter segment against central differences of that twin.

use crate::common::*;
use crate::hopformer::random_file;
use hopgpu::hopformer::dinov2::{cpu_forward, Dinov2Config};
use hopgpu::nn::WeightStore;
use hopgpu::train::dinov2::{dinov2_table, record_dinov2};
use hopgpu::train::params::ParamTable;
use hopgpu::train::tape::{ParamViews, Tape};
use hopgpu::PlanBuilder;

fn config(swiglu: bool) -> Dinov2Config {
    Dinov2Config {
        hidden_size: 16,
        num_hidden_layers: 2,
        num_attention_heads: 2,
        mlp_ratio: 2.0,
        patch_size: 7,
        image_size: 21,
        num_channels: 3,
        layer_norm_eps: 1e-6,
        use_swiglu_ffn: swiglu,
        hidden_act: "gelu".into(),
        qkv_bias: true,
        num_register_tokens: 0,
        model_type: "dinov2".into(),
    }
}

/// `base` with the tensors of `table` replaced by those of the flat parameters `flat`.
pub fn store_of(table: &ParamTable, base: &WeightStore, flat: &[f32]) -> WeightStore {
    let (_, mut tensors, meta) = base.clone().into_parts();
    for (n, s, d) in table.unflatten(flat).unwrap() {
        tensors.insert(
            n,
            hopgpu::nn::HostTensor {
                shape: s,
                dtype: hopgpu::DType::F32,
                bytes: d.iter().flat_map(|v| v.to_le_bytes()).collect(),
            },
        );
    }
    WeightStore::from_tensors("perturbed", tensors, meta)
}

fn check(c: Dinov2Config, seed: u64) {
    let g = gpu();
    let base = WeightStore::from_bytes("dinov2", &random_file(&c.tensor_specs(), seed)).unwrap();
    let mut table = ParamTable::new();
    dinov2_table(&c, "", &mut table).unwrap();
    let flat = table
        .flatten(|n| base.get(n).map(|t| (t.shape.clone(), t.to_f32())))
        .unwrap();
    let (b, s) = (2, c.image_size);
    let mut rng = Rng::new(seed + 1);
    let pixels = rng.vec(b * 3 * s * s, 1.0);
    let params = upload("params", &[table.len()], &flat);
    let grads = poisoned("grads", &[table.len()]);
    let views = ParamViews {
        table: &table,
        params: &params,
        grads: &grads,
    };
    let px = upload("pixels", &[b, 3, s, s], &pixels);
    let mut plan = PlanBuilder::new(g);
    let pv = plan.external(&px);
    let mut tape = Tape::new();
    let out = record_dinov2(&mut plan, &mut tape, &views, &c, "", pv).unwrap();
    plan.keep(out);
    let shape = plan.shape(out).to_vec();
    let r = rng.vec(shape.iter().product(), 1.0);
    let rt = upload("coefficients", &shape, &r);
    let rv = plan.external(&rt);
    tape.backward(&mut plan, &[(out, rv)]).unwrap();
    let plan = plan.build().unwrap();
    plan.run(g).unwrap();
    let want = cpu_forward(&base, "", &c, &pixels, b, s, s).unwrap();
    let got = g.download(plan.output(out).unwrap()).unwrap();
    assert_close("tape DINOv2 last_hidden_state", &got, &want, 1e-4);
    let f = |flat: &[f32]| -> f64 {
        let w = store_of(&table, &base, flat);
        let y = cpu_forward(&w, "", &c, &pixels, b, s, s).unwrap();
        y.iter().zip(&r).map(|(a, b)| *a as f64 * *b as f64).sum()
    };
    let gp = g.download(&grads).unwrap();
    check_segment_gradients("DINOv2", &table, &flat, &gp, f, 5e-3);
}

/// Every segment of `table` has a finite gradient in `grads`, and its first, middle and last
/// entries match central differences (step 1e-2) of `f` at `flat` within `tol` (relative).
pub fn check_segment_gradients(
    what: &str,
    table: &ParamTable,
    flat: &[f32],
    grads: &[f32],
    f: impl Fn(&[f32]) -> f64,
    tol: f64,
) {
    let (mut got, mut fd) = (Vec::new(), Vec::new());
    for seg in table.segments() {
        let n = seg.numel();
        assert!(
            grads[seg.offset..seg.offset + n]
                .iter()
                .all(|v| v.is_finite()),
            "{what}: gradient of `{}` is not finite",
            seg.tensor
        );
        for pick in [0, n / 2, n - 1] {
            let i = seg.offset + pick;
            let h = 1e-2f32;
            let (mut up, mut down) = (flat.to_vec(), flat.to_vec());
            up[i] += h;
            down[i] -= h;
            got.push(grads[i]);
            fd.push(((f(&up) - f(&down)) / (2.0 * h as f64)) as f32);
        }
    }
    let e = rel_err(&got, &fd);
    assert!(
        e < tol,
        "{what} parameter gradients vs central differences: {e:.2e}"
    );
}

#[test]
fn tape_dinov2_swiglu_matches_twin_and_central_differences() {
    check(config(true), 500);
}

#[test]
fn tape_dinov2_gelu_mlp_matches_twin_and_central_differences() {
    check(config(false), 510);
}
