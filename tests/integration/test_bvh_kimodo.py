#!/usr/bin/env python3
"""The default BVH (`bvh_euler: "wrapped"`) is Kimodo's own text, checked against files Kimodo
wrote: ../shared/kimodo/golden/*/motion.bvh for every SOMA example pushed to the daemon
(generate.py's writer, which the daemon replaces), ../shared/kimodo/kimodo-real/<clip>/
kimodo.bvh for the daemon's push of Kimodo's model output model.npz, and conv.bvh for
`convert model.npz --to bvh` (kimodo_convert's, which `convert` replaces). Hierarchy lines
identical; every motion token in Python's repr(round(v, 6)) form, within 2e-6 of Kimodo's
value; every angle within [-180, 180]; `bvh_euler: "unwrapped"` keeps the old "%.6f" text.

Without ../shared (a clean clone) the same checks run on tests/data/kimodo_bvh (every 15th
frame of Kimodo's files and of model.npz, written by tests/tools/make_kimodo_bvh_refs.py; a
motion line depends on its own frame only) with the examples in tests/data/examples, the
golden clips' input.npz (golden/*/motion.bvh equals kimodo.bvh byte for byte).
$KX_KIMODO_SHARED names another ../shared/kimodo (a missing folder: the clean-clone run)."""
import os
import re
import shutil
import tempfile

import numpy as np

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_bvh_kimodo")

SHARED = os.environ.get("KX_KIMODO_SHARED") or os.path.normpath(
    os.path.join(kxtest.SOURCE, "..", "shared", "kimodo"))
GOLDEN = os.environ.get("KX_GOLDEN") or os.path.join(SHARED, "golden")
REAL = os.path.join(SHARED, "kimodo-real")
COPY = os.path.join(kxtest.DATA, "kimodo_bvh")
STEP = 15  # the copies' frame step (make_kimodo_bvh_refs.py)
TOL = 2e-6
KEYS = ("local_rot_mats", "global_rot_mats", "root_positions")


def soma_clips():
    return sorted(c for c in os.listdir(COPY) if c.startswith("soma-"))


def have_shared():
    return os.path.isdir(REAL) and os.path.isdir(GOLDEN)


def split_bvh(text):
    lines = text.split("\n")
    check(lines[-1] == "", "the file does not end with a newline")
    i = lines.index("MOTION")
    return lines[:i + 3], lines[i + 3:-1]


def py_text(tok):
    """Python's repr(round(v, 6)) of the number a token holds."""
    return repr(round(float(tok), 6))


def compare_kimodo_text(ours, ref, what):
    """Ours against Kimodo's text; returns (max difference, tokens not byte-equal)."""
    ha, ra = split_bvh(ours)
    hb, rb = split_bvh(ref)
    check_equal(ha, hb, what + ": hierarchy, Frames and Frame Time lines")
    check_equal(len(ra), len(rb), what + ": motion lines")
    chans = [int(ln.split()[1]) for ln in ha if ln.strip().startswith("CHANNELS")]
    angles = np.ones(sum(chans), bool)
    angles[[0, 1, 2, 6, 7, 8]] = False  # Root's and Hips' positions
    worst, unequal = 0.0, 0
    for t, (la, lb) in enumerate(zip(ra, rb)):
        check(la.endswith(" ") == lb.endswith(" "), "%s: line %d ends differently", what, t)
        ta, tb = la.split(), lb.split()
        check_equal(len(ta), len(tb), "%s: values on motion line %d" % (what, t))
        va = np.array([float(v) for v in ta])
        bad = [v for v in ta if py_text(v) != v]
        check(not bad, "%s: line %d: %s not in repr(round(v, 6)) form", what, t, bad[:5])
        d = np.abs(va - np.array([float(v) for v in tb]))
        k = int(np.argmax(d))
        check(d[k] <= TOL, "%s: line %d value %d: %s, Kimodo %s", what, t, k, ta[k], tb[k])
        check(np.abs(va[angles]).max() <= 180.0, "%s: line %d: an angle beyond 180", what, t)
        worst = max(worst, float(d.max()))
        unequal += sum(x != y for x, y in zip(ta, tb))
    return worst, unequal


def thinned(src, dst, keys, step=1, contacts4=False):
    """An NPZ of src's `keys` (every step-th frame); contacts4: foot_contacts [T, 6] sliced to
    [T, 4] ([L_heel, L_toe, R_heel, R_toe]) while our readers take [T, 4] only (another
    change adds [T, 6]); the BVH does not read contacts."""
    with np.load(src) as z:
        out = {k: np.ascontiguousarray(z[k][::step]) for k in keys if k in z}
        if contacts4 and "foot_contacts" in z:
            fc = z["foot_contacts"][::step]
            out["foot_contacts"] = np.ascontiguousarray(fc[:, [0, 1, 3, 4]] if fc.shape[1] == 6
                                                        else fc)
    np.savez(dst, **out)
    return dst


def push(d, path, skeleton, stem, *flags):
    r = kxtest.run_cli(["push", "--socket", d.sock_path, "--skeleton", skeleton, "--output",
                        stem, "--formats", "bvh"] + list(flags) + [path], quiet=True)
    check(r.rc == 0, "push %s failed (%d): %s", path, r.rc, r.err)
    with open(d.path(stem + ".bvh"), encoding="utf-8") as f:
        return f.read()


def read(path):
    with open(path, encoding="utf-8") as f:
        return f.read()


def model_and_refs(clip, tmp):
    """(model NPZ to push or convert, kimodo.bvh text, conv.bvh text) for clip."""
    if have_shared():
        src = os.path.join(REAL, clip)
        model = thinned(os.path.join(src, "model.npz"), os.path.join(tmp, clip + ".npz"),
                        KEYS + ("smooth_root_pos", "global_root_heading", "posed_joints"),
                        contacts4=True)
        return model, read(os.path.join(src, "kimodo.bvh")), read(os.path.join(src, "conv.bvh"))
    c = os.path.join(COPY, clip)
    return (os.path.join(c, "model.npz"), read(os.path.join(c, "kimodo.bvh")),
            read(os.path.join(c, "conv.bvh")))


@R.test
def golden_examples(d):
    """every SOMA example (30 joints) pushed to the daemon gives golden/*/motion.bvh's text"""
    tmp = tempfile.mkdtemp()
    try:
        for clip in soma_clips():
            if have_shared():
                src, ref = os.path.join(GOLDEN, clip, "input.npz"), read(
                    os.path.join(GOLDEN, clip, "motion.bvh"))
            else:
                src = thinned(kxtest.example_path(clip), os.path.join(tmp, clip + ".npz"),
                              ("posed_joints", "global_rot_mats", "foot_contacts"), STEP)
                ref = read(os.path.join(COPY, clip, "kimodo.bvh"))
            text = push(d, src, "somaskel30", "golden/" + clip)
            worst, unequal = compare_kimodo_text(text, ref, clip)
            log("%s: %s: max difference %.1e, %d tokens not byte-equal, file %s" % (
                clip, "golden" if have_shared() else "tests/data copy", worst, unequal,
                "identical" if text == ref else "differs"))
    finally:
        shutil.rmtree(tmp)


@R.test
def daemon_model_output(d):
    """the daemon's push of Kimodo's model output gives generate.py's kimodo.bvh text"""
    tmp = tempfile.mkdtemp()
    try:
        for clip in soma_clips():
            model, kimodo, _ = model_and_refs(clip, tmp)
            text = push(d, model, "somaskel77", "real/" + clip)
            worst, unequal = compare_kimodo_text(text, kimodo, clip + " kimodo.bvh")
            log("%s: max difference %.1e, %d tokens not byte-equal, file %s"
                % (clip, worst, unequal, "identical" if text == kimodo else "differs"))
    finally:
        shutil.rmtree(tmp)


@R.test
def convert_model_output(d):
    """`convert model.npz --to bvh` gives kimodo_convert's conv.bvh text (the stored locals,
    not generate.py's: the two differ by up to 0.007 deg)"""
    tmp = tempfile.mkdtemp()
    try:
        for clip in soma_clips():
            model, kimodo, conv = model_and_refs(clip, tmp)
            out = os.path.join(tmp, "out")
            r = kxtest.run_cli(["convert", "-o", out, "--to", "bvh", "--output", clip, model])
            check(r.rc == 0, "convert %s failed (%d): %s", clip, r.rc, r.err)
            text = read(os.path.join(out, clip + ".bvh"))
            worst, unequal = compare_kimodo_text(text, conv, clip + " conv.bvh")
            # the two Kimodo paths differ: the test would pass on the wrong one otherwise
            a = np.array([float(v) for ln in split_bvh(kimodo)[1] for v in ln.split()])
            b = np.array([float(v) for ln in split_bvh(conv)[1] for v in ln.split()])
            check(np.abs(a - b).max() > 10 * TOL, "%s: kimodo.bvh and conv.bvh agree; the "
                  "check cannot tell the two paths apart", clip)
            log("%s: max difference %.1e, %d tokens not byte-equal, file %s (generate.py's "
                "differs from it by up to %.4f deg)" % (clip, worst, unequal,
                                                         "identical" if text == conv else
                                                         "differs", np.abs(a - b).max()))
    finally:
        shutil.rmtree(tmp)


@R.test
def unwrapped_keeps_fixed_text(d):
    """`--bvh-euler unwrapped` writes the old text: "%.6f" everywhere, unwrapped curves"""
    clip = soma_clips()[0]
    text = push(d, kxtest.example_path(clip), "somaskel30", "unwrapped/" + clip,
                "--bvh-euler", "unwrapped")
    head, rows = split_bvh(text)
    check("  OFFSET 0 0 0" in head, "the Root OFFSET is not the old '0 0 0'")
    fixed = re.compile(r"^-?\d+\.\d{6}$")
    bad = [v for ln in rows for v in ln.split(" ") if not fixed.match(v)]
    check(not bad, "%d motion values not in %%.6f form: %s", len(bad), bad[:5])


if __name__ == "__main__":
    raise SystemExit(R.run_with_daemon())
