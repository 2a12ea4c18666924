"""Memory stays within what the daemon states (PROTOCOL.md 2, `--help` MEMORY): every
export reserves its whole working set of --max-inflight from its header, so two maximal
exports on 2 workers peak under --max-inflight + the fixed overhead (VmHWM from /proc) and a
third waits for the budget instead of growing memory; an export that could never fit is
too_large at its header. And the CLI's readers share one cap on inflated bytes: NPZ bombs
are refused from their zip directory in well under a second with a small RSS."""
import os
import re
import struct
import subprocess
import sys
import threading
import time
import zipfile
import zlib

import numpy as np

import kxtest
from kxtest import check, check_equal, log, wait_for

R = kxtest.Runner("test_memory_bounds")
MIB = 1 << 20
T_BIG = 40000  # somaskel30 global_rot_mats only: ~43 MB payload, ~350 MB working set


def fixed_overhead_mib():
    """The overhead the daemon states in --help."""
    out = subprocess.run([kxtest.DAEMON, "--help"], capture_output=True, text=True).stdout
    m = re.search(r"max-inflight \+ (\d+) MiB", out)
    check(m, "--help states no bound")
    return int(m.group(1))


def big_export(stem):
    name = next(n for n in kxtest.examples() if kxtest.skeleton_of(n) == "somaskel30")
    g = kxtest.load_example(name)["global_rot_mats"]
    reps = T_BIG // len(g) + 1
    g = np.ascontiguousarray(np.concatenate([g] * reps)[:T_BIG])
    return kxtest.export_request({"global_rot_mats": g}, output=stem, skeleton="somaskel30",
                                 formats=["npz", "bvh"])


@R.test
def test_two_maximal_exports_and_a_third_waits():
    """--workers 2, --max-inflight 2.5 accounts: two exports run, the third waits for the
    budget; VmHWM stays under --max-inflight + the stated overhead; all three are written"""
    hdr, payload = big_export("big/0")
    account = kxtest.account_of(hdr, payload)
    limit = account * 5 // 2
    overhead = fixed_overhead_mib()
    log("payload %.1f MiB, account %.1f MiB (%.1fx), --max-inflight %.1f MiB, bound %.1f MiB"
        % (len(payload) / MIB, account / MIB, account / len(payload), limit / MIB,
           limit / MIB + overhead))
    check(account > 5 * len(payload), "the account (%d) does not cover the 77-joint arrays"
          % account)
    d = kxtest.Daemon(args=["--workers", "2", "--max-inflight", str(limit)])
    d.start()
    try:
        results, waited = {}, []

        def run(i):
            h, p = big_export("big/%d" % i)
            with d.connect(timeout=600) as c:
                results[i] = c.request(h, p)

        threads = [threading.Thread(target=run, args=(i,)) for i in range(3)]
        for t in threads:
            t.start()
        peak_waiting = 0
        while any(t.is_alive() for t in threads):
            st = d.stats()
            peak_waiting = max(peak_waiting, st.get("inflight_waiting", 0))
            check(st.get("inflight_bytes", 0) <= limit, "budget over its limit: %r" % st)
            time.sleep(0.05)
        for t in threads:
            t.join()
        hwm = kxtest.status_kb(d.proc.pid)["VmHWM"] * 1024
        log("VmHWM %.1f MiB against the bound %.1f MiB; %d export(s) waited at once"
            % (hwm / MIB, limit / MIB + overhead, peak_waiting))
        for i in range(3):
            check(results.get(i, {}).get("ok"), "export %d: %r" % (i, results.get(i)))
            with np.load(d.path("big/%d.npz" % i)) as z:
                check_equal(z["posed_joints"].shape, (T_BIG, 77, 3), "posed_joints shape")
        check(peak_waiting >= 1, "the third export never waited for the budget")
        check(hwm <= limit + overhead * MIB, "VmHWM %d over the bound %d" % (
            hwm, limit + overhead * MIB))
        d.stop()
    except BaseException:
        d.kill()
        raise
    d2 = kxtest.Daemon(args=["--max-inflight", str(account - 1)])
    with d2:
        with d2.connect() as c:
            r = c.request(hdr, payload)
        code, msg = kxtest.reply_error(r)
        log("with --max-inflight %d: %s: %s" % (account - 1, code, msg))
        check_equal(code, "too_large", "an export over the whole budget")
        check("--max-inflight" in msg, "message %r does not name --max-inflight" % msg)


def zero_member(usize):
    """(deflated bytes, crc32) of an npy member of usize bytes: a float32 vector of zeros."""
    n = (usize - 128) // 4
    header = "{'descr': '<f4', 'fortran_order': False, 'shape': (%d,), }" % n
    header = header.ljust(128 - 10 - 1) + "\n"
    head = b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode()
    comp = zlib.compressobj(1, zlib.DEFLATED, -15)
    parts, crc = [comp.compress(head)], zlib.crc32(head)
    zeros, left = bytes(16 << 20), n * 4
    while left:
        chunk = zeros[:min(left, len(zeros))]
        parts.append(comp.compress(chunk))
        crc = zlib.crc32(chunk, crc)
        left -= len(chunk)
    parts.append(comp.flush())
    return b"".join(parts), crc


def zero_bomb(path, members, usize, member=None):
    """A zip64 npz of `members` deflated members of usize zero bytes each, written by hand
    so one deflated member serves them all (numpy's np.load reads it)."""
    data, crc = member or zero_member(usize)
    local, central = [], []
    off = 0
    for i in range(members):
        name = b"m%d.npy" % i
        extra = struct.pack("<HHQQ", 1, 16, usize, len(data))
        lh = struct.pack("<4sHHHHHIIIHH", b"PK\x03\x04", 45, 0, 8, 0, 0, crc, 0xFFFFFFFF,
                         0xFFFFFFFF, len(name), len(extra)) + name + extra
        cextra = struct.pack("<HHQQQ", 1, 24, usize, len(data), off)
        central.append(struct.pack("<4sHHHHHHIIIHHHHHII", b"PK\x01\x02", 45, 45, 0, 8, 0, 0,
                                   crc, 0xFFFFFFFF, 0xFFFFFFFF, len(name), len(cextra), 0, 0,
                                   0, 0, 0xFFFFFFFF) + name + cextra)
        local.append(lh + data)
        off += len(lh) + len(data)
    cd = b"".join(central)
    z64 = struct.pack("<4sQHHIIQQQQ", b"PK\x06\x06", 44, 45, 45, 0, 0, members, members,
                      len(cd), off)
    loc = struct.pack("<4sIQI", b"PK\x06\x07", 0, off + len(cd), 1)
    eocd = struct.pack("<4sHHHHIIH", b"PK\x05\x06", 0, 0, 0xFFFF, 0xFFFF, 0xFFFFFFFF,
                       0xFFFFFFFF, 0)
    with open(path, "wb") as f:
        for part in local:
            f.write(part)
        f.write(cd + z64 + loc + eocd)


@R.test
def test_npz_bombs_are_refused_from_the_directory():
    """four 1 GiB zero members in one file, and two files of one 2 GiB member: push refuses
    each refused naming --max-input in under a second, RSS under 64 MB, without
    connecting (the daemon is never asked)"""
    tmp = kxtest.tempfile.mkdtemp(prefix="kx-bomb-")
    try:
        four = os.path.join(tmp, "four.npz")
        zero_bomb(four, 4, 1 << 30)
        with zipfile.ZipFile(four) as z:  # a well-formed zip64 archive
            check_equal([i.file_size for i in z.infolist()], [1 << 30] * 4, "member sizes")
        twos = [os.path.join(tmp, "two%d.npz" % i) for i in range(2)]
        two = zero_member(2 << 30)
        for t in twos:
            zero_bomb(t, 1, 2 << 30, two)
        sock = os.path.join(tmp, "nobody.sock")  # never reached: refused before connecting
        for files in ([four], twos):
            argv = ["push", "--socket", sock, "--skeleton", "somaskel30", "--output", "b"] + files
            p, secs, rss_mib = timed_cli(tmp, argv)
            err = p.stderr
            log("%s (%.1f MB on disk): exit %d in %.3f s, max RSS %.1f MiB: %s" % (
                " ".join(os.path.basename(f) for f in files),
                sum(os.path.getsize(f) for f in files) / 1e6, p.returncode, secs, rss_mib,
                err.strip()))
            check_equal(p.returncode, 1, "exit status (a local refusal)")
            # a local refusal reads as local (no protocol code) and names the cap
            check(err.startswith("kimodo-export: ") and "--max-input" in err
                  and "input limit" in err, "message %r" % err)
            check(secs < 1.0, "took %.2f s" % secs)
            check(rss_mib < 64, "max RSS %.1f MiB" % rss_mib)
        # a cap the files fit is no refusal at the reader (the socket is missing: exit 1,
        # but not too_large)
        p = subprocess.run([os.path.join(kxtest.BIN, "kimodo-export"), "push", "--socket", sock,
                            "--skeleton", "somaskel30", "--output", "b", "--max-input", "1K",
                            kxtest.example_path(kxtest.examples()[0])],
                           capture_output=True, text=True)
        check(p.stderr.startswith("kimodo-export: ") and "--max-input 1024" in p.stderr,
              "a real clip over --max-input 1K: %r" % p.stderr)
    finally:
        kxtest.shutil.rmtree(tmp, ignore_errors=True)


@R.test
def test_convert_and_push_each_share_the_cap():
    """convert and push --each read through the importers with the same one cap: the bomb
    files are refused each in under a second at RSS under 64 MB, naming the input limit,
    and nothing is written"""
    tmp = kxtest.tempfile.mkdtemp(prefix="kx-bomb-")
    try:
        four = os.path.join(tmp, "four.npz")
        zero_bomb(four, 4, 1 << 30)
        two = zero_member(2 << 30)
        twos = [os.path.join(tmp, "two%d.npz" % i) for i in range(2)]
        for t in twos:
            zero_bomb(t, 1, 2 << 30, two)
        out = os.path.join(tmp, "out")
        d = kxtest.Daemon()
        d.start()
        try:
            cases = (["convert", "-o", out, "--keep-going", "--jobs", "1", four],
                     ["convert", "-o", out, "--keep-going", "--jobs", "1"] + twos,
                     ["push", "--socket", d.sock_path, "--each", "--keep-going", four],
                     ["push", "--socket", d.sock_path, "--each", "--keep-going"] + twos)
            run_bomb_cases(tmp, cases)
            check(not any(files for _, _, files in os.walk(d.root)), "push --each wrote something")
        finally:
            d.stop()
        check(not os.path.exists(out) or not any(files for _, _, files in os.walk(out)),
              "convert wrote something")
    finally:
        kxtest.shutil.rmtree(tmp, ignore_errors=True)


def timed_cli(tmp, argv):
    """Runs kimodo-export under GNU time, which forks the CLI itself, so the peak is the CLI's
    own (a child of this Python process would start from Python's high-water mark)."""
    stats = os.path.join(tmp, "time.txt")
    t0 = time.monotonic()
    p = subprocess.run(["/usr/bin/time", "-o", stats, "-f", "%M %e",
                        os.path.join(kxtest.BIN, "kimodo-export")] + argv,
                       capture_output=True, text=True, timeout=120)
    secs = time.monotonic() - t0
    with open(stats) as f:
        rss_mib = int(f.read().split()[-2]) / 1024
    return p, secs, rss_mib


def run_bomb_cases(tmp, cases):
    for argv in cases:
        p, secs, rss_mib = timed_cli(tmp, argv)
        log("%s: exit %d in %.2f s, max RSS %.1f MiB: %s" % (
            " ".join(argv[:3]), p.returncode, secs, rss_mib, p.stderr.strip()[-160:]))
        check(p.returncode != 0, "%s accepted a bomb" % argv[0])
        check("input limit" in p.stderr, "message %r" % p.stderr)
        check(secs < 1.0, "took %.2f s" % secs)
        check(rss_mib < 64, "max RSS %.1f MiB" % rss_mib)


if __name__ == "__main__":
    sys.exit(R.run())
