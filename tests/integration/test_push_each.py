"""kimodo-export push --each against a live daemon: the four SOMA examples (different
lengths) in one command give four stems, the same files a plain push gives; files of every
format and skeleton in one command; format flags from the table on push; a corrupt file
stops the run (or not, with --keep-going) with its error named; a file over the daemon's
--max-payload is refused before it is sent, and one over --max-header (the daemon refuses the
frame and closes) is named too_large while the files after it go on a new connection."""
import os
import shutil
import sys
import tempfile

import numpy as np

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_push_each")
AMASS = os.path.join(kxtest.DATA, "amass", "smplx_synth_amass.npz")


def soma():
    return [e for e in kxtest.examples() if e.startswith("soma")]


def copies(names):
    """The examples as NAME.npz in a fresh folder."""
    tmp = tempfile.mkdtemp()
    for n in names:
        shutil.copy(kxtest.example_path(n), os.path.join(tmp, n + ".npz"))
    return tmp


def push(d, *args):
    return kxtest.run_cli(["push", "--socket", d.sock_path] + list(args))


@R.test
def test_four_soma_examples(d):
    """the four SOMA examples of different lengths: four stems, as a plain push writes them"""
    names = soma()
    lengths = [len(kxtest.load_example(n)["posed_joints"]) for n in names]
    log("frames: %s" % dict(zip(names, lengths)))
    check(len(set(lengths)) > 1, "the examples have one length")
    tmp = copies(names)
    r = push(d, "--each", "-o", "each", "--formats", "npz,bvh",
             *[os.path.join(tmp, n + ".npz") for n in names])
    check(r.rc == 0, "push --each exited %d: %s", r.rc, r.err)
    want = sorted("each/%s.%s" % (n, x) for n in names for x in ("npz", "bvh"))
    check_equal(sorted(r.lines()), want, "paths")
    check("pushed 4, skipped 0, failed 0" in r.err, "summary: %s", r.err)
    for n in names:
        p = push(d, "--skeleton", kxtest.skeleton_of(n), "-o", "plain/" + n, "--formats",
                 "npz,bvh", os.path.join(tmp, n + ".npz"))
        check(p.rc == 0, "plain push: %s", p.err)
        same = open(d.path("each/%s.bvh" % n), "rb").read() == open(d.path("plain/%s.bvh" % n), "rb").read()
        check(same, "%s: BVH differs from a plain push's", n)
        kxtest.check_npz(d.path("each/%s.npz" % n),
                         kxtest.expected_npz(kxtest.load_example(n), kxtest.skeleton_of(n)))
    shutil.rmtree(tmp)


@R.test
def test_every_format(d):
    """NPZ of each skeleton, a BVH, a CSV and an AMASS file in one command, --complete sent"""
    tmp = tempfile.mkdtemp()
    # a BVH and a CSV as Kimodo writes them, made from the examples by convert
    r = kxtest.run_cli(["convert", "-o", tmp, "--to", "bvh", "--output", "src_bvh",
                        kxtest.example_path(soma()[1])])
    check(r.rc == 0, "convert: %s", r.err)
    r = kxtest.run_cli(["convert", "-o", tmp, "--to", "csv", "--output", "src_csv",
                        kxtest.example_path("g1-03_full_body_keyframes")])
    check(r.rc == 0, "convert: %s", r.err)
    files = [kxtest.example_path(e) for e in ("g1-01_single_text_prompt", soma()[0])]
    files += [os.path.join(tmp, "src_bvh.bvh"), os.path.join(tmp, "src_csv.csv"), AMASS]
    inputs = []
    for i, f in enumerate(files):
        inputs.append(os.path.join(tmp, "f%d%s" % (i, os.path.splitext(f)[1])))
        shutil.copy(f, inputs[-1])
    r = push(d, "--each", "-o", "mixed", "--complete", "--formats", "npz", *inputs)
    check(r.rc == 0, "exit %d: %s", r.rc, r.err)
    check_equal(sorted(r.lines()), ["mixed/f%d.npz" % i for i in range(5)], "paths")
    for i in range(5):
        with np.load(d.path("mixed/f%d.npz" % i)) as z:
            check("smooth_root_pos" in z.files and "foot_contacts" in z.files,
                  "f%d: derived fields missing: %s", i, z.files)
    shutil.rmtree(tmp)


@R.test
def test_format_flags(d):
    """push takes the format table's options as flags: --csv-header, --csv-quat xyzw"""
    g1 = kxtest.example_path("g1-01_single_text_prompt")
    r = push(d, "--skeleton", "g1skel34", "-o", "flags/g1", "--formats", "csv", "--csv-header",
             "--csv-quat", "xyzw", g1)
    check(r.rc == 0, "exit %d: %s", r.rc, r.err)
    first = open(d.path("flags/g1.csv")).readline().strip().split(",")
    check_equal(first[3:7], ["root_qx", "root_qy", "root_qz", "root_qw"], "header")
    r = push(d, "--skeleton", "g1skel34", "-o", "flags/bad", "--csv-quat", "zyxw", g1)
    check(r.rc == 1 and "--csv-quat" in r.err and "zyxw" in r.err, "bad value: %s", r.err)


@R.test
def test_import_flags(d):
    """push --each reads files as convert does: --csv-xyzw, --g1-projection both ways"""
    g1 = kxtest.example_path("g1-01_single_text_prompt")
    tmp = tempfile.mkdtemp()
    for stem, flags in (("wxyz", []), ("xyzw", ["--csv-quat", "xyzw"]),
                        ("exact", ["--g1-projection", "exact"])):
        r = kxtest.run_cli(["convert", "-o", tmp, "--to", "csv", "--output", stem] + flags + [g1])
        check(r.rc == 0, "convert %s: %s", stem, r.err)
    r = push(d, "--each", "-o", "imp", "--formats", "csv", os.path.join(tmp, "wxyz.csv"))
    check(r.rc == 0, "exit %d: %s", r.rc, r.err)
    r = push(d, "--each", "-o", "imp_xyzw", "--formats", "csv", "--csv-xyzw",
             os.path.join(tmp, "xyzw.csv"))
    check(r.rc == 0, "--csv-xyzw: exit %d: %s", r.rc, r.err)
    r = push(d, "--each", "-o", "imp_exact", "--formats", "csv", "--g1-projection", "exact",
             os.path.join(tmp, "exact.csv"))
    check(r.rc == 0, "--g1-projection exact: exit %d: %s", r.rc, r.err)
    src = np.loadtxt(os.path.join(tmp, "wxyz.csv"), delimiter=",")
    for stem, name in (("imp", "wxyz"), ("imp_xyzw", "xyzw"), ("imp_exact", "exact")):
        want = np.loadtxt(os.path.join(tmp, name + ".csv"), delimiter=",")
        if name == "xyzw":  # read as xyzw, written back in Kimodo's order
            want = src
        got = np.loadtxt(d.path("%s/%s.csv" % (stem, name)), delimiter=",")
        err = np.abs(got - want).max()
        log("push --each %s: CSV back within %.2e" % (name, err))
        check(err <= 1e-5, "%s: CSV -> daemon -> CSV %.3g", name, err)
    r = push(d, "--skeleton", "g1skel34", "-o", "x", "--csv-xyzw", g1)
    check(r.rc == 1 and "--each" in r.err, "an import flag without --each: %s", r.err)
    shutil.rmtree(tmp)


@R.test
def test_failures(d):
    """a corrupt file: named with its error, exit 2; without --keep-going nothing after it"""
    names = soma()
    tmp = copies(names)
    bad = os.path.join(tmp, "%s.npz" % names[1])
    with open(bad, "wb") as f:
        f.write(b"PK\x03\x04 garbage")
    r = push(d, "--each", "-o", "fail", "--formats", "npz", tmp)
    check(r.rc == 2, "exit %d", r.rc)
    check(bad in r.err and "failed 1" in r.err, "error not named: %s", r.err)
    check_equal(sorted(r.lines()), ["fail/%s.npz" % names[0]], "written before the failure")
    r = push(d, "--each", "-o", "fail2", "--keep-going", "--formats", "npz", tmp)
    check(r.rc == 2 and "pushed 3, skipped 0, failed 1" in r.err, "keep-going: %s", r.err)
    check_equal(len(r.lines()), 3, "files written")
    check(not os.path.exists(d.path("fail2/%s.npz" % names[1])), "corrupt file written")
    shutil.rmtree(tmp)


def pushed_files(d2, sub):
    top = d2.path(sub)
    return sorted(os.listdir(top)) if os.path.isdir(top) else []


@R.test
def test_over_max_payload(d):
    """a file over --max-payload: too_large naming it and the limit, the others pushed"""
    names = soma()
    tmp = copies(names)
    big = os.path.join(tmp, "soma-05_root_path.npz")  # 300 frames: a 1.9 MB payload
    check(os.path.exists(big), "no soma-05 example")
    with kxtest.Daemon(args=["--max-payload", "1500K"]) as d2:
        r = push(d2, "--each", "--keep-going", "-o", "kg", "--formats", "npz", tmp)
        check(r.rc == 2 and "pushed 3, skipped 0, failed 1" in r.err, "keep-going: %s", r.err)
        check("%s: too_large" % big in r.err and "--max-payload of 1536000" in r.err,
              "the file and the limit not named: %s", r.err)
        check("connection closed" not in r.err, "the connection was lost: %s", r.err)
        check_equal(pushed_files(d2, "kg"), sorted(n + ".npz" for n in names if n not in big),
                    "written")
        r = push(d2, "--each", "-o", "stop", "--formats", "npz", tmp)
        check(r.rc == 2 and "%s: too_large" % big in r.err, "without --keep-going: %s", r.err)
        check_equal(pushed_files(d2, "stop"), sorted(n + ".npz" for n in names if n < "soma-05"),
                    "written before the refusal")
    shutil.rmtree(tmp)


@R.test
def test_over_max_header(d):
    """the daemon refuses a frame and closes: that file is named too_large, the next ones go
    on a new connection"""
    names = soma()
    tmp = copies(names)
    # a 200-character name makes the second file's header 665 bytes, the others' under 500
    long = os.path.join(tmp, "soma-02_" + "x" * 200 + ".npz")
    shutil.copy(kxtest.example_path(names[0]), long)
    want = sorted(n + ".npz" for n in names)
    with kxtest.Daemon(args=["--max-header", "600"]) as d2:
        r = push(d2, "--each", "--keep-going", "-o", "kg", "--formats", "npz", tmp)
        check(r.rc == 2 and "pushed 4, skipped 0, failed 1" in r.err, "keep-going: %s", r.err)
        check("%s: too_large: frame: header_len" % long in r.err, "not named: %s", r.err)
        check("connection closed" not in r.err, "connection closed: %s", r.err)
        check_equal(pushed_files(d2, "kg"), want, "written")
        r = push(d2, "--each", "-o", "stop", "--formats", "npz", tmp)
        check(r.rc == 2 and "%s: too_large" % long in r.err, "without --keep-going: %s", r.err)
        check_equal(pushed_files(d2, "stop"), [names[0] + ".npz"], "written before the refusal")
        conns = set(l.split()[2] for l in d2.log().splitlines() if "op=export" in l)
        log("connections the exports came on: %s" % sorted(conns))
        check(len(conns) >= 2, "no new connection after the refusal: %s", conns)
    shutil.rmtree(tmp)


if __name__ == "__main__":
    sys.exit(R.run_with_daemon())
