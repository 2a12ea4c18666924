#!/usr/bin/python3
"""Writes the fuzz seed corpus: tests/fuzz/corpus/<target>/<name> (reproducible: fixed
random seeds, fixed zip timestamps; run again and `git diff` shows nothing).

    /usr/bin/python3 tests/fuzz/gen_corpus.py [--check]

fuzz_frame:    2 control bytes (decoder limits / direct reads, chunk seed) + a byte stream
               of KXP1 frames: valid requests of every op and skeleton, pipelined streams,
               and broken frames and headers (magic, lengths, JSON, types, strings).
fuzz_motion:   one KXP1 frame each: export requests built from the Kimodo examples in
               tests/data/examples cut to a few frames (somaskel30, g1skel34), somaskel77
               from the README's 30 -> 77 rule, a synthetic smplx22 clip, with every known
               array, extras, batches, <f8, options, and values that must be refused.
fuzz_npz_read: .npz files as numpy writes them (stored, deflated, zip64, npy 1.0/2.0/3.0,
               dtypes, 0-d and empty arrays) and broken ones (CRC, truncation, Fortran order).
--check: exit 1 when the files on disk differ from what would be written (nothing written).
Needs numpy: Debian's /usr/bin/python3.
"""
import io
import json
import os
import struct
import sys
import zipfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
SOURCE = os.path.normpath(os.path.join(HERE, "..", ".."))
DATA = os.environ.get("KX_TEST_DATA", os.path.join(SOURCE, "tests", "data"))
sys.path.insert(0, os.path.join(SOURCE, "tests", "tools"))
import kimodo_ref  # noqa: E402  (the numpy reference of the README's rules)

CORPUS = os.path.join(HERE, "corpus")
FRAMES_PER_CLIP = 3


# ---- frames -----------------------------------------------------------------------------

def frame(header, payload=b"", header_len=None, payload_len=None, magic=b"KXP1"):
    if isinstance(header, (dict, list)):
        header = json.dumps(header, separators=(",", ":")).encode()
    elif isinstance(header, str):
        header = header.encode()
    hl = len(header) if header_len is None else header_len
    pl = len(payload) if payload_len is None else payload_len
    return magic + struct.pack("<IQ", hl, pl) + header + payload


def layout(arrays):
    """arrays: list of (name, numpy array, dtype string). Returns (descriptors, payload)."""
    desc, payload = {}, b""
    for name, a, dt in arrays:
        raw = np.ascontiguousarray(a).astype(np.dtype(dt)).tobytes()
        desc[name] = {"dtype": dt, "shape": list(a.shape), "offset": len(payload)}
        payload += raw
    return desc, payload


def export(skeleton, arrays, output="fz/clip", **extra):
    desc, payload = layout(arrays)
    h = {"op": "export", "id": "fz-" + (skeleton or extra.get("model", "m")), "output": output}
    if skeleton:
        h["skeleton"] = skeleton
    h.update(extra)
    h["arrays"] = desc
    return h, payload


def example(name, T=FRAMES_PER_CLIP):
    z = np.load(os.path.join(DATA, "examples", name, "motion.npz"))
    return {k: z[k][:T] for k in z.files}


def rotations(rng, shape):
    """Random rotation matrices (axis-angle through Rodrigues)."""
    aa = rng.normal(size=shape + (3,)) * 0.6
    th = np.linalg.norm(aa, axis=-1, keepdims=True)
    k = aa / np.maximum(th, 1e-12)
    K = np.zeros(shape + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -k[..., 2], k[..., 1]
    K[..., 1, 0], K[..., 1, 2] = k[..., 2], -k[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -k[..., 1], k[..., 0]
    th = th[..., None]
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * (K @ K)


def edge_rotations():
    """Matrices the protocol accepts that sit where conversions are delicate."""
    c, s_ = np.cos(np.pi / 2), np.sin(np.pi / 2)
    out = [
        np.diag([1.0, -1.0, -1.0]),   # 180 degrees about x
        np.diag([-1.0, 1.0, -1.0]),   # 180 degrees about y
        np.diag([-1.0, -1.0, 1.0]),   # 180 degrees about z
        np.array([[c, 0, s_], [0, 1, 0], [-s_, 0, c]]),    # pitch +90 (gimbal lock)
        np.array([[c, 0, -s_], [0, 1, 0], [s_, 0, c]]),    # pitch -90
        np.eye(3) * (1 + 3.3e-4),    # scaled just inside the tolerance (det 1 + 9.9e-4)
        np.eye(3) + np.array([[0, 4.9e-4, 0], [4.9e-4, 0, 0], [0, 0, 0]]),  # sheared inside it
        -np.eye(3) @ np.diag([1.0, 1.0, -1.0]),   # 180 degrees about z, other sign pattern
    ]
    return out


def motion_seeds():
    """name -> (header dict, payload) of export requests."""
    rng = np.random.default_rng(6)
    out = {}
    s30 = kimodo_ref.load_skeleton("somaskel30")
    g1 = kimodo_ref.load_skeleton("g1skel34")
    sx = kimodo_ref.load_skeleton("smplx22")

    e = example("soma-01_single_text_prompt")
    pj, gr, fc = e["posed_joints"], e["global_rot_mats"], e["foot_contacts"]
    out["soma30_global"] = export("somaskel30", [("posed_joints", pj, "<f4"),
                                                 ("global_rot_mats", gr, "<f4"),
                                                 ("foot_contacts", fc, "|b1")],
                                  formats=["npz", "bvh"])
    loc30 = kimodo_ref.local_from_global(gr, s30["parents"])
    out["soma30_local_f8"] = export(None, [("local_rot_mats", loc30, "<f8"),
                                           ("root_positions", pj[:, 0], "<f8"),
                                           ("foot_contacts", fc, "|u1")],
                                    model="Kimodo-SOMA-RP-v1", formats=["bvh", "npz"],
                                    compress=True, fps=20)
    e2 = example("soma-05_root_path")
    pjb = np.stack([pj, e2["posed_joints"]])
    grb = np.stack([gr, e2["global_rot_mats"]])
    fcb = np.stack([fc, e2["foot_contacts"]])
    out["soma30_batch2"] = export("somaskel30", [("global_rot_mats", grb, "<f4"),
                                                 ("posed_joints", pjb, "<f4"),
                                                 ("foot_contacts", fcb, "|b1"),
                                                 ("seed", np.array([3.0, 4.0]), "<f4"),
                                                 ("mask", np.ones((2, FRAMES_PER_CLIP)), "|u1")],
                                  output="fz/batch.npz")
    l77, g77, p77 = kimodo_ref.soma30_to_77(loc30, pj[:, 0])
    out["soma77_local"] = export("somaskel77", [("local_rot_mats", l77, "<f4"),
                                                ("posed_joints", p77, "<f4"),
                                                ("smooth_root_pos", p77[:, 0], "<f4"),
                                                ("global_root_heading",
                                                 np.tile([1.0, 0.0], (FRAMES_PER_CLIP, 1)), "<f4")],
                                 formats=["npz", "bvh"], overwrite=True)
    out["soma77_global_only"] = export(None, [("global_rot_mats", g77[:2], "<f4")],
                                       model="kimodo-soma-rp-v1.1")

    e = example("g1-01_single_text_prompt")
    out["g1_global"] = export("g1skel34", [("posed_joints", e["posed_joints"], "<f4"),
                                           ("global_rot_mats", e["global_rot_mats"], "<f4"),
                                           ("foot_contacts", e["foot_contacts"], "|b1")])
    gl = kimodo_ref.local_from_global(example("g1-05_root_path")["global_rot_mats"], g1["parents"])
    out["g1_local_exact_header"] = export(None, [("local_rot_mats", gl, "<f4"),
                                                 ("root_positions",
                                                  example("g1-05_root_path")["posed_joints"][:, 0], "<f4")],
                                          model="Kimodo-G1-SEED-v1", formats=["csv", "npz"],
                                          g1_projection="exact", csv_header=True)

    sl = rotations(rng, (FRAMES_PER_CLIP, 22))
    root = rng.normal(size=(FRAMES_PER_CLIP, 3))
    out["smplx_local"] = export("smplx22", [("local_rot_mats", sl, "<f4"),
                                            ("root_positions", root, "<f4")])
    sg = kimodo_ref.global_from_local(rotations(rng, (2, 2, 22)).reshape(4, 22, 3, 3),
                                      sx["parents"]).reshape(2, 2, 22, 3, 3)
    out["smplx_batch_amass"] = export(None, [("global_rot_mats", sg, "<f8")],
                                      model="Kimodo-SMPLX-RP-v1", formats=["amass", "npz"],
                                      amass_z_up=False, betas=[0.5, -1.0, 2.0])

    # accepted edge cases: rotations at the tolerance and at the conversions' singular
    # points (180 degrees, gimbal lock), positions near the float32 limit
    edge = edge_rotations()
    def with_edges(rots):
        r = np.array(rots, dtype=np.float64)
        flat = r.reshape(-1, 3, 3)
        for i, m in enumerate(edge):
            flat[(i * 7) % len(flat)] = m
        return r
    out["edge_g1_csv"] = export("g1skel34", [("local_rot_mats", with_edges(gl), "<f8"),
                                             ("root_positions",
                                              np.array([[3.4e38, -3.4e38, 1e-38]] * FRAMES_PER_CLIP),
                                              "<f4")],
                                formats=["csv", "npz"], g1_projection="exact")
    out["edge_g1_kimodo"] = export("g1skel34", [("global_rot_mats", with_edges(e["global_rot_mats"]), "<f4")],
                                   formats=["csv"], csv_header=True)
    out["edge_soma_bvh"] = export("somaskel30", [("global_rot_mats", with_edges(gr), "<f4"),
                                                 ("root_positions",
                                                  np.array([[-3.4e38, 3.4e38, 0.0]] * FRAMES_PER_CLIP),
                                                  "<f4")],
                                  formats=["bvh"], fps=0.001)
    out["edge_smplx_amass"] = export("smplx22", [("local_rot_mats", with_edges(sl), "<f4"),
                                                 ("root_positions", np.full((FRAMES_PER_CLIP, 3), 3.4e38), "<f4")],
                                     formats=["amass", "npz"], betas=[3.4e38, -3.4e38], fps=1000)

    # refused when the request runs (bad_values), so the validation paths are seeded
    bad = gr.copy()
    bad[1, 5] *= 1.01
    out["bad_scaled_rotation"] = export("somaskel30", [("global_rot_mats", bad, "<f4")])
    bad = gr.copy()
    bad[2, 0] = -bad[2, 0]
    out["bad_reflection"] = export("somaskel30", [("global_rot_mats", bad, "<f4")])
    badp = pj.copy()
    badp[0, 3, 1] = np.nan
    out["bad_nan"] = export("somaskel30", [("global_rot_mats", gr, "<f4"),
                                           ("posed_joints", badp, "<f4")])
    badfc = fc.astype(np.uint8)
    badfc[1, 2] = 2
    out["bad_bool"] = export("somaskel30", [("global_rot_mats", gr, "<f4"),
                                            ("foot_contacts", badfc, "|u1")])
    out["bad_f8_range"] = export("smplx22", [("local_rot_mats", sl, "<f4"),
                                             ("root_positions", np.full((FRAMES_PER_CLIP, 3), 1e300),
                                              "<f8")])
    return out


def bytes_seeds():
    """Header/frame-level seeds for fuzz_frame: name -> bytes stream."""
    out = {}
    ping = frame({"op": "ping", "id": "p1"})
    out["ping"] = ping
    out["stats"] = frame({"op": "stats"})
    out["ping_token"] = frame({"op": "ping", "id": "x", "token": "s3cret", "extra": [1, {"a": None}]})
    out["pipelined"] = ping + frame({"op": "stats", "id": "s"}) + frame('{"op":"ping"}  \r\n')
    h, p = motion_seeds()["g1_global"]
    h = dict(h, token="s3cret")
    out["export_token_then_ping"] = frame(h, p) + ping
    h, p = motion_seeds()["soma30_batch2"]
    out["export_batch_no_token"] = frame(h, p + b"\0" * 7)
    # header-level errors (the connection stays open: a ping follows each)
    errs = {
        "bad_json": b'{"op":"ping",',
        "trailing": b'{"op":"ping"} x',
        "not_object": b'["op","ping"]',
        "nul_raw": b'{"op":"ping","id":"a\x00"}',
        "nul_escape": b'{"op":"ping","id":"a\\u0000b"}',
        "nul_escape_key": b'{"op":"ping","\\u0000":1}',
        "dup_key": b'{"op":"ping","op":"stats"}',
        "unknown_op": b'{"op":"PING"}',
        "op_type": b'{"op":1}',
        "id_long": b'{"op":"ping","id":"' + b"i" * 256 + b'"}',
        "utf8_id": '{"op":"ping","id":"gen-\u00e9\u4e2d\U0001F600"}'.encode(),
        "bad_utf8_id": b'{"op":"ping","id":"a\xc3("}',
        "bad_utf8_output": b'{"op":"export","id":"u","skeleton":"smplx22","output":"a\xed\xa0\x80",'
                           b'"arrays":{"local_rot_mats":{"dtype":"<f4","shape":[1,22,3,3],"offset":0}}}',
        "overlong_slash": b'{"op":"export","output":"a\xc0\xafb"}',
        "surrogate_escape": b'{"op":"ping","id":"\\ud83d\\ude00"}',
        "lone_surrogate": b'{"op":"ping","id":"\\ud83d"}',
        "deep": b'{"op":"ping","x":' + b"[" * 1200 + b"]" * 1200 + b"}",
        "control_between": b'{\x01"op":"ping"}',
        "control_in_string": b'{"op":"ping","id":"a\x1fb"}',
        "escaped_controls": b'{"op":"ping","id":"a\\u0001\\t"}',
        "wrong_types": b'{"op":"export","skeleton":1,"fps":"30","output":[],"formats":"npz",'
                       b'"overwrite":0,"arrays":[]}',
        "shape_huge": b'{"op":"export","skeleton":"smplx22","output":"o","arrays":{"local_rot_mats":'
                      b'{"dtype":"<f4","shape":[9007199254740992,22,3,3],"offset":0}}}',
        "offset_overflow": b'{"op":"export","skeleton":"smplx22","output":"o","arrays":{"local_rot_mats":'
                           b'{"dtype":"<f4","shape":[1,22,3,3],"offset":18446744073709551615}}}',
        "overlap": b'{"op":"export","skeleton":"smplx22","output":"o","arrays":{"local_rot_mats":'
                   b'{"dtype":"<f4","shape":[1,22,3,3],"offset":0},"x":{"dtype":"|u1","shape":[4],'
                   b'"offset":8}}}',
        "formats_many": b'{"op":"export","skeleton":"g1skel34","output":"o","formats":["a","b","c",'
                        b'"d","e","f","g","h","i"],"arrays":{}}',
        "model_disagrees": b'{"op":"export","skeleton":"somaskel30","model":"Kimodo-G1-SEED-v1",'
                           b'"output":"o","arrays":{}}',
        "betas_bad": b'{"op":"export","skeleton":"smplx22","output":"o","betas":[1e999],"arrays":{}}',
    }
    for name, hdr in errs.items():
        pl = 4 * 22 * 9 if b"smplx22" in hdr else 0
        out["hdr_" + name] = frame(hdr, b"\0" * pl) + ping
    # frame-level errors (the connection closes)
    out["frame_bad_magic"] = b"GET / HTTP/1.1\r\n\r\n"
    out["frame_header_len_0"] = frame(b"", header_len=0)
    out["frame_header_4g"] = frame(b"{}", header_len=0xFFFFFFFF)
    out["frame_payload_huge"] = frame(b'{"op":"ping"}', payload_len=1 << 62)
    out["frame_truncated_prefix"] = ping[:9]
    out["frame_truncated_header"] = ping[:20]
    out["frame_truncated_payload"] = frame({"op": "ping"}, b"abcdef")[:-3]
    out["frame_lying_header_len"] = frame(b'{"op":"ping"}', header_len=5) + b"KXP1"
    return out


def frame_corpus():
    out = {}
    streams = bytes_seeds()
    # each stream under a few control bytes: limit set (bits 0-1), direct payload reads (bit 2)
    for name, data in streams.items():
        out[name] = bytes([0x04, 0x2A]) + data
    for name in ("pipelined", "export_token_then_ping", "export_batch_no_token", "ping"):
        for mode, seed in ((0x00, 0x01), (0x01, 0x77), (0x02, 0x10), (0x03, 0xC3), (0x07, 0x99)):
            out["%s_m%d" % (name, mode)] = bytes([mode, seed]) + streams[name]
    # header-first mode (bit 3), as the daemon reads: headers judged, payloads kept or dropped
    hf = b"".join(streams[k] for k in ("export_token_then_ping", "export_batch_no_token",
                                       "hdr_overlap", "pipelined"))
    ping_payload = frame({"op": "ping", "id": "pp"}, b"dropped payload")
    for mode, seed in ((0x08, 0x05), (0x0C, 0x3A), (0x0C, 0xF0), (0x09, 0x11), (0x0A, 0x42)):
        out["header_first_m%d_%02x" % (mode, seed)] = bytes([mode, seed]) + hf + ping_payload
    h, p = motion_seeds()["soma30_global"]
    h = dict(h, token="s3cret")
    out["header_first_tail_dropped"] = bytes([0x0C, 0x07]) + frame(h, p + b"\x55" * 300) + streams["ping"]
    return out


def motion_corpus():
    out = {name: frame(h, p) for name, (h, p) in motion_seeds().items()}
    return out


# ---- npz ----------------------------------------------------------------------------------

def npz(arrays, compress=False, zip64=False, version=None):
    bio = io.BytesIO()
    with zipfile.ZipFile(bio, "w") as zf:
        for name, a in arrays.items():
            npy = io.BytesIO()
            np.lib.format.write_array(npy, np.asanyarray(a), version=version, allow_pickle=False)
            zi = zipfile.ZipInfo(name + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            zi.compress_type = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
            with zf.open(zi, "w", force_zip64=zip64) as f:
                f.write(npy.getvalue())
    return bio.getvalue()


def npz_corpus():
    out = {}
    e = example("soma-01_single_text_prompt", T=2)
    out["kimodo_soma_stored"] = npz(e)
    out["kimodo_soma_deflated"] = npz(e, compress=True)
    out["kimodo_g1_zip64"] = npz(example("g1-01_single_text_prompt", T=2), zip64=True)
    mixed = {
        "f4": np.arange(6, dtype="<f4").reshape(2, 3),
        "f8": np.array([1.5, -2.0]),
        "b1": np.array([True, False, True]),
        "u1": np.arange(5, dtype=np.uint8),
        "i8": np.array(7, dtype="<i8"),
        "i2": np.array([-1, 2], dtype="<i2"),
        "c8": np.array([1 + 2j], dtype="<c8"),
        "u7": np.array("neutral", dtype="<U7"),
        "s3": np.array([b"abc", b"de"], dtype="|S3"),
        "empty": np.zeros((0, 4), dtype="<f4"),
        "dims8": np.zeros((1,) * 8, dtype="<f4"),
    }
    out["dtypes_stored"] = npz(mixed)
    out["dtypes_deflated"] = npz(mixed, compress=True)
    out["npy_v2"] = npz({"a": np.arange(3, dtype="<f4")}, version=(2, 0))
    out["npy_v3"] = npz({"a": np.arange(3, dtype="<f4")}, version=(3, 0))
    out["empty_zip"] = npz({})
    # refused: Fortran order, big-endian, bad CRC, truncations, duplicate names, not a zip
    out["fortran"] = npz({"a": np.asfortranarray(np.arange(6, dtype="<f4").reshape(2, 3))})
    out["big_endian"] = npz({"a": np.arange(3, dtype=">f4")})
    good = npz({"a": np.arange(4, dtype="<f4"), "b": np.ones(3, dtype="|b1")})
    out["two_members"] = good
    crc = bytearray(good)
    i = crc.find(b"\x93NUMPY")
    crc[i + 60] ^= 0xFF
    out["bad_crc"] = bytes(crc)
    out["truncated_cd"] = good[:-30]
    out["truncated_half"] = good[: len(good) // 2]
    out["duplicate_names"] = good.replace(b"b.npy", b"a.npy")
    out["not_npy_member"] = good.replace(b"b.npy", b"b.txt")
    out["garbage"] = b"PK\x05\x06" + b"\0" * 18
    return out


# ---- writing ------------------------------------------------------------------------------

def main():
    check = "--check" in sys.argv[1:]
    targets = {"fuzz_frame": frame_corpus(), "fuzz_motion": motion_corpus(),
               "fuzz_npz_read": npz_corpus()}
    differ = 0
    total = 0
    for target, files in targets.items():
        d = os.path.join(CORPUS, target)
        os.makedirs(d, exist_ok=True)
        want = set(files)
        for old in sorted(os.listdir(d)):
            if old not in want:
                differ += 1
                print("%s/%s: stale" % (target, old))
                if not check:
                    os.remove(os.path.join(d, old))
        for name, data in sorted(files.items()):
            total += len(data)
            p = os.path.join(d, name)
            cur = open(p, "rb").read() if os.path.exists(p) else None
            if cur != data:
                differ += 1
                print("%s/%s: %s (%d bytes)" % (target, name, "differs" if check else "written",
                                                len(data)))
                if not check:
                    with open(p, "wb") as f:
                        f.write(data)
        print("%s: %d seeds" % (target, len(files)))
    print("corpus: %d bytes in all" % total)
    return 1 if (check and differ) else 0


if __name__ == "__main__":
    sys.exit(main())
