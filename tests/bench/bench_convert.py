"""Conversion rows of the benchmark (run.py part 6): kimodo-export convert in process, clips/s
for BVH -> NPZ, NPZ -> BVH, CSV -> NPZ (one file each, N files per run, --jobs 1), BONES-SEED
CSV (10 s at 120 fps, 1200 rows) -> NPZ and -> tracker with --jobs 1 and 2, and a mixed
folder with --jobs 1 and --jobs 2, beside the numpy reference of tests/tools where it does
the same work: kimodo_bvh_ref.write_reference for NPZ -> BVH, and kimodo_derive_ref's
derived fields (contacts, heading, the ADMM root smoother) for the completion step that
BVH -> NPZ and CSV -> NPZ include. Each row also gives the CPU time convert used (its
user + system time): on a machine shared with other work the wall clock measures the share
of the cores it got, the CPU time what the conversion costs.

Alone: /usr/bin/python3 tests/bench/bench_convert.py --build BUILD [--runs 3] [--clips 40]
[--only bones_seed]"""
import argparse
import os
import resource
import shutil
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
SOURCE = os.path.normpath(os.path.join(HERE, "..", ".."))
sys.path.insert(0, os.path.join(SOURCE, "tests", "tools"))

import numpy as np  # noqa: E402

import kimodo_bvh_ref  # noqa: E402
import kimodo_derive_ref  # noqa: E402
import kimodo_ref  # noqa: E402


def _median(xs):
    xs = sorted(xs)
    return xs[len(xs) // 2]


_cpu = {}  # wall seconds of a run -> its CPU seconds (user + system)
_faults = {}  # wall seconds of a run -> its page faults (minor)


def _convert(cli, out, args):
    shutil.rmtree(out, ignore_errors=True)
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    r = subprocess.run([cli, "convert", "-o", out] + args, stdout=subprocess.DEVNULL,
                       stderr=subprocess.PIPE)
    dt = time.perf_counter() - t
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise RuntimeError("convert %s: %s" % (args, r.stderr.decode()[-400:]))
    # getrusage, not os.times: microseconds, not 10 ms ticks
    _cpu[dt] = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    _faults[dt] = r1.ru_minflt - r0.ru_minflt
    return dt


def _cpu_text(t, n):
    c = _cpu.get(t)
    return "CPU %.2f s, %.0f clips per CPU-second" % (c, n / c) if c else ""


def _copies(src_files, folder, n):
    os.makedirs(folder)
    out = []
    for i in range(n):
        f = src_files[i % len(src_files)]
        out.append(os.path.join(folder, "c%03d%s" % (i, os.path.splitext(f)[1])))
        shutil.copy(f, out[-1])
    return out


def conversion_rows(build, scratch, data, runs, n):
    """[(case, clips, seconds, clips/s, reference text)]"""
    cli = os.path.join(build, "bin", "kimodo-export")
    ex = os.path.join(data, "examples")
    names = sorted(os.listdir(ex))
    soma = [os.path.join(ex, e, "motion.npz") for e in names if e.startswith("soma")]
    g1 = [os.path.join(ex, e, "motion.npz") for e in names if e.startswith("g1")]
    base = os.path.join(scratch, "convert")
    src = os.path.join(base, "src")
    os.makedirs(src)
    # BVH and CSV sources as Kimodo writes them, made by convert from the examples
    flat = {}
    for group, fmt in ((soma, "bvh"), (g1, "csv")):
        for p in group:
            stem = os.path.basename(os.path.dirname(p))
            shutil.copy(p, os.path.join(src, stem + ".npz"))
            flat.setdefault(fmt, []).append(os.path.join(src, stem + "." + fmt))
        subprocess.run([cli, "convert", "-o", src, "--to", fmt] +
                       [os.path.join(src, os.path.basename(os.path.dirname(p)) + ".npz")
                        for p in group], check=True, stderr=subprocess.DEVNULL)
    cases = [("BVH -> NPZ", flat["bvh"], "npz"), ("NPZ -> BVH", soma, "bvh"),
             ("CSV -> NPZ", flat["csv"], "npz")]
    rows = []
    for label, files, to in cases:
        folder = os.path.join(base, label.replace(" ", "").replace(">", ""))
        inputs = _copies(files, folder, n)
        t = _median([_convert(cli, os.path.join(base, "out"), ["--to", to, "--jobs", "1", folder])
                     for _ in range(runs)])
        rows.append(["%s, --jobs 1" % label, n, t, n / t, _cpu_text(t, n)])
        if label == "NPZ -> BVH":
            t_ref = _median([_time(lambda: [kimodo_bvh_ref.write_reference(
                p, os.path.join(base, "ref.bvh")) for p in inputs]) for _ in range(runs)])
            rows[-1][4] += "; kimodo_bvh_ref.write_reference %.1f clips/s (ours %.1fx)" % (
                n / t_ref, t_ref / t)
        else:
            t_ref = _median([_time(lambda: _derive_all(inputs[:len(files)], cli, base))
                             for _ in range(runs)]) * n / len(files)
            rows[-1][4] += ("; kimodo_derive_ref derived fields alone %.1f clips/s (our whole "
                            "conversion %.1fx)" % (n / t_ref, t_ref / t))
    # a dataset's folder: 200 clips (--quick's 8 aside), so one process start is not the row
    rows += _bones_seed_rows(cli, base, g1, runs, n if n < 40 else max(n, 200))
    mixed = os.path.join(base, "mixed")
    _copies(soma + g1 + flat["bvh"] + flat["csv"], mixed, 2 * n)
    # what --jobs 2 cannot share: the process start-up, the walk and the store's opening, as
    # an empty folder's conversion takes them
    empty = os.path.join(base, "empty")
    os.makedirs(empty)
    t0 = _median([_convert(cli, os.path.join(base, "out"), ["--to", "npz", empty])
                  for _ in range(max(runs, 5))])
    t1 = None
    for jobs in (1, 2):
        t = _median([_convert(cli, os.path.join(base, "out"),
                              ["--to", "npz", "--jobs", str(jobs), mixed]) for _ in range(runs)])
        extra = ", %d page faults" % _faults[t]
        if jobs == 2:
            extra += ("; %.2fx --jobs 1; an empty folder (start-up, walk, store) %.1f ms wall, "
                      "%.1f ms CPU" % (t1 / t, 1e3 * t0, 1e3 * _cpu[t0]))
        t1 = t
        rows.append(["mixed folder (NPZ, BVH, CSV), --jobs %d" % jobs, 2 * n, t, 2 * n / t,
                     _cpu_text(t, 2 * n) + extra])
    shutil.rmtree(base, ignore_errors=True)
    return rows


def _bones_seed_clip(cli, base, npz, path):
    """A 10 s BONES-SEED G1 CSV at 120 fps (1200 rows) from an example: its BONES-SEED file
    resampled to 120 fps by convert, repeated to 1200 rows, Frame renumbered."""
    out = os.path.join(base, "bones_src")
    subprocess.run([cli, "convert", "-o", out, "--to", "csv", "--csv-layout", "bones_seed",
                    "--fps", "120", "--output", "b", npz], check=True, stderr=subprocess.DEVNULL)
    with open(os.path.join(out, "b.csv")) as f:
        lines = f.read().splitlines()
    rows = [l.split(",", 1)[1] for l in lines[1:]]
    with open(path, "w") as f:
        f.write(lines[0] + "\n")
        for i in range(1200):
            f.write("%d,%s\n" % (i, rows[i % len(rows)]))
    shutil.rmtree(out)


def _bones_seed_rows(cli, base, g1, runs, n):
    """BONES-SEED 120 fps CSV -> Kimodo NPZ (read, resampled to 30 Hz, completed, written) and
    -> tracker NPZ (at the file's own rate, as convert keeps it for the tracker alone: mjlab's
    csv_to_npz.py resamples the 120 fps file to 50 Hz itself), --jobs 1 and 2 (the aim:
    >= 1,000 clips/s on 2 cores for the tracker). CPU ms per clip is the children's user +
    system time over the clips."""
    src = []
    for p in g1:
        src.append(os.path.join(base, "bones_%s.csv" % os.path.basename(os.path.dirname(p))))
        _bones_seed_clip(cli, base, p, src[-1])
    folder = os.path.join(base, "bones_seed")
    _copies(src, folder, n)
    rows = []
    for label, to in (("NPZ", ["--to", "npz"]), ("tracker", ["--to", "tracker"])):
        for jobs in (1, 2):
            t = _median([_convert(cli, os.path.join(base, "out"),
                                  to + ["--jobs", str(jobs), folder]) for _ in range(runs)])
            c = _cpu.get(t)
            rows.append(["BONES-SEED CSV (10 s, 120 fps) -> %s, --jobs %d" % (label, jobs), n, t,
                         n / t, _cpu_text(t, n) + (", %.2f ms per clip" % (1e3 * c / n) if c
                                                   else "")])
    return rows


def _time(fn):
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


_motions = {}


def _derive_all(inputs, cli, base):
    """The reference's derived fields on the motions the inputs hold (read once, untimed)."""
    for p in inputs:
        if p not in _motions:
            out = os.path.join(base, "ref_in")
            subprocess.run([cli, "convert", "-o", out, "--to", "npz", "--output", "m", p],
                           check=True, stderr=subprocess.DEVNULL)
            with np.load(os.path.join(out, "m.npz")) as z:
                J = z["posed_joints"].shape[1]
                sk = kimodo_ref.load_skeleton({77: "somaskel77", 34: "g1skel34"}[J])
                _motions[p] = (z["posed_joints"].copy(), z["root_positions"].copy(), sk)
            shutil.rmtree(out)
    for p in inputs:
        posed, root, sk = _motions[p]
        kimodo_derive_ref.foot_contacts(posed, sk, 30.0)
        kimodo_derive_ref.heading(posed, sk)
        kimodo_derive_ref.smooth_root(root)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", default=os.path.join(SOURCE, "build"))
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--clips", type=int, default=40)
    ap.add_argument("--out", default="/tmp")
    ap.add_argument("--only", choices=["bones_seed"], help="only the BONES-SEED rows")
    a = ap.parse_args()
    import tempfile
    scratch = tempfile.mkdtemp(prefix="kx-conv-", dir=a.out)
    data = os.environ.get("KX_TEST_DATA") or os.path.join(SOURCE, "tests", "data")
    l0 = os.getloadavg()[0]
    try:
        if a.only == "bones_seed":
            cli = os.path.join(os.path.abspath(a.build), "bin", "kimodo-export")
            ex = os.path.join(data, "examples")
            g1 = [os.path.join(ex, e, "motion.npz") for e in sorted(os.listdir(ex))
                  if e.startswith("g1")]
            os.makedirs(os.path.join(scratch, "convert"))
            rows = _bones_seed_rows(cli, os.path.join(scratch, "convert"), g1, a.runs, a.clips)
        else:
            rows = conversion_rows(os.path.abspath(a.build), scratch, data, a.runs, a.clips)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    print("load average (1 min) %.2f at the start, %.2f at the end; medians of %d runs" % (
        l0, os.getloadavg()[0], a.runs))
    print("| part | case | size | time | rate | reference |")
    print("|---|---|---|---|---|---|")
    for case, clips, t, rate, ref in rows:
        print("| 6 | convert %s | %d clips | %.2f s | %.1f clips/s | %s |" % (case, clips, t, rate,
                                                                         ref))


if __name__ == "__main__":
    main()
