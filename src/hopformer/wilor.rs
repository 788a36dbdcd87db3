//! WiLoR's ViT-H/16 (the hand backbone), with the semantics of `wilor/models/backbones/vit.py`
//! in rolpotamias/WiLoR (itself HaMeR's / ViTPose's ViT):
//!
//! * input: the 256 × 192 (H × W) hand crop, normalised — WiLoR's model cuts it out of the
//!   256 × 256 crop as `x[:, :, :, 32:-32]` before the backbone ([`WilorVit::crop`] does that);
//! * `patch_embed.proj`: Conv2d(3, D, kernel 16, stride 16, **zero padding 2**) → a 16 × 12 grid;
//! * `x + pos_embed[:, 1:] + pos_embed[:, :1]`: slot 0 of the 193 position embeddings (the
//!   pre-training cls slot) is added to every patch token; no cls token is concatenated;
//! * WiLoR only: 18 MANO query tokens are **prepended** before the blocks —
//!   `pose_emb(init_hand_pose)` (16 tokens, one per joint incl. the global orientation, 6D),
//!   `shape_emb(init_betas)` and `cam_emb(init_cam)` — without position embeddings; they depend
//!   on the weights only, so they are computed once at load time. They take part in every
//!   attention, so the hand tokens differ from a ViT run without them;
//! * 32 timm blocks (pre-norm, packed `attn.qkv` with bias, GELU MLP ×4, LayerNorm eps 1e-6, no
//!   layer-scale; drop-path is identity at inference), then `last_norm`;
//! * output: the 192 hand tokens `x[:, 18:]` [B, 192, D] (WiLoR reshapes them to
//!   [B, D, 16, 12] for its refinement net); optionally also the backbone's first MANO estimate
//!   from `decpose` / `decshape` / `deccam` on the 18 query tokens ([`WilorVit::forward_all`]).
//!
//! With `mano_tokens: false` the same code is HaMeR's ViT (patch tokens only, no MANO heads).
//! Tensor names are the backbone's `state_dict` names under `prefix` (WiLoR's checkpoint stores
//! them under `backbone.`); see `weights-format/WILOR.md`.

use serde::{Deserialize, Serialize};

use super::bounds::{MAX_IMAGE_SIDE, MAX_LAYERS, MAX_PATCH, MAX_TOKENS, MAX_WIDTH};
use crate::error::{Error, FieldCheck, Result};
use crate::gpu::{PlanBuilder, Tensor, Value};
use crate::kernels::activation::Activation;
use crate::kernels::attention::MAX_HEAD_DIM;
use crate::kernels::layout::{self, Block, CopyDesc};
use crate::kernels::{elementwise, patch_embed};
use crate::nn::vit::{FeedForward, VitBlock};
use crate::nn::weights::{Loader, WeightStore};
use crate::nn::{LayerNorm, Linear, Mlp, MultiHeadAttention};

/// Numbers per joint rotation of WiLoR's MANO tokens (`JOINT_REP` '6d', its default).
pub const JOINT_REP_DIM: usize = 6;
/// MANO shape coefficients.
pub const NUM_BETAS: usize = 10;
/// Weak-perspective camera `[s, tx, ty]`.
pub const CAM_DIM: usize = 3;

/// Hyper-parameters of the hand backbone. Fields left out of a JSON config take [`full`]'s
/// values.
///
/// [`full`]: WilorVitConfig::full
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct WilorVitConfig {
    /// Input height (rows) after WiLoR's crop: 256.
    pub img_h: usize,
    /// Input width (columns) after WiLoR's crop: 192.
    pub img_w: usize,
    /// Patch size = convolution stride: 16.
    pub patch: usize,
    /// Zero padding of the patch convolution on every side: 2 (`4 + 2·(ratio//2 − 1)`, ratio 1).
    pub padding: usize,
    /// Embedding width: 1280.
    pub dim: usize,
    /// Blocks: 32.
    pub depth: usize,
    /// Attention heads: 16.
    pub heads: usize,
    /// MLP width = `int(dim · mlp_ratio)`: 4.
    pub mlp_ratio: f64,
    /// LayerNorm eps: 1e-6.
    pub eps: f32,
    /// WiLoR's MANO query tokens and heads (`pose_emb`, `shape_emb`, `cam_emb`, `init_*`,
    /// `decpose`, `decshape`, `deccam`); `false` for HaMeR's plain ViT.
    pub mano_tokens: bool,
    /// MANO hand joints without the global orientation: 15 (`MANO.NUM_HAND_JOINTS`).
    pub num_hand_joints: usize,
}

impl Default for WilorVitConfig {
    fn default() -> Self {
        Self::full()
    }
}

impl WilorVitConfig {
    /// WiLoR's ViT-H/16.
    pub fn full() -> Self {
        WilorVitConfig {
            img_h: 256,
            img_w: 192,
            patch: 16,
            padding: 2,
            dim: 1280,
            depth: 32,
            heads: 16,
            mlp_ratio: 4.0,
            eps: 1e-6,
            mano_tokens: true,
            num_hand_joints: 15,
        }
    }

    /// A small model of the same structure for tests: 64 × 48 input → a 4 × 3 grid, width 32,
    /// 2 blocks of 2 heads, MANO tokens on.
    pub fn tiny() -> Self {
        WilorVitConfig {
            img_h: 64,
            img_w: 48,
            dim: 32,
            depth: 2,
            heads: 2,
            ..Self::full()
        }
    }

    /// Patch grid `(rows, cols)` of the padded convolution: 16 × 12 for the full model.
    pub fn grid(&self) -> (usize, usize) {
        patch_embed::grid_size_padded(self.img_h, self.img_w, self.patch, self.padding)
    }

    /// Hand (patch) tokens per image: `gh · gw` = 192 for the full model.
    pub fn tokens(&self) -> usize {
        let (gh, gw) = self.grid();
        gh * gw
    }

    /// MANO query tokens prepended before the blocks: `num_hand_joints + 1` pose tokens, one
    /// shape and one camera token (18), or 0.
    pub fn mano_token_count(&self) -> usize {
        if self.mano_tokens {
            self.num_hand_joints + 3
        } else {
            0
        }
    }

    /// Tokens inside the blocks: MANO tokens + hand tokens (210 for the full model).
    pub fn sequence_len(&self) -> usize {
        self.mano_token_count() + self.tokens()
    }

    /// `int(dim · mlp_ratio)`, as timm's `Block`.
    pub fn mlp_hidden(&self) -> usize {
        (self.dim as f64 * self.mlp_ratio) as usize
    }

    /// Length of `init_hand_pose`: `(num_hand_joints + 1) · 6` = 96.
    pub fn npose(&self) -> usize {
        (self.num_hand_joints + 1) * JOINT_REP_DIM
    }

    /// Every tensor under the model's prefix, `(name, shape)`, in WiLoR's `state_dict` names.
    pub fn tensor_specs(&self) -> Vec<(String, Vec<usize>)> {
        let (d, p, h) = (self.dim, self.patch, self.mlp_hidden());
        let mut v: Vec<(String, Vec<usize>)> = vec![
            ("patch_embed.proj.weight".into(), vec![d, 3, p, p]),
            ("patch_embed.proj.bias".into(), vec![d]),
            ("pos_embed".into(), vec![1, self.tokens() + 1, d]),
        ];
        if self.mano_tokens {
            for (n, s) in [
                ("pose_emb.weight", vec![d, JOINT_REP_DIM]),
                ("pose_emb.bias", vec![d]),
                ("shape_emb.weight", vec![d, NUM_BETAS]),
                ("shape_emb.bias", vec![d]),
                ("cam_emb.weight", vec![d, CAM_DIM]),
                ("cam_emb.bias", vec![d]),
                ("init_hand_pose", vec![1, self.npose()]),
                ("init_betas", vec![1, NUM_BETAS]),
                ("init_cam", vec![1, CAM_DIM]),
                ("decpose.weight", vec![JOINT_REP_DIM, d]),
                ("decpose.bias", vec![JOINT_REP_DIM]),
                ("decshape.weight", vec![NUM_BETAS, d]),
                ("decshape.bias", vec![NUM_BETAS]),
                ("deccam.weight", vec![CAM_DIM, d]),
                ("deccam.bias", vec![CAM_DIM]),
            ] {
                v.push((n.into(), s));
            }
        }
        for i in 0..self.depth {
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
                v.push((format!("blocks.{i}.{n}"), s));
            }
        }
        v.push(("last_norm.weight".into(), vec![d]));
        v.push(("last_norm.bias".into(), vec![d]));
        v
    }

    /// Checks that the numbers describe a model this code can run, before anything is
    /// allocated from them; names every bad field.
    pub fn validate(&self) -> Result<()> {
        self.check().finish()
    }

    pub(crate) fn check(&self) -> FieldCheck {
        let mut c = FieldCheck::new("WiLoR ViT config");
        c.count("img_h", self.img_h, 1, MAX_IMAGE_SIDE)
            .count("img_w", self.img_w, 1, MAX_IMAGE_SIDE)
            .count("patch", self.patch, 1, MAX_PATCH)
            .count("padding", self.padding, 0, MAX_PATCH)
            .count("dim", self.dim, 1, MAX_WIDTH)
            .count("depth", self.depth, 1, MAX_LAYERS)
            .count("heads", self.heads, 1, MAX_WIDTH)
            .real("mlp_ratio", self.mlp_ratio, 1e-3, 16.0)
            .real("eps", self.eps as f64, 1e-12, 1.0)
            .count("num_hand_joints", self.num_hand_joints, 1, 64);
        if c.ok() {
            let (gh, gw) = self.grid();
            c.require(
                self.dim % self.heads == 0 && self.dim / self.heads <= MAX_HEAD_DIM,
                || {
                    format!(
                        "dim {} must split into {} heads of at most {MAX_HEAD_DIM}",
                        self.dim, self.heads
                    )
                },
            )
            .require(gh > 0 && gw > 0, || {
                format!(
                    "img_h × img_w {} × {} with padding {} gives no {}-pixel patch",
                    self.img_h, self.img_w, self.padding, self.patch
                )
            })
            .require(self.mlp_hidden() >= 1, || {
                "the MLP has no hidden unit".into()
            })
            .count("sequence length", self.sequence_len(), 1, MAX_TOKENS);
        }
        c
    }
}

/// WiLoR's first MANO estimate from the backbone's query tokens (before its refinement net).
#[derive(Clone, Copy, Debug)]
pub struct ManoEstimate {
    /// `decpose(pose tokens) + init_hand_pose` [B, (J+1)·6]: per joint, the 6 numbers WiLoR
    /// passes to its `rot6d_to_rotmat` (global orientation first).
    pub hand_pose: Value,
    /// `decshape(shape token) + init_betas` [B, 10].
    pub betas: Value,
    /// `deccam(cam token) + init_cam` [B, 3] (weak perspective `[s, tx, ty]`).
    pub cam: Value,
}

/// What [`WilorVit::forward_all`] records.
#[derive(Clone, Copy, Debug)]
pub struct WilorVitOutput {
    /// [B, gh·gw, D] after `last_norm`, row-major over the 16 × 12 grid.
    pub hand_tokens: Value,
    /// Present when the model has MANO tokens.
    pub mano: Option<ManoEstimate>,
}

/// WiLoR's MANO query tokens and the heads that read them.
#[derive(Clone, Debug)]
struct ManoPart {
    /// The 18 query tokens [P, D], computed at load time.
    tokens: Tensor,
    decpose: Linear,
    decshape: Linear,
    deccam: Linear,
    init_pose: Tensor,
    init_betas: Tensor,
    init_cam: Tensor,
}

/// The hand backbone on the device.
#[derive(Clone, Debug)]
pub struct WilorVit {
    /// The configuration the weights were loaded with.
    pub config: WilorVitConfig,
    patch_weight: Tensor,
    patch_bias: Tensor,
    /// `pos_embed[1:] + pos_embed[0]` [N, D].
    pos: Tensor,
    mano: Option<ManoPart>,
    blocks: Vec<VitBlock>,
    last_norm: LayerNorm,
}

/// `x · Wᵀ + b` on the host (f64 accumulation) for the load-time MANO tokens.
fn host_linear(x: &[f32], w: &[f32], b: &[f32], k: usize) -> Vec<f32> {
    crate::kernels::linear::cpu::linear(x, w, Some(b), k)
}

impl WilorVit {
    /// Loads the backbone's tensors named `{prefix}patch_embed.proj.weight`, … (e.g. prefix
    /// `backbone.` for WiLoR's checkpoint). Missing, mis-shaped and non-finite tensors are
    /// recorded in the loader; [`Loader::finish`] reports them all.
    pub fn load(l: &mut Loader, prefix: &str, c: &WilorVitConfig) -> Result<WilorVit> {
        c.validate()?;
        let (d, p, n) = (c.dim, c.patch, c.tokens());
        let name = |s: &str| format!("{prefix}{s}");
        let patch_weight = l.matrix(&name("patch_embed.proj.weight"), &[d, 3, p, p])?;
        let patch_bias = l.f32(&name("patch_embed.proj.bias"), &[d])?;
        let pos_all = l.host_f32(&name("pos_embed"), &[1, n + 1, d]);
        let pos: Vec<f32> = pos_all[d..]
            .iter()
            .enumerate()
            .map(|(i, v)| v + pos_all[i % d])
            .collect();
        let pos = l
            .gpu()
            .upload(&name("pos_embed[1:] + pos_embed[0]"), &[n, d], &pos)?;
        let mano = if c.mano_tokens {
            let np = c.npose();
            let host = |l: &mut Loader, s: &str, shape: &[usize]| l.host_f32(&name(s), shape);
            let pose_w = host(l, "pose_emb.weight", &[d, JOINT_REP_DIM]);
            let pose_b = host(l, "pose_emb.bias", &[d]);
            let shape_w = host(l, "shape_emb.weight", &[d, NUM_BETAS]);
            let shape_b = host(l, "shape_emb.bias", &[d]);
            let cam_w = host(l, "cam_emb.weight", &[d, CAM_DIM]);
            let cam_b = host(l, "cam_emb.bias", &[d]);
            let init_pose = host(l, "init_hand_pose", &[1, np]);
            let init_betas = host(l, "init_betas", &[1, NUM_BETAS]);
            let init_cam = host(l, "init_cam", &[1, CAM_DIM]);
            let mut tokens = host_linear(&init_pose, &pose_w, &pose_b, JOINT_REP_DIM);
            tokens.extend(host_linear(&init_betas, &shape_w, &shape_b, NUM_BETAS));
            tokens.extend(host_linear(&init_cam, &cam_w, &cam_b, CAM_DIM));
            let gpu = l.gpu();
            Some(ManoPart {
                tokens: gpu.upload(
                    &name("mano query tokens (pose_emb | shape_emb | cam_emb)"),
                    &[c.mano_token_count(), d],
                    &tokens,
                )?,
                decpose: Linear::load(l, &name("decpose."), JOINT_REP_DIM, d, true)?,
                decshape: Linear::load(l, &name("decshape."), NUM_BETAS, d, true)?,
                deccam: Linear::load(l, &name("deccam."), CAM_DIM, d, true)?,
                init_pose: gpu.upload(&name("init_hand_pose"), &[np], &init_pose)?,
                init_betas: gpu.upload(&name("init_betas"), &[NUM_BETAS], &init_betas)?,
                init_cam: gpu.upload(&name("init_cam"), &[CAM_DIM], &init_cam)?,
            })
        } else {
            None
        };
        let hidden = c.mlp_hidden();
        let mut blocks = Vec::with_capacity(c.depth);
        for i in 0..c.depth {
            let b = name(&format!("blocks.{i}."));
            let qkv = Linear::load(l, &format!("{b}attn.qkv."), 3 * d, d, true)?;
            let proj = Linear::load(l, &format!("{b}attn.proj."), d, d, true)?;
            blocks.push(VitBlock {
                norm1: LayerNorm::load(l, &format!("{b}norm1."), d, c.eps)?,
                attn: MultiHeadAttention::from_packed(d, c.heads, qkv, proj),
                layer_scale1: None,
                norm2: LayerNorm::load(l, &format!("{b}norm2."), d, c.eps)?,
                ffn: FeedForward::Mlp(Mlp {
                    fc1: Linear::load(l, &format!("{b}mlp.fc1."), hidden, d, true)?,
                    fc2: Linear::load(l, &format!("{b}mlp.fc2."), d, hidden, true)?,
                    act: Activation::Gelu,
                }),
                layer_scale2: None,
            });
        }
        let last_norm = LayerNorm::load(l, &name("last_norm."), d, c.eps)?;
        Ok(WilorVit {
            config: c.clone(),
            patch_weight,
            patch_bias,
            pos,
            mano,
            blocks,
            last_norm,
        })
    }

    /// WiLoR's MANO query tokens \[R, D\] (R = 18: `pose_emb(init_hand_pose)`,
    /// `shape_emb(init_betas)`, `cam_emb(init_cam)`, computed at load time), or `None` for
    /// HaMeR's plain ViT.
    pub fn mano_query_tokens(&self) -> Option<&Tensor> {
        self.mano.as_ref().map(|m| &m.tokens)
    }

    /// Hand tokens per image (192 for the full model).
    pub fn tokens(&self) -> usize {
        self.config.tokens()
    }

    /// WiLoR's `x[:, :, :, 32:-32]`: the centred `img_w` columns of a [B, C, img_h, W] crop
    /// (W = 256 → columns 32..224), into a new intermediate [B, C, img_h, img_w].
    pub fn crop(&self, plan: &mut PlanBuilder, image: Value) -> Result<Value> {
        let c = &self.config;
        let s = plan.shape(image).to_vec();
        let ok = s.len() == 4 && s[2] == c.img_h && s[3] >= c.img_w && (s[3] - c.img_w) % 2 == 0;
        if !ok {
            return Err(Error::shape(
                format!("WiLoR crop input `{}`", plan.name(image)),
                format!(
                    "[B, C, {}, W] with W ≥ {} and W − {} even (WiLoR: W = {})",
                    c.img_h, c.img_w, c.img_w, c.img_h
                ),
                format!("{s:?}"),
            ));
        }
        let (b, ch, h, w) = (s[0], s[1], s[2], s[3]);
        let out = plan.temp("wilor.crop", &[b, ch, h, c.img_w])?;
        layout::copy2d(
            plan,
            &CopyDesc {
                batch: b * ch,
                rows: h,
                cols: c.img_w,
                from: Block {
                    off: (w - c.img_w) / 2,
                    batch_stride: h * w,
                    row_stride: w,
                },
                to: Block {
                    off: 0,
                    batch_stride: h * c.img_w,
                    row_stride: c.img_w,
                },
            },
            image,
            out,
        )?;
        Ok(out)
    }

    /// `image` [B, 3, img_h, img_w] (the normalised 256 × 192 crop) → the hand tokens
    /// [B, gh·gw, D] after `last_norm`.
    pub fn forward(&self, plan: &mut PlanBuilder, image: Value) -> Result<Value> {
        Ok(self.record(plan, image, false)?.hand_tokens)
    }

    /// As [`forward`](Self::forward), plus WiLoR's first MANO estimate when the model has MANO
    /// tokens.
    pub fn forward_all(&self, plan: &mut PlanBuilder, image: Value) -> Result<WilorVitOutput> {
        self.record(plan, image, true)
    }

    fn record(&self, plan: &mut PlanBuilder, image: Value, heads: bool) -> Result<WilorVitOutput> {
        let c = &self.config;
        let s = plan.shape(image).to_vec();
        if s.len() != 4 || s[0] == 0 || s[1] != 3 || s[2] != c.img_h || s[3] != c.img_w {
            return Err(Error::shape(
                format!("WiLoR ViT image `{}`", plan.name(image)),
                format!(
                    "[B, 3, {}, {}] (the {}-wide centre of the {}-square crop: use `crop`)",
                    c.img_h, c.img_w, c.img_w, c.img_h
                ),
                format!("{s:?}"),
            ));
        }
        let (b, d, n) = (s[0], c.dim, c.tokens());
        let pre = c.mano_token_count();
        let t = pre + n;
        let patches = plan.temp("wilor.patches", &[b, n, d])?;
        let (pw, pb) = (
            plan.external(&self.patch_weight),
            plan.external(&self.patch_bias),
        );
        patch_embed::patch_embed(plan, image, pw, Some(pb), c.patch, c.padding, patches)?;
        let pos = plan.external(&self.pos);
        let patches_pos = plan.temp("wilor.patches+pos", &[b, n, d])?;
        elementwise::add(plan, patches, pos, patches_pos)?;
        let rows = |off_row: usize, len: usize| Block {
            off: off_row * d,
            batch_stride: len * d,
            row_stride: d,
        };
        let mut x = match &self.mano {
            Some(m) => {
                // [MANO query tokens | patches + pos] per image.
                let x = plan.temp("wilor.tokens", &[b, t, d])?;
                let mt = plan.external(&m.tokens);
                layout::copy2d(
                    plan,
                    &CopyDesc {
                        batch: b,
                        rows: pre,
                        cols: d,
                        from: Block {
                            off: 0,
                            batch_stride: 0,
                            row_stride: d,
                        },
                        to: rows(0, t),
                    },
                    mt,
                    x,
                )?;
                layout::copy2d(
                    plan,
                    &CopyDesc {
                        batch: b,
                        rows: n,
                        cols: d,
                        from: rows(0, n),
                        to: rows(pre, t),
                    },
                    patches_pos,
                    x,
                )?;
                x
            }
            None => patches_pos,
        };
        for (i, blk) in self.blocks.iter().enumerate() {
            x = blk.forward(plan, x, &format!("wilor.block{i}"))?;
        }
        let y = self.last_norm.forward(plan, x, "wilor.last_norm")?;
        let Some(m) = &self.mano else {
            return Ok(WilorVitOutput {
                hand_tokens: y,
                mano: None,
            });
        };
        // Rows `[r0, r0 + len)` of every image of `y` into a new [B, len, D].
        let take = |plan: &mut PlanBuilder, r0: usize, len: usize, nm: &str| -> Result<Value> {
            let out = plan.temp(nm, &[b, len, d])?;
            layout::copy2d(
                plan,
                &CopyDesc {
                    batch: b,
                    rows: len,
                    cols: d,
                    from: rows(r0, t),
                    to: rows(0, len),
                },
                y,
                out,
            )?;
            Ok(out)
        };
        let hand_tokens = take(plan, pre, n, "wilor.hand_tokens")?;
        let mano = if heads {
            let j = c.num_hand_joints + 1;
            // `dec(feat) + init` into a new [B, width].
            let head = |plan: &mut PlanBuilder,
                        feat: Value,
                        lin: &Linear,
                        init: &Tensor,
                        width: usize,
                        nm: &str|
             -> Result<Value> {
                let raw = lin.forward(plan, feat, &format!("{nm}.delta"))?;
                let out = plan.temp(nm, &[b, width])?;
                let iv = plan.external(init);
                elementwise::add(plan, raw, iv, out)?;
                Ok(out)
            };
            let pose_feat = take(plan, 0, j, "wilor.pose_feat")?;
            let shape_feat = take(plan, j, 1, "wilor.shape_feat")?;
            let cam_feat = take(plan, j + 1, 1, "wilor.cam_feat")?;
            Some(ManoEstimate {
                hand_pose: head(
                    plan,
                    pose_feat,
                    &m.decpose,
                    &m.init_pose,
                    c.npose(),
                    "wilor.hand_pose",
                )?,
                betas: head(
                    plan,
                    shape_feat,
                    &m.decshape,
                    &m.init_betas,
                    NUM_BETAS,
                    "wilor.betas",
                )?,
                cam: head(plan, cam_feat, &m.deccam, &m.init_cam, CAM_DIM, "wilor.cam")?,
            })
        } else {
            None
        };
        Ok(WilorVitOutput { hand_tokens, mano })
    }
}

/// The CPU twin of [`WilorVit::forward`]: `image` [b, 3, img_h, img_w] → hand tokens
/// [b, gh·gw, D], weights read from `store` under `prefix`.
pub fn cpu_forward(
    store: &WeightStore,
    prefix: &str,
    config: &WilorVitConfig,
    image: &[f32],
    b: usize,
) -> Result<Vec<f32>> {
    Ok(cpu::forward_all(store, prefix, config, image, b)?.0)
}

/// CPU twins, composed of the kernels' twins (f64 accumulation inside each).
pub mod cpu {
    use super::{WilorVitConfig, CAM_DIM, JOINT_REP_DIM, NUM_BETAS};
    use crate::error::{Error, Result};
    use crate::kernels::activation::{cpu as act, Activation};
    use crate::kernels::attention::{cpu as attn, AttentionDesc, Rows};
    use crate::kernels::{
        elementwise::cpu as ew, layernorm::cpu as ln, linear::cpu as mm, patch_embed::cpu as pe,
    };
    use crate::nn::weights::WeightStore;

    /// The first MANO estimate: `(hand_pose [b, (J+1)·6], betas [b, 10], cam [b, 3])`.
    pub type Mano = (Vec<f32>, Vec<f32>, Vec<f32>);

    struct Ctx<'a> {
        w: &'a WeightStore,
        prefix: &'a str,
        c: &'a WilorVitConfig,
    }

    impl Ctx<'_> {
        fn t(&self, name: &str) -> Result<Vec<f32>> {
            self.w.f32(&format!("{}{name}", self.prefix), None)
        }
        fn linear(&self, x: &[f32], p: &str, k: usize) -> Result<Vec<f32>> {
            Ok(mm::linear(
                x,
                &self.t(&format!("{p}weight"))?,
                Some(&self.t(&format!("{p}bias"))?),
                k,
            ))
        }
        fn norm(&self, x: &[f32], p: &str) -> Result<Vec<f32>> {
            Ok(ln::layernorm(
                x,
                &self.t(&format!("{p}weight"))?,
                &self.t(&format!("{p}bias"))?,
                self.c.eps,
            ))
        }
        /// timm `Attention`: packed qkv, heads, softmax(q·kᵀ·scale)·v, `proj`.
        fn attention(&self, x: &[f32], p: &str, b: usize, t: usize) -> Result<Vec<f32>> {
            let d = self.c.dim;
            let qkv = self.linear(x, &format!("{p}qkv."), d)?;
            let dh = d / self.c.heads;
            let desc = AttentionDesc {
                batch: b,
                t,
                s: t,
                heads: self.c.heads,
                head_dim: dh,
                scale: 1.0 / (dh as f32).sqrt(),
                q: Rows::packed(0, t, 3 * d),
                k: Rows::packed(d, t, 3 * d),
                v: Rows::packed(2 * d, t, 3 * d),
                out: Rows::packed(0, t, d),
            };
            let mut ctx = vec![0.0; b * t * d];
            attn::attention(&desc, &qkv, &qkv, &qkv, &mut ctx);
            self.linear(&ctx, &format!("{p}proj."), d)
        }
        fn mlp(&self, x: &[f32], p: &str) -> Result<Vec<f32>> {
            let h = act::activation(
                Activation::Gelu,
                &self.linear(x, &format!("{p}fc1."), self.c.dim)?,
            );
            self.linear(&h, &format!("{p}fc2."), self.c.mlp_hidden())
        }
    }

    /// Rows `[r0, r0 + len)` of every one of `b` images of `t` rows of width `d`.
    fn rows(x: &[f32], b: usize, t: usize, d: usize, r0: usize, len: usize) -> Vec<f32> {
        (0..b)
            .flat_map(|i| x[(i * t + r0) * d..(i * t + r0 + len) * d].iter().copied())
            .collect()
    }

    /// WiLoR's `x[:, :, :, 32:-32]` for a [b, c, h, w] image: the centred `w_out` columns.
    pub fn crop(image: &[f32], b: usize, c: usize, h: usize, w: usize, w_out: usize) -> Vec<f32> {
        let x0 = (w - w_out) / 2;
        image
            .chunks_exact(w)
            .take(b * c * h)
            .flat_map(|row| row[x0..x0 + w_out].iter().copied())
            .collect()
    }

    /// Hand tokens [b, gh·gw, D] and, with MANO tokens, the first MANO estimate.
    pub fn forward_all(
        store: &WeightStore,
        prefix: &str,
        c: &WilorVitConfig,
        image: &[f32],
        b: usize,
    ) -> Result<(Vec<f32>, Option<Mano>)> {
        c.validate()?;
        let (h, w, p, d, n) = (c.img_h, c.img_w, c.patch, c.dim, c.tokens());
        if b == 0 || image.len() != b * 3 * h * w {
            return Err(Error::shape(
                "WiLoR ViT CPU image",
                format!("{b} × 3 × {h} × {w} values"),
                format!("{}", image.len()),
            ));
        }
        let cx = Ctx {
            w: store,
            prefix,
            c,
        };
        let patches = pe::patch_embed(
            image,
            b,
            3,
            h,
            w,
            p,
            c.padding,
            &cx.t("patch_embed.proj.weight")?,
            Some(&cx.t("patch_embed.proj.bias")?),
        );
        let pos = cx.t("pos_embed")?;
        if pos.len() != (n + 1) * d {
            return Err(Error::shape(
                "WiLoR ViT pos_embed",
                format!("[1, {}, {d}]", n + 1),
                format!("{} values", pos.len()),
            ));
        }
        // x + pos_embed[:, 1:] + pos_embed[:, :1]
        let patches = ew::add(&ew::add(&patches, &pos[d..]), &pos[..d]);
        let pre = c.mano_token_count();
        let t = pre + n;
        let mut x = if c.mano_tokens {
            let init_pose = cx.t("init_hand_pose")?;
            let init_betas = cx.t("init_betas")?;
            let init_cam = cx.t("init_cam")?;
            let mut q = cx.linear(&init_pose, "pose_emb.", JOINT_REP_DIM)?;
            q.extend(cx.linear(&init_betas, "shape_emb.", NUM_BETAS)?);
            q.extend(cx.linear(&init_cam, "cam_emb.", CAM_DIM)?);
            (0..b)
                .flat_map(|i| {
                    q.iter()
                        .copied()
                        .chain(patches[i * n * d..(i + 1) * n * d].iter().copied())
                })
                .collect()
        } else {
            patches
        };
        for i in 0..c.depth {
            let bp = format!("blocks.{i}.");
            let hn = cx.norm(&x, &format!("{bp}norm1."))?;
            x = ew::add(&x, &cx.attention(&hn, &format!("{bp}attn."), b, t)?);
            let hn = cx.norm(&x, &format!("{bp}norm2."))?;
            x = ew::add(&x, &cx.mlp(&hn, &format!("{bp}mlp."))?);
        }
        let y = cx.norm(&x, "last_norm.")?;
        if !c.mano_tokens {
            return Ok((y, None));
        }
        let j = c.num_hand_joints + 1;
        let hand = rows(&y, b, t, d, pre, n);
        let pose = ew::add(
            &cx.linear(&rows(&y, b, t, d, 0, j), "decpose.", d)?,
            &cx.t("init_hand_pose")?,
        );
        let betas = ew::add(
            &cx.linear(&rows(&y, b, t, d, j, 1), "decshape.", d)?,
            &cx.t("init_betas")?,
        );
        let cam = ew::add(
            &cx.linear(&rows(&y, b, t, d, j + 1, 1), "deccam.", d)?,
            &cx.t("init_cam")?,
        );
        Ok((hand, Some((pose, betas, cam))))
    }
}
