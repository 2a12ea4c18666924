#!/usr/bin/env python3
"""Hostile files given to convert (and push --each): refused with a message, never copied
into what is written, nothing partial left.

- NPZ member names a daemon request could not use (paths, control characters, escape
  sequences) are refused by the same rule, not copied into the NPZ written.
- Frame rates that used to overflow a double-to-int cast in resampling (a BVH Frame Time of
  1e-300, --fps 0.000001 with --source-fps 1000000) and rates outside the daemon's
  [0.001, 1000] are refused by the engine itself, for the CLI as for the daemon; so is
  resampling to more than 8 times the source's frames.
"""
import os
import shutil
import sys
import tempfile
import zipfile

import numpy as np

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_hostile_files")


def convert(*args):
    return kxtest.run_cli(["convert"] + list(args))


def files_under(root):
    return sorted(os.path.relpath(os.path.join(dp, f), root)
                  for dp, _, fs in os.walk(root) for f in fs)


def npz_with_member(path, base, member):
    """The example's arrays plus one extra member named `member` (written raw, as a
    hand-made zip can name it anything)."""
    np.savez(path, **base)
    with zipfile.ZipFile(path, "a") as z:
        import io
        b = io.BytesIO()
        np.lib.format.write_array(b, np.zeros(3, "<f4"))
        z.writestr(member, b.getvalue())


@R.test
def test_member_names_refused():
    """members named ../../../x.npy, /abs.npy, a\\nb.npy, ESC[31mred.npy, ..\\..\\x.npy are
    refused by convert (the daemon's array-name rule) and nothing is written"""
    tmp = tempfile.mkdtemp()
    try:
        base = kxtest.load_example(kxtest.examples()[0])
        for k, member in enumerate(["../../../x.npy", "/abs.npy", "a\nb.npy",
                                    "\x1b[31mred.npy", "..\\..\\x.npy", "sp ace.npy"]):
            src = os.path.join(tmp, "in%d.npz" % k)
            npz_with_member(src, base, member)
            out = os.path.join(tmp, "out%d" % k)
            r = convert("-o", out, "--to", "npz", src)
            check(r.rc == 2, "%r: exit %d: %s", member, r.rc, r.err)
            check("must be 1 to 63 characters of A-Z a-z 0-9 _ . -" in r.err,
                  "%r: message: %s", member, r.err)
            check("\x1b" not in r.err, "%r: a raw escape reached the terminal", member)
            got = files_under(out) if os.path.isdir(out) else []
            check(not [f for f in got if not f.startswith(".")], "%r: wrote %s", member, got)
        log("6 hostile member names refused, nothing written")
    finally:
        shutil.rmtree(tmp)


@R.test
def test_rates_refused_cleanly():
    """rates that overflowed resampling or lie outside [0.001, 1000] are refused by the
    engine (no undefined behaviour under the sanitizers: the process exits normally)"""
    tmp = tempfile.mkdtemp()
    try:
        ex = kxtest.example_path([e for e in kxtest.examples() if e.startswith("soma")][0])
        bvh_dir = os.path.join(tmp, "bvh")
        r = convert("-o", bvh_dir, "--to", "bvh", ex)
        check(r.rc == 0, "making a BVH: %s", r.err)
        bvh = os.path.join(bvh_dir, "motion.bvh")
        text = open(bvh).read()
        cases = []
        for ft in ("1e-300", "1000000", "20"):
            p = os.path.join(tmp, "ft_%s.bvh" % ft)
            with open(p, "w") as f:
                f.write("\n".join("Frame Time: " + ft if l.startswith("Frame Time:") else l
                                  for l in text.split("\n")))
            cases.append(("Frame Time " + ft, [p]))
        cases.append(("--fps 0.000001 --source-fps 1000000",
                      ["--fps", "0.000001", "--source-fps", "1000000", ex]))
        cases.append(("--fps 1000 from 30 Hz (over 8x)", ["--fps", "1000", ex]))
        for what, args in cases:
            out = os.path.join(tmp, "out_" + str(len(os.listdir(tmp))))
            r = convert("-o", out, "--to", "npz", *args)
            log("%s: exit %d: %s" % (what, r.rc, r.err.strip().splitlines()[-1]))
            check(r.rc == 2, "%s: exit %d: %s", what, r.rc, r.err)
            check("outside [0.001, 1000]" in r.err or "more than 8 times" in r.err,
                  "%s: message: %s", what, r.err)
            got = files_under(out) if os.path.isdir(out) else []
            check(not [f for f in got if not f.startswith(".")], "%s: wrote %s", what, got)
    finally:
        shutil.rmtree(tmp)


@R.test
def test_folder_walk():
    """a folder with `ln -s . loop` and a second loop, a dangling link, a FIFO, a link to
    /dev/zero and an unreadable folder: each real file converted once, every skipped entry
    reported with why, the unreadable folder one failure among the others (run as nobody:
    root reads any folder)"""
    tmp = tempfile.mkdtemp()
    try:
        os.chmod(tmp, 0o755)
        src = os.path.join(tmp, "in")
        os.makedirs(os.path.join(src, "sub"))
        ex = kxtest.example_path(kxtest.examples()[0])
        shutil.copy(ex, os.path.join(src, "a.npz"))
        shutil.copy(ex, os.path.join(src, "sub", "b.npz"))
        os.symlink(".", os.path.join(src, "loop"))
        os.symlink("..", os.path.join(src, "sub", "up"))
        os.symlink("nowhere.npz", os.path.join(src, "dangle.npz"))
        os.mkfifo(os.path.join(src, "fifo.npz"))
        os.symlink("/dev/zero", os.path.join(src, "zero.npz"))
        locked = os.path.join(src, "locked")
        os.mkdir(locked)
        shutil.copy(ex, os.path.join(locked, "c.npz"))
        for dp, ds, fs in os.walk(src):
            for n in ds + fs:
                p = os.path.join(dp, n)
                if not os.path.islink(p) and not n.startswith("fifo"):
                    os.chmod(p, 0o755 if os.path.isdir(p) else 0o644)
        os.chmod(locked, 0)
        out = os.path.join(tmp, "out")
        os.mkdir(out)
        os.chmod(out, 0o777)
        setpriv = shutil.which("setpriv")
        check(setpriv is not None, "setpriv (util-linux) is not installed")
        import subprocess
        cli = os.path.join(tmp, "kimodo-export")  # where nobody can run it, whatever the clone's
        shutil.copy(kxtest.CLI, cli)
        os.chmod(cli, 0o755)
        argv = [setpriv, "--reuid", "65534", "--regid", "65534", "--clear-groups", cli,
                "convert", "-o", os.path.join(out, "o"), "--to", "npz", src]
        p = subprocess.run(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, timeout=60)
        err = p.stderr.decode()
        log("exit %d:\n      %s" % (p.returncode, err.strip().replace("\n", "\n      ")))
        check_equal(p.returncode, 2, "exit status (the unreadable folder failed)")
        check_equal(files_under(os.path.join(out, "o")), ["a.npz", "sub/b.npz"], "files")
        for what in ("dangle.npz: a link to nothing", "fifo.npz: a FIFO", "loop: a folder already",
                     "up: a folder already", "zero.npz: a device",
                     "failed: %s: cannot read the folder: Permission denied" % locked,
                     "converted 2, skipped 0, failed 1"):
            check(what in err, "stderr lacks %r", what)
    finally:
        for dp, ds, _ in os.walk(tmp):
            for n in ds:
                try:
                    os.chmod(os.path.join(dp, n), 0o755)
                except OSError:
                    pass
        shutil.rmtree(tmp, ignore_errors=True)


def soma_bvh_text(tmp):
    ex = kxtest.example_path([e for e in kxtest.examples() if e.startswith("soma")][0])
    out = os.path.join(tmp, "bvh_src")
    r = convert("-o", out, "--to", "bvh", ex)
    check(r.rc == 0, "making a BVH: %s", r.err)
    return open(os.path.join(out, "motion.bvh")).read()


def g1_csv_text(tmp):
    ex = kxtest.example_path([e for e in kxtest.examples() if e.startswith("g1")][0])
    out = os.path.join(tmp, "csv_src")
    r = convert("-o", out, "--to", "csv", ex)
    check(r.rc == 0, "making a CSV: %s", r.err)
    return open(os.path.join(out, "motion.csv")).read()


@R.test
def test_strict_text():
    """a joint name with a NUL, a CSV value with a NUL, Frames: 0x96 and an infinite value
    are refused naming the line; a CSV with a UTF-8 BOM keeps its first row"""
    tmp = tempfile.mkdtemp()
    try:
        bvh, csv = soma_bvh_text(tmp), g1_csv_text(tmp)
        frames = [l for l in bvh.split("\n") if l.startswith("Frames:")][0]
        cases = [("nul_name.bvh", bvh.replace("JOINT Spine1", "JOINT Spine1\0junk", 1),
                  "a NUL byte"),
                 ("hex.bvh", bvh.replace(frames, "Frames: 0x96"), "Frames"),
                 ("nul.csv", csv.replace(",", ",1\0", 1), "a NUL byte"),
                 ("inf.csv", "inf" + csv[csv.index(","):], "not a finite number"),
                 ("bad_first.csv", csv.replace(",", ",x", 1), "not a finite number")]
        for name, text, want in cases:
            p = os.path.join(tmp, name)
            with open(p, "w") as f:
                f.write(text)
            r = convert("-o", os.path.join(tmp, "o_" + name), "--to", "npz", p)
            log("%s: exit %d: %s" % (name, r.rc, r.err.strip().splitlines()[-1]))
            check(r.rc == 2 and want in r.err and "line " in r.err, "%s: %d %s", name, r.rc,
                  r.err)
        bom = os.path.join(tmp, "bom.csv")
        with open(bom, "w", encoding="utf-8-sig") as f:
            f.write(csv)
        plain = os.path.join(tmp, "plain.csv")
        with open(plain, "w") as f:
            f.write(csv)
        rows = []
        for p in (bom, plain):
            out = os.path.join(tmp, "o_" + os.path.basename(p))
            r = convert("-o", out, "--to", "npz", "--source-fps", "30", p)
            check(r.rc == 0, "%s: %s", p, r.err)
            with np.load(os.path.join(out, os.path.basename(p)[:-4] + ".npz")) as z:
                rows.append(len(z["root_positions"]))
        check_equal(rows[0], rows[1], "frames of the CSV with a BOM")
    finally:
        shutil.rmtree(tmp)


def peak_rss_kib(argv):
    """Runs argv under /usr/bin/time -v; (exit status, stderr, peak RSS in KiB)."""
    import subprocess
    # in an ASan build, freed blocks stay resident in its quarantine (256 MiB by default):
    # held to 16 MiB, as the soak does, so what is measured is what the CLI holds
    env = dict(os.environ)
    env["ASAN_OPTIONS"] = (env.get("ASAN_OPTIONS", "") + ":quarantine_size_mb=16").lstrip(":")
    p = subprocess.run(["/usr/bin/time", "-v"] + argv, stdout=subprocess.PIPE,
                       stderr=subprocess.PIPE, timeout=120, env=env)
    err = p.stderr.decode("utf-8", "replace")
    rss = [int(l.split(":")[1]) for l in err.splitlines() if "Maximum resident set size" in l]
    return p.returncode, err, rss[0] if rss else -1


@R.test
def test_reader_allocation_bounded():
    """a BVH with one value a frame (CHANNELS 0 on all but one joint) and 300k frames, and
    a 900 MB sparse BVH, are refused before they are allocated or read: peak RSS below
    --max-input + 64 MiB, no file written"""
    tmp = tempfile.mkdtemp()
    try:
        bvh = soma_bvh_text(tmp)
        head = bvh[:bvh.index("MOTION")]
        lines = head.split("\n")
        first = True
        for i, l in enumerate(lines):
            if "CHANNELS" in l:
                lines[i] = l[:l.index("CHANNELS")] + ("CHANNELS 1 Zrotation" if first
                                                      else "CHANNELS 0")
                first = False
        n = 300000
        sparse_frames = os.path.join(tmp, "one_value.bvh")
        with open(sparse_frames, "w") as f:
            f.write("\n".join(lines) + "MOTION\nFrames: %d\nFrame Time: 0.033333\n" % n)
            f.write("0\n" * n)
        big = os.path.join(tmp, "huge.bvh")
        with open(big, "w") as f:
            f.write(bvh)
        os.truncate(big, 900 << 20)
        cap = 64 << 20
        for path, want, limit in ((sparse_frames, "over the", cap),
                                  (big, "the most a text file", 512 << 20)):
            out = os.path.join(tmp, "o_" + os.path.basename(path))
            rc, err, rss = peak_rss_kib([kxtest.CLI, "convert", "-o", out, "--to", "npz",
                                         "--max-input", str(limit), path])
            log("%s (%d KB): exit %d, peak RSS %d KiB: %s" % (
                os.path.basename(path), os.path.getsize(path) >> 10, rc, rss,
                [l for l in err.splitlines() if l.startswith("failed")][:1]))
            check(rc == 2 and want in err, "%s: %d %s", path, rc, err[-600:])
            check(0 < rss < (cap >> 10) + 64 * 1024, "%s: peak RSS %d KiB", path, rss)
            got = files_under(out) if os.path.isdir(out) else []
            check(not [f for f in got if not f.startswith(".")], "%s: wrote %s", path, got)
    finally:
        shutil.rmtree(tmp)


@R.test
def test_max_input_shared_across_jobs():
    """two NPZ files of 30 MB inflated each, --max-input 80M: the cap bounds what the jobs hold
    at once. Each file holds its 30 MB inflated, then the 30 MB its motion copies while it
    is built (both taken of the cap before they are allocated, given back when the file is
    done). With --jobs 1 both convert, one after the other; with --jobs 2 a file that would
    take the cap past 80M while the other is held is refused naming the input limit, and
    peak RSS stays under the cap + 64 MiB either way"""
    tmp = tempfile.mkdtemp()
    try:
        base = kxtest.load_example(kxtest.examples()[0])
        for k in range(2):
            a = dict(base)
            a["pad"] = np.zeros(30 << 20, np.uint8)
            np.savez_compressed(os.path.join(tmp, "big%d.npz" % k), **a)
        for jobs in ("1", "2"):
            out = os.path.join(tmp, "out" + jobs)
            rc, err, rss = peak_rss_kib([kxtest.CLI, "convert", "-o", out, "--to", "npz",
                                         "--jobs", jobs, "--keep-going", "--max-input", "80M",
                                         os.path.join(tmp, "big0.npz"),
                                         os.path.join(tmp, "big1.npz")])
            err = err[:err.find("\tCommand being timed")]
            log("--jobs %s: %s; peak RSS %d MiB" % (jobs, err.strip(), rss >> 10))
            failed = [l for l in err.splitlines() if l.startswith("failed: ")]
            if jobs == "1":
                check_equal(rc, 0, "exit status, --jobs 1: %s" % err)
            else:
                check(rc in (0, 2) and len(failed) <= 2, "--jobs 2: %d %s", rc, err)
            check(all("input limit" in l for l in failed),
                  "a refusal does not name the input limit: %s", err)
            check_equal(len([f for f in files_under(out) if not f.startswith(".")]),
                        2 - len(failed), "files")
            check(0 < rss < (80 + 64) << 10, "peak RSS %d KiB", rss)
    finally:
        shutil.rmtree(tmp)


@R.test
def test_nested_roots():
    """a daemon on ROOT: convert -o ROOT/sub and convert -o (ROOT's parent) are refused at
    start naming the root they meet, and nothing of the daemon's is deleted"""
    d = kxtest.Daemon().start()
    try:
        sub = d.path("sub")
        os.makedirs(sub, exist_ok=True)
        live = os.path.join(sub, ".kxtmp-1-2-live")  # as a running export's temporary
        open(live, "w").close()
        ex = kxtest.example_path(kxtest.examples()[0])
        r = convert("-o", sub, "--to", "npz", ex)
        check(r.rc == 1 and "lies inside '%s'" % os.path.realpath(d.root) in r.err,
              "convert inside the daemon's root: %d %s", r.rc, r.err)
        r = convert("-o", os.path.dirname(d.root), "--to", "npz", ex)
        check(r.rc == 1 and "or a folder below it" in r.err,
              "convert around the daemon's root: %d %s", r.rc, r.err)
        check(os.path.exists(live), "the daemon's temporary was deleted")
        os.unlink(live)
        with d.connect() as c:
            check(c.request({"op": "ping"}).get("ok") is True, "the daemon stopped answering")
        d.stop()
    finally:
        d.kill()


@R.test
def test_terminal_escaping():
    """a file whose name holds ESC and a newline fails on one line of stderr, escaped"""
    tmp = tempfile.mkdtemp()
    try:
        bad = os.path.join(tmp, "bad\x1b[31m\nname.npz")
        with open(bad, "wb") as f:
            f.write(b"not a zip at all")
        r = convert("-o", os.path.join(tmp, "out"), "--to", "npz", bad)
        check(r.rc == 2, "exit %d", r.rc)
        check("\x1b" not in r.err, "a raw ESC reached the terminal: %r", r.err)
        failed = [l for l in r.err.splitlines() if l.startswith("failed: ")]
        check(len(failed) == 1 and "bad\\x1b[31m\\x0aname.npz" in failed[0],
              "the failed line: %r", r.err)
    finally:
        shutil.rmtree(tmp)


@R.test
def test_log_escaping():
    """ids and stems with ESC, VT, BEL, a C1 control and U+2028 reach the daemon's text log
    escaped (\\x1b, \\u2028), never raw; the JSON log stays one JSON object a line"""
    import json as _json
    for fmt in ("text", "json"):
        d = kxtest.Daemon(args=["--log-format", fmt]).start()
        try:
            hostile = "a\x1b[31mb\x0bc\x07d\u0085e\u2028f"
            with d.connect() as c:
                r = c.request({"op": "ping", "id": hostile})
                check(r.get("ok") is True, "ping: %r", r)
                r = c.request({"op": "export", "id": hostile, "output": "x" + hostile,
                               "skeleton": "somaskel30", "arrays": {}})
                check(r.get("ok") is False, "export: %r", r)
            kxtest.wait_for(lambda: "x" in d.log() and d.log().count("\n") >= 3, "log lines")
            raw = d.log()
            d.stop()
            for bad in ("\x1b", "\x0b", "\x07", "\u0085", "\u2028"):
                check(bad not in raw, "%s log: a raw %r", fmt, bad)
            if fmt == "text":
                check("\\x1b" in raw and "\\u2028" in raw, "text log: no escapes: %r",
                      raw[-400:])
            else:
                for line in raw.splitlines():
                    if line.strip():
                        _json.loads(line)  # every line one JSON object
            log("%s log: %d lines, no raw control characters" % (fmt, len(raw.splitlines())))
        finally:
            d.kill()


if __name__ == "__main__":
    sys.exit(R.run())
