"""Error replies of a live daemon, sent with the raw KXP1 client. Each case uses its own
connection and checks: the error code, that the message names the field, that the output
root holds nothing new (files, folders, hidden temporaries), and then that the same
connection still serves a good request, except for frame errors, after which the daemon
must close the connection."""
import hashlib
import struct
import sys

import numpy as np

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_daemon_errors")

SOMA = kxtest.clip(kxtest.load_example("soma-01_single_text_prompt"), 10)
G1 = kxtest.clip(kxtest.load_example("g1-01_single_text_prompt"), 10)
T = 10


def soma(**changes):
    return kxtest.with_arrays(SOMA, **changes)


def good_request(conn, tag):
    stem = "good/" + tag
    r = conn.export(SOMA, skeleton="somaskel30", output=stem, formats=["npz"], id="good-" + tag)
    check(r.get("ok") is True, "good request after the error failed: %s", r)
    check_equal(r.get("paths"), [stem + ".npz"], "good request paths")
    check_equal(r.get("id"), "good-" + tag, "good request id")
    log("same connection then served a good request: %s" % r["paths"])


def expect_error(d, tag, send, code, fields, frame_error=False):
    """send(conn) sends the bad request and returns its reply. fields: substrings of which
    at least one must be in the message (the field's name)."""
    before = kxtest.snapshot(d.root)
    with d.connect(timeout=30) as conn:
        reply = send(conn)
        got_code, msg = kxtest.reply_error(reply)
        log("reply: %s" % reply)
        check(got_code == code, "expected %s, got %s", code, reply)
        check(isinstance(msg, str) and msg, "no error message: %s", reply)
        if fields:
            check(any(f in msg for f in fields), "message %r names none of %s", msg, fields)
        diff = kxtest.tree_diff(before, kxtest.snapshot(d.root))
        check(not diff, "output root changed after a failed request: %s", diff)
        if frame_error:
            check(conn.is_closed(), "the connection stayed open after %s", code)
            log("connection closed by the daemon, as it must be after a frame error")
        else:
            good_request(conn, tag)


def bad_export(arrays, hdr_changes=None, payload=None, **fields):
    """A sender for an export whose header fields/arrays are edited after packing."""
    def send(conn):
        f = {"skeleton": "somaskel30", "output": "bad/x", "formats": ["npz"]}
        f.update(fields)
        hdr, pl = kxtest.export_request(arrays, **f)
        if hdr_changes:
            hdr_changes(hdr)
        return conn.request(hdr, pl if payload is None else payload)
    return send


# ---- frame errors ------------------------------------------------------------------

@R.test
def test_bad_magic(d):
    """bad magic -> bad_frame, connection closed"""
    def send(conn):
        conn.send(b"KXQ1" + struct.pack("<IQ", 2, 0) + b"{}")
        return conn.recv_reply()
    expect_error(d, "magic", send, "bad_frame", ["magic"], frame_error=True)


@R.test
def test_header_too_large(d):
    """header_len over the limit -> too_large, connection closed"""
    def send(conn):
        conn.send(kxtest.MAGIC + struct.pack("<IQ", 64 << 20, 0))
        return conn.recv_reply()
    expect_error(d, "hlen", send, "too_large", ["header"], frame_error=True)


@R.test
def test_payload_too_large(d):
    """payload_len over the limit -> too_large, connection closed"""
    def send(conn):
        hb = b'{"op":"ping"}'
        conn.send(kxtest.MAGIC + struct.pack("<IQ", len(hb), 1 << 40) + hb)
        return conn.recv_reply()
    expect_error(d, "plen", send, "too_large", ["payload"], frame_error=True)


# ---- header errors -----------------------------------------------------------------

@R.test
def test_bad_json(d):
    """a header that is not JSON -> bad_json"""
    expect_error(d, "json", lambda c: c.request(b'{"op": "export", "output": '), "bad_json", [])


@R.test
def test_unknown_op(d):
    """op "frobnicate" -> unknown_op"""
    expect_error(d, "op", lambda c: c.request({"op": "frobnicate"}), "unknown_op",
                 ["op", "frobnicate"])


@R.test
def test_wrong_field_type(d):
    """fps given as a string -> bad_request naming fps"""
    expect_error(d, "fpstype", bad_export(soma(), fps="thirty"), "bad_request", ["fps"])


@R.test
def test_unknown_skeleton(d):
    """skeleton "somaskel31" -> unknown_skeleton"""
    expect_error(d, "skel", bad_export(soma(), skeleton="somaskel31"), "unknown_skeleton",
                 ["skeleton", "somaskel31"])


@R.test
def test_model_skeleton_disagree(d):
    """skeleton somaskel30 with a G1 model -> bad_request naming model"""
    expect_error(d, "model", bad_export(soma(), model="Kimodo-G1-SEED-v1"), "bad_request",
                 ["model"])


@R.test
def test_wrong_shape(d):
    """global_rot_mats [T,30,9] -> bad_shape"""
    a = soma(global_rot_mats=SOMA["global_rot_mats"].reshape(T, 30, 9))
    expect_error(d, "shape", bad_export(a), "bad_shape", ["global_rot_mats"])


@R.test
def test_wrong_joint_count(d):
    """posed_joints with 29 joints for somaskel30 -> bad_shape"""
    a = soma(posed_joints=np.ascontiguousarray(SOMA["posed_joints"][:, :29]))
    expect_error(d, "joints", bad_export(a), "bad_shape", ["posed_joints"])


@R.test
def test_zero_frames(d):
    """T = 0 -> bad_shape"""
    a = {k: v[:0] for k, v in SOMA.items()}
    expect_error(d, "t0", bad_export(a), "bad_shape", list(SOMA))


@R.test
def test_batch_sizes_disagree(d):
    """B = 2 for posed_joints, 3 for global_rot_mats -> bad_shape"""
    a = {"posed_joints": np.stack([SOMA["posed_joints"]] * 2),
         "global_rot_mats": np.stack([SOMA["global_rot_mats"]] * 3)}
    expect_error(d, "batch", bad_export(a), "bad_shape", ["posed_joints", "global_rot_mats"])


@R.test
def test_no_rotations(d):
    """only posed_joints (neither rotation array) -> bad_request"""
    expect_error(d, "norot", bad_export(soma(global_rot_mats=None)), "bad_request",
                 ["rot_mats"])


@R.test
def test_bad_dtype(d):
    """posed_joints as <i4 -> bad_dtype"""
    a = soma(posed_joints=SOMA["posed_joints"].astype("<i4"))
    expect_error(d, "dtype", bad_export(a), "bad_dtype", ["posed_joints"])


@R.test
def test_overlapping_offsets(d):
    """global_rot_mats starting inside posed_joints -> bad_request"""
    def edit(h):
        h["arrays"]["global_rot_mats"]["offset"] = 4
    expect_error(d, "overlap", bad_export(soma(), edit), "bad_request",
                 ["global_rot_mats", "posed_joints"])


@R.test
def test_offset_outside_payload(d):
    """foot_contacts offset past the end of the payload -> bad_request"""
    def edit(h):
        h["arrays"]["foot_contacts"]["offset"] += 1000
    expect_error(d, "outside", bad_export(soma(), edit), "bad_request", ["foot_contacts"])


@R.test
def test_payload_shorter_than_arrays(d):
    """the payload is 8 bytes short of the last array -> bad_request"""
    hdr, pl = kxtest.export_request(SOMA, skeleton="somaskel30", output="bad/x")
    expect_error(d, "short", lambda c: c.request(hdr, pl[:-8]), "bad_request",
                 ["foot_contacts"])


# ---- value errors ------------------------------------------------------------------

@R.test
def test_nan(d):
    """a NaN in global_rot_mats -> bad_values"""
    g = SOMA["global_rot_mats"].copy()
    g[3, 7, 1, 2] = np.nan
    expect_error(d, "nan", bad_export(soma(global_rot_mats=g)), "bad_values",
                 ["global_rot_mats"])


@R.test
def test_inf_positions(d):
    """an Inf in posed_joints -> bad_values"""
    p = SOMA["posed_joints"].copy()
    p[5, 0, 1] = np.inf
    expect_error(d, "inf", bad_export(soma(posed_joints=p)), "bad_values", ["posed_joints"])


@R.test
def test_scaled_rotation(d):
    """one rotation matrix scaled by 1.1 -> bad_values"""
    g = SOMA["global_rot_mats"].copy()
    g[2, 4] *= np.float32(1.1)
    expect_error(d, "scaled", bad_export(soma(global_rot_mats=g)), "bad_values",
                 ["global_rot_mats"])


@R.test
def test_bool_not_01(d):
    """foot_contacts (|u1) holding a 2 -> bad_values"""
    fc = SOMA["foot_contacts"].astype(np.uint8)
    fc[1, 2] = 2
    expect_error(d, "bool", bad_export(soma(foot_contacts=fc)), "bad_values", ["foot_contacts"])


# ---- paths and formats -------------------------------------------------------------

@R.test
def test_traversal_stem(d):
    """stem "../x" -> bad_path"""
    expect_error(d, "dotdot", bad_export(soma(), output="../x"), "bad_path", ["output"])


@R.test
def test_absolute_stem(d):
    """an absolute stem -> bad_path"""
    expect_error(d, "abs", bad_export(soma(), output="/tmp/kx-abs"), "bad_path", ["output"])


@R.test
def test_unsupported_format(d):
    """bvh for G1 -> unsupported_format"""
    send = bad_export(G1, skeleton="g1skel34", formats=["npz", "bvh"])
    expect_error(d, "bvhg1", send, "unsupported_format", ["bvh", "formats"])


@R.test
def test_empty_formats(d):
    """formats [] -> bad_request"""
    expect_error(d, "nofmt", bad_export(soma(), formats=[]), "bad_request", ["formats"])


def sha1(path):
    with open(path, "rb") as f:
        return hashlib.sha1(f.read()).hexdigest()


@R.test
def test_exists_then_overwrite(d):
    """existing target: exists without overwrite (file unchanged), ok with overwrite"""
    stem = "exists/a"
    other = kxtest.clip(kxtest.load_example("soma-03_full_body_keyframes"), T)
    with d.connect() as conn:
        r = conn.export(SOMA, skeleton="somaskel30", output=stem, formats=["npz"])
        check(r.get("ok") is True, "first export failed: %s", r)
        target = d.path(stem + ".npz")
        digest = sha1(target)
        before = kxtest.snapshot(d.root)
        r = conn.export(other, skeleton="somaskel30", output=stem, formats=["npz"])
        log("without overwrite: %s" % r)
        code, msg = kxtest.reply_error(r)
        check_equal(code, "exists", "code")
        check(stem in msg or "output" in msg, "message %r names neither the path nor output", msg)
        check_equal(sha1(target), digest, "target digest after the refused export")
        diff = kxtest.tree_diff(before, kxtest.snapshot(d.root))
        check(not diff, "output root changed after a refused export: %s", diff)
        r = conn.export(other, skeleton="somaskel30", output=stem, formats=["npz"],
                        overwrite=True)
        log("with overwrite: %s" % r)
        check(r.get("ok") is True, "overwrite failed: %s", r)
        check_equal(r.get("paths"), [stem + ".npz"], "paths")
    problems = kxtest.check_npz(target, kxtest.expected_npz(other, "somaskel30"))
    check(not problems, "overwritten file: %s", problems)
    check(sha1(target) != digest, "the overwritten file still has the old content")


@R.test
def test_batch_exists_writes_nothing(d):
    """a batch whose second file exists: exists, and the first file is not written either"""
    stem = "exists/batch"
    batch = {k: np.stack([v, v]) for k, v in SOMA.items()}
    with d.connect() as conn:
        r = conn.export(batch, skeleton="somaskel30", output=stem, formats=["npz"])
        check(r.get("ok") is True, "first export failed: %s", r)
    import os
    os.remove(d.path(stem + "/batch_00.npz"))
    log("removed %s/batch_00.npz, kept batch_01.npz" % stem)
    expect_error(d, "batch_exists", bad_export(batch, output=stem), "exists",
                 ["batch_01", "output"])
    check(not os.path.exists(d.path(stem + "/batch_00.npz")),
          "batch_00.npz was written although the request failed")


if __name__ == "__main__":
    sys.exit(R.run_with_daemon())
