"""Fixtures for the kimodo_export tests: live daemons ($KX_BIN/kimodo-exportd, through
tests/integration/kxtest.py), the C CLI ($KX_BIN/kimodo-export), fake servers, a watchdog.

The package is imported from client/python/src, or, with KX_PY_INSTALLED=1 (the venv
test), from wherever it is installed; test_install.py checks which one it got."""
import json
import os
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
PKG_DIR = os.path.dirname(HERE)
SOURCE = os.environ.get("KX_SOURCE") or os.path.normpath(os.path.join(PKG_DIR, "..", ".."))
INSTALLED = os.environ.get("KX_PY_INSTALLED") == "1"
SRC_DIR = os.path.join(PKG_DIR, "src")
if not INSTALLED:
    sys.path.insert(0, SRC_DIR)
sys.path.insert(0, os.path.join(SOURCE, "tests", "integration"))

import kxtest  # noqa: E402

import kimodo_export  # noqa: E402


# ---- skips ---------------------------------------------------------------------------
# A skip is reported to ctest (exit 77, SKIP_RETURN_CODE) instead of passing silently; under
# CI=true only the tests named here may skip (the CI machine has no torch), any other skip
# fails.
CI_ALLOWED_SKIPS = {"test_torch_tensors"}
SKIP_EXIT = 77
_skipped = []


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    if not rep.skipped or hasattr(rep, "wasxfail"):
        return
    if kxtest.in_ci() and item.originalname not in CI_ALLOWED_SKIPS:
        rep.outcome = "failed"
        rep.longrepr = "skipped under CI=true, where it must run: %s" % (rep.longrepr,)
    else:
        _skipped.append(item.nodeid)


def pytest_sessionfinish(session, exitstatus):
    if exitstatus == 0 and _skipped:
        session.exitstatus = SKIP_EXIT


def pytest_report_header(config):
    return "kimodo_export from %s (%s)" % (kimodo_export.__file__,
                                           "installed" if INSTALLED else "source tree")


# ---- daemons ------------------------------------------------------------------------

def start_daemon(**kw):
    d = kxtest.Daemon(**kw)
    try:
        d.start()
    except BaseException:
        d.kill()
        raise
    return d


@pytest.fixture(scope="session")
def daemon():
    """The daemon the Python client talks to (Unix socket and TCP)."""
    d = start_daemon(tcp=True)
    yield d
    d.stop()


@pytest.fixture(scope="session")
def cli_daemon():
    """A second daemon with its own root, for the C CLI: the same stems give the same
    paths in both roots, so paths and bytes compare directly."""
    d = start_daemon()
    yield d
    d.stop()


@pytest.fixture
def fresh_daemon():
    """Starts daemons with special flags for one test; each is stopped (exit 0 checked)."""
    started = []

    def start(**kw):
        d = start_daemon(**kw)
        started.append(d)
        return d

    yield start
    for d in started:
        if d.proc is not None and d.proc.poll() is None:
            d.stop()


def unix(d):
    return "unix:" + d.sock_path


def tcp(d):
    return "tcp:%s:%d" % d.tcp


_counter = [0]


def stem(tag):
    """A stem not used before in this session."""
    _counter[0] += 1
    return "%s/%03d" % (tag, _counter[0])


# ---- the CLIs -------------------------------------------------------------------------

def run_c_cli(args, timeout=120):
    return kxtest.run_cli(args, timeout=timeout)


def run_py_cli(args, timeout=120):
    """python3 -m kimodo_export ARGS with this interpreter and this package."""
    env = dict(os.environ)
    if not INSTALLED:
        env["PYTHONPATH"] = SRC_DIR + os.pathsep + env.get("PYTHONPATH", "")
    argv = [sys.executable, "-m", "kimodo_export"] + [str(a) for a in args]
    proc = subprocess.run(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          timeout=timeout, env=env)
    r = kxtest.CliResult(argv, proc)
    kxtest.log("$ python3 -m kimodo_export %s -> exit %d"
               % (" ".join(os.path.basename(a) if a.startswith(kxtest.EXAMPLES_DIR) else a
                           for a in argv[3:]), r.rc))
    for line in (r.out.splitlines()[:8] + ["err: " + l for l in r.err.splitlines()[:4]]):
        kxtest.log("  " + line)
    return r


# ---- fake servers -------------------------------------------------------------------

def reply_frame(obj):
    body = json.dumps(obj).encode() if not isinstance(obj, bytes) else obj
    return b"KXP1" + struct.pack("<IQ", len(body), 0) + body


def read_frame(sock):
    """One request frame from sock (header dict or raw bytes, payload length), or None
    at end of stream."""
    def read(n):
        buf = b""
        while len(buf) < n:
            chunk = sock.recv(min(1 << 20, n - len(buf)))
            if not chunk:
                return None
            buf += chunk
        return buf
    prefix = read(16)
    if prefix is None:
        return None
    hlen, plen = struct.unpack("<IQ", prefix[4:])
    header = read(hlen)
    left = plen
    while left:
        chunk = sock.recv(min(1 << 20, left))
        if not chunk:
            return None
        left -= len(chunk)
    try:
        return json.loads(header), plen
    except ValueError:
        return header, plen


class FakeServer:
    """A Unix socket whose connections are each handed to handler(sock) in a thread."""

    def __init__(self, handler):
        self.tmp = tempfile.mkdtemp(prefix="kx-fake-", dir="/tmp")
        self.path = os.path.join(self.tmp, "fake.sock")
        self.handler = handler
        self.lsock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.lsock.bind(self.path)
        self.lsock.listen(16)
        self.conns = []
        self.stopping = False
        self.thread = threading.Thread(target=self._accept, daemon=True)
        self.thread.start()

    @property
    def address(self):
        return "unix:" + self.path

    def _accept(self):
        while not self.stopping:
            try:
                s, _ = self.lsock.accept()
            except OSError:
                return
            self.conns.append(s)
            threading.Thread(target=self._serve, args=(s,), daemon=True).start()

    def _serve(self, s):
        try:
            self.handler(s)
        except OSError:
            pass

    def close(self):
        self.stopping = True
        self.lsock.close()
        for s in self.conns:
            try:
                s.close()
            except OSError:
                pass
        try:
            os.unlink(self.path)
            os.rmdir(self.tmp)
        except OSError:
            pass


@pytest.fixture
def fake_server():
    servers = []

    def make(handler):
        s = FakeServer(handler)
        servers.append(s)
        return s

    yield make
    for s in servers:
        s.close()


# ---- no hangs -------------------------------------------------------------------------

def watchdog(fn, limit):
    """Runs fn() in a thread; returns (result or exception, seconds taken). Fails the test
    when fn has not returned after `limit` seconds (a hang), whatever it is doing."""
    box = {}

    def run():
        t0 = time.monotonic()
        try:
            box["result"] = fn()
        except BaseException as e:  # handed to the test
            box["result"] = e
        box["elapsed"] = time.monotonic() - t0

    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(limit)
    if t.is_alive():
        pytest.fail("still running after %gs: the client hangs" % limit)
    return box["result"], box["elapsed"]
