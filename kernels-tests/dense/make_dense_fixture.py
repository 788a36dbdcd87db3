#!/usr/bin/env python3
"""Writes kernels-tests/dense/trimesh_edges.json: the dense 3106-vertex hand's numbering as
trimesh computes it, for the test that hopgpu's dense hand is EPIC-Contact's. Run from the
repository root after `cargo run --release --example hand` (which writes the synthetic right
hand, out/hand/hand_flat.obj):

    python3 kernels-tests/dense/make_dense_fixture.py

Needs numpy and trimesh (PyPI); the tests do not. The hand's 1538 open faces are the OBJ's
first 1538; the seal is published EC-fit's for the right hand, typed here from its
src/constants.py (not taken from hopgpu), appended after them as EC-fit does; then
`trimesh.remesh.subdivide`. Each of the 2328 new vertices is matched to the edge whose
midpoint it is, giving the edge list in trimesh's order.
"""
import json, os

import numpy as np
import trimesh

HERE = os.path.dirname(os.path.abspath(__file__))
SEAL_RIGHT = [(79, 78, 214), (92, 38, 122), (108, 79, 215), (117, 119, 279), (118, 117, 279),
              (118, 239, 122), (119, 120, 108), (121, 214, 78), (214, 215, 79), (215, 119, 108),
              (215, 279, 119), (234, 92, 122), (239, 234, 122), (279, 239, 118)]
# hopgpu's earlier strip triangulation of the same rim, to count what it numbered differently.
STRIP = [(92, 38, 234), (234, 38, 239), (38, 122, 239), (239, 122, 279), (122, 118, 279),
         (279, 118, 215), (118, 117, 215), (215, 117, 214), (117, 119, 214), (214, 119, 121),
         (119, 120, 121), (121, 120, 78), (120, 108, 78), (78, 108, 79)]

mesh = trimesh.load("out/hand/hand_flat.obj", process=False)
v = np.asarray(mesh.vertices, dtype=np.float64)
open_faces = np.asarray(mesh.faces)[:1538]


def numbering(seal):
    faces = np.vstack([open_faces, np.array(seal)])
    dv, _ = trimesh.remesh.subdivide(v, faces)
    assert len(dv) == 3106, len(dv)
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    edges = np.unique(edges, axis=0)
    mid = {tuple(np.round(v[e].mean(axis=0), 12)): (int(e[0]), int(e[1])) for e in edges}
    return [mid[tuple(np.round(p, 12))] for p in dv[778:]]


ours = numbering(SEAL_RIGHT)
strip = numbering(STRIP)
differ = sum(a != b for a, b in zip(ours, strip))
with open(os.path.join(HERE, "trimesh_edges.json"), "w") as f:
    json.dump({"edges": ours, "strip_seal_midpoints_differing": differ}, f)
print(f"{len(ours)} midpoints; the strip seal numbers {differ} of them differently")
