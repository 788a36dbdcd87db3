"""Writes the torch checkpoint fixtures of kernels-tests/torch_ckpt.rs (small, seeded).

Run with a Python that has torch, numpy and safetensors:
    python kernels-tests/torch/make_fixtures.py
Each `NAME.pt`/`.pth`/`.ckpt` has a twin `NAME.safetensors` holding the tensors the reader must
produce, under the same flattened names, written by safetensors.torch.save_file from
contiguous clones. Broken variants are derived from good files by rewriting the zip archive.
"""
import argparse
import io
import os
import sys
import types
import zipfile
from collections import OrderedDict

import torch
from safetensors.torch import save_file

HERE = os.path.dirname(os.path.abspath(__file__))
torch.manual_seed(20240611)  # module initialisations
g = torch.Generator().manual_seed(20240611)


def rnd(*shape, dtype=torch.float32):
    return torch.randn(*shape, generator=g).to(dtype)


def out(name):
    return os.path.join(HERE, name)


def twin(name, tensors):
    save_file({k: v.detach().clone().contiguous() for k, v in tensors.items()}, out(name))


def rewrite(src, dst, edit):
    """Copies a zip archive entry by entry through edit(name, bytes) -> bytes or None (drop),
    stored uncompressed unless edit returns (bytes, compress_type)."""
    with zipfile.ZipFile(out(src)) as zin, zipfile.ZipFile(out(dst), "w") as zout:
        for info in zin.infolist():
            r = edit(info.filename, zin.read(info.filename))
            if r is None:
                continue
            data, ct = r if isinstance(r, tuple) else (r, zipfile.ZIP_STORED)
            zout.writestr(zipfile.ZipInfo(info.filename), data, compress_type=ct)


# A module's state_dict (OrderedDict with _metadata), float32.
net = torch.nn.Sequential(torch.nn.Linear(5, 3), torch.nn.LayerNorm(3), torch.nn.Linear(3, 2))
plain = net.state_dict()
torch.save(plain, out("plain.pt"))
twin("plain.safetensors", plain)

# Every dtype; a 0-d tensor and an empty one; a Parameter.
dtypes = {
    "f32": rnd(2, 3),
    "f16": rnd(4, dtype=torch.float16),
    "bf16": rnd(3, 2, dtype=torch.bfloat16),
    "f64": rnd(3, dtype=torch.float64),
    "i64": torch.tensor([-(2**40), 7, 0], dtype=torch.int64),
    "i32": torch.tensor([-5, 2**30], dtype=torch.int32),
    "i16": torch.tensor([-300, 300], dtype=torch.int16),
    "i8": torch.tensor([-128, 127], dtype=torch.int8),
    "u8": torch.tensor([0, 255, 9], dtype=torch.uint8),
    "bool": torch.tensor([True, False, True]),
    "scalar": torch.tensor(2.5),
    "empty": torch.zeros(0, 4),
    "param": torch.nn.Parameter(rnd(2, 2, dtype=torch.float16)),
}
torch.save(dtypes, out("dtypes.pt"))
twin("dtypes.safetensors", dtypes)

# Views of one storage: tied, a slice, a transpose, a strided slice, an offset row.
base = rnd(4, 6)
shared = {
    "base": base,
    "tied": base,
    "rows": base[1:3],
    "transposed": base.t(),
    "every_other_column": base[:, ::2],
    "row3_tail": base[3, 2:],
    "bf16_t": rnd(3, 5, dtype=torch.bfloat16).t(),
}
torch.save(shared, out("shared.pt"))
twin("shared.safetensors", shared)
# Check that the views did share storage in the file (one storage for the first six).
with zipfile.ZipFile(out("shared.pt")) as z:
    n_storages = sum(1 for n in z.namelist() if "/data/" in n)
    assert n_storages == 2, z.namelist()

# Lightning-style checkpoint: hyper_parameters hold an argparse.Namespace.
model = torch.nn.Sequential(torch.nn.Linear(4, 4), torch.nn.BatchNorm1d(4))
opt = torch.optim.Adam(model.parameters(), lr=1e-3)
model(rnd(3, 4)).sum().backward()
opt.step()
sd = OrderedDict(("model." + k, v) for k, v in model.state_dict().items())
lightning = {
    "epoch": 3,
    "global_step": 120,
    "pytorch-lightning_version": "2.1.0",
    "state_dict": sd,
    "optimizer_states": [opt.state_dict()],
    "lr_schedulers": [],
    "hyper_parameters": {"args": argparse.Namespace(lr=1e-3, name="hop", layers=2), "lr": 0.001},
}
torch.save(lightning, out("lightning.ckpt"))
twin("lightning.safetensors", sd)

# HaMeR/WiLoR-style: hyper_parameters hold a yacs CfgNode (a dict subclass, filled by
# SETITEMS), here a stand-in class registered under yacs.config's name.
yacs = types.ModuleType("yacs")
yacs_config = types.ModuleType("yacs.config")


class CfgNode(dict):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.__dict__["_immutable"] = False


CfgNode.__module__ = "yacs.config"
yacs_config.CfgNode = CfgNode
sys.modules["yacs"], sys.modules["yacs.config"] = yacs, yacs_config
cfg = CfgNode(MODEL=CfgNode(IMAGE_SIZE=256, BACKBONE=CfgNode(TYPE="vit")), LR=1e-5)
wilor_sd = OrderedDict(("backbone.blocks.0." + k, v) for k, v in net.state_dict().items())
torch.save(
    {"epoch": 1, "global_step": 7, "state_dict": wilor_sd, "hyper_parameters": {"cfg": cfg}},
    out("wilor_style.ckpt"),
)
twin("wilor_style.safetensors", wilor_sd)

# Nested containers, flattened with dots.
nested = {
    "model": {"backbone": {"w": rnd(3, 3), "b": rnd(3)}, "head": [rnd(2), rnd(1, 2)]},
    "ema": {"decay": 0.999, "w": rnd(2, dtype=torch.float16)},
    "iteration": 5,
}
torch.save(nested, out("nested.pth"))
twin(
    "nested.safetensors",
    {
        "model.backbone.w": nested["model"]["backbone"]["w"],
        "model.backbone.b": nested["model"]["backbone"]["b"],
        "model.head.0": nested["model"]["head"][0],
        "model.head.1": nested["model"]["head"][1],
        "ema.w": nested["ema"]["w"],
    },
)

# The legacy (pre-1.6) layout.
legacy = {"w": rnd(3, 2), "h": rnd(5, dtype=torch.float16), "t": base.t(), "n": torch.tensor([1, 2])}
torch.save(legacy, out("legacy.pt"), _use_new_zipfile_serialization=False)
twin("legacy.safetensors", legacy)

# A big-endian archive: byteorder "big" and every storage's elements byte-swapped.
storage_size = {"0": 4, "1": 2}  # base is float32, bf16_t bfloat16 (checked below)


def big_endian(name, data):
    if name.endswith("/byteorder"):
        return b"big"
    key = name.rsplit("/data/", 1)[-1] if "/data/" in name else None
    if key is None:
        return data
    n = storage_size[key]
    return b"".join(data[i : i + n][::-1] for i in range(0, len(data), n))


with zipfile.ZipFile(out("shared.pt")) as z:
    assert len(z.read("shared/data/0")) == 4 * 24 and len(z.read("shared/data/1")) == 2 * 15
rewrite("shared.pt", "big_endian.pt", big_endian)

# The same archive with every size and offset in zip64 records (as torch writes past 4 GiB).
def write_zip64(src, dst):
    import struct
    import zlib

    with zipfile.ZipFile(out(src)) as zin:
        entries = [(i.filename.encode(), zin.read(i.filename)) for i in zin.infolist()]
    body, central = bytearray(), bytearray()
    for name, data in entries:
        crc, off, n = zlib.crc32(data), len(body), len(data)
        extra = struct.pack("<HHQQ", 1, 16, n, n)
        body += struct.pack("<IHHHHHIIIHH", 0x04034B50, 45, 0, 0, 0, 0, crc, 0xFFFFFFFF,
                            0xFFFFFFFF, len(name), len(extra)) + name + extra + data
        cextra = struct.pack("<HHQQQ", 1, 24, n, n, off)
        central += struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 45, 45, 0, 0, 0, 0, crc,
                               0xFFFFFFFF, 0xFFFFFFFF, len(name), len(cextra), 0, 0, 0, 0,
                               0xFFFFFFFF) + name + cextra
    cd_off, cd_size, count = len(body), len(central), len(entries)
    rec_off = cd_off + cd_size
    eocd64 = struct.pack("<IQHHIIQQQQ", 0x06064B50, 44, 45, 45, 0, 0, count, count, cd_size,
                         cd_off)
    locator = struct.pack("<IIQI", 0x07064B50, 0, rec_off, 1)
    eocd = struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, 0xFFFF, 0xFFFF, 0xFFFFFFFF, 0xFFFFFFFF, 0)
    with open(out(dst), "wb") as f:
        f.write(bytes(body + central) + eocd64 + locator + eocd)
    with zipfile.ZipFile(out(dst)) as z:  # Python's reader agrees
        assert [(i.filename.encode(), z.read(i)) for i in z.infolist()] == entries


write_zip64("shared.pt", "zip64.pt")

# Broken variants.
torch.save({"ok": rnd(2), "bad": rnd(2, 3)}, out("stride_src.pt"))


def bad_stride(name, data):
    if name.endswith("data.pkl"):
        # The stride (3, 1) of `bad` becomes (7, 1): past the end of its 6-element storage.
        assert data.count(b"K\x03K\x01\x86") == 1
        return data.replace(b"K\x03K\x01\x86", b"K\x07K\x01\x86")
    return data


rewrite("stride_src.pt", "bad_stride.pt", bad_stride)
rewrite(
    "stride_src.pt",
    "missing_storage.pt",
    lambda n, d: None if n.endswith("/data/1") else d,
)
rewrite(
    "stride_src.pt",
    "compressed.pt",
    lambda n, d: (d, zipfile.ZIP_DEFLATED),
)
twin("stride_src.safetensors", torch.load(out("stride_src.pt")))

def edit_pkl(old, new, which):
    """Replaces occurrence `which` (0-based) of `old` in data.pkl by `new`."""

    def edit(name, data):
        if not name.endswith("data.pkl"):
            return data
        parts = data.split(old)
        assert len(parts) > which + 1, (old, len(parts))
        return old.join(parts[: which + 1]) + new + old.join(parts[which + 1 :])

    return edit


# `bad`'s storage reference says 9 elements where its entry holds 6.
rewrite("stride_src.pt", "bad_numel.pt", edit_pkl(b"K\x06t", b"K\x09t", 0))
# `bad`'s storage offset 0 becomes 5: its 2×3 view runs past the 6 elements.
rewrite("stride_src.pt", "bad_offset.pt", edit_pkl(b"QK\x00", b"QK\x05", 1))


# A pickle that names a tensor rebuilder this reader does not know, under a tensor's key.
def unknown_rebuilder(name, data):
    if name.endswith("data.pkl"):
        assert data.count(b"_rebuild_tensor_v2") == 1
        return data.replace(b"_rebuild_tensor_v2", b"_rebuild_tensor_v9")
    return data


rewrite("stride_src.pt", "unknown_rebuilder.pt", unknown_rebuilder)

for f in sorted(os.listdir(HERE)):
    print(f, os.path.getsize(out(f)))
