"""Edges of the header and value rules, answered as PROTOCOL.md states them: a zero dimension
makes an array's size 0 whatever the other dimensions (4.3), a header starting with a UTF-8
byte order mark is bad_json (1), and the float32 range rule for <f8 input is symmetric (4.3):
a value that rounds to FLT_MAX is accepted, one that rounds to infinity is refused, and one
that underflows is stored as float32 stores it."""
import json
import struct
import sys
import zipfile

import numpy as np

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_contract_edges")
BIG = 2 ** 53
FLT_MAX = float(np.finfo(np.float32).max)
ROUNDS_TO_INF = float.fromhex("0x1.ffffffp127")  # FLT_MAX + half an ulp


def soma():
    name = next(n for n in kxtest.examples() if kxtest.skeleton_of(n) == "somaskel30")
    return kxtest.clip(kxtest.load_example(name), 4)


def npy_shape(npz_path, member):
    """The shape written in a member's npy header (numpy itself refuses to build an empty
    array whose other dimensions overflow, so the header is read directly)."""
    with zipfile.ZipFile(npz_path) as z:
        raw = z.read(member + ".npy")
    hlen = struct.unpack("<H", raw[8:10])[0]
    header = raw[10:10 + hlen].decode("latin-1")
    return eval(header, {})["shape"]  # numpy's own header is a Python literal


@R.test
def test_zero_dimension_anywhere(d):
    """[2^53, 2^53, 0] and [0, 2^53, 2^53, 2^53] are both 0 bytes: accepted, passed through"""
    with d.connect() as c:
        for i, shape in enumerate(([BIG, BIG, 0], [0, BIG, BIG, BIG])):
            hdr, payload = kxtest.export_request(soma(), output="zero/%d" % i,
                                                 skeleton="somaskel30", formats=["npz"])
            hdr["arrays"]["empty"] = {"dtype": "<f4", "shape": shape, "offset": 0}
            r = c.request(hdr, payload)
            log("shape %s: %s" % (shape, r))
            check(r.get("ok"), "shape %s refused: %r", shape, r)
            check_equal(list(npy_shape(d.path("zero/%d.npz" % i), "empty")), shape,
                        "the empty member's shape")
        # a product that overflows with no zero stays bad_shape
        hdr, payload = kxtest.export_request(soma(), output="zero/over", skeleton="somaskel30")
        hdr["arrays"]["big"] = {"dtype": "<f4", "shape": [BIG, BIG, 1], "offset": 0}
        r = c.request(hdr, payload)
        check_equal(kxtest.reply_error(r)[0], "bad_shape", "an overflowing shape's code")


@R.test
def test_byte_order_mark_is_bad_json(d):
    """EF BB BF before {"op":"ping"}: bad_json (the header is exactly one JSON value)"""
    with d.connect() as c:
        r = c.request(b'\xef\xbb\xbf{"op":"ping"}')
        log("BOM ping: %s" % r)
        code, msg = kxtest.reply_error(r)
        check_equal(code, "bad_json", "a BOM's code")
        check("byte order mark" in msg, "message %r does not name the BOM", msg)
        check(c.request({"op": "ping"}).get("ok"), "the connection stays usable")


@R.test
def test_float32_range_is_symmetric(d):
    """<f8 values: rounding to FLT_MAX accepted (stored as FLT_MAX), rounding to infinity
    refused, underflow (1e-300, 1e-40) stored as the float32 cast stores it"""
    base = soma()
    cases = [(3.4028235e38, None), (-3.4028235e38, None),
             (np.nextafter(ROUNDS_TO_INF, 0), None), (ROUNDS_TO_INF, "bad_values"),
             (-ROUNDS_TO_INF, "bad_values"), (1e39, "bad_values"),
             (1e-300, None), (-1e-300, None), (1e-40, None)]
    with d.connect() as c:
        for i, (v, want) in enumerate(cases):
            arrays = dict(base)
            smooth = np.zeros((4, 3), "<f8")
            smooth[1, 2] = v
            arrays["smooth_root_pos"] = smooth
            r = c.export(arrays, output="f32/%d" % i, skeleton="somaskel30", formats=["npz"])
            log("%r: %s" % (v, r.get("ok") or r.get("error")))
            if want is not None:
                code, msg = kxtest.reply_error(r)
                check_equal(code, want, "code for %r" % v)
                check("smooth_root_pos" in msg, "message %r does not name the array", msg)
                continue
            check(r.get("ok"), "%r refused: %r", v, r)
            got = np.load(d.path("f32/%d.npz" % i))["smooth_root_pos"][1, 2]
            check_equal(got.tobytes(), np.float32(v).tobytes(), "stored float32 of %r" % v)
            check(abs(float(got)) <= FLT_MAX, "stored value is finite")


def setup():
    return kxtest.Daemon().start()


if __name__ == "__main__":
    sys.exit(R.run(setup=setup, teardown=lambda d: d.stop()))
