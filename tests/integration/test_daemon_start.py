"""What main.c decides: the start-up sweep of leftover temporaries, one daemon per output
root (a second daemon on the same root would otherwise sweep away the first one's
temporaries), how the flags read numbers, and a second SIGTERM ending the grace period."""
import os
import struct
import subprocess
import sys

import kxtest
from kxtest import check, check_equal, log, wait_for

R = kxtest.Runner("test_daemon_start")


def plant(root, rel):
    """A leftover temporary at root/rel (folders made as needed); returns its path."""
    p = os.path.join(root, rel)
    os.makedirs(os.path.dirname(p), exist_ok=True)
    with open(p, "wb") as f:
        f.write(b"partial")
    return p


def run_second(argv):
    """Runs a daemon that is expected to refuse to start; returns (status, stderr)."""
    log("start:", " ".join(argv))
    try:
        p = subprocess.run(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, timeout=60)
    except subprocess.TimeoutExpired:
        raise kxtest.Failure("the second daemon did not exit: it runs beside the first one")
    err = p.stderr.decode("utf-8", "replace")
    log("exit %d, stderr: %s" % (p.returncode, err.strip()))
    return p.returncode, err


@R.test
def test_sweep_at_start():
    """a daemon removes .kxtmp- files below its root at start and keeps everything else"""
    d = kxtest.Daemon()
    os.makedirs(d.root)
    top = plant(d.root, ".kxtmp-123-0-walk.npz")
    deep = plant(d.root, "runs/a/b/.kxtmp-123-1-walk_00.npz")
    keep = plant(d.root, "runs/a/walk.npz")
    try:
        d.start()
        check(not os.path.exists(top), "%s survived the start-up sweep", top)
        check(not os.path.exists(deep), "%s survived the start-up sweep", deep)
        check(os.path.exists(keep), "%s (not a temporary) was removed", keep)
        check("removed 2 leftover temporary file(s)" in d.log(),
              "the daemon did not report the 2 files it removed:\n%s", d.log())
        d.stop()
    finally:
        d.kill()


@R.test
def test_second_daemon_on_same_root_refuses():
    """a second daemon on the same root (own Unix socket, or TCP only) exits 1 naming the
    root, and the first one's temporary survives; once the first stops, the root is free"""
    a = kxtest.Daemon()
    os.makedirs(a.root)
    plant(a.root, "x/.kxtmp-1-0-first.npz")
    try:
        a.start()
        check(not os.path.exists(os.path.join(a.root, "x/.kxtmp-1-0-first.npz")),
              "daemon A did not sweep its root")
        live = plant(a.root, "x/.kxtmp-%d-7-live.npz" % a.proc.pid)
        other_sock = os.path.join(a.tmp, "b.sock")
        for extra in (["--unix", other_sock], ["--unix", "", "--tcp", "127.0.0.1:0"]):
            rc, err = run_second([kxtest.DAEMON, "--root", a.root] + extra)
            check_equal(rc, 1, "exit status of the second daemon")
            check(a.root in err and "another kimodo-exportd" in err,
                  "the refusal does not name the root and the reason: %r", err)
            check(os.path.exists(live), "the second daemon removed A's temporary %s", live)
            check(not os.path.exists(other_sock), "the second daemon left %s", other_sock)
        r = a.ping()
        check(r.get("ok") is True, "daemon A no longer answers: %s", r)
        a.terminate()
        check_equal(a.wait(60), 0, "exit status of daemon A")
        a.logf.close()

        # The lock went with A: a new daemon on the root starts and sweeps.
        b = kxtest.Daemon()
        b.root = a.root
        try:
            b.start()
            check(not os.path.exists(live), "the daemon after A did not sweep %s", live)
            b.stop()
        finally:
            b.kill()
        a.cleanup()
    finally:
        a.kill()


def flags_status(flags):
    """Exit status and stderr of the daemon given `flags` then --version: 0 when every flag
    was accepted (parsing stops at --version, nothing is started), 2 when one was refused."""
    p = subprocess.run([kxtest.DAEMON] + flags + ["--version"], stdout=subprocess.PIPE,
                       stderr=subprocess.PIPE, timeout=60)
    err = p.stderr.decode("utf-8", "replace").strip()
    log("%s -> exit %d %s" % (" ".join(flags), p.returncode, err))
    return p.returncode, err


@R.test
def test_count_flags_are_plain_numbers():
    """--workers, --max-outstanding, --max-connections take plain numbers (no K/M/G, sign or
    blanks); the byte limits take K/M/G suffixes"""
    for flag, good, top in (("--workers", "8", "1024"),
                            ("--max-outstanding", "64", "1048576"),
                            ("--max-connections", "4096", "1048576")):
        for v in (good, "1", top):
            check_equal(flags_status([flag, v])[0], 0, "%s %s" % (flag, v))
        for v in ("1K", "1k", "2M", "1G", "0", str(int(top) + 1), "-1", "+3", " 3", "3 ",
                  "", "x", "99999999999999999999999"):
            rc, err = flags_status([flag, v])
            check_equal(rc, 2, "exit status for %s %r" % (flag, v))
            check(flag in err, "the refusal of %s %r does not name the flag: %r", flag, v, err)
    for flag, v in (("--max-header", "64K"), ("--max-header", "2M"), ("--max-header", "4096"),
                    ("--max-payload", "1G"), ("--max-payload", "512k")):
        check_equal(flags_status([flag, v])[0], 0, "%s %s" % (flag, v))
    for flag, v in (("--max-header", "4G"), ("--max-header", "1"), ("--max-header", "1T"),
                    ("--max-payload", "-1"), ("--max-payload", " 1K")):
        check_equal(flags_status([flag, v])[0], 2, "%s %r" % (flag, v))
    h = subprocess.run([kxtest.DAEMON, "--help"], stdout=subprocess.PIPE, timeout=60)
    check_equal(h.returncode, 0, "--help exit status")
    text = h.stdout.decode()
    header = text[text.index("--max-header"):text.index("--max-payload BYTES")]
    check("K M G" in header, "--help does not give the suffixes for --max-header: %r", header)


@R.test
def test_second_signal_ends_grace():
    """SIGTERM with a request half sent and --grace 600 keeps the daemon waiting for it; a
    second SIGTERM closes the connection at once and the daemon exits 0"""
    d = kxtest.Daemon(args=["--grace", "600"])
    try:
        d.start()
        c = d.connect(timeout=120)
        header = b'{"op":"ping","id":"half"}'
        # the prefix and half the header: a request whose first bytes have arrived is owed
        # an answer, so shutdown waits for the rest of it
        c.send(kxtest.MAGIC + struct.pack("<IQ", len(header), 0) + header[:10])
        d.terminate()
        wait_for(lambda: "shutting down" in d.log(), "the first SIGTERM to be handled")
        check(not c.is_closed(timeout=0.5), "the half-sent request's connection was closed "
              "by the first SIGTERM (expected: kept for --grace 600)")
        check(d.proc.poll() is None, "the daemon exited with a request half received")
        d.terminate()
        check(c.is_closed(timeout=60), "the second SIGTERM did not close the connection")
        c.close()
        rc = d.wait(60)
        d.logf.close()
        check_equal(rc, 0, "exit status after the second SIGTERM")
        check("again" in d.log(), "the daemon did not log the second signal:\n%s", d.log())
        check(not os.path.exists(d.sock_path), "socket file %s still exists", d.sock_path)
        d.cleanup()
    finally:
        d.kill()


if __name__ == "__main__":
    sys.exit(R.run())
