"""Writes the name-map fixtures of kernels-tests/namemap.rs (small, seeded).

Run with a Python that has torch and safetensors:
    python kernels-tests/namemap/make_fixtures.py

Each upstream-named checkpoint (written by torch.save, as its upstream writes it) has a twin
holding what the name map must produce from it, under hopgpu's names, written by
safetensors.torch.save_file. The twins are made here from the upstream tensors by the
conversions the upstream projects document (transformers' convert_dinov2_to_hf: qkv rows cut
into query | key | value, w12 → weights_in as is, ls1.gamma → layer_scale1.lambda1, ...), not
by hopgpu's code.

* dinov2_hub_swiglu.pth — a torch-hub DinoVisionTransformer state_dict with HOPformer `tiny`'s
  object-backbone sizes (D 48, 2 blocks, 4 heads, patch 14, image 56, SwiGLU hidden 128), float32;
  twin dinov2_hub_swiglu.hf.safetensors (transformers Dinov2Model names).
* dinov2_hub_chunked_mlp_bf16.pth — the hub's chunked layout (block_chunks = 2: `blocks.C.N.`),
  a GELU MLP, 2 register tokens, D 32, 2 heads, bfloat16 (mask_token float16); twin
  dinov2_hub_chunked_mlp_bf16.hf.safetensors.
* wilor_final_tiny.ckpt — a Lightning checkpoint laid out as WiLoR's wilor_final.ckpt: backbone.*
  with WilorVitConfig::tiny()'s sizes (WILOR.md's table), refine_net.* with BatchNorm (int64
  num_batches_tracked), discriminator.*, mano.* (an int64 faces buffer) and `initialized`;
  twins wilor_final_tiny.hopformer.safetensors (backbone.* under hand_backbone.) and
  wilor_final_tiny.standalone.safetensors (backbone.* and refine_net.* as they are, step counters
  left out).
* jointtransformer_tiny.ckpt — a Lightning checkpoint laid out as JointTransformer's
  TransformerSFWrapper: model.backbone.model.* = the hub DINOv2 above, model.head.* from torch
  modules of HandTransformer's structure (queries per_joint; widths of HOPformer `tiny`'s head:
  decoder 32 wide, 4 heads, FFN 64, 2 layers, norm_first), model.mano_r/mano_l.* and
  mano_r/mano_l.* (smplx-MANO-like buffers, an int64 one among them); twin
  jointtransformer_tiny.hopformer.safetensors (object_backbone.*, head.w_o.*,
  head.decoder.layers.*).
"""
import os
from collections import OrderedDict

import torch
from safetensors.torch import save_file

HERE = os.path.dirname(os.path.abspath(__file__))
torch.manual_seed(20240612)
g = torch.Generator().manual_seed(20240612)


def rnd(*shape, dtype=torch.float32, scale=0.2):
    return (torch.randn(*shape, generator=g) * scale).to(dtype)


def out(name):
    return os.path.join(HERE, name)


def twin(name, tensors):
    save_file({k: v.detach().clone().contiguous() for k, v in tensors.items()}, out(name))


def hub_dinov2(d, depth, heads, patch, image, ffn, swiglu_hidden=None, registers=0, chunks=0, dtype=torch.float32):
    """A torch-hub DinoVisionTransformer state_dict (names and shapes of vision_transformer.py)."""
    assert d % heads == 0
    grid = image // patch
    sd = OrderedDict()
    sd["cls_token"] = rnd(1, 1, d, dtype=dtype)
    sd["pos_embed"] = rnd(1, 1 + grid * grid, d, dtype=dtype)
    if registers:
        sd["register_tokens"] = rnd(1, registers, d, dtype=dtype)
    sd["mask_token"] = rnd(1, d, dtype=dtype)
    sd["patch_embed.proj.weight"] = rnd(d, 3, patch, patch, dtype=dtype, scale=0.05)
    sd["patch_embed.proj.bias"] = rnd(d, dtype=dtype)
    chunk = depth // chunks if chunks else None
    for i in range(depth):
        b = f"blocks.{i // chunk}.{i}." if chunks else f"blocks.{i}."
        sd[b + "norm1.weight"] = 1 + rnd(d, dtype=dtype)
        sd[b + "norm1.bias"] = rnd(d, dtype=dtype)
        sd[b + "attn.qkv.weight"] = rnd(3 * d, d, dtype=dtype)
        sd[b + "attn.qkv.bias"] = rnd(3 * d, dtype=dtype)
        sd[b + "attn.proj.weight"] = rnd(d, d, dtype=dtype)
        sd[b + "attn.proj.bias"] = rnd(d, dtype=dtype)
        sd[b + "ls1.gamma"] = rnd(d, dtype=dtype)
        sd[b + "norm2.weight"] = 1 + rnd(d, dtype=dtype)
        sd[b + "norm2.bias"] = rnd(d, dtype=dtype)
        if swiglu_hidden:
            sd[b + "mlp.w12.weight"] = rnd(2 * swiglu_hidden, d, dtype=dtype)
            sd[b + "mlp.w12.bias"] = rnd(2 * swiglu_hidden, dtype=dtype)
            sd[b + "mlp.w3.weight"] = rnd(d, swiglu_hidden, dtype=dtype)
            sd[b + "mlp.w3.bias"] = rnd(d, dtype=dtype)
        else:
            sd[b + "mlp.fc1.weight"] = rnd(ffn, d, dtype=dtype)
            sd[b + "mlp.fc1.bias"] = rnd(ffn, dtype=dtype)
            sd[b + "mlp.fc2.weight"] = rnd(d, ffn, dtype=dtype)
            sd[b + "mlp.fc2.bias"] = rnd(d, dtype=dtype)
        sd[b + "ls2.gamma"] = rnd(d, dtype=dtype)
    sd["norm.weight"] = 1 + rnd(d, dtype=dtype)
    sd["norm.bias"] = rnd(d, dtype=dtype)
    return sd


def to_hf(sd, d, depth, chunks=0):
    """transformers' Dinov2Model names for a hub state_dict, as convert_dinov2_to_hf renames."""
    hf = OrderedDict()
    plain = {
        "cls_token": "embeddings.cls_token",
        "mask_token": "embeddings.mask_token",
        "pos_embed": "embeddings.position_embeddings",
        "register_tokens": "embeddings.register_tokens",
        "patch_embed.proj.weight": "embeddings.patch_embeddings.projection.weight",
        "patch_embed.proj.bias": "embeddings.patch_embeddings.projection.bias",
        "norm.weight": "layernorm.weight",
        "norm.bias": "layernorm.bias",
    }
    for k, v in plain.items():
        if k in sd:
            hf[v] = sd[k]
    for i in range(depth):
        b = f"blocks.{i // (depth // chunks)}.{i}." if chunks else f"blocks.{i}."
        e = f"encoder.layer.{i}."
        qkv_w, qkv_b = sd[b + "attn.qkv.weight"], sd[b + "attn.qkv.bias"]
        for j, n in enumerate(["query", "key", "value"]):
            hf[e + f"attention.attention.{n}.weight"] = qkv_w[j * d : (j + 1) * d, :]
            hf[e + f"attention.attention.{n}.bias"] = qkv_b[j * d : (j + 1) * d]
        rename = {
            "norm1.weight": "norm1.weight",
            "norm1.bias": "norm1.bias",
            "norm2.weight": "norm2.weight",
            "norm2.bias": "norm2.bias",
            "attn.proj.weight": "attention.output.dense.weight",
            "attn.proj.bias": "attention.output.dense.bias",
            "ls1.gamma": "layer_scale1.lambda1",
            "ls2.gamma": "layer_scale2.lambda1",
            "mlp.w12.weight": "mlp.weights_in.weight",
            "mlp.w12.bias": "mlp.weights_in.bias",
            "mlp.w3.weight": "mlp.weights_out.weight",
            "mlp.w3.bias": "mlp.weights_out.bias",
            "mlp.fc1.weight": "mlp.fc1.weight",
            "mlp.fc1.bias": "mlp.fc1.bias",
            "mlp.fc2.weight": "mlp.fc2.weight",
            "mlp.fc2.bias": "mlp.fc2.bias",
        }
        for k, v in rename.items():
            if b + k in sd:
                hf[e + v] = sd[b + k]
    assert len(hf) == len(sd) + 4 * depth, (len(hf), len(sd))  # each qkv pair became three
    return hf


# 1. HOPformer tiny's object backbone, SwiGLU, float32.
hub = hub_dinov2(48, 2, 4, 14, 56, None, swiglu_hidden=128)
torch.save(hub, out("dinov2_hub_swiglu.pth"))
twin("dinov2_hub_swiglu.hf.safetensors", to_hf(hub, 48, 2))

# 2. Chunked blocks, GELU MLP, registers, bfloat16 (one float16 tensor among them).
hub2 = hub_dinov2(32, 2, 2, 14, 42, 128, registers=2, chunks=2, dtype=torch.bfloat16)
hub2["mask_token"] = hub2["mask_token"].to(torch.float16)
assert "blocks.0.0.norm1.weight" in hub2 and "blocks.1.1.attn.qkv.weight" in hub2
torch.save(hub2, out("dinov2_hub_chunked_mlp_bf16.pth"))
twin("dinov2_hub_chunked_mlp_bf16.hf.safetensors", to_hf(hub2, 32, 2, chunks=2))

# 3. WiLoR's checkpoint layout, backbone at WilorVitConfig::tiny() (64 × 48 input, patch 16,
#    padding 2 → 4 × 3 grid; D 32, 2 blocks, MLP 128; MANO query tokens).
d, depth, tokens, hidden = 32, 2, 4 * 3, 128
bb = OrderedDict()
bb["patch_embed.proj.weight"] = rnd(d, 3, 16, 16, scale=0.05)
bb["patch_embed.proj.bias"] = rnd(d)
bb["pos_embed"] = rnd(1, tokens + 1, d)
for i in range(depth):
    b = f"blocks.{i}."
    for n, s in [("norm1.weight", (d,)), ("norm1.bias", (d,)), ("attn.qkv.weight", (3 * d, d)),
                 ("attn.qkv.bias", (3 * d,)), ("attn.proj.weight", (d, d)), ("attn.proj.bias", (d,)),
                 ("norm2.weight", (d,)), ("norm2.bias", (d,)), ("mlp.fc1.weight", (hidden, d)),
                 ("mlp.fc1.bias", (hidden,)), ("mlp.fc2.weight", (d, hidden)), ("mlp.fc2.bias", (d,))]:
        bb[b + n] = rnd(*s)
for n, s in [("last_norm.weight", (d,)), ("last_norm.bias", (d,)), ("pose_emb.weight", (d, 6)),
             ("pose_emb.bias", (d,)), ("shape_emb.weight", (d, 10)), ("shape_emb.bias", (d,)),
             ("cam_emb.weight", (d, 3)), ("cam_emb.bias", (d,)), ("init_hand_pose", (1, 96)),
             ("init_betas", (1, 10)), ("init_cam", (1, 3)), ("decpose.weight", (6, d)),
             ("decpose.bias", (6,)), ("decshape.weight", (10, d)), ("decshape.bias", (10,)),
             ("deccam.weight", (3, d)), ("deccam.bias", (3,))]:
    bb[n] = rnd(*s)
# A refinement head with the kinds of modules RefineNet has (conv, BatchNorm, transposed conv,
# Linear decoders) — the map keeps refine_net.* whatever it holds.
refine = torch.nn.ModuleDict({
    "deconv": torch.nn.Sequential(torch.nn.ConvTranspose2d(d, 8, 4, 2, 1, bias=False), torch.nn.BatchNorm2d(8)),
    "dec_pose": torch.nn.Linear(8 + 4, 96),
    "dec_shape": torch.nn.Linear(8 + 4, 10),
    "dec_cam": torch.nn.Linear(8 + 4, 3),
})
refine["deconv"][1].running_mean.copy_(rnd(8))
refine["deconv"][1].num_batches_tracked.fill_(12345)
disc = torch.nn.Sequential(torch.nn.Linear(9, 4), torch.nn.ReLU(), torch.nn.Linear(4, 1))
sd = OrderedDict()
sd.update({"backbone." + k: v for k, v in bb.items()})
sd.update({"refine_net." + k: v for k, v in refine.state_dict().items()})
sd.update({"discriminator." + k: v for k, v in disc.state_dict().items()})
sd["mano.shapedirs"] = rnd(5, 3, 10)
sd["mano.faces_tensor"] = torch.tensor([[0, 1, 2], [2, 3, 0]], dtype=torch.int64)
sd["initialized"] = torch.tensor(True)
assert sd["refine_net.deconv.1.num_batches_tracked"].dtype == torch.int64
torch.save({"epoch": 3, "global_step": 777, "pytorch-lightning_version": "2.1.0", "state_dict": sd},
           out("wilor_final_tiny.ckpt"))
twin("wilor_final_tiny.hopformer.safetensors", {"hand_backbone." + k: v for k, v in bb.items()})
twin("wilor_final_tiny.standalone.safetensors",
     {k: v for k, v in sd.items()
      if (k.startswith("backbone.") or k.startswith("refine_net.")) and not k.endswith("num_batches_tracked")})

# 4. JointTransformer's layout: hub DINOv2 (the one of fixture 1) and HandTransformer's modules.
width, nhead, ffn, layers, feat = 32, 4, 64, 2, 48
layer = torch.nn.TransformerDecoderLayer(d_model=width, nhead=nhead, dim_feedforward=ffn,
                                         norm_first=True, batch_first=True)
head = torch.nn.Module()
head.decoder = torch.nn.TransformerDecoder(layer, num_layers=layers)
head.feature_mapping = torch.nn.Linear(feat, width)
head.embedding = torch.nn.Parameter(torch.randn(39, width, generator=g))
for n, o in [("pose_r_head", 6), ("root_r_head", 3), ("shape_r_head", 10), ("pose_l_head", 6),
             ("root_l_head", 3), ("shape_l_head", 10), ("rot_o_head", 3), ("root_o_head", 3),
             ("radian_o_head", 1)]:
    setattr(head, n, torch.nn.Linear(width, o))
with torch.no_grad():
    for p in head.parameters():
        p.copy_(torch.randn(p.shape, generator=g) * 0.1)
head_sd = head.state_dict()
assert "decoder.layers.1.multihead_attn.in_proj_weight" in head_sd and "decoder.norm.weight" not in head_sd


def mano_like():
    return OrderedDict([("betas", torch.zeros(1, 10)), ("shapedirs", rnd(7, 3, 10)),
                        ("faces_tensor", torch.tensor([[0, 1, 2]], dtype=torch.int64)),
                        ("parents", torch.tensor([-1, 0, 1], dtype=torch.int64))])


sd = OrderedDict()
sd.update({"model.backbone.model." + k: v for k, v in hub.items()})
sd.update({"model.head." + k: v for k, v in head_sd.items()})
for side in ["mano_r", "mano_l"]:
    sd.update({f"model.{side}.mano.{k}": v for k, v in mano_like().items()})
    sd.update({f"{side}.{k}": v for k, v in mano_like().items()})
torch.save({"epoch": 1, "state_dict": sd}, out("jointtransformer_tiny.ckpt"))
mapped = {"object_backbone." + k: v for k, v in to_hf(hub, 48, 2).items()}
mapped["head.w_o.weight"] = head_sd["feature_mapping.weight"]
mapped["head.w_o.bias"] = head_sd["feature_mapping.bias"]
mapped.update({"head." + k: v for k, v in head_sd.items() if k.startswith("decoder.layers.")})
twin("jointtransformer_tiny.hopformer.safetensors", mapped)
print("wrote", sorted(f for f in os.listdir(HERE) if not f.endswith(".py")))
