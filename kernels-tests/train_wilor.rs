//! WiLoR's ViT training forward on the tape (padded patch embedding, the frozen MANO query
//! tokens prepended, packed qkv) against its CPU twin, and its gradient with respect to every
//! trained parameter segment against central differences of that twin.

use crate::common::*;
use crate::hopformer::random_file;
use crate::train_dinov2::{check_segment_gradients, store_of};
use hopgpu::hopformer::wilor::{cpu_forward, WilorVit, WilorVitConfig};
use hopgpu::nn::{Loader, WeightStore};
use hopgpu::train::params::ParamTable;
use hopgpu::train::tape::{ParamViews, Tape};
use hopgpu::train::wilor::{record_wilor, wilor_table};
use hopgpu::PlanBuilder;

/// Awkward sizes: a 36 × 28 view, patch 8, padding 2 → a 5 × 4 grid; width 12 in 3 heads.
fn config(mano_tokens: bool) -> WilorVitConfig {
    WilorVitConfig {
        img_h: 36,
        img_w: 28,
        patch: 8,
        padding: 2,
        dim: 12,
        depth: 2,
        heads: 3,
        mlp_ratio: 2.0,
        mano_tokens,
        ..WilorVitConfig::full()
    }
}

fn check(c: WilorVitConfig, seed: u64) {
    let g = gpu();
    let base = WeightStore::from_bytes("wilor", &random_file(&c.tensor_specs(), seed)).unwrap();
    let mut l = Loader::new(g, &base, "");
    let loaded = WilorVit::load(&mut l, "", &c).unwrap();
    l.finish("wilor").unwrap();
    let mut table = ParamTable::new();
    wilor_table(&c, "", &mut table).unwrap();
    for frozen in ["pose_emb.weight", "init_cam", "decpose.weight"] {
        assert!(
            table.segment(frozen, 0).is_err(),
            "`{frozen}` must stay frozen"
        );
    }
    let flat = table
        .flatten(|n| base.get(n).map(|t| (t.shape.clone(), t.to_f32())))
        .unwrap();
    let b = 3;
    let mut rng = Rng::new(seed + 1);
    let pixels = rng.vec(b * 3 * c.img_h * c.img_w, 1.0);
    let params = upload("params", &[table.len()], &flat);
    let grads = poisoned("grads", &[table.len()]);
    let views = ParamViews {
        table: &table,
        params: &params,
        grads: &grads,
    };
    let px = upload("pixels", &[b, 3, c.img_h, c.img_w], &pixels);
    let mut plan = PlanBuilder::new(g);
    let pv = plan.external(&px);
    let mt = loaded.mano_query_tokens().map(|t| plan.external(t));
    assert_eq!(mt.is_some(), c.mano_tokens);
    let mut tape = Tape::new();
    let out = record_wilor(&mut plan, &mut tape, &views, &c, "", pv, mt).unwrap();
    plan.keep(out);
    let shape = plan.shape(out).to_vec();
    assert_eq!(shape, vec![b, c.tokens(), c.dim]);
    let r = rng.vec(shape.iter().product(), 1.0);
    let rt = upload("coefficients", &shape, &r);
    let rv = plan.external(&rt);
    tape.backward(&mut plan, &[(out, rv)]).unwrap();
    let plan = plan.build().unwrap();
    plan.run(g).unwrap();
    let want = cpu_forward(&base, "", &c, &pixels, b).unwrap();
    let got = g.download(plan.output(out).unwrap()).unwrap();
    assert_close("tape WiLoR hand tokens", &got, &want, 1e-4);
    let f = |flat: &[f32]| -> f64 {
        let w = store_of(&table, &base, flat);
        let y = cpu_forward(&w, "", &c, &pixels, b).unwrap();
        y.iter().zip(&r).map(|(a, b)| *a as f64 * *b as f64).sum()
    };
    let gp = g.download(&grads).unwrap();
    check_segment_gradients("WiLoR", &table, &flat, &gp, f, 5e-3);
}

#[test]
fn tape_wilor_with_mano_tokens_matches_twin_and_central_differences() {
    check(config(true), 520);
}

#[test]
fn tape_wilor_plain_vit_matches_twin_and_central_differences() {
    check(config(false), 530);
}

#[test]
fn tape_wilor_rejects_missing_or_unexpected_mano_tokens() {
    let g = gpu();
    for (c, give) in [(config(true), false), (config(false), true)] {
        let mut table = ParamTable::new();
        wilor_table(&c, "", &mut table).unwrap();
        let params = upload("params", &[table.len()], &vec![0.0; table.len()]);
        let grads = upload("grads", &[table.len()], &vec![0.0; table.len()]);
        let views = ParamViews {
            table: &table,
            params: &params,
            grads: &grads,
        };
        let px = upload("pixels", &[1, 3, c.img_h, c.img_w], &vec![0.0; 3 * 36 * 28]);
        let tokens = upload("tokens", &[18, c.dim], &vec![0.0; 18 * c.dim]);
        let mut plan = PlanBuilder::new(g);
        let pv = plan.external(&px);
        let mt = give.then(|| plan.external(&tokens));
        let e = match record_wilor(&mut plan, &mut Tape::new(), &views, &c, "", pv, mt) {
            Ok(_) => panic!("a mismatch of MANO query tokens must be an error"),
            Err(e) => e.to_string(),
        };
        assert!(e.contains("MANO query tokens"), "{e}");
    }
}
