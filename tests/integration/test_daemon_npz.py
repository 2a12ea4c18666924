"""Kimodo NPZ files written by a live daemon, pushed with the CLI (Unix and TCP, single
samples and 2-sample batches, stored and deflated) and with the raw client (f8 inputs,
local_rot_mats only), checked with numpy against tests/tools/kimodo_ref.py."""
import os
import sys
import tempfile

import numpy as np

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_daemon_npz")


def conn_args(d, transport):
    return ["--socket", d.sock_path] if transport == "unix" else ["--tcp", "%s:%d" % d.tcp]


def push(d, transport, files, skeleton, stem, extra=()):
    r = kxtest.run_cli(["push"] + conn_args(d, transport) + ["--skeleton", skeleton,
                       "--output", stem, "--formats", "npz"] + list(extra) + list(files))
    check(r.rc == 0, "push exited %d: %s", r.rc, r.err.strip())
    return r.lines()


def check_written(d, rel, expected, compressed=None):
    problems = kxtest.check_npz(d.path(rel), expected, compressed=compressed)
    check(not problems, "%s: %s", rel, "; ".join(problems))
    with np.load(d.path(rel), allow_pickle=False) as z:
        log("%s: %s" % (rel, ", ".join("%s %s%s" % (k, z[k].dtype, list(z[k].shape))
                                       for k in z.files)))


def single_samples(d, transport):
    for name in kxtest.examples():
        skel = kxtest.skeleton_of(name)
        inputs = kxtest.load_example(name)
        stem = "%s/single/%s" % (transport, name)
        paths = push(d, transport, [kxtest.example_path(name)], skel, stem)
        check_equal(paths, [stem + ".npz"], "paths for " + name)
        want = kxtest.expected_npz(inputs, skel)
        if skel == "somaskel30":
            check_equal(want["posed_joints"].shape[1], 77, "reference joints for SOMA")
        check_written(d, paths[0], want)


def batches(d, transport):
    pairs = [("soma-01_single_text_prompt", "soma-03_full_body_keyframes"),
             ("g1-01_single_text_prompt", "g1-03_full_body_keyframes"),
             ("soma-05_root_path", "soma-05_root_path")]  # the same clip twice
    for a, b in pairs:
        skel = kxtest.skeleton_of(a)
        stem = "%s/batch/%s" % (transport, a.split("_")[0] + ("_twice" if a == b else "_pair"))
        base = os.path.basename(stem)
        paths = push(d, transport, [kxtest.example_path(a), kxtest.example_path(b)], skel, stem)
        check_equal(paths, ["%s/%s_00.npz" % (stem, base), "%s/%s_01.npz" % (stem, base)],
                    "batch paths")
        check(not os.path.exists(d.path(stem + ".npz")), "a batch also wrote %s.npz", stem)
        for rel, name in zip(paths, (a, b)):
            check_written(d, rel, kxtest.expected_npz(kxtest.load_example(name), skel))


@R.test
def test_single_unix(d):
    """every example as one sample over the Unix socket"""
    single_samples(d, "unix")


@R.test
def test_single_tcp(d):
    """every example as one sample over TCP"""
    single_samples(d, "tcp")


@R.test
def test_batch_unix(d):
    """2-sample batches (two clips, and one clip twice) over the Unix socket"""
    batches(d, "unix")


@R.test
def test_batch_tcp(d):
    """2-sample batches over TCP"""
    batches(d, "tcp")


@R.test
def test_default_formats(d):
    """without --formats: SOMA writes only S.npz, G1 writes S.npz and S.csv"""
    soma, g1 = "soma-07_mixed_constraints", "g1-07_text_terrain"
    r = kxtest.run_cli(["push", "--socket", d.sock_path, "--model", "Kimodo-SOMA-RP-v1",
                        "--output", "defaults/soma", kxtest.example_path(soma)])
    check(r.rc == 0, "push exited %d: %s", r.rc, r.err.strip())
    check_equal(r.lines(), ["defaults/soma.npz"], "SOMA default paths")
    check_written(d, "defaults/soma.npz", kxtest.expected_npz(kxtest.load_example(soma),
                                                              "somaskel30"))
    r = kxtest.run_cli(["push", "--socket", d.sock_path, "--skeleton", "g1skel34",
                        "--output", "defaults/g1", kxtest.example_path(g1)])
    check(r.rc == 0, "push exited %d: %s", r.rc, r.err.strip())
    check_equal(sorted(r.lines()), ["defaults/g1.csv", "defaults/g1.npz"], "G1 default paths")
    for p in r.lines():
        check(os.path.isfile(d.path(p)), "%s does not exist", p)
    check_written(d, "defaults/g1.npz", kxtest.expected_npz(kxtest.load_example(g1), "g1skel34"))


@R.test
def test_compressed(d):
    """--compress: members deflated, same values (single and batch)"""
    name = "soma-01_single_text_prompt"
    inputs = kxtest.load_example(name)
    want = kxtest.expected_npz(inputs, "somaskel30")
    paths = push(d, "unix", [kxtest.example_path(name)], "somaskel30", "compressed/one",
                 ["--compress"])
    check_equal(paths, ["compressed/one.npz"], "paths")
    check_written(d, paths[0], want, compressed=True)
    # the uncompressed push of the same clip (test_single_unix) is stored, not deflated
    stored = "unix/single/%s.npz" % name
    if os.path.exists(d.path(stored)):
        check_written(d, stored, want, compressed=False)
    g1 = "g1-05_root_path"
    paths = push(d, "tcp", [kxtest.example_path(g1)] * 2, "g1skel34", "compressed/batch",
                 ["--compress"])
    check_equal(paths, ["compressed/batch/batch_00.npz", "compressed/batch/batch_01.npz"],
                "paths")
    for p in paths:
        check_written(d, p, kxtest.expected_npz(kxtest.load_example(g1), "g1skel34"),
                      compressed=True)


@R.test
def test_cli_reads_deflated_input(d):
    """the CLI pushes an np.savez_compressed input like a stored one"""
    name = "g1-01_single_text_prompt"
    inputs = kxtest.load_example(name)
    with tempfile.TemporaryDirectory() as tmp:
        src = os.path.join(tmp, "deflated.npz")
        np.savez_compressed(src, **inputs)
        paths = push(d, "unix", [src], "g1skel34", "deflated_input/g1")
    check_equal(paths, ["deflated_input/g1.npz"], "paths")
    check_written(d, paths[0], kxtest.expected_npz(inputs, "g1skel34"))


@R.test
def test_raw_f8_inputs(d):
    """raw client: float64 posed_joints and global_rot_mats are stored as float32"""
    name = "soma-03_full_body_keyframes"
    inputs = kxtest.load_example(name)
    f8 = {k: (v.astype(np.float64) if v.dtype.kind == "f" else v) for k, v in inputs.items()}
    with d.connect() as c:
        r = c.export(f8, skeleton="somaskel30", output="raw/f8", formats=["npz"])
    log("reply:", r)
    check(r.get("ok") is True, "export failed: %s", r)
    check_equal(r.get("paths"), ["raw/f8.npz"], "paths")
    check_equal(r.get("samples"), 1, "samples")
    check_equal(r.get("frames"), inputs["posed_joints"].shape[0], "frames")
    check_written(d, "raw/f8.npz", kxtest.expected_npz(f8, "somaskel30"))


@R.test
def test_raw_local_rot_mats_only(d):
    """raw client: only local_rot_mats; global, root and posed joints are derived"""
    for name, skel in (("soma-05_root_path", "somaskel30"), ("g1-07_text_terrain", "g1skel34")):
        g = kxtest.load_example(name)["global_rot_mats"]
        parents = kimodo_parents(skel)
        local = kxtest.kimodo_ref.local_from_global(g, parents).astype(np.float32)
        stem = "raw/local_only_" + skel
        with d.connect() as c:
            r = c.export({"local_rot_mats": local}, skeleton=skel, output=stem,
                         formats=["npz"], id="local-" + skel)
        log("reply:", r)
        check(r.get("ok") is True, "export failed: %s", r)
        check_equal(r.get("id"), "local-" + skel, "echoed id")
        check_equal(r.get("paths"), [stem + ".npz"], "paths")
        want = kxtest.expected_npz({"local_rot_mats": local}, skel)
        check_equal(list(want), ["local_rot_mats", "global_rot_mats", "posed_joints",
                                 "root_positions"], "reference keys")
        check_written(d, stem + ".npz", want)


def kimodo_parents(skel):
    return kxtest.kimodo_ref.load_skeleton(skel)["parents"]


@R.test
def test_raw_batch_passthrough(d):
    """raw client: a [2,T,...] batch with an extra float64 array passed through as float32"""
    a = kxtest.clip(kxtest.load_example("g1-01_single_text_prompt"), 40)
    b = kxtest.clip(kxtest.load_example("g1-03_full_body_keyframes"), 40)
    batch = {k: np.stack([a[k], b[k]]) for k in a}
    batch["my_extra"] = np.arange(2 * 40 * 5, dtype=np.float64).reshape(2, 40, 5) / 7.0
    with d.connect() as c:
        r = c.export(batch, skeleton="g1skel34", output="raw/passthrough", formats=["npz"])
    log("reply:", r)
    check(r.get("ok") is True, "export failed: %s", r)
    check_equal(r.get("paths"), ["raw/passthrough/passthrough_00.npz",
                                 "raw/passthrough/passthrough_01.npz"], "paths")
    check_equal(r.get("samples"), 2, "samples")
    want = kxtest.expected_npz(batch, "g1skel34", batched=True)
    check_equal(list(want[0])[-1], "my_extra", "reference puts the extra array last")
    for p, w in zip(r["paths"], want):
        check_written(d, p, w)


if __name__ == "__main__":
    sys.exit(R.run_with_daemon(tcp=True))
