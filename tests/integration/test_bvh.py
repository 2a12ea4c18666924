"""BVH files written by a live daemon for SOMA requests (30- and 77-joint inputs, one and two
samples, next to the Kimodo NPZ), read back by three.js's BVHLoader under node
(tests/interop/bvh_threejs.mjs) and checked against the source motion; the text is also
checked against the numpy reference writer tests/tools/kimodo_bvh_ref.py. `bvh` for G1 is
refused with nothing written. The options: `"bvh_rest": "standard_tpose"` (offsets from the
neutral joints, a T-pose rest, rotations as they are; the same motion in three.js) and
`"bvh_euler": "continuous"` (the same rotations, no channel jumps by more than 180 degrees;
on a Y sweep past 90 degrees it keeps the curve where Kimodo's angles flip).

node and the npm package `three` are required (installed by `npm ci --prefix tests/interop`);
without them the tests fail rather than skip."""
import json
import os
import shutil
import subprocess

import numpy as np

import kxtest
from kxtest import check, check_equal, log

import kimodo_bvh_ref  # tests/tools, on the path through kxtest
import kimodo_ref

R = kxtest.Runner("test_bvh")

INTEROP = os.path.join(kxtest.SOURCE, "tests", "interop")
THREEJS = os.path.join(INTEROP, "bvh_threejs.mjs")
INSTALL_HINT = "install the npm deps with: npm ci --prefix tests/interop"

POS_TOL_MM = 0.5
ROT_TOL_DEG = 0.01
# The default BVH is Kimodo's text, computed in float32 as Kimodo does: near Y = ±90 its
# Y = atan2(-r20, sqrt(1 - r20²)) takes r20 as a float32, one ULP (6e-8) of which moves
# sqrt(1 - r20²) by up to sqrt(1.2e-7) = 3.5e-4 rad (0.02 deg); 0.0117 deg measured.
KIMODO_ROT_TOL_DEG = 0.025
HIPS_TOL_CM = 1e-3
OFFSET_TOL_CM = 1e-4


def soma_examples():
    return [n for n in kxtest.examples() if kxtest.skeleton_of(n) == "somaskel30"]


def input_arrays(name, frames=None):
    a = kxtest.load_example(name)
    if frames is not None:
        a = kxtest.clip(a, frames)
    return {k: a[k] for k in ("posed_joints", "global_rot_mats", "foot_contacts")}


def expected_posed77(arrays30):
    return kimodo_ref.kimodo_npz_arrays(arrays30, "somaskel30")["posed_joints"].astype(np.float64)


def to_77(arrays30):
    """The same motion as a somaskel77 input (README 30 -> 77 rule, kimodo_ref)."""
    s30 = kimodo_ref.load_skeleton("somaskel30")
    loc30 = kimodo_ref.local_from_global(arrays30["global_rot_mats"].astype(np.float64),
                                         s30["parents"])
    _, glob77, posed77 = kimodo_ref.soma30_to_77(loc30, arrays30["posed_joints"][:, 0])
    return {"posed_joints": posed77.astype(np.float32),
            "global_rot_mats": glob77.astype(np.float32),
            "foot_contacts": arrays30["foot_contacts"]}


# ---- reading BVH ---------------------------------------------------------------------

def parse_bvh(text):
    """(joints, frames, frame_time_str, values[T, C], hierarchy_lines) with joints a list of
    dicts: name, parent (index or -1), offset, channels, first (column of its first channel)."""
    lines = text.split("\n")
    check(lines[-1] == "", "the file does not end with a newline")
    i = lines.index("MOTION")
    hier = lines[:i + 1]
    joints, stack, col = [], [], 0
    for ln in hier[1:-1]:
        tok = ln.split()
        if tok[0] in ("ROOT", "JOINT"):
            joints.append({"name": tok[1], "parent": stack[-1] if stack else -1})
        elif tok[0] == "{":
            stack.append(len(joints) - 1)
        elif tok[0] == "}":
            stack.pop()
        elif tok[0] == "OFFSET":
            joints[-1]["offset"] = np.array([float(v) for v in tok[1:4]])
        elif tok[0] == "CHANNELS":
            joints[-1]["channels"] = tok[2:2 + int(tok[1])]
            joints[-1]["first"] = col
            col += int(tok[1])
        else:
            raise kxtest.Failure("unexpected hierarchy line %r" % ln)
    check(not stack, "unbalanced braces in the hierarchy")
    check(lines[i + 1].startswith("Frames: "), "no Frames line")
    T = int(lines[i + 1].split()[1])
    check(lines[i + 2].startswith("Frame Time: "), "no Frame Time line")
    ft = lines[i + 2].split()[2]
    rows = lines[i + 3:-1]
    check_equal(len(rows), T, "frame rows")
    values = np.array([[float(v) for v in r.split()] for r in rows])
    check_equal(values.shape, (T, col), "values per frame")
    check(np.isfinite(values).all(), "non-finite values")
    return joints, T, ft, values, hier


def joint_rotations(joints, values):
    """[T, n, 3, 3] local rotations rebuilt from each joint's Z/Y/X channels."""
    out = np.zeros((values.shape[0], len(joints), 3, 3))
    for k, j in enumerate(joints):
        ch = j["channels"]
        zyx = np.stack([values[:, j["first"] + ch.index(c)]
                        for c in ("Zrotation", "Yrotation", "Xrotation")], axis=-1)
        out[:, k] = kimodo_bvh_ref.euler_zyx_deg_to_mat(zyx)
    return out


def angle_deg(a, b):
    r = np.einsum("...ba,...bc->...ac", a, b)
    c = np.clip((np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    return np.degrees(np.arccos(c))


def compare_with_reference(text, global77, root, what, rot_tol=KIMODO_ROT_TOL_DEG):
    """Our BVH text against kimodo_bvh_ref's for the same motion (values; the default
    file's number text is Kimodo's, checked against Kimodo's own files in test_kimodo_text)."""
    ref = kimodo_bvh_ref.bvh_text(global77, root, 30.0)
    a_j, a_T, a_ft, a_v, a_h = parse_bvh(text)
    b_j, b_T, b_ft, b_v, b_h = parse_bvh(ref)
    check_equal(len(a_h), len(b_h), what + ": hierarchy lines")
    for n, (la, lb) in enumerate(zip(a_h, b_h)):
        ta, tb = la.split(), lb.split()
        same_indent = len(la) - len(la.lstrip(" ")) == len(lb) - len(lb.lstrip(" "))
        check(same_indent and len(ta) == len(tb) and (ta[0] == tb[0]),
              "%s: hierarchy line %d %r, reference %r", what, n + 1, la, lb)
        if ta[0] == "OFFSET" and la.strip() != "OFFSET 0 0 0":
            d = np.abs(np.array(ta[1:], float) - np.array(tb[1:], float)).max()
            check(d <= OFFSET_TOL_CM, "%s: line %d %r vs %r", what, n + 1, la, lb)
        else:
            check_equal(ta, tb, "%s: hierarchy line %d" % (what, n + 1))
    check_equal((a_T, a_ft), (b_T, b_ft), what + ": Frames, Frame Time")
    check(np.all(a_v[:, :6] == 0), "%s: Root channels are not all zero", what)
    hips = a_j[1]["first"]
    dh = np.abs(a_v[:, hips:hips + 3] - b_v[:, hips:hips + 3]).max()
    check(dh <= HIPS_TOL_CM, "%s: Hips position differs from the reference by %.3g cm", what, dh)
    ang = angle_deg(joint_rotations(a_j[1:], a_v), joint_rotations(b_j[1:], b_v))
    t, k = np.unravel_index(np.argmax(ang), ang.shape)
    check(ang.max() <= rot_tol, "%s: frame %d joint %s rotation differs by %.4f deg",
          what, t, a_j[k + 1]["name"], ang.max())
    log("%s: text matches the reference (rotations within %.1e deg, Hips %.1e cm)"
        % (what, ang.max(), dh))
    return a_T, a_ft


# ---- three.js --------------------------------------------------------------------------

def threejs_positions(path):
    """World positions [T, 77, 3] in cm, in somaskel77 joint order, through BVHLoader."""
    p = subprocess.run(["node", THREEJS, path], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                       timeout=300)
    check(p.returncode == 0, "node bvh_threejs.mjs %s exited %d: %s (%s)", path, p.returncode,
          p.stderr.decode(errors="replace").strip()[-800:], INSTALL_HINT)
    out = json.loads(p.stdout)
    names = kimodo_ref.load_skeleton("somaskel77")["joint_names"]
    check_equal(sorted(out["names"]), sorted(names), "joints three.js read")
    idx = [out["names"].index(n) for n in names]
    return out, np.asarray(out["positions"], dtype=np.float64)[:, idx]


def check_with_threejs(path, posed77_m, fps, what):
    out, pos_cm = threejs_positions(path)
    check_equal(out["frames"], posed77_m.shape[0], what + ": frames three.js read")
    check(abs(out["frame_time"] - 1.0 / fps) < 1e-12, "%s: frame time %r", what,
          out["frame_time"])
    got = (pos_cm - pos_cm[:, :1]) * 10.0  # mm, relative to Hips
    want = (posed77_m - posed77_m[:, :1]) * 1000.0
    err = np.abs(got - want)
    t, j, _ = np.unravel_index(np.argmax(err), err.shape)
    check(err.max() <= POS_TOL_MM, "%s: frame %d joint %d is %.3f mm off (three.js)", what, t, j,
          err.max())
    log("%s: three.js joint positions relative to Hips within %.4f mm over %d frames"
        % (what, err.max(), got.shape[0]))


def read(d, rel):
    with open(d.path(rel), encoding="utf-8") as f:
        return f.read()


def export(d, arrays, **fields):
    with d.connect(timeout=300) as c:
        return c.export(arrays, **fields)


def check_ok(reply, what):
    code, msg = kxtest.reply_error(reply)
    check(code is None, "%s: error %s: %s", what, code, msg)


# ---- tests ------------------------------------------------------------------------------

@R.test
def test_threejs_installed(d):
    """node runs and the pinned `three` is installed under tests/interop"""
    node = shutil.which("node")
    check(node is not None, "node is not on PATH (%s)", INSTALL_HINT)
    with open(os.path.join(INTEROP, "package.json")) as f:
        pinned = json.load(f)["dependencies"]["three"]
    pkg = os.path.join(INTEROP, "node_modules", "three", "package.json")
    check(os.path.isfile(pkg), "three is not installed in tests/interop/node_modules (%s)",
          INSTALL_HINT)
    with open(pkg) as f:
        have = json.load(f)["version"]
    check_equal(have, pinned, "installed three version (%s)" % INSTALL_HINT)
    v = subprocess.run([node, "--version"], stdout=subprocess.PIPE).stdout.decode().strip()
    log("node %s, three %s" % (v, have))


@R.test
def test_single_30(d):
    """every SOMA example as a 30-joint single sample, formats npz + bvh"""
    for name in soma_examples():
        arrays = input_arrays(name)
        stem = "single30/" + name
        r = export(d, arrays, skeleton="somaskel30", output=stem, formats=["npz", "bvh"])
        check_ok(r, name)
        check_equal(sorted(r["paths"]), sorted([stem + ".npz", stem + ".bvh"]), name + " paths")
        text = read(d, stem + ".bvh")
        posed = expected_posed77(arrays)
        g77 = kimodo_bvh_ref.soma77_global(arrays)
        compare_with_reference(text, g77, arrays["posed_joints"][:, 0], name)
        check_with_threejs(d.path(stem + ".bvh"), posed, 30.0, name)
        with np.load(d.path(stem + ".npz")) as z:  # the NPZ beside it is the same motion
            dn = np.abs(z["posed_joints"].astype(np.float64) - posed).max() * 1000
            check(dn <= 0.01, "%s: NPZ posed_joints %.4f mm off", name, dn)


@R.test
def test_single_77(d):
    """one example converted to 77 joints, formats bvh only (no NPZ written)"""
    name = soma_examples()[0]
    arrays30 = input_arrays(name)
    arrays = to_77(arrays30)
    stem = "single77/" + name
    r = export(d, arrays, skeleton="somaskel77", output=stem, formats=["bvh"], fps=30)
    check_ok(r, name)
    check_equal(r["paths"], [stem + ".bvh"], "paths")
    check(not os.path.exists(d.path(stem + ".npz")), "an NPZ was written though not asked")
    text = read(d, stem + ".bvh")
    compare_with_reference(text, arrays["global_rot_mats"].astype(np.float64),
                           arrays["posed_joints"][:, 0], name + " (77)")
    check_with_threejs(d.path(stem + ".bvh"), arrays["posed_joints"].astype(np.float64), 30.0,
                       name + " (77)")
    # the 30-joint request gives the same BVH text up to float32 rounding
    r30 = export(d, arrays30, skeleton="somaskel30", output=stem + "_from30", formats=["bvh"])
    check_ok(r30, name + " (30)")
    a = parse_bvh(text)
    b = parse_bvh(read(d, stem + "_from30.bvh"))
    check_equal(a[4], b[4], "hierarchy of the 77- and 30-joint requests")
    ang = angle_deg(joint_rotations(a[0][1:], a[3]), joint_rotations(b[0][1:], b[3]))
    check(ang.max() <= KIMODO_ROT_TOL_DEG, "77- vs 30-joint request: rotations differ by %.4f deg",
          ang.max())


@R.test
def test_two_samples(d):
    """a 2-sample batch (two clips cut to one length) writes S/b_00.bvh and S/b_01.bvh"""
    names = soma_examples()[:2]
    T = min(kxtest.load_example(n)["global_rot_mats"].shape[0] for n in names)
    per = [input_arrays(n, T) for n in names]
    batch = {k: np.stack([p[k] for p in per]) for k in per[0]}
    stem = "batch/walks"
    r = export(d, batch, skeleton="somaskel30", output=stem, formats=["npz", "bvh"], fps=24)
    check_ok(r, "batch")
    want = ["%s/walks_%02d.%s" % (stem, b, ext) for b in range(2) for ext in ("npz", "bvh")]
    check_equal(sorted(r["paths"]), sorted(want), "batch paths")
    check_equal(r.get("samples"), 2, "samples in the reply")
    check(not os.path.exists(d.path(stem + ".bvh")), "a batch also wrote %s.bvh", stem)
    for b, (name, arrays) in enumerate(zip(names, per)):
        rel = "%s/walks_%02d.bvh" % (stem, b)
        text = read(d, rel)
        T_, ft = parse_bvh(text)[1:3]
        check_equal((T_, ft), (T, repr(1.0 / 24)), rel + " Frames, Frame Time")
        check_with_threejs(d.path(rel), expected_posed77(arrays), 24.0, rel)


@R.test
def test_g1_refused(d):
    """bvh for a G1 request is unsupported_format and writes nothing (also with npz)"""
    name = next(n for n in kxtest.examples() if kxtest.skeleton_of(n) == "g1skel34")
    arrays = kxtest.clip(kxtest.load_example(name), 20)
    for formats in (["bvh"], ["npz", "bvh"]):
        before = kxtest.snapshot(d.root)
        r = export(d, arrays, skeleton="g1skel34", output="g1/refused", formats=formats)
        code, msg = kxtest.reply_error(r)
        check_equal(code, "unsupported_format", "error code for %s" % formats)
        log("%s -> %s: %s" % (formats, code, msg))
        check(not kxtest.tree_diff(before, kxtest.snapshot(d.root)),
              "the output root changed: %s", kxtest.tree_diff(before, kxtest.snapshot(d.root)))


# ---- options ----------------------------------------------------------------------------

def rest_positions(joints):
    """Rest (frame-free) positions [n, 3] of the hierarchy's joints, from the OFFSETs."""
    pos = np.zeros((len(joints), 3))
    for k, j in enumerate(joints):
        pos[k] = j["offset"] + (pos[j["parent"]] if j["parent"] >= 0 else 0.0)
    return pos


def fk_cm(joints, values):
    """World positions [T, n, 3] (cm) of a parsed BVH, in double: position channels replace
    the OFFSET (as Kimodo's readers take them)."""
    rot = joint_rotations(joints, values)
    T, n = values.shape[0], len(joints)
    G, P = np.zeros((T, n, 3, 3)), np.zeros((T, n, 3))
    for k, j in enumerate(joints):
        p = j["parent"]
        if "Xposition" in j["channels"]:
            local_p = values[:, j["first"]:j["first"] + 3]
        else:
            local_p = np.broadcast_to(j["offset"], (T, 3))
        if p < 0:
            G[:, k], P[:, k] = rot[:, k], local_p
        else:
            G[:, k] = G[:, p] @ rot[:, k]
            P[:, k] = P[:, p] + np.einsum("tab,tb->ta", G[:, p], local_p)
    return P


def max_jump(joints, values):
    """(degrees, channel) of the largest change of a rotation channel between two frames."""
    cols = [(j["first"] + i, "%s.%s" % (j["name"], c)) for j in joints
            for i, c in enumerate(j["channels"]) if c.endswith("rotation")]
    jumps = np.abs(np.diff(values[:, [c for c, _ in cols]], axis=0)).max(axis=0)
    k = int(np.argmax(jumps))
    return float(jumps[k]), cols[k][1]


def arm_elevation_deg(joints):
    """Largest angle to the horizontal plane of the upper and lower arm bones, at rest."""
    pos = rest_positions(joints)
    idx = {j["name"]: k for k, j in enumerate(joints)}
    worst = 0.0
    for side in ("Left", "Right"):
        for a, b in (("Arm", "ForeArm"), ("ForeArm", "Hand")):
            d = pos[idx[side + b]] - pos[idx[side + a]]
            worst = max(worst, np.degrees(np.arcsin(abs(d[1]) / np.linalg.norm(d))))
    return worst


@R.test
def test_standard_tpose(d):
    """`"bvh_rest": "standard_tpose"` on every SOMA example: the default's hierarchy with
    OFFSETs from the neutral joints, rest arms horizontal within 1 degree, channels the
    motion's own local rotations, and three.js puts every joint where the default file does
    (within 0.5 mm)"""
    s77 = kimodo_ref.load_skeleton("somaskel77")
    neutral, parents = s77["neutral_joints"], s77["parents"]
    for name in soma_examples():
        arrays = input_arrays(name)
        stem = "tpose/" + name
        for rest in ("bones_seed", "standard_tpose"):
            check_ok(export(d, arrays, skeleton="somaskel30", output="%s_%s" % (stem, rest),
                            formats=["bvh"], bvh_rest=rest), name + " " + rest)
        a = parse_bvh(read(d, stem + "_bones_seed.bvh"))
        b = parse_bvh(read(d, stem + "_standard_tpose.bvh"))
        check_equal([ln.split()[0] for ln in b[4]], [ln.split()[0] for ln in a[4]],
                    name + ": hierarchy lines")
        check_equal([(j["name"], j["parent"], j["channels"]) for j in b[0]],
                    [(j["name"], j["parent"], j["channels"]) for j in a[0]],
                    name + ": joints and channels")
        joints = b[0][1:]  # without the Root wrapper
        names = [j["name"] for j in joints]
        for k, j in enumerate(joints):
            s = s77["joint_names"].index(j["name"])
            want = [0.0, 100.0, 0.0] if parents[s] < 0 else (neutral[s] - neutral[parents[s]]) * 100
            check(np.abs(j["offset"] - want).max() <= OFFSET_TOL_CM, "%s: %s OFFSET %s, want %s",
                  name, j["name"], j["offset"], want)
        elev, elev_seed = arm_elevation_deg(joints), arm_elevation_deg(a[0][1:])
        check(elev <= 1.0, "%s: rest arms %.3f deg off horizontal", name, elev)
        # the locals are rotations only within 1e-3: compare with the reference's own Z-Y-X
        # angles of them, rebuilt, as compare_with_reference does
        local = kimodo_ref.kimodo_npz_arrays(arrays, "somaskel30")["local_rot_mats"]
        order = [s77["joint_names"].index(n) for n in names]
        want = kimodo_bvh_ref.euler_zyx_deg_to_mat(
            kimodo_bvh_ref.euler_zyx_deg(local[:, order].astype(np.float64)))
        ang = angle_deg(joint_rotations(joints, b[3]), want)
        check(ang.max() <= ROT_TOL_DEG, "%s: channels are %.4f deg off the local rotations",
              name, ang.max())
        _, pa = threejs_positions(d.path(stem + "_bones_seed.bvh"))
        _, pb = threejs_positions(d.path(stem + "_standard_tpose.bvh"))
        dmm = np.abs(pa - pb).max() * 10.0
        check(dmm <= POS_TOL_MM, "%s: three.js joints %.4f mm from the default file's", name, dmm)
        check_with_threejs(d.path(stem + "_standard_tpose.bvh"), expected_posed77(arrays), 30.0,
                           name + " standard_tpose")
        log("%s: rest arms %.3f deg off horizontal (bones_seed %.1f), channels %.1e deg off the "
            "locals, three.js %.5f mm from the default" % (name, elev, elev_seed, ang.max(), dmm))


@R.test
def test_continuous_euler(d):
    """`"bvh_euler": "continuous"` on every SOMA example, with both rest poses: no rotation
    channel jumps by more than 180 degrees between frames, the rotations are the wrapped
    file's, and so are the joint positions (within 0.01 mm)"""
    for name in soma_examples():
        arrays = input_arrays(name)
        for rest in ("bones_seed", "standard_tpose"):
            stem = "euler/%s_%s" % (name, rest)
            for e in ("unwrapped", "continuous"):  # the same double-precision rotations
                check_ok(export(d, arrays, skeleton="somaskel30", output=stem + "_" + e,
                                formats=["bvh"], bvh_rest=rest, bvh_euler=e), stem + " " + e)
            a = parse_bvh(read(d, stem + "_unwrapped.bvh"))
            b = parse_bvh(read(d, stem + "_continuous.bvh"))
            check_equal(b[4], a[4], stem + ": hierarchy")
            jump, where = max_jump(b[0], b[3])
            check(jump <= 180.0, "%s: %s jumps by %.3f deg", stem, where, jump)
            ang = angle_deg(joint_rotations(b[0], b[3]), joint_rotations(a[0], a[3]))
            check(ang.max() <= 1e-3, "%s: rotations differ from the wrapped file by %.2g deg",
                  stem, ang.max())
            dmm = np.abs(fk_cm(b[0], b[3]) - fk_cm(a[0], a[3])).max() * 10.0
            check(dmm <= 0.01, "%s: joints %.4f mm from the wrapped file's", stem, dmm)
            changed = int(np.any(np.abs(b[3] - a[3]) > 1e-3, axis=1).sum())
            log("%s: largest jump %.2f deg (%s; wrapped %.2f deg), %d of %d frames have other "
                "values, joints within %.1e mm" % (stem, jump, where, max_jump(a[0], a[3])[0],
                                                   changed, b[1], dmm))
    check_with_threejs(d.path("euler/%s_bones_seed_continuous.bvh" % name),
                       expected_posed77(arrays), 30.0, name + " continuous")


@R.test
def test_continuous_through_gimbal(d):
    """a joint turning about its own Y axis from 0 to 177 degrees (standard T-pose, so the
    channels are its local rotation): Kimodo's angles flip Z and X by 180 where Y passes 90,
    continuous ones keep Z and X still and carry Y on past 90"""
    T, J, joint = 60, 77, kimodo_ref.load_skeleton("somaskel77")["joint_names"].index("Spine1")
    theta = np.radians(np.linspace(0.0, 177.0, T))
    local = np.broadcast_to(np.eye(3), (T, J, 3, 3)).copy()
    c, s = np.cos(theta), np.sin(theta)
    local[:, joint] = np.stack([np.stack([c, 0 * c, s], -1), np.stack([0 * c, 1 + 0 * c, 0 * c], -1),
                                np.stack([-s, 0 * c, c], -1)], -2)
    arrays = {"local_rot_mats": local.astype(np.float32),
              "root_positions": np.tile(np.float32([0.0, 0.9, 0.0]), (T, 1))}
    got = {}
    for e in ("wrapped", "continuous"):
        check_ok(export(d, arrays, skeleton="somaskel77", output="gimbal/" + e, formats=["bvh"],
                        bvh_rest="standard_tpose", bvh_euler=e), e)
        joints, _, _, values, _ = parse_bvh(read(d, "gimbal/%s.bvh" % e))
        k = [j["name"] for j in joints].index("Spine1")
        got[e] = values[:, joints[k]["first"]:joints[k]["first"] + 3]  # Z Y X
    step = 177.0 / (T - 1)
    wz = np.abs(np.diff(got["wrapped"][:, 0])).max()
    check(wz >= 179.0, "wrapped: Z never flips (largest step %.3f deg); the case tests nothing", wz)
    cont = got["continuous"]
    check(np.abs(cont[:, [0, 2]]).max() <= 1e-3, "continuous: Z/X move (%.4f deg)",
          np.abs(cont[:, [0, 2]]).max())
    check(np.abs(cont[:, 1] - np.degrees(theta)).max() <= 1e-3,
          "continuous: Y is not the sweep (%.4f deg off)", np.abs(cont[:, 1] - np.degrees(theta)).max())
    log("Y sweep 0..177 deg in %.1f deg steps: wrapped Z jumps %.1f deg, continuous Y ends at %.2f"
        % (step, wz, cont[-1, 1]))


if __name__ == "__main__":
    raise SystemExit(R.run_with_daemon())
