#!/usr/bin/env python3
"""Hostile reader inputs (allocation bombs, bad member names, extreme rates, lenient
numbers) given to `convert --max-input 64M` under /usr/bin/time -v: refused (exit 2, the
file named) or converted, with peak RSS below --max-input + 64 MiB; a refused file leaves no
output and no temporary, a converted one no temporary. Then `push --each` of the 612 KB one-value BVH, bounded the same
way in the client.

The generators (make_cases) are shared with tests/soak/soak.py, which converts them under
load. Each reader accounts what it will allocate (frames x joints x arrays, the resampled
frames and the export's working set included) against the one --max-input budget before
allocating, so the bound holds for files that fit as for those that do not."""
import io
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile

import numpy as np

import kxtest
from kxtest import check, log

R = kxtest.Runner("test_hostile_memory")

CAP = 64 << 20           # --max-input
SLACK = 64 << 20         # what the acceptance allows above it
TEXT_CAP = 256 << 20     # the most a text file may have


def soma_bvh_text(tmp):
    ex = kxtest.example_path([e for e in kxtest.examples() if e.startswith("soma")][0])
    out = os.path.join(tmp, "bvh_src")
    r = kxtest.run_cli(["convert", "-o", out, "--to", "bvh", ex])
    check(r.rc == 0, "making a BVH: %s", r.err)
    return open(os.path.join(out, "motion.bvh")).read()


def g1_csv_text(tmp):
    ex = kxtest.example_path([e for e in kxtest.examples() if e.startswith("g1")][0])
    out = os.path.join(tmp, "csv_src")
    r = kxtest.run_cli(["convert", "-o", out, "--to", "csv", ex])
    check(r.rc == 0, "making a CSV: %s", r.err)
    return open(os.path.join(out, "motion.csv")).read()


def one_value_bvh(bvh, frames):
    """CHANNELS 0 on every joint but the root's one rotation: one number a frame."""
    head = bvh[:bvh.index("MOTION")].split("\n")
    first = True
    for i, l in enumerate(head):
        if "CHANNELS" in l:
            head[i] = l[:l.index("CHANNELS")] + ("CHANNELS 1 Zrotation" if first else "CHANNELS 0")
            first = False
    return ("\n".join(head) + "MOTION\nFrames: %d\nFrame Time: 0.033333\n" % frames
            + "0\n" * frames)


def with_line(text, prefix, new):
    return "\n".join(new if l.startswith(prefix) else l for l in text.split("\n"))


def write(path, data):
    with open(path, "wb" if isinstance(data, bytes) else "w") as f:
        f.write(data)
    return path


def amass(path, rate=None, frames=None):
    with np.load(os.path.join(kxtest.DATA, "amass", "smplx_synth_amass.npz")) as z:
        a = {k: z[k] for k in z.files}
    if rate is not None:
        a["mocap_frame_rate"] = np.array(rate, np.float64)
    if frames is not None:
        for k, v in list(a.items()):
            if v.ndim >= 1 and len(v) == 120:
                a[k] = np.resize(v, (frames,) + v.shape[1:])
    np.savez_compressed(path, **a)
    return path


def kimodo_npz(path, frames, compress=True):
    """The first SOMA example stretched to `frames` frames (repeated)."""
    base = kxtest.load_example([e for e in kxtest.examples() if e.startswith("soma")][0])
    a = {k: (np.resize(v, (frames,) + v.shape[1:]) if v.ndim >= 1 and len(v) == 150 else v)
         for k, v in base.items()}
    (np.savez_compressed if compress else np.savez)(path, **a)
    return path


def bad_member(path, member):
    base = kxtest.load_example(kxtest.examples()[0])
    np.savez(path, **base)
    b = io.BytesIO()
    np.lib.format.write_array(b, np.zeros(3, "<f4"))
    with zipfile.ZipFile(path, "a") as z:
        z.writestr(member, b.getvalue())
    return path


def make_cases(tmp):
    """(name, convert arguments, the words a refusal must hold or None when the file may
    convert). Files are written under tmp."""
    bvh, csv = soma_bvh_text(tmp), g1_csv_text(tmp)
    p = lambda n: os.path.join(tmp, n)
    frames = [l for l in bvh.split("\n") if l.startswith("Frames:")][0]
    cases = [
        ("one-value BVH, 300k frames (612 KB)", [write(p("ov300k.bvh"), one_value_bvh(bvh, 300000))],
         "input limit"),
        ("one-value BVH, 1M frames (2 MB)", [write(p("ov1m.bvh"), one_value_bvh(bvh, 1000000))],
         "input limit"),
        ("one-value BVH, 10M frames (20 MB)",
         [write(p("ov10m.bvh"), one_value_bvh(bvh, 10000000))], "input limit"),
        ("BVH Frame Time 20", [write(p("ft20.bvh"), with_line(bvh, "Frame Time:", "Frame Time: 20"))],
         "more than 8 times"),
        ("BVH Frame Time 1000",
         [write(p("ft1000.bvh"), with_line(bvh, "Frame Time:", "Frame Time: 1000"))],
         ("outside [0.001, 1000]", "more than 8 times")),
        ("BVH Frame Time 1e-300",
         [write(p("ft1e300.bvh"), with_line(bvh, "Frame Time:", "Frame Time: 1e-300"))],
         "outside [0.001, 1000]"),
        ("BVH joint Spine1\\0junk",
         [write(p("nul.bvh"), bvh.replace("JOINT Spine1", "JOINT Spine1\0junk", 1))], "NUL"),
        ("BVH Frames: 0x96", [write(p("hex.bvh"), bvh.replace(frames, "Frames: 0x96"))], "Frames"),
        ("BVH with a BOM", [write(p("bom.bvh"), "\ufeff" + bvh)], None),
        ("CSV of 7.2 MB", [write(p("big.csv"), csv * max(1, (7200000 // len(csv))))], None),
        ("CSV of 2.4 MB (fits)", [write(p("mid.csv"), csv * max(1, (2400000 // len(csv))))], None),
        ("CSV of 72 MB", [write(p("huge.csv"), csv * max(1, (72000000 // len(csv))))],
         "input limit"),
        ("CSV value with a NUL", [write(p("nul.csv"), csv.replace(",", ",1\0", 1))], "NUL"),
        ("CSV of hex numbers", [write(p("hex.csv"), "0x1" + csv[csv.index(","):])],
         "not a finite number"),
        ("CSV with a BOM", [write(p("bom.csv"), "\ufeff" + csv), "--source-fps", "30"], None),
        ("AMASS mocap_frame_rate 0.01", [amass(p("r001.npz"), rate=0.01)],
         ("outside [0.001, 1000]", "more than 8 times")),
        ("AMASS mocap_frame_rate 1e300", [amass(p("r1e300.npz"), rate=1e300)],
         "outside [0.001, 1000]"),
        ("AMASS mocap_frame_rate 0.05 (x600 to 30 Hz)", [amass(p("r005.npz"), rate=0.05)],
         "more than 8 times"),
        ("AMASS of 12k frames (fits)", [amass(p("mid.npz"), frames=12000)], None),
        ("AMASS at 4 Hz (x7.5 to 30 Hz, fits)", [amass(p("r4.npz"), rate=4.0)], None),
        ("AMASS of 200k frames", [amass(p("long.npz"), frames=200000)], "input limit"),
        ("Kimodo NPZ of 40k frames (inflates over the cap)", [kimodo_npz(p("k40k.npz"), 40000)],
         "input limit"),
        ("Kimodo NPZ of 4k frames (fits)", [kimodo_npz(p("k4k.npz"), 4000)], None),
        ("Kimodo NPZ of 40k frames, stored (a 58 MB file)",
         [kimodo_npz(p("k40ks.npz"), 40000, compress=False)], "input limit"),
        ("Kimodo NPZ of 12k frames, stored (a 17 MB file)",
         [kimodo_npz(p("k12ks.npz"), 12000, compress=False)], None),
        ("--fps 0.000001 --source-fps 1000000",
         ["--fps", "0.000001", "--source-fps", "1000000",
          kxtest.example_path(kxtest.examples()[0])], "outside [0.001, 1000]"),
        ("--fps 1000 from 30 Hz", ["--fps", "1000", kxtest.example_path(kxtest.examples()[0])],
         "more than 8 times"),
    ]
    for k, m in enumerate(["../../../x.npy", "/abs.npy", "a\nb.npy", "\x1b[31mred.npy",
                           "..\\..\\x.npy"]):
        cases.append(("NPZ member %r" % m, [bad_member(p("member%d.npz" % k), m)],
                      "must be 1 to 63 characters"))
    huge = write(p("huge900.bvh"), bvh)
    os.truncate(huge, 900 << 20)  # sparse: refused from its size, never read
    cases.append(("900 MB BVH (sparse)", [huge], ("the most a text file", "input limit")))
    return cases


def peak_rss(argv, timeout=300):
    """(exit status, stderr, peak RSS in bytes) of argv under /usr/bin/time -v."""
    p = subprocess.run(["/usr/bin/time", "-v"] + argv, stdout=subprocess.PIPE,
                       stderr=subprocess.PIPE, timeout=timeout)
    err = p.stderr.decode("utf-8", "replace")
    rss = [int(l.split(":")[1]) for l in err.splitlines() if "Maximum resident set size" in l]
    cut = err.find("\tCommand being timed")  # time's report follows the program's stderr
    return p.returncode, err[:cut] if cut >= 0 else err, (rss[0] << 10) if rss else -1


def files_under(root):
    return sorted(os.path.relpath(os.path.join(dp, f), root)
                  for dp, _, fs in os.walk(root) for f in fs) if os.path.isdir(root) else []


@R.test
def test_convert_bounded():
    """each hostile input: refused naming the file (or converted), peak RSS below
    --max-input + 64 MiB, nothing left behind when refused, no temporary when converted"""
    tmp = tempfile.mkdtemp()
    try:
        bad = []
        for k, (what, args, refusal) in enumerate(make_cases(tmp)):
            out = os.path.join(tmp, "out%d" % k)
            rc, err, rss = peak_rss([kxtest.CLI, "convert", "-o", out, "--to", "npz",
                                     "--max-input", str(CAP)] + args)
            failed = [l for l in err.splitlines() if l.startswith("failed:")]
            log("%-46s exit %d, peak RSS %4d MiB  %s" % (what, rc, rss >> 20,
                                                          failed[0][:110] if failed else ""))
            got = files_under(out)
            if rc != 0 or refusal is not None:
                words = (refusal,) if isinstance(refusal, str) else refusal or ()
                if rc != 2 or (words and not any(w in err for w in words)) or not failed:
                    bad.append("%s: exit %d, wanted a refusal with %r: %s"
                               % (what, rc, refusal, err[-400:]))
                if got:
                    bad.append("%s: refused but left %s" % (what, got))
            elif [f for f in got if ".kxtmp" in f]:
                bad.append("%s: temporaries left: %s" % (what, got))
            if not 0 < rss < CAP + SLACK:
                bad.append("%s: peak RSS %d MiB, over %d MiB" % (what, rss >> 20,
                                                                 (CAP + SLACK) >> 20))
        check(not bad, "%d of the cases failed:\n  %s", len(bad), "\n  ".join(bad))
    finally:
        shutil.rmtree(tmp)


@R.test
def test_tightest_cap():
    """files that convert: at the smallest --max-input they convert under (found by
    bisection to 1 MiB), peak RSS still below it + 64 MiB: what the readers, resampling and
    the export account covers what they allocate, whatever the cap"""
    tmp = tempfile.mkdtemp()
    try:
        files = [("Kimodo NPZ of 4k frames", kimodo_npz(os.path.join(tmp, "k4k.npz"), 4000)),
                 ("AMASS of 12k frames", amass(os.path.join(tmp, "a12k.npz"), frames=12000)),
                 ("AMASS of 2k frames at 4 Hz", amass(os.path.join(tmp, "a4.npz"), rate=4.0,
                                                        frames=2000)),
                 ("CSV of 2.4 MB", write(os.path.join(tmp, "m.csv"), g1_csv_text(tmp) * 40))]
        for what, path in files:
            lo, hi, at_hi = 1 << 20, 256 << 20, None
            while hi - lo > (1 << 20):
                mid = (lo + hi) // 2
                out = os.path.join(tmp, "out%d" % mid)
                rc, err, rss = peak_rss([kxtest.CLI, "convert", "-o", out, "--to", "npz",
                                         "--max-input", str(mid), path])
                shutil.rmtree(out, ignore_errors=True)
                check(rc in (0, 2), "%s at %d: exit %d: %s", what, mid, rc, err)
                if rc == 0:
                    hi, at_hi = mid, rss
                else:
                    check("input limit" in err, "%s at %d: %s", what, mid, err)
                    lo = mid
            check(at_hi is not None, "%s: did not convert under 256 MiB", what)
            log("%-26s converts from --max-input %3d MiB; peak RSS there %3d MiB" % (
                what, hi >> 20, at_hi >> 20))
            check(at_hi < hi + SLACK, "%s: peak RSS %d MiB at --max-input %d MiB", what,
                  at_hi >> 20, hi >> 20)
    finally:
        shutil.rmtree(tmp)


@R.test
def test_push_each_bounded():
    """push --each of the 612 KB one-value BVH: refused in the client within the bound,
    nothing sent"""
    tmp = tempfile.mkdtemp()
    d = kxtest.Daemon().start()
    try:
        path = write(os.path.join(tmp, "ov300k.bvh"), one_value_bvh(soma_bvh_text(tmp), 300000))
        rc, err, rss = peak_rss([kxtest.CLI, "push", "--socket", d.sock_path, "--each",
                                 "--max-input", str(CAP), "-o", "each", path])
        log("push --each: exit %d, peak RSS %d MiB: %s" % (rc, rss >> 20, err.strip()[-200:]))
        check(rc == 2 and path in err and "input limit" in err, "exit %d: %s", rc, err)
        check(0 < rss < CAP + SLACK, "peak RSS %d MiB", rss >> 20)
        check(not files_under(d.path("each")), "written: %s", files_under(d.path("each")))
        d.stop()
    finally:
        d.kill()
        shutil.rmtree(tmp)


if __name__ == "__main__":
    sys.exit(R.run())
