#!/usr/bin/env python3
"""How examples/infer/sample.png was made: the synthetic stand-in hand (mean pose) and the
procedural mug, flat-shaded over a plain background. Not needed at run time.

    cargo run --release --example hand && cargo run --release --example objects
    pip install numpy pillow && python3 examples/infer/make_sample.py
"""
import numpy as np
from PIL import Image, ImageDraw


def load(p):
    v, f = [], []
    for line in open(p):
        t = line.split()
        if t and t[0] == "v":
            v.append([float(x) for x in t[1:4]])
        if t and t[0] == "f":
            f.append([int(x.split("/")[0]) - 1 for x in t[1:4]])
    return np.array(v), np.array(f)


hv, hf = load("out/hand/hand_mean.obj")  # already in a camera frame (z ≈ 0.45 m)
hv = hv + np.array([-0.045, 0.02, 0.0])
mv, mf = load("out/objects/mug.obj")  # canonical: y up; camera: y down
a = 0.5
rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
mv = (mv - np.array([0, 0.05, 0])) @ (np.diag([1, -1, -1]) @ rot).T + np.array([0.05, 0.03, 0.47])
W = H = 256
f, c = 520.0, 128.0
img = Image.new("RGB", (W, H))
px = img.load()
for y in range(H):
    t = y / H
    for x in range(W):
        px[x, y] = (int(90 + 60 * t), int(80 + 50 * t), int(70 + 40 * t)) if y > 150 else (int(200 - 40 * t), int(205 - 40 * t), int(210 - 30 * t))
draw = ImageDraw.Draw(img)
tris = []
for v, fc, col in [(hv, hf, (224, 178, 150)), (mv, mf, (70, 110, 170))]:
    p = v[fc]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    cen = p.mean(1)
    shade = 0.3 + 0.7 * np.abs((n * cen).sum(1) / (np.linalg.norm(n, axis=1) * np.linalg.norm(cen, axis=1) + 1e-12))
    tris += [(cen[i, 2], p[i], shade[i], col) for i in range(len(fc))]
tris.sort(key=lambda t: -t[0])  # painter's algorithm: far to near
for _, p, s, col in tris:
    draw.polygon([(f * q[0] / q[2] + c, f * q[1] / q[2] + c) for q in p], fill=tuple(int(ch * s) for ch in col))
img.save("examples/infer/sample.png", optimize=True)
