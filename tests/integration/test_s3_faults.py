"""The S3 store under races and faults, against a real Ceph RADOS Gateway (tests/s3):
- two overwriting exports to one stem at once (npz, bvh, glb; 100 and 140 frames, 2
  workers), 100 rounds: the objects are always one request's set (frames per object);
- the gateway hung (SIGSTOP): every request fails with io_error naming S3 within the S3
  timeout (a request that never returns fails the test; the CLI with its default --timeout
  gets that answer), the daemon still answers ping and takes the next request; after
  SIGCONT no torn object, and after a restart no upload left;
- nested prefixes: a daemon inside, or around, another's prefix is refused at start naming
  the other root, and nothing of the other's is deleted or aborted;
- a failed rollback (the second completion and every DELETE fail, injected by a proxy
  between the daemon or convert and the gateway) names the object it left, in the reply
  and in convert's output."""
import http.client
import http.server
import io
import json
import os
import signal
import struct
import sys
import threading
import time

import numpy as np

import kxtest as kt

sys.path.insert(0, os.path.join(kt.SOURCE, "tests", "s3"))
import s3client  # noqa: E402

R = kt.Runner("test_s3_faults")
CLIP = "soma-05_root_path"  # 300 frames of somaskel30: npz, bvh and glb
FORMATS = ["npz", "bvh", "glb"]


class S3Daemon(kt.Daemon):
    """kimodo-exportd writing to s3://BUCKET/PREFIX through endpoint (the gateway's)."""

    def __init__(self, gw, prefix, endpoint=None, args=()):
        super().__init__(args=args)
        self.gw, self.prefix = gw, prefix
        self.endpoint = endpoint or gw.endpoint
        self.cred = gw.credentials_file(os.path.join(self.tmp, "credentials"))

    def argv(self):
        a = super().argv()
        a[a.index("--root") + 1] = "s3://%s/%s" % (self.gw.bucket, self.prefix)
        return a + ["--s3-endpoint", self.endpoint, "--s3-region", self.gw.env["S3_REGION"],
                    "--s3-credentials-file", self.cred]

    def keys(self):
        return sorted(self.gw.client.list_keys(self.gw.bucket, self.prefix))


def setup():
    env = {k: v for k, v in os.environ.items() if not k.startswith("AWS_")}
    os.environ.clear()
    os.environ.update(env)  # the daemons read the credentials file, nothing else
    return s3client.Gateway()


def export(d, arrays, output, formats=FORMATS, timeout=90.0, **fields):
    """The reply; a request with no reply within `timeout` fails the test (kt.Closed or
    socket.timeout propagate)."""
    with d.connect(timeout=timeout) as c:
        return c.export(arrays, skeleton="somaskel30", output=output, formats=formats, **fields)


def frames_of(key, data):
    """The frame count an object says it holds, parsing it whole (a torn object fails)."""
    if key.endswith(".npz"):
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            shapes = {k: z[k].shape for k in z.files}
        return shapes["posed_joints"][0] if "posed_joints" in shapes else \
            max(s[0] for s in shapes.values() if s)
    if key.endswith(".bvh"):
        text = data.decode()
        n = int(text.split("Frames:")[1].split()[0])
        lines = text.split("Frame Time:")[1].strip().splitlines()[1:]
        kt.check_equal(len(lines), n, key + ": motion lines for Frames:")
        return n
    if key.endswith(".glb"):
        magic, _, length = struct.unpack_from("<III", data, 0)
        kt.check((magic, length) == (0x46546C67, len(data)), "%s: not a whole GLB", key)
        jlen = struct.unpack_from("<I", data, 12)[0]
        doc = json.loads(data[20:20 + jlen].decode())
        sampler = doc["animations"][0]["samplers"][0]
        return doc["accessors"][sampler["input"]]["count"]
    raise AssertionError("%s: an unexpected key" % key)


@R.test
def test_overwrite_race_one_set(gw):
    """two overwriting exports to one stem at once, 100 rounds: one request's set each time.
    Each object's frames come from its size, which the first round ties to the frames its
    bytes hold (parsed) for either request; every tenth round parses every object again."""
    d = S3Daemon(gw, "race/", args=["--workers", "2"]).start()
    full = kt.load_example(CLIP)
    clips = {100: kt.clip(full, 100), 140: kt.clip(full, 140)}
    frames_by_size = {}
    for t, arrays in clips.items():  # sizes differ between the two lengths, per format
        r = export(d, arrays, "ref%d" % t)
        kt.check(r.get("ok"), "reference %d: %r", t, r)
        for k, size in gw.client.list_sizes(gw.bucket, "race/ref%d." % t):
            kt.check_equal(frames_of(k, gw.client.get(gw.bucket, k)), t, k + " frames")
            frames_by_size[(k.rsplit(".", 1)[1], size)] = t
    kt.check_equal(len(frames_by_size), 6, "distinct (format, size) pairs")
    mixed, counts = [], {100: 0, 140: 0}
    try:
        for rnd in range(100):
            replies = {}

            def push(t):
                replies[t] = export(d, clips[t], "m", overwrite=True)
            ts = [threading.Thread(target=push, args=(t,)) for t in (100, 140)]
            for t in ts:
                t.start()
            for t in ts:
                t.join()
            for t, r in replies.items():
                kt.check(r.get("ok"), "round %d, %d frames: %r", rnd, t, r)
            objs = gw.client.list_sizes(gw.bucket, "race/m.")
            kt.check_equal(len(objs), 3, "objects in round %d" % rnd)
            got = [frames_by_size.get((k.rsplit(".", 1)[1], n)) for k, n in objs]
            if rnd % 10 == 0 or None in got:
                got = [frames_of(k, gw.client.get(gw.bucket, k)) for k, _ in objs]
            if len(set(got)) != 1:
                mixed.append((rnd, got))
            else:
                counts[got[0]] += 1
        kt.log("100 rounds: the 100-frame set won %d, the 140-frame set %d, mixed %d"
               % (counts[100], counts[140], len(mixed)))
        kt.check(not mixed, "mixed sets (round, frames per object): %s", mixed[:5])
    finally:
        d.stop()


@R.test
def test_gateway_hung(gw):
    """the gateway SIGSTOPped: io_error naming S3 for every request, ping answered, workers
    free; SIGCONT: no torn object; a restart leaves no incomplete upload"""
    d = S3Daemon(gw, "hung/", args=["--workers", "2", "--s3-timeout", "6"]).start()
    full = kt.load_example(CLIP)
    big = {k: np.ascontiguousarray(np.concatenate([v] * 34)[:10000]) for k, v in full.items()}
    replies, errors = {}, []
    try:
        r = export(d, kt.clip(full, 100), "warm")  # the handles hold open connections
        kt.check(r.get("ok"), "before the stop: %r", r)
        gw.pause_rgw()
        try:
            def push(tag, arrays):
                try:
                    replies[tag] = export(d, arrays, "h/" + tag, timeout=60.0)
                except Exception as e:  # no reply within the client's 60 s
                    errors.append("%s: %r" % (tag, e))
            ts = [threading.Thread(target=push, args=("small%d" % i, kt.clip(full, 50)))
                  for i in range(3)] + [threading.Thread(target=push, args=("big", big))]
            for t in ts:
                t.start()
            for t in ts:
                t.join()
            kt.check(not errors, "requests without a reply: %s", errors)
            for tag, r in sorted(replies.items()):
                code, msg = kt.reply_error(r)
                kt.check_equal(code, "io_error", "%s: the code (%s)" % (tag, msg))
                kt.check("S3" in msg, "%s: the message %r does not name S3", tag, msg)
            kt.log("while stopped: %s" % kt.reply_error(replies["small0"])[1])
            kt.check_equal(d.ping().get("ok"), True, "ping while the gateway is stopped")
            r = export(d, kt.clip(full, 50), "h/after", timeout=60.0)  # the workers are free
            kt.check_equal(kt.reply_error(r)[0], "io_error", "a later request")
            # the CLI with its default --timeout (60 s) gets the daemon's answer, not its own
            cli = kt.run_cli(["push", "--socket", d.sock_path, "--skeleton", "somaskel30",
                              "-o", "h/cli", "--formats", "npz", kt.example_path(CLIP)])
            kt.check(cli.rc == 2 and "io_error" in cli.err and "S3" in cli.err,
                     "push while stopped: exit %d, %s", cli.rc, cli.err)
        finally:
            gw.resume_rgw()
        settled = None
        for _ in range(50):  # what the gateway had queued while stopped runs now
            now = (d.keys(), gw.client.list_uploads(gw.bucket, d.prefix))
            if now == settled:
                break
            settled = now
            time.sleep(0.5)
        for k in d.keys():
            frames_of(k, gw.client.get(gw.bucket, k))  # each whole, or the test fails
        kt.log("after SIGCONT: %d objects, all whole; %d uploads before the restart"
               % (len(d.keys()), len(settled[1])))
        d.kill()
        d.start()  # takes the dead one's lease over; its recovery aborts what is left
        kt.check_equal(gw.client.list_uploads(gw.bucket, d.prefix), [], "uploads after restart")
        r = export(d, kt.clip(full, 50), "h/back")
        kt.check(r.get("ok"), "once the gateway is back: %r", r)
        d.stop()
    finally:
        gw.resume_rgw()
        d.kill()


def plant_upload(gw, key):
    """An incomplete multipart upload of key, as another daemon's request in flight."""
    st, body = gw.client.request("POST", "/%s/%s" % (gw.bucket, key), [("uploads", "")])
    kt.check_equal(st, 200, "planting an upload of %s: %r" % (key, body[:200]))


def refused(d, text):
    """d must fail to start with a message containing text; nothing else is checked."""
    try:
        d.start()
    except RuntimeError as e:
        kt.check(text in str(e), "the refusal %r does not contain %r", str(e)[-400:], text)
        return
    d.stop()
    raise AssertionError("%s started" % d.prefix)


@R.test
def test_nested_prefixes_refused(gw):
    """a daemon inside, or around, a held prefix is refused naming it; nothing deleted"""
    b = gw.bucket
    outer = S3Daemon(gw, "nest/d2/").start()
    try:
        plant_upload(gw, "nest/d2/sub/live.npz")  # the outer daemon's, in flight
        r = export(outer, kt.clip(kt.load_example(CLIP), 50), "sub/kept", formats=["npz"])
        kt.check(r.get("ok"), "outer: %r", r)
        refused(S3Daemon(gw, "nest/d2/sub/"),
                "'s3://%s/nest/d2/sub/' lies inside 's3://%s/nest/d2/'" % (b, b))
        refused(S3Daemon(gw, "nest/d2/"), "already using output root 's3://%s/nest/d2/'" % b)
        kt.check_equal(gw.client.list_uploads(b, "nest/d2/"), ["nest/d2/sub/live.npz"],
                       "the outer daemon's upload")
        kt.check_equal(gw.client.list_keys(b, "nest/d2/"), ["nest/d2/sub/kept.npz"],
                       "the outer daemon's object")
    finally:
        outer.stop()
    inner = S3Daemon(gw, "nest/d3/sub/").start()
    sibling = S3Daemon(gw, "nest/d3x/")
    try:
        plant_upload(gw, "nest/d3/sub/live.npz")
        refused(S3Daemon(gw, "nest/d3/"),
                "'s3://%s/nest/d3/' lies around 's3://%s/nest/d3/sub/'" % (b, b))
        refused(S3Daemon(gw, ""), "lies around 's3://%s/nest/d3/sub/'" % b)
        kt.check_equal(gw.client.list_uploads(b, "nest/d3/"), ["nest/d3/sub/live.npz"],
                       "the inner daemon's upload")
        sibling.start()  # not nested: "nest/d3x/" is beside "nest/d3/"
    finally:
        inner.stop()
        if sibling.proc is not None:
            sibling.stop()
    d = S3Daemon(gw, "nest/d2/").start()  # the lease was released at stop: free again
    d.stop()


class FaultProxy(http.server.ThreadingHTTPServer):
    """Forwards every request to the gateway unchanged (the signature covers the Host
    header, which it passes on), but answers 500 to those `fail(method, path)` picks."""

    daemon_threads = True

    def __init__(self, upstream, fail):
        host, port = upstream.split("//", 1)[1].split(":")
        self.upstream, self.fail, self.failed = (host, int(port)), fail, []
        super().__init__(("127.0.0.1", 0), Handler)
        threading.Thread(target=self.serve_forever, daemon=True).start()

    @property
    def endpoint(self):
        return "http://127.0.0.1:%d" % self.server_address[1]


class Handler(http.server.BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"

    def log_message(self, *a):
        pass

    def forward(self):
        n = int(self.headers.get("Content-Length") or 0)
        body = self.rfile.read(n) if n else b""
        if self.server.fail(self.command, self.path):
            self.server.failed.append("%s %s" % (self.command, self.path))
            out = b"<Error><Code>InternalError</Code><Message>injected</Message></Error>"
            self.send_response(500)
            self.send_header("Content-Length", str(len(out)))
            self.end_headers()
            self.wfile.write(out)
            return
        c = http.client.HTTPConnection(*self.server.upstream, timeout=30)
        c.request(self.command, self.path, body=body or None,
                  headers={k: v for k, v in self.headers.items()})
        r = c.getresponse()
        data = r.read()
        self.send_response(r.status)
        for k, v in r.getheaders():
            if k.lower() not in ("transfer-encoding", "connection", "content-length"):
                self.send_header(k, v)
        if self.command == "HEAD":
            self.send_header("Content-Length", r.getheader("Content-Length") or "0")
        else:
            self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(data)
        c.close()

    do_GET = do_PUT = do_POST = do_DELETE = do_HEAD = forward


def fail_second_completion(method, path):
    """The completion of the .bvh (the request's second object) and every DELETE of an
    object (a rollback's; aborts of uploads still pass)."""
    if method == "POST" and "uploadId=" in path and ".bvh?" in path:
        return True
    return method == "DELETE" and "uploadId=" not in path


@R.test
def test_rollback_failure_reported(gw):
    """the second completion and every DELETE fail: the error names the object left"""
    proxy = FaultProxy(gw.endpoint, fail_second_completion)
    d = S3Daemon(gw, "rb/daemon/", endpoint=proxy.endpoint).start()
    tmp = kt.tempfile.mkdtemp(prefix="kx-s3rb-")
    try:
        r = export(d, kt.clip(kt.load_example(CLIP), 60), "a", formats=["npz", "bvh"])
        code, msg = kt.reply_error(r)
        kt.check_equal(code, "io_error", "the reply's code (%s)" % msg)
        left = "s3://%s/rb/daemon/a.npz" % gw.bucket
        kt.check("a.bvh" in msg and left in msg and "not undone" in msg,
                 "the reply %r names the failed object and the one left", msg)
        kt.check_equal(d.keys(), ["rb/daemon/a.npz"], "what stays visible")
        kt.log("reply: %s" % msg)
        src = os.path.join(tmp, "clip.npz")
        np.savez(src, **kt.clip(kt.load_example(CLIP), 60))
        cred = gw.credentials_file(os.path.join(tmp, "credentials"))
        res = kt.run_cli(["convert", "-o", "s3://%s/rb/cli/" % gw.bucket, "--to", "npz,bvh",
                          "--s3-endpoint", proxy.endpoint, "--s3-region", gw.env["S3_REGION"],
                          "--s3-credentials-file", cred, src])
        out = res.out + res.err
        kt.check_equal(res.rc, 2, "convert's exit status (%s)" % out)
        keys = gw.client.list_keys(gw.bucket, "rb/cli/")
        kt.check_equal(len(keys), 1, "objects convert left (%s)" % keys)
        kt.check(keys[0].endswith(".npz") and "s3://%s/%s" % (gw.bucket, keys[0]) in out
                 and "not undone" in out, "convert's output %r names %s", out, keys[0])
        kt.check(any(f.startswith("DELETE") for f in proxy.failed), "no DELETE was tried")
    finally:
        d.stop()
        proxy.shutdown()
        kt.shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(R.run(setup=setup, teardown=lambda gw: gw.stop()))
