#!/usr/bin/python3
"""The soak: kimodo-exportd under a mixed load for N seconds (default 600; ctest runs 60).

    /usr/bin/python3 tests/soak/soak.py [--seconds N | --minutes M]   (KX_BIN: the bin folder)

Load: clients sending good exports of every format and skeleton, each kind of refusal, a
slow client (a frame in small pieces), a deaf client (requests, never reads), SIGHUP every
10 s, kill -9 and a restart every quarter of the run (at least 30 s apart), and a disk that
fills and empties (the output root is a small tmpfs; a ballast file fills it for a while).
Hostile traffic alongside: bad frames (bad magic, header_len 0, a payload over
--max-payload), names a path or a terminal would act on (stems and array names with "..",
ESC, U+2028), log-forging ids, half-open clients (half a frame, then shutdown) and slow ones
(a frame never finished: --frame-timeout), and convert runs of every hostile reader input of
tests/integration/test_hostile_memory.py under /usr/bin/time.
Checks: every good request answered (unless the daemon was killed under it); the heap in
use of each daemon generation after its warm-up within +-10 % + 256 KiB (the median of its
last window against its first: no leak) and its resident memory grown by no more than its
heap + 10 %; no raw control character or forged line in the daemon's log;
each hostile convert refused or converted within --max-input + 64 MiB, nothing left when
refused; every acknowledged file opens (numpy for NPZ, BVH and CSV parsed) and has the bytes
of the first file of its kind (exports are deterministic); no temporary is left after a
restart; peak VmHWM of every daemon against --max-inflight + the overhead --help states.
Prints requests served, refusals by code, files checked, temporaries after each restart,
peak RSS against the bound; exits 1 on any lost or torn file, leftover temporary or RSS
over the bound."""
import argparse
import collections
import hashlib
import io
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "integration"))
import kxtest  # noqa: E402
import test_hostile_memory as hostile  # noqa: E402  (the generators of the hostile inputs)

MIB = 1 << 20
INFLIGHT = 256 * MIB
TMPFS = 96 * MIB
MAX_ELEMENTS = 200000
MAX_PAYLOAD = 16 * MIB
FRAME_TIMEOUT = 3
FORGED = "kimodo-exportd: FORGED"
WARM = 10.0      # seconds of a daemon generation before its memory is taken as settled
QUIET_EVERY = 5.0
QUARANTINE_MB = 16  # ASan's quarantine of freed blocks, in an ASan build
EXT = {"npz": ".npz", "bvh": ".bvh", "csv": ".csv", "amass": "_amass.npz"}


def kinds():
    """(name, arrays, fields, formats) of each good export."""
    out = []
    for name in kxtest.examples():
        skel = kxtest.skeleton_of(name)
        arrays = kxtest.clip(kxtest.load_example(name), 60)
        fmts = {"somaskel30": ["npz", "bvh"], "somaskel77": ["npz", "bvh"],
                "g1skel34": ["npz", "csv"], "smplx22": ["npz", "amass"]}.get(skel)
        if fmts and not any(k[2]["skeleton"] == skel for k in out):
            out.append((skel, arrays, {"skeleton": skel}, fmts))
            if skel == "somaskel30":  # a longer one: memory that counts against the bound
                long_clip = {k: np.ascontiguousarray(np.concatenate([v] * 50))
                             for k, v in arrays.items()}
                out.append(("somaskel30-long", long_clip, {"skeleton": skel}, ["npz"]))
    return out


def refusals(soma):
    """(code, frame bytes) of each kind of refusal."""
    hdr, pl = kxtest.export_request(soma, skeleton="somaskel30", output="r/x")
    bad_vals = dict(soma)
    bad_vals["global_rot_mats"] = soma["global_rot_mats"] * 2
    # B x T x J over --max-elements (MAX_ELEMENTS)
    g = soma["global_rot_mats"]
    big = np.ascontiguousarray(np.concatenate([g] * (MAX_ELEMENTS // (30 * len(g)) + 1)))
    return [
        ("bad_json", kxtest.pack_frame(b'{"op":')),
        ("bad_json", kxtest.pack_frame(b'\xef\xbb\xbf{"op":"ping"}')),
        ("unknown_op", kxtest.pack_frame({"op": "nope"})),
        ("bad_request", kxtest.pack_frame({"op": "export", "output": "r/y"})),
        ("bad_values", kxtest.pack_frame(*kxtest.export_request(bad_vals, skeleton="somaskel30",
                                                                output="r/v"))),
        ("unsupported_format", kxtest.pack_frame(dict(hdr, formats=["csv"]), pl)),
        ("bad_path", kxtest.pack_frame(dict(hdr, output="../escape"), pl)),
        ("bad_shape", kxtest.pack_frame(dict(hdr, arrays={"global_rot_mats": dict(
            hdr["arrays"]["global_rot_mats"], shape=[60, 31, 3, 3])}), pl)),
        ("too_large", kxtest.pack_frame(*kxtest.export_request(
            {"global_rot_mats": big}, skeleton="somaskel30", output="r/big"))),
    ]


def sanitized(binary):
    """True for an AddressSanitizer build (its runtime is linked into the binary)."""
    with open(binary, "rb") as f:
        return b"__asan_init" in f.read()


class Soak:
    def __init__(self, seconds):
        self.seconds = seconds
        self.lock = threading.Lock()
        self.served = 0
        self.codes = collections.Counter()
        self.acked = []            # (path, kind key) acknowledged and not yet deleted
        self.reference = {}        # kind key -> sha256 of the first file
        self.checked = 0
        self.problems = []
        self.tmp_after_restart = []
        self.peaks = []            # (pid, VmHWM bytes)
        self.stop = threading.Event()
        self.go = threading.Event()  # cleared while the daemon is let go quiet
        self.go.set()
        # (generation, monotonic time, VmRSS, heap in use, heap kept free) when quiet, bytes
        self.quiet = []
        self.gen = 0
        self.kills = 0             # kill -9 sent so far (a request under one may go unanswered)
        self.good_sent = 0
        self.good_answered = 0
        self.gen_start = {}
        self.hostile = collections.Counter()
        self.converts = collections.Counter()
        self.convert_peak = 0
        self.log_lines = 0

    # ---- the daemon ----------------------------------------------------------------

    def start(self):
        self.d.start()
        self.gen += 1
        self.gen_start[self.gen] = time.monotonic()

    def sample_rss(self):
        try:
            st = kxtest.status_kb(self.d.proc.pid)
            hwm = st["VmHWM"] * 1024
        except (OSError, KeyError, AttributeError):
            return
        with self.lock:
            if self.peaks and self.peaks[-1][0] == self.d.proc.pid:
                self.peaks[-1] = (self.d.proc.pid, max(hwm, self.peaks[-1][1]))
            else:
                self.peaks.append((self.d.proc.pid, hwm))

    def temporaries(self):
        """Temporaries of an earlier daemon (.kxtmp-PID-...; the new one's are its exports
        in flight, as its clients are back)."""
        mine = ".kxtmp-%d-" % self.d.proc.pid
        return [os.path.join(dp, f) for dp, _, fs in os.walk(self.d.root) for f in fs
                if f.startswith(".kxtmp-") and not f.startswith(mine)]

    # ---- the files -----------------------------------------------------------------

    def check_file(self, path, key):
        """Opens the file with its reader and compares its bytes with its kind's first."""
        full = self.d.path(path)
        try:
            with open(full, "rb") as f:
                data = f.read()
            if path.endswith(".npz"):
                with np.load(io.BytesIO(data)) as z:
                    for k in z.files:
                        z[k]
            elif path.endswith(".bvh"):
                text = data.decode()
                frames = int(re.search(r"Frames:\s*(\d+)", text).group(1))
                assert text.startswith("HIERARCHY") and frames > 0
                assert len(text.split("MOTION")[1].strip().splitlines()) == frames + 2
            elif path.endswith(".csv"):
                assert np.loadtxt(io.StringIO(data.decode()), delimiter=",").shape[1] == 36
        except Exception as e:
            self.problems.append("torn or unreadable %s: %r" % (path, e))
            return
        digest = hashlib.sha256(data).hexdigest()
        with self.lock:
            ref = self.reference.setdefault(key, digest)
            self.checked += 1
        if ref != digest:
            self.problems.append("%s differs from the first %s file" % (path, key))

    # ---- the clients ---------------------------------------------------------------

    def good_client(self, idx, kind_list):
        rng = random.Random(idx)
        n = 0
        while not self.stop.is_set():
            try:
                kills = self.kills  # a request on a connection a kill -9 ended goes unanswered
                with self.d.connect(timeout=60) as c:
                    for _ in range(50):
                        self.go.wait()
                        if self.stop.is_set():
                            break
                        skel, arrays, fields, fmts = rng.choice(kind_list)
                        stem = "g%d/%s_%d" % (idx, skel, n)
                        n += 1
                        with self.lock:
                            self.good_sent += 1
                        try:
                            r = c.export(arrays, output=stem, formats=fmts, **fields)
                        except (OSError, kxtest.Closed) as e:
                            if self.kills == kills and not self.stop.is_set():
                                self.problems.append("good request %s unanswered: %r" % (stem, e))
                            raise
                        with self.lock:
                            self.served += 1
                            self.good_answered += 1
                        if r.get("ok"):
                            for p in r["paths"]:
                                if not os.path.exists(self.d.path(p)):
                                    self.problems.append("acknowledged %s is missing" % p)
                                    continue
                                key = "%s %s" % (skel, "amass" if p.endswith("_amass.npz")
                                                 else os.path.splitext(p)[1])
                                self.check_file(p, key)
                                with self.lock:
                                    self.acked.append(p)
                            self.trim()
                        else:
                            with self.lock:
                                self.codes[kxtest.reply_error(r)[0]] += 1
            except (OSError, kxtest.Closed):
                time.sleep(0.2)  # the daemon was killed: reconnect after its restart

    def trim(self):
        """Keeps the tmpfs from filling with acknowledged files: old ones are checked again
        and removed."""
        with self.lock:
            old = self.acked[:-40] if len(self.acked) > 60 else []
            self.acked = self.acked[len(old):]
        for p in old:
            try:
                os.unlink(self.d.path(p))
            except FileNotFoundError:
                self.problems.append("acknowledged %s vanished" % p)

    def refusing_client(self, cases):
        while not self.stop.is_set():
            try:
                with self.d.connect(timeout=60) as c:
                    for want, frame in cases:
                        self.go.wait()
                        c.send(frame)
                        r = c.recv_reply()
                        code = kxtest.reply_error(r)[0]
                        with self.lock:
                            self.served += 1
                            self.codes[code] += 1
                        if code != want:
                            self.problems.append("refusal %s answered %r" % (want, r))
                        if self.stop.is_set():
                            break
            except (OSError, kxtest.Closed):
                time.sleep(0.2)

    def slow_and_deaf(self, soma):
        hdr, pl = kxtest.export_request(soma, skeleton="somaskel30", output="slow/x",
                                        formats=["npz"], overwrite=True)
        frame = kxtest.pack_frame(hdr, pl)
        while not self.stop.is_set():
            self.go.wait()
            try:
                with self.d.connect(timeout=60) as c:  # slow: the frame in 64 pieces
                    step = len(frame) // 64 + 1
                    for i in range(0, len(frame), step):
                        c.send(frame[i:i + step])
                        time.sleep(0.01)
                    r = c.recv_reply()
                    with self.lock:
                        self.served += 1
                        if not r.get("ok"):
                            self.codes[kxtest.reply_error(r)[0]] += 1
                with self.d.connect(timeout=60) as c:  # deaf: sends, never reads
                    for _ in range(8):
                        c.send(kxtest.pack_frame({"op": "ping"}))
            except (OSError, kxtest.Closed):
                time.sleep(0.2)

    # ---- hostile traffic -----------------------------------------------------------

    def hostile_frames(self, soma):
        """(what, frame bytes, the error code wanted, whether the daemon closes after it)."""
        hdr, pl = kxtest.export_request(soma, skeleton="somaskel30", output="h/x",
                                        formats=["npz"])
        big = kxtest.MAGIC + __import__("struct").pack("<IQ", len(b'{"op":"ping"}'),
                                                        MAX_PAYLOAD + 1) + b'{"op":"ping"}'
        forged = "p\n%s result=ok\x1b[2J\u2028" % FORGED
        cases = [
            ("bad magic", b"GET / HTTP/1.1\r\nHost: x\r\n\r\n", "bad_frame", True),
            ("header_len 0", kxtest.MAGIC + b"\0" * 12, "bad_frame", True),
            ("payload over --max-payload", big, "too_large", True),
            ("log-forging id", kxtest.pack_frame({"op": "ping", "id": forged}), None, False),
            ("array named ../../x", kxtest.pack_frame(dict(hdr, arrays={"../../x": dict(
                hdr["arrays"]["global_rot_mats"])}), pl), "any", False),
        ]
        for stem in ("../x", "/abs", "a\x1b[31m/b", "x\u2028y", "a\nb", "..\\..\\x"):
            cases.append(("stem %r" % stem, kxtest.pack_frame(dict(hdr, output=stem, id=forged),
                                                             pl), "any", False))
        return cases

    def hostile_client(self, soma):
        """Each hostile frame on its own connection: the refusal it must get, then a ping on
        the same connection when the daemon keeps it."""
        cases = self.hostile_frames(soma)
        while not self.stop.is_set():
            for what, frame, want, closes in cases:
                self.go.wait()
                if self.stop.is_set():
                    break
                try:
                    with self.d.connect(timeout=30) as c:
                        c.send(frame)
                        r = c.recv_reply()
                        code = kxtest.reply_error(r)[0]
                        if (want is None and code is not None) or \
                                (want not in (None, "any") and code != want) or \
                                (want == "any" and code is None):
                            self.problems.append("%s answered %r" % (what, r))
                        if closes:
                            if not c.is_closed(timeout=10):
                                self.problems.append("%s: connection kept" % what)
                        elif c.request({"op": "ping"}).get("ok") is not True:
                            self.problems.append("%s: no ping after it" % what)
                        with self.lock:
                            self.hostile[what.split(" ")[0] if what.startswith("stem") else what] += 1
                except (OSError, kxtest.Closed):
                    time.sleep(0.2)  # killed under it

    def half_open_and_slow(self, soma):
        """Half a frame then shutdown (the daemon sees the end mid-frame), and a frame
        never finished (refused at --frame-timeout): neither holds the daemon up."""
        import socket as _socket
        frame = kxtest.pack_frame(*kxtest.export_request(soma, skeleton="somaskel30",
                                                         output="h/half", formats=["npz"]))
        while not self.stop.is_set():
            self.go.wait()
            try:
                with self.d.connect(timeout=30) as c:
                    c.send(frame[:len(frame) // 2])
                    c.sock.shutdown(_socket.SHUT_WR)
                    try:
                        r = c.recv_reply()
                        if kxtest.reply_error(r)[0] != "bad_frame":
                            self.problems.append("half-open client answered %r" % r)
                    except kxtest.Closed:
                        pass  # closed without a reply is allowed for a frame never accepted
                with self.lock:
                    self.hostile["half-open"] += 1
                with self.d.connect(timeout=FRAME_TIMEOUT + 30) as c:
                    c.send(frame[:20])
                    r = c.recv_reply()
                    if kxtest.reply_error(r)[0] != "bad_frame":
                        self.problems.append("slow client answered %r" % r)
                with self.lock:
                    self.hostile["slow (frame timeout)"] += 1
            except (OSError, kxtest.Closed):
                time.sleep(0.2)

    def hostile_converts(self, cases, work):
        """convert --max-input 64M of each hostile reader input, in turn, under time -v."""
        k = 0
        while not self.stop.is_set():
            for what, args, refusal in cases:
                if self.stop.is_set():
                    break
                out = os.path.join(work, "out%d" % k)
                k += 1
                try:
                    rc, err, rss = hostile.peak_rss([kxtest.CLI, "convert", "-o", out, "--to",
                                                     "npz", "--max-input", str(hostile.CAP)]
                                                    + args)
                except subprocess.TimeoutExpired:
                    self.problems.append("convert of %s timed out" % what)
                    continue
                got = hostile.files_under(out)
                if rc not in (0, 2) or (refusal is not None and rc != 2):
                    self.problems.append("convert of %s: exit %d: %s" % (what, rc, err[-300:]))
                if rc != 0 and got:
                    self.problems.append("convert of %s refused but left %s" % (what, got))
                if [f for f in got if ".kxtmp" in f]:
                    self.problems.append("convert of %s left temporaries %s" % (what, got))
                if not 0 < rss < hostile.CAP + hostile.SLACK:
                    self.problems.append("convert of %s: peak RSS %d MiB" % (what, rss >> 20))
                with self.lock:
                    self.converts["refused" if rc == 2 else "converted"] += 1
                    self.convert_peak = max(self.convert_peak, rss)
                subprocess.run(["rm", "-rf", out])

    def check_log(self):
        """No raw control character, U+2028 or forged line in the daemon's log."""
        text = self.d.log()
        self.log_lines += len(text.splitlines())
        if "\x1b" in text or "\u2028" in text or \
                any(l.startswith(FORGED) for l in text.splitlines()):
            self.problems.append("generation %d: a raw control character or a forged line "
                                 "in the log" % self.gen)

    def sample_quiet(self):
        """Holds the clients back (at most 2.5 s, under --idle-timeout) until the daemon has
        nothing in flight, then samples VmRSS: what it keeps between requests, the figure a
        leak grows."""
        self.go.clear()
        try:
            time.sleep(0.5)
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:
                st = self.d.stats()
                if st.get("inflight_bytes") == 0 and st.get("workers_busy") == 0 and \
                        st.get("queue_depth") == 0:
                    rss = kxtest.status_kb(self.d.proc.pid)["VmRSS"] * 1024
                    with self.lock:
                        self.quiet.append((self.gen, time.monotonic(), rss,
                                           st.get("heap_in_use_bytes", 0),
                                           st.get("heap_free_bytes", 0)))
                    return
                time.sleep(0.05)
        except (OSError, KeyError, kxtest.Closed):
            pass
        finally:
            self.go.set()

    def leak_check(self):
        """Per generation, the quiet samples after a warm-up of WARM s, the median of the
        first third of them against the last third's: (generation, figure, first MiB, last
        MiB, change, allowed MiB) of each generation long enough.
        A leak is memory allocated and never freed: the heap in use (stats'
        heap_in_use_bytes, under 1 MiB when quiet) must stay within +-10 % + 256 KiB (what
        the idle connections' buffers move by; a leak of 1 KiB a request exceeds it within
        a 60 s run). The heap kept free is the allocator's
        high-water mark (M_TRIM_THRESHOLD 64 MiB keeps freed arrays for the next request),
        which steps up when a larger mix of requests first meets in one arena; so VmRSS may
        grow by what the heap grew (in use + kept free) and 10 % more, not beyond: memory
        outside malloc (mappings, stacks) that grows is caught there. Where the allocator
        does not report (ASan's), VmRSS alone, +-10 % and its quarantine."""
        out = []
        asan = sanitized(kxtest.DAEMON)
        for gen, t0 in sorted(self.gen_start.items()):
            qs = [q[2:] for q in self.quiet if q[0] == gen and q[1] >= t0 + WARM]
            if len(qs) < 3:
                continue
            k = max(1, len(qs) // 3)

            def med(vals):
                return sorted(vals)[len(vals) // 2] / MIB
            first, last = qs[:k], qs[-k:]
            rss_a, rss_b = med([q[0] for q in first]), med([q[0] for q in last])
            heap_a = med([q[1] + q[2] for q in first])
            heap_b = med([q[1] + q[2] for q in last])
            if all(q[1] > 0 for q in qs):
                use_a, use_b = med([q[1] for q in first]), med([q[1] for q in last])
                out.append((gen, "heap in use", use_a, use_b, use_b / use_a - 1,
                            0.10 * use_a + 0.25))
                grown = max(0.0, heap_b - heap_a)
                out.append((gen, "VmRSS", rss_a, rss_b, rss_b / rss_a - 1,
                            0.10 * rss_a + grown))
            else:
                slack = QUARANTINE_MB if asan else 0
                out.append((gen, "VmRSS", rss_a, rss_b, rss_b / rss_a - 1,
                            0.10 * rss_a + slack))
        return out

    # ---- the run -------------------------------------------------------------------

    def run(self):
        mnt = tempfile.mkdtemp(prefix="kx-soak-")
        tmpfs = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=%d" % TMPFS, "tmpfs", mnt],
                               capture_output=True).returncode == 0
        overhead = int(re.search(r"max-inflight \+ (\d+) MiB", subprocess.run(
            [kxtest.DAEMON, "--help"], capture_output=True, text=True).stdout).group(1))
        bound = INFLIGHT + overhead * MIB
        asan = sanitized(kxtest.DAEMON)
        if asan:
            # The stated bound is the shipped build's. ASan adds its shadow memory and its
            # quarantine of freed blocks (capped here at 16 MiB), allowed for as 128 MiB more
            # (measured: 103 MiB peak in 40 s against 61 MiB for the plain build).
            os.environ["ASAN_OPTIONS"] = (os.environ.get("ASAN_OPTIONS", "") +
                                          ":quarantine_size_mb=%d" % QUARANTINE_MB).lstrip(":")
            bound += 128 * MIB
        self.d = kxtest.Daemon(args=["--workers", "2", "--max-inflight", str(INFLIGHT),
                                     "--max-elements", str(MAX_ELEMENTS), "--idle-timeout", "5",
                                     "--max-payload", str(MAX_PAYLOAD),
                                     "--frame-timeout", str(FRAME_TIMEOUT)])
        self.d.root = os.path.join(mnt, "root")
        print("soak: %d s, --max-inflight %d MiB, bound %d MiB%s, root on %s" % (
            self.seconds, INFLIGHT // MIB, bound // MIB,
            " (an ASan build: the sanitizer's allowance included)" if asan else "",
            "a %d MiB tmpfs" % (TMPFS // MIB) if tmpfs else "the test folder (no tmpfs)"),
            flush=True)
        self.start()
        kind_list = kinds()
        soma = next(k[1] for k in kind_list if k[0] == "somaskel30")
        threads = [threading.Thread(target=self.good_client, args=(i, kind_list), daemon=True)
                   for i in range(3)]
        work = tempfile.mkdtemp(prefix="kx-soak-hostile-")
        cases = hostile.make_cases(work)
        threads += [threading.Thread(target=self.refusing_client, args=(refusals(soma),),
                                     daemon=True),
                    threading.Thread(target=self.slow_and_deaf, args=(soma,), daemon=True),
                    threading.Thread(target=self.hostile_client, args=(soma,), daemon=True),
                    threading.Thread(target=self.half_open_and_slow, args=(soma,), daemon=True),
                    threading.Thread(target=self.hostile_converts, args=(cases, work),
                                     daemon=True)]
        for t in threads:
            t.start()
        t0 = time.monotonic()
        kill_every = max(30.0, self.seconds / 4.0)
        next_kill, next_hup, next_fill = t0 + kill_every, t0 + 10, t0 + 15
        next_quiet = t0 + QUIET_EVERY
        ballast = os.path.join(mnt, "ballast")
        fills = 0
        try:
            while time.monotonic() - t0 < self.seconds:
                time.sleep(0.1)
                self.sample_rss()
                now = time.monotonic()
                if now >= next_quiet:
                    self.sample_quiet()
                    next_quiet = time.monotonic() + QUIET_EVERY
                if now >= next_hup:
                    os.kill(self.d.proc.pid, signal.SIGHUP)
                    next_hup = now + 10
                if tmpfs and now >= next_fill:
                    if os.path.exists(ballast):
                        os.unlink(ballast)
                        next_fill = now + 12
                    else:  # fill the disk: exports get io_error until the ballast goes
                        subprocess.run(["dd", "if=/dev/zero", "of=" + ballast, "bs=1M"],
                                       capture_output=True)
                        fills += 1
                        next_fill = now + 4
                if now >= next_kill and now - t0 < self.seconds - 5:
                    self.kills += 1
                    os.kill(self.d.proc.pid, signal.SIGKILL)
                    self.check_log()  # each start begins a new log
                    self.d.proc.wait()
                    self.start()
                    left = self.temporaries()
                    self.tmp_after_restart.append(len(left))
                    if left:
                        self.problems.append("temporaries after restart %d: %s" % (
                            self.gen - 1, left[:5]))
                    next_kill = now + kill_every
        finally:
            self.stop.set()
            for t in threads:
                t.join(timeout=60)
            self.sample_rss()
            with self.lock:
                for p in self.acked:  # every acknowledged file still there and whole
                    if not os.path.exists(self.d.path(p)):
                        self.problems.append("acknowledged %s lost" % p)
            self.d.kill()
            shutil.rmtree(work, ignore_errors=True)
            self.check_log()
            if tmpfs:
                subprocess.run(["umount", mnt])
            self.d.cleanup()
        peak = max(h for _, h in self.peaks)
        print("requests served: %d" % self.served)
        print("refusals by code: %s" % ", ".join("%s %d" % kv for kv in sorted(self.codes.items())))
        print("files checked: %d (%d kinds, each byte-identical to its first)" % (
            self.checked, len(self.reference)))
        print("daemon generations: %d (kill -9 + restart %d times); SIGHUP every 10 s; disk "
              "filled %d times" % (self.gen, self.gen - 1, fills))
        print("temporaries left after each restart: %s" % self.tmp_after_restart)
        print("daemon log: %d lines checked, no raw control character or forged line" %
              self.log_lines if not any("forged" in p for p in self.problems) else
              "daemon log: FORGED")
        print("good requests: %d sent, %d answered (the rest under a kill -9)" % (
            self.good_sent, self.good_answered))
        print("hostile requests: %s" % ", ".join("%s %d" % kv for kv in sorted(
            self.hostile.items())))
        print("hostile converts: %s; peak RSS %.0f MiB against %d MiB" % (
            ", ".join("%s %d" % kv for kv in sorted(self.converts.items())),
            self.convert_peak / MIB, (hostile.CAP + hostile.SLACK) // MIB))
        for gen, t0 in sorted(self.gen_start.items()):
            qs = [q for q in self.quiet if q[0] == gen]
            print("generation %d, quiet every %g s, MiB: VmRSS %s; heap in use %s; heap kept "
                  "free %s" % (gen, QUIET_EVERY, *(" ".join("%.2f" % (q[i] / MIB) for q in qs)
                                                   for i in (2, 3, 4))))
        leaks = self.leak_check()
        print("after %g s of warm-up, first third -> last, per generation%s: %s" % (
            WARM, " (ASan: its %d MiB quarantine allowed for)" % QUARANTINE_MB if asan else "",
            "; ".join("%d: %s %.2f -> %.2f MiB (%+.1f %%, allowed %.2f MiB)" % (
                gen, what, a, b, 100 * x, allow) for gen, what, a, b, x, allow in leaks)
            or "no generation long enough"))
        for gen, what, a, b, x, allow in leaks:
            if abs(b - a) > allow:
                self.problems.append("generation %d: %s %.1f -> %.1f MiB (%+.1f %%)" % (
                    gen, what, a, b, 100 * x))
        if not leaks:
            self.problems.append("no generation long enough to check VmRSS")
        if not self.hostile or not self.converts:
            self.problems.append("no hostile traffic ran")
        print("peak VmHWM %.1f MiB (per generation: %s) against the bound %d MiB" % (
            peak / MIB, ", ".join("%.0f" % (h / MIB) for _, h in self.peaks), bound // MIB))
        if peak > bound:
            self.problems.append("VmHWM %.1f MiB over the bound %d MiB" % (peak / MIB,
                                                                           bound // MIB))
        if self.gen < 2:
            self.problems.append("no kill -9 and restart happened")
        for p in self.problems[:30]:
            print("PROBLEM: " + p)
        print("soak: %s" % ("FAILED, %d problem(s)" % len(self.problems) if self.problems
                            else "passed"), flush=True)
        return 1 if self.problems else 0


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--minutes", type=float, help="the same in minutes (--minutes 10)")
    a = ap.parse_args()
    sys.exit(Soak(a.minutes * 60 if a.minutes else a.seconds).run())
