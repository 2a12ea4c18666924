"""The kimodo-export CLI against a live daemon: help, usage errors, ping, stats, push
(paths printed, batches, dtype skipping), daemon errors (exit 2, `error: CODE: MESSAGE`),
local errors (exit 1) and tokens."""
import json
import os
import shutil
import socket
import sys
import tempfile
import threading

import numpy as np

import kxtest
from kxtest import check, check_equal, log, run_cli

R = kxtest.Runner("test_cli")
SOMA1 = "soma-01_single_text_prompt"
SOMA3 = "soma-03_full_body_keyframes"
SOMA5 = "soma-05_root_path"
G1 = "g1-01_single_text_prompt"
TMP = tempfile.mkdtemp(prefix="kx-cli-")


def sock(d):
    return ["--socket", d.sock_path]


def push(d, *args):
    return run_cli(["push"] + sock(d) + list(args))


def expect_daemon_error(r, code):
    check_equal(r.rc, 2, "exit status for a daemon error")
    check(r.err.startswith("error: %s: " % code), "stderr %r does not start with error: %s:",
          r.err, code)
    check_equal(r.out, "", "stdout on error")


def expect_local_error(r, *needles):
    check_equal(r.rc, 1, "exit status for a local error")
    check_equal(r.out, "", "stdout on error")
    check("kimodo-export: " in r.err and "error: " not in r.err,
          "a local error %r not worded as local", r.err)
    for n in needles:
        check(n in r.err, "stderr %r lacks %r", r.err, n)


@R.test
def test_help(d):
    """--help for the program and each command"""
    r = run_cli(["--help"], quiet=True)
    check_equal(r.rc, 0, "--help exit status")
    for w in ("push", "ping", "stats", "convert", "Exit status"):
        check(w in r.out, "--help lacks %r", w)
    log("kimodo-export --help: %d lines" % len(r.out.splitlines()))
    for cmd, words in (("push", ["--skeleton", "--model", "--output", "--formats",
                                 "--overwrite", "--compress", "--token-file", "<f4 <f8 |b1 |u1",
                                 "skipped", "npz,bvh,csv,amass,glb"]),
                       ("ping", ["--socket", "--tcp"]),
                       ("stats", ["--socket", "JSON", "[--prometheus]"]),
                       ("convert", ["--from FORMAT", "--source-fps N", "--jobs N",
                                    "--no-complete", "--to", "all", "absolute"])):
        r = run_cli([cmd, "--help"], quiet=True)
        check_equal(r.rc, 0, "%s --help exit status" % cmd)
        for w in words:
            check(w in r.out, "%s --help lacks %r", cmd, w)
        log("kimodo-export %s --help: %d lines, mentions %s" % (cmd, len(r.out.splitlines()),
                                                                 words))
        r2 = run_cli(["help", cmd], quiet=True)
        check_equal(r2.out, r.out, "`help %s` vs `%s --help`" % (cmd, cmd))
    # the manuals are in the build folder before install (README: man -l build/...)
    for page, words in (("kimodo-export.1", [".SH NAME", "convert", "push"]),
                        ("kimodo-exportd.8", [".SH NAME", "GLB", "FBX"])):
        path = os.path.join(kxtest.BIN, "..", page)
        check(os.path.isfile(path), "%s is not in the build folder", page)
        with open(path) as fh:
            text = fh.read()
        for w in words:
            check(w in text, "%s lacks %r", page, w)


@R.test
def test_usage_errors(d):
    """bad command lines exit 1 without contacting the daemon"""
    f = kxtest.example_path(SOMA1)
    cases = [
        [],
        ["frobnicate"],
        ["push"] + sock(d) + ["--skeleton", "somaskel30", f],              # no --output
        ["push"] + sock(d) + ["--output", "x", f],                          # no skeleton/model
        ["push"] + sock(d) + ["--tcp", "127.0.0.1:1", "--skeleton", "somaskel30", "--output",
                              "x", f],                                      # both connections
        ["push"] + sock(d) + ["--skeleton", "somaskel30", "--output", "x"],  # no file
        ["push"] + sock(d) + ["--skeleton", "somaskel30", "--output", "x", "--fps", "-3", f],
        ["push"] + sock(d) + ["--skeleton", "somaskel30", "--output", "x", "--bogus", f],
        ["ping"] + sock(d) + ["--output", "x"],                             # push-only option
        ["stats"] + sock(d) + ["extra-arg"],
    ]
    before = kxtest.snapshot(d.root)
    for args in cases:
        r = run_cli(args)
        check_equal(r.rc, 1, "exit status of %s" % args)
        check_equal(r.out, "", "stdout of %s" % args)
        check(r.err.strip(), "no message for %s", args)
    check(not kxtest.tree_diff(before, kxtest.snapshot(d.root)), "a usage error wrote files")
    r = run_cli(["ping"] + sock(d) + ["--output", "x"])
    check("'--output'" in r.err, "the message does not name --output: %r", r.err)
    r = run_cli(["push"] + sock(d) + ["--output", "x", "--skeleton", "somaskel30", "--fps"])
    check("'--fps' needs a value" in r.err, "the message does not name --fps: %r", r.err)


@R.test
def test_ping(d):
    """ping over Unix and TCP prints ok VERSION"""
    for args in (sock(d), ["--tcp", "%s:%d" % d.tcp]):
        r = run_cli(["ping"] + args)
        check_equal(r.rc, 0, "ping exit status")
        check_equal(r.out, "ok 0.1.0\n", "ping output")


@R.test
def test_stats(d):
    """stats prints JSON with the counters, and they move with a push"""
    def stats():
        r = run_cli(["stats"] + sock(d), quiet=True)
        check_equal(r.rc, 0, "stats exit status")
        return json.loads(r.out)
    s0 = stats()
    log("stats: %s" % s0)
    for k in ("requests", "errors", "bytes_in", "bytes_out", "files_written", "queue_depth",
              "workers_busy", "uptime_s"):
        check(isinstance(s0.get(k), (int, float)), "stats lacks a numeric %r", k)
    r = push(d, "--skeleton", "somaskel30", "--output", "stats/one", "--formats", "npz",
             kxtest.example_path(SOMA1))
    check_equal(r.rc, 0, "push exit status")
    r = push(d, "--skeleton", "g1skel34", "--output", "stats/bad", kxtest.example_path(SOMA1))
    check_equal(r.rc, 2, "bad push exit status")
    s1 = stats()
    log("after one good and one bad push: %s" % s1)
    check(s1["requests"] >= s0["requests"] + 3, "requests did not count the two pushes and a stats")
    check(s1["errors"] >= s0["errors"] + 1, "errors did not count the bad push")
    check(s1["files_written"] >= s0["files_written"] + 1, "files_written did not move")
    check(s1["bytes_in"] > s0["bytes_in"] + os.path.getsize(kxtest.example_path(SOMA1)) // 2,
          "bytes_in did not count the payload")


@R.test
def test_push_prints_paths(d):
    """push prints the written paths, one per line (single, several formats, batch)"""
    r = push(d, "--skeleton", "somaskel30", "--output", "cli/walk", "--formats", "npz,bvh",
             kxtest.example_path(SOMA1))
    check_equal(r.rc, 0, "exit status")
    check_equal(r.lines(), ["cli/walk.npz", "cli/walk.bvh"], "paths")
    check_equal(r.err, "", "stderr")
    for p in r.lines():
        check(os.path.isfile(d.path(p)), "%s was not written", p)
    problems = kxtest.check_npz(d.path("cli/walk.npz"),
                                kxtest.expected_npz(kxtest.load_example(SOMA1), "somaskel30"))
    check(not problems, "cli/walk.npz: %s", problems)

    r = push(d, "--model", "Kimodo-SOMA-RP-v1", "--output", "cli/two.npz", "--fps", "30",
             "--formats", "npz", kxtest.example_path(SOMA1), kxtest.example_path(SOMA3))
    check_equal(r.rc, 0, "exit status")
    check_equal(r.lines(), ["cli/two/two_00.npz", "cli/two/two_01.npz"], "batch paths")
    for p, name in zip(r.lines(), (SOMA1, SOMA3)):
        problems = kxtest.check_npz(d.path(p), kxtest.expected_npz(kxtest.load_example(name),
                                                                    "somaskel30"))
        check(not problems, "%s: %s", p, problems)

    # --overwrite lets the same push succeed again
    r = push(d, "--skeleton", "somaskel30", "--output", "cli/walk", "--formats", "npz",
             "--overwrite", kxtest.example_path(SOMA3))
    check_equal(r.rc, 0, "exit status with --overwrite")
    problems = kxtest.check_npz(d.path("cli/walk.npz"),
                                kxtest.expected_npz(kxtest.load_example(SOMA3), "somaskel30"))
    check(not problems, "overwritten cli/walk.npz: %s", problems)


@R.test
def test_daemon_errors_exit_2(d):
    """daemon errors print `error: CODE: MESSAGE` and exit 2; nothing is written"""
    before = kxtest.snapshot(d.root)
    r = push(d, "--skeleton", "g1skel34", "--output", "cli/err", kxtest.example_path(SOMA1))
    expect_daemon_error(r, "bad_shape")
    check("rot_mats" in r.err or "posed_joints" in r.err, "message names no field: %r", r.err)
    r = push(d, "--skeleton", "somaskel30", "--output", "cli/err", "--formats", "npz,csv",
             kxtest.example_path(SOMA1))
    expect_daemon_error(r, "unsupported_format")
    r = push(d, "--skeleton", "somaskel30", "--output", "../escape", kxtest.example_path(SOMA1))
    expect_daemon_error(r, "bad_path")
    r = push(d, "--skeleton", "somaskel30", "--output", "cli/err", "--formats", "",
             kxtest.example_path(SOMA1))
    expect_daemon_error(r, "bad_request")
    diff = kxtest.tree_diff(before, kxtest.snapshot(d.root))
    check(not diff, "failed pushes changed the root: %s", diff)

    r = push(d, "--skeleton", "somaskel30", "--output", "cli/exists", "--formats", "npz",
             kxtest.example_path(SOMA1))
    check_equal(r.rc, 0, "first push")
    r = push(d, "--skeleton", "somaskel30", "--output", "cli/exists", "--formats", "npz",
             kxtest.example_path(SOMA1))
    expect_daemon_error(r, "exists")


@R.test
def test_local_errors_exit_1(d):
    """missing socket, unreadable or mismatched files exit 1 with a message"""
    f = kxtest.example_path(SOMA1)
    r = run_cli(["push", "--socket", os.path.join(TMP, "no.sock"), "--skeleton", "somaskel30",
                 "--output", "x", f])
    expect_local_error(r, "kimodo-export: cannot connect to %s: no such file \u2014 is "
                       "kimodo-exportd running?" % os.path.join(TMP, "no.sock"))
    r = run_cli(["ping", "--tcp", "127.0.0.1:%d" % kxtest.free_tcp_port()])
    expect_local_error(r, "kimodo-export: cannot connect to 127.0.0.1:", ": connection refused")

    before = kxtest.snapshot(d.root)
    missing = os.path.join(TMP, "missing.npz")
    r = push(d, "--skeleton", "somaskel30", "--output", "cli/local", missing)
    expect_local_error(r, "missing.npz")
    junk = os.path.join(TMP, "junk.npz")
    with open(junk, "wb") as fh:
        fh.write(b"this is not a zip file at all" * 10)
    r = push(d, "--skeleton", "somaskel30", "--output", "cli/local", junk)
    expect_local_error(r, "junk.npz")
    # different lengths cannot be stacked into one batch
    r = push(d, "--skeleton", "somaskel30", "--output", "cli/local", f, kxtest.example_path(SOMA5))
    expect_local_error(r, "posed_joints")
    # different arrays cannot be stacked either
    fewer = os.path.join(TMP, "fewer.npz")
    a = kxtest.load_example(SOMA1)
    np.savez(fewer, posed_joints=a["posed_joints"], global_rot_mats=a["global_rot_mats"])
    r = push(d, "--skeleton", "somaskel30", "--output", "cli/local", f, fewer)
    expect_local_error(r, "foot_contacts")
    # files push cannot send as they are: the message says what reads them
    bvh = os.path.join(TMP, "walk.bvh")
    with open(bvh, "w") as fh:
        fh.write("HIERARCHY\nROOT Root\n{\n}\n")
    csv = os.path.join(TMP, "walk.csv")
    with open(csv, "w") as fh:
        fh.write(",".join(["0"] * 36) + "\n")
    amass = os.path.join(kxtest.DATA, "amass", "smplx_synth_amass.npz")
    for path, what in ((bvh, "a BVH file"), (csv, "a CSV file"), (amass, "an AMASS NPZ")):
        r = push(d, "--skeleton", "somaskel30", "--output", "cli/local", path)
        expect_local_error(r, "%s: %s" % (path, what), "`push --each` or `convert`")
    diff = kxtest.tree_diff(before, kxtest.snapshot(d.root))
    check(not diff, "local errors changed the root: %s", diff)


@R.test
def test_other_dtypes_skipped(d):
    """arrays of other dtypes are skipped with a warning; f8 extras are passed through"""
    a = kxtest.load_example(G1)
    src = os.path.join(TMP, "mixed.npz")
    T = a["posed_joints"].shape[0]
    np.savez(src, **a, frame_index=np.arange(T, dtype=np.int64), label=np.array("walk"),
             extra_f8=np.linspace(0, 1, T * 2).reshape(T, 2))
    r = push(d, "--skeleton", "g1skel34", "--output", "cli/mixed", "--formats", "npz", src)
    check_equal(r.rc, 0, "exit status")
    check_equal(r.lines(), ["cli/mixed.npz"], "paths")
    for name in ("frame_index", "label"):
        check("warning" in r.err and name in r.err, "no warning naming %s: %r", name, r.err)
    check("extra_f8" not in r.err, "extra_f8 was warned about: %r", r.err)
    inputs = dict(a)
    inputs["extra_f8"] = np.linspace(0, 1, T * 2).reshape(T, 2)
    problems = kxtest.check_npz(d.path("cli/mixed.npz"), kxtest.expected_npz(inputs, "g1skel34"))
    check(not problems, "cli/mixed.npz: %s", problems)

    only_bad = os.path.join(TMP, "only_bad.npz")
    np.savez(only_bad, frame_index=np.arange(T, dtype=np.int64))
    r = push(d, "--skeleton", "g1skel34", "--output", "cli/only_bad", only_bad)
    expect_local_error(r, "only_bad.npz")


@R.test
def test_token(d):
    """a daemon with a token: push without or with a wrong token is unauthorized (exit 2)"""
    with kxtest.Daemon(token="open-sesame") as td:
        f = kxtest.example_path(G1)
        good = os.path.join(TMP, "good.token")
        bad = os.path.join(TMP, "bad.token")
        with open(good, "w") as fh:
            fh.write("open-sesame\n")
        with open(bad, "w") as fh:
            fh.write("open-barley\n")
        args = ["push", "--socket", td.sock_path, "--skeleton", "g1skel34", "--output", "t/g1",
                "--formats", "npz"]
        expect_daemon_error(run_cli(args + [f]), "unauthorized")
        expect_daemon_error(run_cli(args + ["--token-file", bad, f]), "unauthorized")
        check(not kxtest.snapshot(td.root), "an unauthorized push wrote files")
        r = run_cli(args + ["--token-file", good, f])
        check_equal(r.rc, 0, "push with the token")
        check_equal(r.lines(), ["t/g1.npz"], "paths")
        r = run_cli(["push", "--socket", td.sock_path, "--skeleton", "g1skel34", "--output",
                     "t/x", "--token-file", os.path.join(TMP, "no.token"), f])
        expect_local_error(r, "no.token")
        r = run_cli(["ping", "--socket", td.sock_path, "--token-file", good])
        check_equal(r.rc, 0, "ping with a token")



@R.test
def test_token_file_first_line(d):
    """the CLI reads --token-file as the daemon does (first line), and before connecting"""
    tok = os.path.join(TMP, "two-lines.token")
    with open(tok, "w") as fh:
        fh.write("tok\nsecond line\n")
    with kxtest.Daemon(args=["--token-file", tok]) as td:
        f = kxtest.example_path(G1)
        args = ["push", "--socket", td.sock_path, "--skeleton", "g1skel34", "--formats", "npz"]
        r = run_cli(args + ["--output", "t/first", "--token-file", tok, f])
        check_equal(r.rc, 0, "push with the two-line token file the daemon also reads")
        check_equal(r.lines(), ["t/first.npz"], "paths")
        one = os.path.join(TMP, "one-line.token")
        with open(one, "w") as fh:
            fh.write("tok  \r\n")
        r = run_cli(args + ["--output", "t/one", "--token-file", one, f])
        check_equal(r.rc, 0, "push with the first line alone")
        whole = os.path.join(TMP, "whole.token")
        with open(whole, "w") as fh:
            fh.write("second line\ntok\n")
        expect_daemon_error(run_cli(args + ["--output", "t/x", "--token-file", whole, f]),
                            "unauthorized")
    # the token file is read first: its error is reported, not the missing socket
    r = run_cli(["ping", "--socket", os.path.join(TMP, "no.sock"), "--token-file",
                 os.path.join(TMP, "no.token")])
    expect_local_error(r, "no.token")
    check("no.sock" not in r.err, "connected before reading the token file: %r", r.err)
    empty = os.path.join(TMP, "empty-first.token")
    with open(empty, "w") as fh:
        fh.write("\ntok\n")
    r = run_cli(["ping", "--socket", d.sock_path, "--token-file", empty])
    expect_local_error(r, "empty-first.token")


@R.test
def test_too_large_while_writing(d):
    """a daemon that refuses the payload and closes mid-write: `error: too_large`, exit 2"""
    a = kxtest.load_example(G1)
    big = os.path.join(TMP, "big.npz")
    # 16 MiB of payload: far more than the socket buffers, so the CLI is still writing when
    # the daemon answers after the frame prefix and closes
    np.savez(big, **a, padding=np.zeros(4 << 20, dtype=np.float32))
    with kxtest.Daemon(args=["--max-payload", "1K"]) as td:
        for f in (big, kxtest.example_path(G1)):
            r = run_cli(["push", "--socket", td.sock_path, "--skeleton", "g1skel34", "--output",
                         "t/big", f])
            expect_daemon_error(r, "too_large")
            check("payload_len" in r.err, "message does not name payload_len: %r", r.err)
        check(not kxtest.snapshot(td.root), "a refused push wrote files")


class FakeDaemon:
    """A Unix socket that answers each connection's first frame with `answer` (bytes sent
    as they are; b"" closes without a word)."""

    def __init__(self, answer):
        # sun_path holds 108 bytes: a short folder of its own
        self.dir = tempfile.mkdtemp(prefix="kx-fake-", dir="/tmp")
        self.path = os.path.join(self.dir, "fake.sock")
        self.answer = answer
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.bind(self.path)
        self.sock.listen(4)
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        try:
            conn, _ = self.sock.accept()
        except OSError:
            return
        with conn:
            conn.settimeout(30)
            try:
                buf = b""
                while len(buf) < 16:
                    chunk = conn.recv(4096)
                    if not chunk:
                        return
                    buf += chunk
                hlen = int.from_bytes(buf[4:8], "little")
                while len(buf) < 16 + hlen:
                    chunk = conn.recv(4096)
                    if not chunk:
                        return
                    buf += chunk
                conn.sendall(self.answer)
            except OSError:
                pass

    def close(self):
        self.sock.close()
        self.thread.join(30)
        shutil.rmtree(self.dir, ignore_errors=True)


@R.test
def test_ping_stats_exit_status(d):
    """ping/stats exit 2 when the daemon replied ok=false, whatever the code; 1 with no reply"""
    def error_reply(code):
        return kxtest.pack_frame({"ok": False, "error": {"code": code, "message": "m " + code}})
    # io_error and bad_frame are daemon codes too when the daemon sends them
    for cmd in ("ping", "stats"):
        for code in ("io_error", "bad_frame", "busy", "from_a_newer_daemon"):
            fake = FakeDaemon(error_reply(code))
            try:
                r = run_cli([cmd, "--socket", fake.path])
            finally:
                fake.close()
            expect_daemon_error(r, code)
            check(("m " + code) in r.err, "the daemon's message is not shown: %r", r.err)
        # no reply: the connection closes, or the bytes are not KXP1
        for answer, needle in ((b"", "closed"), (b"HTTP/1.1 400 Bad Request\r\n\r\n", "magic")):
            fake = FakeDaemon(answer)
            try:
                r = run_cli([cmd, "--socket", fake.path])
            finally:
                fake.close()
            expect_local_error(r, needle)
    fake = FakeDaemon(kxtest.pack_frame({"ok": True, "version": "9.8.7"}))
    try:
        r = run_cli(["ping", "--socket", fake.path])
    finally:
        fake.close()
    check_equal((r.rc, r.out), (0, "ok 9.8.7\n"), "ping against a fake daemon")

if __name__ == "__main__":
    try:
        rc = R.run_with_daemon(tcp=True)
    finally:
        shutil.rmtree(TMP, ignore_errors=True)
    sys.exit(rc)
