"""G1 MuJoCo qpos CSVs written by a live daemon: paths for one and several samples, written by
default for g1skel34 next to the NPZ, values against the numpy reference of Kimodo's rule
(tests/tools/kimodo_g1_ref.py) on every frame, `csv_header`, `"g1_projection": "exact"`,
`"csv_quat": "xyzw"` (the default file with the quaternion columns reordered, replayed in
MuJoCo after reordering back), refusal for other skeletons with nothing written; then the daemon's CSVs are replayed in
MuJoCo by tests/interop/mujoco_replay.c ($KX_BIN/mujoco_replay), which must exist: without
MuJoCo this test fails, it does not skip."""
import os
import re
import subprocess

import numpy as np

import kxtest
from kxtest import check, check_equal, log

import kimodo_g1_ref  # tests/tools, on the path through kxtest

R = kxtest.Runner("test_g1_csv")
MODEL = kimodo_g1_ref.G1Model()
REPLAY = os.path.join(kxtest.BIN, "mujoco_replay")
MJCF = os.path.join(kxtest.DATA, "g1", "g1_mujoco22.xml")

ANGLE_TOL = 1e-5  # rad
POS_TOL = 1e-6    # m (and for quaternion components)


def g1_examples():
    return [n for n in kxtest.examples() if kxtest.skeleton_of(n) == "g1skel34"]


def input_arrays(name, frames=None):
    a = kxtest.load_example(name)
    if frames is not None:
        a = kxtest.clip(a, frames)
    return {k: a[k] for k in ("posed_joints", "global_rot_mats", "foot_contacts")}


def expected(arrays, exact=False):
    return MODEL.qpos(arrays["global_rot_mats"], arrays["posed_joints"][:, 0], exact=exact)


def export(d, arrays, **fields):
    with d.connect(timeout=300) as c:
        return c.export(arrays, skeleton="g1skel34", **fields)


def check_ok(reply, what):
    code, msg = kxtest.reply_error(reply)
    check(code is None, "%s: error %s: %s", what, code, msg)


def read_csv(path, header=False):
    """(header names or None, float64 [T, 36]); strict: 36 numbers a row, '\\n' endings."""
    with open(path, "rb") as f:
        text = f.read().decode("ascii")
    check(text.endswith("\n"), "%s does not end with a newline", path)
    check("\r" not in text, "%s has CR characters", path)
    lines = text[:-1].split("\n")
    names = None
    if header:
        names = lines[0].split(",")
        lines = lines[1:]
    else:
        check(re.match(r"^-?[0-9]", lines[0]) is not None, "%s starts with a non-number line: %r",
              path, lines[0][:60])
    rows = []
    for i, ln in enumerate(lines):
        f = ln.split(",")
        check(len(f) == 36, "%s row %d has %d values", path, i, len(f))
        rows.append([float(v) for v in f])
    return names, np.array(rows, dtype=np.float64)


def compare(got, want, what):
    check_equal(got.shape, want.shape, what + ": shape")
    want = want.astype(np.float64)
    dpos = np.abs(got[:, :3] - want[:, :3]).max()
    dq = np.abs(got[:, 3:7] - want[:, 3:7]).max()
    dang = np.abs(got[:, 7:] - want[:, 7:])
    t, j = np.unravel_index(np.argmax(dang), dang.shape)
    check(dpos <= POS_TOL, "%s: root position off by %.3g m", what, dpos)
    check(dq <= POS_TOL, "%s: root quaternion off by %.3g", what, dq)
    check(dang.max() <= ANGLE_TOL, "%s: frame %d %s off by %.3g rad", what, t,
          MODEL.hinges[j]["joint"], dang.max())
    qn = np.abs(np.linalg.norm(got[:, 3:7], axis=1) - 1.0).max()
    check(qn <= 1e-5, "%s: quaternion norm off by %.3g", what, qn)
    log("%s: %d frames match the reference (pos %.1e m, quat %.1e, angles %.1e rad)"
        % (what, got.shape[0], dpos, dq, dang.max()))


# ---- tests ------------------------------------------------------------------------------

@R.test
def test_single_default(d):
    """every G1 example as one sample without `formats`: S.npz and S.csv, Kimodo's rule"""
    for name in g1_examples():
        arrays = input_arrays(name)
        stem = "single/" + name
        r = export(d, arrays, output=stem)
        check_ok(r, name)
        check_equal(sorted(r["paths"]), sorted([stem + ".csv", stem + ".npz"]), name + " paths")
        check(os.path.isfile(d.path(stem + ".npz")), "%s.npz missing", stem)
        _, got = read_csv(d.path(stem + ".csv"))
        compare(got, expected(arrays), name)


@R.test
def test_exact_and_header(d):
    """`"g1_projection": "exact"` and `csv_header` with formats ["csv"]: only the CSV"""
    name = g1_examples()[0]
    arrays = input_arrays(name)
    r = export(d, arrays, output="opts/exact", formats=["csv"], g1_projection="exact")
    check_ok(r, "exact")
    check_equal(r["paths"], ["opts/exact.csv"], "exact paths")
    check(not os.path.exists(d.path("opts/exact.npz")), "an NPZ was written though not asked")
    _, exact = read_csv(d.path("opts/exact.csv"))
    compare(exact, expected(arrays, exact=True), name + " exact")
    r = export(d, arrays, output="opts/default", formats=["csv"])
    check_ok(r, "default")
    _, default = read_csv(d.path("opts/default.csv"))
    diff = np.abs(exact[:, 7:] - default[:, 7:]).max(axis=0)
    tilted = [MODEL.hinges[i]["joint"] for i in np.nonzero(diff > 1e-4)[0]]
    log("exact differs from kimodo by > 1e-4 rad on: %s" % ", ".join(tilted))
    check(len(tilted) > 0, "the exact rule gave the same angles as Kimodo's")
    check(np.array_equal(exact[:, :7], default[:, :7]), "the root columns depend on the rule")

    r = export(d, arrays, output="opts/header.csv", formats=["csv"], csv_header=True,
               g1_projection="kimodo")
    check_ok(r, "header")
    check_equal(r["paths"], ["opts/header.csv"], "header paths (stem ending in .csv)")
    names, rows = read_csv(d.path("opts/header.csv"), header=True)
    check_equal(names, MODEL.header(), "header names")
    check_equal(len(names), 36, "header columns")
    check(np.array_equal(rows, default), "rows under a header differ from the plain CSV")
    log("header: %s,...,%s" % (",".join(names[:8]), names[-1]))


@R.test
def test_several_samples(d):
    """a 2-sample batch (two clips cut to one length): S/b_00.{npz,csv}, S/b_01.{npz,csv}"""
    names = g1_examples()[:2]
    T = min(kxtest.load_example(n)["global_rot_mats"].shape[0] for n in names)
    per = [input_arrays(n, T) for n in names]
    batch = {k: np.stack([p[k] for p in per]) for k in per[0]}
    r = export(d, batch, output="batch/robots", csv_header=True)
    check_ok(r, "batch")
    want = ["batch/robots/robots_%02d.%s" % (b, ext) for b in range(2) for ext in ("npz", "csv")]
    check_equal(sorted(r["paths"]), sorted(want), "batch paths")
    check(not os.path.exists(d.path("batch/robots.csv")), "a batch also wrote robots.csv")
    for b, arrays in enumerate(per):
        rel = "batch/robots/robots_%02d.csv" % b
        hdr, got = read_csv(d.path(rel), header=True)
        check_equal(hdr, MODEL.header(), rel + " header")
        compare(got, expected(arrays), rel)


@R.test
def test_non_g1_refused(d):
    """`csv` for SOMA (30 joints) and SMPL-X is unsupported_format and writes nothing"""
    soma = next(n for n in kxtest.examples() if kxtest.skeleton_of(n) == "somaskel30")
    s_arrays = kxtest.clip(kxtest.load_example(soma), 10)
    eye = np.broadcast_to(np.eye(3, dtype=np.float32), (10, 22, 3, 3)).copy()
    cases = [("somaskel30", s_arrays, ["csv"]), ("somaskel30", s_arrays, ["npz", "csv"]),
             ("smplx22", {"global_rot_mats": eye}, ["csv"])]
    for skel, arrays, formats in cases:
        before = kxtest.snapshot(d.root)
        with d.connect(timeout=60) as c:
            r = c.export(arrays, skeleton=skel, output="refused/x", formats=formats)
        code, msg = kxtest.reply_error(r)
        check_equal(code, "unsupported_format", "%s %s error code" % (skel, formats))
        log("%s %s -> %s: %s" % (skel, formats, code, msg))
        changes = kxtest.tree_diff(before, kxtest.snapshot(d.root))
        check(not changes, "the output root changed: %s", changes)


@R.test
def test_bad_projection(d):
    """an unknown `g1_projection` is bad_request naming the field"""
    arrays = input_arrays(g1_examples()[0], 5)
    r = export(d, arrays, output="bad/x", g1_projection="twist")
    code, msg = kxtest.reply_error(r)
    check_equal(code, "bad_request", "error code")
    check("g1_projection" in (msg or ""), "message does not name the field: %r", msg)
    check(not os.path.exists(d.path("bad")), "something was written")

XYZW = list(range(3)) + [4, 5, 6, 3] + list(range(7, 36))  # default columns in xyzw order
WXYZ = list(range(3)) + [6, 3, 4, 5] + list(range(7, 36))  # and back


def csv_fields(path):
    with open(path, encoding="ascii") as f:
        return [ln.split(",") for ln in f.read().splitlines()]


@R.test
def test_csv_quat_xyzw(d):
    """`"csv_quat": "xyzw"` is the default file with root_qw moved after root_qz (values
    and header), both rules; a bad value is bad_request naming csv_quat; and the xyzw files,
    reordered back, pass the MuJoCo replay"""
    check(os.access(REPLAY, os.X_OK),
          "%s is missing: MuJoCo (libmujoco-dev) was not found when configuring", REPLAY)
    args = [REPLAY, "--model", MJCF]
    for i, name in enumerate(g1_examples()):
        arrays = input_arrays(name)
        back = []
        for rule in ("kimodo", "exact"):
            stem = "quat/%s_%s" % (name, rule)
            for q in ("wxyz", "xyzw"):
                r = export(d, arrays, output="%s_%s" % (stem, q), formats=["csv"],
                           g1_projection=rule, csv_quat=q, csv_header=(i % 2 == 0))
                check_ok(r, "%s %s %s" % (name, rule, q))
            a, b = csv_fields(d.path(stem + "_wxyz.csv")), csv_fields(d.path(stem + "_xyzw.csv"))
            check_equal(len(b), len(a), stem + ": lines")
            for k, (ra, rb) in enumerate(zip(a, b)):
                check(rb == [ra[c] for c in XYZW], "%s line %d: %r is not %r reordered", stem,
                      k + 1, rb[:8], ra[:8])
            if i % 2 == 0:
                check_equal(b[0][3:7], ["root_qx", "root_qy", "root_qz", "root_qw"],
                            stem + " header")
            with open(d.path(stem + "_back.csv"), "w", encoding="ascii") as f:
                f.write("".join(",".join(row[c] for c in WXYZ) + "\n" for row in b))
            back.append(d.path(stem + "_back.csv"))
        log("%s: xyzw = default reordered, both rules" % name)
        args += ["--clip", name, kxtest.example_path(name)] + back
    p = subprocess.run(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, timeout=600)
    out = p.stdout.decode(errors="replace")
    for ln in out.splitlines()[-12:]:
        log(ln)
    check(p.returncode == 0, "mujoco_replay on the xyzw files reordered back exited %d: %s",
          p.returncode, p.stderr.decode(errors="replace")[-400:])
    r = export(d, input_arrays(g1_examples()[0], 5), output="quat/bad", csv_quat="wxzy")
    code, msg = kxtest.reply_error(r)
    check(code == "bad_request" and "csv_quat" in msg, "csv_quat wxzy: %s %s", code, msg)


@R.test
def test_mujoco_replay(d):
    """the daemon's CSVs (both rules, one with a header) replayed by mujoco_replay"""
    check(os.access(REPLAY, os.X_OK),
          "%s is missing: MuJoCo (libmujoco-dev) was not found when configuring", REPLAY)
    args = [REPLAY, "--model", MJCF]
    for i, name in enumerate(g1_examples()):
        arrays = input_arrays(name)
        stem = "replay/" + name
        r = export(d, arrays, output=stem + "_kimodo", formats=["csv"], csv_header=(i % 2 == 0))
        check_ok(r, name)
        r = export(d, arrays, output=stem + "_exact", formats=["csv"], g1_projection="exact",
                   csv_header=(i % 2 == 1))
        check_ok(r, name + " exact")
        args += ["--clip", name, kxtest.example_path(name), d.path(stem + "_kimodo.csv"),
                 d.path(stem + "_exact.csv")]
    p = subprocess.run(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, timeout=600)
    out = p.stdout.decode(errors="replace")
    for ln in out.splitlines():
        log(ln)
    for ln in p.stderr.decode(errors="replace").splitlines()[-10:]:
        log("stderr: " + ln)
    check(p.returncode == 0, "mujoco_replay exited %d", p.returncode)
    means = re.findall(r"^\s+(kimodo|exact)\s+mean\s+([0-9.]+) mm", out, re.M)
    check_equal(len(means), 2 * len(g1_examples()), "figures printed")


if __name__ == "__main__":
    raise SystemExit(R.run_with_daemon())
