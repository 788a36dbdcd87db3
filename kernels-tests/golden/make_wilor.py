"""Golden cases of kind `wilor`: WiLoR's forward_step (rolpotamias/WiLoR) and its demo's
crop / flip / camera conventions, on a small randomly initialised model with WiLoR's module
structure and state_dict names, and the repository's synthetic MANO stand-in (the real MANO is
licensed). Written for hopgpu from the facts of WiLoR's code, not copied from it.

Run with a Python that has torch, numpy, safetensors and smplx:
    python kernels-tests/golden/make_wilor.py
Computed in float64, stored as float32.
"""
import json
import math
import os
import pickle
import tempfile

import numpy as np
import scipy.ndimage
import smplx
import torch
import torch.nn as nn
import torch.nn.functional as F
from safetensors.numpy import load_file, save_file
from smplx.vertex_ids import vertex_ids

HERE = os.path.dirname(os.path.abspath(__file__))
FOCAL = 5000.0
IMAGE_SIZE = 256
# MANO's 16 joints + 5 fingertips → OpenPose order (WiLoR's mano_wrapper).
OPENPOSE = [0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20]


class Attention(nn.Module):
    def __init__(self, d, heads):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(d, 3 * d)
        self.proj = nn.Linear(d, d)

    def forward(self, x):
        b, n, d = x.shape
        h = self.heads
        q, k, v = self.qkv(x).reshape(b, n, 3, h, d // h).permute(2, 0, 3, 1, 4)
        a = torch.softmax(q @ k.transpose(-1, -2) * (d // h) ** -0.5, dim=-1)
        return self.proj((a @ v).transpose(1, 2).reshape(b, n, d))


class Mlp(nn.Module):
    def __init__(self, d, hidden):
        super().__init__()
        self.fc1 = nn.Linear(d, hidden)
        self.fc2 = nn.Linear(hidden, d)

    def forward(self, x):
        return self.fc2(F.gelu(self.fc1(x)))


class Block(nn.Module):
    def __init__(self, d, heads, ratio):
        super().__init__()
        self.norm1 = nn.LayerNorm(d, eps=1e-6)
        self.attn = Attention(d, heads)
        self.norm2 = nn.LayerNorm(d, eps=1e-6)
        self.mlp = Mlp(d, int(d * ratio))

    def forward(self, x):
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))


class PatchEmbed(nn.Module):
    def __init__(self, d, patch, padding):
        super().__init__()
        self.proj = nn.Conv2d(3, d, patch, stride=patch, padding=padding)


class Backbone(nn.Module):
    """ViT with WiLoR's 18 MANO query tokens (backbone.*)."""

    def __init__(self, c, init_cam):
        super().__init__()
        d = c["dim"]
        self.c = c
        self.patch_embed = PatchEmbed(d, c["patch"], c["padding"])
        gh = (c["img_h"] + 2 * c["padding"] - c["patch"]) // c["patch"] + 1
        gw = (c["img_w"] + 2 * c["padding"] - c["patch"]) // c["patch"] + 1
        self.grid = (gh, gw)
        self.pos_embed = nn.Parameter(0.1 * torch.randn(1, gh * gw + 1, d))
        self.blocks = nn.ModuleList(
            [Block(d, c["heads"], c["mlp_ratio"]) for _ in range(c["depth"])]
        )
        self.last_norm = nn.LayerNorm(d, eps=1e-6)
        self.pose_emb = nn.Linear(6, d)
        self.shape_emb = nn.Linear(10, d)
        self.cam_emb = nn.Linear(3, d)
        self.register_buffer("init_hand_pose", torch.randn(1, 96))
        self.register_buffer("init_betas", 0.5 * torch.randn(1, 10))
        self.register_buffer("init_cam", torch.tensor([init_cam]))
        self.decpose = nn.Linear(d, 6)
        self.decshape = nn.Linear(d, 10)
        self.deccam = nn.Linear(d, 3)

    def forward(self, x):
        b = x.shape[0]
        x = self.patch_embed.proj(x).flatten(2).transpose(1, 2)
        x = x + self.pos_embed[:, 1:] + self.pos_embed[:, :1]
        q = torch.cat(
            [
                self.pose_emb(self.init_hand_pose.reshape(1, 16, 6)),
                self.shape_emb(self.init_betas)[:, None],
                self.cam_emb(self.init_cam)[:, None],
            ],
            1,
        ).expand(b, -1, -1)
        x = torch.cat([q, x], 1)
        for blk in self.blocks:
            x = blk(x)
        x = self.last_norm(x)
        pose = self.decpose(x[:, :16]).reshape(b, -1) + self.init_hand_pose
        betas = self.decshape(x[:, 16]) + self.init_betas
        cam = self.deccam(x[:, 17]) + self.init_cam
        gh, gw = self.grid
        feat = x[:, 18:].reshape(b, gh, gw, -1).permute(0, 3, 1, 2)
        return pose, betas, cam, feat


def deconv_stack(channels):
    layers = []
    for cin, cout in zip(channels[:-1], channels[1:]):
        layers += [
            nn.ConvTranspose2d(cin, cout, 4, stride=2, padding=1, bias=False),
            nn.BatchNorm2d(cout),
            nn.ReLU(),
        ]
    return nn.Sequential(*layers)


class DeConvNet(nn.Module):
    def __init__(self, d, upscale):
        super().__init__()
        self.first_conv = nn.Sequential(nn.Conv2d(d, d // 2, 1))
        chans = [[d // 2, d // 4], [d // 2, d // 4, d // 8], [d // 2, d // 4, d // 8, d // 8]]
        self.deconv = nn.ModuleList(
            [deconv_stack(chans[i]) for i in range(int(math.log2(upscale)) + 1)]
        )

    def forward(self, x):
        f0 = self.first_conv(x)
        return [m(f0) for m in self.deconv][::-1] + [f0]


STATS = []


def rot6d_to_rotmat(x):
    """WiLoR's convention: the six numbers are two columns, one after the other."""
    x = x.reshape(-1, 2, 3).transpose(1, 2)
    b1 = F.normalize(x[:, :, 0], dim=1)
    a2 = x[:, :, 1]
    b2 = F.normalize(a2 - (b1 * a2).sum(1, keepdim=True) * b1, dim=1)
    return torch.stack([b1, b2, torch.cross(b1, b2, dim=1)], dim=-1)


def project(points, cam, res):
    """WiLoR's camera at resolution `res`: t = (tx, ty, 2f/(res·s + 1e-9)), focal f/res."""
    t = torch.stack([cam[:, 1], cam[:, 2], 2 * FOCAL / (res * cam[:, 0] + 1e-9)], -1)
    p = points + t[:, None]
    return (FOCAL / res) * p[..., :2] / p[..., 2:], t


class RefineNet(nn.Module):
    def __init__(self, d, upscale):
        super().__init__()
        self.deconv = DeConvNet(d, upscale)
        maps = d // 8 + d // 4 + d // 2
        self.dec_pose = nn.Linear(maps, 96)
        self.dec_cam = nn.Linear(maps, 3)
        self.dec_shape = nn.Linear(maps, 10)

    def forward(self, feat, verts, cam, pose, betas):
        feats = []
        for m in self.deconv(feat):
            h, w = m.shape[2:]
            uv, _ = project(verts, cam, h)
            grid = torch.stack([uv[..., 0] / (w - 1) * 2 - 1, uv[..., 1] / (h - 1) * 2 - 1], -1)
            s = F.grid_sample(m, grid[:, :, None], mode="bilinear", padding_mode="zeros",
                              align_corners=True)[..., 0]
            feats.append(s.max(dim=2).values)
            STATS.append((h, w, float((uv[..., 0].gt(0) & uv[..., 0].lt(w - 1) & uv[..., 1].gt(0)
                                       & uv[..., 1].lt(h - 1)).double().mean())))
        f = torch.cat(feats, -1)
        return pose + self.dec_pose(f), betas + self.dec_shape(f), cam + self.dec_cam(f)


class Wilor(nn.Module):
    def __init__(self, c, init_cam, mano):
        super().__init__()
        self.backbone = Backbone(c["backbone"], init_cam)
        self.refine_net = RefineNet(c["backbone"]["dim"], c["refine"]["upscale"])
        self.mano_layer = [mano]  # not a submodule: its buffers are not WiLoR's weights here

    def mano(self, pose6d, betas):
        b = pose6d.shape[0]
        r = rot6d_to_rotmat(pose6d).reshape(b, 16, 3, 3)
        out = self.mano_layer[0](global_orient=r[:, :1], hand_pose=r[:, 1:], betas=betas)
        tips = out.vertices[:, list(vertex_ids["mano"].values())]
        joints = torch.cat([out.joints, tips], 1)[:, OPENPOSE]
        return r, out.vertices, joints

    def forward(self, img):
        cut = (img.shape[3] - self.backbone.c["img_w"]) // 2
        pose0, betas0, cam0, feat = self.backbone(img[:, :, :, cut:img.shape[3] - cut])
        _, v0, _ = self.mano(pose0, betas0)
        pose, betas, cam = self.refine_net(feat, v0, cam0, pose0, betas0)
        r, verts, joints = self.mano(pose, betas)
        kp2d, cam_t = project(joints, cam, img.shape[2])
        return dict(pred_cam=cam, pred_cam_t=cam_t, rotations=r, betas=betas,
                    pred_vertices=verts, pred_keypoints_3d=joints, pred_keypoints_2d=kp2d,
                    first_hand_pose=pose0, first_betas=betas0, first_cam=cam0)


def synthetic_mano_layer(tmp):
    """smplx's MANOLayer on the repository's synthetic MANO (the `mano` golden case's)."""
    m = load_file(os.path.join(HERE, "mano_full_flat.safetensors"))
    w = {k[len("weights."):]: v.astype(np.float64) for k, v in m.items() if k.startswith("weights.")}
    w["f"] = w["f"].astype(np.int64)
    kt = w["kintree_table"].astype(np.int64)
    w["kintree_table"] = kt
    with open(os.path.join(tmp, "MANO_RIGHT.pkl"), "wb") as fh:
        pickle.dump(w, fh)
    layer = smplx.MANOLayer(model_path=tmp, is_rhand=True, use_pca=False, flat_hand_mean=True,
                            dtype=torch.float64)
    mano = {f"mano.{k}": v.astype(np.float32) for k, v in w.items()}
    return layer, mano


def crop_like_wilor(img, box, right, side=IMAGE_SIZE, rescale=2.0):
    """ViTDetDataset + generate_image_patch_cv2 in exact arithmetic: the bilinear warp that
    cv2.warpAffine(INTER_LINEAR, BORDER_CONSTANT 0) approximates with 5-bit weights; each tap
    outside the image reads 0. Left hands: the image mirrored, centre x → W − 1 − x. Before a
    large crop (size / side / 2 > 1.1) the whole image is blurred as ViTDetDataset does with
    skimage's gaussian(sigma, channel_axis=2, preserve_range=True), which is scipy's
    gaussian_filter with sigma 0 on the channel axis, mode 'nearest', truncate 4."""
    h, w, _ = img.shape
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    size = rescale * max(box[2] - box[0], box[3] - box[1])
    factor = size / side / 2
    img = img.astype(np.float64)
    if factor > 1.1:
        sigma = (factor - 1) / 2
        img = scipy.ndimage.gaussian_filter(img, sigma=(sigma, sigma, 0), mode="nearest",
                                            truncate=4.0)
    IMAGE_SIZE = side
    if not right:
        img = img[:, ::-1]
        cx = w - cx - 1
    s = size / IMAGE_SIZE
    o = np.arange(IMAGE_SIZE, dtype=np.float64)
    sx = cx + (o - IMAGE_SIZE / 2) * s
    sy = cy + (o - IMAGE_SIZE / 2) * s
    x0, y0 = np.floor(sx).astype(int), np.floor(sy).astype(int)
    fx, fy = sx - x0, sy - y0

    def tap(yy, xx):
        ok = (yy[:, None] >= 0) & (yy[:, None] < h) & (xx[None] >= 0) & (xx[None] < w)
        v = img[np.clip(yy, 0, h - 1)[:, None], np.clip(xx, 0, w - 1)[None]].astype(np.float64)
        return v * ok[..., None]

    top = tap(y0, x0) * (1 - fx)[None, :, None] + tap(y0, x0 + 1) * fx[None, :, None]
    bot = tap(y0 + 1, x0) * (1 - fx)[None, :, None] + tap(y0 + 1, x0 + 1) * fx[None, :, None]
    patch = top * (1 - fy)[:, None, None] + bot * fy[:, None, None]
    mean = 255 * np.array([0.485, 0.456, 0.406])
    std = 255 * np.array([0.229, 0.224, 0.225])
    return ((patch - mean) / std).transpose(2, 0, 1), [cx if right else w - cx - 1, cy], size


def case(name, seed, batch, init_cam, image=None, note="", side=256):
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    config = {
        "backbone": {"img_h": side, "img_w": side * 3 // 4, "patch": 16, "padding": 2, "dim": 64,
                     "depth": 2, "heads": 4, "mlp_ratio": 4.0, "eps": 1e-6,
                     "mano_tokens": True, "num_hand_joints": 15},
        "refine": {"upscale": 3, "bn_eps": 1e-5, "npose": 96, "focal_length": FOCAL},
        "image_size": side,
    }
    with tempfile.TemporaryDirectory() as tmp:
        layer, mano = synthetic_mano_layer(tmp)
        model = Wilor(config, init_cam, layer)
        with torch.no_grad():
            for m in model.modules():
                if isinstance(m, nn.BatchNorm2d):
                    m.weight.uniform_(0.5, 1.5)
                    m.bias.uniform_(-0.3, 0.3)
                    m.running_mean.uniform_(-0.2, 0.2)
                    m.running_var.uniform_(0.5, 2.0)
        model.eval()
        weights = {k: v.detach().float().numpy() for k, v in model.state_dict().items()
                   if not k.endswith("num_batches_tracked")}
        model = model.double()
        inputs = {}
        if image is not None:
            img, boxes, right = image
            crops, centers, sizes = zip(*[crop_like_wilor(img, b, r, side)
                                          for b, r in zip(boxes, right)])
            x = np.stack(crops)
            inputs.update({"image": img.astype(np.float32), "boxes": np.array(boxes, np.float32),
                           "right": np.array(right, np.float32)})
        else:
            x = rng.uniform(-2, 2, size=(batch, 3, side, side))
        # float32 inputs, computed in float64
        x = torch.from_numpy(x.astype(np.float32)).double()
        with torch.no_grad():
            out = model(x)
        expected = {k: v.numpy() for k, v in out.items()}
        if image is not None:
            expected["crops"] = x.numpy()
            img_h, img_w = img.shape[:2]
            m = 2 * np.array(right, np.float64) - 1
            cam = expected["pred_cam"].copy()
            cam[:, 1] *= m
            focal = FOCAL / side * max(img_w, img_h)
            c = np.array(centers)
            bs = np.array(sizes) * cam[:, 0] + 1e-9
            expected["frame_cam_t"] = np.stack([2 * (c[:, 0] - img_w / 2) / bs + cam[:, 1],
                                                2 * (c[:, 1] - img_h / 2) / bs + cam[:, 2],
                                                2 * focal / bs], -1)
            v = expected["pred_vertices"].copy()
            v[..., 0] *= m[:, None]
            expected["frame_vertices"] = v
            j = expected["pred_keypoints_3d"].copy()
            j[..., 0] *= m[:, None]
            expected["frame_keypoints_3d"] = j
    tensors = {f"weights.{k}": v for k, v in weights.items()}
    tensors.update(mano)
    tensors.update({f"input.{k}": v for k, v in inputs.items()})
    if image is None:
        tensors["input.crops"] = x.float().numpy()
    tensors.update({f"expected.{k}": np.ascontiguousarray(v, dtype=np.float32)
                    for k, v in expected.items()})
    meta = {
        "kind": "wilor",
        "config": json.dumps(config),
        "provenance": f"torch {torch.__version__}, smplx {getattr(smplx, '__version__', '0.1.28')}"
                      f", numpy {np.__version__}; kernels-tests/golden/make_wilor.py seed {seed}"
                      + (f"; {note}" if note else ""),
        "tolerance": "1e-4",
    }
    save_file(tensors, os.path.join(HERE, f"{name}.safetensors"), metadata=meta)
    print(name, "fraction of vertices inside each map:", [(h, w, round(f, 3)) for h, w, f in STATS])
    STATS.clear()


if __name__ == "__main__":
    rng = np.random.default_rng(7)
    img = rng.integers(0, 256, size=(240, 320, 3)).astype(np.uint8)
    # Smooth it a little so the crops are not pure noise.
    img = ((img.astype(np.float64) + np.roll(img, 1, 0) + np.roll(img, 1, 1)) / 3).astype(np.uint8)
    # A right hand and a left hand (mirrored crop) in one batch; one box reaches past the border.
    boxes = [[100.0, 60.0, 170.5, 150.0], [10.0, 150.0, 90.0, 230.0]]
    case("wilor_left_right_batch2", 11, 2, [40.0, 0.3, 0.25], (img, boxes, [1.0, 0.0]),
         "crops from input.image with the demo's conventions (rescale 2.0); init_cam s = 40 so "
         "that the projected vertices spread over the feature maps")
    case("wilor_crops64_batch3", 12, 3, [1.0, 0.05, -0.05], None,
         "random 64-pixel crops (a 4 x 3 token grid), init_cam s = 1: the vertices project "
         "within a pixel of the maps' top-left corner, as WiLoR's refinement camera puts them at "
         "any s of order 1-10 (a trained model's), so the zero padding's partial taps are tested",
         side=64)
    # 64-pixel crops of the same image: every box is large for them, so WiLoR blurs the image
    # first (sigma 0.20, 0.13 and 0.90 px: radii 1, 1 and 4), the left one mirrored.
    boxes = [[100.0, 60.0, 170.5, 150.0], [10.0, 150.0, 90.0, 230.0], [40.0, 20.0, 200.0, 200.0]]
    case("wilor_antialias_batch3", 13, 3, [40.0, 0.3, 0.25], (img, boxes, [1.0, 0.0, 1.0]),
         "64-pixel crops from input.image, each after WiLoR's anti-aliasing blur (scipy "
         "gaussian_filter, mode nearest, truncate 4)", side=64)
