"""Graceful shutdown: requests already sent when SIGTERM arrives are all answered ok and
their files are complete; the daemon then exits 0 and removes its Unix socket.

Each client socket gets a small send buffer (SO_SNDBUF), and every frame is much larger
than it, so when sendall() returns the daemon has already read part of the frame: the
request is on its way, not merely sitting in a kernel buffer the daemon never touched."""
import os
import signal
import sys

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_daemon_shutdown")
SNDBUF = 16384  # Linux doubles it: at most ~32 KiB of a frame can be unread by the daemon
N = 20


def clips():
    """Real clips whose frames are far larger than the send buffer, with their skeletons."""
    out = []
    for name in kxtest.examples():
        arrays = kxtest.load_example(name)
        size = sum(a.nbytes for a in arrays.values())
        if size > 8 * SNDBUF:
            out.append((name, kxtest.skeleton_of(name), arrays))
    check(len(out) >= 4, "too few large clips: %d", len(out))
    return out


def check_results(d, replies, jobs):
    for i, (r, (name, skel, arrays, stem)) in enumerate(zip(replies, jobs)):
        check(r.get("ok") is True, "request %d (%s) failed: %s", i, name, r)
        check_equal(r.get("id"), "req-%02d" % i, "id of reply %d" % i)
        check_equal(r.get("paths"), [stem + ".npz"], "paths of reply %d" % i)
        problems = kxtest.check_npz(d.path(stem + ".npz"), kxtest.expected_npz(arrays, skel))
        check(not problems, "%s: %s", stem, "; ".join(problems))
    log("all %d replies ok; every file exists, loads and matches the reference" % len(replies))


def make_jobs(tag):
    cs = clips()
    return [(cs[i % len(cs)][0], cs[i % len(cs)][1], cs[i % len(cs)][2],
             "%s/%02d_%s" % (tag, i, cs[i % len(cs)][0])) for i in range(N)]


def frame_of(i, job):
    name, skel, arrays, stem = job
    hdr, payload = kxtest.export_request(arrays, skeleton=skel, output=stem, formats=["npz"],
                                         id="req-%02d" % i)
    return kxtest.pack_frame(hdr, payload)


def stop_and_check(d):
    rc = d.wait(120)
    d.logf.close()
    log("daemon exit status %d" % rc)
    check_equal(rc, 0, "daemon exit status after SIGTERM")
    check(not os.path.exists(d.sock_path), "socket file %s still exists", d.sock_path)
    leftovers = [p for p in kxtest.snapshot(d.root) if os.path.basename(p.rstrip("/"))
                 .startswith(".")]
    check(not leftovers, "hidden temporaries left in the root: %s", leftovers)
    d.cleanup()


@R.test
def test_twenty_connections():
    """20 connections each send a real clip, SIGTERM at once, all 20 answered ok"""
    d = kxtest.Daemon()
    try:
        d.start()
        jobs = make_jobs("conns")
        frames = [frame_of(i, j) for i, j in enumerate(jobs)]
        conns = [d.connect(timeout=120, sndbuf=SNDBUF) for _ in range(N)]
        for c, f in zip(conns, frames):
            c.send(f)
        d.terminate()
        log("sent %d requests (%d KiB in all) on %d connections, then SIGTERM"
            % (N, sum(map(len, frames)) // 1024, N))
        replies = [c.recv_reply() for c in conns]
        for c in conns:
            c.close()
        check_results(d, replies, jobs)
        stop_and_check(d)
    finally:
        d.kill()


@R.test
def test_twenty_pipelined():
    """20 requests pipelined on one connection, SIGTERM at once, all 20 answered in order"""
    d = kxtest.Daemon()
    try:
        d.start()
        jobs = make_jobs("pipelined")
        with d.connect(timeout=120, sndbuf=SNDBUF) as c:
            data = b"".join(frame_of(i, j) for i, j in enumerate(jobs))
            c.send(data)
            d.terminate()
            log("pipelined %d requests (%d KiB) on one connection, then SIGTERM"
                % (N, len(data) // 1024))
            replies = [c.recv_reply() for _ in range(N)]
            check(c.is_closed(), "the connection stayed open after shutdown")
        check_results(d, replies, jobs)
        stop_and_check(d)
    finally:
        d.kill()


@R.test
def test_twenty_small_already_received():
    """20 small requests fully sent while the daemon is stopped (SIGSTOP), then SIGTERM and
    SIGCONT: nothing was read before the signal, so the daemon must count what waits in its
    receive buffers as sent, and answer all 20"""
    d = kxtest.Daemon()
    try:
        d.start()
        name = kxtest.examples()[0]
        arrays = kxtest.clip(kxtest.load_example(name), 3)
        skel = kxtest.skeleton_of(name)
        jobs = [(name, skel, arrays, "small/%02d" % i) for i in range(N)]
        frames = [frame_of(i, j) for i, j in enumerate(jobs)]
        conns = [d.connect(timeout=120) for _ in range(10)]
        check(d.ping().get("ok") is True, "daemon does not answer")
        d.proc.send_signal(signal.SIGSTOP)
        try:
            for i, f in enumerate(frames):
                conns[i % 10].send(f)
            d.terminate()
        finally:
            d.proc.send_signal(signal.SIGCONT)
        log("daemon stopped; sent %d requests of %d bytes each on 10 connections, then SIGTERM "
            "and SIGCONT" % (N, len(frames[0])))
        replies = [None] * N
        for k, c in enumerate(conns):
            for i in range(k, N, 10):
                replies[i] = c.recv_reply()
        for c in conns:
            c.close()
        check_results(d, replies, jobs)
        stop_and_check(d)
    finally:
        d.kill()


@R.test
def test_idle_connections_do_not_hold_shutdown():
    """idle connections are closed at shutdown (grace 600 s, so waiting would time out)"""
    d = kxtest.Daemon(args=["--grace", "600"])
    try:
        d.start()
        conns = [d.connect(timeout=120) for _ in range(5)]
        r = conns[0].request({"op": "ping"})
        check(r.get("ok") is True, "ping failed: %s", r)
        d.terminate()
        log("5 idle connections open, SIGTERM")
        for c in conns:
            check(c.is_closed(timeout=60), "an idle connection was not closed")
            c.close()
        stop_and_check(d)
    finally:
        d.kill()


@R.test
def test_late_requests_get_one_shutting_down():
    """after SIGTERM, on connections still owed a reply: the owed request is answered, the
    first late one gets shutting_down (echoing its id when it has a valid one, also when the
    rest of its header is bad or not JSON at all), nothing after it is answered, and the
    connection is closed"""
    d = kxtest.Daemon(args=["--grace", "600"])
    try:
        d.start()
        def ping(i):
            return kxtest.pack_frame({"op": "ping", "id": i})

        cases = [
            # (tag, late frames, id expected in the shutting_down reply)
            ("two-pings", ping("late-1") + ping("late-2"), "late-1"),
            ("not-json", kxtest.pack_frame(b'{"op": "ping", ') + ping("late-2"), None),
            ("unknown-op", kxtest.pack_frame({"op": "frobnicate", "id": "late-op"})
             + ping("late-2"), "late-op"),
            ("bad-export", kxtest.pack_frame({"op": "export", "id": "late-x", "fps": "x"})
             + ping("late-2"), "late-x"),
        ]

        def served():
            c = d.connect(timeout=60)
            check(c.request({"op": "ping"}).get("ok") is True, "ping failed")
            return c  # accepted and served: a live connection at the signal

        # The daemon goes through its connections one after the other at the signal, fixing
        # what each is owed and closing the idle ones. Idle connections opened before and
        # after the others: once both are closed, every connection has been through it
        # (whichever way round the daemon walks them), so whatever is sent now is late.
        idle = [served()]
        conns = [served() for _ in cases]
        idle.append(served())
        owed = [ping("owed-" + tag) for tag, _, _ in cases]
        for c, f in zip(conns, owed):
            c.send(f[:10])  # a first part only: this request is owed a reply
        d.terminate()
        for c in idle:
            check(c.is_closed(timeout=60), "an idle connection was not closed")
            c.close()
        log("%d connections each sent part of a ping, SIGTERM, idle connections closed"
            % len(cases))
        for c, f, (tag, late, _) in zip(conns, owed, cases):
            c.send(f[10:] + late)
        for c, (tag, late, want_id) in zip(conns, cases):
            r = c.recv_reply()
            check(r.get("ok") is True and r.get("id") == "owed-" + tag,
                  "%s: the owed ping got %s", tag, r)
            r = c.recv_reply()
            log("%s: owed ping ok, first late request got %s" % (tag, r))
            code, _ = kxtest.reply_error(r)
            check_equal(code, "shutting_down", "%s: code of the first late reply" % tag)
            check_equal(r.get("id"), want_id, "%s: id of the shutting_down reply" % tag)
            check(c.is_closed(timeout=60),
                  "%s: another reply followed shutting_down, or the connection stayed open" % tag)
            c.close()
        stop_and_check(d)
    finally:
        d.kill()


def queue_exports(d, n_conns, per_conn, tag):
    """Pipelines per_conn exports of the longest SOMA clip on each of n_conns connections
    and waits until the daemon has received all of them (stats). Returns the connections,
    the stems and the last stats reply."""
    name = "soma-05_root_path"
    arrays = kxtest.load_example(name)
    base = d.stats()["requests"]  # frames received so far, this stats request included
    conns, stems = [], []
    for k in range(n_conns):
        c = d.connect(timeout=120)
        frames = []
        for i in range(per_conn):
            stem = "%s/%d_%02d" % (tag, k, i)
            hdr, payload = kxtest.export_request(arrays, skeleton="somaskel30", output=stem,
                                                 formats=["npz", "bvh"], id=stem)
            frames.append(kxtest.pack_frame(hdr, payload))
            stems.append(stem)
        c.send(b"".join(frames))
        conns.append(c)
    n = n_conns * per_conn
    for k in range(1, 1000):
        st = d.stats()
        # every frame counts once received: our exports, and k more stats requests
        if st["requests"] >= base + n + k:
            break
    check(st["requests"] >= base + n + k, "the daemon did not receive the %d exports: %s",
          n, st)
    log("%d exports received; stats: queue_depth %d, workers_busy %d, files_written %d"
        % (n, st["queue_depth"], st["workers_busy"], st["files_written"]))
    return conns, stems, st


def drain(conns):
    """Reads replies until each connection closes; returns the ok replies' ids."""
    done = []
    for c in conns:
        try:
            while True:
                r = c.recv_reply()
                check(r.get("ok") is True, "a reply before the close failed: %s", r)
                done.append(r["id"])
        except (kxtest.Closed, ConnectionResetError):
            pass
        c.close()
    return done


def check_all_or_nothing(d, stems, answered):
    """Each stem has both files or neither; every answered stem has both. Returns how many
    were written."""
    written = 0
    for stem in stems:
        have = [os.path.exists(d.path(stem + ext)) for ext in (".npz", ".bvh")]
        check(have[0] == have[1], "%s: only one of its two files exists", stem)
        check(have[0] or stem not in answered, "%s was answered ok but has no files", stem)
        written += have[0]
    return written


@R.test
def test_grace_bounds_queued_exports():
    """--grace 0, one worker, 48 exports queued on 4 connections, SIGTERM: the connections
    close at once and the exports still waiting for the worker are not run (before, all 48
    were written after the connections had closed); nothing half-written, exit 0"""
    d = kxtest.Daemon(args=["--grace", "0", "--workers", "1"])
    try:
        d.start()
        conns, stems, st = queue_exports(d, 4, 12, "grace0")
        d.terminate()
        answered = drain(conns)
        d.wait(120)  # the files are final once it has exited
        written = check_all_or_nothing(d, stems, answered)
        log("%d answered ok, %d of %d written" % (len(answered), written, len(stems)))
        check(written < len(stems), "all %d queued exports ran after the grace period",
              len(stems))
        stop_and_check(d)
    finally:
        d.kill()


@R.test
def test_second_sigterm_ends_grace():
    """--grace 600, one worker, 48 exports queued on 4 connections, SIGTERM, then SIGTERM
    again once the first has been taken in: the connections close at once and the exports
    still waiting for the worker are not run; nothing half-written, exit 0"""
    d = kxtest.Daemon(args=["--grace", "600", "--workers", "1"])
    try:
        d.start()
        idle = d.connect(timeout=120)
        check(idle.request({"op": "ping"}).get("ok") is True, "ping failed")
        conns, stems, st = queue_exports(d, 4, 12, "second")
        d.terminate()
        # a second signal sent before the first is delivered would merge with it
        check(idle.is_closed(timeout=60), "the idle connection was not closed at SIGTERM")
        idle.close()
        d.terminate()
        answered = drain(conns)
        d.wait(120)
        written = check_all_or_nothing(d, stems, answered)
        log("%d answered ok, %d of %d written" % (len(answered), written, len(stems)))
        check(written < len(stems), "all %d queued exports ran after the second SIGTERM",
              len(stems))
        stop_and_check(d)
    finally:
        d.kill()


if __name__ == "__main__":
    sys.exit(R.run())
