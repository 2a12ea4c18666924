"""The daemon's limits, timeouts and access rules against a live daemon, with the raw KXP1
client: --idle-timeout and --frame-timeout close only the offending connection,
--max-elements, headers judged before their payload takes memory (token, size), the
--max-inflight budget, --max-connections, TCP on a non-loopback address without a token,
the Unix socket's mode and its stale/live file. No timing assertions: timeouts are short and
every wait has a generous upper bound."""
import os
import socket
import stat
import struct
import subprocess
import sys
import threading
import time

import numpy as np

import kxtest
from kxtest import check, check_equal, log, wait_for

R = kxtest.Runner("test_daemon_limits")


# ---- helpers -------------------------------------------------------------------------

def soma_clip():
    """(name, arrays) of the first somaskel30 example clip."""
    name = next(n for n in kxtest.examples() if kxtest.skeleton_of(n) == "somaskel30")
    return name, kxtest.load_example(name)


def tiled(arrays, reps):
    """The clip repeated reps times along T (a long, still valid motion)."""
    return {k: np.ascontiguousarray(np.concatenate([v] * reps)) for k, v in arrays.items()}


status_kb = kxtest.status_kb
stats_when = kxtest.stats_when


def prefix(header_bytes, payload_len):
    return kxtest.MAGIC + struct.pack("<IQ", len(header_bytes), payload_len)


def header_bytes(hdr):
    import json
    return json.dumps(hdr).encode()


def no_reply_yet(c, wait=0.3):
    """True when nothing at all has arrived on c within `wait` seconds (the connection is
    open and silent)."""
    old = c.sock.gettimeout()
    c.sock.settimeout(wait)
    try:
        if c.buf:
            return False
        data = c.sock.recv(1, socket.MSG_PEEK)
        return False if data or data == b"" else True
    except socket.timeout:
        return True
    finally:
        c.sock.settimeout(old)


class Sender(threading.Thread):
    """Sends bytes on a connection from a thread (a payload larger than the socket buffers
    blocks until the daemon reads it)."""

    def __init__(self, conn, data):
        super().__init__(daemon=True)
        self.conn, self.data, self.error = conn, data, None
        self.start()

    def run(self):
        try:
            self.conn.send(self.data)
        except OSError as e:
            self.error = e


# ---- idle timeout ------------------------------------------------------------------------

@R.test
def test_idle_timeout_closes_only_idle_connections():
    """--idle-timeout 1: idle connections (Unix, TCP, one after its reply) are closed and
    logged; one pinging every 0.05 s, one halfway through sending a frame, one whose export
    runs for over a second, and one whose export waits (for the --max-inflight budget) for
    longer than the timeout stay open and are served"""
    name, arrays = soma_clip()
    # built first: a busy Python thread must not be starved while a big frame is assembled
    long_hdr, long_payload = kxtest.export_request(tiled(arrays, 100), skeleton="somaskel30",
                                                   output="long", formats=["npz", "bvh"],
                                                   id="long")
    long_frame = kxtest.pack_frame(long_hdr, long_payload)
    # the long export fits the budget alone; a half-sent copy of it holds it against a
    # short export (an account is payload + working set, PROTOCOL.md 2)
    hhdr, hpl = kxtest.export_request(tiled(arrays, 100), skeleton="somaskel30",
                                      output="holder", formats=["npz", "bvh"], id="holder")
    whdr, wpl = kxtest.export_request(arrays, skeleton="somaskel30", output="waiter",
                                      formats=["npz"], id="waiter")
    limit = kxtest.account_of(long_hdr, long_payload) + kxtest.account_of(whdr, wpl) // 2
    d = kxtest.Daemon(tcp=True, args=["--idle-timeout", "1", "--workers", "1",
                                      "--max-inflight", str(limit)])
    try:
        d.start()
        idle_u = d.connect(timeout=60)
        idle_t = d.connect_tcp(timeout=60)
        used = d.connect(timeout=60)
        check(used.request({"op": "ping", "id": "u"}).get("ok") is True, "first ping failed")
        partial = d.connect(timeout=60)
        hb = b'{"op":"ping","id":"partial"}'
        partial.send(prefix(hb, 0) + hb[:9])

        stop = threading.Event()
        busy_replies, busy_errors = [], []

        def busy():
            try:
                with d.connect(timeout=60) as c:
                    i = 0
                    while not stop.is_set():
                        r = c.request({"op": "ping", "id": "b%d" % i})
                        (busy_replies if r.get("id") == "b%d" % i else busy_errors).append(r)
                        i += 1
                        time.sleep(0.05)
            except Exception as e:  # a close shows here
                busy_errors.append(repr(e))
        bt = threading.Thread(target=busy, daemon=True)
        bt.start()

        # an export that runs longer than the timeout: its connection is not idle meanwhile
        long_c = d.connect(timeout=300)
        long_c.send(long_frame)
        r = long_c.recv_reply()
        check(r.get("ok") is True and r.get("id") == "long", "the long export: %s", r)
        log("long export of %d frames: %.2f s on a connection with --idle-timeout 1, answered"
            % (100 * 150, r.get("elapsed_ms", 0) / 1000.0))
        # an export left waiting: a holder keeps the budget with a half-sent payload
        hframe = kxtest.pack_frame(hhdr, hpl)
        holder = d.connect(timeout=120)
        holder.send(hframe[:-1000])
        stats_when(d, lambda s: s.get("inflight_bytes", 0) > 0, "the holder's budget")
        waiter = d.connect(timeout=120)
        wframe = kxtest.pack_frame(whdr, wpl)
        t_wait = time.monotonic()
        wsend = Sender(waiter, wframe)
        stats_when(d, lambda s: s.get("inflight_waiting") == 1, "the export to wait")

        for what, c in (("idle unix", idle_u), ("idle tcp", idle_t), ("idle after a reply", used)):
            check(c.is_closed(timeout=30), "%s connection not closed within 30 s", what)
            log("%s connection: closed by the daemon" % what)
        check(not partial.is_closed(timeout=0.2),
              "a connection halfway through a frame was closed as idle")
        partial.send(hb[9:])
        check_equal(partial.recv_reply().get("id"), "partial", "reply to the completed frame")
        log("connection with a half-sent frame: kept open, served once completed")
        time.sleep(1.5)  # the busy client keeps going past another timeout period
        check(no_reply_yet(waiter, 0.2), "the waiting export's connection was closed or "
              "answered while the budget was held")
        holder.send(hframe[-1000:])
        for c, rid in ((holder, "holder"), (waiter, "waiter")):
            r = c.recv_reply()
            check(r.get("ok") is True and r.get("id") == rid, "%s: %s", rid, r)
        wsend.join(60)
        log("export that waited %.1f s for the budget (--idle-timeout 1): kept open, then "
            "written" % (time.monotonic() - t_wait))
        stop.set()
        bt.join(60)
        check(not busy_errors, "the busy connection failed: %s", busy_errors[:3])
        log("busy connection: %d pings answered, never closed" % len(busy_replies))
        check(len(busy_replies) > 0, "the busy connection got no replies")
        lines = [l for l in d.log().splitlines() if "--idle-timeout" in l]
        log("log: %s" % (lines[:3],))
        check(len(lines) >= 3, "expected at least 3 idle-timeout log lines:\n%s", d.log())
        st = d.stats()
        check(st.get("idle_timeouts", 0) >= 3, "stats idle_timeouts %s", st.get("idle_timeouts"))
        for c in (idle_u, idle_t, used, partial, long_c, holder, waiter):
            c.close()
        d.stop()
    finally:
        d.kill()


@R.test
def test_idle_timeout_zero_never():
    """--idle-timeout 0: a connection idle for 2.5 s is still open and served"""
    with kxtest.Daemon(args=["--idle-timeout", "0"]) as d:
        with d.connect(timeout=30) as c:
            time.sleep(2.5)
            check(not c.is_closed(timeout=0.1), "closed with --idle-timeout 0")
            check_equal(c.request({"op": "ping", "id": "z"}).get("id"), "z", "ping after 2.5 s")
        log("idle 2.5 s with --idle-timeout 0: still served")


# ---- frame (slow sender) timeout -----------------------------------------------------------

@R.test
def test_slow_senders_closed_others_served():
    """--frame-timeout 1: a sender stuck inside a header (Unix) and one stuck inside an export
    payload (TCP) each get bad_frame naming --frame-timeout and are closed (the payload's
    budget freed), while a normal client is served throughout and a client sending each
    frame in two halves 0.3 s apart, for longer than the timeout overall, is never cut"""
    name, arrays = soma_clip()
    d = kxtest.Daemon(tcp=True, args=["--frame-timeout", "1"])
    try:
        d.start()
        stop = threading.Event()
        served, failures = [0], []

        def normal():
            try:
                with d.connect(timeout=60) as c:
                    i = 0
                    while not stop.is_set():
                        if i % 5 == 0:
                            r = c.export(kxtest.clip(arrays, 10), skeleton="somaskel30",
                                         output="normal/%d" % i, formats=["npz"], id="n%d" % i)
                        else:
                            r = c.request({"op": "ping", "id": "n%d" % i})
                        if r.get("ok") is not True or r.get("id") != "n%d" % i:
                            failures.append(r)
                        served[0] += 1
                        i += 1
                        time.sleep(0.02)
            except Exception as e:
                failures.append(repr(e))

        def halves():
            try:
                with d.connect(timeout=60) as c:
                    for i in range(6):
                        f = kxtest.pack_frame({"op": "ping", "id": "h%d" % i})
                        c.send(f[:20])
                        time.sleep(0.3)
                        c.send(f[20:])
                        r = c.recv_reply()
                        if r.get("id") != "h%d" % i:
                            failures.append(("halves", r))
            except Exception as e:
                failures.append(("halves", repr(e)))

        nt = threading.Thread(target=normal, daemon=True)
        ht = threading.Thread(target=halves, daemon=True)
        nt.start()
        ht.start()

        s1 = d.connect(timeout=60)
        hb = b'{"op":"ping","id":"slow1"}'
        s1.send(prefix(hb, 0) + hb[: len(hb) // 2])
        hdr, payload = kxtest.export_request(arrays, skeleton="somaskel30", output="slow2",
                                             formats=["npz"], id="slow2")
        s2 = d.connect_tcp(timeout=60)
        s2.send(kxtest.pack_frame(hdr, payload)[: 16 + len(header_bytes(hdr)) + len(payload) // 2])
        st = stats_when(d, lambda s: s.get("inflight_bytes", 0) > 0,
                        "the half-sent export to hold its budget")
        log("half-sent export holds %d bytes of the in-flight budget" % st["inflight_bytes"])

        r1 = s1.recv_reply()
        code, msg = kxtest.reply_error(r1)
        log("stuck in the header (unix): %s" % r1)
        check_equal(code, "bad_frame", "code for a header that never completes")
        check("id" not in r1, "reply to an unparsed header carries an id: %s" % r1)
        check("--frame-timeout" in (msg or ""), "message does not name --frame-timeout: %r", msg)
        check(s1.is_closed(timeout=30), "the slow sender's connection stayed open")
        r2 = s2.recv_reply()
        code, msg = kxtest.reply_error(r2)
        log("stuck in the payload (tcp): %s" % r2)
        check_equal(code, "bad_frame", "code for a payload that never completes")
        check_equal(r2.get("id"), "slow2", "id of the judged header's reply")
        check(s2.is_closed(timeout=30), "the slow sender's TCP connection stayed open")
        check(not os.path.exists(d.path("slow2.npz")), "the dropped export was written")
        ht.join(60)
        stop.set()
        nt.join(60)
        check(not failures, "other clients failed: %s", failures[:3])
        log("normal client: %d requests served meanwhile; the two-halves client: 6 of 6"
            % served[0])
        st = d.stats()
        check_equal(st.get("frame_timeouts"), 2, "stats frame_timeouts")
        check_equal(st.get("inflight_bytes"), 0, "in-flight bytes after the timeouts")
        lines = [l for l in d.log().splitlines()
                 if "--frame-timeout" in l and "kimodo-exportd: request " not in l]
        log("log: %s" % lines)
        check_equal(len(lines), 2, "frame-timeout log lines")
        s1.close()
        s2.close()
        d.stop()
    finally:
        d.kill()


@R.test
def test_frame_clock_stops_while_waiting_for_budget():
    """--frame-timeout 2, --max-inflight 1.5 accounts: H1 holds the budget with a half-sent export;
    H2 and then W queue for it; H1 times out, H2 gets the budget, holds it and times out too,
    then W runs: W waited far longer than the timeout, but that waiting was the daemon's
    doing, so W is not timed out and succeeds (and H2, which also waited, got its full
    timeout after the wait)"""
    name, arrays = soma_clip()
    one = kxtest.account_of(*kxtest.export_request(arrays, skeleton="somaskel30", output="h1",
                                                   formats=["npz"]))
    d = kxtest.Daemon(args=["--frame-timeout", "2", "--max-inflight", str(one * 3 // 2)])
    try:
        d.start()
        frames = {}
        for rid in ("h1", "h2", "w"):
            hdr, payload = kxtest.export_request(arrays, skeleton="somaskel30", output=rid,
                                                 formats=["npz"], id=rid)
            frames[rid] = (kxtest.pack_frame(hdr, payload), len(payload))
        conns = {rid: d.connect(timeout=120) for rid in frames}
        cut = lambda rid: len(frames[rid][0]) - frames[rid][1] + 1000
        t0 = time.monotonic()
        conns["h1"].send(frames["h1"][0][:cut("h1")])
        stats_when(d, lambda s: s.get("inflight_bytes", 0) > 0, "H1 admitted")
        conns["h2"].send(frames["h2"][0][:cut("h2")])
        stats_when(d, lambda s: s.get("inflight_waiting") == 1, "H2 waiting")
        sw = Sender(conns["w"], frames["w"][0])
        st = stats_when(d, lambda s: s.get("inflight_waiting") == 2, "W waiting")
        log("after %.2f s: H1 holds %d bytes (limit %d), H2 and W wait, frame timeouts so "
            "far %d" % (time.monotonic() - t0, st["inflight_bytes"], st["inflight_limit"],
                        st["frame_timeouts"]))
        check_equal(st["frame_timeouts"], 0, "timeouts before both waiters were queued "
                    "(the set-up was too slow to show anything)")
        for rid in ("h1", "h2"):
            r = conns[rid].recv_reply()
            log("%s after %.2f s: %s" % (rid, time.monotonic() - t0, r))
            check_equal((r.get("id"), kxtest.reply_error(r)[0]), (rid, "bad_frame"),
                        "%s's reply" % rid)
        r = conns["w"].recv_reply()
        waited = time.monotonic() - t0
        log("w after %.2f s (it waited for the budget longer than --frame-timeout 2): %s"
            % (waited, {k: r.get(k) for k in ("id", "ok", "paths", "error")}))
        check(r.get("ok") is True, "the export that waited for the budget failed: %s", r)
        sw.join(60)
        problems = kxtest.check_npz(d.path("w.npz"), kxtest.expected_npz(arrays, "somaskel30"))
        check(not problems, "w.npz: %s", problems)
        st = d.stats()
        check_equal(st.get("frame_timeouts"), 2, "frame timeouts (H1, H2)")
        check_equal((st.get("inflight_bytes"), st.get("inflight_waiting")), (0, 0),
                    "budget afterwards")
        for c in conns.values():
            c.close()
        d.stop()
    finally:
        d.kill()


# ---- a reader that stops reading, a partial frame without --frame-timeout ------------------

def read_replies(c, n, chunk=1 << 16, pause=0.0):
    """Reads up to n replies from c, recv()ing at most `chunk` bytes at a time with `pause`
    seconds between reads; returns (ids, closed): closed when the stream ended first."""
    ids = []
    while len(ids) < n:
        while True:
            if len(c.buf) >= 16:
                hlen, plen = struct.unpack("<IQ", c.buf[4:16])
                if len(c.buf) >= 16 + hlen + plen:
                    break
            if pause:
                time.sleep(pause)
            try:
                data = c.sock.recv(chunk)
            except (ConnectionResetError, BrokenPipeError):
                data = b""
            if not data:
                return ids, True
            c.buf += data
        ids.append(c.recv_reply().get("id"))
    return ids, False


@R.test
def test_unread_replies_close_a_connection():
    """--idle-timeout 3: a client that pipelines 5000 pings and never reads a reply is closed
    once its replies have made no progress for the timeout (logged as such, counted in
    idle_timeouts), the replies it had not taken dropped; a client that pipelines as many
    and reads them slowly (4 KiB every 0.1 s, some 7 s in all) is not closed while it reads
    and gets all 5000 in order (3 s, not 1: the reader's 0.1 s pauses keep a wide margin on a
    loaded machine, where a sanitizer build once stalled it past 1 s)"""
    n = 5000
    d = kxtest.Daemon(args=["--idle-timeout", "3"])
    try:
        d.start()
        burst = lambda tag: b"".join(kxtest.pack_frame({"op": "ping", "id": "%s%d" % (tag, i)})
                                     for i in range(n))
        deaf = d.connect(timeout=60)
        deaf.send(burst("d"))  # read by the daemon at once: 5000 replies owed
        slow = d.connect(timeout=60)
        slow.send(burst("s"))
        got = {}
        t0 = time.monotonic()

        def slow_reader():
            got["ids"], got["closed"] = read_replies(slow, n, chunk=4 << 10, pause=0.1)
            got["took"] = time.monotonic() - t0
        t = threading.Thread(target=slow_reader, daemon=True)
        t.start()
        wait_for(lambda: "not read" in d.log(), "the non-reading client to be closed")
        line = [l for l in d.log().splitlines() if "--idle-timeout" in l]
        log("log: %s" % line)
        check(len(line) == 1 and "not read" in line[0], "log lines: %s", line)
        ids, closed = read_replies(deaf, n)
        log("non-reading client: closed by the daemon; %d of %d replies were in the socket "
            "when it finally read, then end of stream: %s" % (len(ids), n, closed))
        check(closed and len(ids) < n, "the non-reading client got %d replies, closed %s"
              % (len(ids), closed))
        check_equal(ids, ["d%d" % i for i in range(len(ids))], "the replies it did get")
        t.join(300)
        check(not t.is_alive(), "the slow reader is still reading")
        log("slow reader: %d replies in %.1f s, stream ended early: %s"
            % (len(got["ids"]), got["took"], got["closed"]))
        check(not got["closed"], "the slow reader's connection was closed")
        check_equal(got["ids"], ["s%d" % i for i in range(n)], "the slow reader's replies")
        st = d.stats()
        log("stats idle_timeouts %d" % st.get("idle_timeouts"))
        check(st.get("idle_timeouts", 0) >= 1, "idle_timeouts %s" % st.get("idle_timeouts"))
        deaf.close()
        slow.close()
        d.stop()
    finally:
        d.kill()


@R.test
def test_partial_frame_idle_without_frame_timeout():
    """--frame-timeout 0 --idle-timeout 1: a connection that sent one byte of a prefix, one
    that stopped inside a header and one that stopped inside an admitted export's payload
    are closed as idle (the payload's budget returned); one that sends a byte of its frame
    every 0.2 s for 2.5 s is not, and is answered when the frame is complete"""
    name, arrays = soma_clip()
    d = kxtest.Daemon(args=["--frame-timeout", "0", "--idle-timeout", "1"])
    try:
        d.start()
        stray = d.connect(timeout=60)
        stray.send(b"K")
        hb = b'{"op":"ping","id":"inside"}'
        in_header = d.connect(timeout=60)
        in_header.send(prefix(hb, 0) + hb[:5])
        hdr, payload = kxtest.export_request(arrays, skeleton="somaskel30", output="stuck",
                                             formats=["npz"], id="stuck")
        frame = kxtest.pack_frame(hdr, payload)
        in_payload = d.connect(timeout=60)
        in_payload.send(frame[:len(frame) - len(payload) // 2])
        stats_when(d, lambda s: s.get("inflight_bytes", 0) > 0, "the payload admitted")
        trickle = d.connect(timeout=60)
        tf = kxtest.pack_frame({"op": "ping", "id": "trickle"})
        t0 = time.monotonic()
        i = 0
        while time.monotonic() - t0 < 2.5 and i < len(tf) - 1:
            trickle.send(tf[i:i + 1])
            i += 1
            time.sleep(0.2)
        for what, c in (("one stray byte", stray), ("inside a header", in_header),
                        ("inside a payload", in_payload)):
            check(c.is_closed(timeout=30), "the connection %s was not closed" % what)
            log("connection %s: closed as idle" % what)
        check(not trickle.is_closed(timeout=0.1), "the trickling connection was closed")
        trickle.send(tf[i:])
        r = trickle.recv_reply()
        log("trickling connection: %d bytes over %.1f s, then the rest: %s"
            % (i, time.monotonic() - t0, r))
        check_equal(r.get("id"), "trickle", "the trickled ping's reply")
        st = d.stats()
        log("stats: idle_timeouts %s, frame_timeouts %s, inflight_bytes %s"
            % (st.get("idle_timeouts"), st.get("frame_timeouts"), st.get("inflight_bytes")))
        check_equal((st.get("idle_timeouts"), st.get("frame_timeouts"), st.get("inflight_bytes")),
                    (3, 0, 0), "idle_timeouts, frame_timeouts, inflight_bytes")
        check(not os.path.exists(d.path("stuck.npz")), "the cut export was written")
        for c in (stray, in_header, in_payload, trickle):
            c.close()
        d.stop()
    finally:
        d.kill()


def main_thread_syscall(pid):
    """The main thread's /proc syscall line split ("1 0x2 ..." is blocked in write(2, ...))."""
    with open("/proc/%d/task/%d/syscall" % (pid, pid)) as f:
        return f.read().split()


class StderrPipeDaemon(kxtest.Daemon):
    """A daemon whose stderr (the log) is a one-page pipe that the test reads only when it
    chooses: filling it stalls the daemon's loop inside a log line, on demand."""

    def start(self, timeout=30.0):
        import fcntl
        r, w = os.pipe()
        fcntl.fcntl(w, 1031, 4096)  # F_SETPIPE_SZ: the smallest pipe, one page
        self.logf = open(self.log_path, "wb")
        log("start:", " ".join(self.argv()), "(stderr: a 4 KiB pipe)")
        self.proc = subprocess.Popen(self.argv(), stdout=self.logf, stderr=w)
        os.close(w)
        self.err_r = r
        self.err_text = b""
        self.drainer = None
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                if self.ping().get("ok") is True:
                    return self
            except (OSError, kxtest.Closed):
                pass
            time.sleep(0.05)
        self.kill()
        raise RuntimeError("daemon did not answer a ping")

    def pipe_bytes(self):
        import fcntl
        import termios
        buf = fcntl.ioctl(self.err_r, termios.FIONREAD, b"\0\0\0\0")
        return struct.unpack("i", buf)[0]

    def drain(self):
        """From now on stderr is read (the loop goes on)."""
        def run():
            while True:
                data = os.read(self.err_r, 65536)
                if not data:
                    return
                self.err_text += data
        self.drainer = threading.Thread(target=run, daemon=True)
        self.drainer.start()

    def log(self):
        return self.err_text.decode("utf-8", "replace")


def wait_busy_or_blocked(d, c):
    """True once c's `busy` reply is read; False when the loop blocked in a log write first
    (the reply is then read by check_refused after the drain)."""
    deadline = time.monotonic() + 60
    c.sock.settimeout(0.2)
    try:
        while time.monotonic() < deadline:
            try:
                c.pending_reply = c.recv_reply()
                return True
            except (socket.timeout, TimeoutError):
                if main_thread_syscall(d.proc.pid)[:2] == ["1", "0x2"]:
                    return False
        raise kxtest.Failure("no busy reply and the loop is not blocked in a log write "
                             "(main thread: %s; pipe %d bytes)"
                             % (" ".join(main_thread_syscall(d.proc.pid)[:3]), d.pipe_bytes()))
    finally:
        c.sock.settimeout(60)


def check_refused(conns):
    for c in conns:
        r = getattr(c, "pending_reply", None) or c.recv_reply()
        check_equal(kxtest.reply_error(r)[0], "busy", "refused connection")


def late_frame_round(ft):
    """One try of test_frame_completed_while_the_loop_was_late with --frame-timeout ft.
    Returns None when the loop could not be held before the deadline (a slow machine: the
    premise failed, nothing was learnt), else after checking the outcome."""
    d = StderrPipeDaemon(args=["--frame-timeout", str(ft), "--max-connections", "2"])
    try:
        d.start()
        a = d.connect(timeout=60)
        check(a.request({"op": "ping", "id": "a0"}).get("id") == "a0", "A is not served")
        h = d.connect(timeout=60)
        st0 = h.request({"op": "stats"})
        check(st0.get("ok") is True, "H is not served: %s", st0)
        f = kxtest.pack_frame({"op": "ping", "id": "late"})
        a.send(f[:20])
        t_sent = time.monotonic()
        # the daemon has read A's partial frame (its frame clock runs) before the stall
        wait_for(lambda: h.request({"op": "stats"})["bytes_in"] >= st0["bytes_in"] + 20 +
                 len(kxtest.pack_frame({"op": "stats"})), "the partial frame to be read")
        # each refused connection logs a line: fill the pipe until the loop blocks in one
        refused = []
        for k in range(400):
            if main_thread_syscall(d.proc.pid)[:2] == ["1", "0x2"]:
                break
            before = d.pipe_bytes()
            c = d.connect(timeout=60)
            refused.append(c)
            # the loop may block in this very refusal's log line before its reply is written:
            # then the reply is read after the drain
            if not wait_busy_or_blocked(d, c):
                break
            wait_for(lambda: d.pipe_bytes() != before or
                     main_thread_syscall(d.proc.pid)[:2] == ["1", "0x2"],
                     "the refusal's log line", 30)
        held_after = time.monotonic() - t_sent
        sc = main_thread_syscall(d.proc.pid)
        log("--frame-timeout %g: after %d refused connections (%.2f s) the pipe holds %d bytes; "
            "main thread: %s" % (ft, len(refused), held_after, d.pipe_bytes(), " ".join(sc[:3])))
        check(sc[:2] == ["1", "0x2"], "the loop did not block in a log write: %s", sc)
        if held_after > 0.7 * ft:
            log("the loop was held only %.2f s after the frame started, too close to the %g s "
                "deadline: inconclusive, trying again with a longer timeout" % (held_after, ft))
            d.drain()
            check_refused(refused)
            for c in refused + [a, h]:
                c.close()
            d.stop()
            return None
        # past A's deadline while the loop is held, then A completes its frame
        time.sleep(max(0.0, t_sent + ft + 1.5 - time.monotonic()))
        a.send(f[20:])
        time.sleep(0.2)
        d.drain()
        r = a.recv_reply()
        log("A's frame, completed %.1f s after it started (while the loop was held): %s"
            % (time.monotonic() - t_sent, r))
        check_equal((r.get("id"), r.get("ok")), ("late", True), "the late frame's reply")
        check_equal(a.request({"op": "ping", "id": "a1"}).get("id"), "a1", "A still served")
        check_refused(refused)
        st = h.request({"op": "stats"})
        check_equal(st.get("frame_timeouts"), 0, "frame_timeouts")
        for c in refused + [a, h]:
            c.close()
        d.stop()
        return True
    finally:
        d.kill()


@R.test
def test_frame_completed_while_the_loop_was_late():
    """--frame-timeout: a frame whose last bytes reached the daemon's socket before the
    loop got round to its deadline (the loop held up in a log write to a full stderr pipe
    past the deadline) is answered, not dropped as a timed-out frame. Holding the loop must
    happen well before the deadline; on a slow machine the timeout is doubled and tried again"""
    for ft in (1, 2, 4, 8, 16):
        if late_frame_round(ft):
            return
    check(False, "the loop could never be held before the frame deadline, even at 16 s")


# ---- in-flight budget --------------------------------------------------------------------

@R.test
def test_max_inflight_pauses_then_completes():
    """--max-inflight 1.5 accounts: an export half sent holds its account; two more wait
    (stats show 2 waiting, no reply yet); once the first is complete all three succeed; then
    8 clients x 5 exports under the same budget all succeed"""
    name, arrays = soma_clip()
    hdr, payload = kxtest.export_request(arrays, skeleton="somaskel30", output="hold",
                                         formats=["npz"], id="hold")
    one = kxtest.account_of(hdr, payload)
    d = kxtest.Daemon(args=["--max-inflight", str(one * 3 // 2), "--workers", "2"])
    try:
        d.start()
        frame = kxtest.pack_frame(hdr, payload)
        h = d.connect(timeout=120)
        cut = len(frame) - len(payload) // 2
        h.send(frame[:cut])
        stats_when(d, lambda s: s.get("inflight_bytes", 0) > 0, "the holder's budget")
        waiters = []
        for i in range(2):
            whdr, wpl = kxtest.export_request(arrays, skeleton="somaskel30", output="w%d" % i,
                                              formats=["npz"], id="w%d" % i)
            c = d.connect(timeout=120)
            waiters.append((c, Sender(c, kxtest.pack_frame(whdr, wpl)), "w%d" % i))
        st = stats_when(d, lambda s: s.get("inflight_waiting") == 2, "two waiters")
        log("holder half sent: inflight_bytes %d (limit %d), %d connections waiting"
            % (st["inflight_bytes"], st["inflight_limit"], st["inflight_waiting"]))
        check_equal(st["inflight_bytes"], one, "in-flight bytes while waiting (one account)")
        for c, _, rid in waiters:
            check(no_reply_yet(c), "%s was answered while the budget was full", rid)
        h.send(frame[cut:])
        check(h.recv_reply().get("ok") is True, "the holder's export failed")
        for c, s, rid in waiters:
            r = c.recv_reply()
            check(r.get("ok") is True and r.get("id") == rid, "%s: %s", rid, r)
            s.join(60)
            c.close()
        h.close()
        for stem in ("hold", "w0", "w1"):
            problems = kxtest.check_npz(d.path(stem + ".npz"),
                                        kxtest.expected_npz(arrays, "somaskel30"))
            check(not problems, "%s.npz: %s", stem, problems)
        log("holder and both waiters written and valid")

        errors = []

        def client(k):
            try:
                with d.connect(timeout=120) as c:
                    for i in range(5):
                        r = c.export(arrays, skeleton="somaskel30", output="many/%d_%d" % (k, i),
                                     formats=["npz"], id="m%d_%d" % (k, i))
                        if r.get("ok") is not True or r.get("id") != "m%d_%d" % (k, i):
                            errors.append(r)
            except Exception as e:
                errors.append(repr(e))
        ts = [threading.Thread(target=client, args=(k,)) for k in range(8)]
        for t in ts:
            t.start()
        for t in ts:
            t.join(300)
        check(not errors, "concurrent exports under the budget failed: %s", errors[:3])
        n = len(os.listdir(d.path("many")))
        check_equal(n, 40, "files written by 8 x 5 exports")
        st = d.stats()
        log("8 clients x 5 exports of %d bytes each under a 256 KiB budget: all %d written; "
            "stats inflight_bytes %d, waiting %d" % (len(payload), n, st["inflight_bytes"],
                                                     st["inflight_waiting"]))
        check_equal((st["inflight_bytes"], st["inflight_waiting"]), (0, 0), "budget at rest")
        d.stop()
    finally:
        d.kill()


# ---- judged before the payload ----------------------------------------------------------

def huge_export_header(payload_len, **fields):
    """An export header whose one array fills payload_len bytes (a valid header)."""
    t = payload_len // (30 * 9 * 4)
    hdr = {"op": "export", "skeleton": "somaskel30", "output": "huge", "formats": ["npz"],
           "arrays": {"global_rot_mats": {"dtype": "<f4", "shape": [t, 30, 3, 3], "offset": 0}}}
    hdr.update(fields)
    return hdr, t * 30 * 9 * 4


@R.test
def test_token_checked_before_payload():
    """a daemon with a token: an export header without the token declaring a 256 MiB payload
    is answered unauthorized before a single payload byte is sent, the daemon's memory does
    not grow by the payload, the payload is then read and dropped and the same connection
    still serves; a wrong token likewise; the right token exports"""
    name, arrays = soma_clip()
    d = kxtest.Daemon(token="open-sesame")
    try:
        d.start()
        before = status_kb(d.proc.pid)
        hdr, plen = huge_export_header(256 << 20, id="huge")
        hb = header_bytes(hdr)
        with d.connect(timeout=120) as c:
            c.send(prefix(hb, plen) + hb)
            r = c.recv_reply()
            after = status_kb(d.proc.pid)
            code, msg = kxtest.reply_error(r)
            log("header only, %d-byte payload declared, no token: %s" % (plen, r))
            check_equal(code, "unauthorized", "code without the token")
            check_equal(r.get("id"), "huge", "id of the refused request")
            grow = {k: after[k] - before[k] for k in before}
            log("daemon memory before %s KiB, after %s KiB (growth %s KiB)"
                % (before, after, grow))
            check(grow["VmSize"] < (64 << 10) and grow["VmRSS"] < (64 << 10),
                  "the daemon grew by %s KiB for a refused %d-byte payload", grow, plen)
            chunk = bytes(1 << 20)
            sent = 0
            while sent < plen:
                n = min(len(chunk), plen - sent)
                c.send(chunk[:n])
                sent += n
            r = c.request({"op": "ping", "id": "after"})
            check_equal(r.get("id"), "after", "ping on the same connection after the payload")
            end = status_kb(d.proc.pid)
            log("payload streamed and dropped; memory now %s KiB" % end)
            check(end["VmHWM"] - before["VmHWM"] < (64 << 10),
                  "peak memory grew by %d KiB while the payload was dropped",
                  end["VmHWM"] - before["VmHWM"])
            # a wrong token: same answer, connection still usable
            hdr, plen = huge_export_header(32 << 20, id="wrong", token="nope")
            hb = header_bytes(hdr)
            c.send(prefix(hb, plen) + hb)
            r = c.recv_reply()
            check_equal(kxtest.reply_error(r)[0], "unauthorized", "code with a wrong token")
            c.send(bytes(plen))
            r = c.export(arrays, skeleton="somaskel30", output="ok", formats=["npz"],
                         token="open-sesame", id="good")
            check(r.get("ok") is True, "export with the token: %s", r)
        st = d.stats()
        log("stats: discarded_bytes %d, errors %d" % (st["discarded_bytes"], st["errors"]))
        check(st["discarded_bytes"] >= (256 << 20) + (32 << 20) - 2 * 1080,
              "discarded_bytes %d" % st["discarded_bytes"])
        check(not os.path.exists(d.path("huge.npz")), "a refused export wrote a file")
        d.stop()
    finally:
        d.kill()


@R.test
def test_frame_timeout_after_refusal_one_reply():
    """--frame-timeout 1 on a daemon with a token: an export header without the token that
    declares a 64 MiB payload, then a few payload bytes, then nothing (Unix and TCP): exactly
    one reply per request frame, the request's own unauthorized, then end of stream when the
    frame times out while its payload is dropped; counted in frame_timeouts and logged"""
    d = kxtest.Daemon(tcp=True, token="open-sesame", args=["--frame-timeout", "1"])
    try:
        d.start()
        for kind in ("unix", "tcp"):
            hdr, plen = huge_export_header(64 << 20, id="refused-" + kind)
            hb = header_bytes(hdr)
            c = d.connect(timeout=30) if kind == "unix" else d.connect_tcp(timeout=30)
            with c:
                c.send(prefix(hb, plen) + hb + bytes(100))
                r = c.recv_reply()
                log("%s: first reply %s" % (kind, r))
                check_equal(kxtest.reply_error(r)[0], "unauthorized", "%s: code" % kind)
                check_equal(r.get("id"), "refused-" + kind, "%s: id" % kind)
                try:
                    extra = c.recv_reply()
                except (kxtest.Closed, ConnectionResetError) as e:
                    log("%s: then %s" % (kind, e))
                    extra = None
                check(extra is None, "%s: a second reply to the same frame: %s", kind, extra)
        st = d.stats()
        check_equal(st.get("frame_timeouts"), 2, "stats frame_timeouts")
        lines = [l for l in d.log().splitlines()
                 if "--frame-timeout" in l and "kimodo-exportd: request " not in l]
        log("log: %s" % lines)
        check_equal(len(lines), 2, "frame-timeout log lines")
        check(all("already answered" in l for l in lines),
              "log lines do not say the request was already answered: %s", lines)
        check_equal(d.ping().get("ok"), True, "ping after both connections were closed")
        d.stop()
    finally:
        d.kill()


@R.test
def test_unused_payload_tail_not_stored():
    """an export whose payload_len is 128 MiB more than its arrays use: the export succeeds
    and the daemon's peak memory does not grow by the unused tail (it is read and dropped)"""
    name, arrays = soma_clip()
    with kxtest.Daemon() as d:
        hdr, payload = kxtest.export_request(arrays, skeleton="somaskel30", output="tail",
                                             formats=["npz"], id="tail")
        tail = 128 << 20
        hb = header_bytes(hdr)
        before = status_kb(d.proc.pid)
        with d.connect(timeout=120) as c:
            c.send(prefix(hb, len(payload) + tail) + hb + payload)
            chunk = bytes(1 << 20)
            for _ in range(tail >> 20):
                c.send(chunk)
            r = c.recv_reply()
        after = status_kb(d.proc.pid)
        log("payload %d bytes used + %d unused: %s; memory before %s KiB, after %s KiB"
            % (len(payload), tail, {k: r.get(k) for k in ("id", "ok", "paths")}, before, after))
        check(r.get("ok") is True, "export with an unused tail: %s", r)
        check(after["VmHWM"] - before["VmHWM"] < (64 << 10),
              "peak memory grew by %d KiB for an unused %d-byte tail",
              after["VmHWM"] - before["VmHWM"], tail)
        problems = kxtest.check_npz(d.path("tail.npz"), kxtest.expected_npz(arrays, "somaskel30"))
        check(not problems, "tail.npz: %s", problems)


@R.test
def test_max_elements():
    """--max-elements 4000: 1 x 150 x 30 (4500) is too_large naming B, T, J and the flag,
    answered from the header alone, and the connection still serves; 1 x 100 x 30 and
    2 x 60 x 30 pass; 2 x 70 x 30 (4200) is too_large"""
    name, arrays = soma_clip()
    with kxtest.Daemon(args=["--max-elements", "4000"]) as d:
        with d.connect(timeout=60) as c:
            hdr, payload = kxtest.export_request(arrays, skeleton="somaskel30", output="big",
                                                 formats=["npz"], id="e1")
            hb = header_bytes(hdr)
            c.send(prefix(hb, len(payload)) + hb)  # the header alone is enough to judge
            r = c.recv_reply()
            code, msg = kxtest.reply_error(r)
            log("1 x 150 x 30: %s" % r)
            check_equal(code, "too_large", "code over --max-elements")
            for part in ("B=1", "T=150", "J=30", "4500", "--max-elements"):
                check(part in (msg or ""), "message lacks %r: %r", part, msg)
            c.send(payload)  # read and dropped
            for shape, stem, want_ok in (((100,), "t100", True), ((2, 60), "b2t60", True),
                                         ((2, 70), "b2t70", False)):
                if len(shape) == 1:
                    a = kxtest.clip(arrays, shape[0])
                else:
                    a = {k: np.stack([v[:shape[1]]] * shape[0]) for k, v in arrays.items()}
                r = c.export(a, skeleton="somaskel30", output=stem, formats=["npz"], id=stem)
                log("%s: ok=%s %s" % (" x ".join(map(str, shape + (30,))), r.get("ok"),
                                       kxtest.reply_error(r)))
                if want_ok:
                    check(r.get("ok") is True, "%s refused: %s", stem, r)
                else:
                    check_equal(kxtest.reply_error(r)[0], "too_large", "code for %s" % stem)
            check(not os.path.exists(d.path("big.npz")), "the refused export wrote a file")


# ---- connections -----------------------------------------------------------------------

@R.test
def test_busy_over_max_connections():
    """--max-connections 2: a third connection gets one busy reply without id and is closed;
    after one of the two closes, a new connection is served"""
    with kxtest.Daemon(args=["--max-connections", "2"]) as d:
        c1, c2 = d.connect(timeout=30), d.connect(timeout=30)
        for i, c in enumerate((c1, c2)):
            check(c.request({"op": "ping", "id": "c%d" % i}).get("ok") is True, "ping %d" % i)
        c3 = d.connect(timeout=30)
        r = c3.recv_reply()
        log("third connection: %s" % r)
        check_equal(kxtest.reply_error(r)[0], "busy", "code over --max-connections")
        check("id" not in r, "the busy reply carries an id")
        check(c3.is_closed(timeout=30), "the busy connection stayed open")
        c1.close()

        def served():
            try:
                with d.connect(timeout=30) as c:
                    return c.request({"op": "ping", "id": "again"}).get("id") == "again"
            except (OSError, kxtest.Closed):
                return False
        wait_for(served, "a connection to be served after one closed", 60)
        log("after closing one: a new connection is served")
        c2.close()
        c3.close()


# ---- TCP without a token --------------------------------------------------------------------

def run_daemon_expect_exit(args):
    d = kxtest.Daemon()
    argv = [kxtest.DAEMON, "--root", d.root, "--unix", d.sock_path] + args
    log("start:", " ".join(argv))
    try:
        p = subprocess.run(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, timeout=60)
    except subprocess.TimeoutExpired:
        raise kxtest.Failure("the daemon started (did not exit) with %s" % args)
    err = p.stderr.decode("utf-8", "replace")
    log("exit %d: %s" % (p.returncode, err.strip()))
    left = os.path.exists(d.sock_path)
    d.cleanup()
    check(not left, "the refused daemon left its socket file")
    return p.returncode, err


def tcp_port_from_log(d):
    def find():
        for line in d.log().splitlines():
            if "listening on tcp:" in line:
                return int(line.rsplit(":", 1)[1])
        return None
    return wait_for(find, "the TCP listening line", 30)


@R.test
def test_tcp_non_loopback_needs_token():
    """--tcp 0.0.0.0:0 and [::]:0 without --token-file exit non-zero naming --token-file and
    --insecure-tcp; with --insecure-tcp they start, and a token given too still holds
    (exports need it); loopback (localhost) needs neither. Plaintext with a token alone is
    refused since TLS (test_tls.py)"""
    for spec in ("0.0.0.0:0", "[::]:0"):
        rc, err = run_daemon_expect_exit(["--tcp", spec])
        check(rc != 0, "exit status %d for --tcp %s without a token" % (rc, spec))
        for part in ("--token-file", "--insecure-tcp", "loopback"):
            check(part in err, "the refusal of --tcp %s does not say %r: %r", spec, part, err)

    with kxtest.Daemon(args=["--tcp", "0.0.0.0:0", "--insecure-tcp"]) as d:
        port = tcp_port_from_log(d)
        with kxtest.Conn(tcp=("127.0.0.1", port), timeout=30) as c:
            check(c.request({"op": "ping"}).get("ok") is True, "ping over --insecure-tcp")
        log("--tcp 0.0.0.0:0 --insecure-tcp: started, port %d answers" % port)

    name, arrays = soma_clip()
    with kxtest.Daemon(token="t0ken", args=["--tcp", "0.0.0.0:0", "--insecure-tcp"]) as d:
        port = tcp_port_from_log(d)
        with kxtest.Conn(tcp=("127.0.0.1", port), timeout=30) as c:
            r = c.export(kxtest.clip(arrays, 5), skeleton="somaskel30", output="x",
                         formats=["npz"])
            check_equal(kxtest.reply_error(r)[0], "unauthorized", "export without the token")
            r = c.export(kxtest.clip(arrays, 5), skeleton="somaskel30", output="x",
                         formats=["npz"], token="t0ken")
            check(r.get("ok") is True, "export with the token: %s", r)
        log("--tcp 0.0.0.0:0 --insecure-tcp with --token-file: started; exports need the token")

    with kxtest.Daemon(args=["--tcp", "localhost:0"]) as d:
        port = tcp_port_from_log(d)
        log("--tcp localhost:0 without a token: started (port %d)" % port)


# ---- the Unix socket --------------------------------------------------------------------------

@R.test
def test_unix_socket_mode():
    """the socket file has mode 0660 by default and exactly --unix-mode otherwise"""
    for args, want in (([], 0o660), (["--unix-mode", "0600"], 0o600),
                       (["--unix-mode", "666"], 0o666)):
        with kxtest.Daemon(args=args) as d:
            st = os.stat(d.sock_path)
            mode = stat.S_IMODE(st.st_mode)
            log("%s -> socket mode %04o, a socket: %s" % (args or "default", mode,
                                                          stat.S_ISSOCK(st.st_mode)))
            check(stat.S_ISSOCK(st.st_mode), "not a socket")
            check_equal(oct(mode), oct(want), "socket mode with %s" % args)


@R.test
def test_stale_socket_replaced_live_one_kept():
    """a socket file left by a dead process is replaced (and logged); a live daemon's socket
    makes a second daemon exit 1 and stays working; a regular file is never removed"""
    d = kxtest.Daemon()
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.bind(d.sock_path)
    s.close()  # the file stays, nobody listens: stale
    check(os.path.exists(d.sock_path), "could not plant a stale socket")
    try:
        d.start()
        check("removed stale socket" in d.log(), "no log line for the stale socket:\n%s",
              d.log())
        log("stale socket file: replaced, daemon serves")

        other = kxtest.Daemon()  # its own root, the live daemon's socket
        argv = [kxtest.DAEMON, "--root", other.root, "--unix", d.sock_path]
        p = subprocess.run(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, timeout=60)
        err = p.stderr.decode("utf-8", "replace")
        log("second daemon on the live socket: exit %d: %s" % (p.returncode, err.strip()))
        check_equal(p.returncode, 1, "exit status on a live socket")
        check("another daemon is listening" in err, "refusal reason: %r", err)
        check(d.ping().get("ok") is True, "the live daemon stopped answering")
        other.cleanup()

        plain = os.path.join(d.tmp, "plain-file")
        with open(plain, "w") as f:
            f.write("keep me")
        p = subprocess.run([kxtest.DAEMON, "--root", other.root, "--unix", plain],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, timeout=60)
        err = p.stderr.decode("utf-8", "replace")
        log("daemon on a regular file: exit %d: %s" % (p.returncode, err.strip()))
        # a refused configuration (what --check-config refuses): exit 2, before the root
        check_equal(p.returncode, 2, "exit status on a regular file")
        check(not os.path.exists(other.root), "the refused start created its root")
        with open(plain) as f:
            check_equal(f.read(), "keep me", "the regular file's content")
        d.stop()
    finally:
        d.kill()


if __name__ == "__main__":
    sys.exit(R.run())
