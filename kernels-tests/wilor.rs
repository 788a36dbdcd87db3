//! WiLoR's ViT (the hand backbone): the tiny config on the device against its CPU twin, the full
//! config's token arithmetic, weight and input errors.

use crate::common::*;
use hopgpu::hopformer::wilor::{self, WilorVit, WilorVitConfig};
use hopgpu::nn::{Loader, WeightStore};
use hopgpu::PlanBuilder;

const PREFIX: &str = "hand_backbone.";

/// The backbone's tensor names and shapes for `c`, written out here from WiLoR's `vit.py` (not
/// taken from the library) and checked against [`WilorVitConfig::tensor_specs`].
fn tensor_shapes(c: &WilorVitConfig) -> Vec<(String, Vec<usize>)> {
    let (d, p, h) = (c.dim, c.patch, c.mlp_hidden());
    let mut v: Vec<(String, Vec<usize>)> = vec![
        ("patch_embed.proj.weight".into(), vec![d, 3, p, p]),
        ("patch_embed.proj.bias".into(), vec![d]),
        ("pos_embed".into(), vec![1, c.tokens() + 1, d]),
        ("last_norm.weight".into(), vec![d]),
        ("last_norm.bias".into(), vec![d]),
    ];
    if c.mano_tokens {
        for (n, s) in [
            ("pose_emb.weight", vec![d, 6]),
            ("pose_emb.bias", vec![d]),
            ("shape_emb.weight", vec![d, 10]),
            ("shape_emb.bias", vec![d]),
            ("cam_emb.weight", vec![d, 3]),
            ("cam_emb.bias", vec![d]),
            ("decpose.weight", vec![6, d]),
            ("decpose.bias", vec![6]),
            ("decshape.weight", vec![10, d]),
            ("decshape.bias", vec![10]),
            ("deccam.weight", vec![3, d]),
            ("deccam.bias", vec![3]),
            ("init_hand_pose", vec![1, c.npose()]),
            ("init_betas", vec![1, 10]),
            ("init_cam", vec![1, 3]),
        ] {
            v.push((n.into(), s));
        }
    }
    for i in 0..c.depth {
        let b = format!("blocks.{i}.");
        for (n, s) in [
            ("norm1.weight", vec![d]),
            ("norm1.bias", vec![d]),
            ("attn.qkv.weight", vec![3 * d, d]),
            ("attn.qkv.bias", vec![3 * d]),
            ("attn.proj.weight", vec![d, d]),
            ("attn.proj.bias", vec![d]),
            ("norm2.weight", vec![d]),
            ("norm2.bias", vec![d]),
            ("mlp.fc1.weight", vec![h, d]),
            ("mlp.fc1.bias", vec![h]),
            ("mlp.fc2.weight", vec![d, h]),
            ("mlp.fc2.bias", vec![d]),
        ] {
            v.push((format!("{b}{n}"), s));
        }
    }
    v
}

#[test]
fn tensor_specs_list_every_checkpoint_tensor() {
    for c in [
        WilorVitConfig::full(),
        WilorVitConfig::tiny(),
        WilorVitConfig {
            mano_tokens: false,
            ..WilorVitConfig::tiny()
        },
    ] {
        let mut want = tensor_shapes(&c);
        let mut got = c.tensor_specs();
        want.sort();
        got.sort();
        assert_eq!(got, want);
    }
    // ViT-H/16: 32 blocks × 12 tensors + 3 embedding + 2 norm + 15 MANO-token tensors.
    assert_eq!(WilorVitConfig::full().tensor_specs().len(), 32 * 12 + 20);
}

/// Random weights for `c` under [`PREFIX`] as safetensors bytes, plus a tensor of another part
/// of the model (ignored by the backbone's scope); `skip` is left out and `reshape` stored
/// with a wrong shape.
fn random_weights(c: &WilorVitConfig, seed: u64, skip: &str, reshape: &str) -> Vec<u8> {
    let mut rng = Rng::new(seed);
    let mut tensors: Vec<(String, Vec<usize>)> = tensor_shapes(c)
        .into_iter()
        .filter(|(n, _)| n != skip)
        .map(|(n, mut s)| {
            if n == reshape {
                s[0] += 1;
            }
            (format!("{PREFIX}{n}"), s)
        })
        .collect();
    tensors.push(("refine_net.dec_pose.weight".into(), vec![96, 4]));
    let data: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .into_iter()
        .map(|(n, s)| {
            let v = rng.vec(s.iter().product(), 0.3);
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

fn load(store: &WeightStore, c: &WilorVitConfig) -> hopgpu::Result<WilorVit> {
    let mut l = Loader::new(gpu(), store, "");
    let m = WilorVit::load(&mut l, PREFIX, c)?;
    l.finish(PREFIX)?;
    Ok(m)
}

/// Runs the model on `image` [b, 3, H, W] and downloads the hand tokens and, when requested,
/// the MANO estimate; every output is poisoned before the run.
fn run(
    m: &WilorVit,
    image: &[f32],
    shape: [usize; 4],
    crop: bool,
    all: bool,
) -> (Vec<f32>, Option<wilor::cpu::Mano>) {
    let g = gpu();
    let t = g.upload("image", &shape, image).unwrap();
    let mut plan = PlanBuilder::new(g);
    let mut x = plan.external(&t);
    if crop {
        x = m.crop(&mut plan, x).unwrap();
    }
    let (y, mano) = if all {
        let o = m.forward_all(&mut plan, x).unwrap();
        (o.hand_tokens, o.mano)
    } else {
        (m.forward(&mut plan, x).unwrap(), None)
    };
    let mut outs = vec![y];
    if let Some(e) = mano {
        outs.extend([e.hand_pose, e.betas, e.cam]);
    }
    for &o in &outs {
        plan.keep(o);
    }
    let plan = plan.build().unwrap();
    for &o in &outs {
        let out = plan.output(o).unwrap();
        let n: usize = out.shape().iter().product();
        g.write(out, &vec![f32::NAN; n]).unwrap();
    }
    plan.run(g).unwrap();
    let get = |v| g.download(plan.output(v).unwrap()).unwrap();
    (
        get(y),
        mano.map(|e| (get(e.hand_pose), get(e.betas), get(e.cam))),
    )
}

#[test]
fn tiny_backbone_matches_its_cpu_twin() {
    let c = WilorVitConfig::tiny();
    assert_eq!(c.grid(), (4, 3));
    let store = WeightStore::from_bytes("random wilor", &random_weights(&c, 110, "", "")).unwrap();
    let m = load(&store, &c).unwrap();
    assert_eq!(m.tokens(), 12);
    let b = 2;
    let image = Rng::new(111).vec(b * 3 * c.img_h * c.img_w, 1.0);
    let (want, want_mano) = wilor::cpu::forward_all(&store, PREFIX, &c, &image, b).unwrap();
    assert_eq!(want.len(), b * 12 * c.dim);
    assert_eq!(
        wilor::cpu_forward(&store, PREFIX, &c, &image, b).unwrap(),
        want
    );
    let shape = [b, 3, c.img_h, c.img_w];
    let (got, _) = run(&m, &image, shape, false, false);
    assert_close("wilor hand tokens vs twin", &got, &want, 1e-4);
    let (got, mano) = run(&m, &image, shape, false, true);
    assert_close("wilor hand tokens (forward_all) vs twin", &got, &want, 1e-4);
    let (gp, gb, gc) = mano.expect("MANO estimate");
    let (wp, wb, wc) = want_mano.expect("MANO estimate");
    assert_eq!((wp.len(), wb.len(), wc.len()), (b * 96, b * 10, b * 3));
    assert_close("wilor hand_pose vs twin", &gp, &wp, 1e-4);
    assert_close("wilor betas vs twin", &gb, &wb, 1e-4);
    assert_close("wilor cam vs twin", &gc, &wc, 1e-4);
}

#[test]
fn mano_tokens_take_part_in_attention() {
    // The same weights without the 18 query tokens (HaMeR's ViT) give other hand tokens.
    let c = WilorVitConfig::tiny();
    let store = WeightStore::from_bytes("random wilor", &random_weights(&c, 112, "", "")).unwrap();
    let image = Rng::new(113).vec(3 * c.img_h * c.img_w, 1.0);
    let with = wilor::cpu_forward(&store, PREFIX, &c, &image, 1).unwrap();
    let plain = WilorVitConfig {
        mano_tokens: false,
        ..c.clone()
    };
    let without = wilor::cpu_forward(&store, PREFIX, &plain, &image, 1).unwrap();
    assert!(rel_err(&without, &with) > 1e-2);
}

#[test]
fn plain_vit_without_mano_tokens_matches_its_twin() {
    let c = WilorVitConfig {
        mano_tokens: false,
        depth: 1,
        ..WilorVitConfig::tiny()
    };
    let store = WeightStore::from_bytes("random vit", &random_weights(&c, 114, "", "")).unwrap();
    let m = load(&store, &c).unwrap();
    let image = Rng::new(115).vec(3 * c.img_h * c.img_w, 1.0);
    let want = wilor::cpu_forward(&store, PREFIX, &c, &image, 1).unwrap();
    let (got, mano) = run(&m, &image, [1, 3, c.img_h, c.img_w], false, true);
    assert!(mano.is_none());
    assert_close("plain ViT vs twin", &got, &want, 1e-4);
}

#[test]
fn square_crop_is_cut_to_its_centre_columns() {
    // WiLoR feeds `x[:, :, :, 32:-32]` of its 256 × 256 crop; tiny: 64 × 64 → columns 8..56.
    let c = WilorVitConfig::tiny();
    let store = WeightStore::from_bytes("random wilor", &random_weights(&c, 116, "", "")).unwrap();
    let m = load(&store, &c).unwrap();
    let (b, h, w) = (1, c.img_h, c.img_h);
    let square = Rng::new(117).vec(b * 3 * h * w, 1.0);
    let cropped = wilor::cpu::crop(&square, b, 3, h, w, c.img_w);
    for (i, v) in cropped.iter().enumerate() {
        let (row, col) = (i / c.img_w, i % c.img_w);
        assert_eq!(*v, square[row * w + 8 + col]);
    }
    // GPU crop alone.
    let t = upload("square", &[b, 3, h, w], &square);
    let out = poisoned("cropped", &[b, 3, h, c.img_w]);
    let got = run_one(&out, |pl, o| {
        let s = pl.external(&t);
        let cv = m.crop(pl, s)?;
        hopgpu::kernels::layout::copy2d(
            pl,
            &hopgpu::kernels::layout::CopyDesc::flat(cropped.len()),
            cv,
            o,
        )
    });
    assert_close("crop", &got, &cropped, 0.0);
    // Crop then backbone.
    let want = wilor::cpu_forward(&store, PREFIX, &c, &cropped, b).unwrap();
    let (got, _) = run(&m, &square, [b, 3, h, w], true, false);
    assert_close("crop + backbone vs twin", &got, &want, 1e-4);
}

#[test]
fn full_config_is_16_by_12_hand_tokens() {
    let c = WilorVitConfig::full();
    // floor((256 + 4 − 16) / 16) + 1 = 16, floor((192 + 4 − 16) / 16) + 1 = 12.
    assert_eq!(c.grid(), (16, 12));
    assert_eq!(c.tokens(), 192);
    assert_eq!(c.mano_token_count(), 18);
    assert_eq!(c.sequence_len(), 210);
    assert_eq!(c.mlp_hidden(), 5120);
    assert_eq!(c.npose(), 96);
    c.validate().unwrap();
    let shapes = tensor_shapes(&c);
    assert!(shapes.contains(&("pos_embed".into(), vec![1, 193, 1280])));
    assert!(shapes.contains(&("blocks.31.attn.qkv.weight".into(), vec![3840, 1280])));
    // JSON configs fill what they leave out from the full model.
    let parsed: WilorVitConfig = serde_json::from_str("{}").unwrap();
    assert_eq!(parsed, c);
    let parsed: WilorVitConfig =
        serde_json::from_str(r#"{"img_h": 64, "img_w": 48, "dim": 32, "depth": 2, "heads": 2}"#)
            .unwrap();
    assert_eq!(parsed, WilorVitConfig::tiny());
}

#[test]
fn missing_and_misshaped_tensors_are_named() {
    let c = WilorVitConfig::tiny();
    let bytes = random_weights(&c, 118, "blocks.1.attn.qkv.bias", "pos_embed");
    let store = WeightStore::from_bytes("broken_wilor.safetensors", &bytes).unwrap();
    let e = load(&store, &c).unwrap_err().to_string();
    for needle in [
        "broken_wilor.safetensors",
        "missing tensor `hand_backbone.blocks.1.attn.qkv.bias`",
        "`hand_backbone.pos_embed` has shape [2, 13, 32], expected [1, 13, 32]",
    ] {
        assert!(e.contains(needle), "`{needle}` not in: {e}");
    }
    assert!(!e.contains("refine_net"), "{e}");
    // A checkpoint of a plain ViT lacks WiLoR's MANO tensors: each is named.
    let plain = WilorVitConfig {
        mano_tokens: false,
        ..c.clone()
    };
    let store =
        WeightStore::from_bytes("plain.safetensors", &random_weights(&plain, 119, "", "")).unwrap();
    let e = load(&store, &c).unwrap_err().to_string();
    for needle in [
        "`hand_backbone.pose_emb.weight`",
        "`hand_backbone.init_cam`",
    ] {
        assert!(e.contains(needle), "`{needle}` not in: {e}");
    }
    // An inconsistent config is an error, not a panic.
    let bad = WilorVitConfig { heads: 3, ..c };
    let mut l = Loader::new(gpu(), &store, "");
    assert!(WilorVit::load(&mut l, PREFIX, &bad).is_err());
}

#[test]
fn wrong_image_size_is_an_error() {
    let c = WilorVitConfig::tiny();
    let store = WeightStore::from_bytes("random wilor", &random_weights(&c, 120, "", "")).unwrap();
    let m = load(&store, &c).unwrap();
    for shape in [
        vec![1, 3, c.img_h, c.img_h], // the square crop, uncropped
        vec![1, 3, c.img_w, c.img_h], // transposed
        vec![1, 1, c.img_h, c.img_w], // grey
        vec![3, c.img_h, c.img_w],    // no batch axis
    ] {
        let n: usize = shape.iter().product();
        let t = upload("hand_crop", &shape, &vec![0.0; n]);
        let mut plan = PlanBuilder::new(gpu());
        let x = plan.external(&t);
        let e = m.forward(&mut plan, x).unwrap_err().to_string();
        assert!(e.contains("hand_crop"), "{shape:?}: {e}");
    }
    // The crop wants the full height and an even margin.
    let t = upload(
        "odd",
        &[1, 3, c.img_h, c.img_w + 1],
        &vec![0.0; 3 * c.img_h * (c.img_w + 1)],
    );
    let mut plan = PlanBuilder::new(gpu());
    let x = plan.external(&t);
    assert!(m.crop(&mut plan, x).is_err());
    // The twin checks its input too.
    let image = vec![0.0; 3 * c.img_h * c.img_h];
    assert!(wilor::cpu_forward(&store, PREFIX, &c, &image, 1).is_err());
}
