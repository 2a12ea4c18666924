#!/usr/bin/python3
"""The benchmark table. Run with Debian's python (it needs numpy):

    /usr/bin/python3 tests/bench/run.py [--build BUILD] [--out DIR] [--quick]

BUILD is a CMake build folder holding bin/kimodo-exportd and bin/kx_bench (default: $KX_BIN/..,
else ./build). DIR is the parent of the scratch folder the files are written to (default /tmp);
its file system is part of the result and is printed. --quick is a smoke test (about 20 s).

Prints the targets the open speed work is held to first, each beside its measurement from the
same run, then one table; every figure is the median of repeated runs:
  1. each exporter in process per clip (open, export through the daemon's file sink, close),
     and into memory (no file system);
  2. np.savez / np.savez_compressed of the same arrays into the same folder, a plain write(2) of
     the same bytes (the floor), and zlib's crc32 over those bytes (what a zip must spend);
  3. the daemon end to end over the Unix socket and TCP, C client threads (kx_bench); 1 and
     16 clients again with --reuse-replaced (overwrites written over the replaced versions);
     7. plain TCP beside TLS (--tls-only runs this part alone);
  4. the daemon's VmRSS/VmHWM over 100,000 requests;
  6. kimodo-export convert: clips/s per conversion and for a mixed folder (bench_convert.py);
  8. the anchor: Kimodo's own export code clip by clip, with --kimodo DIR (kimodo_anchor.py).
"""
import argparse
import json
import os
import platform
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
import zlib

import numpy as np

from bench_convert import conversion_rows
from kimodo_anchor import anchor_lines, anchor_rows

HERE = os.path.dirname(os.path.abspath(__file__))
SOURCE = os.path.normpath(os.path.join(HERE, "..", ".."))
DATA = os.environ.get("KX_TEST_DATA") or os.path.join(SOURCE, "tests", "data")


LOAD_START = os.getloadavg()[0]

def median(xs):
    xs = sorted(xs)
    return xs[len(xs) // 2] if len(xs) % 2 else 0.5 * (xs[len(xs) // 2 - 1] + xs[len(xs) // 2])


# ---- the machine --------------------------------------------------------------

def cpu_model():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def filesystem_of(path):
    """(fstype, mount point, device) of the mount holding path."""
    path = os.path.realpath(path)
    best = ("unknown", "/", "?")
    with open("/proc/self/mounts") as f:
        for line in f:
            dev, mnt, fstype = line.split()[:3]
            mnt = mnt.replace("\\040", " ")
            if (path == mnt or path.startswith(mnt.rstrip("/") + "/")) and len(mnt) >= len(best[1]):
                best = (fstype, mnt, dev)
    return best


def machine_lines(out_dir):
    fstype, mnt, dev = filesystem_of(out_dir)
    cpus = len(os.sched_getaffinity(0))
    return [
        "CPU: %s, %d CPU(s) usable (os.cpu_count %d)" % (cpu_model(), cpus, os.cpu_count()),
        "kernel: %s %s; zlib %s; numpy %s; python %s" % (
            platform.system(), platform.release(), zlib.ZLIB_RUNTIME_VERSION, np.__version__,
            platform.python_version()),
        "output folder: %s (%s on %s, mounted at %s)" % (out_dir, fstype, dev, mnt),
        "client threads (kx_bench) and the daemon share these %d CPU(s)" % cpus,
        "load average (1 min) at the start %.2f, at the end %.2f: other work on the machine "
        "skews the daemon rows" % (LOAD_START, os.getloadavg()[0]),
    ]


# ---- part 1 and 2 ------------------------------------------------------------

def run_lines(cmd):
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if p.returncode != 0:
        sys.exit("%s failed (%d):\n%s" % (" ".join(cmd), p.returncode, p.stderr))
    return [json.loads(l) for l in p.stdout.splitlines() if l.strip()]


def floor_ratio(row):
    # kx_bench's median of paired reps (each of ours against the floor in the same place of
    # the next rep); the ratio of the two medians for an older kx_bench
    return row.get("floor_ratio", row["ms_floor"] / row["ms"])


def time_numpy(row, out_dir, reps):
    """np.savez (or savez_compressed) of the arrays our file holds, into the same folder."""
    with np.load(row["keep"], allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    save = np.savez_compressed if row["format"].endswith("_c") else np.savez
    ts = []
    for r in range(reps + 2):
        path = os.path.join(out_dir, "numpy_%s_%s_%d.npz" % (row["clip"], row["format"], r))
        t0 = time.perf_counter()
        save(path, **arrays)
        t1 = time.perf_counter()
        row["np_bytes"] = os.path.getsize(path)
        os.unlink(path)
        if r >= 2:  # two warm-up runs, as the C side has
            ts.append((t1 - t0) * 1e3)
    return median(ts)


def time_crc(row, reps):
    with open(row["keep"], "rb") as f:
        data = f.read()
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        zlib.crc32(data)
        ts.append((time.perf_counter() - t0) * 1e3)
    return median(ts)


def time_crc_libdeflate(row, reps):
    """libdeflate's crc32 over the same bytes, through ctypes (zip.c's is ISA-L's now)."""
    import ctypes
    import ctypes.util
    lib = ctypes.CDLL(ctypes.util.find_library("deflate") or "libdeflate.so.0")
    lib.libdeflate_crc32.restype = ctypes.c_uint32
    lib.libdeflate_crc32.argtypes = [ctypes.c_uint32, ctypes.c_char_p, ctypes.c_size_t]
    with open(row["keep"], "rb") as f:
        data = f.read()
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        lib.libdeflate_crc32(0, data, len(data))
        ts.append((time.perf_counter() - t0) * 1e3)
    return median(ts)


# ---- part 3 and 4: the daemon ---------------------------------------------------

def free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def ping_unix(path):
    hdr = b'{"op":"ping"}'
    try:
        s = socket.socket(socket.AF_UNIX)
        s.settimeout(1.0)
        s.connect(path)
        s.sendall(b"KXP1" + struct.pack("<IQ", len(hdr), 0) + hdr)
        ok = len(s.recv(16)) > 0
        s.close()
        return ok
    except OSError:
        return False


class Daemon:
    def __init__(self, build, scratch, name, root=None, extra=()):
        self.dir = os.path.join(scratch, name)
        os.makedirs(os.path.join(self.dir, "root"))
        self.sock = os.path.join(self.dir, "d.sock")
        self.tcp = "127.0.0.1:%d" % free_port()
        self.log = open(os.path.join(self.dir, "daemon.log"), "w")
        self.p = subprocess.Popen(
            [os.path.join(build, "bin", "kimodo-exportd"), "--root",
             root or os.path.join(self.dir, "root"), "--unix", self.sock, "--tcp", self.tcp]
            + list(extra),
            stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.time() + 10
        while not ping_unix(self.sock):
            if self.p.poll() is not None or time.time() > deadline:
                sys.exit("kimodo-exportd did not start; see %s" % self.log.name)
            time.sleep(0.02)

    def stop(self):
        self.p.send_signal(signal.SIGTERM)
        rc = self.p.wait(timeout=60)
        self.log.close()
        if rc != 0:
            sys.exit("kimodo-exportd exited %d; see %s" % (rc, self.log.name))


def e2e(bench, d, transport, clients, seconds=None, requests=None, rate=None, mem=False,
        label="run", clip="soma150"):
    cmd = [bench, "e2e", "--data", DATA, "--clients", str(clients), "--pid", str(d.p.pid),
           "--label", label, "--clip", clip, "--formats", "npz,bvh"]
    cmd += ["--unix", d.sock] if transport == "unix" else ["--tcp", d.tcp]
    if transport == "tls":
        cmd += ["--tls-ca", d.tls_ca]
    cmd += ["--seconds", str(seconds)] if seconds else ["--requests", str(requests)]
    if rate:
        cmd += ["--rate", "%.1f" % rate]
    if mem:
        cmd += ["--mem-marks"]
    return run_lines(cmd)[0]


def e2e_median(bench, d, transport, clients, runs, seconds, rate=None):
    rs = [e2e(bench, d, transport, clients, seconds=seconds, rate=rate,
              label="%s%d%s" % (transport, clients, "r" if rate else "")) for _ in range(runs)]
    keys = ["rps", "p50_ms", "p99_ms", "cpu_s_per_req", "client_cpu_s_per_req",
            "elapsed_p50_ms", "elapsed_min_ms"]
    out = {k: median([r[k] for r in rs]) for k in keys}
    out["requests"] = sum(r["requests"] for r in rs)
    return out


def tls_certs(scratch):
    """A CA and a server certificate for localhost (EC P-256), made with openssl."""
    d = os.path.join(scratch, "tls")
    os.makedirs(d)
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]

    def ssl(*args):
        subprocess.run(["openssl"] + list(args), cwd=d, check=True, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
    ssl("req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.pem", "-days", "2", "-subj",
        "/CN=bench CA")
    ssl("req", *ec, "-keyout", "srv.key", "-out", "srv.csr", "-subj", "/CN=localhost")
    with open(os.path.join(d, "san.ext"), "w") as f:
        f.write("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    ssl("x509", "-req", "-in", "srv.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
        "-out", "srv.pem", "-days", "2", "-extfile", "san.ext")
    return tuple(os.path.join(d, n) for n in ("ca.pem", "srv.pem", "srv.key"))


def tls_rows(build, scratch, bench, runs, secs):
    """Plain TCP and TLS side by side: two daemons, their runs alternated; per client count,
    the medians of each."""
    ca, crt, key = tls_certs(scratch)
    plain = Daemon(build, scratch, "tcp-plain")
    tls = Daemon(build, scratch, "tcp-tls", extra=["--tls-cert", crt, "--tls-key", key])
    tls.tls_ca = ca
    keys = ["rps", "p50_ms", "p99_ms", "cpu_s_per_req", "client_cpu_s_per_req",
            "elapsed_p50_ms"]
    out = {}
    for n in (1, 16):
        got = {"tcp": [], "tls": []}
        for _ in range(runs):
            for transport, d in (("tcp", plain), ("tls", tls)):
                got[transport].append(e2e(bench, d, transport, n, seconds=secs,
                                          label="%s%d" % (transport, n)))
        for transport, rs in got.items():
            out[(transport, n)] = {k: median([r[k] for r in rs]) for k in keys}
            out[(transport, n)]["requests"] = sum(r["requests"] for r in rs)
    plain.stop()
    tls.stop()
    return out


def tls_lines(tr):
    lines = []
    for n in (1, 16):
        p, t = tr[("tcp", n)], tr[("tls", n)]
        for transport, m in (("tcp", p), ("tls", t)):
            lines.append("| 7 | %s, %d client(s), soma150 npz+bvh | %d requests | round trip p50 "
                         "%.2f ms, p99 %.2f ms | %.0f req/s | daemon CPU %.2f ms/request, client "
                         "%.2f%s |" % (
                             transport, n, m["requests"], m["p50_ms"], m["p99_ms"], m["rps"],
                             m["cpu_s_per_req"] * 1e3, m["client_cpu_s_per_req"] * 1e3,
                             "" if transport == "tcp" else
                             "; against plain TCP: round trip %+.0f%%, req/s %+.0f%%" % (
                                 100.0 * (t["p50_ms"] - p["p50_ms"]) / p["p50_ms"],
                                 100.0 * (t["rps"] - p["rps"]) / p["rps"])))
    return lines


def s3_rows(build, scratch, bench, runs, secs, matrix):
    """(store, clients, e2e figures) for the local store and S3 (tests/s3's Ceph RGW, on this
    machine: memstore, so the gateway's own CPU is what S3 costs here)."""
    sys.path.insert(0, os.path.join(SOURCE, "tests", "s3"))
    import s3client
    gw = s3client.Gateway()
    try:
        cred = gw.credentials_file(os.path.join(scratch, "s3-credentials"))
        d = Daemon(build, scratch, "s3", root="s3://%s/bench/" % gw.bucket,
                   extra=["--s3-endpoint", gw.endpoint, "--s3-credentials-file", cred])
        rows = []
        for n in (1, 16):
            rows.append(("local folder", n, matrix[("unix", n)]))
            rows.append(("S3 (Ceph RGW)", n, e2e_median(bench, d, "unix", n, runs, secs)))
        d.stop()
    finally:
        gw.stop()
    return rows


# ---- the targets the daemon rows are held to -------------------------------------

# The clips the daemon rows push, as Kimodo examples: (kx_bench clip, example, frames).
REFERENCE_CLIPS = (("soma150", "soma-01_single_text_prompt", 150),
                   ("soma300", "soma-05_root_path", 300))


def time_numpy_reference(example, frames, out_dir, reps):
    """The numpy port of Kimodo's exporters (tests/tools) on one clip: 30 -> 77, np.savez of
    the NPZ, the BVH text written, as the daemon's npz+bvh request does."""
    sys.path.insert(0, os.path.join(SOURCE, "tests", "tools"))
    import kimodo_ref
    import kimodo_bvh_ref
    with np.load(os.path.join(DATA, "examples", example, "motion.npz")) as z:
        inputs = {k: z[k][:frames] for k in z.files}
    ts = []
    for r in range(reps + 1):
        t0 = time.perf_counter()
        out = kimodo_ref.kimodo_npz_arrays(inputs, "somaskel30")
        np.savez(os.path.join(out_dir, "ref.npz"), **out)
        text = kimodo_bvh_ref.bvh_text(out["global_rot_mats"].astype(np.float64),
                                       out["root_positions"], 30.0)
        with open(os.path.join(out_dir, "ref.bvh"), "w", encoding="utf-8") as f:
            f.write(text)
        if r >= 1:
            ts.append((time.perf_counter() - t0) * 1e3)
    return min(ts)


def one_in_flight(bench, d, runs, secs):
    """The daemon's elapsed_ms for each reference clip, one request in flight (Unix)."""
    out = {}
    for clip, _, _ in REFERENCE_CLIPS:
        rs = [e2e(bench, d, "unix", 1, seconds=secs, label="one_" + clip, clip=clip)
              for _ in range(runs)]
        out[clip] = {k: min(r[k] for r in rs) for k in ("elapsed_p50_ms", "elapsed_min_ms",
                                                         "p50_ms")}
        # every run's median and p99, so that one slow run can be told from a slow row
        out[clip]["runs"] = "/".join("%.3f (round trip p99 %.2f)" % (r["elapsed_p50_ms"],
                                                                     r["p99_ms"]) for r in rs)
    return out


def _conv(conv, prefix):
    """clips/s of the first conversion row whose case starts with prefix, else None."""
    for case, _, _, rate, _ in conv:
        if case.startswith(prefix):
            return rate
    return None


def target_lines(rows, matrix, single, conv, anchor, rss, reuse):
    """One row per target of the open speed work (the daemon's stages, conversion, the
    tracker at scale), the measurement beside it, from this run only."""
    by = {(r["clip"], r.get("format", "motion")): r for r in rows}
    t = []

    def row(what, measured, target, met, met_reuse=None):
        # met_reuse: the same target with --reuse-replaced, for the rows that measure it
        verdict = "met" if met else "met with --reuse-replaced, not by default" \
            if met_reuse else "not met"
        t.append("| %s | %s | %s | %s |" % (what, measured, target, verdict))

    e, er = single["soma150"], reuse["single"]["soma150"]
    row("daemon elapsed_ms, soma150 npz+bvh, one request in flight",
        "%.3f ms (median; min %.3f; round trip %.3f); with --reuse-replaced %.3f (min %.3f)" % (
            e["elapsed_p50_ms"], e["elapsed_min_ms"], e["p50_ms"], er["elapsed_p50_ms"],
            er["elapsed_min_ms"]),
        "<= 0.6 ms", e["elapsed_p50_ms"] <= 0.6, er["elapsed_p50_ms"] <= 0.6)
    kimodo = [(c, kn + kb, ours, ru) for c, _, kn, kb, _, ours, ru in anchor[0] if kn is not None]
    if kimodo:
        row("the same against Kimodo's own exporter, clip by clip (part 8)",
            "; ".join("%s %.0f× (%.1f ms against %.3f)" % (c, k / o, k, o)
                      for c, k, o, _ in kimodo) + "; with --reuse-replaced " +
            ", ".join("%.0f× (%.3f)" % (k / r, r) for _, k, _, r in kimodo), ">= 130×",
            all(k / o >= 130 for _, k, o, _ in kimodo), all(k / r >= 130 for _, k, _, r in kimodo))
    else:
        row("the same against Kimodo's own exporter (part 8)", "absent: %s" % anchor[1],
            ">= 130×", False)
    m16 = matrix[("unix", 16)]
    r16 = reuse[16]
    row("16 clients over Unix, soma150 npz+bvh", "%.0f req/s (daemon CPU %.2f ms/request); "
        "with --reuse-replaced %.0f req/s (%.2f ms)" % (
            m16["rps"], m16["cpu_s_per_req"] * 1e3, r16["rps"], r16["cpu_s_per_req"] * 1e3),
        ">= 2,500 req/s", m16["rps"] >= 2500, r16["rps"] >= 2500)
    b = by[("soma150", "bvh")]
    row("BVH in memory, soma150", "%.3f ms" % b["ms_mem"], "<= 0.2 ms", b["ms_mem"] <= 0.2)
    g = by.get(("soma150", "glb"))
    if g:
        row("GLB in memory, soma150", "%.3f ms" % g["ms_mem"], "<= 0.3 ms", g["ms_mem"] <= 0.3)
    v = by[("soma150", "motion")]
    row("validate + normalise, soma150 (30 -> 77)", "%.3f ms" % v["ms"], "<= 0.15 ms",
        v["ms"] <= 0.15)
    n = by[("soma150", "npz")]
    row("NPZ stored against the write(2) floor, soma150",
        "%.0f%% (%.3f ms against %.3f ms)" % (100 * floor_ratio(n), n["ms"], n["ms_floor"]),
        ">= 80 %", floor_ratio(n) >= 0.8)
    for case, goal in (("NPZ -> BVH, --jobs 1", 600), ("BVH -> NPZ, --jobs 1", 300),
                       ("CSV -> NPZ, --jobs 1", 600)):
        r = _conv(conv, case)
        if r is not None:
            row("convert %s (150-frame clips)" % case, "%.0f clips/s" % r,
                ">= %d clips/s" % goal, r >= goal)
    r1, r2 = _conv(conv, "mixed folder (NPZ, BVH, CSV), --jobs 1"), _conv(
        conv, "mixed folder (NPZ, BVH, CSV), --jobs 2")
    if r1 and r2:
        row("convert --jobs 2 against --jobs 1 (mixed folder)", "%.2f× (%.0f -> %.0f clips/s)" % (
            r2 / r1, r1, r2), ">= 1.8×", r2 / r1 >= 1.8)
    r = _conv(conv, "BONES-SEED CSV (10 s, 120 fps) -> tracker, --jobs 2")
    if r is not None:
        row("convert BONES-SEED CSV (10 s, 120 fps) -> tracker, --jobs 2", "%.0f clips/s" % r,
            ">= 1,000 clips/s", r >= 1000)
    marks = rss.get("mem", [])
    if len(marks) >= 4:
        mid, end = marks[2], marks[3]
        d = 100.0 * (end["rss_kib"] - mid["rss_kib"]) / mid["rss_kib"]
        row("RSS over %d requests (end against middle)" % rss["requests"],
            "VmRSS %+.1f%% (%.1f MB)" % (d, end["rss_kib"] / 1024.0), "flat (±10 %)",
            abs(d) <= 10)
    return ["| target | measured | goal | |", "| --- | --- | --- | --- |"] + t


# ---- the table -----------------------------------------------------------------

def fmt_bytes(n):
    return "%.0f KB" % (n / 1e3) if n < 1e6 else "%.2f MB" % (n / 1e6)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", default=os.path.join(os.environ["KX_BIN"], "..")
                    if os.environ.get("KX_BIN") else os.path.join(SOURCE, "build"))
    ap.add_argument("--out", default="/tmp", help="parent of the scratch folder")
    ap.add_argument("--quick", action="store_true", help="smoke test: few runs, short")
    ap.add_argument("--keep", action="store_true", help="keep the scratch folder")
    ap.add_argument("--tls-only", action="store_true",
                    help="only part 7: plain TCP beside TLS (two daemons, runs alternated)")
    ap.add_argument("--rss-clip", default="soma30", choices=["soma30", "soma150"],
                    help="clip of the 100,000-request memory run (soma150 takes ~10 min here)")
    ap.add_argument("--kimodo", default=os.environ.get("KX_KIMODO_DEPS"),
                    help="part 8: the checkouts of Kimodo and its dependencies "
                         "(tests/bench/setup_kimodo.sh)")
    a = ap.parse_args()
    build = os.path.abspath(a.build)
    bench = os.path.join(build, "bin", "kx_bench")
    for exe in (bench, os.path.join(build, "bin", "kimodo-exportd")):
        if not os.access(exe, os.X_OK):
            sys.exit("%s not found: build the project (and target kx_bench) first" % exe)
    reps = 5 if a.quick else 31
    runs = 1 if a.quick else 3
    secs = 0.5 if a.quick else 2.0
    rss_requests = 5000 if a.quick else 100000  # soma30 by default: the same code paths as
    # soma150 at ~5x the rate, so 100,000 requests fit in a couple of minutes
    scratch = tempfile.mkdtemp(prefix="kx-bench-", dir=a.out)
    t_begin = time.time()
    if a.tls_only:
        try:
            tr = tls_rows(build, scratch, bench, runs, secs)
        finally:
            if not a.keep:
                shutil.rmtree(scratch, ignore_errors=True)
        print("\n".join(["kimodo-exportd benchmark (tests/bench/run.py --tls-only%s), %s" % (
            " --quick" if a.quick else "", time.strftime("%Y-%m-%d"))]
            + ["- " + l for l in machine_lines(scratch)]
            + ["- %d run(s) of %.1f s per row, plain and TLS alternated" % (runs, secs), "",
               "| part | case | size | time | throughput | compared with |",
               "| --- | --- | --- | --- | --- | --- |"] + tls_lines(tr)
            + ["", "(%.0f s in all)" % (time.time() - t_begin)]))
        return
    try:
        exp_dir = os.path.join(scratch, "export")
        os.makedirs(exp_dir)
        export_cmd = [bench, "export", "--data", DATA, "--out", exp_dir, "--reps", str(reps)]
        rows = run_lines(export_cmd)
        for r in rows:
            if r["kind"] == "export":
                r["crc_ms"] = time_crc(r, reps)
                r["crc_ld_ms"] = time_crc_libdeflate(r, reps)
                if r["keep"].endswith(".npz"):
                    r["np_ms"] = time_numpy(r, exp_dir, reps)

        # The daemon fixes glibc's malloc thresholds itself at start (daemon/main.c).
        matrix, half = {}, {}
        d = Daemon(build, scratch, "e2e")
        for transport in ("unix", "tcp"):
            for n in (1, 4, 16, 64):
                matrix[(transport, n)] = e2e_median(bench, d, transport, n, runs, secs)
        for transport in ("unix", "tcp"):
            rate = 0.5 * matrix[(transport, 16)]["rps"]
            half[transport] = (rate, e2e_median(bench, d, transport, 16, runs, secs, rate=rate))
        single = one_in_flight(bench, d, runs, secs)
        d.stop()
        # the same rows with overwrites written over the versions they replace
        dr = Daemon(build, scratch, "e2e-reuse", extra=["--reuse-replaced"])
        reuse = {n: e2e_median(bench, dr, "unix", n, runs, secs) for n in (1, 16)}
        reuse["single"] = one_in_flight(bench, dr, runs, secs)
        dr.stop()
        ref_ms = {c: time_numpy_reference(ex, T, exp_dir, 3 if a.quick else 9)
                  for c, ex, T in REFERENCE_CLIPS}
        # bytes one request writes (npz+bvh of soma150), for MB/s
        bench_dir = os.path.join(d.dir, "root", "bench")
        req_bytes = sum(os.path.getsize(os.path.join(bench_dir, f)) for f in os.listdir(bench_dir)
                        if f.startswith("c000_00"))

        # 5. the same requests into S3 (the test Ceph RGW), beside the local store
        s3rows = s3_rows(build, scratch, bench, runs, secs, matrix)

        conv = conversion_rows(build, scratch, DATA, runs, 8 if a.quick else 40)
        anchor = anchor_rows(build, a.kimodo, 2 if a.quick else 5, 50 if a.quick else 200)
        tr = tls_rows(build, scratch, bench, runs, secs)

        d = Daemon(build, scratch, "rss")
        rss = e2e(bench, d, "unix", 16, requests=rss_requests, mem=True, label="rss",
                  clip=a.rss_clip)
        d.stop()
    finally:
        if not a.keep:
            shutil.rmtree(scratch, ignore_errors=True)

    # ---- print
    lines = ["kimodo-exportd benchmark (tests/bench/run.py%s), %s" % (
        " --quick" if a.quick else "", time.strftime("%Y-%m-%d"))]
    lines += ["- " + l for l in machine_lines(scratch)]
    lines.append("- every figure is a median: %d reps per exporter row, %d run(s) of %.1f s per "
                 "daemon row; SOMA clips have 30 input joints, exported on somaskel77" % (
                     reps, runs, secs))
    lines.append("")
    lines += target_lines(rows, matrix, single, conv, anchor, rss, reuse)
    lines.append("")
    lines.append("| part | case | size | time | throughput | compared with |")
    lines.append("| --- | --- | --- | --- | --- | --- |")
    for r in rows:
        if r["kind"] == "motion":
            lines.append("| 1 | %s: validate + normalise (%d frames, %d joints in) | %s payload | "
                         "%.3f ms | %.0f MB/s in | every request pays this before exporting |" % (
                             r["clip"], r["frames"], r["input_joints"], fmt_bytes(r["payload_bytes"]),
                             r["ms"], r["payload_bytes"] / r["ms"] / 1e3))
            continue
        mbs = r["bytes"] / r["ms"] / 1e3
        cmp = ["write(2) floor %.3f ms (ours at %.0f%% of it)" % (
            r["ms_floor"], 100.0 * floor_ratio(r))]
        cmp.append("crc32 alone %.3f ms (zlib), %.3f ms (libdeflate)" % (r["crc_ms"],
                                                                      r["crc_ld_ms"]))
        if "np_ms" in r:
            cmp.append("%s %.3f ms (ours %.1f× faster)" % (
                "np.savez_compressed" if r["format"].endswith("_c") else "np.savez", r["np_ms"],
                r["np_ms"] / r["ms"]))
            cmp.append("numpy's file %s" % fmt_bytes(r["np_bytes"]))
        lines.append("| 1-2 | %s %s (%d frames, %d joints) | %s | %.3f ms (in memory %.3f ms) | "
                     "%.0f MB/s | %s |" % (r["clip"], r["format"], r["frames"], r["joints"],
                                            fmt_bytes(r["bytes"]), r["ms"], r["ms_mem"], mbs,
                                            "; ".join(cmp)))
    for (transport, n), m in matrix.items():
        lines.append("| 3 | %s, %d client(s), soma150 npz+bvh | %d requests | p50 %.2f ms, p99 "
                     "%.2f ms | %.0f req/s | daemon CPU %.2f ms/request, client %.2f; daemon "
                     "elapsed_ms p50 %.2f |" % (
                         transport, n, m["requests"], m["p50_ms"], m["p99_ms"], m["rps"],
                         m["cpu_s_per_req"] * 1e3, m["client_cpu_s_per_req"] * 1e3,
                         m["elapsed_p50_ms"]))
    for n, m in ((n, reuse[n]) for n in (1, 16)):
        lines.append("| 3 | unix, %d client(s), soma150 npz+bvh, --reuse-replaced | %d requests | "
                     "p50 %.2f ms, p99 %.2f ms | %.0f req/s | daemon CPU %.2f ms/request, client "
                     "%.2f; daemon elapsed_ms p50 %.2f |" % (
                         n, m["requests"], m["p50_ms"], m["p99_ms"], m["rps"],
                         m["cpu_s_per_req"] * 1e3, m["client_cpu_s_per_req"] * 1e3,
                         m["elapsed_p50_ms"]))
    for clip, ex, T in REFERENCE_CLIPS:
        for what, e in (("", single[clip]), (", --reuse-replaced", reuse["single"][clip])):
            lines.append("| 3 | unix, one request in flight, %s npz+bvh%s | | elapsed_ms p50 "
                         "%.3f (min %.3f; each run's p50 %s), round trip p50 %.3f ms | | numpy "
                         "reference exporters (tests/tools, %s) %.2f ms: ours %.0f× faster |" % (
                             clip, what, e["elapsed_p50_ms"], e["elapsed_min_ms"], e["runs"],
                             e["p50_ms"], ex, ref_ms[clip], ref_ms[clip] / e["elapsed_p50_ms"]))
    for transport, (rate, m) in half.items():
        lines.append("| 3 | %s, 16 clients paced at half the 16-client rate | %d requests | p50 "
                     "%.2f ms, p99 %.2f ms | %.0f req/s (asked %.0f) | daemon CPU %.2f ms/request; "
                     "latency from the scheduled send |" % (
                         transport, m["requests"], m["p50_ms"], m["p99_ms"], m["rps"], rate,
                         m["cpu_s_per_req"] * 1e3))
    for store, n, m in s3rows:
        lines.append("| 5 | %s, unix, %d client(s), soma150 npz+bvh | %d requests | p50 %.2f ms, "
                     "p99 %.2f ms | %.0f clips/s, %.1f MB/s | daemon CPU %.2f ms/request |" % (
                         store, n, m["requests"], m["p50_ms"], m["p99_ms"], m["rps"],
                         m["rps"] * req_bytes / 1e6, m["cpu_s_per_req"] * 1e3))
    for case, clips, t, rate, ref in conv:
        lines.append("| 6 | convert %s | %d clips | %.2f s | %.1f clips/s | %s |" % (
            case, clips, t, rate, ref))
    lines += anchor_lines(*anchor)
    lines += tls_lines(tr)
    labels = ["connected, warmed up", "start", "middle", "end (last requests in flight)",
              "after the last reply (idle)"]
    what = ", %s npz+bvh" % a.rss_clip
    marks = rss.get("mem", [])
    for i, mk in enumerate(marks):
        lines.append("| 4 | daemon memory, %s%s | after %d requests | | | VmRSS %.1f MB, "
                     "VmHWM %.1f MB |" % (labels[i] if i < len(labels) else "", what, mk["at"],
                                          mk["rss_kib"] / 1024.0, mk["hwm_kib"] / 1024.0))
    if len(marks) >= 4:
        mid, end = marks[2], marks[3]
        lines.append("| 4 | end vs middle%s | %d requests, %.0f req/s | | | VmRSS %+.1f%%, "
                     "VmHWM %+.1f%% |" % (
                         what, rss["requests"], rss["rps"],
                         100.0 * (end["rss_kib"] - mid["rss_kib"]) / mid["rss_kib"],
                         100.0 * (end["hwm_kib"] - mid["hwm_kib"]) / mid["hwm_kib"]))
    lines.append("")
    lines.append("kx_bench and the daemon both fix glibc's malloc thresholds at start "
                 "(mallopt M_MMAP_THRESHOLD 4 MiB, M_TRIM_THRESHOLD 64 MiB; daemon/main.c).")
    lines.append("")
    lines.append("(%.0f s in all)" % (time.time() - t_begin))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
