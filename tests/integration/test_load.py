"""Load against a live daemon with the raw KXP1 client: 64 concurrent clients x 50 requests,
half over the Unix socket and half over TCP, each pipelining a few requests: every request
gets its reply with its own id, in order, and every file is there and valid. Then a client
that sends requests and never reads its replies: the daemon stops reading it, its memory
stays bounded, and the other clients are served as before."""
import os
import socket
import sys
import threading
import time
import zipfile

import numpy as np

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_load")
CLIENTS = 64
REQUESTS = 50
WINDOW = 4     # requests a client has in flight
FRAMES = 4     # a small clip keeps 3200 exports quick under ASan

# ASan keeps freed memory in a quarantine (256 MiB by default), which would hide what the
# daemon really holds: a small one makes the RSS figures mean something there too.
os.environ["ASAN_OPTIONS"] = (os.environ.get("ASAN_OPTIONS", "") + ":quarantine_size_mb=8"
                              ).lstrip(":")


def status_kb(pid):
    out = {}
    with open("/proc/%d/status" % pid) as f:
        for line in f:
            k, _, v = line.partition(":")
            if k in ("VmRSS", "VmHWM"):
                out[k] = int(v.split()[0])
    return out


def clips():
    """Small clips of a SOMA and a G1 example: (skeleton, arrays, payload, descriptors)."""
    out = []
    for skel in ("somaskel30", "g1skel34"):
        name = next(n for n in kxtest.examples() if kxtest.skeleton_of(n) == skel)
        arrays = kxtest.clip(kxtest.load_example(name), FRAMES)
        hdr, payload = kxtest.export_request(arrays, skeleton=skel, output="x", formats=["npz"])
        out.append((skel, arrays, payload, hdr["arrays"]))
    return out


def run_client(d, k, use_tcp, work, results, prefix):
    """One client: REQUESTS requests (every 10th a ping), WINDOW in flight, replies checked
    against the ids sent, in order."""
    got = {"replies": 0, "mismatched": 0, "errors": [], "stems": []}
    results[k] = got
    try:
        c = d.connect_tcp(timeout=120) if use_tcp else d.connect(timeout=120)
    except OSError as e:
        got["errors"].append("connect: %r" % e)
        return
    pending = []
    try:
        for i in range(REQUESTS):
            rid = "%s%d-%d" % (prefix, k, i)
            if i % 10 == 9:
                frame = kxtest.pack_frame({"op": "ping", "id": rid})
                pending.append((rid, None))
            else:
                skel, arrays, payload, descs = work[(k + i) % len(work)]
                stem = "%s/c%02d/r%02d" % (prefix, k, i)
                hdr = {"op": "export", "id": rid, "skeleton": skel, "output": stem,
                       "formats": ["npz"], "arrays": descs}
                frame = kxtest.pack_frame(hdr, payload)
                pending.append((rid, (stem, skel)))
            c.send(frame)
            while len(pending) >= WINDOW or (i == REQUESTS - 1 and pending):
                rid_want, what = pending.pop(0)
                r = c.recv_reply()
                got["replies"] += 1
                if r.get("id") != rid_want:
                    got["mismatched"] += 1
                elif r.get("ok") is not True:
                    got["errors"].append(r)
                elif what is not None:
                    got["stems"].append(what)
    except Exception as e:  # the replies not received count as lost
        got["errors"].append(repr(e))
    finally:
        c.close()


def run_load(d, work, clients, prefix):
    results = {}
    ts = [threading.Thread(target=run_client, args=(d, k, k % 2 == 1, work, results, prefix))
          for k in range(clients)]
    t0 = time.monotonic()
    for t in ts:
        t.start()
    for t in ts:
        t.join(600)
    return results, time.monotonic() - t0


def summarize(results, clients):
    replies = sum(r["replies"] for r in results.values())
    lost = clients * REQUESTS - replies
    mismatched = sum(r["mismatched"] for r in results.values())
    errors = [e for r in results.values() for e in r["errors"]]
    return replies, lost, mismatched, errors


def check_files(d, results):
    """Every exported stem's file is a complete zip (CRCs checked); one file per client is
    loaded with numpy and compared with the expected arrays."""
    work = {skel: arrays for skel, arrays, _, _ in clips()}
    expected = {skel: kxtest.expected_npz(a, skel) for skel, a in work.items()}
    n = 0
    for k, r in sorted(results.items()):
        for j, (stem, skel) in enumerate(r["stems"]):
            path = d.path(stem + ".npz")
            check(os.path.isfile(path), "missing %s", path)
            with zipfile.ZipFile(path) as z:
                bad = z.testzip()
                check(bad is None, "%s: member %s fails its CRC", path, bad)
            if j == 0:
                problems = kxtest.check_npz(path, expected[skel])
                check(not problems, "%s: %s", path, problems)
            n += 1
    return n


@R.test
def test_64_clients_50_requests(d):
    """64 clients x 50 requests (45 exports of a 4-frame SOMA or G1 clip, 5 pings), odd
    clients over TCP, 4 in flight each: 0 lost, 0 mismatched ids, every file valid"""
    work = clips()
    results, elapsed = run_load(d, work, CLIENTS, "load")
    replies, lost, mismatched, errors = summarize(results, CLIENTS)
    log("%d clients x %d requests in %.1f s: %d replies, %d lost, %d mismatched ids, "
        "%d errors" % (CLIENTS, REQUESTS, elapsed, replies, lost, mismatched, len(errors)))
    check(not errors, "errors: %s", errors[:3])
    check_equal((lost, mismatched), (0, 0), "lost and mismatched replies")
    n = check_files(d, results)
    check_equal(n, CLIENTS * (REQUESTS - REQUESTS // 10), "files exported")
    log("%d files present, every zip CRC checks, one per client loaded with numpy and "
        "matched" % n)
    st = d.stats()
    log("stats: requests %d, errors %d, files_written %d, connections %d, inflight_bytes %d"
        % (st["requests"], st["errors"], st["files_written"], st["connections"],
           st["inflight_bytes"]))
    check_equal(st["inflight_bytes"], 0, "in-flight bytes at rest")


@R.test
def test_client_that_never_reads(d):
    """a client with a 4 KiB receive buffer sends pings as fast as it can and never reads:
    the daemon stops reading it (its sends block), the daemon's RSS grows by less than
    48 MiB, and 16 other clients x 50 requests are all served meanwhile"""
    work = clips()
    run_load(d, work, 16, "warm")  # allocator pools settle before the baseline
    base = status_kb(d.proc.pid)
    z = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    z.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    z.connect(d.sock_path)
    z.settimeout(3.0)
    batch = b"".join(kxtest.pack_frame({"op": "ping", "id": "z%06d" % i}) for i in range(1000))
    sent, blocked = 0, False
    limit = 400000  # 8.5 KiB per queued ping reply would be 3 GiB: far past any bound
    while sent < limit:
        try:
            z.sendall(batch)
        except socket.timeout:
            blocked = True
            break
        sent += 1000
    stalled = status_kb(d.proc.pid)
    log("never-reading client: sent about %d pings, then its sends %s" %
        (sent, "blocked (the daemon stopped reading it)" if blocked else "never blocked"))
    check(blocked, "the daemon kept reading a client that never reads (%d pings)", sent)

    results, elapsed = run_load(d, work, 16, "meanwhile")
    replies, lost, mismatched, errors = summarize(results, 16)
    after = status_kb(d.proc.pid)
    log("16 other clients x %d requests meanwhile in %.1f s: %d replies, %d lost, "
        "%d mismatched, %d errors" % (REQUESTS, elapsed, replies, lost, mismatched, len(errors)))
    check(not errors, "errors: %s", errors[:3])
    check_equal((lost, mismatched), (0, 0), "lost and mismatched replies of the others")
    check_files(d, results)
    grow = (stalled["VmRSS"] - base["VmRSS"]) / 1024.0
    log("daemon RSS: %.1f MiB before, %.1f MiB with the client stalled (+%.1f MiB), "
        "%.1f MiB after the others' load; peak %.1f MiB"
        % (base["VmRSS"] / 1024.0, stalled["VmRSS"] / 1024.0, grow, after["VmRSS"] / 1024.0,
           after["VmHWM"] / 1024.0))
    check(grow < 48, "the daemon grew by %.1f MiB for a client that never reads", grow)
    st = d.stats()
    log("stats with the client still connected: connections %d, bytes_in %d, bytes_out %d"
        % (st["connections"], st["bytes_in"], st["bytes_out"]))
    z.close()


if __name__ == "__main__":
    sys.exit(R.run_with_daemon(tcp=True))
