"""kimodo-export convert (no daemon): importers, derived fields, resampling and folders.
Round trips on every example (BVH and CSV from ../shared/kimodo/golden when present, Kimodo's
own files, else the project's references in tests/data/reference), derived fields against the
numpy/scipy reference tests/tools/kimodo_derive_ref.py, resampling 30 -> 15/24/60, bad
input, and a folder of mixed files with corrupt ones."""
import glob
import os
import shutil
import subprocess
import tempfile

import numpy as np

import kxtest
from kxtest import check, log

import kimodo_derive_ref as dref
import kimodo_ref

R = kxtest.Runner("test_convert")
GOLDEN = os.environ.get("KX_GOLDEN") or os.path.normpath(
    os.path.join(kxtest.SOURCE, "..", "shared", "kimodo", "golden"))
REF = os.path.join(kxtest.DATA, "reference")
MADE = tempfile.mkdtemp(prefix="kx-golden-")  # whole-clip references, where GOLDEN is absent
AMASS = os.path.join(kxtest.DATA, "amass", "smplx_synth_amass.npz")


def soma_examples():
    return [e for e in kxtest.examples() if e.startswith("soma")]


def g1_examples():
    return [e for e in kxtest.examples() if e.startswith("g1")]


def golden_bvh(name):
    """Kimodo's own BVH of the example; without ../shared, the numpy reference of Kimodo's
    exporter (tests/tools/kimodo_bvh_ref.py) writes the whole clip (the references in
    tests/data hold every tenth frame only)."""
    p = os.path.join(GOLDEN, name, "motion.bvh")
    if os.path.exists(p):
        return p
    p = os.path.join(MADE, name + ".bvh")
    if not os.path.exists(p):
        import kimodo_bvh_ref
        kimodo_bvh_ref.write_reference(kxtest.example_path(name), p)
    return p


def golden_csv(name):
    """Kimodo's own CSV of the example, else the numpy reference of Kimodo's rule
    (tests/tools/kimodo_g1_ref.py) for the whole clip."""
    p = os.path.join(GOLDEN, name, "motion.csv")
    if os.path.exists(p):
        return p
    p = os.path.join(MADE, name + ".csv")
    if not os.path.exists(p):
        import kimodo_g1_ref
        G, root, _ = kimodo_g1_ref.load_example(kxtest.example_path(name))
        kimodo_g1_ref.write_csv(p, kimodo_g1_ref.G1Model().qpos(G, root))
    return p


def convert(tmp, *args, ok=True):
    r = kxtest.run_cli(["convert", "-o", tmp] + list(args))
    if ok:
        check(r.rc == 0, "convert failed (%d): %s", r.rc, r.err)
    return r


def load(path):
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def source_motion(name):
    """The example's motion on its export skeleton, by the numpy reference."""
    inputs = kxtest.load_example(name)
    skel = kxtest.skeleton_of(name)
    return kimodo_ref.kimodo_npz_arrays(inputs, skel), "somaskel77" if skel.startswith("soma") else skel


def bvh_values(path):
    text = open(path).read()
    return np.array([[float(v) for v in l.split()] for l in text.split("Frame Time:")[1].splitlines()[1:] if l.strip()])


@R.test
def bvh_to_npz_positions():
    """BVH -> NPZ reproduces the source motion's joint positions within 0.5 mm"""
    for name in soma_examples():
        tmp = tempfile.mkdtemp()
        convert(tmp, "--to", "npz", "--output", name, golden_bvh(name))
        got = load(os.path.join(tmp, name + ".npz"))
        want, _ = source_motion(name)
        err = np.abs(got["posed_joints"] - want["posed_joints"]).max() * 1000
        log("%s: BVH -> NPZ max joint error %.4f mm" % (name, err))
        check(err <= 0.5, "%s: %.3f mm", name, err)
        shutil.rmtree(tmp)


@R.test
def npz_bvh_npz_bvh():
    """NPZ -> BVH -> NPZ -> BVH: the same BVH text (the NPZ keeps the file's angles), gimbal
    lock included"""
    for name in soma_examples():
        tmp = tempfile.mkdtemp()
        convert(tmp, "--to", "bvh", "--output", "a", kxtest.example_path(name))
        convert(tmp, "--to", "npz", "--output", "b", os.path.join(tmp, "a.bvh"))
        convert(tmp, "--to", "bvh", "--output", "c", os.path.join(tmp, "b.npz"))
        a, c = bvh_values(os.path.join(tmp, "a.bvh")), bvh_values(os.path.join(tmp, "c.bvh"))
        check(a.shape == c.shape, "%s: shapes %s %s", name, a.shape, c.shape)
        gimbal = np.abs(a[:, 6:].reshape(len(a), -1, 3)[..., 1]) > 75
        d = np.abs(a - c).max()
        same = open(os.path.join(tmp, "a.bvh")).read() == open(os.path.join(tmp, "c.bvh")).read()
        log("%s: %d of %d joint frames near gimbal lock; max BVH value difference %.2e (same "
            "text: %s)" % (name, gimbal.sum(), gimbal.size, d, same))
        check(d <= 1e-4, "%s: %.3g", name, d)
        check(same, "%s: the second BVH's text differs", name)
        shutil.rmtree(tmp)


@R.test
def bvh_alone_same_as_beside_npz():
    """--to bvh alone (the builder leaves SOMA 30's 77-joint globals and positions unset)
    writes the BVH that --to bvh,npz writes (they are built), resampled or not; the NPZ
    beside it still has them"""
    for extra in ([], ["--fps", "20"], ["--source-fps", "24"]):
        alone, both = tempfile.mkdtemp(), tempfile.mkdtemp()
        for name in soma_examples():
            convert(alone, "--to", "bvh", "--output", name, *extra, kxtest.example_path(name))
            convert(both, "--to", "bvh,npz", "--output", name, *extra, kxtest.example_path(name))
            a = open(os.path.join(alone, name + ".bvh"), "rb").read()
            b = open(os.path.join(both, name + ".bvh"), "rb").read()
            check(len(a) > 1000 and a == b, "%s %s: the BVH of --to bvh differs", name, extra)
            z = load(os.path.join(both, name + ".npz"))
            check(z["posed_joints"].shape[1:] == (77, 3) and np.abs(z["posed_joints"]).max() > 0.1,
                  "%s %s: posed_joints %s", name, extra, z["posed_joints"].shape)
        shutil.rmtree(alone)
        shutil.rmtree(both)


@R.test
def kimodo_bvh_angles_kept():
    """Kimodo's BVH -> NPZ -> BVH (wrapped and continuous): every angle the file's own"""
    for name in soma_examples():
        tmp = tempfile.mkdtemp()
        src = golden_bvh(name)
        convert(tmp, "--to", "npz", "--output", "b", src)
        a = bvh_values(src)
        ang = np.r_[3:6, 9:a.shape[1]]  # Root's and Hips' rotations, then the joints'
        for mode in ("wrapped", "continuous"):
            convert(tmp, "--to", "bvh", "--bvh-euler", mode, "--output", mode, os.path.join(tmp, "b.npz"))
            c = bvh_values(os.path.join(tmp, mode + ".bvh"))
            da, dp = np.abs(a[:, ang] - c[:, ang]).max(), np.abs(a[:, 6:9] - c[:, 6:9]).max()
            log("%s %s: angles differ by at most %.2e deg, Hips position %.2e cm (float32)" %
                (name, mode, da, dp))
            check(da == 0.0, "%s %s: angles differ by %.3g", name, mode, da)
            check(dp <= 1e-4, "%s %s: positions differ by %.3g", name, mode, dp)
        shutil.rmtree(tmp)


def bvh_joint_columns(path):
    """[T, joints, 3] of a BVH's joint angles in file order (after Root and Hips' position)."""
    v = bvh_values(path)
    return v[:, 9:].reshape(len(v), -1, 3)


@R.test
def bvh_kept_angles_edited():
    """an edited bvh_rotations or local rotation: that joint-frame is written from the
    rotation; a wrong-shaped bvh_rotations is ignored for BVH and passed through"""
    name = soma_examples()[0]
    tmp = tempfile.mkdtemp()
    convert(tmp, "--to", "bvh", "--output", "a", kxtest.example_path(name))
    convert(tmp, "--to", "npz", "--output", "b", os.path.join(tmp, "a.bvh"))
    b = load(os.path.join(tmp, "b.npz"))
    check(b["bvh_rotations"].shape == (len(b["local_rot_mats"]), 77, 3) and
          b["bvh_rotations_residual"].dtype == np.float32, "kept arrays %s %s",
          b["bvh_rotations"].shape, b["bvh_rotations_residual"].dtype)
    plain = {k: v for k, v in b.items() if not k.startswith("bvh_")}
    np.savez(os.path.join(tmp, "plain.npz"), **plain)
    convert(tmp, "--to", "bvh", "--output", "plain", os.path.join(tmp, "plain.npz"))
    a = bvh_joint_columns(os.path.join(tmp, "a.bvh"))
    computed = bvh_joint_columns(os.path.join(tmp, "plain.bvh"))
    t, k = 20, 5  # frame, position among the joint columns (file order)
    sk = kimodo_ref.load_skeleton("somaskel77")
    import kimodo_bvh_ref as bref
    j = bref.dfs_order([int(x) for x in sk["parents"]])[k + 1]  # k + 1: Hips is column block 0
    edited = dict(b)
    edited["bvh_rotations"] = b["bvh_rotations"].copy()
    edited["bvh_rotations"][t, j, 0] += 5.0
    np.savez(os.path.join(tmp, "angles.npz"), **edited)
    convert(tmp, "--to", "bvh", "--output", "angles", os.path.join(tmp, "angles.npz"))
    got = bvh_joint_columns(os.path.join(tmp, "angles.bvh"))
    check(np.array_equal(got[t, k + 1], computed[t, k + 1]), "stale angles written: %s, rotation "
          "gives %s", got[t, k + 1], computed[t, k + 1])
    mask = np.ones(got.shape[:2], bool)
    mask[t, k + 1] = False
    check(np.array_equal(got[mask], a[mask]), "other joint-frames moved")
    log("edited bvh_rotations: frame %d joint %s written from the rotation (%s), %d others kept"
        % (t, sk["joint_names"][j], " ".join("%.6f" % x for x in got[t, k + 1]), mask.sum()))
    # the rotation edited (local only; the rest derived again): 10 degrees about x
    rot = b["local_rot_mats"].copy()
    c, s = np.cos(np.radians(10)), np.sin(np.radians(10))
    rot[t, j] = (rot[t, j].astype(np.float64) @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]])).astype(np.float32)
    np.savez(os.path.join(tmp, "rot.npz"), local_rot_mats=rot, root_positions=b["root_positions"],
             bvh_rotations=b["bvh_rotations"], bvh_rotations_residual=b["bvh_rotations_residual"])
    np.savez(os.path.join(tmp, "rot_plain.npz"), local_rot_mats=rot, root_positions=b["root_positions"])
    convert(tmp, "--to", "bvh", "--output", "rot", os.path.join(tmp, "rot.npz"))
    convert(tmp, "--to", "bvh", "--output", "rot_plain", os.path.join(tmp, "rot_plain.npz"))
    got = bvh_joint_columns(os.path.join(tmp, "rot.bvh"))
    want = bvh_joint_columns(os.path.join(tmp, "rot_plain.bvh"))
    check(np.array_equal(got[t, k + 1], want[t, k + 1]) and not np.allclose(got[t, k + 1], a[t, k + 1]),
          "edited rotation: wrote %s, rotation gives %s", got[t, k + 1], want[t, k + 1])
    check(np.array_equal(got[mask], a[mask]), "edited rotation: other joint-frames moved")
    # of another shape: the BVH is the computed one, the NPZ keeps the array
    odd = dict(plain, bvh_rotations=b["bvh_rotations"][:, :, :2])
    np.savez(os.path.join(tmp, "odd.npz"), **odd)
    out = os.path.join(tmp, "out")
    convert(out, "--to", "bvh,npz", "--output", "odd", os.path.join(tmp, "odd.npz"))
    same = open(os.path.join(out, "odd.bvh")).read() == open(os.path.join(tmp, "plain.bvh")).read()
    check(same, "a [T,77,2] bvh_rotations changed the BVH")
    check(load(os.path.join(out, "odd.npz"))["bvh_rotations"].shape == odd["bvh_rotations"].shape,
          "odd bvh_rotations not passed through")
    shutil.rmtree(tmp)


@R.test
def bvh_resampled_drops_angles():
    """a 30 fps BVH -> NPZ at 15 fps has no bvh_rotations (they would be stale)"""
    tmp = tempfile.mkdtemp()
    convert(tmp, "--to", "bvh", "--output", "a", kxtest.example_path(soma_examples()[0]))
    convert(tmp, "--to", "npz", "--fps", "15", "--output", "b", os.path.join(tmp, "a.bvh"))
    convert(tmp, "--to", "npz", "--output", "c", os.path.join(tmp, "a.bvh"))
    keys15, keys30 = list(load(os.path.join(tmp, "b.npz"))), list(load(os.path.join(tmp, "c.npz")))
    log("BVH -> NPZ keys at 30 fps: %s; at 15 fps: %s" % (keys30, keys15))
    check("bvh_rotations" in keys30 and "bvh_rotations_residual" in keys30, "30 fps: %s", keys30)
    check(not any(k.startswith("bvh_") for k in keys15), "15 fps: %s", keys15)
    shutil.rmtree(tmp)


@R.test
def standard_tpose_bvh():
    """A standard-T-pose BVH (made here with numpy) is recognised from its OFFSETs and read back"""
    name = soma_examples()[0]
    want, _ = source_motion(name)
    sk = kimodo_ref.load_skeleton("somaskel77")
    import kimodo_bvh_ref as bref
    local = want["local_rot_mats"].astype(np.float64)
    n = sk["neutral_joints"]
    order = bref.dfs_order([int(x) for x in sk["parents"]])
    lines = ["HIERARCHY", "ROOT Root", "{", "  OFFSET 0 0 0",
             "  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"]
    depth, stack = 1, []
    par = [int(x) for x in sk["parents"]]
    for j in order:  # nested blocks from the DFS order
        while stack and stack[-1] != par[j]:
            stack.pop(); depth -= 1; lines.append("  " * depth + "}")
        off = (n[j] - n[par[j]]) * 100 if par[j] >= 0 else np.array([0, 100.0, 0])
        lines += ["  " * depth + ("ROOT " if False else "JOINT ") + sk["joint_names"][j], "  " * depth + "{",
                  "  " * (depth + 1) + "OFFSET %.6f %.6f %.6f" % tuple(off),
                  "  " * (depth + 1) + ("CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"
                                        if par[j] < 0 else "CHANNELS 3 Zrotation Yrotation Xrotation")]
        stack.append(j); depth += 1
    while stack:
        stack.pop(); depth -= 1; lines.append("  " * depth + "}")
    lines.append("}")  # Root
    T = len(local)
    lines += ["MOTION", "Frames: %d" % T, "Frame Time: 0.0333333"]
    for t in range(T):
        vals = [0.0] * 6
        for j in order:
            if par[j] < 0:
                vals += list(want["root_positions"][t] * 100)
            vals += list(bref.euler_zyx_deg(local[t, j]))
        lines.append(" ".join("%.6f" % v for v in vals))
    tmp = tempfile.mkdtemp()
    path = os.path.join(tmp, "tpose.bvh")
    open(path, "w").write("\n".join(lines) + "\n")
    convert(tmp, "--to", "npz", path)
    got = load(os.path.join(tmp, "tpose.npz"))
    err = np.abs(got["posed_joints"] - want["posed_joints"]).max() * 1000
    log("standard T-pose BVH -> NPZ: max joint error %.4f mm" % err)
    check(err <= 0.5, "%.3f mm", err)
    shutil.rmtree(tmp)


@R.test
def csv_round_trip():
    """CSV -> NPZ -> CSV gives every value back within 1e-5 rad, under each g1_projection"""
    # The first CSV of a motion is a lossy 1-DoF projection: Kimodo's own (golden) files for
    # the default rule, ours from the example NPZ for "exact". The importer rebuilds each hinge
    # on the robot's joint, turned so that the same rule gives the file's angle back.
    for name in g1_examples():
        for proj in ("kimodo", "exact"):
            tmp = tempfile.mkdtemp()
            flag = ["--g1-projection", proj]
            if proj == "kimodo":
                src_path = golden_csv(name)
            else:
                convert(tmp, "--to", "csv", *flag, "--output", "src", kxtest.example_path(name))
                src_path = os.path.join(tmp, "src.csv")
            convert(tmp, "--to", "npz", *flag, "--output", "a", src_path)
            convert(tmp, "--to", "csv", *flag, "--output", "b", os.path.join(tmp, "a.npz"))
            convert(tmp, "--to", "npz", *flag, "--output", "c", os.path.join(tmp, "b.csv"))
            convert(tmp, "--to", "csv", *flag, "--output", "d", os.path.join(tmp, "c.npz"))
            src = np.loadtxt(src_path, delimiter=",", ndmin=2).astype(np.float32)
            b = np.loadtxt(os.path.join(tmp, "b.csv"), delimiter=",", ndmin=2).astype(np.float32)
            d = np.loadtxt(os.path.join(tmp, "d.csv"), delimiter=",", ndmin=2).astype(np.float32)
            check(src.shape == b.shape == d.shape, "%s %s: shapes %s %s %s", name, proj,
                  src.shape, b.shape, d.shape)
            e1, e2 = np.abs(src - b).max(axis=0), np.abs(b - d).max(axis=0)
            log("%s %s: CSV -> NPZ -> CSV max %.2e rad (hinges %.2e), %.1f %% of the values the "
                "same float32; again: max %.2e" % (name, proj, e1.max(), e1[7:].max(),
                                                    100.0 * (src == b).mean(), e2.max()))
            check(e1.max() <= 1e-5, "%s %s: first round trip %.3g", name, proj, e1.max())
            check(e2.max() <= 1e-5, "%s %s: second round trip %.3g", name, proj, e2.max())
            shutil.rmtree(tmp)


def kimodo_reader_locals(csv):
    """Kimodo's qpos_to_motion_dict for the hinge joints: F^T R(theta, F a_k), numpy."""
    import kimodo_g1_ref
    model = kimodo_g1_ref.G1Model()
    out = {}
    for i, h in enumerate(model.hinges):
        th = csv[:, 7 + i].astype(np.float64)
        a = h["F"] @ h["ak"]
        a = a / np.linalg.norm(a)
        X = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
        R = (np.eye(3)[None] + np.sin(th)[:, None, None] * X[None] +
             (1 - np.cos(th))[:, None, None] * (X @ X)[None])
        out[h["kimodo_index"]] = h["F"].T[None] @ R
    return out


@R.test
def csv_readers():
    """Kimodo's CSVs read three ways: against the model's motion, MuJoCo, and Kimodo's reader"""
    replay = os.path.join(kxtest.BIN, "mujoco_replay")
    mjcf = os.path.join(kxtest.DATA, "g1", "g1_mujoco22.xml")
    for name in g1_examples():
        tmp = tempfile.mkdtemp()
        path = golden_csv(name)
        model = source_motion(name)[0]["posed_joints"].astype(np.float64)
        err = {}
        for label, flags in (("hinge", []), ("exact", ["--g1-projection", "exact"]),
                             ("kimodo", ["--csv-rebuild", "kimodo"])):
            convert(tmp, "--to", "npz", *flags, "--output", label, path)
            got = load(os.path.join(tmp, label + ".npz"))
            e = np.linalg.norm(got["posed_joints"] - model, axis=-1) * 1000
            err[label] = e.mean()
            log("%s: read with %-6s: joints vs the model's motion mean %.2f mm, max %.1f mm" %
                (name, label, e.mean(), e.max()))
            if label == "kimodo":  # Kimodo's reader, as numpy has it
                csv = np.loadtxt(path, delimiter=",", ndmin=2)
                for j, want in kimodo_reader_locals(csv).items():
                    d = np.abs(got["local_rot_mats"][:, j] - want).max()
                    check(d <= 1e-6, "%s: joint %d differs from Kimodo's reader by %.2g", name, j, d)
            if label == "exact":  # what MuJoCo plays from the file
                p = kxtest.CliResult(None, subprocess.run(
                    [replay, "--model", mjcf, "--imported", os.path.join(tmp, "exact.npz"), path],
                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, timeout=120))
                log("  " + " | ".join(l.strip() for l in p.out.splitlines()[-3:]))
                check(p.rc == 0, "%s: mujoco_replay --imported exited %d: %s", name, p.rc, p.err)
        # the default reader keeps nearer the motion Kimodo's CSV was projected from
        check(err["hinge"] < err["kimodo"], "%s: hinge %.2f mm, Kimodo's reader %.2f mm", name,
              err["hinge"], err["kimodo"])
        shutil.rmtree(tmp)


@R.test
def existing_files():
    """a second convert to the same place is refused, naming --overwrite; with it, replaced"""
    tmp = tempfile.mkdtemp()
    src = kxtest.example_path(g1_examples()[0])
    convert(tmp, "--to", "npz,csv", "--output", "g", src)
    before = open(os.path.join(tmp, "g.csv"), "rb").read()
    r = convert(tmp, "--to", "csv", "--g1-projection", "exact", "--output", "g", src, ok=False)
    check(r.rc == 2 and "--overwrite" in r.err and "overwrite: true" not in r.err,
          "exit %d: %s", r.rc, r.err)
    check(open(os.path.join(tmp, "g.csv"), "rb").read() == before, "file changed")
    convert(tmp, "--to", "csv", "--g1-projection", "exact", "--overwrite", "--output", "g", src)
    check(open(os.path.join(tmp, "g.csv"), "rb").read() != before, "not replaced")
    shutil.rmtree(tmp)


@R.test
def amass_round_trip():
    """AMASS -> NPZ -> AMASS: the same values within 1e-5, betas kept"""
    tmp = tempfile.mkdtemp()
    convert(tmp, "--to", "npz", "--output", "a", AMASS)
    convert(tmp, "--to", "amass", "--output", "b", os.path.join(tmp, "a.npz"))
    src, got = load(AMASS), load(os.path.join(tmp, "b_amass.npz"))
    for k in ("trans", "root_orient", "pose_body", "betas"):
        d = np.abs(src[k].astype(np.float64) - got[k]).max()
        log("AMASS %s: max difference %.2e" % (k, d))
        check(d <= 1e-5, "%s: %.3g", k, d)
    shutil.rmtree(tmp)


def bare(tmp, name):
    """The example as local_rot_mats + root_positions only (what the importers give)."""
    convert(tmp, "--to", "npz", "--output", "full", kxtest.example_path(name))
    full = load(os.path.join(tmp, "full.npz"))
    path = os.path.join(tmp, "bare.npz")
    np.savez(path, local_rot_mats=full["local_rot_mats"], root_positions=full["root_positions"])
    return path


@R.test
def derived_fields():
    """derived fields against the numpy/scipy reference; contacts beside the model's own"""
    for name in kxtest.examples():
        tmp = tempfile.mkdtemp()
        convert(tmp, "--to", "npz", "--output", "a", bare(tmp, name))
        got = load(os.path.join(tmp, "a.npz"))
        want, sk_name = source_motion(name)
        sk = kimodo_ref.load_skeleton(sk_name)
        g = kimodo_ref.global_from_local(got["local_rot_mats"], sk["parents"])
        p = kimodo_ref.fk(g, sk["parents"], sk["neutral_joints"], got["root_positions"])
        dp = np.abs(p - got["posed_joints"]).max()
        dg = np.abs(g - got["global_rot_mats"]).max()
        fc = dref.foot_contacts(got["posed_joints"], sk, 30.0)
        hd = np.abs(dref.heading(got["posed_joints"], sk) - got["global_root_heading"]).max()
        sr = np.abs(dref.smooth_root(got["root_positions"]) - got["smooth_root_pos"]).max()
        model = kxtest.load_example(name).get("foot_contacts")
        agree = (fc == model.astype(bool)).mean() * 100 if model is not None else float("nan")
        log("%s: posed %.1e m, global %.1e, heading %.1e, smooth_root %.1e m, contacts %s; "
            "derived contacts agree with the model's on %.1f %%" %
            (name, dp, dg, hd, sr, "identical" if (fc == got["foot_contacts"]).all() else "DIFFER", agree))
        check(dp <= 2e-6 and dg <= 2e-6 and hd <= 1e-6, "%s: FK/heading", name)
        check(sr <= 1e-5, "%s: smooth_root_pos %.3g", name, sr)
        check((fc == got["foot_contacts"]).all(), "%s: contacts differ", name)
        shutil.rmtree(tmp)


@R.test
def resampling():
    """30 -> 15 (stride), 24 and 60 (slerp): Kimodo's frame counts, no NaN, stride frames equal"""
    for name in kxtest.examples():
        tmp = tempfile.mkdtemp()
        source = bare(tmp, name)
        convert(tmp, "--to", "npz", "--output", "src", source)
        src = load(os.path.join(tmp, "src.npz"))
        T = len(src["posed_joints"])
        for fps in (15, 24, 60):
            convert(tmp, "--to", "npz", "--fps", str(fps), "--output", "r%d" % fps, source)
            got = load(os.path.join(tmp, "r%d.npz" % fps))
            n = dref.resample_frames(T, 30.0, fps)
            check(len(got["posed_joints"]) == n, "%s %d: %d frames, want %d", name, fps,
                  len(got["posed_joints"]), n)
            for k, v in got.items():
                if v.dtype.kind == "f":
                    check(np.isfinite(v).all(), "%s %d: NaN in %s", name, fps, k)
            if fps == 15:
                d = np.abs(got["posed_joints"] - src["posed_joints"][::2]).max()
                check(d == 0.0, "%s: stride positions differ by %g", name, d)
        log("%s: %d frames -> 15/24/60 Hz: %s" % (name, T, [dref.resample_frames(T, 30.0, f) for f in (15, 24, 60)]))
        shutil.rmtree(tmp)


def write(path, data):
    with open(path, "wb") as f:
        f.write(data)


@R.test
def bad_input():
    """a BVH claiming 10^9 frames, a CSV with an over-long line, another hierarchy, a bad NPZ"""
    tmp = tempfile.mkdtemp()
    bvh = open(golden_bvh(soma_examples()[0])).read()
    head, _, rest = bvh.partition("Frames: ")
    write(os.path.join(tmp, "huge.bvh"), (head + "Frames: 1000000000" + rest[rest.index("\n"):]).encode())
    write(os.path.join(tmp, "other.bvh"), bvh.replace("JOINT Spine1", "JOINT Spine9", 1).encode())
    write(os.path.join(tmp, "long.csv"), b"1," * 100000 + b"\n")
    write(os.path.join(tmp, "bad.npz"), b"PK\x03\x04 not a zip")
    cases = {"huge.bvh": "Frames: 1000000000", "other.bvh": "Spine9", "long.csv": "line 1",
             "bad.npz": "bad.npz"}
    for f, needle in cases.items():
        out = tempfile.mkdtemp()
        r = convert(out, os.path.join(tmp, f), ok=False)
        check(r.rc == 2 and needle in r.err and f in r.err, "%s: rc %d, %s", f, r.rc, r.err)
        check(os.listdir(out) == [] or all(x.startswith(".") for x in os.listdir(out)),
              "%s: left %s", f, os.listdir(out))
        shutil.rmtree(out)
    shutil.rmtree(tmp)


def sources(tmp):
    """Files of every format from the examples alone (a clean clone has no ../shared): the
    eight Kimodo NPZ, a BVH of each SOMA one and a CSV of each G1 one (made by convert), and
    the AMASS file."""
    flat = os.path.join(tmp, "flat")
    os.makedirs(flat)
    for e in kxtest.examples():
        shutil.copy(kxtest.example_path(e), os.path.join(flat, e + ".npz"))
    convert(tmp, "--to", "bvh", *[os.path.join(flat, e + ".npz") for e in soma_examples()])
    convert(tmp, "--to", "csv", *[os.path.join(flat, e + ".npz") for e in g1_examples()])
    files = [os.path.join(flat, e + ".npz") for e in kxtest.examples()]
    files += [os.path.join(tmp, e + ".bvh") for e in soma_examples()]
    files += [os.path.join(tmp, e + ".csv") for e in g1_examples()] + [AMASS]
    return files


N_FOLDER = 500
CORRUPT = {103: (".npz", b"PK\x03\x04 truncated zip"),
           251: (".bvh", b"HIERARCHY\nROOT Pelvis\n{\n  OFFSET 0 0 0\n"),
           407: (".csv", b"1,2,3\n")}


@R.test
def folder_convert():
    """500 files (mixed skeletons and formats, three corrupt): every good one converted, the
    three named, exit 2, nothing partial; without --keep-going it stops at the first"""
    src = tempfile.mkdtemp()
    files = sources(src)
    tree = os.path.join(src, "tree")
    names = []
    for i in range(N_FOLDER):
        f = files[i % len(files)]
        ext = CORRUPT[i][0] if i in CORRUPT else os.path.splitext(f)[1]
        rel = "d%02d/m%03d%s" % (i // 50, i, ext)
        os.makedirs(os.path.dirname(os.path.join(tree, rel)), exist_ok=True)
        if i in CORRUPT:
            write(os.path.join(tree, rel), CORRUPT[i][1])
        else:
            shutil.copy(f, os.path.join(tree, rel))
        names.append(rel)
    corrupt = [names[i] for i in sorted(CORRUPT)]
    out = tempfile.mkdtemp()
    r = kxtest.run_cli(["convert", "-o", out, "--to", "npz", "--keep-going", "--jobs", "2", tree],
                       timeout=600)
    log("%d files, --jobs 2 --keep-going: %s" % (N_FOLDER, r.err.splitlines()[0] if r.err else ""))
    check(r.rc == 2, "exit %d", r.rc)
    check("converted %d, skipped 0, failed 3" % (N_FOLDER - 3) in r.err, "summary: %s", r.err)
    failed = [l for l in r.err.splitlines() if l.startswith("failed: ")]
    check(len(failed) == 3, "failure lines: %s", failed)
    for c, line in zip(corrupt, failed):
        check(c in line, "%s not named: %s", c, line)
        log(line)
    made = kxtest.output_files(out)
    want = sorted(os.path.splitext(n)[0] + ".npz" for n in names if n not in corrupt)
    check(made == want, "outputs: %d files, %d wanted", len(made), len(want))
    for m in made:  # every output whole: numpy opens it
        with np.load(os.path.join(out, m)) as z:
            check("posed_joints" in z.files, "%s: no posed_joints", m)
    out2 = tempfile.mkdtemp()
    r = kxtest.run_cli(["convert", "-o", out2, "--to", "npz", "--jobs", "2", tree], timeout=600)
    log("without --keep-going: %s" % (r.err.splitlines()[0] if r.err else ""))
    check(r.rc == 2 and "failed 1" in r.err and corrupt[0] in r.err, "%s", r.err)
    check(corrupt[1] not in r.err and corrupt[2] not in r.err, "went past the first: %s", r.err)
    made2 = kxtest.output_files(out2)
    check(not kxtest.temporaries(out2), "temporaries left")
    check(all(m in want for m in made2) and len(made2) < 110, "%d outputs after a stop at 103",
          len(made2))
    for d in (src, out, out2):
        shutil.rmtree(d)


@R.test
def jobs_same_bytes():
    """every format from every input kind, 40 files: --jobs 2 and 3 (one heap shared by the
    jobs) write the bytes --jobs 1 writes, file for file"""
    src = tempfile.mkdtemp()
    files = sources(src)
    folder = os.path.join(src, "many")
    os.makedirs(folder)
    for i in range(40):
        f = files[i % len(files)]
        shutil.copy(f, os.path.join(folder, "f%02d%s" % (i, os.path.splitext(f)[1])))
    outs = {}
    for jobs in (1, 2, 3):
        outs[jobs] = tempfile.mkdtemp()
        r = kxtest.run_cli(["convert", "-o", outs[jobs], "--to", "all", "--jobs", str(jobs),
                            folder], timeout=600)
        check(r.rc == 0 and "converted 40, skipped 0, failed 0" in r.err, "--jobs %d: rc %d, %s",
              jobs, r.rc, r.err)
    made = kxtest.output_files(outs[1])
    check(len(made) >= 40 * 3 and not kxtest.temporaries(outs[1]), "%d outputs", len(made))
    for jobs in (2, 3):
        check(kxtest.output_files(outs[jobs]) == made, "--jobs %d: other files", jobs)
        differ = [m for m in made if open(os.path.join(outs[1], m), "rb").read() !=
                  open(os.path.join(outs[jobs], m), "rb").read()]
        check(not differ, "--jobs %d: %d files differ from --jobs 1's: %s", jobs, len(differ),
              differ[:5])
    log("%d files, the same bytes with --jobs 1, 2 and 3" % len(made))
    for d in [src] + list(outs.values()):
        shutil.rmtree(d)


if __name__ == "__main__":
    log("Kimodo's BVH and CSV files: %s" % (GOLDEN if os.path.isdir(GOLDEN) else
                                            "not here; the numpy references written to " + MADE))
    try:
        rc = R.run()
    finally:
        shutil.rmtree(MADE, ignore_errors=True)
    raise SystemExit(rc)
