"""Connection handling of a live daemon, with the raw KXP1 client: pipelining against a
small --max-outstanding, and the replies before a connection is closed (too_large,
bad_frame) arriving intact over TCP while the client is still sending, rather than being
cut off by the reset a close with unread input causes."""
import os
import socket
import struct
import sys
import threading
import time

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_daemon_conn")
MAX_OUTSTANDING = 2


@R.test
def test_pipelined_pings_in_one_write(d):
    """1000 pings and stats pipelined in one write (far more than --max-outstanding 2):
    every one is answered, in order, with its id"""
    n = 1000
    frames, want = [], []
    for i in range(n):
        op = "stats" if i % 100 == 99 else "ping"
        frames.append(kxtest.pack_frame({"op": op, "id": "p%04d" % i}))
        want.append((op, "p%04d" % i))
    with d.connect(timeout=60) as c:
        c.send(b"".join(frames))
        for i, (op, rid) in enumerate(want):
            r = c.recv_reply()
            check(r.get("ok") is True, "reply %d failed: %s", i, r)
            check_equal(r.get("id"), rid, "id of reply %d" % i)
            key = "requests" if op == "stats" else "version"
            check(key in r, "reply %d (%s) has no %s: %s", i, op, key, r)
        r = c.request({"op": "ping", "id": "after"})
        check_equal(r.get("id"), "after", "id of a ping after the burst")
    log("%d pipelined requests answered in order; the connection still serves" % n)


STREAM = 4 << 20  # bytes the client keeps sending after the refused prefix
ROUNDS = 20


def tcp_conn(d, rcvbuf=None):
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    if rcvbuf is not None:
        # set before connect, so the window the daemon sees stays this small
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    s.settimeout(60)
    s.connect(d.tcp)
    c = kxtest.Conn.__new__(kxtest.Conn)
    c.sock, c.peer, c.buf = s, "%s:%d" % d.tcp, b""
    return c


def refused_while_streaming(d, prefix, code, before=b"", pause=0.0, rcvbuf=None):
    """Over TCP, a thread sends `before` + `prefix` and then STREAM more bytes, while this
    thread waits `pause` seconds and reads: first one ok reply per frame in `before`, then
    the error `code`, none of them lost to a reset; then the connection is closed. Returns
    the bytes streamed after the prefix."""
    c = tcp_conn(d, rcvbuf)
    sent = [0]

    def sender():
        chunk = b"\0" * (64 << 10)
        try:
            c.sock.sendall(before + prefix)
            while sent[0] < STREAM:
                c.sock.sendall(chunk)
                sent[0] += len(chunk)
        except OSError:
            pass  # the daemon stops listening at some point: expected

    t = threading.Thread(target=sender)
    t.start()
    try:
        time.sleep(pause)
        n = before.count(kxtest.MAGIC)
        for i in range(n):
            r = c.recv_reply()  # a reset or end of stream here is a lost reply
            check(r.get("ok") is True, "reply %d of %d: %s", i, n, r)
        r = c.recv_reply()
        got, _ = kxtest.reply_error(r)
        check_equal(got, code, "error code while the client streams")
        check(c.is_closed(timeout=60), "the connection stayed open after %s" % code)
    finally:
        t.join(120)
        c.close()
    return sent[0]


@R.test
def test_too_large_reply_survives_streaming(d):
    """too_large for a 2 GiB payload_len while the client keeps sending payload bytes over
    TCP: the reply arrives every time (20 rounds), the connection is then closed"""
    hb = b'{"op": "export"}'
    prefix = kxtest.MAGIC + struct.pack("<IQ", len(hb), 2 << 30) + hb
    for i in range(ROUNDS):
        n = refused_while_streaming(d, prefix, "too_large")
    log("%d rounds: too_large received each time (last round: %d KiB sent after the prefix)"
        % (ROUNDS, n // 1024))
    check(d.ping().get("ok") is True, "daemon does not answer after the rounds")


@R.test
def test_bad_frame_reply_survives_streaming(d):
    """bad_frame (bad magic) while the client keeps sending over TCP: the reply arrives every
    time (20 rounds), the connection is then closed"""
    prefix = b"GET / HTTP/1.1\r\n"
    for i in range(ROUNDS):
        refused_while_streaming(d, prefix, "bad_frame")
    log("%d rounds: bad_frame received each time" % ROUNDS)


@R.test
def test_replies_survive_a_slow_reader(d):
    """2000 pipelined pings, then a too_large prefix and payload bytes streamed, from a client
    with a 4 KiB receive buffer that starts reading only after a pause (its replies back up
    in the daemon's send queue): all 2000 ping replies and the too_large arrive, 10 rounds"""
    pings = b"".join(kxtest.pack_frame({"op": "ping", "id": "p%04d" % i}) for i in range(2000))
    hb = b'{"op": "export"}'
    prefix = kxtest.MAGIC + struct.pack("<IQ", len(hb), 2 << 30) + hb
    for i in range(10):
        refused_while_streaming(d, prefix, "too_large", before=pings, pause=0.2, rcvbuf=4096)
    log("10 rounds: 2000 ping replies and too_large received each time")


@R.test
def test_requests_of_a_closed_connection_are_exported(d):
    """12 exports pipelined to a daemon with one worker, then the client closes at once
    without reading its replies: the exports still queued behind the first are written too
    (every file valid, no temporaries) -- a request the daemon took is never dropped. With
    --max-inflight holding one export at a time, the later frames are still in the socket
    when the first reply fails to go out; they are read and exported all the same"""
    d1 = kxtest.Daemon(args=["--workers", "1", "--max-inflight", "6M"])
    try:
        d1.start()
        name = kxtest.examples()[0]
        arrays = kxtest.load_example(name)
        skel = kxtest.skeleton_of(name)
        stems = ["gone/%02d" % i for i in range(12)]
        data = b""
        for i, stem in enumerate(stems):
            hdr, payload = kxtest.export_request(arrays, skeleton=skel, output=stem,
                                                 formats=["npz"], id="g%d" % i)
            data += kxtest.pack_frame(hdr, payload)
        c = d1.connect(timeout=60)
        c.send(data)
        c.close()
        # wait (bounded) until the pool is idle with every file there
        for _ in range(600):
            st = d1.stats()
            if st.get("queue_depth") == 0 and st.get("workers_busy") == 0 and \
                    all(os.path.exists(d1.path(s + ".npz")) for s in stems):
                break
            time.sleep(0.1)
        for stem in stems:
            problems = kxtest.check_npz(d1.path(stem + ".npz"), kxtest.expected_npz(arrays, skel))
            check(not problems, "%s: %s", stem, "; ".join(problems))
        hidden = [p for p in kxtest.snapshot(d1.root)
                  if os.path.basename(p.rstrip("/")).startswith(".")]
        check(not hidden, "temporaries left: %s", hidden)
        log("all %d exports of the closed connection written and valid" % len(stems))
        d1.stop()
    finally:
        d1.kill()

def soma_clip():
    name = next(n for n in kxtest.examples() if kxtest.skeleton_of(n) == "somaskel30")
    return kxtest.load_example(name)


@R.test
def test_refused_payloads_are_dropped_in_step(d):
    """in one write: an export refused from its header (unknown skeleton) with a 1 MiB
    payload, a ping carrying a 64 KiB payload, a good export, a ping: four replies in order
    (the error with its id, the pings, the export ok), the dropped bytes counted in stats"""
    arrays = soma_clip()
    before = d.stats()["discarded_bytes"]
    bad_hdr, _ = kxtest.export_request(arrays, skeleton="somaskel99", output="never", id="bad")
    good_hdr, good_pl = kxtest.export_request(arrays, skeleton="somaskel30", output="inline",
                                              formats=["npz"], id="good")
    data = (kxtest.pack_frame(bad_hdr, bytes(1 << 20)) +
            kxtest.pack_frame({"op": "ping", "id": "p1"}, bytes(64 << 10)) +
            kxtest.pack_frame(good_hdr, good_pl) + kxtest.pack_frame({"op": "ping", "id": "p2"}))
    with d.connect(timeout=60) as c:
        sender = threading.Thread(target=c.send, args=(data,))
        sender.start()
        replies = [c.recv_reply() for _ in range(4)]
        sender.join(60)
    log("replies: %s" % [(r.get("id"), r.get("ok"), kxtest.reply_error(r)[0]) for r in replies])
    check_equal([r.get("id") for r in replies], ["bad", "p1", "good", "p2"], "reply ids")
    check_equal(kxtest.reply_error(replies[0])[0], "unknown_skeleton", "first reply's code")
    check(all(r.get("ok") is True for r in replies[1:]), "later replies: %s", replies[1:])
    check(not os.path.exists(d.path("never.npz")), "the refused export wrote a file")
    dropped = d.stats()["discarded_bytes"] - before
    log("discarded_bytes grew by %d" % dropped)
    check_equal(dropped, (1 << 20) + (64 << 10), "payload bytes read and dropped")


@R.test
def test_end_inside_a_payload(d):
    """a client that half-closes inside an accepted export's payload gets bad_frame with the
    request's id, then end of stream; nothing is written and the budget is free again"""
    arrays = soma_clip()
    hdr, payload = kxtest.export_request(arrays, skeleton="somaskel30", output="cut",
                                         formats=["npz"], id="cut")
    frame = kxtest.pack_frame(hdr, payload)
    with d.connect(timeout=60) as c:
        c.send(frame[: len(frame) - 1000])
        c.sock.shutdown(socket.SHUT_WR)
        r = c.recv_reply()
        log("reply: %s" % r)
        check_equal(kxtest.reply_error(r)[0], "bad_frame", "code")
        check_equal(r.get("id"), "cut", "id")
        check(c.is_closed(timeout=30), "the connection stayed open")
    check(not os.path.exists(d.path("cut.npz")), "the cut export wrote a file")
    check_equal(d.stats()["inflight_bytes"], 0, "in-flight bytes after the cut")


if __name__ == "__main__":
    sys.exit(R.run_with_daemon(tcp=True, args=["--max-outstanding", str(MAX_OUTSTANDING)]))
