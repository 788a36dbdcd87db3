#!/usr/bin/env python3
"""Convert the official MANO pickles (MANO_RIGHT.pkl / MANO_LEFT.pkl, from the MANO website
under its licence) to the safetensors file hopgpu reads (see MANO.md).

The pickles hold chumpy objects and a scipy sparse matrix; this reads them WITHOUT chumpy or
scipy installed, by mapping those classes to small stand-ins that keep their pickled state.
Needs numpy and safetensors (`pip install numpy safetensors`).

    python3 weights-format/mano_to_safetensors.py MANO_RIGHT.pkl mano_right.safetensors
    python3 weights-format/mano_to_safetensors.py --self-test
"""
import pickle
import sys

import numpy as np

KEYS = {  # key: expected shape (None = checked below)
    "v_template": (778, 3),
    "shapedirs": (778, 3, 10),
    "posedirs": (778, 3, 135),
    "J_regressor": (16, 778),
    "weights": (778, 16),
    "kintree_table": (2, 16),
    "f": (1538, 3),
    "hands_components": (45, 45),
    "hands_mean": (45,),
}


class _State:
    """Stand-in for chumpy.Ch and scipy.sparse matrices: keeps whatever state was pickled."""

    kind = ""  # the pickled class name, e.g. "Ch", "csc_matrix"

    def __init__(self, *args, **kwargs):
        self.args = args
        self.state = None

    def __setstate__(self, state):
        self.state = state

    def array(self):
        s = self.state
        if isinstance(s, dict) and "x" in s:  # chumpy Ch: the value lives in `x`
            return np.asarray(s["x"])
        if isinstance(s, dict) and "indptr" in s:  # scipy csc/csr matrix
            shape = s.get("_shape") or s.get("shape")
            data, indices, indptr = s["data"], s["indices"], s["indptr"]
            dense = np.zeros(shape, dtype=np.float64)
            csr = self.kind.startswith("csr")
            for outer in range(len(indptr) - 1):
                for k in range(indptr[outer], indptr[outer + 1]):
                    if csr:
                        dense[outer, indices[k]] = data[k]
                    else:
                        dense[indices[k], outer] = data[k]
            return dense
        raise ValueError(f"cannot read a {type(s).__name__} state as an array")


class _Unpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if module.startswith("chumpy") or module.startswith("scipy.sparse"):
            return type(name, (_State,), {"kind": name})
        return super().find_class(module, name)


def as_array(v):
    return v.array() if isinstance(v, _State) else np.asarray(v)


def convert(src, dst):
    with open(src, "rb") as fh:
        raw = _Unpickler(fh, encoding="latin1").load()
    out, problems = {}, []
    for key, shape in KEYS.items():
        if key not in raw:
            problems.append(f"missing key `{key}`")
            continue
        a = as_array(raw[key]).astype(np.float64)
        if a.shape != shape:
            problems.append(f"`{key}` has shape {a.shape}, expected {shape}")
            continue
        if not np.all(np.isfinite(a)):
            problems.append(f"`{key}` holds non-finite values")
        out[key] = np.ascontiguousarray(a.astype(np.float32))
    if problems:
        raise SystemExit(f"{src}:\n  " + "\n  ".join(problems))
    # kintree_table row 0 holds parents; the root's parent is stored as -1 (the pickle may
    # hold 2**32 - 1 as an unsigned int).
    kt = out["kintree_table"]
    kt[0, 0] = -1.0
    out["kintree_table"] = kt
    from safetensors.numpy import save_file

    side = "left" if "LEFT" in src.upper() else "right"
    save_file(out, dst, metadata={"source": src, "side": side, "format": "hopgpu MANO v1"})
    print(f"wrote {dst} ({side} hand) from {src}")


def _to_csc(dense):
    data, indices, indptr = [], [], [0]
    for col in range(dense.shape[1]):
        for row in np.nonzero(dense[:, col])[0]:
            data.append(dense[row, col])
            indices.append(row)
        indptr.append(len(data))
    return {"data": np.array(data), "indices": np.array(indices), "indptr": np.array(indptr), "_shape": dense.shape}


def self_test():
    """Pickles a fake MANO with stand-in chumpy and scipy modules, converts it without them."""
    import os
    import tempfile
    import types

    chumpy = types.ModuleType("chumpy")
    ch = types.ModuleType("chumpy.ch")

    class Ch:
        def __init__(self, x):
            self.x = x

        def __reduce__(self):
            return (Ch, (), {"x": self.x})

        def __setstate__(self, s):
            self.__dict__.update(s)

    Ch.__module__ = "chumpy.ch"
    Ch.__qualname__ = "Ch"
    ch.Ch = Ch

    class csc_matrix:  # scipy's pickled state: data, indices, indptr, _shape
        def __init__(self, dense):
            self.__dict__.update(_to_csc(dense))

    csc_matrix.__module__ = "scipy.sparse._csc"
    csc_matrix.__qualname__ = "csc_matrix"
    sp = types.ModuleType("scipy.sparse._csc")
    sp.csc_matrix = csc_matrix
    fakes = {"chumpy": chumpy, "chumpy.ch": ch, "scipy": types.ModuleType("scipy"), "scipy.sparse": types.ModuleType("scipy.sparse"), "scipy.sparse._csc": sp}
    sys.modules.update(fakes)
    rng = np.random.default_rng(0)
    fake = {k: rng.standard_normal(s) for k, s in KEYS.items()}
    fake["shapedirs"] = Ch(fake["shapedirs"])
    jreg = np.where(rng.random((16, 778)) < 0.05, rng.random((16, 778)), 0.0)
    fake["J_regressor"] = csc_matrix(jreg)
    fake["f"] = rng.integers(0, 778, size=(1538, 3)).astype(np.uint32)
    fake["kintree_table"] = np.array([[2**32 - 1] + [0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14], list(range(16))], dtype=np.uint32)
    d = tempfile.mkdtemp()
    src, dst = os.path.join(d, "MANO_RIGHT.pkl"), os.path.join(d, "mano.safetensors")
    with open(src, "wb") as fh:
        pickle.dump(fake, fh, protocol=2)
    for name in fakes:
        del sys.modules[name]
    convert(src, dst)
    from safetensors.numpy import load_file

    back = load_file(dst)
    assert np.allclose(back["shapedirs"], fake["shapedirs"].x.astype(np.float32))
    assert np.allclose(back["J_regressor"], jreg.astype(np.float32))
    assert back["kintree_table"][0, 0] == -1 and back["kintree_table"][0, 1] == 0
    print("self-test passed")


if __name__ == "__main__":
    if sys.argv[1:] == ["--self-test"]:
        self_test()
    elif len(sys.argv) == 3:
        convert(sys.argv[1], sys.argv[2])
    else:
        print(__doc__)
        sys.exit(2)
