"""BONES-SEED G1 CSV, written and read (PROTOCOL.md section 5, `csv_layout`).

Written: every G1 example exported with `csv_layout: "bones_seed"`, through the daemon and
through `kimodo-export convert`, equals our Kimodo-layout CSV of it turned by scipy (cm,
`as_euler("xyz", degrees=True)`, degrees) within 1e-5, header and Frame column exact.
Read: a BONES-SEED file built with scipy from Kimodo-layout rows (Kimodo's golden CSVs in
../shared when they are there, our own CSVs of tests/data/examples always), read as 120 fps
and converted to 30 Hz (`convert`, and `push --each` to the daemon), gives the joints of those
rows [::4] within 0.2 mm, and MuJoCo (tests/interop/mujoco_replay, `--imported`) plays
rows [::4] onto the motion read with `--g1-projection exact`. Read for the tracker alone
(`convert --to tracker`, the file's angles kept), joint_pos is the file's angles on mjlab's
50 Hz grid within 1e-5 rad. Refused (by the tracker's reading too), with the line named and
nothing written: a bad header, a Frame column that is not 0, 1, 2, ..., values out of range
for the units, numbers that are not plain decimals, a NUL byte.
The column facts come from ProtoMotions (docs seed_g1_csv_preparation; data/scripts/
convert_g1_csv_to_proto.py) and soma-retargeter (soma_retargeter/io/csv.py)."""
import os
import shutil
import subprocess
import tempfile

import numpy as np
from scipy.spatial.transform import Rotation

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_bones_seed_csv")
GOLDEN = os.environ.get("KX_KIMODO_GOLDEN") or os.path.normpath(
    os.path.join(kxtest.SOURCE, "..", "shared", "kimodo", "golden"))
REPLAY = os.path.join(kxtest.BIN, "mujoco_replay")
MJCF = os.path.join(kxtest.DATA, "g1", "g1_mujoco22.xml")

# BONES-SEED's column names, as ProtoMotions lists them (BONES_CSV_JOINT_NAMES)
JOINTS = ["left_hip_pitch", "left_hip_roll", "left_hip_yaw", "left_knee", "left_ankle_pitch",
          "left_ankle_roll", "right_hip_pitch", "right_hip_roll", "right_hip_yaw", "right_knee",
          "right_ankle_pitch", "right_ankle_roll", "waist_yaw", "waist_roll", "waist_pitch",
          "left_shoulder_pitch", "left_shoulder_roll", "left_shoulder_yaw", "left_elbow",
          "left_wrist_roll", "left_wrist_pitch", "left_wrist_yaw", "right_shoulder_pitch",
          "right_shoulder_roll", "right_shoulder_yaw", "right_elbow", "right_wrist_roll",
          "right_wrist_pitch", "right_wrist_yaw"]
HEADER = (["Frame", "root_translateX", "root_translateY", "root_translateZ", "root_rotateX",
           "root_rotateY", "root_rotateZ"] + [j + "_joint_dof" for j in JOINTS])
TOL = 1e-5       # cm and degrees, written file against scipy
JOINT_MM = 0.2   # read file's joints against the rows' own


def g1_examples():
    return [n for n in kxtest.examples() if kxtest.skeleton_of(n) == "g1skel34"]


def kimodo_to_bones(k):
    """Kimodo-layout rows [T,36] (w x y z) -> BONES-SEED rows [T,36], by scipy."""
    e = Rotation.from_quat(k[:, [4, 5, 6, 3]]).as_euler("xyz", degrees=True)
    return np.column_stack([np.arange(len(k)), k[:, :3] * 100.0, e, np.rad2deg(k[:, 7:])])


def write_bones(path, rows, header=HEADER, fmt="%.17g", newline="\n", bom=False):
    lines = [",".join(header)]
    for r in rows:
        lines.append(",".join(["%d" % r[0]] + [fmt % v for v in r[1:]]))
    data = newline.join(lines) + newline
    with open(path, "wb") as f:
        f.write((b"\xef\xbb\xbf" if bom else b"") + data.encode())


def write_kimodo(path, rows):
    np.savetxt(path, rows, delimiter=",", fmt="%.18e")  # as Kimodo writes it


def read_bones(path):
    """Our BONES-SEED file, strictly: the header, '\\n' endings, Frame 0, 1, ... as integers."""
    with open(path, "rb") as f:
        text = f.read().decode("ascii")
    check(text.endswith("\n") and "\r" not in text, "%s: line endings", path)
    lines = text[:-1].split("\n")
    check_equal(lines[0].split(","), HEADER, path + " header")
    rows = []
    for i, ln in enumerate(lines[1:]):
        f = ln.split(",")
        check(len(f) == 36, "%s row %d has %d values", path, i, len(f))
        check(f[0] == str(i), "%s row %d: Frame %r", path, i, f[0])
        rows.append([float(v) for v in f])
    return np.array(rows)


def read_kimodo(path):
    return np.loadtxt(path, delimiter=",", ndmin=2)


def compare_bones(got, kimodo_rows, what):
    """got (our BONES-SEED file) against the Kimodo-layout rows turned by scipy."""
    want = kimodo_to_bones(kimodo_rows)
    check_equal(got.shape, want.shape, what + ": shape")
    d = np.abs(got - want)
    d[:, 4:7] = np.abs((got[:, 4:7] - want[:, 4:7] + 180.0) % 360.0 - 180.0)  # same angle
    t, c = np.unravel_index(np.argmax(d), d.shape)
    check(d.max() <= TOL, "%s: frame %d column %s off by %.3g", what, t, HEADER[c], d.max())
    # the angles rebuild the file's quaternion (also at gimbal lock)
    q = Rotation.from_euler("xyz", got[:, 4:7], degrees=True)
    ang = (q.inv() * Rotation.from_quat(kimodo_rows[:, [4, 5, 6, 3]])).magnitude().max()
    check(ang <= 1e-6, "%s: root angles off the quaternion by %.3g rad", what, ang)
    log("%s: %d frames, within %.1e of scipy's (root orientation %.1e rad)"
        % (what, len(got), d.max(), ang))


def convert(*args):
    return kxtest.run_cli(["convert"] + list(args), timeout=300)


def npz(path):
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


# ---- written ------------------------------------------------------------------------------

@R.test
def test_daemon_writes_bones_seed(d):
    """the daemon's csv_layout "bones_seed" file of every G1 example is its Kimodo-layout
    file turned by scipy, under both rules; csv_header and csv_quat leave it alone; a bad
    value is bad_request naming csv_layout"""
    for name in g1_examples():
        a = kxtest.load_example(name)
        arrays = {k: a[k] for k in ("posed_joints", "global_rot_mats", "foot_contacts")}
        for rule in ("kimodo", "exact"):
            stem = "written/%s_%s" % (name, rule)
            with d.connect(timeout=300) as c:
                r1 = c.export(arrays, skeleton="g1skel34", output=stem + "_k", formats=["csv"],
                              g1_projection=rule)
                r2 = c.export(arrays, skeleton="g1skel34", output=stem + "_b", formats=["csv"],
                              g1_projection=rule, csv_layout="bones_seed")
                r3 = c.export(arrays, skeleton="g1skel34", output=stem + "_bq", formats=["csv"],
                              g1_projection=rule, csv_layout="bones_seed", csv_quat="xyzw",
                              csv_header=True)
            for r in (r1, r2, r3):
                check(r.get("ok"), "%s %s: %s", name, rule, r)
            got = read_bones(d.path(stem + "_b.csv"))
            compare_bones(got, read_kimodo(d.path(stem + "_k.csv")), "%s %s" % (name, rule))
            with open(d.path(stem + "_b.csv"), "rb") as f1, open(d.path(stem + "_bq.csv"),
                                                                  "rb") as f2:
                check(f1.read() == f2.read(), "%s: csv_quat/csv_header changed a BONES-SEED file",
                      name)
    with d.connect() as c:
        r = c.export(arrays, skeleton="g1skel34", output="written/bad", csv_layout="bones")
    code, msg = kxtest.reply_error(r)
    check(code == "bad_request" and "csv_layout" in msg, "csv_layout bones: %s %s", code, msg)
    check(not os.path.exists(d.path("written/bad.csv")), "a refused request wrote a file")


@R.test
def test_convert_writes_bones_seed(d):
    """convert --csv-layout bones_seed of every G1 example is convert's Kimodo-layout CSV
    turned by scipy"""
    tmp = tempfile.mkdtemp()
    try:
        for name in g1_examples():
            src = kxtest.example_path(name)
            r = convert("-o", os.path.join(tmp, name, "k"), "--to", "csv", src)
            check(r.rc == 0, "%s: convert: %s", name, r.err)
            r = convert("-o", os.path.join(tmp, name, "b"), "--to", "csv",
                        "--csv-layout", "bones_seed", src)
            check(r.rc == 0, "%s: convert --csv-layout bones_seed: %s", name, r.err)
            got = read_bones(os.path.join(tmp, name, "b", "motion.csv"))
            compare_bones(got, read_kimodo(os.path.join(tmp, name, "k", "motion.csv")),
                          "convert " + name)
    finally:
        shutil.rmtree(tmp)


# ---- read ---------------------------------------------------------------------------------

def check_read(name, rows, tmp, d=None):
    """rows: Kimodo-layout [T,36]. A BONES-SEED file of them read as 120 fps and converted to
    30 Hz gives the joints of rows[::4]; MuJoCo plays rows[::4] onto the exact reading."""
    work = os.path.join(tmp, name)
    os.makedirs(work)
    bones = os.path.join(work, "seed.csv")
    write_bones(bones, kimodo_to_bones(rows))
    ref = os.path.join(work, "ref.csv")
    want = rows[::4]
    write_kimodo(ref, want)
    r = convert("-o", os.path.join(work, "a"), "--to", "npz,csv", bones)
    check(r.rc == 0, "%s: convert of the BONES-SEED file: %s", name, r.err)
    r = convert("-o", os.path.join(work, "r"), "--to", "npz", ref)
    check(r.rc == 0, "%s: convert of rows[::4]: %s", name, r.err)
    got, exp = npz(os.path.join(work, "a", "seed.npz")), npz(os.path.join(work, "r", "ref.npz"))
    check_equal(got["posed_joints"].shape, exp["posed_joints"].shape, name + ": joints shape")
    mm = np.linalg.norm(got["posed_joints"] - exp["posed_joints"], axis=-1).max() * 1000.0
    check(mm <= JOINT_MM, "%s: joints %.3g mm from rows[::4]'s", name, mm)
    csv = read_kimodo(os.path.join(work, "a", "seed.csv"))
    dq = np.abs(csv - want).max()
    check(dq <= 1e-5, "%s: the 30 Hz CSV is %.3g off rows[::4]", name, dq)
    log("%s: %d rows at 120 fps -> %d at 30 Hz, joints within %.3g mm, CSV within %.1e"
        % (name, len(rows), len(want), mm, dq))
    # --source-fps: the file's own rate, no resampling
    r = convert("-o", os.path.join(work, "s"), "--to", "csv", "--source-fps", "30", bones)
    check(r.rc == 0, "%s: convert --source-fps 30: %s", name, r.err)
    check_equal(len(read_kimodo(os.path.join(work, "s", "seed.csv"))), len(rows),
                name + ": rows read at --source-fps 30")
    # MuJoCo plays rows[::4] onto the motion read under the exact rule
    check(os.access(REPLAY, os.X_OK),
          "%s is missing: MuJoCo (libmujoco-dev) was not found when configuring", REPLAY)
    r = convert("-o", os.path.join(work, "x"), "--to", "npz", "--g1-projection", "exact", bones)
    check(r.rc == 0, "%s: convert --g1-projection exact: %s", name, r.err)
    p = subprocess.run([REPLAY, "--model", MJCF, "--imported",
                        os.path.join(work, "x", "seed.npz"), ref],
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=300)
    out = p.stdout.decode(errors="replace")
    check(p.returncode == 0, "%s: mujoco_replay --imported exited %d:\n%s", name, p.returncode,
          out[-2000:])
    if d is not None:  # push --each: read here, exported by the daemon at 30 Hz
        r = kxtest.run_cli(["push", "--socket", d.sock_path, "--each", "-o", "each/" + name,
                            "--formats", "csv", "--resample-fps", "30", bones], timeout=300)
        check(r.rc == 0, "%s: push --each: %s", name, r.err)
        paths = [l for l in r.lines() if l.endswith(".csv")]
        check(len(paths) == 1, "%s: push --each printed %s", name, r.out)
        dp = np.abs(read_kimodo(d.path(paths[0])) - want).max()
        check(dp <= 1e-5, "%s: the daemon's 30 Hz CSV is %.3g off rows[::4]", name, dp)


@R.test
def test_read_examples(d):
    """BONES-SEED files of our own CSVs of the G1 examples, read as 120 fps (convert and
    push --each), give rows[::4]'s joints; MuJoCo agrees"""
    tmp = tempfile.mkdtemp()
    try:
        for name in g1_examples():
            r = convert("-o", os.path.join(tmp, "src", name), "--to", "csv",
                        kxtest.example_path(name))
            check(r.rc == 0, "%s: convert: %s", name, r.err)
            check_read(name, read_kimodo(os.path.join(tmp, "src", name, "motion.csv")), tmp, d)
    finally:
        shutil.rmtree(tmp)


@R.test
def test_read_golden(d):
    """BONES-SEED files built with scipy from Kimodo's golden CSV rows, read as 120 fps and
    converted to 30 Hz, give the joints of the golden rows [::4] within 0.2 mm"""
    names = sorted(n for n in os.listdir(GOLDEN) if n.startswith("g1") and os.path.isfile(
        os.path.join(GOLDEN, n, "motion.csv"))) if os.path.isdir(GOLDEN) else []
    if not names:
        kxtest.skip("no %s (Kimodo's golden files; ../shared beside the clone): a plain clone "
                    "has none; test_read_examples builds their like" % GOLDEN, allowed_in_ci=True)
    tmp = tempfile.mkdtemp()
    try:
        for name in names:
            check_read(name, read_kimodo(os.path.join(GOLDEN, name, "motion.csv")), tmp)
        log("%d golden G1 CSVs" % len(names))
    finally:
        shutil.rmtree(tmp)


@R.test
def test_tracker_takes_the_files_angles(d):
    """convert --to tracker of a 120 fps BONES-SEED file keeps the file's hinge angles (no
    solve for the rotations' float32 bits, which only the CSV and NPZ need): joint_pos is the
    file's angles in radians on mjlab's 50 Hz grid (np.interp) within 1e-5 rad, and within
    1e-5 of the tracker written beside a CSV (--to tracker,csv, the solved rotations)"""
    tmp = tempfile.mkdtemp()
    try:
        for name in g1_examples():
            r = convert("-o", os.path.join(tmp, "src", name), "--to", "csv", "--fps", "120",
                        kxtest.example_path(name))
            check(r.rc == 0, "%s: convert: %s", name, r.err)
            bones = os.path.join(tmp, name + ".csv")
            write_bones(bones, kimodo_to_bones(read_kimodo(
                os.path.join(tmp, "src", name, "motion.csv"))), fmt="%.9g")
            got = {}
            for to in ("tracker", "tracker,csv"):
                out = os.path.join(tmp, to.replace(",", "_"))
                r = convert("-o", out, "--to", to, "--fps", "120", bones)
                check(r.rc == 0, "%s: convert --to %s: %s", name, to, r.err)
                got[to] = npz(os.path.join(out, name + "_tracker.npz"))["joint_pos"]
            src = np.deg2rad(np.loadtxt(bones, delimiter=",", skiprows=1, ndmin=2)[:, 7:])
            n = len(src)
            s = np.arange(0.0, (n - 1) / 120.0, 1.0 / 50.0) * 120.0  # source frame of each time
            want = np.stack([np.interp(s, np.arange(n), src[:, j]) for j in range(29)], axis=1)
            check_equal(got["tracker"].shape, want.shape, name + ": joint_pos shape")
            dw = np.abs(got["tracker"] - want).max()
            de = np.abs(got["tracker"] - got["tracker,csv"]).max()
            check(dw <= 1e-5 and de <= 1e-5, "%s: joint_pos %.2e rad from the file's angles, "
                  "%.2e from the solved rotations'", name, dw, de)
            log("%s: %d rows -> %d tracker frames, joint_pos within %.1e rad of the file's, "
                "%.1e of the solved rotations'" % (name, n, len(want), dw, de))
    finally:
        shutil.rmtree(tmp)


@R.test
def test_line_endings_and_bom(d):
    """CRLF line ends (Python's csv.writer), a UTF-8 byte order mark, spaces around fields
    and blank lines read as the plain file does"""
    tmp = tempfile.mkdtemp()
    try:
        rows = kimodo_to_bones(np.tile(base_row(), (8, 1)))
        rows[:, 0] = np.arange(8)
        rows[:, 9] = np.linspace(-30, 30, 8)
        write_bones(os.path.join(tmp, "plain.csv"), rows)
        write_bones(os.path.join(tmp, "crlf.csv"), rows, newline="\r\n", bom=True)
        with open(os.path.join(tmp, "plain.csv")) as f:
            lines = f.read().splitlines()
        with open(os.path.join(tmp, "spaced.csv"), "w") as f:
            f.write("\n".join([lines[0]] + [" " + l.replace(",", " , ") + " \n" for l in lines[1:]]))
        outs = []
        for n in ("plain", "crlf", "spaced"):
            r = convert("-o", os.path.join(tmp, "o_" + n), "--to", "csv", "--source-fps", "30",
                        os.path.join(tmp, n + ".csv"))
            check(r.rc == 0, "%s: %s", n, r.err)
            with open(os.path.join(tmp, "o_" + n, n + ".csv"), "rb") as f:
                outs.append(f.read())
        check(outs[0] == outs[1] == outs[2], "CRLF/BOM or spaces changed what was read")
        check_equal(len(read_kimodo(os.path.join(tmp, "o_plain", "plain.csv"))), 8, "rows")
    finally:
        shutil.rmtree(tmp)


# ---- refused ------------------------------------------------------------------------------

def base_row():
    """One Kimodo-layout row: standing, turned 30 degrees, a few hinges bent."""
    q = Rotation.from_euler("xyz", [2.0, -3.0, 30.0], degrees=True).as_quat()
    row = np.zeros(36)
    row[:3] = [0.1, -0.2, 0.78]
    row[3:7] = [q[3], q[0], q[1], q[2]]
    row[7:] = np.linspace(-0.4, 0.4, 29)
    return row


def bad_files():
    """(name, file text, what the message must hold)"""
    rows = kimodo_to_bones(np.tile(base_row(), (5, 1)))
    good = [",".join(HEADER)] + [",".join(["%d" % r[0]] + ["%.9g" % v for v in r[1:]])
                                 for r in rows]

    def edit(line, col, value):
        out = list(good)
        f = out[line - 1].split(",")
        f[col - 1] = value
        out[line - 1] = ",".join(f)
        return "\n".join(out) + "\n"

    def drop_col(line, col):
        out = list(good)
        f = out[line - 1].split(",")
        del f[col - 1]
        out[line - 1] = ",".join(f)
        return "\n".join(out) + "\n"

    text = "\n".join(good) + "\n"
    yield "dof suffix missing", edit(1, 8, "left_hip_pitch_joint"), "line 1, column 8"
    yield "wrong root name", edit(1, 5, "root_rotX"), "line 1, column 5"
    yield "hinges out of order", edit(1, 11, "right_knee_joint_dof"), "line 1, column 11"
    yield "header short", drop_col(1, 36), "line 1: 35 columns"
    yield "header long", text.replace(good[0], good[0] + ",extra", 1), "line 1: more than 36"
    yield "Frame from 1", "\n".join([good[0]] + [l.replace(str(i) + ",", str(i + 1) + ",", 1)
                                                 for i, l in enumerate(good[1:])]) + "\n", \
        "line 2, column 1 (Frame)"
    yield "Frame skips", edit(4, 1, "3"), "line 4, column 1 (Frame)"
    yield "Frame repeats", edit(5, 1, "2"), "line 5, column 1 (Frame)"
    yield "Frame not whole", edit(3, 1, "1.5"), "line 3, column 1 (Frame)"
    yield "root in metres?", edit(3, 3, "2e6"), "line 3, column 3 (root_translateY)"
    yield "euler past a turn", edit(2, 7, "400"), "line 2, column 7 (root_rotateZ)"
    yield "hinge past a turn", edit(6, 20, "-720"), "line 6, column 20 (waist_yaw_joint_dof)"
    yield "hex number", edit(2, 9, "0x10"), "line 2, column 9 (left_hip_roll_joint_dof)"
    yield "nan", edit(3, 2, "nan"), "line 3, column 2 (root_translateX)"
    yield "inf", edit(3, 6, "inf"), "line 3, column 6 (root_rotateY)"
    yield "empty field", edit(4, 12, ""), "line 4, column 12"
    yield "row short", drop_col(5, 30), "line 5: 35 columns"
    yield "row long", text.replace(good[2], good[2] + ",1", 1), "line 3: more than 36"
    yield "NUL byte", text.replace(good[3], good[3][:20] + "\0" + good[3][21:], 1), "line 4"
    yield "no rows", good[0] + "\n", "no rows"


@R.test
def test_refusals(d):
    """a bad header, Frame column, unit or number is refused naming the line (and column),
    and nothing is written"""
    tmp = tempfile.mkdtemp()
    try:
        n = 0
        for i, (what, text, want) in enumerate(bad_files()):
            path = os.path.join(tmp, "bad%02d.csv" % i)
            with open(path, "w", newline="") as f:
                f.write(text)
            out = os.path.join(tmp, "out%02d" % i)
            for to in ("npz,csv", "tracker"):  # the tracker's reading refuses alike
                r = convert("-o", out, "--to", to, path)
                check(r.rc != 0, "%s: accepted (--to %s)", what, to)
                check(want in r.err, "%s: message %r lacks %r", what, r.err.strip(), want)
                check(os.path.basename(path) in r.err, "%s: message does not name the file",
                      what)
                check(not os.path.exists(out) or not os.listdir(out), "%s: files written", what)
            n += 1
        log("%d bad files refused" % n)
    finally:
        shutil.rmtree(tmp)


if __name__ == "__main__":
    raise SystemExit(R.run_with_daemon())
