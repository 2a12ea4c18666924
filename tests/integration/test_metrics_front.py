"""GET /metrics under bursts and slow clients: after bursts of 65, 200,
1,000 and 10,000 connections held and closed, a scrape gets its 200 and the text; the
connections that reach the limit and then all close at once leave it answering (the missed
wakeup: libmicrohttpd watches its listen socket again only on a run after a close); 64 slow
clients (a header line every few seconds) do not keep a normal scrape out and are closed at
metrics-header-timeout; a request with a body and no token gets its 401 without the body
being read; exports and pings on the Unix socket are answered throughout, the daemon's
descriptors stay within metrics-max-connections of where they were, and a JSON log stays
JSON lines with no line per dropped connection.

Every scrape has a 5 s socket timeout: generous (a scrape is answered in milliseconds),
there only so that a deaf endpoint fails the test instead of hanging it."""
import http.client
import json
import os
import resource
import socket
import time

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_metrics_front")
SOMA1 = "soma-01_single_text_prompt"
SCRAPE_TIMEOUT = 5.0
BIG_BURST = 10000


def raise_nofile(want):
    """The soft open-files limit of this process raised towards want; returns it."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft != resource.RLIM_INFINITY and soft < want:
        new = want if hard == resource.RLIM_INFINITY else min(want, hard)
        resource.setrlimit(resource.RLIMIT_NOFILE, (new, hard))
        soft = new
    return soft


def metrics_port(d):
    for line in d.log().splitlines():
        if "metrics on http://127.0.0.1:" in line:
            return int(line.split("metrics on http://127.0.0.1:")[1].split("/")[0])
    raise AssertionError("no metrics line in the log:\n" + d.log())


def scrape(port, token=None):
    """(status, body) of GET /metrics on a fresh connection."""
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=SCRAPE_TIMEOUT)
    try:
        headers = {"Authorization": "Bearer " + token} if token else {}
        c.request("GET", "/metrics", headers=headers)
        r = c.getresponse()
        return r.status, r.read().decode("utf-8", "replace")
    finally:
        c.close()


def check_scrape(port, what):
    try:
        status, body = scrape(port)
    except OSError as e:
        raise kxtest.Failure("%s: the scrape got no answer: %s" % (what, e))
    check_equal(status, 200, "%s: status" % what)
    check("kimodo_exportd_build_info{" in body and "kimodo_exportd_requests_total" in body,
          "%s: the text lacks the families: %r", what, body[:200])


def open_burst(port, n):
    """n sockets connecting (not waiting for the handshakes; the ones past the listen
    queue keep retrying their SYN)."""
    socks = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setblocking(False)
        s.connect_ex(("127.0.0.1", port))
        socks.append(s)
    return socks


def close_all(socks):
    for s in socks:
        s.close()


def daemon_fds(d):
    return len(os.listdir("/proc/%d/fd" % d.proc.pid))


def ping_and_export(d, tag):
    """A ping and a small export on the Unix socket, both ok."""
    r = d.ping()
    check(r.get("ok") is True, "%s: ping: %s", tag, r)
    a = kxtest.clip(kxtest.load_example(SOMA1), 8)
    with d.connect(timeout=30) as c:
        r = c.export(a, skeleton="somaskel30", output="front/%s" % tag, formats=["npz"])
    check(r.get("ok") is True, "%s: export: %s", tag, r)
    check(os.path.exists(d.path("front/%s.npz" % tag)), "%s: the export wrote no file", tag)


@R.test
def test_bursts():
    """20 rounds each of 65, 200 and 1,000 connections held and closed, a scrape after each
    answered with the text; a ping and an export during some holds; the JSON log stays JSON
    lines, without a line per dropped connection"""
    raise_nofile(1000 + 256)
    with kxtest.Daemon(args=["--metrics", "127.0.0.1:0", "--log-format", "json"]) as d:
        port = metrics_port(d)
        check_scrape(port, "before any burst")
        fds0 = daemon_fds(d)
        peak = fds0
        for n in (65, 200, 1000):
            for rnd in range(20):
                socks = open_burst(port, n)
                time.sleep(0.2)
                if rnd % 5 == 0:
                    ping_and_export(d, "b%d-%d" % (n, rnd))
                peak = max(peak, daemon_fds(d))
                close_all(socks)
                check_scrape(port, "after burst %d of %d connections" % (rnd + 1, n))
            log("20 bursts of %d: every scrape after them answered" % n)
        log("daemon fds: %d at rest, at most %d during the bursts" % (fds0, peak))
        check(peak <= fds0 + 64 + 2, "the bursts held %d fds in the daemon, %d at rest "
              "(metrics-max-connections 64)", peak, fds0)
        ping_and_export(d, "after-bursts")
    lines = d.log().splitlines()
    for line in lines:
        json.loads(line)  # every line is one JSON object
    warned = [line for line in lines if '"metrics: ' in line]
    check_equal(warned, [], "libmicrohttpd's lines at info (one per dropped connection?)")


@R.test
def test_big_bursts():
    """3 rounds of 10,000 connections held 1 s and closed: a scrape after each answered; a
    ping and an export during each; the daemon's fds bounded by the cap"""
    have = raise_nofile(BIG_BURST + 256)
    if have < BIG_BURST + 256:
        kxtest.skip("the open-files hard limit here is %d, below the %d a burst of %d needs"
                    % (have, BIG_BURST + 256, BIG_BURST), allowed_in_ci=True)
    with kxtest.Daemon(args=["--metrics", "127.0.0.1:0"]) as d:
        port = metrics_port(d)
        fds0 = daemon_fds(d)
        for rnd in range(3):
            socks = open_burst(port, BIG_BURST)
            time.sleep(1.0)
            ping_and_export(d, "big-%d" % rnd)
            fds = daemon_fds(d)
            check(fds <= fds0 + 64 + 2, "during the burst the daemon held %d fds, %d at rest",
                  fds, fds0)
            close_all(socks)
            check_scrape(port, "after burst %d of %d connections" % (rnd + 1, BIG_BURST))
        log("3 bursts of %d: every scrape after them answered" % BIG_BURST)


@R.test
def test_limit_then_all_close():
    """connections that fill metrics-max-connections and then close together (by the
    clients, and by the header timeout) leave it answering"""
    with kxtest.Daemon(args=["--metrics", "127.0.0.1:0", "--metrics-max-connections", "8",
                             "--metrics-header-timeout", "1"]) as d:
        port = metrics_port(d)
        for rnd in range(10):
            socks = [socket.create_connection(("127.0.0.1", port)) for _ in range(8)]
            time.sleep(0.1)
            close_all(socks)
            check_scrape(port, "after 8 clients at the limit closed (round %d)" % rnd)
        # held until the daemon's deadline closes them, all in one sweep
        socks = [socket.create_connection(("127.0.0.1", port)) for _ in range(8)]
        for s in socks:
            s.settimeout(SCRAPE_TIMEOUT)
            check_equal(s.recv(1), b"", "a silent client at the header timeout reads")
        check_scrape(port, "after the header timeout closed every connection")
        close_all(socks)


def start_slow(port, n):
    socks = []
    for i in range(n):
        s = socket.create_connection(("127.0.0.1", port), timeout=SCRAPE_TIMEOUT)
        s.sendall(b"GET /metrics HTTP/1.1\r\nHost: slow%d\r\n" % i)
        socks.append(s)
    return socks


def trickle(socks):
    """One more header line on each; returns how many the daemon had closed."""
    closed = 0
    for s in socks:
        try:
            s.sendall(b"X-Slow: 1\r\n")
        except OSError:
            closed += 1
    return closed


@R.test
def test_slow_clients():
    """64 clients sending a header line every few seconds: normal scrapes are answered
    meanwhile, a ping and an export too; every slow one is closed by metrics-header-timeout
    (2 s here) though it keeps sending"""
    with kxtest.Daemon(args=["--metrics", "127.0.0.1:0", "--metrics-header-timeout", "2"]) as d:
        port = metrics_port(d)
        slow = start_slow(port, 64)
        for i in range(3):
            check_scrape(port, "with 64 slow clients (%d)" % i)
            ping_and_export(d, "slow-%d" % i)
            trickle(slow)
            time.sleep(1.5)
        # 4.5 s of trickling is past the 2 s deadline: every one has been closed
        trickle(slow)
        open_ones = 0
        for s in slow:
            try:
                s.settimeout(SCRAPE_TIMEOUT)
                if s.recv(4096) != b"":
                    open_ones += 1  # an answer: it was not cut off
            except ConnectionResetError:
                pass
        check_equal(open_ones, 0, "slow clients not closed by the header timeout")
        close_all(slow)
        check_scrape(port, "after the slow clients")


@R.test
def test_slow_clients_default_timeout():
    """64 slow clients at the default metrics-header-timeout (5 s) and cap (64): a normal
    scrape still gets in (the oldest idle connection makes room); the daemon stops cleanly
    (exit 0, nothing leaked under the sanitizers) with them still connected"""
    with kxtest.Daemon(args=["--metrics", "127.0.0.1:0"]) as d:
        port = metrics_port(d)
        slow = start_slow(port, 64)
        time.sleep(0.2)
        for i in range(3):
            check_scrape(port, "with 64 slow clients at the defaults (%d)" % i)
            trickle(slow)
        ping_and_export(d, "slow-default")
    close_all(slow)


@R.test
def test_token_before_body():
    """with a token, a request announcing a 1 GB body and no token gets 401 and the
    connection closed, with no body byte sent"""
    token = "front-s3cret"
    with kxtest.Daemon(token=token, args=["--metrics", "127.0.0.1:0"]) as d:
        port = metrics_port(d)
        s = socket.create_connection(("127.0.0.1", port), timeout=SCRAPE_TIMEOUT)
        s.sendall(b"GET /metrics HTTP/1.1\r\nHost: x\r\nContent-Length: 1000000000\r\n\r\n")
        got = b""
        while True:
            b = s.recv(65536)
            if not b:
                break
            got += b
        s.close()
        head = got.split(b"\r\n\r\n", 1)[0].decode()
        log("reply head: %s" % head.replace("\r\n", " | "))
        check(head.startswith("HTTP/1.1 401"), "no 401 before the body: %r", head)
        check_equal(scrape(port, token)[0], 200, "status with the token")


if __name__ == "__main__":
    raise SystemExit(R.run())
