"""Shared helpers for the integration tests (stdlib + numpy; run with /usr/bin/python3).

- Daemon: starts kimodo-exportd ($KX_BIN/kimodo-exportd) on a temporary Unix socket and
  output root (optionally also TCP on 127.0.0.1), waits until it answers a ping, stops it
  with SIGTERM and checks that it exits 0.
- Conn: a raw KXP1 client written from /work/shared/PROTOCOL.md (not from the C code), for
  requests the C client would refuse to build.
- run_cli: runs kimodo-export and reports what it printed.
- Runner: plain test functions, each printing what it tried and saw; a final
  "N passed, M failed, K skipped" line; exit 1 on any failure, else SKIP_EXIT (77, ctest's
  SKIP_RETURN_CODE) when a test skipped, else 0. skip(reason) skips a test; with CI=true in
  the environment a skip is a failure (the CI machine can do everything) unless the caller
  says the skip is one CI may have (allowed_in_ci: a check that cannot mean anything in this
  build, not a missing tool).
"""
import hashlib
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
import traceback
import zipfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
SOURCE = os.environ.get("KX_SOURCE") or os.path.normpath(os.path.join(HERE, "..", ".."))
DATA = os.environ.get("KX_TEST_DATA") or os.path.join(SOURCE, "tests", "data")
BIN = os.environ.get("KX_BIN") or os.path.join(SOURCE, "build", "bin")
DAEMON = os.path.join(BIN, "kimodo-exportd")
CLI = os.path.join(BIN, "kimodo-export")
EXAMPLES_DIR = os.path.join(DATA, "examples")

sys.path.insert(0, os.path.join(SOURCE, "tests", "tools"))
import kimodo_ref  # noqa: E402  (after the path is set)

MAGIC = b"KXP1"
TOL = 1e-4


def log(*args):
    print("   ", *args, flush=True)


# ---- test data ---------------------------------------------------------------

def examples():
    """Names of the example clips, sorted."""
    return sorted(d for d in os.listdir(EXAMPLES_DIR)
                  if os.path.isfile(os.path.join(EXAMPLES_DIR, d, "motion.npz")))


def example_path(name):
    return os.path.join(EXAMPLES_DIR, name, "motion.npz")


def with_arrays(base, **changes):
    """A copy of the arrays dict base with some replaced (None removes one)."""
    a = dict(base)
    for k, v in changes.items():
        if v is None:
            a.pop(k, None)
        else:
            a[k] = v
    return a


def load_example(name):
    """The clip's arrays by name, in file order."""
    with np.load(example_path(name), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def skeleton_of(name):
    """Input skeleton of an example clip, from its joint count."""
    j = load_example(name)["global_rot_mats"].shape[1]
    return {30: "somaskel30", 77: "somaskel77", 34: "g1skel34", 22: "smplx22"}[j]


def clip(arrays, frames):
    """The first `frames` frames of every array of one sample."""
    return {k: np.ascontiguousarray(v[:frames]) for k, v in arrays.items()}


def expected_npz(inputs, skeleton, batched=False):
    """Expected Kimodo NPZ arrays: a dict for one sample, or a list of dicts for a batch."""
    if not batched:
        return kimodo_ref.kimodo_npz_arrays(inputs, skeleton)
    B = next(iter(inputs.values())).shape[0]
    return [kimodo_ref.kimodo_npz_arrays({k: v[b] for k, v in inputs.items()}, skeleton)
            for b in range(B)]


def check_npz(path, expected, tol=TOL, compressed=None):
    """Checks one written Kimodo NPZ against the expected arrays. Returns a list of problems
    (empty when it matches): key set and order, dtypes, shapes, values within tol."""
    problems = []
    if not os.path.isfile(path):
        return ["%s does not exist" % path]
    if compressed is not None:
        with zipfile.ZipFile(path) as zf:
            kinds = {i.filename: i.compress_type for i in zf.infolist()}
        want = zipfile.ZIP_DEFLATED if compressed else zipfile.ZIP_STORED
        bad = [n for n, k in kinds.items() if k != want]
        if bad:
            problems.append("members %s are not %s" % (bad, "deflated" if compressed else "stored"))
    with np.load(path, allow_pickle=False) as z:
        keys = list(z.files)
        if keys != list(expected.keys()):
            problems.append("keys %s, expected %s" % (keys, list(expected.keys())))
        for k, want in expected.items():
            if k not in keys:
                continue
            got = z[k]
            wdt = np.dtype(bool) if k == "foot_contacts" else want.dtype
            if got.dtype != wdt:
                problems.append("%s: dtype %s, expected %s" % (k, got.dtype, wdt))
            if got.shape != want.shape:
                problems.append("%s: shape %s, expected %s" % (k, got.shape, want.shape))
                continue
            if got.dtype == bool or want.dtype == bool:
                if not np.array_equal(got, want):
                    problems.append("%s: %d values differ" % (k, int((got != want).sum())))
            else:
                diff = float(np.max(np.abs(got.astype(np.float64) - want.astype(np.float64)),
                                    initial=0.0))
                if not diff <= tol:  # also catches NaN
                    problems.append("%s: max |diff| %.3g > %g" % (k, diff, tol))
    return problems


# ---- output tree snapshots -----------------------------------------------------

def snapshot(root):
    """Every folder and file below root (hidden temporaries included) with a content hash."""
    tree = {}
    for dirpath, dirnames, filenames in os.walk(root):
        rel = os.path.relpath(dirpath, root)
        for d in dirnames:
            tree[os.path.normpath(os.path.join(rel, d)) + "/"] = "dir"
        for f in filenames:
            p = os.path.join(dirpath, f)
            with open(p, "rb") as fh:
                tree[os.path.normpath(os.path.join(rel, f))] = hashlib.sha1(fh.read()).hexdigest()
    return tree


def tree_diff(before, after):
    """Human-readable differences between two snapshots ([] when equal)."""
    out = []
    for k in sorted(set(before) | set(after)):
        if k not in before:
            out.append("new: " + k)
        elif k not in after:
            out.append("gone: " + k)
        elif before[k] != after[k]:
            out.append("changed: " + k)
    return out


# ---- raw KXP1 client -------------------------------------------------------------

def pack_frame(header, payload=b""):
    """header: dict (JSON-encoded here) or bytes (sent as is)."""
    hb = header if isinstance(header, (bytes, bytearray)) else json.dumps(header).encode()
    return MAGIC + struct.pack("<IQ", len(hb), len(payload)) + hb + bytes(payload)


def export_request(arrays, **fields):
    """Header dict and payload bytes for an export of numpy arrays (dict, in order).
    Arrays are packed back to back; dtype strings are numpy's own (arr.dtype.str)."""
    hdr = {"op": "export"}
    hdr.update(fields)
    descs, parts, off = {}, [], 0
    for name, a in arrays.items():
        a = np.ascontiguousarray(a)
        b = a.tobytes()
        descs[name] = {"dtype": a.dtype.str, "shape": list(a.shape), "offset": off}
        parts.append(b)
        off += len(b)
    hdr["arrays"] = descs
    return hdr, b"".join(parts)


class Closed(Exception):
    pass


class Conn:
    """A blocking KXP1 connection."""

    def __init__(self, unix=None, tcp=None, timeout=60.0, sndbuf=None):
        if unix is not None:
            self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            self.peer = "unix:" + unix
            addr = unix
        else:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.peer = "%s:%d" % tcp
            addr = tcp
        if sndbuf is not None:
            # a small send buffer means a sent frame larger than it has been partly read
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, sndbuf)
        self.sock.settimeout(timeout)
        self.sock.connect(addr)
        self.buf = b""

    def close(self):
        self.sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def send(self, data):
        self.sock.sendall(data)

    def send_frame(self, header, payload=b""):
        self.send(pack_frame(header, payload))

    def _read(self, n):
        while len(self.buf) < n:
            chunk = self.sock.recv(1 << 16)
            if not chunk:
                raise Closed("connection closed after %d of %d bytes" % (len(self.buf), n))
            self.buf += chunk
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def recv_reply(self):
        """The next reply as a dict; raises Closed on end of stream."""
        prefix = self._read(16)
        if prefix[:4] != MAGIC:
            raise AssertionError("reply magic %r" % prefix[:4])
        hlen, plen = struct.unpack("<IQ", prefix[4:])
        header = self._read(hlen)
        if plen:
            self._read(plen)
        if plen != 0:
            raise AssertionError("reply has payload_len %d, expected 0" % plen)
        return json.loads(header.decode("utf-8"))

    def request(self, header, payload=b""):
        self.send_frame(header, payload)
        return self.recv_reply()

    def export(self, arrays, **fields):
        hdr, payload = export_request(arrays, **fields)
        return self.request(hdr, payload)

    def is_closed(self, timeout=10.0):
        """True when the daemon has closed the connection (EOF or reset) with nothing
        left to read."""
        old = self.sock.gettimeout()
        self.sock.settimeout(timeout)
        try:
            if self.buf:
                return False
            data = self.sock.recv(1)
            if data:
                self.buf += data
                return False
            return True
        except (ConnectionResetError, BrokenPipeError):
            return True
        except socket.timeout:
            return False
        finally:
            self.sock.settimeout(old)


def reply_error(reply):
    """(code, message) of an error reply; (None, None) when ok."""
    if reply.get("ok") is True:
        return None, None
    e = reply.get("error") or {}
    return e.get("code"), e.get("message")


# ---- the daemon ------------------------------------------------------------------

def free_tcp_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Daemon:
    """kimodo-exportd on a temporary socket and root. Use as a context manager, or call
    start() and stop()."""

    def __init__(self, tcp=False, token=None, args=()):
        # sun_path holds 108 bytes: fall back to /tmp when $TMPDIR is deep
        base = tempfile.gettempdir()
        self.tmp = tempfile.mkdtemp(prefix="kx-it-", dir=base if len(base) < 64 else "/tmp")
        self.root = os.path.join(self.tmp, "root")
        self.sock_path = os.path.join(self.tmp, "kx.sock")
        self.log_path = os.path.join(self.tmp, "daemon.log")
        self.tcp = ("127.0.0.1", free_tcp_port()) if tcp else None
        self.token_file = None
        if token is not None:
            self.token_file = os.path.join(self.tmp, "token")
            with open(self.token_file, "w") as f:
                f.write(token + "\n")
        self.args = list(args)
        self.proc = None

    def argv(self):
        a = [DAEMON, "--root", self.root, "--unix", self.sock_path]
        if self.tcp:
            a += ["--tcp", "%s:%d" % self.tcp]
        if self.token_file:
            a += ["--token-file", self.token_file]
        return a + self.args

    def start(self, timeout=30.0):
        if not os.access(DAEMON, os.X_OK):
            raise RuntimeError("no daemon binary at %s (set KX_BIN)" % DAEMON)
        self.logf = open(self.log_path, "wb")
        log("start:", " ".join(self.argv()))
        self.proc = subprocess.Popen(self.argv(), stdout=self.logf, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout
        last = None
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError("daemon exited with %d during start-up:\n%s"
                                   % (self.proc.returncode, self.log()))
            try:
                r = self.ping()
                if self.tcp:
                    with self.connect_tcp(timeout=5) as c:
                        r = c.request({"op": "ping"})
                if r.get("ok") is True:
                    log("daemon up (pid %d), ping says %s" % (self.proc.pid, r))
                    return self
                last = r
            except (OSError, Closed) as e:
                last = e
            time.sleep(0.05)
        self.kill()
        raise RuntimeError("daemon did not answer a ping within %gs (last: %r)\n%s"
                           % (timeout, last, self.log()))

    def ping(self):
        with self.connect(timeout=5) as c:
            return c.request({"op": "ping"})

    def stats(self):
        with self.connect(timeout=10) as c:
            return c.request({"op": "stats"})

    def connect(self, timeout=60.0, sndbuf=None):
        return Conn(unix=self.sock_path, timeout=timeout, sndbuf=sndbuf)

    def connect_tcp(self, timeout=60.0):
        return Conn(tcp=self.tcp, timeout=timeout)

    def log(self):
        try:
            with open(self.log_path, "rb") as f:
                return f.read().decode("utf-8", "replace")
        except OSError:
            return ""

    def terminate(self):
        """Sends SIGTERM now (does not wait)."""
        self.proc.send_signal(signal.SIGTERM)

    def wait(self, timeout=60.0):
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError("daemon still running %gs after SIGTERM\n%s"
                                 % (timeout, self.log()))

    def stop(self, timeout=60.0):
        """SIGTERM, wait, and check the exit status is 0 and the socket file is gone."""
        if self.proc is None or self.proc.poll() is not None:
            rc = None if self.proc is None else self.proc.returncode
            raise AssertionError("daemon was not running at stop (exit %s)\n%s" % (rc, self.log()))
        self.terminate()
        rc = self.wait(timeout)
        self.logf.close()
        log("daemon stopped, exit status %d" % rc)
        if rc != 0:
            raise AssertionError("daemon exited %d after SIGTERM\n%s" % (rc, self.log()))
        if os.path.exists(self.sock_path):
            raise AssertionError("socket file %s still exists after shutdown" % self.sock_path)
        self.cleanup()
        return rc

    def cleanup(self):
        """Removes the temporary folder (kept when a test failed, for a look)."""
        if self.proc is None or self.proc.poll() is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)

    def kill(self):
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    def __enter__(self):
        return self.start()

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.stop()
        else:
            self.kill()
        return False

    def path(self, rel):
        return os.path.join(self.root, rel)


# ---- the CLI ----------------------------------------------------------------------

class CliResult:
    def __init__(self, argv, proc):
        self.argv = argv
        self.rc = proc.returncode
        self.out = proc.stdout.decode("utf-8", "replace")
        self.err = proc.stderr.decode("utf-8", "replace")

    def lines(self):
        return [l for l in self.out.splitlines() if l]


def run_cli(args, timeout=120.0, quiet=False):
    argv = [CLI] + [str(a) for a in args]
    proc = subprocess.run(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, timeout=timeout)
    r = CliResult(argv, proc)
    if not quiet:
        shown = " ".join(os.path.basename(a) if a.startswith(EXAMPLES_DIR) else a
                         for a in r.argv[1:])
        log("$ kimodo-export %s -> exit %d" % (shown, r.rc))
        for l in r.out.splitlines()[:12]:
            log("  out: " + l)
        for l in r.err.splitlines()[:6]:
            log("  err: " + l)
    return r


# ---- the runner --------------------------------------------------------------------

class Failure(AssertionError):
    pass


SKIP_EXIT = 77  # tests/CMakeLists.txt: SKIP_RETURN_CODE


class Skipped(Exception):
    def __init__(self, reason, allowed_in_ci=False):
        Exception.__init__(self, reason)
        self.reason = reason
        self.allowed_in_ci = allowed_in_ci


def in_ci():
    return os.environ.get("CI", "").lower() == "true"


def skip(reason, allowed_in_ci=False):
    """Ends the current test as skipped (a failure under CI=true unless allowed_in_ci)."""
    raise Skipped(reason, allowed_in_ci)


def status_kb(pid):
    """VmSize, VmRSS, VmHWM of a process in KiB, from /proc."""
    out = {}
    with open("/proc/%d/status" % pid) as f:
        for line in f:
            k, _, v = line.partition(":")
            if k in ("VmSize", "VmRSS", "VmHWM"):
                out[k] = int(v.split()[0])
    return out


def stats_when(d, pred, what, timeout=60.0):
    """The first stats reply for which pred holds."""
    box = []

    def cond():
        st = d.stats()
        if pred(st):
            box.append(st)
            return True
        return False
    wait_for(cond, what, timeout)
    return box[0]


def account_of(hdr, payload):
    """The daemon's memory account for this export: what stats shows while it is held
    half sent."""
    with Daemon() as d:
        c = d.connect()
        frame = pack_frame(hdr, payload)
        c.send(frame[:len(frame) // 2])
        st = stats_when(d, lambda s: s.get("inflight_bytes", 0) > 0, "admission")
        c.close()
        return st["inflight_bytes"]


def wait_for(cond, what, timeout=60.0):
    """Polls cond() until it holds and returns its value; fails after timeout (a hang guard,
    not a measurement)."""
    deadline = time.monotonic() + timeout
    while True:
        v = cond()
        if v:
            return v
        if time.monotonic() > deadline:
            raise Failure("gave up waiting for " + what)
        time.sleep(0.02)


def check(cond, msg, *args):
    """Fails the current test with msg when cond is false."""
    if not cond:
        raise Failure(msg % args if args else msg)


def check_equal(got, want, what):
    if got != want:
        raise Failure("%s: got %r, expected %r" % (what, got, want))


class Runner:
    def __init__(self, name):
        self.name = name
        self.tests = []

    def test(self, fn):
        self.tests.append(fn)
        return fn

    def _one(self, title, doc, fn, args):
        """Runs one test; returns "pass", "fail" or "skip"."""
        print("== %s%s" % (title, (": " + doc) if doc else ""), flush=True)
        try:
            fn(*args)
            print("   PASS %s" % title, flush=True)
            return "pass"
        except Skipped as e:
            if in_ci() and not e.allowed_in_ci:
                print("   FAIL %s: skipped under CI=true, where it must run: %s"
                      % (title, e.reason), flush=True)
                return "fail"
            print("   SKIPPED: %s (%s)" % (e.reason, title), flush=True)
            self.skipped.append((title, e.reason))
            return "skip"
        except Exception as e:  # a failing test must not stop the others
            print("   FAIL %s: %s" % (title, e), flush=True)
            if not isinstance(e, Failure):
                traceback.print_exc(file=sys.stdout)
            return "fail"

    def run(self, *args, setup=None, teardown=None):
        """Runs setup (returning the tests' arguments), every test, then teardown; each
        counts as a test. Prints "N passed, M failed, K skipped"; returns the exit status
        (1 on a failure, SKIP_EXIT when something skipped, else 0)."""
        counts = {"pass": 0, "fail": 0, "skip": 0}
        self.skipped = []
        ok = True
        if setup is not None:
            box = []
            res = self._one("setup", "start the daemon", lambda: box.append(setup()), ())
            counts[res] += 1
            ok = res == "pass"
            if ok:
                args = (box[0],) + args
        for fn in self.tests if ok else []:
            doc = (fn.__doc__ or "").strip().splitlines()
            counts[self._one(fn.__name__, doc[0] if doc else "", fn, args)] += 1
        if teardown is not None and ok:
            counts[self._one("teardown", "stop the daemon (SIGTERM, exit 0, socket removed)",
                             teardown, args[:1])] += 1
        for title, reason in self.skipped:
            print("%s: SKIPPED %s: %s" % (self.name, title, reason), flush=True)
        line = "%d passed, %d failed, %d skipped" % (counts["pass"], counts["fail"],
                                                      counts["skip"])
        print("%s: %s" % (self.name, line), flush=True)
        print(line, flush=True)
        if counts["fail"]:
            return 1
        return SKIP_EXIT if counts["skip"] else 0

    def run_with_daemon(self, **daemon_kwargs):
        """Runs every test against one daemon started for this file."""
        box = []

        def setup():
            d = Daemon(**daemon_kwargs)
            box.append(d)
            return d.start()

        def teardown(d):
            d.stop()

        try:
            return self.run(setup=setup, teardown=teardown)
        finally:
            for d in box:
                d.kill()


# ---- output file checks (crash safety, disk full) -------------------------------------

TMP_PREFIX = ".kxtmp-"  # the daemon's temporaries (daemon/engine/store/path.h KX_TMP_PREFIX)


def temporaries(root):
    """Relative paths of the daemon's temporaries below root."""
    return sorted(os.path.relpath(os.path.join(dp, f), root)
                  for dp, _, fs in os.walk(root) for f in fs if f.startswith(TMP_PREFIX))


def output_files(root):
    """Relative paths of every regular file below root (temporaries included), sorted."""
    return sorted(os.path.relpath(os.path.join(dp, f), root)
                  for dp, _, fs in os.walk(root) for f in fs)


def validate_npz(path, shapes=None):
    """Problems of one .npz ([] when complete and valid): the zip's CRCs (testzip), numpy
    loads every member and reads every array; shapes: optional {name: shape} to match."""
    problems = []
    try:
        with zipfile.ZipFile(path) as zf:
            bad = zf.testzip()
            if bad is not None:
                problems.append("CRC mismatch in member %s" % bad)
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: np.asarray(z[k]) for k in z.files}
        if not arrays:
            problems.append("no arrays")
        for k, want in (shapes or {}).items():
            if k not in arrays:
                problems.append("%s missing" % k)
            elif arrays[k].shape != tuple(want):
                problems.append("%s: shape %s, expected %s" % (k, arrays[k].shape, tuple(want)))
    except Exception as e:  # a torn file fails somewhere in here
        problems.append("%s: %s" % (type(e).__name__, e))
    return problems


def parse_bvh_strict(text):
    """(frames, channels, problems) of a BVH text: HIERARCHY with balanced braces, ROOT then
    JOINT/End Site blocks each with OFFSET (3 numbers) and CHANNELS (ROOT/JOINT), MOTION,
    "Frames: N", "Frame Time: t", then exactly N lines of exactly `channels` finite numbers
    (single spaces; one after the last, as Kimodo's writer leaves it, is allowed), and a final
    newline."""
    problems = []
    if not text.endswith("\n"):
        problems.append("does not end with a newline")
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    if not lines or lines[0] != "HIERARCHY":
        return 0, 0, problems + ["no HIERARCHY line"]
    depth, channels, i, n_joints, saw_root, pending = 0, 0, 1, 0, False, None
    while i < len(lines) and lines[i] != "MOTION":
        tok = lines[i].split()
        i += 1
        if not tok:
            problems.append("empty hierarchy line %d" % i)
        elif tok[0] in ("ROOT", "JOINT") or tok[:2] == ["End", "Site"]:
            if (tok[0] == "ROOT") == saw_root or (tok[0] == "ROOT" and depth != 0):
                problems.append("line %d: misplaced %s" % (i, tok[0]))
            saw_root = True
            pending = tok[0]
        elif tok == ["{"]:
            if pending is None:
                problems.append("line %d: '{' without a joint" % i)
            depth += 1
            pending = None
            n_joints += 1
        elif tok == ["}"]:
            depth -= 1
            if depth < 0:
                problems.append("line %d: unbalanced '}'" % i)
        elif tok[0] == "OFFSET":
            if len(tok) != 4:
                problems.append("line %d: OFFSET with %d numbers" % (i, len(tok) - 1))
            else:
                try:
                    [float(v) for v in tok[1:]]
                except ValueError:
                    problems.append("line %d: bad OFFSET" % i)
        elif tok[0] == "CHANNELS":
            try:
                n = int(tok[1])
            except (IndexError, ValueError):
                n = -1
            if n < 0 or len(tok) != 2 + n:
                problems.append("line %d: bad CHANNELS" % i)
            else:
                channels += n
        else:
            problems.append("line %d: unexpected %r" % (i, lines[i - 1][:40]))
    if depth != 0:
        problems.append("hierarchy braces unbalanced (depth %d at MOTION)" % depth)
    if i >= len(lines):
        return 0, channels, problems + ["no MOTION line"]
    head = lines[i + 1:i + 3]
    if len(head) < 2 or not head[0].startswith("Frames: ") or not head[1].startswith(
            "Frame Time: "):
        return 0, channels, problems + ["bad Frames/Frame Time lines %r" % head]
    try:
        frames = int(head[0].split()[1])
        if not float(head[1].split()[2]) > 0:
            problems.append("Frame Time not positive")
    except (IndexError, ValueError):
        return 0, channels, problems + ["bad Frames/Frame Time lines %r" % head]
    rows = lines[i + 3:]
    if len(rows) != frames:
        problems.append("Frames: %d but %d data lines" % (frames, len(rows)))
    for k, r in enumerate(rows):
        vals = (r[:-1] if r.endswith(" ") else r).split(" ")  # Kimodo's lines end with a space
        if len(vals) != channels:
            problems.append("data line %d has %d numbers, expected %d" % (k, len(vals), channels))
            break
        try:
            if not all(np.isfinite(float(v)) for v in vals):
                problems.append("data line %d: non-finite number" % k)
                break
        except ValueError:
            problems.append("data line %d: not a number" % k)
            break
    if n_joints == 0 or channels == 0:
        problems.append("no joints or channels")
    return frames, channels, problems


def validate_bvh(path, frames=None):
    """Problems of one BVH file ([] when complete and valid); frames: the expected count."""
    try:
        with open(path, "rb") as f:
            text = f.read().decode("ascii")
    except (OSError, UnicodeDecodeError) as e:
        return ["%s: %s" % (type(e).__name__, e)]
    n, _, problems = parse_bvh_strict(text)
    if frames is not None and n != frames:
        problems.append("Frames: %d, expected %d" % (n, frames))
    return problems


def validate_csv(path, rows=None, header=False, cols=36):
    """Problems of one G1 qpos CSV ([] when complete and valid): every line ends with a
    newline, has `cols` comma-separated finite numbers (the first line names when header),
    and there are `rows` of them."""
    try:
        with open(path, "rb") as f:
            text = f.read().decode("ascii")
    except (OSError, UnicodeDecodeError) as e:
        return ["%s: %s" % (type(e).__name__, e)]
    problems = []
    if not text.endswith("\n"):
        problems.append("does not end with a newline")
    lines = text.split("\n")[:-1] if text.endswith("\n") else text.split("\n")
    if header:
        if not lines or len(lines[0].split(",")) != cols or not lines[0].startswith("root_x,"):
            problems.append("bad header line")
        lines = lines[1:]
    if rows is not None and len(lines) != rows:
        problems.append("%d rows, expected %d" % (len(lines), rows))
    for k, ln in enumerate(lines):
        vals = ln.split(",")
        if len(vals) != cols:
            problems.append("row %d has %d columns, expected %d" % (k, len(vals), cols))
            break
        try:
            if not all(np.isfinite(float(v)) for v in vals):
                problems.append("row %d: non-finite number" % k)
                break
        except ValueError:
            problems.append("row %d: not a number" % k)
            break
    return problems
