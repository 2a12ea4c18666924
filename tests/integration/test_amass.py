"""AMASS NPZ files (SMPL-X) written by a live daemon: default formats and paths for one
sample and for 2-sample batches (by skeleton and by model name; local rotations, global
rotations only, root from posed_joints), every key against tests/tools/kimodo_amass_ref.py,
an independent forward-kinematics check of the written axis-angles, the amass_z_up and betas
options, and the refusals (amass on SOMA/G1, duplicate paths from a stem named "amass")."""
import os
import sys
import tempfile
import zipfile

import numpy as np

import kxtest
from kxtest import check, check_equal, log

sys.path.insert(0, os.path.join(kxtest.SOURCE, "tests", "tools"))
import kimodo_amass_ref as aref  # noqa: E402
import kimodo_ref  # noqa: E402

R = kxtest.Runner("test_amass")

TOL = 1e-5            # values (rad, m), as the issue asks
FK_TOL_MM = 0.05      # rebuilt joints vs the source posed_joints
EXACT_PI = 1e-5       # angles this close to 180 degrees: axis sign is ambiguous
T = 60
SK = kimodo_ref.load_skeleton("smplx22")
PARENTS = SK["parents"]
NEUTRAL = SK["neutral_joints"]
PELVIS = NEUTRAL[0]


def synth(seed=7, frames=T):
    """The reference clip, plus exact 180-degree turns about x and y on two more joints (the
    reference itself has 180 about z on joint 5 in its last frame and identity on joint 6)."""
    local, root = aref.synth_smplx(frames, seed)
    local = local.copy()
    local[-1, 7] = aref.rodrigues([np.pi, 0.0, 0.0]).astype(np.float32)
    local[-1, 8] = aref.rodrigues([0.0, np.pi, 0.0]).astype(np.float32)
    local[0, 9] = aref.rodrigues([0.0, 0.0, np.pi]).astype(np.float32)
    return local, root


def global_of(local):
    return kimodo_ref.global_from_local(local, PARENTS).astype(np.float32)


def source_posed(inputs):
    """The source posed_joints: FK of the input (derived the way the daemon derives them)."""
    k = kimodo_ref.kimodo_npz_arrays(inputs, "smplx22")
    if "posed_joints" in inputs:
        return np.asarray(inputs["posed_joints"], dtype=np.float64)
    return kimodo_ref.fk(k["global_rot_mats"], PARENTS, NEUTRAL, k["root_positions"])


def expected(inputs, fps=30, z_up=True, betas=None):
    """(Kimodo NPZ arrays, AMASS arrays) for one sample."""
    k = kimodo_ref.kimodo_npz_arrays(inputs, "smplx22")
    a = aref.amass_arrays(k["local_rot_mats"], k["root_positions"], fps, z_up=z_up, betas=betas)
    return k, a


def split(batch, b):
    return {k: v[b] for k, v in batch.items()}


# ---- checks ------------------------------------------------------------------------

def check_amass(path, want):
    """Every key of the written AMASS file against the reference: key set and order, dtype,
    shape, strings exact, values within TOL; axis-angles at exactly 180 degrees are compared
    as rotations (and as +-the reference). Returns (problems, number of 180-degree entries)."""
    problems, n_pi = [], 0
    if not os.path.isfile(path):
        return ["%s does not exist" % path], 0
    with np.load(path, allow_pickle=False) as z:
        keys = list(z.files)
        if keys != list(aref.AMASS_KEYS) or keys != list(want):
            problems.append("keys %s, expected %s" % (keys, list(want)))
        for k, w in want.items():
            if k not in keys:
                continue
            g = z[k]
            if g.dtype.str != w.dtype.str:
                problems.append("%s: dtype %s, expected %s" % (k, g.dtype.str, w.dtype.str))
            if g.shape != w.shape:
                problems.append("%s: shape %s, expected %s" % (k, g.shape, w.shape))
                continue
            if w.dtype.kind == "U":
                if str(g[()]) != str(w[()]):
                    problems.append("%s: %r, expected %r" % (k, str(g[()]), str(w[()])))
                continue
            if w.dtype.kind == "i":
                if int(g) != int(w):
                    problems.append("%s: %d, expected %d" % (k, int(g), int(w)))
                continue
            g64, w64 = g.astype(np.float64), w.astype(np.float64)
            if k in ("root_orient", "pose_body"):
                ga, wa = g64.reshape(-1, 3), w64.reshape(-1, 3)
                norm = np.linalg.norm(ga, axis=-1)
                if not np.all(norm <= np.pi + 1e-6):
                    problems.append("%s: angle %.9g above pi (w >= 0 rule)" % (k, norm.max()))
                at_pi = np.abs(np.linalg.norm(wa, axis=-1) - np.pi) < EXACT_PI
                n_pi += int(at_pi.sum())
                rest = ~at_pi
                diff = float(np.max(np.abs(ga[rest] - wa[rest]), initial=0.0))
                if not diff <= TOL:
                    problems.append("%s: max |diff| %.3g > %g" % (k, diff, TOL))
                if at_pi.any():
                    rot = float(np.max(np.abs(aref.rodrigues(ga[at_pi]) -
                                              aref.rodrigues(wa[at_pi]))))
                    sign = np.minimum(np.abs(ga[at_pi] - wa[at_pi]).max(axis=-1),
                                      np.abs(ga[at_pi] + wa[at_pi]).max(axis=-1))
                    if not rot <= TOL:
                        problems.append("%s: 180-degree rotations differ by %.3g" % (k, rot))
                    if not float(sign.max()) <= TOL:
                        problems.append("%s: 180-degree axis-angle is not +-reference (%.3g)"
                                        % (k, float(sign.max())))
            else:
                diff = float(np.max(np.abs(g64 - w64), initial=0.0))
                if not diff <= TOL:
                    problems.append("%s: max |diff| %.3g > %g" % (k, diff, TOL))
    return problems, n_pi


def fk_error_mm(path, posed, z_up=True):
    """Rebuilds the motion from the written file alone (rodrigues of root_orient / pose_body,
    the z-up matrix undone, root = A^T (trans + pelvis_rest)), runs FK on the SMPL-X neutral
    joints and returns the largest distance to `posed` in mm."""
    with np.load(path, allow_pickle=False) as z:
        ro = z["root_orient"].astype(np.float64)
        pb = z["pose_body"].astype(np.float64)
        tr = z["trans"].astype(np.float64)
    n = ro.shape[0]
    A = aref.Z_UP if z_up else np.eye(3)
    local = np.empty((n, 22, 3, 3))
    local[:, 0] = np.einsum("ba,tbc->tac", A, aref.rodrigues(ro))  # A^T R(root_orient)
    local[:, 1:] = aref.rodrigues(pb.reshape(n, 21, 3))
    root = (tr + PELVIS) @ A  # rows: A^T v
    glob = kimodo_ref.global_from_local(local, PARENTS)
    got = kimodo_ref.fk(glob, PARENTS, NEUTRAL, root)
    return float(np.max(np.linalg.norm(got - np.asarray(posed, dtype=np.float64), axis=-1))) * 1e3


def verify(d, rel_npz, rel_amass, inputs, fps=30, z_up=True, betas=None):
    k, a = expected(inputs, fps, z_up, betas)
    if rel_npz is not None:
        problems = kxtest.check_npz(d.path(rel_npz), k)
        check(not problems, "%s: %s", rel_npz, "; ".join(problems))
        log("%s matches the Kimodo NPZ reference (%s)" % (rel_npz, ", ".join(k)))
    problems, n_pi = check_amass(d.path(rel_amass), a)
    check(not problems, "%s: %s", rel_amass, "; ".join(problems))
    with np.load(d.path(rel_amass), allow_pickle=False) as z:
        log("%s: %s" % (rel_amass, ", ".join("%s %s%s" % (x, z[x].dtype.str, list(z[x].shape))
                                             for x in z.files)))
        log("  gender %r, surface_model_type %r, num_betas %d, mocap_frame_rate %g, "
            "mocap_time_length %g" % (str(z["gender"]), str(z["surface_model_type"]),
                                      int(z["num_betas"]), float(z["mocap_frame_rate"]),
                                      float(z["mocap_time_length"])))
        n_zero = int((np.abs(z["pose_body"].reshape(-1, 21, 3)[:, 5]) == 0).all(axis=-1).sum())
        check_equal(n_zero, inputs_frames(inputs), "frames where identity joint 6 is exactly 0")
    log("  every key equals the reference within %g; %d axis-angles at exactly 180 degrees "
        "compared as rotations (axis sign is ambiguous there); joint 6 is exactly 0 in all "
        "%d frames" % (TOL, n_pi, n_zero))
    check(n_pi >= 3, "expected 180-degree entries in the clip, saw %d", n_pi)
    err = fk_error_mm(d.path(rel_amass), source_posed(inputs), z_up)
    log("  FK from root_orient/pose_body/trans vs source posed_joints: max %.6f mm (limit %g)"
        % (err, FK_TOL_MM))
    check(err <= FK_TOL_MM, "FK error %.6f mm > %g mm", err, FK_TOL_MM)


def inputs_frames(inputs):
    return next(iter(inputs.values())).shape[0]


def export_ok(d, arrays, **fields):
    with d.connect() as c:
        r = c.export(arrays, **fields)
    log("reply:", r)
    check(r.get("ok") is True, "export failed: %s", r)
    return r


def expect_refusal(d, arrays, code, fields_in_msg=(), **fields):
    before = kxtest.snapshot(d.root)
    with d.connect() as c:
        r = c.export(arrays, **fields)
    log("reply:", r)
    got, msg = kxtest.reply_error(r)
    check_equal(got, code, "error code")
    if fields_in_msg:
        check(any(f in (msg or "") for f in fields_in_msg), "message %r names none of %s",
              msg, list(fields_in_msg))
    diff = kxtest.tree_diff(before, kxtest.snapshot(d.root))
    check(not diff, "output root changed after a refused request: %s", diff)
    log("nothing written")


# ---- one sample ---------------------------------------------------------------------

LOCAL, ROOT = synth(7)


@R.test
def test_single_skeleton(d):
    """skeleton smplx22, local_rot_mats + root_positions, default formats: S.npz + S_amass.npz"""
    inputs = {"local_rot_mats": LOCAL, "root_positions": ROOT}
    r = export_ok(d, inputs, skeleton="smplx22", output="one/skel", id="one")
    check_equal(r.get("paths"), ["one/skel.npz", "one/skel_amass.npz"], "paths")
    check_equal((r.get("samples"), r.get("frames"), r.get("id")), (1, T, "one"),
                "samples, frames, id")
    verify(d, "one/skel.npz", "one/skel_amass.npz", inputs)


@R.test
def test_single_model(d):
    """model Kimodo-SMPLX-RP-v1 at 20 fps: same files, mocap_frame_rate 20"""
    inputs = {"local_rot_mats": LOCAL, "root_positions": ROOT}
    r = export_ok(d, inputs, model="Kimodo-SMPLX-RP-v1", fps=20, output="one/model")
    check_equal(r.get("paths"), ["one/model.npz", "one/model_amass.npz"], "paths")
    verify(d, "one/model.npz", "one/model_amass.npz", inputs, fps=20)
    with np.load(d.path("one/model_amass.npz"), allow_pickle=False) as z:
        check_equal(float(z["mocap_time_length"]), T / 20.0, "mocap_time_length")


@R.test
def test_single_global_only(d):
    """global_rot_mats + root_positions only (local derived by the daemon), by model name"""
    inputs = {"global_rot_mats": global_of(LOCAL), "root_positions": ROOT}
    r = export_ok(d, inputs, model="Kimodo-SMPLX-RP-v1", output="one/global")
    check_equal(r.get("paths"), ["one/global.npz", "one/global_amass.npz"], "paths")
    verify(d, "one/global.npz", "one/global_amass.npz", inputs)


@R.test
def test_single_global_posed_f8(d):
    """float64 global_rot_mats + posed_joints: root taken from posed_joints[:, 0]"""
    g = global_of(LOCAL)
    posed = kimodo_ref.fk(g, PARENTS, NEUTRAL, ROOT)
    inputs = {"global_rot_mats": g.astype(np.float64), "posed_joints": posed}
    r = export_ok(d, inputs, skeleton="smplx22", output="one/posed")
    check_equal(r.get("paths"), ["one/posed.npz", "one/posed_amass.npz"], "paths")
    verify(d, "one/posed.npz", "one/posed_amass.npz", inputs)


@R.test
def test_formats_subsets(d):
    """formats [amass] writes only S_amass.npz; [npz] only S.npz; [amass, npz] both"""
    inputs = {"local_rot_mats": LOCAL, "root_positions": ROOT}
    r = export_ok(d, inputs, skeleton="smplx22", output="subset/a", formats=["amass"])
    check_equal(r.get("paths"), ["subset/a_amass.npz"], "paths for [amass]")
    check(not os.path.exists(d.path("subset/a.npz")), "[amass] also wrote subset/a.npz")
    verify(d, None, "subset/a_amass.npz", inputs)
    r = export_ok(d, inputs, skeleton="smplx22", output="subset/n", formats=["npz"])
    check_equal(r.get("paths"), ["subset/n.npz"], "paths for [npz]")
    check(not os.path.exists(d.path("subset/n_amass.npz")), "[npz] also wrote the AMASS file")
    r = export_ok(d, inputs, skeleton="smplx22", output="subset/b", formats=["amass", "npz"])
    check_equal(sorted(r.get("paths")), ["subset/b.npz", "subset/b_amass.npz"],
                "paths for [amass, npz]")
    for p in r["paths"]:
        check(os.path.isfile(d.path(p)), "%s does not exist", p)


# ---- batches -------------------------------------------------------------------------

def batch_inputs(kind):
    l0, r0 = synth(7)
    l1, r1 = synth(11)
    if kind == "local":
        return {"local_rot_mats": np.stack([l0, l1]), "root_positions": np.stack([r0, r1])}
    return {"global_rot_mats": np.stack([global_of(l0), global_of(l1)]),
            "root_positions": np.stack([r0, r1])}


def check_batch(d, r, stem, batch):
    base = os.path.basename(stem)
    want = ["%s/%s_00.npz" % (stem, base), "%s/amass_00.npz" % stem,
            "%s/%s_01.npz" % (stem, base), "%s/amass_01.npz" % stem]
    check_equal(r.get("paths"), want, "batch paths")
    check_equal((r.get("samples"), r.get("frames")), (2, T), "samples, frames")
    for p in (stem + ".npz", stem + "_amass.npz"):
        check(not os.path.exists(d.path(p)), "a batch also wrote %s", p)
    for b in range(2):
        verify(d, want[2 * b], want[2 * b + 1], split(batch, b))


@R.test
def test_batch_skeleton(d):
    """2 samples, skeleton smplx22, local rotations: S/b_00.npz, S/amass_00.npz, S/b_01.npz, ..."""
    batch = batch_inputs("local")
    r = export_ok(d, batch, skeleton="smplx22", output="batch/walk")
    check_batch(d, r, "batch/walk", batch)


@R.test
def test_batch_model_global(d):
    """2 samples by model name with global_rot_mats only"""
    batch = batch_inputs("global")
    r = export_ok(d, batch, model="Kimodo-SMPLX-RP-v1", output="batch/glob.v2")
    check_batch(d, r, "batch/glob.v2", batch)


# ---- options -------------------------------------------------------------------------

@R.test
def test_z_up_false(d):
    """amass_z_up false: trans = root - pelvis_rest, root_orient = aa(L_root), y up"""
    inputs = {"local_rot_mats": LOCAL, "root_positions": ROOT}
    r = export_ok(d, inputs, skeleton="smplx22", output="opt/yup", amass_z_up=False,
                  formats=["amass"])
    check_equal(r.get("paths"), ["opt/yup_amass.npz"], "paths")
    verify(d, None, "opt/yup_amass.npz", inputs, z_up=False)
    with np.load(d.path("opt/yup_amass.npz"), allow_pickle=False) as z:
        tr = z["trans"].astype(np.float64)
        ro = z["root_orient"].astype(np.float64)
    diff = float(np.abs(tr - (ROOT.astype(np.float64) - PELVIS)).max())
    log("trans - (root - pelvis_rest): max %.3g" % diff)
    check(diff <= TOL, "trans is not root - pelvis_rest (%.3g)", diff)
    rot = float(np.abs(aref.rodrigues(ro) - LOCAL[:, 0].astype(np.float64)).max())
    log("R(root_orient) - L_root: max %.3g" % rot)
    check(rot <= TOL, "root_orient is not aa(L_root) (%.3g)", rot)
    # and the default file differs from it by the z-up matrix
    with np.load(d.path("one/skel_amass.npz"), allow_pickle=False) as z:
        tz = z["trans"].astype(np.float64)
    check(np.abs(tz - tr).max() > 0.1, "z-up and y-up trans are the same")


@R.test
def test_betas(d):
    """betas [10 numbers] replace betas (f4 [10]) and num_betas (10); out-of-range refused"""
    betas = [0.5, -1.25, 2.0, 0.0, 3.75, -0.1, 0.3, 1e-3, -2.5, 1.0]
    inputs = {"local_rot_mats": LOCAL, "root_positions": ROOT}
    r = export_ok(d, inputs, skeleton="smplx22", output="opt/betas", betas=betas)
    check_equal(r.get("paths"), ["opt/betas.npz", "opt/betas_amass.npz"], "paths")
    verify(d, "opt/betas.npz", "opt/betas_amass.npz", inputs, betas=betas)
    with np.load(d.path("opt/betas_amass.npz"), allow_pickle=False) as z:
        check_equal(z["betas"].tolist(), np.asarray(betas, dtype=np.float32).tolist(), "betas")
        check_equal(int(z["num_betas"]), 10, "num_betas")
    expect_refusal(d, inputs, "bad_request", ("betas",), skeleton="smplx22",
                   output="opt/betas301", betas=[0.0] * 301)
    expect_refusal(d, inputs, "bad_request", ("betas",), skeleton="smplx22",
                   output="opt/betas0", betas=[])


@R.test
def test_compressed(d):
    """compress true: AMASS members deflated, same contents"""
    inputs = {"local_rot_mats": LOCAL, "root_positions": ROOT}
    r = export_ok(d, inputs, skeleton="smplx22", output="opt/deflated", compress=True)
    check_equal(r.get("paths"), ["opt/deflated.npz", "opt/deflated_amass.npz"], "paths")
    with zipfile.ZipFile(d.path("opt/deflated_amass.npz")) as zf:
        kinds = {i.filename: i.compress_type for i in zf.infolist()}
    log("members:", kinds)
    check(all(k == zipfile.ZIP_DEFLATED for k in kinds.values()), "not all deflated: %s", kinds)
    with zipfile.ZipFile(d.path("one/skel_amass.npz")) as zf:
        stored = {i.compress_type for i in zf.infolist()}
    check_equal(stored, {zipfile.ZIP_STORED}, "members of the uncompressed file")
    verify(d, None, "opt/deflated_amass.npz", inputs)


# ---- the CLI -------------------------------------------------------------------------

@R.test
def test_cli_push(d):
    """kimodo-export push --model Kimodo-SMPLX-RP-v1: one file and two files"""
    l1, r1 = synth(11)
    with tempfile.TemporaryDirectory() as tmp:
        a, b = os.path.join(tmp, "a.npz"), os.path.join(tmp, "b.npz")
        np.savez(a, local_rot_mats=LOCAL, root_positions=ROOT)
        np.savez(b, local_rot_mats=l1, root_positions=r1)
        r = kxtest.run_cli(["push", "--socket", d.sock_path, "--model", "Kimodo-SMPLX-RP-v1",
                            "--output", "cli/one.npz", a])
        check(r.rc == 0, "push exited %d: %s", r.rc, r.err.strip())
        check_equal(r.lines(), ["cli/one.npz", "cli/one_amass.npz"], "paths (one file)")
        r = kxtest.run_cli(["push", "--socket", d.sock_path, "--skeleton", "smplx22",
                            "--output", "cli/two", a, b])
        check(r.rc == 0, "push exited %d: %s", r.rc, r.err.strip())
        check_equal(r.lines(), ["cli/two/two_00.npz", "cli/two/amass_00.npz",
                                "cli/two/two_01.npz", "cli/two/amass_01.npz"], "paths (two files)")
    verify(d, "cli/one.npz", "cli/one_amass.npz", {"local_rot_mats": LOCAL, "root_positions": ROOT})
    verify(d, "cli/two/two_01.npz", "cli/two/amass_01.npz",
           {"local_rot_mats": l1, "root_positions": r1})


# ---- refusals ------------------------------------------------------------------------

@R.test
def test_amass_on_soma_and_g1(d):
    """amass for SOMA (by skeleton and by model) or G1 -> unsupported_format, nothing written"""
    soma = kxtest.clip(kxtest.load_example("soma-01_single_text_prompt"), 10)
    g1 = kxtest.clip(kxtest.load_example("g1-01_single_text_prompt"), 10)
    expect_refusal(d, soma, "unsupported_format", ("amass",), skeleton="somaskel30",
                   output="refused/soma", formats=["npz", "amass"])
    expect_refusal(d, soma, "unsupported_format", ("amass",), model="Kimodo-SOMA-RP-v1",
                   output="refused/soma_model", formats=["amass"])
    expect_refusal(d, g1, "unsupported_format", ("amass",), skeleton="g1skel34",
                   output="refused/g1", formats=["amass"])
    # and the default formats of SOMA do not include amass
    r = export_ok(d, soma, skeleton="somaskel30", output="refused/soma_default")
    check_equal(r.get("paths"), ["refused/soma_default.npz"], "SOMA default paths")


@R.test
def test_duplicate_paths(d):
    """several SMPL-X samples with stem "amass" and npz+amass -> bad_path, nothing written"""
    batch = batch_inputs("local")
    for stem in ("amass", "runs/amass", "runs/amass.npz"):
        expect_refusal(d, batch, "bad_path", (), skeleton="smplx22", output=stem,
                       formats=["npz", "amass"])
    expect_refusal(d, batch, "bad_path", (), model="Kimodo-SMPLX-RP-v1", output="dflt/amass")
    # one sample with that stem has distinct paths, and so has a batch writing only one format
    one = {"local_rot_mats": LOCAL, "root_positions": ROOT}
    r = export_ok(d, one, skeleton="smplx22", output="ok/amass")
    check_equal(r.get("paths"), ["ok/amass.npz", "ok/amass_amass.npz"], "one-sample paths")
    r = export_ok(d, batch, skeleton="smplx22", output="ok2/amass", formats=["amass"])
    check_equal(r.get("paths"), ["ok2/amass/amass_00.npz", "ok2/amass/amass_01.npz"],
                "amass-only batch paths")
    verify(d, None, "ok2/amass/amass_01.npz", split(batch, 1))


if __name__ == "__main__":
    sys.exit(R.run_with_daemon())
