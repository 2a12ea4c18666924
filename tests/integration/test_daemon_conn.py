"""Connection handling of a live daemon, with the raw KXP1 client: pipelining against a
small --max-outstanding, and replies that close the connection arriving intact over TCP."""
import sys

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


if __name__ == "__main__":
    sys.exit(R.run_with_daemon(tcp=True, args=["--max-outstanding", str(MAX_OUTSTANDING)]))
