"""Crash safety: 300 export requests from a few client threads while the daemon is
killed with SIGKILL at random moments and restarted on the same output root.

The mix: Kimodo NPZ (stored and deflated), BVH, G1 CSV (with and without the header line)
and AMASS NPZ, one to three samples per request, over the example clips (SMPL-X from the
reference generator), some requests overwriting an earlier one's files. A seeded RNG
(printed; KX_CRASH_SEED overrides it) picks the requests and when to kill: after 10 to 30
more requests have finished, plus up to 20 ms. After each restart, and at the end:

- no temporary (.kxtmp-*) is left (the daemon sweeps them at start; the ones the kill left
  are counted before the restart);
- every file in the output root is one some request names, and is complete and valid:
  every .npz passes zipfile's CRC check and numpy loads every array (shapes checked), every
  BVH parses strictly (hierarchy, MOTION, Frames equal to the data lines, each line with one
  number per channel), every CSV has one row per frame of 36 numbers;
- every request that got an ok reply before the kill has all its files.

Most rounds run without --fsync; after the first kill past request 240 the daemon restarts
with it (it matters for power loss, not for kill -9); the figures are printed for both."""
import os
import random
import signal
import sys
import threading
import time

import numpy as np

import kxtest
from kxtest import check, log

sys.path.insert(0, os.path.join(kxtest.SOURCE, "tests", "tools"))
import kimodo_amass_ref as aref  # noqa: E402

R = kxtest.Runner("test_crash")

N_REQUESTS = 300
N_CLIENTS = 3
T = 30
FSYNC_FROM = N_REQUESTS * 4 // 5
EXT = {"npz": ".npz", "bvh": ".bvh", "csv": ".csv"}
JOINTS = {"somaskel30": 77, "g1skel34": 34, "smplx22": 22}  # in the written Kimodo NPZ


# ---- the requests ------------------------------------------------------------------

def clip_samples(name, B):
    """B samples of T frames from one example clip (sample b starts 7*b frames in)."""
    a = kxtest.load_example(name)
    samples = [{k: np.ascontiguousarray(v[7 * b:7 * b + T]) for k, v in a.items()}
               for b in range(B)]
    return samples


def smplx_samples(B):
    out = []
    for b in range(B):
        local, root = aref.synth_smplx(T, seed=11 + b)
        out.append({"local_rot_mats": local, "root_positions": root})
    return out


def batch(samples):
    if len(samples) == 1:
        return samples[0]
    return {k: np.stack([s[k] for s in samples]) for k in samples[0]}


class Spec:
    """One request: what it sends and which files it must produce."""

    def __init__(self, i, kind, skeleton, arrays, B, formats, compress=False,
                 csv_header=False, stem=None, overwrite=False):
        self.i, self.kind, self.skeleton, self.B = i, kind, skeleton, B
        self.arrays, self.formats = arrays, formats
        self.compress, self.csv_header, self.overwrite = compress, csv_header, overwrite
        self.stem = stem or "c/r%03d" % i
        self.redo_of = None
        self.hdr, self.payload = kxtest.export_request(
            arrays, skeleton=skeleton, output=self.stem, formats=formats, compress=compress,
            csv_header=csv_header, overwrite=overwrite, id="r%03d" % i)
        self.paths = self.expected_paths()

    def expected_paths(self):
        """PROTOCOL.md section 6, files in sample order then table order."""
        base = self.stem.rsplit("/", 1)[-1]
        out = []
        for s in range(self.B):
            for f in ("npz", "bvh", "csv", "amass"):
                if f not in self.formats:
                    continue
                if self.B == 1:
                    out.append(self.stem + ("_amass.npz" if f == "amass" else EXT[f]))
                elif f == "amass":
                    out.append("%s/amass_%02d.npz" % (self.stem, s))
                else:
                    out.append("%s/%s_%02d%s" % (self.stem, base, s, EXT[f]))
        return out

    def validate(self, root, rel):
        """Problems of one of this request's files."""
        p = os.path.join(root, rel)
        if rel.endswith(".bvh"):
            return kxtest.validate_bvh(p, frames=T)
        if rel.endswith(".csv"):
            return kxtest.validate_csv(p, rows=T, header=self.csv_header)
        name = rel.rsplit("/", 1)[-1]
        if name.startswith("amass_") or name.endswith("_amass.npz"):
            return kxtest.validate_npz(p, {"trans": (T, 3), "root_orient": (T, 3)})
        j = JOINTS[self.skeleton]
        return kxtest.validate_npz(p, {"posed_joints": (T, j, 3),
                                       "global_rot_mats": (T, j, 3, 3)})


def make_specs(rng):
    soma = ["soma-01_single_text_prompt", "soma-03_full_body_keyframes",
            "soma-05_root_path", "soma-07_mixed_constraints"]
    g1 = ["g1-01_single_text_prompt", "g1-03_full_body_keyframes", "g1-05_root_path",
          "g1-07_text_terrain"]
    cache = {}

    def arrays(key, make):
        if key not in cache:
            cache[key] = batch(make())
        return cache[key]

    specs = []
    for i in range(N_REQUESTS):
        if i >= 10 and rng.random() < 0.12:
            # the same request again, overwriting: either version of each file is valid
            j = rng.randrange(0, i - 5)
            o = specs[j]
            while o.overwrite:
                o = specs[o.redo_of]
            s = Spec(i, o.kind + "+overwrite", o.skeleton, o.arrays, o.B, o.formats,
                     o.compress, o.csv_header, stem=o.stem, overwrite=True)
            s.redo_of = o.i
            specs.append(s)
            continue
        kind = rng.choice(["npz", "npz-deflated", "bvh", "csv", "amass"])
        B = rng.choice([1, 1, 2, 3])
        if kind in ("npz", "npz-deflated", "bvh"):
            name = rng.choice(soma if kind == "bvh" or rng.random() < 0.6 else g1)
            skel = kxtest.skeleton_of(name)
            a = arrays((name, B), lambda: clip_samples(name, B))
            formats = ["npz"]
            if kind == "bvh":
                formats = rng.choice([["bvh"], ["npz", "bvh"]])
            specs.append(Spec(i, kind, skel, a, B, formats, compress=kind == "npz-deflated"))
        elif kind == "csv":
            name = rng.choice(g1)
            a = arrays((name, B), lambda: clip_samples(name, B))
            specs.append(Spec(i, kind, "g1skel34", a, B, rng.choice([["csv"], ["npz", "csv"]]),
                              csv_header=rng.random() < 0.5))
        else:
            a = arrays(("smplx", B), lambda: smplx_samples(B))
            specs.append(Spec(i, kind, "smplx22", a, B,
                              rng.choice([["amass"], ["npz", "amass"]]),
                              compress=rng.random() < 0.3))
    return specs


# ---- the run -----------------------------------------------------------------------

class Run:
    """State shared by the client threads and the killer."""

    def __init__(self, d, specs):
        self.d = d
        self.specs = specs
        self.lock = threading.Condition()
        self.next = 0
        self.gen = 0            # bumped after every restart
        self.acked = {}         # i -> reply paths
        self.refused = {}       # i -> reply (an unexpected error reply)
        self.interrupted = set()
        self.done = [threading.Event() for _ in specs]
        self.modes = {0: "no fsync"}  # generation -> the daemon's mode
        self.req_mode = {}            # i -> mode of the daemon the request was sent to
        self.problems = []

    def finished(self):
        return len(self.acked) + len(self.refused) + len(self.interrupted)

    def client(self):
        conn, conn_gen = None, -1
        while True:
            with self.lock:
                if self.next >= len(self.specs):
                    break
                i = self.next
                self.next += 1
            s = self.specs[i]
            if s.overwrite:
                self.done[s.redo_of].wait()
            try:
                if conn is None:
                    with self.lock:
                        conn_gen = self.gen
                    conn = self.d.connect(timeout=120)
                with self.lock:
                    self.req_mode[i] = self.modes[conn_gen]
                r = conn.request(s.hdr, s.payload)
            except (OSError, kxtest.Closed):
                if conn is not None:
                    conn.close()
                conn = None
                with self.lock:
                    self.interrupted.add(i)
                    self.done[i].set()
                    self.lock.notify_all()
                    # wait for the restart that follows the kill which cut this request
                    while self.gen <= conn_gen and not self.stopping:
                        self.lock.wait(1.0)
                continue
            with self.lock:
                if r.get("ok") is True:
                    self.acked[i] = r.get("paths")
                    if r.get("paths") != s.paths:
                        self.problems.append("r%03d: paths %s, expected %s"
                                             % (i, r.get("paths"), s.paths))
                else:
                    self.refused[i] = r
                    self.problems.append("r%03d (%s): refused: %s" % (i, s.kind, r))
                self.done[i].set()
                self.lock.notify_all()
        if conn is not None:
            conn.close()

    stopping = False


def check_root(run, what, figures):
    """Validates the output root now; returns (files checked, torn/invalid, problems)."""
    root = run.d.root
    owners = {}
    for s in run.specs:
        for p in s.paths:
            owners.setdefault(p, s)
    problems = []
    tmps = kxtest.temporaries(root)
    if tmps:
        problems.append("temporaries after the restart: %s" % tmps[:5])
    files = [f for f in kxtest.output_files(root) if not f.startswith(".kxtmp-")
             and "/.kxtmp-" not in f]
    torn = 0
    for f in files:
        s = owners.get(f)
        if s is None:
            problems.append("unexpected file %s" % f)
            continue
        bad = s.validate(root, f)
        if bad:
            torn += 1
            problems.append("%s (from r%03d, %s): %s" % (f, s.i, s.kind, "; ".join(bad[:3])))
    with run.lock:
        acked = dict(run.acked)
    missing = [p for i in acked for p in run.specs[i].paths
               if not os.path.isfile(os.path.join(root, p))]
    if missing:
        problems.append("acknowledged files missing: %s" % missing[:5])
    figures["files"] += len(files)
    figures["torn"] += torn
    complete = sum(all(os.path.isfile(os.path.join(root, p)) for p in run.specs[i].paths)
                   for i in acked)
    log("%s: %d files checked, %d torn or invalid; %d of %d acknowledged requests have all "
        "their files" % (what, len(files), torn, complete, len(acked)))
    return problems


@R.test
def test_kill9_during_exports():
    """300 exports, SIGKILL at random moments: no torn file, no temporary, acks kept"""
    seed = int(os.environ.get("KX_CRASH_SEED") or random.SystemRandom().randrange(1 << 32))
    log("seed %d (set KX_CRASH_SEED=%d to repeat this run)" % (seed, seed))
    rng = random.Random(seed)
    specs = make_specs(rng)
    kinds = {}
    for s in specs:
        kinds[s.kind] = kinds.get(s.kind, 0) + 1
    log("%d requests, %d files in all: %s"
        % (len(specs), sum(len(s.paths) for s in specs),
           ", ".join("%s %d" % kv for kv in sorted(kinds.items()))))

    d = kxtest.Daemon()
    d.log_path = os.path.join(d.tmp, "daemon.0.log")
    d.start()
    run = Run(d, specs)
    figs = {m: {"kills": 0, "files": 0, "torn": 0, "tmp_left": 0, "requests": 0}
            for m in ("no fsync", "fsync")}
    mode = "no fsync"
    problems = []
    threads = [threading.Thread(target=run.client, daemon=True) for _ in range(N_CLIENTS)]
    t0 = time.monotonic()
    for t in threads:
        t.start()
    try:
        gen = 0
        while True:
            with run.lock:
                target = run.finished() + rng.randint(8, 24)
                if mode != "fsync":
                    target = min(target, FSYNC_FROM)  # so that one round has --fsync
                while run.finished() < min(target, len(specs)):
                    run.lock.wait(1.0)
                if run.finished() >= len(specs):
                    break
            time.sleep(rng.uniform(0.0, 0.02))
            with run.lock:
                at, acked_now = run.next, len(run.acked)
            os.kill(d.proc.pid, signal.SIGKILL)
            d.proc.wait()
            d.logf.close()
            check(d.proc.returncode == -signal.SIGKILL, "daemon exit %s", d.proc.returncode)
            left = kxtest.temporaries(d.root)
            killed = figs[mode]
            killed["kills"] += 1
            killed["tmp_left"] += len(left)
            gen += 1
            mode = "fsync" if run.finished() >= FSYNC_FROM else "no fsync"
            d.args = ["--fsync"] if mode == "fsync" else []
            d.log_path = os.path.join(d.tmp, "daemon.%d.log" % gen)
            d.start()
            log("kill %d near request %d (%d acknowledged): %d temporaries left by the kill; "
                "restarted%s" % (gen, at, acked_now, len(left),
                                 " with --fsync" if mode == "fsync" else ""))
            swept = "removed %d leftover" % len(left)
            if left and swept not in d.log():
                problems.append("restart %d: the log does not say %r: %s"
                                % (gen, swept, d.log()[-300:]))
            problems += check_root(run, "  after restart %d" % gen, killed)
            with run.lock:
                run.modes[gen] = mode
                run.gen = gen
                run.lock.notify_all()
        for t in threads:
            t.join(120)
        problems += check_root(run, "at the end", figs[mode])
    except BaseException:
        d.kill()
        raise
    finally:
        run.stopping = True
        with run.lock:
            run.lock.notify_all()
    elapsed = time.monotonic() - t0
    for i, m in run.req_mode.items():
        figs[m]["requests"] += 1
    for m, f in figs.items():
        log("%-8s: %d requests sent, %d kills, %d temporaries left by the kills (each restart "
            "must sweep them), %d files checked after its kills, %d torn "
            "or invalid" % (m, f["requests"], f["kills"], f["tmp_left"], f["files"], f["torn"]))
    partial = [i for i in run.interrupted
               if any(os.path.isfile(d.path(p)) for p in specs[i].paths)]
    log("%d acknowledged, %d refused, %d cut by a kill (%d of those left some files, each "
        "complete) in %.1fs" % (len(run.acked), len(run.refused), len(run.interrupted),
                                len(partial), elapsed))
    kills = sum(f["kills"] for f in figs.values())
    problems += run.problems
    try:
        check(not problems, "%d problem(s):\n      %s", len(problems),
              "\n      ".join(problems[:30]))
        check(kills >= 5, "only %d kills", kills)
        check(run.finished() == len(specs), "requests unaccounted for")
    except BaseException:
        d.kill()
        raise
    d.stop()


if __name__ == "__main__":
    sys.exit(R.run())
