#!/usr/bin/env python3
"""The files Kimodo itself writes are read: its converter's NPZ (float64 arrays, float
contacts, Fortran-order root_positions) and the newer release's SOMA model output
(foot_contacts [T, 6]), by convert, push --each, push and the Python client, to the same
motion as the float32 C-order file.

The Kimodo-converter-style files are built here from the examples with numpy, so the test
runs from any clone; the real files in ../shared/kimodo/kimodo-real (or $KX_KIMODO_REAL) are
read as well when they are there."""
import os
import shutil
import sys
import tempfile

import numpy as np

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_kimodo_files")
REAL = os.environ.get("KX_KIMODO_REAL") or os.path.normpath(
    os.path.join(kxtest.SOURCE, "..", "shared", "kimodo", "kimodo-real"))
sys.path.insert(0, os.path.join(kxtest.SOURCE, "client", "python", "src"))
TOL = 1e-5  # m: posed joints of the same motion read two ways


def convert(*args):
    return kxtest.run_cli(["convert"] + list(args))


def load(path):
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def kimodo_converter_style(src, dst, contacts6=False):
    """src's arrays as Kimodo's converter stores them: float64, float contacts (1.0/0.0),
    root_positions in Fortran order; with contacts6, [T, 6] contacts as the newer SOMA
    output has them (toe ends copy the toe bases)."""
    a = load(src)
    out = {}
    for k, v in a.items():
        if k == "foot_contacts":
            c = v.astype(np.float64)
            if contacts6:
                c = c[:, [0, 1, 1, 2, 3, 3]]
            out[k] = c
        elif v.dtype.kind == "f":
            out[k] = v.astype(np.float64)
        else:
            out[k] = v
    if "root_positions" in out:
        out["root_positions"] = np.asfortranarray(out["root_positions"])
    np.savez(dst, **out)
    with np.load(dst) as z:  # what numpy made of it
        check(z["foot_contacts"].dtype == np.float64, "contacts not float64 in %s", dst)
    return out


def reference(tmp, name):
    """The example converted as it is (float32, C order) to a Kimodo NPZ."""
    out = os.path.join(tmp, "ref_" + name)
    r = convert("-o", out, "--to", "npz", kxtest.example_path(name))
    check(r.rc == 0, "reference convert failed: %s", r.err)
    return load(os.path.join(out, "motion.npz"))


@R.test
def test_converter_npz_convert():
    """convert reads Kimodo-converter-style NPZ files (f8, float contacts, Fortran root) of
    every example to the motion of the float32 C-order file (posed joints <= 1e-5 m)"""
    tmp = tempfile.mkdtemp()
    try:
        for name in kxtest.examples():
            # a 77-joint NPZ first (what Kimodo's converter reads and writes for SOMA)
            ref = reference(tmp, name)
            src = os.path.join(tmp, "ref_" + name, "motion.npz")
            conv = os.path.join(tmp, name + "_conv.npz")
            full = kimodo_converter_style(src, conv)
            # and one the reader must rebuild from: f8 locals, Fortran-order root, contacts
            lean = os.path.join(tmp, name + "_lean.npz")
            np.savez(lean, **{k: full[k] for k in ("local_rot_mats", "root_positions",
                                                   "foot_contacts")})
            out = os.path.join(tmp, "out_" + name)
            r = convert("-o", out, "--to", "npz", conv, lean)
            check(r.rc == 0, "%s: convert of the f8/Fortran file failed: %s", name, r.err)
            got = load(os.path.join(out, name + "_lean.npz"))
            err = float(np.abs(got["posed_joints"] - ref["posed_joints"]).max())
            log("%s: posed joints rebuilt from f8 locals and a Fortran root within %.2e m"
                % (name, err))
            check(err <= TOL, "%s: rebuilt posed joints differ by %g m", name, err)
            got = load(os.path.join(out, name + "_conv.npz"))
            err = float(np.abs(got["posed_joints"] - ref["posed_joints"]).max())
            log("%s: posed joints within %.2e m of the float32 file's" % (name, err))
            check(err <= TOL, "%s: posed joints differ by %g m", name, err)
            check_equal(got["foot_contacts"].dtype, np.dtype(bool), "contacts dtype")
            check(np.array_equal(got["foot_contacts"], ref["foot_contacts"]),
                  "%s: contacts differ", name)
            check(np.allclose(got["root_positions"], ref["root_positions"], atol=1e-6),
                  "%s: root_positions differ (Fortran order misread?)", name)
    finally:
        shutil.rmtree(tmp)


@R.test
def test_contacts6_kept():
    """[T, 6] contacts (the newer Kimodo's SOMA output) are taken by convert and kept at
    [T, 6] in the NPZ written, also when resampling derives them again"""
    tmp = tempfile.mkdtemp()
    try:
        name = [e for e in kxtest.examples() if e.startswith("soma")][0]
        reference(tmp, name)
        src = os.path.join(tmp, "ref_" + name, "motion.npz")
        six = os.path.join(tmp, "six.npz")
        a = load(src)
        a["foot_contacts"] = a["foot_contacts"][:, [0, 1, 1, 2, 3, 3]]
        np.savez(six, **a)
        for extra, T in (([], len(a["posed_joints"])), (["--fps", "15"], None)):
            out = os.path.join(tmp, "out%d" % len(extra))
            r = convert("-o", out, "--to", "npz", *extra, six)
            check(r.rc == 0, "convert %s failed: %s", extra, r.err)
            got = load(os.path.join(out, "six.npz"))["foot_contacts"]
            log("%s: foot_contacts %s %s" % (extra or "as is", got.shape, got.dtype))
            check_equal(got.shape[1], 6, "contacts width")
            if T is not None:
                check(np.array_equal(got, a["foot_contacts"]), "contacts changed")
            check(np.array_equal(got[:, 2], got[:, 1]) and np.array_equal(got[:, 5], got[:, 4]),
                  "toe ends do not copy the toe bases")
    finally:
        shutil.rmtree(tmp)


def push_each_npz(d, path, stem):
    r = kxtest.run_cli(["push", "--socket", d.sock_path, "--each", "-o", stem,
                        "--formats", "npz", path])
    check(r.rc == 0, "push --each %s failed: %s", path, r.err)
    return load(d.path(r.lines()[0]))


@R.test
def test_push_each_reads_converter_npz():
    """push --each reads the converter-style files too, to the same posed joints"""
    tmp = tempfile.mkdtemp()
    d = kxtest.Daemon().start()
    try:
        for name in kxtest.examples():
            ref = reference(tmp, name)
            conv = os.path.join(tmp, name + ".npz")
            kimodo_converter_style(os.path.join(tmp, "ref_" + name, "motion.npz"), conv,
                                   contacts6=name.startswith("soma"))
            got = push_each_npz(d, conv, "each/" + name)
            err = float(np.abs(got["posed_joints"] - ref["posed_joints"]).max())
            log("%s: push --each within %.2e m; contacts %s" % (name, err,
                                                                 got["foot_contacts"].shape))
            check(err <= TOL, "%s: posed joints differ by %g m", name, err)
            check_equal(got["foot_contacts"].shape[1], 6 if name.startswith("soma") else 4,
                        "contacts width")
        d.stop()
    finally:
        d.kill()
        shutil.rmtree(tmp)


def model_outputs(tmp):
    """(name, path) of SOMA model outputs with [T, 6] contacts: Kimodo's own when there,
    else built from the examples the way its release widens them."""
    files = []
    for name in [e for e in kxtest.examples() if e.startswith("soma")]:
        real = os.path.join(REAL, name, "model.npz")
        if os.path.isfile(real):
            files.append((name, real))
            continue
        reference(tmp, name)
        a = load(os.path.join(tmp, "ref_" + name, "motion.npz"))
        a["foot_contacts"] = a["foot_contacts"][:, [0, 1, 1, 2, 3, 3]]
        p = os.path.join(tmp, name + "_model.npz")
        np.savez(p, **a)
        files.append((name, p))
    return files


@R.test
def test_model_output_contacts6_everywhere():
    """the newer Kimodo's SOMA model output ([T, 6] contacts) is accepted by push, push
    --each, the Python client and convert, its contacts kept at [T, 6]"""
    from kimodo_export import Client
    tmp = tempfile.mkdtemp()
    d = kxtest.Daemon().start()
    try:
        files = model_outputs(tmp)
        log("model outputs: %s" % ", ".join(p for _, p in files))
        for name, path in files:
            a = load(path)
            check_equal(a["foot_contacts"].shape[1], 6, "the model output's contacts width")
            r = kxtest.run_cli(["push", "--socket", d.sock_path, "--skeleton", "somaskel77",
                                "-o", "push/" + name, "--formats", "npz,bvh", path])
            check(r.rc == 0, "push: %s", r.err)
            got = load(d.path("push/%s.npz" % name))
            check(np.array_equal(got["foot_contacts"], a["foot_contacts"]), "push: contacts")
            got = push_each_npz(d, path, "each6/" + name)
            check(np.array_equal(got["foot_contacts"], a["foot_contacts"]), "push --each: contacts")
            with Client("unix:" + d.sock_path) as kx:
                paths = kx.export("py/" + name, model="Kimodo-SOMA-RP-v1", arrays=a,
                                  formats=["npz"])
            got = load(d.path(paths[0]))
            check(np.array_equal(got["foot_contacts"], a["foot_contacts"]), "Python: contacts")
            out = os.path.join(tmp, "conv_" + name)
            r = convert("-o", out, "--to", "npz,bvh", path)
            check(r.rc == 0, "convert: %s", r.err)
            got = load(os.path.join(out, os.path.splitext(os.path.basename(path))[0] + ".npz"))
            check(np.array_equal(got["foot_contacts"], a["foot_contacts"]), "convert: contacts")
        d.stop()
    finally:
        d.kill()
        shutil.rmtree(tmp)


@R.test
def test_real_converter_outputs_convert_back():
    """every conv.npz Kimodo's converter wrote converts back to BVH (SOMA) or CSV (G1)"""
    if not os.path.isdir(REAL):
        kxtest.skip("no %s (Kimodo's own files; ../shared beside the clone): a plain clone "
                    "has no such files; the other tests here build their like" % REAL,
                    allowed_in_ci=True)
    tmp = tempfile.mkdtemp()
    try:
        n = 0
        for name in sorted(os.listdir(REAL)):
            conv = os.path.join(REAL, name, "conv.npz")
            if not os.path.isfile(conv):
                continue
            fmt = "bvh" if name.startswith("soma") else "csv"
            out = os.path.join(tmp, name)
            r = convert("-o", out, "--to", fmt, conv)
            check(r.rc == 0, "%s: convert conv.npz --to %s failed: %s", name, fmt, r.err)
            check(os.path.isfile(os.path.join(out, "conv." + fmt)), "%s: no conv.%s", name, fmt)
            n += 1
        log("%d conv.npz files converted back" % n)
        check(n == 8, "expected 8 conv.npz files, found %d", n)
    finally:
        shutil.rmtree(tmp)


@R.test
def test_real_model_csv_values():
    """convert of Kimodo's own G1 model.npz --to csv gives its conv.csv's values (within
    float32 rounding: Kimodo prints %.18e of float32 values, we 9 significant digits)"""
    if not os.path.isdir(REAL):
        kxtest.skip("no %s (Kimodo's own files; ../shared beside the clone): a plain clone "
                    "has no such files; the other tests here build their like" % REAL,
                    allowed_in_ci=True)
    tmp = tempfile.mkdtemp()
    try:
        n = 0
        for name in sorted(os.listdir(REAL)):
            model = os.path.join(REAL, name, "model.npz")
            if not name.startswith("g1") or not os.path.isfile(model):
                continue
            out = os.path.join(tmp, name)
            r = convert("-o", out, "--to", "csv", model)
            check(r.rc == 0, "%s: %s", name, r.err)
            got = np.loadtxt(os.path.join(out, "model.csv"), delimiter=",")
            want = np.loadtxt(os.path.join(REAL, name, "conv.csv"), delimiter=",")
            check_equal(got.shape, want.shape, name + " shape")
            err = float(np.abs(got - want).max())
            log("%s: conv.csv within %.2e" % (name, err))
            check(err <= 1e-6, "%s: values differ by %g", name, err)
            n += 1
        check(n == 4, "expected 4 G1 model outputs, found %d", n)
    finally:
        shutil.rmtree(tmp)


if __name__ == "__main__":
    sys.exit(R.run())
