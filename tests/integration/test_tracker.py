"""Tracker NPZ (format `tracker`, G1): mjlab's tracking motion.npz, written through a live
daemon (one sample: S_tracker.npz; a batch: S/b_00_tracker.npz ...) and by `kimodo-export
convert --to tracker`. Each file is loaded with np.load(allow_pickle=False) and held to
mjlab's csv_to_npz.py run on the G1 CSV written beside it: the frame count is
len(np.arange(0, (N - 1)/fps_in, 1/fps_out)), joint_pos and the root position are np.interp
of the CSV's columns within 1e-5, joint_vel and the root's linear velocity np.gradient of
them, the root's angular velocity scipy's rotation vector of q[t+1]·q[t-1]⁻¹ over 2·dt (world
frame), the root quaternion the CSV's where the grid meets a source frame. Then mjlab's
tracking MotionLoader (src/mjlab/tasks/tracking/mdp/commands.py: np.load, float32 tensors,
bodies picked by the G1 task's body_names with find_bodies(preserve_order=True), the
command indexing its arrays by time step and anchor body) loads every file: with torch
when Debian's python3-torch loads, else the same indexing in numpy; the test says which.
Last, tests/interop/mujoco_tracker ($KX_BIN) checks the daemon's and convert's files
against MuJoCo's mj_forward and mj_objectVelocity; without MuJoCo this test fails."""
import os
import shutil
import subprocess
import tempfile
import zipfile

import numpy as np
from scipy.spatial.transform import Rotation

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_tracker")
CHECKER = os.path.join(kxtest.BIN, "mujoco_tracker")
MJCF = os.path.join(kxtest.DATA, "g1", "g1_mujoco22.xml")
KEYS = ["fps", "joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w",
        "body_ang_vel_w", "joint_names", "body_names"]
# mjlab's G1 tracking task (tasks/tracking/config/g1/flat_env_cfg.py)
TASK_BODIES = ["pelvis", "left_hip_roll_link", "left_knee_link", "left_ankle_roll_link",
               "right_hip_roll_link", "right_knee_link", "right_ankle_roll_link", "torso_link",
               "left_shoulder_roll_link", "left_elbow_link", "left_wrist_yaw_link",
               "right_shoulder_roll_link", "right_elbow_link", "right_wrist_yaw_link"]
ANCHOR = "torso_link"
STEP_DT = 0.02  # the task's policy step: 50 Hz
FILES = []  # (label, tracker path) for the loader and MuJoCo checks
TEMPS = []


def g1_examples():
    return [n for n in kxtest.examples() if kxtest.skeleton_of(n) == "g1skel34"]


def arrays_of(name):
    a = kxtest.load_example(name)
    return {k: a[k] for k in ("posed_joints", "global_rot_mats", "foot_contacts")}


def export(d, arrays, **fields):
    with d.connect(timeout=300) as c:
        r = c.export(arrays, skeleton="g1skel34", **fields)
    code, msg = kxtest.reply_error(r)
    check(code is None, "export %s: %s %s", fields.get("output"), code, msg)
    return r["paths"]


def check_against_csv(npz_path, csv_path, fps_in, fps_out, label):
    """The file against csv_to_npz.py's resampling of the CSV written beside it."""
    z = np.load(npz_path, allow_pickle=False)
    check_equal(list(z.files), KEYS, label + ": members")
    c = np.loadtxt(csv_path, delimiter=",", dtype=np.float64, ndmin=2)
    n = len(c)
    times = np.arange(0, (n - 1) * (1.0 / fps_in), 1.0 / fps_out)
    T = len(times)
    check_equal(z["joint_pos"].shape, (T, 29), label + ": joint_pos shape (mjlab's grid)")
    try:  # mjlab's own call, when torch loads: torch.arange(0, duration, output_dt, float32)
        import torch
        tt = torch.arange(0, (n - 1) * (1.0 / fps_in), 1.0 / fps_out, dtype=torch.float32)
        check_equal(tt.shape[0], T, label + ": torch.arange's frame count")
    except ImportError:
        pass
    check(z["fps"].dtype == np.float64 and z["fps"].tolist() == [fps_out], "%s: fps %r",
          label, z["fps"])
    for k, shape in (("joint_vel", (T, 29)), ("body_pos_w", (T, 30, 3)),
                     ("body_quat_w", (T, 30, 4)), ("body_lin_vel_w", (T, 30, 3)),
                     ("body_ang_vel_w", (T, 30, 3))):
        check(z[k].dtype == np.float32 and z[k].shape == shape, "%s: %s %s %s", label, k,
              z[k].dtype, z[k].shape)
        check(np.all(np.isfinite(z[k])), "%s: %s has NaN or Inf", label, k)
    check(z["joint_names"].dtype.kind == "U" and z["body_names"].dtype.kind == "U",
          "%s: names are not numpy strings", label)
    src_t = np.arange(n) / fps_in
    jp = np.stack([np.interp(times, src_t, c[:, 7 + j]) for j in range(29)], axis=1)
    dj = np.abs(jp - z["joint_pos"]).max()
    root = np.stack([np.interp(times, src_t, c[:, k]) for k in range(3)], axis=1)
    dr = np.abs(root - z["body_pos_w"][:, 0]).max()
    check(dj <= 1e-5 and dr <= 1e-5, "%s: joint_pos %.2e rad, root %.2e m from np.interp", label,
          dj, dr)
    dt = 1.0 / fps_out
    for k, v, tol in (("joint_vel", z["joint_pos"], 1e-3), ("root lin vel", z["body_pos_w"][:, 0],
                                                              1e-3)):
        g = np.gradient(v.astype(np.float64), dt, axis=0)
        got = z["joint_vel"] if k == "joint_vel" else z["body_lin_vel_w"][:, 0]
        check(np.abs(g - got).max() <= tol, "%s: %s %.2e from np.gradient", label, k,
              np.abs(g - got).max())
    # root angular velocity: world-frame rotation q[t+1]·q[t-1]* over 2·dt, ends copied
    if T >= 3:
        q = z["body_quat_w"][:, 0].astype(np.float64)
        rot = Rotation.from_quat(q[:, [1, 2, 3, 0]])
        w = (rot[2:] * rot[:-2].inv()).as_rotvec() / (2 * dt)
        w = np.concatenate([w[:1], w, w[-1:]])
        dw = np.abs(w - z["body_ang_vel_w"][:, 0]).max()
        check(dw <= 1e-3, "%s: root angular velocity %.2e from scipy's q[t+1]q[t-1]^-1", label, dw)
    # grid times on a source frame: the CSV's root quaternion (either sign)
    s = times * fps_in
    on = np.where(np.abs(s - np.round(s)) < 1e-9)[0]
    q_csv = c[np.round(s[on]).astype(int), 3:7]
    q = z["body_quat_w"][on, 0].astype(np.float64)
    dq = np.minimum(np.abs(q - q_csv).max(axis=1), np.abs(q + q_csv).max(axis=1)).max()
    check(len(on) > 0 and dq < 1e-6, "%s: root quaternion %.2e from the CSV's", label, dq)
    log("%s: %d -> %d frames, joint_pos %.1e rad, root %.1e m from np.interp"
        % (label, n, T, dj, dr))
    return z


def motion_loader(path):
    """mjlab's MotionLoader and MotionCommand indexing: (backend, loader dict, names)."""
    data = np.load(path)  # mjlab's call; allow_pickle defaults to False
    robot_bodies = [str(b) for b in data["body_names"]]
    body_indexes = [robot_bodies.index(b) for b in TASK_BODIES]  # find_bodies(preserve_order)
    try:
        import torch
        backend = "torch %s" % torch.__version__

        def tensor(a):
            return torch.tensor(a, dtype=torch.float32, device="cpu")
        idx = torch.tensor(body_indexes, dtype=torch.long)
    except ImportError:
        backend = "numpy (python3-torch does not load here)"

        def tensor(a):
            return np.array(a, dtype=np.float32)
        idx = np.array(body_indexes)
    m = {k: tensor(data[k]) for k in ("joint_pos", "joint_vel", "body_pos_w", "body_quat_w",
                                      "body_lin_vel_w", "body_ang_vel_w")}
    m["time_step_total"] = m["joint_pos"].shape[0]
    for k in ("body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w"):
        m["motion." + k] = m[k][:, idx]  # the loader's properties
    return backend, m, robot_bodies


def check_loader(path, label):
    backend, m, bodies = motion_loader(path)
    z = np.load(path, allow_pickle=False)
    T = m["time_step_total"]
    check_equal(T, z["joint_pos"].shape[0], label + ": time_step_total")
    anchor = TASK_BODIES.index(ANCHOR)
    bin_count = int(T // (1 / STEP_DT)) + 1
    check(bin_count >= 1, "%s: bin_count %d", label, bin_count)
    # the command steps time_steps 0, 1, ... and indexes every array by it
    steps = np.arange(T)
    for k in ("body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w"):
        got = np.asarray(m["motion." + k][steps])
        check_equal(got.shape, (T, len(TASK_BODIES), 4 if k == "body_quat_w" else 3),
                    "%s: command %s" % (label, k))
        want = z[k][:, [bodies.index(b) for b in TASK_BODIES]]
        check(np.array_equal(got, want), "%s: command %s differs from the file", label, k)
        a = np.asarray(m["motion." + k][steps, anchor])
        check(np.array_equal(a, z[k][:, bodies.index(ANCHOR)]), "%s: anchor %s", label, k)
    check(np.array_equal(np.asarray(m["joint_pos"][steps]), z["joint_pos"]), "%s: joint_pos",
          label)
    qn = np.linalg.norm(np.asarray(m["motion.body_quat_w"], dtype=np.float64), axis=-1)
    check(np.abs(qn - 1).max() < 1e-5, "%s: body quaternions not unit (%.1e)", label,
          np.abs(qn - 1).max())
    return backend


@R.test
def test_daemon_files(d):
    """one sample and a batch through the daemon, with the CSV beside each: names, grid,
    values against the CSV, tracker_fps"""
    for name in g1_examples():
        arrays = arrays_of(name)
        paths = export(d, arrays, output="one/" + name, formats=["csv", "tracker"])
        check_equal(paths, ["one/%s.csv" % name, "one/%s_tracker.npz" % name], name + " paths")
        check_against_csv(d.path(paths[1]), d.path(paths[0]), 30, 50, "daemon " + name)
        FILES.append(("daemon " + name, d.path(paths[1])))
    name = g1_examples()[0]
    a = arrays_of(name)
    batch = {k: np.stack([v, v[::-1].copy()]) for k, v in a.items()}
    paths = export(d, batch, output="batch/walk", formats=["tracker", "csv"])
    check_equal(paths, ["batch/walk/walk_00.csv", "batch/walk/walk_00_tracker.npz",
                        "batch/walk/walk_01.csv", "batch/walk/walk_01_tracker.npz"], "batch paths")
    for i in range(2):
        check_against_csv(d.path(paths[2 * i + 1]), d.path(paths[2 * i]), 30, 50,
                          "daemon batch %d" % i)
        FILES.append(("daemon batch %d" % i, d.path(paths[2 * i + 1])))
    paths = export(d, a, output="rate/" + name, formats=["csv", "tracker"], tracker_fps=60,
                   g1_projection="exact")
    check_against_csv(d.path(paths[1]), d.path(paths[0]), 30, 60, "daemon tracker_fps 60 exact")
    FILES.append(("daemon tracker_fps 60 exact", d.path(paths[1])))
    paths = export(d, a, output="zip/" + name, formats=["csv", "tracker"], compress=True)
    with zipfile.ZipFile(d.path(paths[1])) as zf:
        check(all(i.compress_type == zipfile.ZIP_DEFLATED for i in zf.infolist()),
              "compress: members not deflated")
    check_against_csv(d.path(paths[1]), d.path(paths[0]), 30, 50, "daemon compress")
    paths = export(d, a, output="rate/" + name + "_r", formats=["csv", "tracker"],
                   resample_fps=120, tracker_fps=50)
    check_against_csv(d.path(paths[1]), d.path(paths[0]), 120, 50, "daemon resample_fps 120")


@R.test
def test_cli_push(d):
    """kimodo-export push --formats csv,tracker --tracker-fps 25 (the flag from the table)"""
    name = g1_examples()[0]
    r = kxtest.run_cli(["push", "--socket", d.sock_path, "--skeleton", "g1skel34", "--output",
                        "cli/" + name, "--formats", "csv,tracker", "--tracker-fps", "25",
                        kxtest.example_path(name)])
    check(r.rc == 0, "push failed (%d): %s", r.rc, r.err)
    check_equal(r.lines(), ["cli/%s.csv" % name, "cli/%s_tracker.npz" % name], "push paths")
    check_against_csv(d.path(r.lines()[1]), d.path(r.lines()[0]), 30, 25, "push --tracker-fps 25")
    r = kxtest.run_cli(["push", "--socket", d.sock_path, "--skeleton", "g1skel34", "--output",
                        "cli/bad", "--formats", "tracker", "--tracker-fps", "2000",
                        kxtest.example_path(name)])
    check(r.rc == 1 and "--tracker-fps" in r.err and "1000" in r.err, "--tracker-fps 2000: %d %s",
          r.rc, r.err)


@R.test
def test_daemon_refusals(d):
    """tracker_fps outside its range or above 8x the rate, and tracker for SOMA: refused at
    the header, naming the field, nothing written"""
    a = arrays_of(g1_examples()[0])
    before = kxtest.snapshot(d.root)
    for fields, code, words in (({"tracker_fps": 0}, "bad_request", "tracker_fps"),
                                ({"tracker_fps": 1001}, "bad_request", "tracker_fps"),
                                ({"tracker_fps": "50"}, "bad_request", "tracker_fps"),
                                ({"tracker_fps": 241}, "bad_request", "8 times")):
        with d.connect(timeout=60) as c:
            r = c.export(a, skeleton="g1skel34", output="refused/x", formats=["tracker"],
                         **fields)
        got, msg = kxtest.reply_error(r)
        check(got == code and words in msg, "%s: %s %s", fields, got, msg)
    soma = kxtest.load_example([n for n in kxtest.examples() if n.startswith("soma")][0])
    with d.connect(timeout=60) as c:
        r = c.export({"global_rot_mats": soma["global_rot_mats"]}, skeleton="somaskel30",
                     output="refused/s", formats=["tracker"])
    got, msg = kxtest.reply_error(r)
    check(got == "unsupported_format" and "tracker" in msg, "tracker for SOMA: %s %s", got, msg)
    check(not kxtest.tree_diff(before, kxtest.snapshot(d.root)), "refusals wrote files")


@R.test
def test_convert_files(d):
    """kimodo-export convert --to tracker,csv over the examples; a 120 fps CSV read at its
    own rate"""
    tmp = tempfile.mkdtemp(prefix="kx-tracker-")  # outside the daemon's root
    TEMPS.append(tmp)
    out = os.path.join(tmp, "convert")
    r = kxtest.run_cli(["convert", "-o", out, "--to", "tracker,csv"] +
                       [os.path.dirname(kxtest.example_path(n)) for n in g1_examples()])
    check(r.rc == 0, "convert failed (%d): %s", r.rc, r.err)
    for name in g1_examples():
        base = os.path.join(out, name, "motion")
        check_against_csv(base + "_tracker.npz", base + ".csv", 30, 50, "convert " + name)
        FILES.append(("convert " + name, base + "_tracker.npz"))
    # a CSV at 120 fps (the daemon's, resampled) converted at its own rate
    name = g1_examples()[1]
    export(d, arrays_of(name), output="hi/" + name, formats=["csv"], resample_fps=120)
    out2 = os.path.join(tmp, "convert120")
    r = kxtest.run_cli(["convert", "-o", out2, "--to", "tracker", "--source-fps", "120",
                        "--fps", "120", "--g1-projection", "kimodo",
                        d.path("hi/%s.csv" % name)])
    check(r.rc == 0, "convert of the 120 fps CSV failed (%d): %s", r.rc, r.err)
    trk = os.path.join(out2, name + "_tracker.npz")
    check_against_csv(trk, d.path("hi/%s.csv" % name), 120, 50, "convert 120 fps CSV")
    FILES.append(("convert 120 fps CSV", trk))
    # without --fps the tracker alone takes the file's own frames too (no 30 Hz step first):
    # the same file; with npz beside it, the file is resampled to 30 Hz for the NPZ first
    out3 = os.path.join(tmp, "convert120-default")
    for to, same in (("tracker", True), ("tracker,npz", False)):
        shutil.rmtree(out3, ignore_errors=True)
        r = kxtest.run_cli(["convert", "-o", out3, "--to", to, "--source-fps", "120",
                            "--g1-projection", "kimodo", d.path("hi/%s.csv" % name)])
        check(r.rc == 0, "convert --to %s of the 120 fps CSV failed (%d): %s", to, r.rc, r.err)
        with open(trk, "rb") as a, open(os.path.join(out3, name + "_tracker.npz"), "rb") as b:
            check((a.read() == b.read()) == same, "--to %s without --fps: the tracker file %s",
                  to, "differs from --fps 120's" if same else "is --fps 120's")


@R.test
def test_mjlab_motion_loader(d):
    """mjlab's MotionLoader and command indexing load every file and yield its arrays"""
    check(FILES, "no files from the tests before")
    backends = set()
    for label, path in FILES:
        backends.add(check_loader(path, label))
    log("MotionLoader ran with %s on %d files" % (", ".join(sorted(backends)), len(FILES)))


@R.test
def test_mujoco(d):
    """the daemon's and convert's files against MuJoCo (tests/interop/mujoco_tracker)"""
    check(os.access(CHECKER, os.X_OK),
          "%s is missing: MuJoCo (libmujoco-dev) was not found when configuring", CHECKER)
    p = subprocess.run([CHECKER, "--model", MJCF] + [f for _, f in FILES],
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, timeout=600)
    for ln in p.stdout.decode(errors="replace").splitlines():
        log(ln)
    for ln in p.stderr.decode(errors="replace").splitlines()[-10:]:
        log("stderr: " + ln)
    check(p.returncode == 0, "mujoco_tracker exited %d", p.returncode)


if __name__ == "__main__":
    try:
        rc = R.run_with_daemon()
    finally:
        for t in TEMPS:
            shutil.rmtree(t, ignore_errors=True)
    raise SystemExit(rc)
