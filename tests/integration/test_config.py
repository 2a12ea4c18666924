"""The config file (--config): flags override it, --check-config accepts a good configuration
(printing the settings) and refuses bad ones with FILE:LINE and the key, the sample config
knows every setting, and SIGHUP applies new limits and a new token without dropping an open
connection while settings that need a restart are reported and kept."""
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_config")
ACTIONS = {"config", "check-config", "help", "man", "version"}


def tmpdir():
    base = tempfile.gettempdir()
    return tempfile.mkdtemp(prefix="kx-cf-", dir=base if len(base) < 64 else "/tmp")


def write(path, text):
    with open(path, "w") as f:
        f.write(text)
    return path


def run(args, timeout=60):
    p = subprocess.run([kxtest.DAEMON] + list(args), stdout=subprocess.PIPE,
                       stderr=subprocess.PIPE, timeout=timeout)
    return p.returncode, p.stdout.decode("utf-8", "replace"), p.stderr.decode("utf-8", "replace")


def settings(out):
    """{key: value} of what --check-config printed."""
    got = {}
    for line in out.splitlines():
        if line and not line.startswith("#"):
            k, _, v = line.partition("=")
            got[k.strip()] = v.strip()
    return got


def help_keys():
    rc, out, _ = run(["--help"])
    check_equal(rc, 0, "--help exit status")
    start = out.index("\nOPTIONS\n") + len("\nOPTIONS\n")
    end = re.search(r"^[A-Z][A-Z ]+$", out[start:], re.M)  # the next section
    opts = out[start:start + end.start()] if end else out[start:]
    return set(re.findall(r"^       --([a-z0-9-]+)", opts, re.M)) - ACTIONS


def motion(frames):
    return {"global_rot_mats": np.tile(np.eye(3, dtype="<f4"), (frames, 22, 1, 1))}


def code(reply):
    return kxtest.reply_error(reply)[0] or "ok"


def wait_log(d, needle, count, timeout=60.0):
    """Waits until the daemon's log holds `needle` at least `count` times (a hang guard)."""
    deadline = time.monotonic() + timeout
    while d.log().count(needle) < count:
        if time.monotonic() > deadline or d.proc.poll() is not None:
            raise kxtest.Failure("no %d x %r in the log:\n%s" % (count, needle, d.log()))
        time.sleep(0.02)


def reload(d, n):
    """SIGHUP and wait for the n-th reload to be logged (done or refused)."""
    d.proc.send_signal(signal.SIGHUP)
    deadline = time.monotonic() + 60
    while len(re.findall(r"reloaded the configuration|the running configuration is kept",
                         d.log())) < n:
        if time.monotonic() > deadline:
            raise kxtest.Failure("reload %d not logged:\n%s" % (n, d.log()))
        time.sleep(0.02)


# ---- precedence ---------------------------------------------------------------------

@R.test
def test_flags_override_file():
    """--check-config shows the file's values, the flags' values over them wherever --config
    stands on the command line, defaults for the rest; a live daemon honours the same order
    (max-connections 1 from the file refuses a second connection, --max-connections 2 lets
    it in)"""
    tmp = tmpdir()
    conf = write(os.path.join(tmp, "kx.conf"),
                 "# limits\nworkers = 3\nmax-connections = 1\ngrace = 7\nfsync = yes\n"
                 "root = %s\nunix = %s\n" % (os.path.join(tmp, "root"),
                                             os.path.join(tmp, "kx.sock")))
    rc, out, err = run(["--config", conf, "--check-config"])
    check_equal(rc, 0, "--check-config exit status (%s)" % err.strip())
    s = settings(out)
    log("file only: workers=%s max-connections=%s grace=%s fsync=%s max-outstanding=%s"
        % (s["workers"], s["max-connections"], s["grace"], s["fsync"], s["max-outstanding"]))
    check_equal((s["workers"], s["max-connections"], s["grace"], s["fsync"]),
                ("3", "1", "7", "yes"), "settings from the file")
    check_equal(s["max-outstanding"], "16", "a default the file does not set")
    for argv in (["--config", conf, "--workers", "2", "--fsync=no", "--check-config"],
                 ["--workers", "2", "--fsync=no", "--config", conf, "--check-config"]):
        rc, out, err = run(argv)
        check_equal(rc, 0, "exit status of %s" % argv)
        s = settings(out)
        log("%s -> workers=%s fsync=%s max-connections=%s"
            % (" ".join(argv[:-1]), s["workers"], s["fsync"], s["max-connections"]))
        check_equal((s["workers"], s["fsync"], s["max-connections"]), ("2", "no", "1"),
                    "flags over the file")
    for extra, want in (([], "busy"), (["--max-connections", "2"], "ok")):
        d = kxtest.Daemon(args=["--config", conf] + extra)
        with d:
            with d.connect() as a:
                check_equal(code(a.request({"op": "ping"})), "ok", "first connection")
                with d.connect() as b:
                    got = code(b.recv_reply() if want == "busy" else b.request({"op": "ping"}))
            log("file max-connections = 1, flags %s: second connection -> %s" % (extra, got))
            check_equal(got, want, "second connection with flags %s" % extra)
    shutil.rmtree(tmp, ignore_errors=True)


# ---- --check-config -------------------------------------------------------------------

@R.test
def test_check_config_refusals():
    """each bad configuration exits 1 with a message naming FILE:LINE and the key (or the
    flag, or the path); starting with a bad file exits 2 without creating the socket"""
    tmp = tmpdir()
    afile = write(os.path.join(tmp, "a-file"), "x")
    base = ["--root", os.path.join(tmp, "root"), "--unix", os.path.join(tmp, "kx.sock")]
    conf = os.path.join(tmp, "kx.conf")
    cases = [
        ("# c\nworkers = 1K\n", [], ":2: workers = 1K: expected a number from 1 to 1024"),
        ("bogus = 1\n", [], ":1: unknown key 'bogus'"),
        ("root = /a\nroot = /b\n", [], ":2: root: already set on line 1"),
        ("just words\n", [], ":1: expected key = value"),
        ("--grace = 3\n", [], ":1: --grace: write the key without the leading --"),
        ("config = /x\n", [], ":1: config: only a command-line flag"),
        ("fsync = maybe\n", [], ":1: fsync = maybe: expected yes or no"),
        ("\n\nmax-header = 1\n", [], ":3: max-header = 1: expected bytes, at least 2"),
        ("idle-timeout = -1\n", [], ":1: idle-timeout = -1: expected seconds"),
        ("tcp = localhost\n", [], ":1: tcp = localhost: expected HOST:PORT"),
        ("unix-mode = 999\n", [], ":1: unix-mode = 999: expected octal"),
        ("token-file = %s/none\n" % tmp, [], ":1: token-file: "),
        ("grace = 1\x00\n", [], ":1: a NUL byte"),
        ("unix =\n", ["--root", os.path.join(tmp, "r")], "nothing to listen on"),
        ("", base[2:] + ["--root", os.path.join(afile, "sub")], "a-file/sub: Not a directory"),
        ("", base + ["--max-connections", "0"], "--max-connections 0: expected a number"),
    ]
    for text, flags, want in cases:
        write(conf, text)
        rc, out, err = run(["--config", conf, "--check-config"] + (flags or base))
        log("%r %s -> exit %d: %s" % (text, " ".join(flags or base), rc, err.strip()))
        check_equal(rc, 1, "--check-config exit status for %r" % text)
        check(want in err, "message lacks %r: %r", want, err)
        if want.startswith(":"):
            check(conf + want.split(" ")[0] in err, "message does not start with %s%s: %r",
                  conf, want.split(" ")[0], err)
    rc, out, err = run(["--config", os.path.join(tmp, "missing.conf"), "--check-config"])
    log("missing file -> exit %d: %s" % (rc, err.strip()))
    check(rc == 1 and "missing.conf: No such file" in err, "missing file: %d %r", rc, err)
    # a real start with a bad file: exit 2, nothing bound
    write(conf, "workers = 0\n")
    rc, out, err = run(["--config", conf] + base)
    log("start with workers = 0 -> exit %d: %s" % (rc, err.strip()))
    check_equal(rc, 2, "exit status of a start with a bad file")
    check(":1: workers = 0" in err, "message: %r", err)
    check(not os.path.exists(os.path.join(tmp, "kx.sock")), "a socket was created")
    # and a good one passes, printing the settings
    write(conf, "# nothing but comments\n\n   # indented\n")
    rc, out, err = run(["--config", conf, "--check-config", "--tcp", "127.0.0.1:0"] + base)
    check_equal(rc, 0, "exit status for a good configuration (%s)" % err.strip())
    check(out.startswith("# kimodo-exportd --check-config: configuration OK"), "output: %r", out)
    check_equal(settings(out).get("tcp"), "127.0.0.1:0", "tcp printed")
    log("comments-only file + flags -> exit 0, %d settings printed" % len(settings(out)))
    shutil.rmtree(tmp, ignore_errors=True)


@R.test
def test_check_config_listeners_as_the_daemon():
    """--check-config refuses what a start would: TCP on a non-loopback address without a
    token, or with one but without TLS (naming --token-file, --tls-cert and --insecure-tcp;
    --insecure-tcp passes, and the token then still holds; TLS with a token: test_tls.py),
    and --unix naming an existing file that is not a socket (which is left alone)"""
    tmp = tmpdir()
    root = ["--root", os.path.join(tmp, "root")]
    tok = write(os.path.join(tmp, "token"), "t0ken\n")
    for spec in ("0.0.0.0:0", "[::]:0"):
        rc, out, err = run(["--check-config"] + root + ["--unix", "", "--tcp", spec])
        log("--tcp %s, no token -> exit %d: %s" % (spec, rc, err.strip()))
        check_equal(rc, 1, "--check-config exit status for --tcp %s without a token" % spec)
        for part in ("--token-file", "--tls-cert", "--insecure-tcp", "tcp " + spec):
            check(part in err, "the refusal does not say %r: %r", part, err)
        rc, out, err = run(["--check-config"] + root + ["--unix", "", "--tcp", spec,
                                                         "--token-file", tok])
        log("--tcp %s with a token, no TLS -> exit %d: %s" % (spec, rc, err.strip()))
        check_equal(rc, 1, "--check-config exit status for plaintext --tcp %s with a token" % spec)
        check("--tls-cert" in err and "plaintext" in err, "message: %r", err)
        # the daemon itself refuses the same configuration
        rc2, _, err2 = run(root + ["--unix", "", "--tcp", spec], timeout=60)
        log("    a real start of the same -> exit %d" % rc2)
        check(rc2 != 0 and "--insecure-tcp" in err2, "the daemon started: %d %r", rc2, err2)
        for extra in (["--insecure-tcp"], ["--token-file", tok, "--insecure-tcp"]):
            rc, out, err = run(["--check-config"] + root + ["--unix", "", "--tcp", spec] + extra)
            log("--tcp %s %s -> exit %d %s" % (spec, " ".join(extra), rc, err.strip()))
            check_equal(rc, 0, "--check-config exit status with %s" % extra)
    rc, out, err = run(["--check-config"] + root + ["--unix", "", "--tcp", "localhost:0"])
    log("--tcp localhost:0, no token -> exit %d" % rc)
    check_equal(rc, 0, "--check-config exit status for loopback TCP without a token")

    plain = write(os.path.join(tmp, "plain-file"), "keep me")
    rc, out, err = run(["--check-config"] + root + ["--unix", plain])
    log("--unix REGULAR_FILE -> exit %d: %s" % (rc, err.strip()))
    check_equal(rc, 1, "--check-config exit status for --unix on a regular file")
    check(plain in err and "not a socket" in err, "message: %r", err)
    with open(plain) as f:
        check_equal(f.read(), "keep me", "the regular file's content")
    os.mkdir(os.path.join(tmp, "a-dir"))
    rc, out, err = run(["--check-config"] + root + ["--unix", os.path.join(tmp, "a-dir")])
    log("--unix FOLDER -> exit %d: %s" % (rc, err.strip()))
    check_equal(rc, 1, "--check-config exit status for --unix on a folder")
    # a socket file (stale or live) is fine: the daemon replaces a stale one
    import socket as socketmod
    sp = os.path.join(tmp, "s.sock")
    s = socketmod.socket(socketmod.AF_UNIX, socketmod.SOCK_STREAM)
    s.bind(sp)
    s.close()
    rc, out, err = run(["--check-config"] + root + ["--unix", sp])
    log("--unix STALE_SOCKET -> exit %d %s" % (rc, err.strip()))
    check_equal(rc, 0, "--check-config exit status for --unix on a stale socket")
    shutil.rmtree(tmp, ignore_errors=True)


def run_bounded(args, timeout=20):
    """run(), but a daemon that hangs fails the test (killed after `timeout` seconds)."""
    try:
        return run(args, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise kxtest.Failure("kimodo-exportd %s still running after %d s (blocked reading?)"
                             % (" ".join(args), timeout))


@R.test
def test_files_that_never_end():
    """a --config or --token-file that is a FIFO nobody writes, /dev/zero, a folder or an
    oversized file is refused promptly (exit 1 naming the path) instead of blocking or
    reading forever"""
    tmp = tmpdir()
    base = ["--root", os.path.join(tmp, "root"), "--unix", os.path.join(tmp, "kx.sock")]
    fifo = os.path.join(tmp, "fifo")
    os.mkfifo(fifo)
    big = os.path.join(tmp, "big.conf")
    with open(big, "w") as f:
        f.write("# padding\n" * 200000)  # 2 MB of comments, each line fine on its own
    cases = [
        (["--config", fifo], fifo, "not a regular file"),
        (["--config", "/dev/zero"], "/dev/zero", "not a regular file"),
        (["--config", tmp], tmp, "not a regular file"),
        (["--config", big], big, "too long"),
        (["--token-file", fifo], fifo, "not a regular file"),
        (["--token-file", "/dev/zero"], "/dev/zero", "not a regular file"),
    ]
    for flags, path, want in cases:
        rc, out, err = run_bounded(["--check-config"] + base + flags)
        log("%s -> exit %d: %s" % (" ".join(flags), rc, err.strip()))
        check_equal(rc, 1, "--check-config exit status for %s" % " ".join(flags))
        check(path in err and want in err, "message lacks %r and %r: %r", path, want, err)
    shutil.rmtree(tmp, ignore_errors=True)


@R.test
def test_sighup_fifo_token_does_not_stall():
    """a reload whose token-file has become a FIFO nobody writes is refused and logged, and
    the daemon keeps serving with the old token (the loop is not blocked in open or read)"""
    tmp = tmpdir()
    tok = write(os.path.join(tmp, "token"), "first\n")
    conf = write(os.path.join(tmp, "kx.conf"), "token-file = %s\n" % tok)
    d = kxtest.Daemon(args=["--config", conf])
    with d:
        with d.connect(timeout=30) as a:
            os.unlink(tok)
            os.mkfifo(tok)
            reload(d, 1)
            text = d.log()
            log("reload with a FIFO token-file: %s" % [l for l in text.splitlines()
                                                       if "token" in l][-2:])
            check("not a regular file" in text and "the running configuration is kept" in text,
                  "refused reload not logged:\n%s", text)
            r = a.export(motion(2), skeleton="smplx22", output="fifo/a", formats=["npz"],
                         token="first")
            log("export with the old token after the refused reload -> %s" % code(r))
            check_equal(code(r), "ok", "the old token after the refused reload")
    shutil.rmtree(tmp, ignore_errors=True)


@R.test
def test_sample_config():
    """systemd/kimodo-exportd.conf names every setting of --help (set or commented out) and
    nothing else, and passes --check-config with root and unix moved by flags"""
    sample = os.path.join(kxtest.SOURCE, "systemd", "kimodo-exportd.conf")
    keys = set()
    with open(sample) as f:
        for line in f:
            m = re.match(r"^#?([a-z0-9-]+) =", line)
            if m:
                keys.add(m.group(1))
    want = help_keys()
    log("sample names %d keys; --help lists %d settings" % (len(keys), len(want)))
    check_equal(sorted(keys), sorted(want), "keys of the sample config")
    tmp = tmpdir()
    rc, out, err = run(["--config", sample, "--check-config", "--root", os.path.join(tmp, "r"),
                        "--unix", os.path.join(tmp, "s.sock")])
    log("--check-config on the sample -> exit %d %s" % (rc, err.strip()))
    check_equal(rc, 0, "--check-config on the sample")
    s = settings(out)
    check_equal(s["root"], os.path.join(tmp, "r"), "root overridden by the flag")
    shutil.rmtree(tmp, ignore_errors=True)


# ---- SIGHUP --------------------------------------------------------------------------------

@R.test
def test_sighup_limits():
    """SIGHUP: max-connections 1 -> 2 lets a refused second connection in and max-elements
    100 -> 1000 accepts a request it refused, both seen on a connection opened before the
    reload; workers changed is logged as needing a restart; a broken file is logged and keeps
    the running limits"""
    tmp = tmpdir()
    conf = os.path.join(tmp, "kx.conf")
    write(conf, "max-connections = 1\nmax-elements = 100\nworkers = 2\n")
    d = kxtest.Daemon(args=["--config", conf])
    with d:
        a = d.connect()
        r = a.export(motion(10), skeleton="smplx22", output="hup/big", formats=["npz"])
        log("before: 10 x 22 elements with max-elements 100 -> %s" % code(r))
        check_equal(code(r), "too_large", "an export above max-elements")
        with d.connect() as b:
            got = code(b.recv_reply())
        log("before: second connection -> %s" % got)
        check_equal(got, "busy", "second connection with max-connections 1")
        write(conf, "max-connections = 2\nmax-elements = 1000\nworkers = 1\n")
        reload(d, 1)
        text = d.log()
        for line in ("reload: max-connections: 1 -> 2", "reload: max-elements: 100 -> 1000",
                     "workers changed from '2' to '1': needs a restart"):
            check(line in text, "log lacks %r:\n%s", line, text)
        log("reload logged: " + "; ".join(l.split("kimodo-exportd: ")[-1]
                                          for l in text.splitlines() if "reload" in l))
        r = a.export(motion(10), skeleton="smplx22", output="hup/big", formats=["npz"])
        log("after, same connection: the same export -> %s %s" % (code(r), r.get("paths")))
        check_equal(code(r), "ok", "the export after the reload")
        check(os.path.isfile(d.path("hup/big.npz")), "hup/big.npz not written")
        c = d.connect()
        check_equal(code(c.request({"op": "ping"})), "ok", "second connection after the reload")
        with d.connect() as e:
            got = code(e.recv_reply())
        log("after: second connection served; a third -> %s" % got)
        check_equal(got, "busy", "third connection with max-connections 2")
        write(conf, "max-connections = 2\nbogus line\n")
        reload(d, 2)
        check("kx.conf:2: expected key = value" in d.log() and
              "the running configuration is kept" in d.log(), "broken file not reported:\n%s",
              d.log())
        with d.connect() as e:
            got = code(e.recv_reply())
        log("broken file: reload refused; third connection still -> %s" % got)
        check_equal(got, "busy", "limit after a refused reload")
        check_equal(code(a.request({"op": "ping"})), "ok", "the first connection after it all")
        a.close()
        c.close()
    shutil.rmtree(tmp, ignore_errors=True)


@R.test
def test_sighup_token():
    """SIGHUP re-reads the token file: the new token is accepted and the old one refused on
    the connection that was open across the reload; removing token-file needs a restart and
    the token stays required"""
    tmp = tmpdir()
    tok = write(os.path.join(tmp, "token"), "first\n")
    conf = write(os.path.join(tmp, "kx.conf"), "token-file = %s\n" % tok)
    d = kxtest.Daemon(args=["--config", conf])
    with d:
        a = d.connect()

        def push(token, stem):
            extra = {"token": token} if token is not None else {}
            return code(a.export(motion(2), skeleton="smplx22", output="tok/" + stem,
                                 formats=["npz"], **extra))
        got = (push("first", "a"), push("second", "b"))
        log("before: token first -> %s, second -> %s" % got)
        check_equal(got, ("ok", "unauthorized"), "tokens before the reload")
        write(tok, "second\n")
        reload(d, 1)
        check("reload: token-file: token read from %s" % tok in d.log(), "log:\n%s", d.log())
        check("second" not in d.log(), "the token itself was logged")
        got = (push("first", "c"), push("second", "d"))
        log("after: token first -> %s, second -> %s" % got)
        check_equal(got, ("unauthorized", "ok"), "tokens after the reload")
        write(conf, "# token-file removed\n")
        reload(d, 2)
        check("token-file changed from '%s' to '': needs a restart" % tok in d.log(),
              "removal not reported:\n%s", d.log())
        got = (push(None, "e"), push("second", "f"))
        log("token-file removed: no token -> %s, second -> %s" % got)
        check_equal(got, ("unauthorized", "ok"), "tokens after removing token-file")
        a.close()
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(R.run())
