#!/usr/bin/env python3
"""Writes the pickle fixtures of kernels-tests/pickle.rs (run from the repository root):

    python3 kernels-tests/pickles/make_fixtures.py

Needs numpy, scipy and safetensors (PyPI); the tests do not. Every file is made here from
random numbers or from the repository's own synthetic golden MANO case: no licensed data.

* values_p{0,2,4,5}.pkl: containers, numbers, strings, bytes, shared references, and numpy
  arrays of many dtypes (big-endian, Fortran order, 0-d scalars) with each protocol.
* expected_values.json: what the reader must find in them.
* chumpy_scipy_py2.pkl: a dict like MANO's pickle, as Python 2 writes it (protocol 2, byte
  strings as BINSTRING): chumpy-like `chumpy.ch.Ch` objects holding arrays in `x`, a real
  scipy CSC matrix, and `copy_reg._reconstructor` objects as protocols 0/1 write them.
* mano_like.pkl: the golden synthetic MANO model (kernels-tests/golden/mano_full_flat) in the
  official MANO pickle's layout — chumpy arrays, a scipy CSC `J_regressor`, plain arrays.
* not_allowed.pkl: a pickle that calls `os.system` (the reader must refuse it by name).
* wilor_output.pkl / expected_wilor.json: random hands in the layout and types of WiLoR's
  output as EC-fit's inputs carry it, and the MANO parameters EC-fit derives from them.
"""
import io, json, os, pickle, struct, sys, types

import numpy as np
import scipy.sparse
from safetensors.numpy import load_file

HERE = os.path.dirname(os.path.abspath(__file__))

# A chumpy stand-in: a class named chumpy.ch.Ch whose instances keep their array in `x`.
chumpy = types.ModuleType("chumpy")
chumpy_ch = types.ModuleType("chumpy.ch")
class Ch(object):
    def __init__(self, x):
        self.x = x
        self.label = "ch"
Ch.__module__ = "chumpy.ch"
chumpy_ch.Ch = Ch
chumpy.ch = chumpy_ch
sys.modules["chumpy"] = chumpy
sys.modules["chumpy.ch"] = chumpy_ch


class Py2Pickler(pickle._Pickler):
    """Writes bytes as Python 2 writes its `str`: SHORT_BINSTRING / BINSTRING."""
    def save_bytes(self, obj):
        n = len(obj)
        if n < 256:
            self.write(pickle.SHORT_BINSTRING + bytes([n]) + obj)
        else:
            self.write(pickle.BINSTRING + struct.pack("<I", n) + obj)
        self.memoize(obj)
    dispatch = dict(pickle._Pickler.dispatch)
    dispatch[bytes] = save_bytes


def py2_dumps(obj):
    f = io.BytesIO()
    Py2Pickler(f, protocol=2).dump(obj)
    return f.getvalue()


rng = np.random.default_rng(7)
shared = np.arange(6, dtype=np.int32).reshape(2, 3)
values = {
    "f32": rng.standard_normal((3, 4)).astype(np.float32),
    "f64_big_endian": rng.standard_normal(5).astype(">f8"),
    "f16": rng.standard_normal(7).astype(np.float16),
    "i64": np.array([-3, 0, 2**40, -(2**40)], dtype=np.int64),
    "u8": np.arange(10, dtype=np.uint8),
    "bool": np.array([True, False, True]),
    "fortran": np.asfortranarray(rng.standard_normal((3, 2, 4)).astype(np.float32)),
    "scalar_f32": np.float32(2.5),
    "scalar_f64": np.float64(-1.25),
    "shared_a": shared,
    "shared_b": shared,
    "empty": np.zeros((0, 3), dtype=np.float32),
    "nested": {"list": [1, -2, 3.5, None, True, False], "tuple": (1, "two", b"three")},
    "big_int": 2**62 + 5,
    "negative": -123456,
    "text": "h\u00e9llo \u2713",
}
expected = {}
for k, v in values.items():
    if isinstance(v, (np.ndarray, np.generic)):
        a = np.asarray(v)
        expected[k] = {"shape": list(a.shape), "values": [float(x) for x in a.astype(np.float64).ravel(order="C")]}
expected["big_int"] = values["big_int"]
expected["negative"] = values["negative"]
expected["text"] = values["text"]

for proto in (0, 2, 4, 5):
    with open(os.path.join(HERE, f"values_p{proto}.pkl"), "wb") as f:
        pickle.dump(values, f, protocol=proto)
with open(os.path.join(HERE, "expected_values.json"), "w") as f:
    json.dump(expected, f, indent=1)

# A MANO-shaped dict at small size, Python-2 style.
sp = scipy.sparse.random(4, 9, density=0.3, format="csc", random_state=3, dtype=np.float64)
small = {
    "v_template": Ch(rng.standard_normal((9, 3))),
    "J_regressor": sp,
    "f": np.array([[0, 1, 2], [2, 3, 4]], dtype=np.uint32),
    "kintree_table": np.array([[4294967295, 0, 1, 1], [0, 1, 2, 3]], dtype=np.int64),
    "bs_style": "lbs",
}
with open(os.path.join(HERE, "chumpy_scipy_py2.pkl"), "wb") as f:
    f.write(py2_dumps(small))
with open(os.path.join(HERE, "chumpy_scipy_p0.pkl"), "wb") as f:
    pickle.dump({"v_template": Ch(np.arange(6.0).reshape(2, 3))}, f, protocol=0)
with open(os.path.join(HERE, "expected_small.json"), "w") as f:
    json.dump({"v_template": small["v_template"].x.ravel().tolist(),
               "J_regressor_dense": sp.toarray().ravel().tolist()}, f)

# The golden synthetic MANO model in the official pickle's layout.
g = load_file(os.path.join(HERE, "..", "golden", "mano_full_flat.safetensors"))
w = lambda k: g["weights." + k]
jr = scipy.sparse.csc_matrix(w("J_regressor").astype(np.float64))
mano = {
    "v_template": Ch(w("v_template").astype(np.float64)),
    "shapedirs": Ch(w("shapedirs").astype(np.float64)),
    "posedirs": w("posedirs").astype(np.float32),
    "J_regressor": jr,
    "weights": Ch(w("weights").astype(np.float64)),
    "kintree_table": np.where(w("kintree_table") < 0, 4294967295, w("kintree_table")).astype(np.int64),
    "f": w("f").astype(np.uint32),
    "hands_components": w("hands_components").astype(np.float64),
    "hands_mean": w("hands_mean").astype(np.float64),
    "hands_coeffs": np.zeros((2, 45)),
    "J": Ch(np.zeros((16, 3))),
    "bs_style": "lbs",
    "bs_type": "lrotmin",
}
with open(os.path.join(HERE, "mano_like.pkl"), "wb") as f:
    f.write(py2_dumps(mano))

class Evil(object):
    def __reduce__(self):
        return (os.system, ("echo pwned",))
with open(os.path.join(HERE, "not_allowed.pkl"), "wb") as f:
    pickle.dump({"a": Evil()}, f, protocol=2)
print("fixtures written to", HERE)

# A wilor_output.pkl of random hands, with the types WiLoR's output carries (protocol 4), and
# what EC-fit's load_hand_params makes of it (scipy's rotvec; y, z negated for the left hand).
from scipy.spatial.transform import Rotation
wilor, wilor_expected = {}, {}
for side in ("right", "left"):
    rot = Rotation.from_rotvec(rng.standard_normal(3) * 0.8).as_matrix().astype(np.float32)
    hand = {
        "hand_params": rng.standard_normal(45),
        "hand_params_original": rng.standard_normal(45) * 0.3,
        "betas": rng.standard_normal(10).astype(np.float32),
        "pred_cam_t": np.array([0.05, -0.02, 0.6], dtype=np.float32),
        "rot": rot,
        "focal_length": np.float64(8906.25),
        "img_size": np.array([456.0, 256.0]),
        "kps": rng.standard_normal((21, 3)).astype(np.float32),
        "orig_pred_cam": rng.standard_normal(3).astype(np.float32),
        "vertices": rng.standard_normal((778, 3)).astype(np.float32) * 0.05,
        "box_center": np.array([210.5, 120.25], dtype=np.float32),
        "box_size": np.float64(96.0),
    }
    wilor[side] = hand
    go = Rotation.from_matrix(rot.astype(np.float64)).as_rotvec()
    if side == "left":
        go[1:] *= -1
    wilor_expected[side] = {"global_orient": go.tolist(),
                            "hand_pose": hand["hand_params_original"].tolist()}
with open(os.path.join(HERE, "wilor_output.pkl"), "wb") as f:
    pickle.dump(wilor, f, protocol=4)
with open(os.path.join(HERE, "expected_wilor.json"), "w") as f:
    json.dump(wilor_expected, f)
