"""Operating the daemon: the request log (text and JSON) after a mixed run, GET /metrics
scraped with prometheus_client's parser before and after known requests (and `stats
--prometheus`), the metrics address rule, refused start-ups (exit 2, nothing created), the
CLIs finding the daemon without --socket, their local messages and exit statuses, and the
replies that say what to do."""
import json
import os
import shutil
import subprocess
import sys
import tempfile
import urllib.error
import urllib.request

import kxtest
from kxtest import check, check_equal, log, run_cli

R = kxtest.Runner("test_ops")
SOMA1 = "soma-01_single_text_prompt"
TOKEN = "s3cret-ops-token"
PY_SRC = os.path.join(kxtest.SOURCE, "client", "python", "src")


def soma_clip(frames=12):
    return kxtest.clip(kxtest.load_example(SOMA1), frames)


def lines_of(text, json_format):
    """The daemon's request lines as dicts."""
    out = []
    for line in text.splitlines():
        if json_format:
            o = json.loads(line)  # every line is one JSON object
            if o.get("msg") == "request":
                out.append(o)
        elif line.startswith("kimodo-exportd: request "):
            out.append(parse_text_fields(line[len("kimodo-exportd: request "):]))
    return out


def parse_text_fields(s):
    """key=value pairs; values in double quotes may hold blanks and \\" escapes."""
    out, i = {}, 0
    while i < len(s):
        while i < len(s) and s[i] == " ":
            i += 1
        k = s.index("=", i)
        key, i = s[i:k], k + 1
        if i < len(s) and s[i] == '"':
            i += 1
            v = []
            while s[i] != '"':
                if s[i] == "\\":
                    i += 1
                v.append(s[i])
                i += 1
            i += 1
            out[key] = "".join(v)
        else:
            e = s.find(" ", i)
            e = len(s) if e < 0 else e
            out[key] = s[i:e]
            i = e
    return out


def mixed_run(d):
    """Requests of every kind; returns what each line must say, in order of sending."""
    a = soma_clip()
    want = []
    with d.connect() as c:
        r = c.export(a, id="good-1", skeleton="somaskel30", output="ops/good",
                     formats=["npz", "bvh"], token=TOKEN)
        check(r.get("ok"), "good export: %s", r)
        want.append(dict(id="good-1", op="export", stem="ops/good", formats="npz,bvh",
                         samples=1, frames=12, result="ok"))
        r = c.export(a, id="exists-1", skeleton="somaskel30", output="ops/good",
                     formats=["npz", "bvh"], token=TOKEN)
        want.append(dict(id="exists-1", stem="ops/good", result="exists",
                         error_has="overwrite"))
        r = c.export(a, id="shape-1", skeleton="g1skel34", output="ops/shape", token=TOKEN)
        want.append(dict(id="shape-1", stem="ops/shape", result="bad_shape",
                         error_has="30 joints fit somaskel30"))
        r = c.export(a, id="fmt-1", skeleton="somaskel30", output="ops/fmt", formats=["obj"],
                     token=TOKEN)
        want.append(dict(id="fmt-1", result="unsupported_format", error_has="npz, bvh"))
        r = c.export(a, id="tok-1", skeleton="somaskel30", output="ops/tok", token="wrong")
        want.append(dict(id="tok-1", result="unauthorized", error_has="wrong token"))
        r = c.export(a, id="tok-2", skeleton="somaskel30", output="ops/tok")
        want.append(dict(id="tok-2", result="unauthorized", error_has="required"))
        c.send(kxtest.pack_frame(b'{"op":"ping", nope}'))
        c.recv_reply()
        want.append(dict(result="bad_json"))
        c.request({"op": "ping", "id": "ping-1"})
        want.append(dict(id="ping-1", op="ping", result="ok"))
        c.request({"op": "stats", "id": "stats-1"})
        want.append(dict(id="stats-1", op="stats", result="ok"))
        c.request({"op": "frobnicate", "id": "op-1"})
        want.append(dict(id="op-1", result="unknown_op"))
    with d.connect_tcp() as c:
        r = c.export(a, id="tcp-1", skeleton="somaskel30", output="ops/tcp", token=TOKEN)
        check(r.get("ok"), "TCP export: %s", r)
        want.append(dict(id="tcp-1", stem="ops/tcp", result="ok", peer_has="tcp:127.0.0.1:"))
    with d.connect() as c:
        c.send(b"GET / HTTP/1.1\r\n\r\n")
        c.recv_reply()
        want.append(dict(result="bad_frame"))
    return want


def check_lines(got, want, json_format):
    # kxtest.Daemon.start's pings (Unix, TCP) come first
    start = [g for g in got[:2] if g.get("op") == "ping" and "id" not in g]
    got = got[len(start):]
    check_equal(len(got), len(want), "request lines (one per request)")
    for g, w in zip(got, want):
        for k in ("conn", "peer", "op", "bytes_in", "bytes_out", "ms", "result"):
            check(k in g, "line %s lacks %s", g, k)
        for k, v in w.items():
            if k == "error_has":
                check(v in g.get("error", ""), "line %s: error lacks %r", g, v)
            elif k == "peer_has":
                check(v in g["peer"], "line %s: peer lacks %r", g, v)
            else:
                gv = g.get(k)
                if isinstance(v, int) and not json_format:
                    gv = int(gv) if gv is not None else None
                check_equal(gv, v, "%s of the line for %s" % (k, w))
        check(w["result"] == "ok" or "error" in g, "an error line without its message: %s", g)
        check(float(g["bytes_out"]) > 0, "bytes_out 0 for an answered request: %s", g)
        if g.get("op") == "export" and w["result"] != "unauthorized" and "stem" in w:
            check(float(g["bytes_in"]) > 16 + 1000, "bytes_in %s too small for an export",
                  g["bytes_in"])
    peers = {g["peer"] for g in got}
    check(any(p.startswith("unix:uid=%d," % os.getuid()) for p in peers),
          "no unix peer with our uid in %s", peers)


def run_log_format(fmt):
    d = kxtest.Daemon(tcp=True, token=TOKEN, args=["--log-format", fmt, "--log-level", "debug"])
    d.start()
    try:
        want = mixed_run(d)
    except BaseException:
        d.kill()
        raise
    d.terminate()
    check_equal(d.wait(), 0, "exit status after SIGTERM")
    d.logf.close()
    text = d.log()
    d.cleanup()
    got = lines_of(text, fmt == "json")
    log("%d request lines (%s), first: %s" % (len(got), fmt, got[:1]))
    check_lines(got, want, fmt == "json")
    opened = [l for l in text.splitlines() if "connection opened" in l]
    closed = [l for l in text.splitlines() if "connection closed" in l]
    # start-up's pings, the two of mixed_run... one open and one close line each
    check(len(opened) >= 3 and len(opened) == len(closed), "debug lines: %d opened, %d closed",
          len(opened), len(closed))
    ready = [l for l in text.splitlines() if "ready" in l]
    check(ready and os.path.realpath(d.root) in ready[0], "start line %r lacks the absolute "
          "root %s", ready[:1], os.path.realpath(d.root))


@R.test
def test_request_log_text():
    """text log: one `request` line per request with peer, id, stem, formats, B x T, bytes, ms,
    result and message"""
    run_log_format("text")


@R.test
def test_request_log_json():
    """JSON log: every line parses with json.loads; one `request` object per request"""
    run_log_format("json")


@R.test
def test_log_level_error():
    """--log-level error: no request lines, no start lines"""
    with kxtest.Daemon(args=["--log-level", "error"]) as d:
        with d.connect() as c:
            c.request({"op": "ping"})
    check_equal(d.log().strip(), "", "log at --log-level error")


# ---- metrics --------------------------------------------------------------------------

def parse_metrics(text):
    from prometheus_client.parser import text_string_to_metric_families
    out = {}
    for fam in text_string_to_metric_families(text):
        for s in fam.samples:
            out[(s.name, tuple(sorted(s.labels.items())))] = s.value
    return out


def scrape(port, token=None):
    req = urllib.request.Request("http://127.0.0.1:%d/metrics" % port)
    if token:
        req.add_header("Authorization", "Bearer " + token)
    with urllib.request.urlopen(req, timeout=10) as r:
        check(r.headers.get("Content-Type", "").startswith("text/plain; version=0.0.4"),
              "content type %r", r.headers.get("Content-Type"))
        return r.read().decode()


def metric(m, name, **labels):
    return m.get((name, tuple(sorted(labels.items()))), 0.0)


def metrics_port(d):
    for line in d.log().splitlines():
        if "metrics on http://127.0.0.1:" in line:
            return int(line.rsplit(":", 1)[1].split("/")[0])
    raise AssertionError("no metrics line in the log:\n" + d.log())


@R.test
def test_metrics_counters_move():
    """/metrics before and after a known set of requests: each counter moves by its amount"""
    try:
        import prometheus_client  # noqa: F401
    except ImportError:
        kxtest.skip("python3-prometheus-client is not installed (scripts/setup.sh installs it)")
    with kxtest.Daemon(args=["--metrics", "127.0.0.1:0"]) as d:
        port = metrics_port(d)
        m0 = parse_metrics(scrape(port))
        a = soma_clip()
        with d.connect() as c:
            for i in range(3):
                r = c.export(a, skeleton="somaskel30", output="m/ok%d" % i, formats=["npz", "bvh"])
                check(r.get("ok"), "export: %s", r)
            c.export(a, skeleton="somaskel30", output="m/ok0", formats=["npz", "bvh"])
            c.export(a, skeleton="g1skel34", output="m/shape")
            c.request({"op": "ping"})
            c.request({"op": "ping"})
            text = c.request({"op": "stats", "prometheus": True}).get("prometheus")
        m1 = parse_metrics(scrape(port))
        st = d.stats()
    moved = [
        (("kimodo_exportd_requests_total", dict(op="export", result="ok")), 3),
        (("kimodo_exportd_requests_total", dict(op="export", result="exists")), 1),
        (("kimodo_exportd_requests_total", dict(op="export", result="bad_shape")), 1),
        (("kimodo_exportd_requests_total", dict(op="ping", result="ok")), 2),
        (("kimodo_exportd_requests_total", dict(op="stats", result="ok")), 1),
        (("kimodo_exportd_export_formats_total", dict(format="npz", result="ok")), 3),
        (("kimodo_exportd_export_formats_total", dict(format="bvh", result="ok")), 3),
        (("kimodo_exportd_export_formats_total", dict(format="npz", result="exists")), 1),
        (("kimodo_exportd_export_formats_total", dict(format="csv", result="ok")), 0),
        (("kimodo_exportd_files_written_total", dict()), 6),
        (("kimodo_exportd_request_duration_seconds_count", dict(op="export")), 5),
        (("kimodo_exportd_request_duration_seconds_count", dict(op="ping")), 2),
        (("kimodo_exportd_request_duration_seconds_bucket", dict(op="export", le="+Inf")), 5),
        (("kimodo_exportd_connections_opened_total", dict()), 1),
    ]
    for (name, labels), n in moved:
        delta = metric(m1, name, **labels) - metric(m0, name, **labels)
        check_equal(delta, n, "%s%s moved by" % (name, labels))
    # bytes: what the socket carried between the scrapes is at least the payloads sent
    check(metric(m1, "kimodo_exportd_received_bytes_total")
          - metric(m0, "kimodo_exportd_received_bytes_total") > 5 * a["posed_joints"].nbytes,
          "received bytes did not move by the payloads")
    check(metric(m1, "kimodo_exportd_sent_bytes_total") > metric(m0, "kimodo_exportd_sent_bytes_total"),
          "sent bytes did not move")
    check_equal(metric(m1, "kimodo_exportd_inflight_requests"), 0, "in-flight requests idle")
    check_equal(metric(m1, "kimodo_exportd_inflight_limit_bytes"), float(2 << 30),
                "inflight limit")
    check_equal(metric(m1, "kimodo_exportd_build_info", version="0.1.0"), 1, "build_info")
    check_equal(metric(m1, "kimodo_exportd_files_written_total"), st["files_written"],
                "files written as stats says")
    # the heap figures: glibc's mallinfo2 in the shipped build; ASan's allocator reports 0
    with open(kxtest.DAEMON, "rb") as f:
        asan = b"__asan_init" in f.read()
    for key, fam in (("heap_in_use_bytes", "kimodo_exportd_heap_in_use_bytes"),
                     ("heap_free_bytes", "kimodo_exportd_heap_free_bytes")):
        check(key in st, "stats lacks %s: %s" % (key, st))
        if asan:
            check_equal(st[key], 0, "%s under ASan" % key)
        else:
            check(st[key] > 0 and metric(m1, fam) > 0, "%s: stats %s, metrics %s"
                  % (key, st[key], metric(m1, fam)))
    # the stats reply's text is the same exposition, taken before the second scrape
    ms = parse_metrics(text)
    check_equal(metric(ms, "kimodo_exportd_requests_total", op="ping", result="ok"),
                metric(m0, "kimodo_exportd_requests_total", op="ping", result="ok") + 2,
                "pings counted in the stats reply's text")


@R.test
def test_metrics_token_and_cli():
    """with a token /metrics needs it (401 without); `kimodo-export stats --prometheus` and
    the Python CLI print text the parser reads"""
    try:
        import prometheus_client  # noqa: F401
    except ImportError:
        kxtest.skip("python3-prometheus-client is not installed (scripts/setup.sh installs it)")
    with kxtest.Daemon(token=TOKEN, args=["--metrics", "127.0.0.1:0"]) as d:
        port = metrics_port(d)
        try:
            scrape(port)
            raise AssertionError("scrape without the token was answered")
        except urllib.error.HTTPError as e:
            check_equal(e.code, 401, "status without the token")
        m = parse_metrics(scrape(port, TOKEN))
        check("kimodo_exportd_build_info" in {k[0] for k in m}, "no build_info")
        try:
            urllib.request.urlopen("http://127.0.0.1:%d/nope" % port, timeout=10)
            raise AssertionError("/nope was answered")
        except urllib.error.HTTPError as e:
            check_equal(e.code, 404, "status of /nope")
        r = run_cli(["stats", "--socket", d.sock_path, "--prometheus"], quiet=True)
        check_equal(r.rc, 0, "stats --prometheus exit status")
        mc = parse_metrics(r.out)
        check(metric(mc, "kimodo_exportd_requests_total", op="stats", result="ok") >= 0
              and ("kimodo_exportd_workers_busy", ()) in mc, "C CLI text lacks families")
        p = run_py(["stats", "--socket", d.sock_path, "--prometheus"])
        check_equal(p.returncode, 0, "python stats --prometheus exit status: %s" % p.stderr)
        check(("kimodo_exportd_queue_depth", ()) in parse_metrics(p.stdout),
              "Python CLI text lacks families")
        r = run_cli(["ping", "--socket", d.sock_path, "--prometheus"])
        check_equal(r.rc, 1, "--prometheus outside stats")


# ---- start-up -------------------------------------------------------------------------

def refused_start(args, needle):
    tmp = tempfile.mkdtemp(prefix="kx-ops-")
    root, sock = os.path.join(tmp, "root"), os.path.join(tmp, "kx.sock")
    try:
        p = subprocess.run([kxtest.DAEMON, "--root", root, "--unix", sock] + args,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=60)
        out = p.stdout.decode()
        log("%s -> exit %d: %s" % (" ".join(args), p.returncode, out.strip()[:200]))
        check_equal(p.returncode, 2, "exit status of a refused configuration %s" % args)
        check(needle in out, "message %r lacks %r", out, needle)
        check_equal(sorted(os.listdir(tmp)), [], "what a refused start created")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@R.test
def test_refused_start_creates_nothing():
    """--tcp or --metrics on 0.0.0.0 without a token exit 2 and create neither root nor
    socket"""
    refused_start(["--tcp", "0.0.0.0:%d" % kxtest.free_tcp_port()], "--insecure-tcp")
    refused_start(["--metrics", "0.0.0.0:%d" % kxtest.free_tcp_port()], "--insecure-metrics")
    refused_start(["--metrics", "nonsense"], "--metrics nonsense")
    refused_start(["--log-level", "loud"], "log-level")


# ---- the CLIs -------------------------------------------------------------------------

def run_py(args, cwd=None, env=None):
    e = dict(os.environ, PYTHONPATH=PY_SRC)
    e.update(env or {})
    return subprocess.run(["/usr/bin/python3", "-m", "kimodo_export"] + args, cwd=cwd, env=e,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          timeout=120)


def run_c(args, cwd=None, env=None):
    e = dict(os.environ)
    e.pop("KIMODO_EXPORTD_SOCKET", None)
    e.update(env or {})
    return subprocess.run([kxtest.CLI] + args, cwd=cwd, env=e, stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True, timeout=120)


def both(args, cwd=None, env=None):
    c, p = run_c(args, cwd, env), run_py(args, cwd, env)
    log("$ %s -> C %d %r / Python %d %r" % (" ".join(args), c.returncode, c.stderr.strip()[:160],
                                             p.returncode, p.stderr.strip()[:160]))
    return c, p


@R.test
def test_cli_finds_the_daemon():
    """no --socket: ./kimodo-exportd.sock next to the daemon, then $KIMODO_EXPORTD_SOCKET"""
    tmp = tempfile.mkdtemp(prefix="kx-ops-cwd-")
    proc = subprocess.Popen([kxtest.DAEMON, "--root", "out", "--unix", "./kimodo-exportd.sock"],
                            cwd=tmp, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        kxtest.wait_for(lambda: os.path.exists(os.path.join(tmp, "kimodo-exportd.sock")),
                        "the daemon's socket")
        for c in both(["ping"], cwd=tmp):
            check_equal((c.returncode, c.stdout), (0, "ok 0.1.0\n"), "ping without --socket")
        elsewhere = tempfile.mkdtemp(prefix="kx-ops-else-")
        env = {"KIMODO_EXPORTD_SOCKET": os.path.join(tmp, "kimodo-exportd.sock")}
        for c in both(["ping"], cwd=elsewhere, env=env):
            check_equal((c.returncode, c.stdout), (0, "ok 0.1.0\n"),
                        "ping with $KIMODO_EXPORTD_SOCKET")
        f = kxtest.example_path(SOMA1)
        c, p = both(["push", "--skeleton", "somaskel30", "-o", "walk", "--formats", "npz", f],
                    cwd=elsewhere, env=env)
        check_equal(c.returncode, 0, "push with $KIMODO_EXPORTD_SOCKET: %s" % c.stderr)
        check_equal(c.stdout, "walk.npz\n", "paths printed")
        check(os.path.isfile(os.path.join(tmp, "out", "walk.npz")), "walk.npz not written")
        # the second push (Python) found it there
        check_equal(p.returncode, 2, "the second push of the same stem")
        c, p = both(["push", "--skeleton", "somaskel30", "-o", "walk", "--formats", "npz", f],
                    cwd=elsewhere, env=env)
        for r, prog in ((c, "kimodo-export"), (p, "python3 -m kimodo_export")):
            check_equal(r.returncode, 2, "exists exit status")
            check(r.stderr.startswith("error: exists: output: 'walk.npz' already exists; send "
                                      "overwrite: true to replace it\n"), "exists: %r", r.stderr)
            check("%s: add --overwrite to replace the existing files" % prog in r.stderr,
                  "no --overwrite hint: %r", r.stderr)
        c, p = both(["push", "--skeleton", "g1skel34", "-o", "g1", f], cwd=elsewhere, env=env)
        for r in (c, p):
            check_equal(r.returncode, 2, "bad_shape exit status")
            check_equal(r.stderr, "error: bad_shape: posed_joints: expected [T,34,3], got "
                        "[150,30,3]; 30 joints fit somaskel30\n", "bad_shape message")
        for fmts, want in (("obj", "formats: 'obj' is not a known format (somaskel30 supports "
                                   "npz, bvh, glb, fbx)"),
                           ("NPZ", "formats: 'NPZ' is not a known format; names are lower "
                                   "case: 'npz'? (somaskel30 supports npz, bvh, glb, fbx)")):
            c, p = both(["push", "--skeleton", "somaskel30", "-o", "x", "--formats", fmts, f],
                        cwd=elsewhere, env=env)
            for r in (c, p):
                check_equal((r.returncode, r.stderr), (2, "error: unsupported_format: %s\n" % want),
                            "unsupported_format %s" % fmts)
        shutil.rmtree(elsewhere, ignore_errors=True)
    finally:
        proc.terminate()
        proc.wait(60)
        shutil.rmtree(tmp, ignore_errors=True)


@R.test
def test_cli_local_failures():
    """local failures read as local (no protocol code) and exit 1 in both CLIs; usage exits 1;
    the daemon's errors exit 2"""
    tmp = tempfile.mkdtemp(prefix="kx-ops-loc-")
    try:
        bad = os.path.join(tmp, "x.bvh")
        with open(bad, "wb") as fh:
            fh.write(b"HIERARCHY\n")
        notsock = os.path.join(tmp, "plain")
        open(notsock, "w").close()
        port = kxtest.free_tcp_port()
        cases = [
            (["ping", "--socket", "./x.sock"], 1,
             "cannot connect to ./x.sock: no such file \u2014 is kimodo-exportd running?"),
            (["ping"], 1, "cannot connect to /run/kimodo-exportd/kimodo-exportd.sock: no such "
                          "file \u2014 is kimodo-exportd running?"),
            (["stats", "--socket", notsock], 1, "cannot connect to %s: not a socket" % notsock),
            (["ping", "--tcp", "127.0.0.1:%d" % port], 1,
             "cannot connect to 127.0.0.1:%d: connection refused \u2014 is kimodo-exportd "
             "running?" % port),
            (["push", "--skeleton", "somaskel30", "-o", "x", bad], 1, "%s: " % bad),
            (["push", "--skeleton", "somaskel30", "-o", "x", "--token-file",
              os.path.join(tmp, "no-token"), kxtest.example_path(SOMA1)], 1, "no-token"),
            (["ping", "--socket", "a", "--tcp", "127.0.0.1:1"], 1, "give only one of"),
        ]
        if os.path.exists("/run/kimodo-exportd/kimodo-exportd.sock"):
            cases.pop(1)  # a real daemon is installed here: that default would work
        for args, rc, needle in cases:
            c, p = both(args, cwd=tmp)
            for r, prog in ((c, "kimodo-export"), (p, "python3 -m kimodo_export")):
                check_equal(r.returncode, rc, "exit status of %s (%s)" % (args, prog))
                check_equal(r.stdout, "", "stdout of %s" % args)
                check(r.stderr.startswith(prog + ":") or r.stderr.startswith(prog + " "),
                      "%s: %r does not start with %s", args, r.stderr, prog)
                check("error: " not in r.stderr and "io_error" not in r.stderr
                      and "bad_request" not in r.stderr, "a protocol code in %r", r.stderr)
                check(needle in r.stderr, "%s: %r lacks %r", args, r.stderr, needle)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@R.test
def test_man_page_and_help():
    """kimodo-export(1) is built from the CLI's texts; the daemon's --help points to it"""
    build = os.path.dirname(kxtest.BIN)
    page = os.path.join(build, "kimodo-export.1")
    check(os.path.isfile(page), "%s not built", page)
    with open(page) as f:
        text = f.read()
    for w in (".TH KIMODO-EXPORT 1", "KIMODO_EXPORTD_SOCKET", "EXIT STATUS", "prometheus"):
        check(w in text, "the man page lacks %r", w)
    groff = shutil.which("groff")
    if groff is None:
        kxtest.skip("groff is not installed (scripts/setup.sh installs groff-base)")
    p = subprocess.run([groff, "-man", "-Tutf8", "-ww", "-z", page], stderr=subprocess.PIPE,
                       text=True)
    check_equal((p.returncode, p.stderr), (0, ""), "groff -ww on kimodo-export.1")
    h = subprocess.run([kxtest.DAEMON, "--help"], stdout=subprocess.PIPE, text=True)
    for w in ("--metrics", "--log-level", "--log-format", "--insecure-metrics"):
        check(w in h.stdout, "daemon --help lacks %s", w)


if __name__ == "__main__":
    sys.exit(R.run())
