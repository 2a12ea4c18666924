"""The bad-input catalogue: hostile bytes over one live daemon, table-driven.

Each case is a name, the exact bytes sent on a fresh raw KXP1 connection, and the replies
expected (error code plus a substring of the message naming the field, or ok with the
paths), then what the connection must do afterwards: stay open (a ping on it still
answers), be closed by the daemon (frame errors), or, for truncated frames, be closed once
the client shuts its write side (after a bad_frame reply when the payload was cut, with no
reply when the prefix or the header was). After every case a ping on a new connection
must answer, the output root must hold no temporary and nothing new except what the ok
cases wrote, and every reply must be UTF-8 JSON. After the whole catalogue nothing may have
appeared outside the root: the sentinel folder next to it (also the target of a symbolic
link inside the root), the test's folder, an absolute target and $HOME stay as they were.

Token cases run against a second daemon started with --token-file.

One line per case: what was sent, what came back."""
import json
import os
import random
import socket
import struct
import sys

import numpy as np

import kxtest
from kxtest import check, log

R = kxtest.Runner("test_bad_input")

T = 4
SOMA = kxtest.clip(kxtest.load_example("soma-01_single_text_prompt"), T)
G1 = kxtest.clip(kxtest.load_example("g1-01_single_text_prompt"), T)
TOKEN = "s3cret-token-0123456789"
MIB = 1 << 20
# invalid UTF-8 is refused; PROTOCOL.md 4.1 makes it bad_request naming the key (bad_json, a
# header that is not UTF-8 JSON, and bad_path for a stem, would be refusals as good)
UTF8_CODES = ("bad_request", "bad_json", "bad_path")
DROP = object()  # a field value meaning "leave the key out"
# Outside paths an absolute stem or "~" would hit; checked after the catalogue.
ABS_TARGET = "/tmp/kx-bad-input-abs-%d" % os.getpid()
HOME_TARGET = "kx-bad-input-home-%d" % os.getpid()


# ---- building the bytes ------------------------------------------------------------

def frame(header, payload=b"", hlen=None, plen=None):
    """A frame; hlen/plen override the lengths written in the prefix (lying lengths)."""
    hb = header if isinstance(header, (bytes, bytearray)) else json.dumps(header).encode()
    return (kxtest.MAGIC + struct.pack("<IQ", len(hb) if hlen is None else hlen,
                                       len(payload) if plen is None else plen)
            + bytes(hb) + bytes(payload))


def soma(**changes):
    return kxtest.with_arrays(SOMA, **changes)


def export_parts(arrays=None, edit=None, **fields):
    """(header bytes, payload) of a SOMA export; fields override the defaults (DROP removes
    a key); edit(hdr) changes the header dict after the arrays are laid out."""
    f = {"skeleton": "somaskel30", "output": "bad/x", "formats": ["npz"]}
    f.update(fields)
    for k in [k for k, v in f.items() if v is DROP]:
        del f[k]
    hdr, pl = kxtest.export_request(SOMA if arrays is None else arrays, **f)
    if edit is not None:
        edit(hdr)
    return json.dumps(hdr).encode(), pl


def export(arrays=None, edit=None, raw=None, **fields):
    """Frame bytes of an export; raw(header_bytes) edits the JSON text itself."""
    hb, pl = export_parts(arrays, edit, **fields)
    if raw is not None:
        hb = raw(hb)
    return frame(hb, pl)


def stem_bytes(stem_raw):
    """An export whose output is exactly these bytes inside the JSON string."""
    return export(output="@@STEM@@", raw=lambda hb: hb.replace(b"@@STEM@@", stem_raw))


def desc(name, **changes):
    """An edit replacing keys of one array descriptor (DROP removes a key)."""
    def edit(h):
        d = h["arrays"][name]
        for k, v in changes.items():
            if v is DROP:
                d.pop(k, None)
            else:
                d[k] = v
    return edit


def ping_frame(**extra):
    h = {"op": "ping"}
    h.update(extra)
    return frame(h)


# ---- the table ---------------------------------------------------------------------

class Case:
    """expect: a list of (codes, substrings) per reply in order; codes is a code name, a
    tuple of acceptable names, or None for ok (then substrings are the expected paths).
    after: "open" (the connection keeps serving), "closed" (the daemon closes it), "eof"
    (the client shuts its write side; no further reply, the daemon closes)."""

    def __init__(self, name, data, expect, after="open", daemon="main", changed=(),
                 lands=()):
        self.name = name
        self.data = data
        self.expect = expect
        self.after = after
        self.daemon = daemon
        self.changed = set(changed)  # root entries an ok case may change in place
        self.lands = list(lands)  # where an ok case's paths really are (through a link)


def E(code, *subs):
    return (code, list(subs))


def OK(*paths):
    return (None, list(paths))


def shown(data):
    s = repr(bytes(data[:56]))
    return "%d bytes %s%s" % (len(data), s, "..." if len(data) > 56 else "")


def frame_cases():
    good_hb, good_pl = export_parts(output="ok/frames")
    ping = b'{"op":"ping"}'
    ping_f = frame(ping)
    return [
        Case("truncated prefix (3 bytes)", b"KXP", [], "eof"),
        Case("truncated prefix (10 bytes)", ping_f[:10], [], "eof"),
        Case("truncated header", frame(good_hb, good_pl)[:16 + len(good_hb) // 2], [], "eof"),
        # the header was judged and its payload admitted: the daemon tells it was cut
        Case("truncated payload", frame(good_hb, good_pl)[:-len(good_pl) // 2],
             [E("bad_frame", "ended")], "eof"),
        Case("bad magic (an HTTP request)", b"GET / HTTP/1.1\r\nHost: kx\r\n\r\n",
             [E("bad_frame", "magic")], "closed"),
        Case("bad magic (lower case kxp1)", b"kxp1" + ping_f[4:],
             [E("bad_frame", "magic")], "closed"),
        Case("header_len 0", frame(b"", hlen=0), [E("bad_frame", "header_len")], "closed"),
        Case("header_len 4 GiB - 1", kxtest.MAGIC + struct.pack("<IQ", 0xFFFFFFFF, 0),
             [E("too_large", "header_len")], "closed"),
        Case("header_len 1 MiB + 1 (one over the limit)",
             kxtest.MAGIC + struct.pack("<IQ", MIB + 1, 0), [E("too_large", "header_len")],
             "closed"),
        Case("header_len exactly 1 MiB (at the limit): ok",
             frame(ping + b" " * (MIB - len(ping))), [OK()]),
        Case("payload_len 2^64 - 1", frame(ping, plen=(1 << 64) - 1),
             [E("too_large", "payload_len")], "closed"),
        Case("payload_len 1 GiB + 1", frame(ping, plen=(1 << 30) + 1),
             [E("too_large", "payload_len")], "closed"),
        # the header swallows the next frame's prefix: trailing data, then its JSON text is
        # read as a prefix with a bad magic
        Case("header_len larger than the JSON (swallows the next prefix)",
             frame(ping + ping_f[:16], hlen=len(ping) + 16) + ping_f[16:],
             [E("bad_json", "trailing", "NUL"), E("bad_frame", "magic")], "closed"),
        Case("header_len smaller than the JSON (cut by 5)",
             frame(ping, hlen=len(ping) - 5)[:16 + len(ping)],
             [E("bad_json", "header"), E("bad_frame", "magic")], "closed"),
        Case("header_len larger than sent, then EOF", frame(ping, hlen=len(ping) + 100), [],
             "eof"),
        Case("payload_len 100 short of the arrays (rest read as a frame)",
             frame(good_hb, good_pl, plen=len(good_pl) - 100),
             [E("bad_request", "outside payload"), E("bad_frame", "magic")], "closed"),
        Case("payload_len larger than sent, then EOF",
             frame(good_hb, good_pl, plen=len(good_pl) + 1000), [E("bad_frame", "ended")],
             "eof"),
        Case("payload with 1000 bytes no array covers: ok",
             frame(good_hb, good_pl + b"\xee" * 1000), [OK("ok/frames.npz")]),
    ]


def json_cases():
    rng = random.Random(6)
    garbage = b"\x9c" + bytes(rng.randrange(256) for _ in range(63))
    deep_arr = b"[" * 100000
    deep_in_obj = b'{"op":"ping","x":' + b"[" * 100000 + b"]" * 100000 + b"}"
    deep_obj = b'{"a":' * 50000 + b"1" + b"}" * 50000
    return [
        Case("header is a JSON array", frame(b'[{"op":"ping"}]'), [E("bad_request", "object")]),
        Case("header is a JSON string", frame(b'"ping"'), [E("bad_request", "object")]),
        Case("header is a JSON number", frame(b"42"), [E("bad_request", "object")]),
        Case("header is null", frame(b"null"), [E("bad_request", "object")]),
        Case("header is true", frame(b"true"), [E("bad_request", "object")]),
        Case("header is only whitespace", frame(b"  \n\t "), [E("bad_json", "header")]),
        Case("header is 64 random bytes", frame(garbage), [E("bad_json", "header")]),
        Case("header cut inside a string", frame(b'{"op":"export","output":"a'),
             [E("bad_json", "header")]),
        Case("two JSON objects in one header", frame(b'{"op":"ping"}{"op":"ping"}'),
             [E("bad_json", "trailing")]),
        Case("trailing garbage after the object", frame(b'{"op":"ping"} x'),
             [E("bad_json", "trailing")]),
        Case("raw NUL byte in the header", frame(b'{"op":"ping","id":"a\x00b"}'),
             [E("bad_json", "NUL")]),
        Case("\\u0000 escape in a key", frame(b'{"op":"ping","a\\u0000":1}'),
             [E("bad_request", "u0000")]),
        Case("invalid UTF-8 (ff fe) in id", frame(b'{"op":"ping","id":"\xff\xfe"}'),
             [E(("bad_request", "bad_json"), "UTF-8")]),
        Case("invalid UTF-8: truncated sequence (e2 82) in id",
             frame(b'{"op":"ping","id":"a\xe2\x82"}'), [E(("bad_request", "bad_json"), "UTF-8")]),
        Case("invalid UTF-8 in output", stem_bytes(b"bad/\xff\xfe"),
             [E(UTF8_CODES, "UTF-8")]),
        Case("overlong UTF-8 '/' (c0 af) in output", stem_bytes(b"bad/a\xc0\xafb"),
             [E(UTF8_CODES, "UTF-8")]),
        Case("UTF-16 surrogate encoded in UTF-8 (ed a0 80) in output",
             stem_bytes(b"bad/a\xed\xa0\x80b"), [E(UTF8_CODES, "UTF-8")]),
        Case("lone surrogate escape \\ud800 in id", frame(b'{"op":"ping","id":"\\ud800"}'),
             [E("bad_json", "header")]),
        Case("100000 nested '['", frame(deep_arr), [E("bad_json", "header")]),
        Case("100000 nested '[' inside the object", frame(deep_in_obj),
             [E("bad_json", "header")]),
        Case("50000 nested objects", frame(deep_obj), [E("bad_json", "header")]),
        Case("key op given twice", frame(b'{"op":"ping","op":"ping"}'),
             [E("bad_request", "op: given more than once")]),
        Case("array name given twice", export(raw=lambda hb: hb.replace(
            b'"arrays": {', b'"arrays": {"foot_contacts": {"dtype": "|b1", "shape": [4, 4], '
            b'"offset": 0}, ', 1)), [E("bad_request", "foot_contacts")]),
    ]


def field_cases():
    """A value of the wrong JSON type (and values outside their set) for every header field
    of PROTOCOL.md 4.1-4.3 and daemon/request*.c."""
    c = []

    def add(name, data, code, *subs):
        c.append(Case(name, data, [E(code, *subs)]))

    add("op missing", frame({"id": "x"}), "bad_request", "op")
    add("op is a number", frame({"op": 1}), "bad_request", "op")
    add("op is null", frame({"op": None}), "bad_request", "op")
    add("op in upper case", frame({"op": "EXPORT"}), "unknown_op", "op")
    add("op unknown", frame({"op": "rm -rf"}), "unknown_op", "op")
    add("id is a number", ping_frame(id=7), "bad_request", "id")
    add("id is an object", ping_frame(id={"a": 1}), "bad_request", "id")
    add("id 256 bytes long", ping_frame(id="i" * 256), "bad_request", "id")
    add("token is a number (daemon without token)", ping_frame(token=12345), "bad_request",
        "token")
    add("token 512 bytes long", export(token="t" * 512), "bad_request", "token")
    add("skeleton is a number", export(skeleton=30), "bad_request", "skeleton")
    add("skeleton in upper case", export(skeleton="SOMASKEL30"), "unknown_skeleton",
        "skeleton")
    add("skeleton unknown, 200 x U+20AC", export(skeleton="\u20ac" * 200), "unknown_skeleton",
        "skeleton")
    add("skeleton and model both missing", export(skeleton=DROP), "bad_request", "skeleton")
    add("model is an array", export(skeleton=DROP, model=["SOMA"]), "bad_request", "model")
    add("model names no family", export(skeleton=DROP, model="Kimodo-FOO-v1"),
        "unknown_skeleton", "model")
    add("model names two families", export(skeleton=DROP, model="Kimodo-SOMA-G1"),
        "unknown_skeleton", "model")
    add("model disagrees with skeleton", export(model="Kimodo-G1-SEED-v1"), "bad_request",
        "model")
    add("fps is a string", export(fps="30"), "bad_request", "fps")
    add("fps is 0", export(fps=0), "bad_request", "fps")
    add("fps is negative", export(fps=-30), "bad_request", "fps")
    add("fps 1e999 (parses as infinity)", export(raw=lambda hb: hb.replace(
        b'"op": "export"', b'"op": "export", "fps": 1e999')), "bad_request", "fps")
    add("fps 1001", export(fps=1001), "bad_request", "fps")
    add("output missing", export(output=DROP), "bad_request", "output")
    add("output is a number", export(output=5), "bad_request", "output")
    add("output is null", export(output=None), "bad_request", "output")
    add("formats is a string", export(formats="npz"), "bad_request", "formats")
    add("formats[0] is a number", export(formats=[1]), "bad_request", "formats[0]")
    add("formats[1] is null", export(formats=["npz", None]), "bad_request", "formats[1]")
    add("formats is empty", export(formats=[]), "bad_request", "formats")
    add("overwrite is a string", export(overwrite="true"), "bad_request", "overwrite")
    add("overwrite is 1", export(overwrite=1), "bad_request", "overwrite")
    add("compress is 0", export(compress=0), "bad_request", "compress")
    add("csv_header is null", export(csv_header=None), "bad_request", "csv_header")
    add("amass_z_up is a string", export(amass_z_up="yes"), "bad_request", "amass_z_up")
    add("g1_projection is true", export(g1_projection=True), "bad_request", "g1_projection")
    add("g1_projection unknown", export(g1_projection="fast"), "bad_request", "g1_projection")
    add("betas is a string", export(betas="0.1"), "bad_request", "betas")
    add("betas[0] is a string", export(betas=["0.1"]), "bad_request", "betas[0]")
    add("betas is empty", export(betas=[]), "bad_request", "betas")
    add("betas has 301 numbers", export(betas=[0.0] * 301), "bad_request", "betas")
    add("betas[2] beyond float32", export(betas=[0.0, 0.0, 1e39]), "bad_values", "betas[2]")
    add("arrays missing", export(edit=lambda h: h.pop("arrays")), "bad_request", "arrays")
    add("arrays is a list", export(edit=lambda h: h.update(arrays=[])), "bad_request",
        "arrays")
    add("arrays has 33 entries", export(edit=lambda h: h["arrays"].update(
        {"x%02d" % i: {"dtype": "|u1", "shape": [0], "offset": 0} for i in range(30)})),
        "bad_request", "arrays")
    add("array name with '/'", export(edit=lambda h: h["arrays"].update(
        {"a/b": {"dtype": "|u1", "shape": [0], "offset": 0}})), "bad_request", "a/b")
    add("array name empty", export(edit=lambda h: h["arrays"].update(
        {"": {"dtype": "|u1", "shape": [0], "offset": 0}})), "bad_request", "name")
    add("descriptor is a number", export(edit=lambda h: h["arrays"].update(posed_joints=5)),
        "bad_request", "posed_joints")
    add("dtype missing", export(edit=desc("posed_joints", dtype=DROP)), "bad_request",
        "posed_joints.dtype")
    add("dtype is a number", export(edit=desc("posed_joints", dtype=4)), "bad_request",
        "posed_joints.dtype")
    add("dtype <f2 (not one of the four)", export(edit=desc("posed_joints", dtype="<f2")),
        "bad_dtype", "posed_joints")
    add("dtype >f4 (big-endian)", export(edit=desc("posed_joints", dtype=">f4")),
        "bad_dtype", "posed_joints")
    add("dtype |u1 for a rotation array", export(edit=desc("global_rot_mats", dtype="|u1")),
        "bad_dtype", "global_rot_mats")
    add("dtype <f4 for foot_contacts", export(edit=desc("foot_contacts", dtype="<f4")),
        "bad_dtype", "foot_contacts")
    add("shape missing", export(edit=desc("posed_joints", shape=DROP)), "bad_request",
        "posed_joints.shape")
    add("shape is a string", export(edit=desc("posed_joints", shape="4,30,3")),
        "bad_request", "posed_joints.shape")
    add("shape[1] is a string", export(edit=desc("posed_joints", shape=[T, "30", 3])),
        "bad_request", "posed_joints.shape[1]")
    add("offset missing", export(edit=desc("posed_joints", offset=DROP)), "bad_request",
        "posed_joints.offset")
    add("offset is a string", export(edit=desc("posed_joints", offset="0")), "bad_request",
        "posed_joints.offset")
    add("offset is 1.5", export(edit=desc("foot_contacts", offset=1.5)), "bad_request",
        "foot_contacts.offset")
    add("no rotation array", export(soma(global_rot_mats=None)), "bad_request", "rot_mats")
    return c


def shape_cases():
    c = []

    def add(name, data, code, *subs):
        c.append(Case(name, data, [E(code, *subs)]))

    zero = {k: v[:0] for k, v in SOMA.items()}
    add("T = 0 (zero frames)", export(zero), "bad_shape", "T")
    batch0 = {k: np.zeros((0,) + v.shape, v.dtype) for k, v in SOMA.items()}
    add("B = 0 (zero samples)", export(batch0), "bad_shape", "B")
    add("negative dimension", export(edit=desc("posed_joints", shape=[-4, 30, 3])),
        "bad_shape", "posed_joints")
    add("dimension 2^53 + 2", export(edit=desc("posed_joints", shape=[2 ** 53 + 2, 30, 3])),
        "bad_shape", "posed_joints")
    add("dimension 2^64", export(edit=desc("posed_joints", shape=[2 ** 64, 30, 3])),
        "bad_shape", "posed_joints")
    add("dimension 2.5", export(edit=desc("posed_joints", shape=[2.5, 30, 3])),
        "bad_shape", "posed_joints")
    add("byte size overflows 64 bits",
        export(edit=lambda h: h["arrays"].update(
            blob={"dtype": "<f8", "shape": [2 ** 40, 2 ** 40], "offset": 0})),
        "bad_shape", "blob")
    add("T = 2^31 (huge)", export(edit=lambda h: [h["arrays"][k].update(
        shape=[2 ** 31] + h["arrays"][k]["shape"][1:]) for k in h["arrays"]]),
        "bad_shape", "2^31")
    add("9 dimensions", export(edit=desc("posed_joints", shape=[1] * 6 + [T, 30, 3])),
        "bad_shape", "posed_joints")
    add("0 dimensions", export(edit=desc("posed_joints", shape=[])), "bad_shape",
        "posed_joints")
    add("rotations [T,30,9]", export(soma(global_rot_mats=SOMA["global_rot_mats"].reshape(
        T, 30, 9))), "bad_shape", "global_rot_mats")
    add("31 joints for somaskel30", export(soma(posed_joints=np.zeros((T, 31, 3), "<f4"))),
        "bad_shape", "posed_joints")
    add("batched and unbatched mixed", export(soma(
        foot_contacts=np.stack([SOMA["foot_contacts"]] * 2))), "bad_shape", "foot_contacts")
    add("T disagrees", export(soma(foot_contacts=SOMA["foot_contacts"][:T - 1])),
        "bad_shape", "foot_contacts")
    return c


def offset_cases():
    c = []

    def add(name, data, code, *subs):
        c.append(Case(name, data, [E(code, *subs)]))

    add("offset 2^64", export(edit=desc("foot_contacts", offset=2 ** 64)), "bad_request",
        "foot_contacts.offset")
    add("offset 2^53 + 2", export(edit=desc("foot_contacts", offset=2 ** 53 + 2)),
        "bad_request", "foot_contacts.offset")
    add("offset -1", export(edit=desc("foot_contacts", offset=-1)), "bad_request",
        "foot_contacts.offset")
    # 2^53 + 2^53 * 2047 bytes = 2^64: the end overflows 64 bits
    add("offset + length overflows 64 bits", export(edit=lambda h: h["arrays"].update(
        blob={"dtype": "|u1", "shape": [2 ** 53, 2047], "offset": 2 ** 53})),
        "bad_request", "blob")
    add("offset + length past the payload",
        export(edit=lambda h: h["arrays"]["foot_contacts"].update(
            offset=h["arrays"]["foot_contacts"]["offset"] + 1)), "bad_request",
        "foot_contacts")
    add("offset far past the payload", export(edit=desc("foot_contacts", offset=2 ** 40)),
        "bad_request", "foot_contacts")
    add("arrays overlap", export(edit=desc("global_rot_mats", offset=8)), "bad_request",
        "posed_joints")
    add("two arrays at the same offset", export(edit=lambda h: h["arrays"].update(
        root_positions={"dtype": "<f4", "shape": [T, 3], "offset": 0})), "bad_request",
        "root_positions")
    return c


def value_cases():
    c = []

    def add(name, arrays, code, *subs):
        c.append(Case(name, export(arrays), [E(code, *subs)]))

    def edited(key, fn, dtype=None):
        a = SOMA[key].astype(dtype) if dtype else SOMA[key].copy()
        fn(a)
        return soma(**{key: a})

    add("NaN in posed_joints", edited("posed_joints", lambda a: a.__setitem__(
        (1, 3, 0), np.nan)), "bad_values", "posed_joints")
    add("+Inf in posed_joints", edited("posed_joints", lambda a: a.__setitem__(
        (2, 0, 1), np.inf)), "bad_values", "posed_joints")
    add("NaN in global_rot_mats", edited("global_rot_mats", lambda a: a.__setitem__(
        (0, 5, 1, 1), np.nan)), "bad_values", "global_rot_mats")
    add("-Inf in global_rot_mats", edited("global_rot_mats", lambda a: a.__setitem__(
        (3, 0, 2, 2), -np.inf)), "bad_values", "global_rot_mats")
    local = np.tile(np.eye(3, dtype="<f4"), (T, 30, 1, 1))
    local[1, 4, 0, 0] = np.nan
    add("NaN in local_rot_mats", {"local_rot_mats": local}, "bad_values", "local_rot_mats")
    add("-Inf in root_positions", soma(root_positions=np.array(
        [[0, 0, 0], [0, -np.inf, 0], [0, 0, 0], [0, 0, 0]], "<f4")), "bad_values",
        "root_positions")
    add("<f8 value beyond float32", edited("posed_joints", lambda a: a.__setitem__(
        (0, 0, 0), 1e39), "<f8"), "bad_values", "posed_joints")
    add("rotation scaled by 1.01", edited("global_rot_mats", lambda a: a.__setitem__(
        (2, 4), a[2, 4] * np.float32(1.01))), "bad_values", "global_rot_mats")
    add("rotation scaled by 0", edited("global_rot_mats", lambda a: a.__setitem__(
        (1, 1), 0)), "bad_values", "global_rot_mats")
    add("reflected rotation (det -1)", edited("global_rot_mats", lambda a: a.__setitem__(
        (3, 7, slice(None), 0), -a[3, 7, :, 0])), "bad_values", "global_rot_mats")
    add("reflected local rotation (-I)", {"local_rot_mats": np.tile(
        -np.eye(3, dtype="<f4"), (T, 30, 1, 1))}, "bad_values", "local_rot_mats")
    add("foot_contacts |u1 holding 2", edited("foot_contacts", lambda a: a.__setitem__(
        (1, 2), 2), np.uint8), "bad_values", "foot_contacts")
    nan_second = {k: np.stack([v, v]) for k, v in SOMA.items()}
    nan_second["posed_joints"][1, 2, 3, 0] = np.nan
    c.append(Case("NaN in sample 1 of 2 (sample 0 fine): nothing written",
                  export(nan_second, output="bad/batchnan"), [E("bad_values", "posed_joints")]))
    return c


def path_cases(d, tmp):
    """Hostile stems (PROTOCOL.md 6 and 7) and symbolic links the test made in the root."""
    c = []

    def add(name, stem, code, *subs, **fields):
        c.append(Case(name, export(output=stem, **fields), [E(code, *subs)]))

    outside = os.path.join(tmp, "outside")
    add("absolute stem into the sentinel folder", os.path.join(outside, "abs"), "bad_path",
        "output")
    add("absolute stem /tmp/...", ABS_TARGET, "bad_path", "output")
    add("'..'", "..", "bad_path", "output")
    add("'.'", ".", "bad_path", "output")
    add("'../outside/x'", "../outside/x", "bad_path", "output")
    add("'a/../../outside/x'", "a/../../outside/x", "bad_path", "output")
    add("'a/./b'", "a/./b", "bad_path", "output")
    add("'a/..'", "a/..", "bad_path", "output")
    add("empty", "", "bad_path", "output")
    add("'a//b'", "a//b", "bad_path", "output")
    add("'a/' (ends with /)", "a/", "bad_path", "output")
    add("'/'", "/", "bad_path", "output")
    add("backslash 'a\\b'", "a\\b", "bad_path", "backslash")
    add("backslash traversal '..\\..\\x'", "..\\..\\x", "bad_path", "output")
    add("newline in the stem", "a\nb", "bad_path", "control")
    add("escape sequence in the stem", "\x1b[31mred", "bad_path", "control")
    add("DEL in the stem", "a\x7fb", "bad_path", "control")
    add("tab in the stem", "a\tb", "bad_path", "control")
    c.append(Case("NUL (\\u0000) in the stem", export(output="a\x00/../../x"),
                  [E("bad_request", "u0000")]))
    add("1024 bytes long", "s" * 1024, "bad_path", "output")
    add("a 256-byte component", "a/" + "c" * 256, "bad_path", "output")
    add("'.npz' (empty once stripped)", ".npz", "bad_path", "output")
    add("'a/.bvh' (empty last component)", "a/.bvh", "bad_path", "output")
    add("reserved temporary prefix", ".kxtmp-1-2-x", "bad_path", ".kxtmp-")
    add("reserved prefix in a folder", "a/.kxtmp-9/x", "bad_path", ".kxtmp-")
    add("'a//b' with 60 x U+20AC before it (message cut inside a character?)",
        "\u20ac" * 60 + "//x", "bad_path", "output")
    add("through a link to the sentinel folder", "escape/x", "bad_path", "escape")
    add("through a link to '..'", "up/outside/x", "bad_path", "up")
    add("through an absolute link into the root", "abslink/x", "bad_path", "abslink")
    add("through a dangling link", "dangling/x", "bad_path", "dangling")
    add("through a regular file", "afile/x", "bad_path", "afile")
    add("target is a folder", "adir", "bad_path", "adir")
    add("target is a link to a file outside, overwrite false", "victim", "exists",
        "victim")
    add("target exists, overwrite false", "existing", "exists", "existing")
    # accepted names, which must land inside the root
    c.append(Case("leading dash '-rf': ok, inside the root", export(output="-rf"),
                  [OK("-rf.npz")]))
    c.append(Case("'~/" + HOME_TARGET + "': ok, a folder named ~ inside the root",
                  export(output="~/" + HOME_TARGET), [OK("~/%s.npz" % HOME_TARGET)]))
    c.append(Case("through a link that stays inside the root: ok", export(output="inner/x"),
                  [OK("inner/x.npz")], lands=["sub/x.npz"]))
    c.append(Case("target is a link to a file outside, overwrite true: ok, the link is "
                  "replaced, not followed", export(output="victim", overwrite=True),
                  [OK("victim.npz")], changed={"victim.npz"}))
    return c


def format_cases():
    c = []

    def add(name, data, code, *subs):
        c.append(Case(name, data, [E(code, *subs)]))

    add("unknown format", export(formats=["xyz"]), "unsupported_format", "xyz")
    add("format in upper case", export(formats=["NPZ"]), "unsupported_format", "NPZ")
    add("unknown format after a good one", export(formats=["npz", "obj"]),
        "unsupported_format", "obj")
    add("bvh for G1", export(G1, skeleton="g1skel34", formats=["npz", "bvh"]),
        "unsupported_format", "bvh")
    add("csv for SOMA", export(formats=["csv"]), "unsupported_format", "csv")
    add("amass for SOMA", export(formats=["amass"]), "unsupported_format", "amass")
    add("amass for G1", export(G1, skeleton="g1skel34", formats=["amass"]),
        "unsupported_format", "amass")
    return c


def token_cases():
    c = []

    def add(name, data, expect):
        c.append(Case(name, data, [expect], daemon="token"))

    add("export without token", export(output="tok/a"), E("unauthorized", "token"))
    add("export with a wrong token", export(output="tok/b", token="wrong"),
        E("unauthorized", "token"))
    add("export with the token's prefix", export(output="tok/c", token=TOKEN[:-1]),
        E("unauthorized", "token"))
    add("export with the token plus a byte", export(output="tok/d", token=TOKEN + "0"),
        E("unauthorized", "token"))
    add("export with the token and its newline", export(output="tok/e", token=TOKEN + "\n"),
        E("unauthorized", "token"))
    add("export with an empty token", export(output="tok/f", token=""),
        E("unauthorized", "token"))
    add("token is a number", export(output="tok/g", token=1234), E("bad_request", "token"))
    add("token is null", export(output="tok/h", token=None), E("bad_request", "token"))
    add("wrong token and a hostile stem: nothing written", export(
        output="../outside/tok", token="wrong"), E(("unauthorized", "bad_path"), "token",
                                                    "output"))
    add("ping without token: ok", ping_frame(), OK())
    add("stats with a wrong token: ok", frame({"op": "stats", "token": "wrong"}), OK())
    add("export with the right token: ok", export(output="tok/ok", token=TOKEN),
        OK("tok/ok.npz"))
    return c


# ---- running a case ----------------------------------------------------------------

def tree(root):
    """Every entry below root without following links: files by content hash, links by
    target, folders as such."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        rel = os.path.relpath(dirpath, root)
        for name in dirnames + filenames:
            p = os.path.join(dirpath, name)
            key = os.path.normpath(os.path.join(rel, name))
            if os.path.islink(p):
                out[key] = "link->" + os.readlink(p)
            elif os.path.isdir(p):
                out[key + "/"] = "dir"
            elif not os.path.isfile(p):
                out[key] = "special"  # the socket
            else:
                with open(p, "rb") as f:
                    out[key] = kxtest.hashlib.sha1(f.read()).hexdigest()
    return out


def temporaries(root):
    return [os.path.join(dp, f) for dp, _, fs in os.walk(root) for f in fs
            if f.startswith(".kxtmp-")]


def summary(reply):
    code, msg = kxtest.reply_error(reply)
    if code is None:
        return "ok %s" % (reply.get("paths") or reply.get("version") or "")
    return "%s: %s" % (code, msg)


def run_case(d, n, case):
    """Runs one case; returns a list of problems (empty when it behaved)."""
    problems = []
    before = tree(d.root)
    got = []
    conn = d.connect(timeout=30)
    try:
        try:
            conn.send(case.data)
        except (BrokenPipeError, ConnectionResetError) as e:
            got.append("send: %s" % e)  # the daemon may close before all was sent
        if case.after == "eof":
            conn.sock.shutdown(socket.SHUT_WR)
        for i, (codes, subs) in enumerate(case.expect):
            try:
                r = conn.recv_reply()
            except (kxtest.Closed, OSError) as e:
                problems.append("reply %d: none (%s)" % (i + 1, e))
                got.append("no reply (%s)" % e)
                break
            except (UnicodeDecodeError, ValueError) as e:
                problems.append("reply %d is not UTF-8 JSON: %s" % (i + 1, e))
                got.append("bad reply (%s)" % e)
                break
            got.append(summary(r))
            code, msg = kxtest.reply_error(r)
            if codes is None:
                if code is not None:
                    problems.append("reply %d: expected ok, got %s" % (i + 1, summary(r)))
                elif subs and r.get("paths") != subs:
                    problems.append("reply %d: paths %s, expected %s"
                                    % (i + 1, r.get("paths"), subs))
                continue
            want = codes if isinstance(codes, tuple) else (codes,)
            if code not in want:
                problems.append("reply %d: expected %s, got %s" % (i + 1, "/".join(want),
                                                                   summary(r)))
            elif subs and not any(s in (msg or "") for s in subs):
                problems.append("reply %d: message %r names none of %s" % (i + 1, msg, subs))
        if case.after in ("closed", "eof"):
            if not conn.is_closed(timeout=10):
                extra = conn.buf[:80]
                problems.append("the daemon did not close the connection%s"
                                % (" (it sent %r)" % extra if extra else ""))
            else:
                got.append("closed")
        else:
            try:
                r = conn.request({"op": "ping", "id": "same"})
                if r.get("ok") is not True:
                    problems.append("ping on the same connection: %s" % r)
            except (kxtest.Closed, OSError, ValueError) as e:
                problems.append("ping on the same connection failed: %s" % e)
    finally:
        conn.close()
    try:
        r = d.ping()
        if r.get("ok") is not True:
            problems.append("ping on a new connection: %s" % r)
    except (kxtest.Closed, OSError, ValueError) as e:
        problems.append("ping on a new connection failed: %s (daemon %s)"
                        % (e, "exited %s" % d.proc.returncode if d.proc.poll() is not None
                           else "running"))
    after = tree(d.root)
    allowed = set()
    for codes, subs in case.expect:
        if codes is None:
            for p in list(subs) + case.lands:
                parts = p.split("/")
                allowed.add(p)
                allowed.update("/".join(parts[:k]) + "/" for k in range(1, len(parts)))
    diff = [x for x in kxtest.tree_diff(before, after)
            if not (x.startswith("new: ") and x[5:] in allowed)
            and not (x.startswith("changed: ") and x[9:] in case.changed)]
    if diff:
        problems.append("output root changed: %s" % diff)
    tmps = temporaries(d.root)
    if tmps:
        problems.append("temporaries left: %s" % tmps)
    print("   [%3d] %-62s | sent %s | got %s%s" % (
        n, case.name[:62], shown(case.data), " ; ".join(got) or "nothing",
        "" if not problems else "  <-- " + "; ".join(problems)), flush=True)
    return problems


COUNTER = [0]


def run_group(ctx, cases):
    failed = []
    for case in cases:
        COUNTER[0] += 1
        d = ctx["token"] if case.daemon == "token" else ctx["main"]
        problems = run_case(d, COUNTER[0], case)
        if problems:
            failed.append("%s: %s" % (case.name, "; ".join(problems)))
    log("%d cases, %d failed" % (len(cases), len(failed)))
    check(not failed, "%d case(s) failed:\n      %s", len(failed), "\n      ".join(failed))


# ---- set-up and the tests ----------------------------------------------------------

def prepare_root(d):
    """The sentinel folder next to the root and the links and files inside it."""
    tmp = d.tmp
    outside = os.path.join(tmp, "outside")
    os.makedirs(outside, exist_ok=True)
    with open(os.path.join(outside, "sentinel.txt"), "w") as f:
        f.write("must stay\n")
    with open(os.path.join(outside, "victim.npz"), "wb") as f:
        f.write(b"not an npz, and must stay so\n")
    root = d.root
    os.symlink("../outside", os.path.join(root, "escape"))
    os.symlink("..", os.path.join(root, "up"))
    os.makedirs(os.path.join(root, "sub"))
    os.symlink(os.path.join(root, "sub"), os.path.join(root, "abslink"))
    os.symlink("sub", os.path.join(root, "inner"))
    os.symlink("../nowhere", os.path.join(root, "dangling"))
    os.symlink("../outside/victim.npz", os.path.join(root, "victim.npz"))
    with open(os.path.join(root, "afile"), "w") as f:
        f.write("a file, not a folder\n")
    os.makedirs(os.path.join(root, "adir.npz"))
    with open(os.path.join(root, "existing.npz"), "wb") as f:
        f.write(b"old\n")


def outside_state(d):
    """What must not change: the test's folder (minus the root), the absolute target, the
    home folder's would-be target."""
    state = {k: v for k, v in tree(d.tmp).items()
             if not k.startswith("root/") and k not in ("root", "daemon.log")}
    state["abs-target"] = os.path.lexists(ABS_TARGET) or os.path.lexists(ABS_TARGET + ".npz")
    state["home-target"] = os.path.lexists(os.path.expanduser("~/" + HOME_TARGET + ".npz"))
    return state


def setup():
    main = kxtest.Daemon()
    tok = kxtest.Daemon(token=TOKEN)
    ctx = {"main": main, "token": tok}
    DAEMONS.extend([main, tok])
    main.start()
    tok.start()
    prepare_root(main)
    ctx["outside_before"] = outside_state(main)
    ctx["root_before"] = tree(main.root)
    log("root %s prepared: %s" % (main.root, sorted(ctx["root_before"])))
    return ctx


def teardown(ctx):
    ctx["token"].stop()
    ctx["main"].stop()


DAEMONS = []


@R.test
def test_frames(ctx):
    """truncated prefix/header/payload, bad magic, lying and huge lengths"""
    run_group(ctx, frame_cases())


@R.test
def test_json(ctx):
    """headers that are not a JSON object: other values, garbage, bad UTF-8, deep nesting"""
    run_group(ctx, json_cases())


@R.test
def test_field_types(ctx):
    """a wrong JSON type (and out-of-set values) for every header field"""
    run_group(ctx, field_cases())


@R.test
def test_shapes(ctx):
    """zero, negative, huge, fractional, overflowing dimensions; disagreeing arrays"""
    run_group(ctx, shape_cases())


@R.test
def test_offsets(ctx):
    """offsets beyond 2^53/2^64, negative, overflowing with the length, past the payload,
    overlapping"""
    run_group(ctx, offset_cases())


@R.test
def test_values(ctx):
    """NaN/Inf, float64 beyond float32, scaled and reflected rotations, booleans"""
    run_group(ctx, value_cases())


@R.test
def test_paths(ctx):
    """every hostile stem, symbolic links out of the root, and names that are fine"""
    run_group(ctx, path_cases(ctx["main"], ctx["main"].tmp))


@R.test
def test_formats(ctx):
    """unknown formats and formats the skeleton does not support"""
    run_group(ctx, format_cases())


@R.test
def test_tokens(ctx):
    """a daemon with --token-file: missing, wrong, near-miss and mistyped tokens"""
    run_group(ctx, token_cases())


@R.test
def test_nothing_outside(ctx):
    """after the catalogue: nothing new or changed outside the root, no temporaries in it"""
    d = ctx["main"]
    now = outside_state(d)
    diff = kxtest.tree_diff(ctx["outside_before"], now)
    log("outside the root: %d entries checked, %s" % (len(now), diff or "unchanged"))
    check(not diff, "outside the root changed: %s", diff)
    check(not now["abs-target"], "%s was created", ABS_TARGET)
    check(not now["home-target"], "~/%s.npz was created", HOME_TARGET)
    with open(os.path.join(d.tmp, "outside", "victim.npz"), "rb") as f:
        check(f.read().startswith(b"not an npz"), "the link's target outside was written")
    for dd in (d, ctx["token"]):
        tmps = temporaries(dd.root)
        check(not tmps, "temporaries in %s: %s", dd.root, tmps)
    final = tree(d.root)
    new = sorted(k for k in final if k not in ctx["root_before"])
    log("root now holds %d entries; new ones (from the ok cases): %s" % (len(final), new))
    s = d.stats()
    log("main daemon stats: %s" % s)
    check(s.get("ok") is True, "stats failed: %s", s)


@R.test
def test_case_count(ctx):
    """the catalogue has at least 40 cases"""
    log("%d cases run" % COUNTER[0])
    check(COUNTER[0] >= 40, "only %d cases", COUNTER[0])


if __name__ == "__main__":
    try:
        rc = R.run(setup=setup, teardown=teardown)
    finally:
        for dd in DAEMONS:
            dd.kill()
    sys.exit(rc)
