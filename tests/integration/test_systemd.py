"""systemd integration: both units pass `systemd-analyze verify` once installed into a staging
prefix (so ExecStart names a binary that exists), socket activation through
systemd-socket-activate (the passed sockets are served, the daemon creates none of its own and
leaves the passed socket file at shutdown), sd_notify against a datagram socket owned by the
test (READY=1 only once the socket accepts connections, STATUS= counters, RELOADING=1 on
SIGHUP, STOPPING=1 on SIGTERM), journald priority prefixes on the log, and the daemon's
system calls against the unit's SystemCallFilter."""
import os
import re
import shutil
import signal
import socket
import stat
import subprocess
import sys
import tempfile

import numpy as np

import kxtest
from kxtest import check, check_equal, log, wait_for

R = kxtest.Runner("test_systemd")
BUILD = os.environ.get("KX_BUILD") or os.path.dirname(kxtest.BIN)
SOURCE = kxtest.SOURCE
STATUS_RE = re.compile(r"^(serving|stopping): (\d+) connections, (\d+) requests, (\d+) files "
                       r"written, (\d+) errors, (\d+) queued$")


def tmpdir():
    base = tempfile.gettempdir()
    return tempfile.mkdtemp(prefix="kx-sd-", dir=base if len(base) < 64 else "/tmp")


def motion(frames=4):
    """A valid smplx22 motion: identity rotations."""
    return {"global_rot_mats": np.tile(np.eye(3, dtype="<f4"), (frames, 22, 1, 1))}


def read_log(path):
    with open(path, "rb") as f:
        return f.read().decode("utf-8", "replace")


def stage_install(tmp):
    """cmake --install of this build into tmp/stage; returns the prefix."""
    stage = os.path.join(tmp, "stage")
    p = subprocess.run(["cmake", "--install", BUILD, "--prefix", stage],
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=300)
    check(p.returncode == 0, "cmake --install failed:\n%s", p.stdout.decode())
    return stage


def unit_settings(path):
    """{key: [values]} of a unit file (comments and section headers dropped)."""
    out = {}
    with open(path) as f:
        for line in f:
            line = line.strip()
            if not line or line[0] in "#;[":
                continue
            k, _, v = line.partition("=")
            out.setdefault(k.strip(), []).append(v.strip())
    return out


def sanitized():
    """True when this build is the ASan+UBSan one (from its CMakeCache.txt)."""
    try:
        with open(os.path.join(BUILD, "CMakeCache.txt")) as f:
            return any(l.strip() == "KX_SANITIZE:BOOL=ON" for l in f)
    except OSError:
        return False


# ---- the units -----------------------------------------------------------------------

@R.test
def test_units_verify():
    """the installed service and socket pass systemd-analyze verify; the service runs the
    staged binary with the staged config as Type=notify with the hardening of the issue; a
    unit whose ExecStart does not exist fails the same check"""
    tmp = tmpdir()
    stage = stage_install(tmp)
    unitdir = os.path.join(stage, "lib", "systemd", "system")
    env = dict(os.environ, MANPATH=os.path.join(stage, "share", "man"))  # Documentation=man:
    for unit in ("kimodo-exportd.service", "kimodo-exportd.socket"):
        p = subprocess.run(["systemd-analyze", "verify", os.path.join(unitdir, unit)], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=120)
        out = p.stdout.decode().strip()
        log("systemd-analyze verify %s -> exit %d %s" % (unit, p.returncode, out))
        check_equal(p.returncode, 0, "systemd-analyze verify %s exit status" % unit)
        check(out == "", "systemd-analyze verify %s complained: %s", unit, out)

    svc = unit_settings(os.path.join(unitdir, "kimodo-exportd.service"))
    exe = os.path.join(stage, "bin", "kimodo-exportd")
    conf = os.path.join(stage, "etc", "kimodo-exportd.conf")
    check_equal(svc.get("ExecStart"), ["%s --config %s" % (exe, conf)], "ExecStart")
    want = {"Type": "notify", "ExecReload": "/bin/kill -HUP $MAINPID",
            "Restart": "on-failure", "RestartPreventExitStatus": "2",
            "StateDirectory": "kimodo-exportd",
            "RuntimeDirectory": "kimodo-exportd", "User": "kimodo-exportd",
            "ProtectSystem": "strict", "ProtectHome": "yes", "PrivateTmp": "yes",
            "PrivateDevices": "yes", "NoNewPrivileges": "yes",
            "RestrictAddressFamilies": "AF_UNIX AF_INET AF_INET6",
            "MemoryDenyWriteExecute": "yes", "UMask": "0027", "LimitNOFILE": "65536"}
    for k, v in want.items():
        check(v in svc.get(k, []), "service: %s=%s missing (has %s)", k, v, svc.get(k))
    check("@system-service" in svc.get("SystemCallFilter", []), "no SystemCallFilter=@system-service")
    log("service: " + ", ".join("%s=%s" % (k, v) for k, v in sorted(want.items())))
    sock = unit_settings(os.path.join(unitdir, "kimodo-exportd.socket"))
    check_equal(sock.get("ListenStream"), ["/run/kimodo-exportd/kimodo-exportd.sock"],
                "socket ListenStream")
    check_equal(sock.get("SocketMode"), ["0660"], "socket SocketMode")
    log("socket: ListenStream=%s SocketMode=%s" % (sock["ListenStream"][0], sock["SocketMode"][0]))

    # the check can fail: the same service naming a binary that is not there
    broken = os.path.join(tmp, "broken")
    os.makedirs(broken)
    with open(os.path.join(unitdir, "kimodo-exportd.service")) as f:
        text = f.read().replace(exe, os.path.join(tmp, "missing", "kimodo-exportd"))
    with open(os.path.join(broken, "kimodo-exportd.service"), "w") as f:
        f.write(text)
    p = subprocess.run(["systemd-analyze", "verify", os.path.join(broken, "kimodo-exportd.service")],
                       env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=120)
    out = p.stdout.decode().strip()
    log("verify with a missing ExecStart binary -> exit %d: %s" % (p.returncode, out))
    check(p.returncode != 0 and "missing" in out, "verify did not catch a missing ExecStart")
    shutil.rmtree(tmp, ignore_errors=True)


# ---- socket activation -----------------------------------------------------------------

def activate(listens, args, logpath, datagram=False):
    """systemd-socket-activate listening on each of `listens`, then (at the first connection)
    exec'ing the daemon with `args`; the sanitizer settings are passed through (the tool
    clears the environment)."""
    argv = ["systemd-socket-activate"] + (["--datagram"] if datagram else [])
    for l in listens:
        argv += ["-l", l]
    for v in ("ASAN_OPTIONS", "UBSAN_OPTIONS", "LSAN_OPTIONS"):
        if v in os.environ:
            argv += ["-E", v]
    argv += [kxtest.DAEMON] + args
    log("start: " + " ".join(argv))
    logf = open(logpath, "wb")
    proc = subprocess.Popen(argv, stdout=logf, stderr=subprocess.STDOUT)
    logf.close()
    return proc


def finish(proc, timeout=60):
    try:
        return proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        raise kxtest.Failure("the daemon did not exit within %gs" % timeout)


def refused(addr):
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.settimeout(10)
    try:
        s.connect(addr)
        return False
    except ConnectionRefusedError:
        return True
    finally:
        s.close()


@R.test
def test_socket_activation():
    """systemd-socket-activate passes a Unix and a TCP socket: exports through both are
    written, the daemon's own --unix and --tcp are not created, and at SIGTERM it exits 0
    leaving the passed socket file in place"""
    tmp = tmpdir()
    passed = os.path.join(tmp, "passed.sock")
    own = os.path.join(tmp, "own.sock")
    root = os.path.join(tmp, "root")
    tport, own_port = kxtest.free_tcp_port(), kxtest.free_tcp_port()
    logpath = os.path.join(tmp, "daemon.log")
    proc = activate([passed, "127.0.0.1:%d" % tport],
                    ["--root", root, "--unix", own, "--tcp", "127.0.0.1:%d" % own_port], logpath)
    try:
        wait_for(lambda: os.path.exists(passed), "systemd-socket-activate's socket")
        # this first connection is what makes systemd-socket-activate exec the daemon
        with kxtest.Conn(unix=passed, timeout=60) as c:
            r = c.request({"op": "ping"})
            check(r.get("ok") is True, "ping through the passed socket: %s", r)
            exe = os.path.realpath("/proc/%d/exe" % proc.pid)
            log("ping through %s: %s; pid %d runs %s" % (passed, r, proc.pid, exe))
            check_equal(os.path.basename(exe), "kimodo-exportd", "program behind the socket")
            r = c.export(motion(), skeleton="smplx22", output="act/unix", formats=["npz"])
            check(r.get("ok") is True, "export through the passed Unix socket: %s", r)
            log("export over the passed Unix socket: %s" % r.get("paths"))
        with kxtest.Conn(tcp=("127.0.0.1", tport), timeout=60) as c:
            r = c.export(motion(), skeleton="smplx22", output="act/tcp", formats=["npz"])
            check(r.get("ok") is True, "export through the passed TCP socket: %s", r)
            log("export over the passed TCP socket 127.0.0.1:%d: %s" % (tport, r.get("paths")))
        for rel in ("act/unix.npz", "act/tcp.npz"):
            check(os.path.isfile(os.path.join(root, rel)), "%s was not written", rel)
        check(not os.path.exists(own), "the daemon created its own socket %s", own)
        check(refused(("127.0.0.1", own_port)), "the daemon listens on its own --tcp port")
        text = read_log(logpath)
        check(text.count("(passed by systemd)") == 2, "log does not show 2 passed sockets:\n%s",
              text)
        log("own --unix %s absent, own --tcp port %d refused" % (own, own_port))
        proc.send_signal(signal.SIGTERM)
        rc = finish(proc)
        log("SIGTERM -> exit %d" % rc)
        check_equal(rc, 0, "exit status after SIGTERM")
        st = os.lstat(passed)  # raises when it was unlinked
        check(stat.S_ISSOCK(st.st_mode), "%s is no longer a socket", passed)
        log("after shutdown %s is still there (systemd's, not the daemon's)" % passed)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        print("    log:\n      " + read_log(logpath).strip().replace("\n", "\n      "))
    shutil.rmtree(tmp, ignore_errors=True)


@R.test
def test_activation_refusals():
    """a passed datagram socket is refused (exit 2, naming descriptor 3), and a passed TCP
    socket on 0.0.0.0 without a token is refused like --tcp (a refused configuration: exit 2,
    naming --token-file, no root created)"""
    tmp = tmpdir()
    root = os.path.join(tmp, "root")
    dgram = os.path.join(tmp, "dgram.sock")
    logpath = os.path.join(tmp, "dgram.log")
    proc = activate([dgram], ["--root", root], logpath, datagram=True)
    try:
        wait_for(lambda: os.path.exists(dgram), "the datagram socket")
        s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        s.sendto(b"x", dgram)  # makes systemd-socket-activate exec the daemon
        s.close()
        rc = finish(proc)
        text = read_log(logpath)
        log("datagram socket -> exit %d: %s" % (rc, text.strip().splitlines()[-1]))
        check_equal(rc, 2, "exit status with a datagram socket")
        check("descriptor 3 is not a listening stream socket" in text, "message: %s", text)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    port = kxtest.free_tcp_port()
    logpath = os.path.join(tmp, "any.log")
    proc = activate(["0.0.0.0:%d" % port], ["--root", root], logpath)
    try:
        def poke():
            try:
                socket.create_connection(("127.0.0.1", port), timeout=5).close()
                return True
            except OSError:
                return False
        wait_for(poke, "systemd-socket-activate on 0.0.0.0:%d" % port)
        rc = finish(proc)
        text = read_log(logpath)
        log("0.0.0.0 without a token -> exit %d: %s" % (rc, text.strip().splitlines()[-1]))
        check_equal(rc, 2, "exit status for a public passed TCP socket without a token")
        check("--token-file" in text and "descriptor 3" in text, "message: %s", text)
        check(not os.path.exists(root), "the refused start created its root")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    shutil.rmtree(tmp, ignore_errors=True)


# ---- sd_notify ---------------------------------------------------------------------------

class Notify:
    """A datagram socket standing in for systemd's NOTIFY_SOCKET."""

    def __init__(self, tmp):
        self.path = os.path.join(tmp, "notify.sock")
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(self.path)
        self.got = []

    def next(self, timeout=60.0):
        """The next message as {key: value}."""
        self.sock.settimeout(timeout)
        try:
            data = self.sock.recv(65536).decode()
        except socket.timeout:
            raise kxtest.Failure("no sd_notify message within %gs (so far: %s)"
                                 % (timeout, self.got))
        msg = dict(l.partition("=")[::2] for l in data.split("\n") if l)
        self.got.append(msg)
        return msg

    def until(self, key, timeout=60.0):
        """Messages up to and including the first with `key`."""
        seen = []
        while True:
            m = self.next(timeout)
            seen.append(m)
            if key in m:
                return seen


def status_counts(msg):
    m = STATUS_RE.match(msg.get("STATUS", ""))
    check(m is not None, "STATUS= does not parse: %r", msg.get("STATUS"))
    keys = ("connections", "requests", "files", "errors", "queued")
    return m.group(1), dict(zip(keys, map(int, m.groups()[1:])))


@R.test
def test_notify():
    """READY=1 arrives once the socket accepts connections (the daemon is stopped with
    SIGSTOP the moment READY arrives, and a connection made then is answered after SIGCONT);
    STATUS= parses and counts the requests; SIGHUP gives RELOADING=1 then READY=1; SIGTERM
    gives STOPPING=1 and exit 0"""
    tmp = tmpdir()
    n = Notify(tmp)
    sock = os.path.join(tmp, "kx.sock")
    logpath = os.path.join(tmp, "daemon.log")
    argv = [kxtest.DAEMON, "--root", os.path.join(tmp, "root"), "--unix", sock,
            "--status-interval", "0.2"]
    log("start: NOTIFY_SOCKET=%s %s" % (n.path, " ".join(argv)))
    logf = open(logpath, "wb")
    proc = subprocess.Popen(argv, env=dict(os.environ, NOTIFY_SOCKET=n.path), stdout=logf,
                            stderr=subprocess.STDOUT)
    logf.close()
    stopped = False
    try:
        first = n.next()
        if "READY" in first:
            os.kill(proc.pid, signal.SIGSTOP)  # nothing can happen in the daemon after READY
            stopped = True
        check_equal(first.get("READY"), "1", "the first message (nothing may come before READY)")
        check(stat.S_ISSOCK(os.lstat(sock).st_mode), "%s is not a socket at READY", sock)
        c = kxtest.Conn(unix=sock, timeout=60)  # queued by the kernel: the daemon is stopped
        c.send_frame({"op": "ping", "id": "at-ready"})
        os.kill(proc.pid, signal.SIGCONT)
        stopped = False
        r = c.recv_reply()
        log("READY message %s; connected while the daemon was stopped, reply %s" % (first, r))
        check(r.get("ok") is True and r.get("id") == "at-ready", "ping at READY: %s", r)
        state, counts = status_counts(first)
        check_equal(state, "serving", "state in the READY status")
        for i in range(5):
            check(c.request({"op": "ping"}).get("ok") is True, "ping %d failed", i)
        # periodic STATUS every 0.2 s: wait for one that has seen all 6 requests
        while True:
            m = n.next()
            if "STATUS" in m and status_counts(m)[1]["requests"] >= 6:
                break
        state, counts = status_counts(m)
        log("periodic STATUS=%s -> %s" % (m["STATUS"], counts))
        check_equal(counts["connections"], 1, "connections in STATUS")
        check_equal(counts["requests"], 6, "requests in STATUS")
        c.close()
        proc.send_signal(signal.SIGHUP)
        seen = n.until("RELOADING")
        check("MONOTONIC_USEC" in seen[-1], "RELOADING=1 without MONOTONIC_USEC: %s", seen[-1])
        seen = n.until("READY")
        log("SIGHUP -> RELOADING=1 (MONOTONIC_USEC given), then READY=1 with %s"
            % seen[-1].get("STATUS"))
        proc.send_signal(signal.SIGTERM)
        seen = n.until("STOPPING")
        check_equal(seen[-1].get("STOPPING"), "1", "STOPPING")
        log("SIGTERM -> STOPPING=1, STATUS=%s" % seen[-1].get("STATUS"))
        check_equal(status_counts(seen[-1])[0], "stopping", "state in the STOPPING status")
        rc = finish(proc)
        check_equal(rc, 0, "exit status after SIGTERM")
        readies = sum(1 for m in n.got if "READY" in m)
        check_equal(readies, 2, "READY=1 messages (start and the end of the reload)")
        log("%d messages in all, exit %d" % (len(n.got), rc))
    finally:
        if stopped:
            os.kill(proc.pid, signal.SIGCONT)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        n.sock.close()
    shutil.rmtree(tmp, ignore_errors=True)


# ---- journald log lines ------------------------------------------------------------------

def run_logged(argv, logpath, journal=None, timeout=60):
    """Runs argv with stderr to logpath; journal: None (no JOURNAL_STREAM), "self" (naming
    that file) or "other" (naming another file). Returns (status, text)."""
    env = dict(os.environ)
    env.pop("JOURNAL_STREAM", None)
    with open(logpath, "wb") as f:
        if journal is not None:
            st = os.stat(logpath if journal == "self" else os.path.dirname(logpath))
            env["JOURNAL_STREAM"] = "%d:%d" % (st.st_dev, st.st_ino)
        p = subprocess.run(argv, env=env, stdout=subprocess.DEVNULL, stderr=f, timeout=timeout)
    return p.returncode, read_log(logpath)


@R.test
def test_journal_log_lines():
    """with JOURNAL_STREAM naming stderr every line starts with <3>, <4> or <6> (error,
    warning, info) and has no program prefix; with it unset or naming another file lines read
    "kimodo-exportd: ..." """
    tmp = tmpdir()
    logpath = os.path.join(tmp, "stderr")
    bad = [kxtest.DAEMON, "--workers", "x"]
    rc, text = run_logged(bad, logpath, journal="self")
    log("--workers x, JOURNAL_STREAM=stderr -> exit %d: %r" % (rc, text))
    check_equal(rc, 2, "exit status")
    check(text.startswith("<3>--workers x: expected"), "error line: %r", text)
    for mode in (None, "other"):
        rc, text = run_logged(bad, logpath, journal=mode)
        log("--workers x, JOURNAL_STREAM %s -> %r" % (mode or "unset", text))
        check(text.startswith("kimodo-exportd: --workers x"), "plain line: %r", text)
    # a warning: --check-config with the socket's folder missing
    rc, text = run_logged([kxtest.DAEMON, "--check-config", "--root", tmp, "--unix",
                           os.path.join(tmp, "nope", "s.sock")], logpath, journal="self")
    log("--check-config, socket folder missing -> exit %d: %r" % (rc, text))
    check(rc == 0 and text.startswith("<4>unix "), "warning line: %r", text)
    # a daemon's life: info lines only
    d = kxtest.Daemon()
    with open(d.log_path, "wb") as f:
        st = os.fstat(f.fileno())
        env = dict(os.environ, JOURNAL_STREAM="%d:%d" % (st.st_dev, st.st_ino))
        proc = subprocess.Popen(d.argv(), env=env, stdout=subprocess.DEVNULL, stderr=f)
    try:
        wait_for(lambda: "ready" in d.log(), "the daemon to start")
        proc.send_signal(signal.SIGTERM)
        check_equal(finish(proc), 0, "exit status")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    lines = d.log().splitlines()
    for l in lines:
        log("  " + l)
    check(lines and all(re.match(r"<[346]>", l) for l in lines), "a line without a priority")
    check(any(l.startswith("<6>kimodo-exportd %s ready: output root /" % "0.1.0") for l in lines),
          "no <6> ready line naming the absolute root")
    check(not any("kimodo-exportd: " in l for l in lines), "a program prefix under journald")
    shutil.rmtree(d.tmp, ignore_errors=True)
    shutil.rmtree(tmp, ignore_errors=True)


# ---- SystemCallFilter --------------------------------------------------------------------

def syscall_groups():
    """{"@group": [members]} from systemd-analyze syscall-filter."""
    out = subprocess.run(["systemd-analyze", "syscall-filter"], stdout=subprocess.PIPE,
                         stderr=subprocess.DEVNULL,
                         timeout=60).stdout.decode()
    groups, cur = {}, None
    for line in out.splitlines():
        if line.startswith("@"):
            cur = groups.setdefault(line.strip(), [])
        elif cur is not None and line.strip() and not line.strip().startswith("#"):
            cur.append(line.strip())
    return groups


def expand(groups, name, seen=None):
    seen = set() if seen is None else seen
    out = set()
    for m in groups.get(name, []):
        if m.startswith("@"):
            if m not in seen:
                seen.add(m)
                out |= expand(groups, m, seen)
        else:
            out.add(m)
    return out


@R.test
def test_syscalls_within_filter():
    """under strace, a daemon that listens on Unix and TCP, exports, reloads on SIGHUP and shuts
    down makes only system calls the service's SystemCallFilter allows (@system-service without
    @privileged and @resources)"""
    if sanitized():
        # the plain build runs it; here it could not mean anything, so CI may skip it too
        kxtest.skip("sanitizer build: its runtime's own system calls are not the service's; "
                    "checked in the plain build only", allowed_in_ci=True)
    if shutil.which("strace") is None:
        kxtest.skip("strace is not installed (scripts/setup.sh installs it)")
    if subprocess.run(["strace", "-qq", "-o", "/dev/null", "true"], stdout=subprocess.DEVNULL,
                      stderr=subprocess.DEVNULL, timeout=60).returncode != 0:
        kxtest.skip("strace cannot trace here (ptrace not permitted)")
    svc = unit_settings(os.path.join(SOURCE, "systemd", "kimodo-exportd.service.in"))
    groups = syscall_groups()
    allowed, denied = set(), set()
    for f in svc["SystemCallFilter"]:
        names = f.lstrip("~").split()
        s = set()
        for nm in names:
            s |= expand(groups, nm) if nm.startswith("@") else {nm}
        (denied if f.startswith("~") else allowed).update(s)
    allowed -= denied
    log("filter %s: %d system calls allowed" % (svc["SystemCallFilter"], len(allowed)))
    tmp = tmpdir()
    trace = os.path.join(tmp, "trace")
    d = kxtest.Daemon(tcp=True)
    argv = d.argv()
    d.argv = lambda: ["strace", "-f", "-qq", "-o", trace] + argv
    d.start()
    try:
        # signals go to the daemon itself, strace's child
        with open("/proc/%d/task/%d/children" % (d.proc.pid, d.proc.pid)) as f:
            pid = int(f.read().split()[0])
        with d.connect() as c:
            r = c.export(motion(), skeleton="smplx22", output="f/a", formats=["npz"])
            check(r.get("ok") is True, "export: %s", r)
        with d.connect_tcp() as c:
            check(c.request({"op": "stats"}).get("ok") is True, "stats over TCP")
        os.kill(pid, signal.SIGHUP)
        wait_for(lambda: "reloaded" in d.log(), "the reload")
        os.kill(pid, signal.SIGTERM)
        check_equal(d.wait(60), 0, "exit status under strace")
    finally:
        d.kill()
    used = set()
    with open(trace) as f:
        for line in f:
            m = re.match(r"\d+\s+([a-z0-9_]+)\(", line)
            if m:
                used.add(m.group(1))
    # an empty or cut trace would find nothing outside the filter: the calls this run must
    # have made are there
    must = {"bind", "listen", "write", "rt_sigreturn"}
    check(must <= used, "the trace (%d calls) lacks %s: strace did not trace the daemon",
          len(used), sorted(must - used))
    used.discard("execve")  # strace's exec of the daemon, before any filter would apply
    outside = sorted(used - allowed)
    log("system calls used: %s" % " ".join(sorted(used)))
    check(not outside, "system calls outside the unit's filter: %s", outside)
    shutil.rmtree(d.tmp, ignore_errors=True)
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(R.run())
