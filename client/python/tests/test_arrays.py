"""What goes on the wire: dtypes, copies (none for C-contiguous little-endian arrays),
skipped entries, the header fields and options; options checked end to end in the files
the daemon writes; torch tensors."""
import importlib.util
import json
import struct
import sys
import types
import warnings

import numpy as np
import pytest

import kxtest
from conftest import stem, unix

from kimodo_export import Client, InvalidRequestError, SkippedArrayWarning
from kimodo_export.arrays import prepare
from kimodo_export.request import build_export

SOMA = kxtest.clip(kxtest.load_example("soma-01_single_text_prompt"), 12)
G1 = kxtest.clip(kxtest.load_example("g1-01_single_text_prompt"), 12)


def wire_bytes(wa):
    return np.frombuffer(wa.data, np.uint8)


def no_warnings(fn):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return fn()


# ---- arrays -------------------------------------------------------------------------

@pytest.mark.parametrize("dtype,code", [(np.float32, "<f4"), (np.float64, "<f8"),
                                        (np.bool_, "|b1"), (np.uint8, "|u1")])
def test_contiguous_little_endian_not_copied(dtype, code):
    a = np.ones((2, 5, 3), dtype)
    wa = no_warnings(lambda: prepare("x", a))
    assert wa.dtype == code and wa.shape == (2, 5, 3) and not wa.copied
    assert np.shares_memory(wire_bytes(wa), a), "the array was copied"
    assert wa.nbytes == a.nbytes


def test_conversions_keep_values():
    base = np.arange(60, dtype=np.float32).reshape(3, 4, 5) / 7
    cases = {
        "fortran": (np.asfortranarray(base), "<f4"),
        "strided": (np.arange(120, dtype=np.float32).reshape(3, 4, 10)[:, :, ::2], "<f4"),
        "big-endian": (base.astype(">f4"), "<f4"),
        "big-endian f8": (base.astype(">f8"), "<f8"),
        "float16": (base.astype(np.float16), "<f4"),
    }
    for tag, (a, code) in cases.items():
        wa = no_warnings(lambda: prepare(tag, a))
        sent = np.frombuffer(wa.data, np.dtype(code)).reshape(a.shape)
        kxtest.log("%s: %s -> %s, copied %s" % (tag, a.dtype.str, wa.dtype, wa.copied))
        assert wa.dtype == code and wa.copied
        assert np.array_equal(sent, a.astype(np.float64)), tag


def test_skipped_entries():
    """values with no protocol dtype are left out with a warning; None silently"""
    for value in (np.arange(5), np.zeros(3, np.complex64), np.array(["a"]), "a prompt",
                  [1.0, 2.0], 3):
        with pytest.warns(SkippedArrayWarning):
            assert prepare("x", value) is None, value
    assert no_warnings(lambda: prepare("x", None)) is None


def test_bad_dimensions():
    for a in (np.float32(1.0), np.zeros(()), np.zeros((1,) * 9, np.float32)):
        with pytest.raises(InvalidRequestError) as ei:
            prepare("x", a)
        assert ei.value.code == "bad_shape"


def test_request_layout_zero_copy():
    """arrays back to back from offset 0 in dict order; the payload pieces are views of
    the caller's arrays; the prefix says header and payload lengths"""
    arrays = {"posed_joints": SOMA["posed_joints"], "global_rot_mats": SOMA["global_rot_mats"],
              "foot_contacts": SOMA["foot_contacts"], "skipped": None}
    req = build_export("a/b", arrays, skeleton="somaskel30", fps=20, formats=["npz"],
                       overwrite=True, compress=False, token="t", id="i",
                       options={"csv_header": np.bool_(True), "amass_z_up": 0,
                                "g1_projection": "exact", "betas": np.array([0.5, 1])},
                       extra={"future_key": [1]})
    h = req.header
    off = 0
    for name in ("posed_joints", "global_rot_mats", "foot_contacts"):
        d = h["arrays"][name]
        assert d == {"dtype": arrays[name].dtype.str, "shape": list(arrays[name].shape),
                     "offset": off}
        off += arrays[name].nbytes
    assert list(h["arrays"]) == ["posed_joints", "global_rot_mats", "foot_contacts"]
    assert req.payload_len == off == sum(p.nbytes for p in req.pieces)
    for piece, name in zip(req.pieces, ("posed_joints", "global_rot_mats", "foot_contacts")):
        assert np.shares_memory(np.frombuffer(piece, np.uint8), arrays[name])
    for k, v in {"op": "export", "id": "i", "token": "t", "skeleton": "somaskel30", "fps": 20,
                 "output": "a/b", "formats": ["npz"], "overwrite": True, "compress": False,
                 "csv_header": True, "amass_z_up": False, "g1_projection": "exact",
                 "betas": [0.5, 1.0], "future_key": [1]}.items():
        assert h[k] == v and type(h[k]) is type(v), (k, h[k])
    magic, hlen, plen = struct.unpack("<4sIQ", req.head[:16])
    assert magic == b"KXP1" and plen == off and hlen == len(req.head) - 16
    assert json.loads(req.head[16:]) == h


def test_option_names_checked(daemon):
    with Client(unix(daemon)) as c:
        with pytest.raises(TypeError):
            c.build_export("x", skeleton="somaskel30", arrays=SOMA, g1_projections="exact")
        with pytest.raises(TypeError):
            c.build_export("x", skeleton="somaskel30", arrays=SOMA, extra={"arrays": {}})


# ---- options, end to end -------------------------------------------------------------

def test_csv_options(daemon):
    """csv_header puts the 36 column names first; g1_projection="exact" changes the hinge
    angles but not the root columns"""
    with Client(unix(daemon)) as c:
        plain, header, exact = stem("opt/csv"), stem("opt/csvh"), stem("opt/csvx")
        c.export(plain, skeleton="g1skel34", arrays=G1, formats=["csv"])
        c.export(header, skeleton="g1skel34", arrays=G1, formats=["csv"], csv_header=True)
        c.export(exact, skeleton="g1skel34", arrays=G1, formats=["csv"], g1_projection="exact")
    rows = {k: open(daemon.path(s + ".csv")).read().splitlines()
            for k, s in (("plain", plain), ("header", header), ("exact", exact))}
    first = rows["header"][0].split(",")
    assert first[:7] == ["root_x", "root_y", "root_z", "root_qw", "root_qx", "root_qy", "root_qz"]
    assert len(first) == 36 and first[7] == "left_hip_pitch_joint"
    assert rows["header"][1:] == rows["plain"] and len(rows["plain"]) == 12
    p = np.array([[float(v) for v in r.split(",")] for r in rows["plain"]])
    x = np.array([[float(v) for v in r.split(",")] for r in rows["exact"]])
    assert np.array_equal(p[:, :7], x[:, :7]) and not np.array_equal(p[:, 7:], x[:, 7:])


def smplx_motion(t=6):
    rots = np.tile(np.eye(3, dtype=np.float32), (t, 22, 1, 1))
    root = np.stack([np.linspace(0, 1, t), np.full(t, 0.9), np.linspace(0, 2, t)], 1)
    return {"local_rot_mats": rots, "root_positions": root.astype(np.float64)}


def test_amass_options(daemon):
    """betas replace the 16 default ones; amass_z_up=False keeps Kimodo's axes for trans;
    fps reaches mocap_frame_rate"""
    with Client(unix(daemon)) as c:
        a, b = stem("opt/amass"), stem("opt/amassy")
        pa = c.export(a, model="Kimodo-SMPLX-RP-v1", arrays=smplx_motion(), fps=24,
                      betas=[0.1, -0.2, 0.3])
        pb = c.export(b, model="Kimodo-SMPLX-RP-v1", arrays=smplx_motion(), amass_z_up=False)
    assert pa == [a + ".npz", a + "_amass.npz"] and pb == [b + ".npz", b + "_amass.npz"]
    with np.load(daemon.path(pa[1])) as za, np.load(daemon.path(pb[1])) as zb:
        assert int(za["num_betas"]) == 3
        assert np.allclose(za["betas"], [0.1, -0.2, 0.3])
        assert float(za["mocap_frame_rate"]) == 24 and int(zb["num_betas"]) == 16
        assert not np.allclose(za["trans"], zb["trans"])
        kxtest.log("trans z-up %s, y-up %s" % (za["trans"][-1], zb["trans"][-1]))


def test_complete_and_resample_options(daemon):
    """complete=True adds the derived fields the arrays lack; resample_fps=15 halves the
    frames (fps stays the arrays' rate); both are typed like the other options"""
    bare = {"global_rot_mats": SOMA["global_rot_mats"], "posed_joints": SOMA["posed_joints"]}
    h = build_export("x", bare, skeleton="somaskel30",
                     options={"complete": np.bool_(True), "resample_fps": np.int64(15)}).header
    assert h["complete"] is True and h["resample_fps"] == 15 and type(h["resample_fps"]) is int
    with pytest.raises(InvalidRequestError) as ei:
        build_export("x", bare, skeleton="somaskel30", options={"resample_fps": True})
    assert "resample_fps: must be a number" in str(ei.value)
    with Client(unix(daemon)) as c:
        plain, full, half = stem("opt/plain"), stem("opt/complete"), stem("opt/half")
        c.export(plain, skeleton="somaskel30", arrays=bare, formats=["npz"])
        c.export(full, skeleton="somaskel30", arrays=bare, formats=["npz"], complete=True)
        c.export(half, skeleton="somaskel30", arrays=bare, formats=["npz"], resample_fps=15)
    with np.load(daemon.path(plain + ".npz")) as zp, np.load(daemon.path(full + ".npz")) as zf, \
            np.load(daemon.path(half + ".npz")) as zh:
        assert "foot_contacts" not in zp.files and "smooth_root_pos" not in zp.files
        for k in ("foot_contacts", "smooth_root_pos", "global_root_heading"):
            assert zf[k].shape[0] == 12 and k in zh.files
        assert zh["posed_joints"].shape[0] == 6
        assert np.allclose(zh["posed_joints"], zf["posed_joints"][::2], atol=1e-5)


def test_fps_in_bvh(daemon):
    with Client(unix(daemon)) as c:
        st = stem("opt/bvh")
        c.export(st, skeleton="somaskel30", arrays=SOMA, formats=["bvh"], fps=25)
    text = open(daemon.path(st + ".bvh")).read()
    assert "Frame Time: 0.04" in text and "Frames: 12" in text


# ---- torch --------------------------------------------------------------------------

HAVE_TORCH = importlib.util.find_spec("torch") is not None


def test_import_does_not_load_torch():
    import subprocess
    import os
    env = dict(os.environ)
    env["PYTHONPATH"] = os.path.dirname(os.path.dirname(
        sys.modules["kimodo_export"].__file__)) + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, "-c", "import sys, kimodo_export, "
                          "kimodo_export.cli; print('torch' in sys.modules)"],
                         stdout=subprocess.PIPE, env=env, check=True).stdout
    assert out.strip() == b"False"


def test_tensor_duck_typing():
    """the tensor path without torch: an object whose type lives in a module named torch
    is converted through detach/cpu/numpy (this checks the client's recognition, not
    torch itself: see test_torch_tensors)"""
    fake = types.ModuleType("torch")
    fake.float16, fake.bfloat16 = "f16", "bf16"
    calls = []

    class Tensor:
        __module__ = "torch"
        dtype = "f32"

        def __init__(self, a):
            self.a = a

        def detach(self):
            calls.append("detach")
            return self

        def cpu(self):
            calls.append("cpu")
            return self

        def numpy(self):
            return self.a

    saved = sys.modules.get("torch")
    sys.modules["torch"] = fake
    try:
        a = np.ones((3, 4), np.float32)
        wa = prepare("x", Tensor(a))
    finally:
        if saved is None:
            del sys.modules["torch"]
        else:
            sys.modules["torch"] = saved
    assert calls == ["detach", "cpu"] and not wa.copied and np.shares_memory(wire_bytes(wa), a)


@pytest.mark.skipif(not HAVE_TORCH, reason="torch is not installed here: the torch path "
                    "(real tensors) is not tested; test_tensor_duck_typing covers the "
                    "recognition")
def test_torch_tensors(daemon):
    """Kimodo's output as torch tensors (float32 with requires_grad, bool, float16):
    the same files as the numpy arrays"""
    import torch
    arrays = kxtest.load_example("soma-01_single_text_prompt")
    tensors = {k: torch.from_numpy(v.copy()) for k, v in arrays.items()}
    tensors["posed_joints"].requires_grad_(True)
    with Client(unix(daemon)) as c:
        a, b = stem("torch/t"), stem("torch/n")
        pt = c.export(a, skeleton="somaskel30", arrays=tensors, formats=["npz", "bvh"])
        pn = c.export(b, skeleton="somaskel30", arrays=arrays, formats=["npz", "bvh"])
    for x, y in zip(pt, pn):
        assert open(daemon.path(x), "rb").read() == open(daemon.path(y), "rb").read()
    wa = prepare("h", torch.ones(3, dtype=torch.float16))
    assert wa.dtype == "<f4"
