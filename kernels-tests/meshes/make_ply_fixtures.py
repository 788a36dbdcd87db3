#!/usr/bin/env python3
"""Writes the PLY fixtures of kernels-tests/ply.rs (run from the repository root):

    python3 kernels-tests/meshes/make_ply_fixtures.py

Needs numpy and trimesh (PyPI); the tests do not. The meshes are trimesh's icosphere.
* sphere_binary.ply: trimesh's binary little-endian export, with vertex colours (as WiLoR's
  `{side}_hand_posed_mesh.ply` are written by trimesh).
* sphere_ascii.ply: trimesh's ASCII export.
* quads_big_endian.ply: hand-written big-endian file with double coordinates, normals, a
  `uint vertex_index` list with quads, and an extra element after the faces.
* expected.json: vertices and triangles of each.
"""
import json, os, struct

import numpy as np
import trimesh

HERE = os.path.dirname(os.path.abspath(__file__))
m = trimesh.creation.icosphere(subdivisions=1)
m.visual.vertex_colors = np.tile([200, 100, 50, 255], (len(m.vertices), 1))
with open(os.path.join(HERE, "sphere_binary.ply"), "wb") as f:
    f.write(m.export(file_type="ply"))
with open(os.path.join(HERE, "sphere_ascii.ply"), "wb") as f:
    f.write(m.export(file_type="ply", encoding="ascii"))
back = trimesh.load(os.path.join(HERE, "sphere_binary.ply"), process=False)

verts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 1.0]], dtype=np.float64)
quads = [[0, 1, 2, 3], [0, 1, 4]]
head = (
    "ply\nformat binary_big_endian 1.0\ncomment made by make_ply_fixtures.py\n"
    f"element vertex {len(verts)}\nproperty double x\nproperty double y\nproperty double z\n"
    "property float nx\nproperty float ny\nproperty float nz\n"
    f"element face {len(quads)}\nproperty uchar flags\nproperty list uchar uint vertex_index\n"
    "element edge 1\nproperty int vertex1\nproperty int vertex2\nend_header\n"
).encode()
body = b""
for v in verts:
    body += struct.pack(">3d3f", *v, 0.0, 0.0, 1.0)
for q in quads:
    body += struct.pack(">BB", 7, len(q)) + struct.pack(f">{len(q)}I", *q)
body += struct.pack(">2i", 0, 1)
with open(os.path.join(HERE, "quads_big_endian.ply"), "wb") as f:
    f.write(head + body)
expected = {
    "sphere": {"vertices": back.vertices.astype(np.float32).astype(np.float64).ravel().tolist(),
               "faces": back.faces.ravel().tolist()},
    "quads": {"vertices": verts.ravel().tolist(), "faces": [0, 1, 2, 0, 2, 3, 0, 1, 4]},
}
with open(os.path.join(HERE, "expected.json"), "w") as f:
    json.dump(expected, f)
print("PLY fixtures written to", HERE)
