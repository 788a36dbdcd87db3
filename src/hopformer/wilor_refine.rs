//! WiLoR's refinement net (`RefineNet` of rolpotamias/WiLoR
//! `wilor/models/heads/refinement_net.py`), channels-last on the backbone's hand tokens:
//!
//! * `deconv.first_conv`: Conv2d 1 × 1, D → D/2, with bias, no BatchNorm or ReLU — a Linear on
//!   the tokens [B, gh·gw, D] (row-major over the grid, i.e. a channels-last map);
//! * `deconv.deconv.i` (i < branches = ⌊log₂ upscale⌋ + 1; WiLoR: upscale 3 → 2 branches), each
//!   applied to `first_conv`'s map: ConvTranspose2d(k 4, s 2, p 1, no bias) → BatchNorm2d
//!   (eval: running statistics) → ReLU, 1, 2 or 3 times — channels D/2 → D/4; D/2 → D/4 → D/8;
//!   D/2 → D/4 → D/8 → D/8. Each BatchNorm is **folded at load time** into the preceding
//!   transposed convolution: `W' = W · γ/√(σ² + ε)` per output channel, `b' = β − μ · γ/√(σ² + ε)`
//!   (f64 on the host), so one `conv_transpose` dispatch with bias and ReLU does all three;
//! * the maps, highest resolution first (the last branch's … the first's, then `first_conv`'s),
//!   are each sampled at the first estimate's vertices projected with that map's camera
//!   (`kernels::vertex_sample::sample_max`: R = the map's height) and reduced by the maximum
//!   over the vertices; the per-map vectors concatenate into [B, Σ C] (WiLoR: 160 + 320 + 640 =
//!   1120);
//! * `dec_pose` (→ 96), `dec_shape` (→ 10), `dec_cam` (→ 3): deltas added to the backbone's
//!   **raw** first estimate (6D pose before Gram–Schmidt, betas, weak-perspective camera).
//!
//! Tensor names under the caller's prefix (WiLoR's checkpoint: `refine_net.`), as torch saves
//! them; BatchNorm's int64 `num_batches_tracked` is not read (checkpoint readers drop it).

use serde::{Deserialize, Serialize};

use crate::error::{Error, FieldCheck, Result};
use crate::gpu::{PlanBuilder, Tensor, Value};
use crate::kernels::conv_transpose::{self, pack_weight, ConvTransposeDesc};
use crate::kernels::elementwise;
use crate::kernels::vertex_sample::{self, SampleDesc};
use crate::nn::weights::{HostTensor, Loader};
use crate::nn::Linear;

use super::wilor::{CAM_DIM, NUM_BETAS};

/// Hyper-parameters of the refinement net.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RefineConfig {
    /// `upscale` of `RefineNet`: ⌊log₂ upscale⌋ + 1 deconvolution branches (WiLoR: 3 → 2).
    pub upscale: usize,
    /// BatchNorm2d eps: torch's default 1e-5.
    pub bn_eps: f64,
    /// Width of `dec_pose`: 96 (16 joints × 6D, hard-coded in WiLoR).
    pub npose: usize,
    /// WiLoR's `cfg.EXTRA.FOCAL_LENGTH`: 5000.
    pub focal_length: f32,
}

impl Default for RefineConfig {
    fn default() -> Self {
        RefineConfig {
            upscale: 3,
            bn_eps: 1e-5,
            npose: 96,
            focal_length: 5000.0,
        }
    }
}

impl RefineConfig {
    /// Deconvolution branches: ⌊log₂ upscale⌋ + 1.
    pub fn branches(&self) -> usize {
        (usize::BITS - 1 - self.upscale.max(1).leading_zeros()) as usize + 1
    }

    /// Channels of the layers of branch `i` for feature width `d` (input first).
    pub fn branch_channels(i: usize, d: usize) -> Vec<usize> {
        match i {
            0 => vec![d / 2, d / 4],
            1 => vec![d / 2, d / 4, d / 8],
            _ => vec![d / 2, d / 4, d / 8, d / 8],
        }
    }

    /// The sampled maps, highest resolution first: `(channels, upsampling factor)`.
    pub fn maps(&self, d: usize) -> Vec<(usize, usize)> {
        let mut m: Vec<(usize, usize)> = (0..self.branches())
            .map(|i| {
                let ch = Self::branch_channels(i, d);
                (*ch.last().unwrap_or(&0), 1 << (ch.len() - 1))
            })
            .collect();
        m.reverse();
        m.push((d / 2, 1));
        m
    }

    /// Width of the concatenated vertex features (WiLoR: D/8 + D/4 + D/2 = 1120).
    pub fn out_dim(&self, d: usize) -> usize {
        self.maps(d).iter().map(|m| m.0).sum()
    }

    /// Every tensor under the net's prefix, `(name, shape)`, for feature width `d` (the
    /// int64 `num_batches_tracked` left out).
    pub fn tensor_specs(&self, d: usize) -> Vec<(String, Vec<usize>)> {
        let mut v = vec![
            (
                "deconv.first_conv.0.weight".to_string(),
                vec![d / 2, d, 1, 1],
            ),
            ("deconv.first_conv.0.bias".to_string(), vec![d / 2]),
        ];
        for i in 0..self.branches() {
            for (j, w) in Self::branch_channels(i, d).windows(2).enumerate() {
                v.push((
                    format!("deconv.deconv.{i}.{}.weight", 3 * j),
                    vec![w[0], w[1], 4, 4],
                ));
                for n in ["weight", "bias", "running_mean", "running_var"] {
                    v.push((format!("deconv.deconv.{i}.{}.{n}", 3 * j + 1), vec![w[1]]));
                }
            }
        }
        let od = self.out_dim(d);
        for (n, k) in [
            ("dec_pose", self.npose),
            ("dec_shape", NUM_BETAS),
            ("dec_cam", CAM_DIM),
        ] {
            v.push((format!("{n}.weight"), vec![k, od]));
            v.push((format!("{n}.bias"), vec![k]));
        }
        v
    }

    pub(crate) fn check(&self, c: &mut FieldCheck, d: usize) {
        c.count("refine.upscale", self.upscale, 1, 7)
            .count("refine.npose", self.npose, 6, 6 * 64)
            .real("refine.bn_eps", self.bn_eps, 0.0, 1.0)
            .real("refine.focal_length", self.focal_length as f64, 1e-3, 1e9)
            .require(d % 8 == 0, || {
                format!("the refinement net halves the width {d} three times: it must be a multiple of 8")
            });
    }
}

/// One ConvTranspose2d + BatchNorm2d (folded) + ReLU.
#[derive(Clone, Debug)]
struct Deconv {
    cin: usize,
    cout: usize,
    weight: Tensor,
    bias: Tensor,
}

/// The refinement net on the device.
#[derive(Clone, Debug)]
pub struct RefineNet {
    /// The configuration it was loaded with.
    pub config: RefineConfig,
    dim: usize,
    grid: (usize, usize),
    first_conv: Linear,
    branches: Vec<Vec<Deconv>>,
    dec_pose: Linear,
    dec_shape: Linear,
    dec_cam: Linear,
}

/// The refined estimate (raw: 6D before Gram–Schmidt).
#[derive(Clone, Copy, Debug)]
pub struct Refined {
    /// [B, npose] 6D per joint, WiLoR's `rot6d_to_rotmat` convention.
    pub hand_pose: Value,
    /// [B, 10].
    pub betas: Value,
    /// [B, 3] weak-perspective `[s, tx, ty]`.
    pub cam: Value,
}

/// `γ/√(σ² + ε)` and `β − μ·γ/√(σ² + ε)` of an eval-mode BatchNorm, f64.
pub fn batchnorm_scale_shift(
    gamma: &[f32],
    beta: &[f32],
    mean: &[f32],
    var: &[f32],
    eps: f64,
) -> (Vec<f64>, Vec<f64>) {
    let scale: Vec<f64> = gamma
        .iter()
        .zip(var)
        .map(|(&g, &v)| g as f64 / (v as f64 + eps).sqrt())
        .collect();
    let shift = beta
        .iter()
        .zip(mean)
        .zip(&scale)
        .map(|((&b, &m), &s)| b as f64 - m as f64 * s)
        .collect();
    (scale, shift)
}

/// Folds an eval-mode BatchNorm into a bias-free ConvTranspose2d weight `[cin, cout, kh, kw]`:
/// returns `(W', b')` with `W'[ci, co] = W[ci, co]·scale[co]` and `b' = shift`.
pub fn fold_batchnorm(
    w: &[f32],
    cin: usize,
    cout: usize,
    k: usize,
    scale: &[f64],
    shift: &[f64],
) -> (Vec<f32>, Vec<f32>) {
    let mut out = vec![0.0f32; w.len()];
    for ci in 0..cin {
        for (co, sc) in scale.iter().enumerate().take(cout) {
            for t in 0..k {
                let i = (ci * cout + co) * k + t;
                out[i] = (w[i] as f64 * sc) as f32;
            }
        }
    }
    (out, shift.iter().map(|&x| x as f32).collect())
}

fn bn_names(p: &str) -> [String; 4] {
    ["weight", "bias", "running_mean", "running_var"].map(|n| format!("{p}{n}"))
}

impl RefineNet {
    /// Loads `{prefix}deconv.first_conv.0.*`, `{prefix}deconv.deconv.i.j.*`, `{prefix}dec_*`
    /// for feature width `dim` on a `grid` = (rows, cols) token grid. Problems go to the
    /// loader ([`Loader::finish`] reports them all).
    pub fn load(
        l: &mut Loader,
        prefix: &str,
        c: &RefineConfig,
        dim: usize,
        grid: (usize, usize),
    ) -> Result<RefineNet> {
        let mut fc = FieldCheck::new("WiLoR refinement net config");
        c.check(&mut fc, dim);
        fc.finish()?;
        let name = |s: &str| format!("{prefix}{s}");
        let half = dim / 2;
        let fcw = name("deconv.first_conv.0.weight");
        let first_w = match l.host(&fcw, &[half, dim, 1, 1]) {
            Some(t) => l.upload_host(
                &fcw,
                &HostTensor {
                    shape: vec![half, dim],
                    dtype: t.dtype,
                    bytes: t.bytes.clone(),
                },
            )?,
            None => l.gpu().upload(&format!("{fcw} (missing)"), &[1], &[0.0])?,
        };
        let first_conv = Linear {
            weight: first_w,
            bias: Some(l.f32(&name("deconv.first_conv.0.bias"), &[half])?),
        };
        let mut branches = Vec::new();
        for i in 0..c.branches() {
            let ch = RefineConfig::branch_channels(i, dim);
            let mut layers = Vec::new();
            for (j, win) in ch.windows(2).enumerate() {
                let (cin, cout) = (win[0], win[1]);
                let conv = name(&format!("deconv.deconv.{i}.{}.", 3 * j));
                let bn = name(&format!("deconv.deconv.{i}.{}.", 3 * j + 1));
                let w = l.host_f32(&format!("{conv}weight"), &[cin, cout, 4, 4]);
                let [g, b, m, v] = bn_names(&bn).map(|n| l.host_f32(&n, &[cout]));
                if v.iter().any(|&x| (x as f64) + c.bn_eps <= 0.0) {
                    l.problem(format!(
                        "`{bn}running_var` + eps must be positive in every channel"
                    ));
                }
                let (scale, shift) = batchnorm_scale_shift(&g, &b, &m, &v, c.bn_eps);
                let (wf, bf) = fold_batchnorm(&w, cin, cout, 16, &scale, &shift);
                let gpu = l.gpu();
                layers.push(Deconv {
                    cin,
                    cout,
                    weight: gpu.upload(
                        &format!("{conv}weight (BatchNorm folded, packed [4, 4, cin, cout])"),
                        &[4, 4, cin, cout],
                        &pack_weight(&wf, cin, cout, 4, 4),
                    )?,
                    bias: gpu.upload(&format!("{bn} folded bias"), &[cout], &bf)?,
                });
            }
            branches.push(layers);
        }
        let od = c.out_dim(dim);
        Ok(RefineNet {
            config: c.clone(),
            dim,
            grid,
            first_conv,
            branches,
            dec_pose: Linear::load(l, &name("dec_pose."), c.npose, od, true)?,
            dec_shape: Linear::load(l, &name("dec_shape."), NUM_BETAS, od, true)?,
            dec_cam: Linear::load(l, &name("dec_cam."), CAM_DIM, od, true)?,
        })
    }

    /// Records the net: `tokens` [B, gh·gw, D] (the backbone's hand tokens), `vertices`
    /// [B, V, 3] (MANO on the first estimate), and the first estimate's raw `hand_pose`
    /// [B, npose], `betas` [B, 10], `cam` [B, 3] → the refined raw estimate.
    pub fn forward(
        &self,
        plan: &mut PlanBuilder,
        tokens: Value,
        vertices: Value,
        first: &Refined,
    ) -> Result<Refined> {
        let (gh, gw) = self.grid;
        let d = self.dim;
        let s = plan.shape(tokens).to_vec();
        if s.len() != 3 || s[1] != gh * gw || s[2] != d || s[0] == 0 {
            return Err(Error::shape(
                format!("refinement net tokens `{}`", plan.name(tokens)),
                format!("[B, {}, {d}]", gh * gw),
                format!("{s:?}"),
            ));
        }
        let b = s[0];
        let vs = plan.shape(vertices).to_vec();
        if vs.len() != 3 || vs[0] != b || vs[2] != 3 {
            return Err(Error::shape(
                format!("refinement net vertices `{}`", plan.name(vertices)),
                format!("[{b}, V, 3]"),
                format!("{vs:?}"),
            ));
        }
        let nv = vs[1];
        let f0 = plan.temp("wilor.refine.first_conv", &[b, gh, gw, d / 2])?;
        self.first_conv.forward_into(plan, tokens, f0)?;
        let mut maps = Vec::new();
        for (i, layers) in self.branches.iter().enumerate() {
            let (mut x, mut h, mut w) = (f0, gh, gw);
            for (j, layer) in layers.iter().enumerate() {
                let desc = ConvTransposeDesc::k4s2p1(b, h, w, layer.cin, layer.cout);
                let y = plan.temp(
                    &format!("wilor.refine.deconv{i}.{j}"),
                    &[b, desc.out_h(), desc.out_w(), layer.cout],
                )?;
                let (wv, bv) = (plan.external(&layer.weight), plan.external(&layer.bias));
                conv_transpose::conv_transpose2d(plan, &desc, x, wv, Some(bv), y)?;
                (x, h, w) = (y, desc.out_h(), desc.out_w());
            }
            maps.push((x, h, w, layers.last().map_or(d / 2, |l| l.cout)));
        }
        maps.reverse();
        maps.push((f0, gh, gw, d / 2));
        let od = self.config.out_dim(d);
        let feats = plan.temp("wilor.refine.vertex_features", &[b, od])?;
        let mut off = 0;
        for &(m, h, w, c) in &maps {
            let desc = SampleDesc {
                batch: b,
                points: nv,
                h,
                w,
                c,
                out_stride: od,
                out_off: off,
            };
            vertex_sample::sample_max(
                plan,
                &desc,
                m,
                vertices,
                first.cam,
                self.config.focal_length,
                feats,
            )?;
            off += c;
        }
        let add = |plan: &mut PlanBuilder, lin: &Linear, init: Value, n: usize, nm: &str| {
            let delta = lin.forward(plan, feats, &format!("{nm}.delta"))?;
            let out = plan.temp(nm, &[b, n])?;
            elementwise::add(plan, init, delta, out)?;
            Ok::<Value, Error>(out)
        };
        Ok(Refined {
            hand_pose: add(
                plan,
                &self.dec_pose,
                first.hand_pose,
                self.config.npose,
                "wilor.refine.hand_pose",
            )?,
            betas: add(
                plan,
                &self.dec_shape,
                first.betas,
                NUM_BETAS,
                "wilor.refine.betas",
            )?,
            cam: add(plan, &self.dec_cam, first.cam, CAM_DIM, "wilor.refine.cam")?,
        })
    }
}

/// CPU twin: the layers as torch defines them (transposed convolutions by scattering, the
/// BatchNorm applied from its running statistics — not folded —, ReLU), f64 inside each
/// kernel twin.
pub mod cpu {
    use super::{batchnorm_scale_shift, RefineConfig};
    use crate::error::Result;
    use crate::kernels::conv_transpose::{cpu as ct, ConvTransposeDesc};
    use crate::kernels::vertex_sample::{cpu as vs, SampleDesc};
    use crate::kernels::{elementwise::cpu as ew, linear::cpu as mm};
    use crate::nn::weights::WeightStore;

    /// The refined raw estimate `(hand_pose [b, npose], betas [b, 10], cam [b, 3])`.
    pub type Refined = (Vec<f32>, Vec<f32>, Vec<f32>);

    /// `tokens` [b, gh·gw, d], `vertices` [b, V, 3] and the first estimate → the refined one.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        store: &WeightStore,
        prefix: &str,
        c: &RefineConfig,
        dim: usize,
        grid: (usize, usize),
        b: usize,
        tokens: &[f32],
        vertices: &[f32],
        first: (&[f32], &[f32], &[f32]),
    ) -> Result<Refined> {
        let t = |n: &str| store.f32(&format!("{prefix}{n}"), None);
        let (gh, gw) = grid;
        let f0 = mm::linear(
            tokens,
            &t("deconv.first_conv.0.weight")?,
            Some(&t("deconv.first_conv.0.bias")?),
            dim,
        );
        let mut maps = Vec::new();
        for i in 0..c.branches() {
            let ch = RefineConfig::branch_channels(i, dim);
            let (mut x, mut h, mut w) = (f0.clone(), gh, gw);
            for (j, win) in ch.windows(2).enumerate() {
                let mut d = ConvTransposeDesc::k4s2p1(b, h, w, win[0], win[1]);
                d.relu = false;
                let conv = format!("deconv.deconv.{i}.{}.", 3 * j);
                let bn = format!("deconv.deconv.{i}.{}.", 3 * j + 1);
                let y = ct::conv_transpose2d(&d, &x, &t(&format!("{conv}weight"))?, None);
                let (scale, shift) = batchnorm_scale_shift(
                    &t(&format!("{bn}weight"))?,
                    &t(&format!("{bn}bias"))?,
                    &t(&format!("{bn}running_mean"))?,
                    &t(&format!("{bn}running_var"))?,
                    c.bn_eps,
                );
                x = y
                    .chunks_exact(win[1])
                    .flat_map(|px| {
                        px.iter()
                            .enumerate()
                            .map(|(co, &v)| (v as f64 * scale[co] + shift[co]).max(0.0) as f32)
                            .collect::<Vec<_>>()
                    })
                    .collect();
                (h, w) = (d.out_h(), d.out_w());
            }
            maps.push((x, h, w, *ch.last().unwrap_or(&0)));
        }
        maps.reverse();
        maps.push((f0, gh, gw, dim / 2));
        let od = c.out_dim(dim);
        let nv = vertices.len() / (3 * b);
        let mut feats = vec![0.0f32; b * od];
        let mut off = 0;
        for (m, h, w, ch) in &maps {
            let d = SampleDesc {
                batch: b,
                points: nv,
                h: *h,
                w: *w,
                c: *ch,
                out_stride: od,
                out_off: off,
            };
            vs::sample_max(&d, m, vertices, first.2, c.focal_length as f64, &mut feats);
            off += ch;
        }
        let dec = |n: &str| -> Result<Vec<f32>> {
            Ok(mm::linear(
                &feats,
                &t(&format!("{n}.weight"))?,
                Some(&t(&format!("{n}.bias"))?),
                od,
            ))
        };
        Ok((
            ew::add(first.0, &dec("dec_pose")?),
            ew::add(first.1, &dec("dec_shape")?),
            ew::add(first.2, &dec("dec_cam")?),
        ))
    }
}
