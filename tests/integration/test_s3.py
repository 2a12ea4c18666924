"""The daemon with an s3:// root against a real Ceph RADOS Gateway (tests/s3/rgw_server.sh),
read back with a separate stdlib SigV4 client (tests/s3/s3client.py): objects equal the
local store's files for every example and format, replies name exactly the objects under
the prefix, a wrong secret is unauthorized (and SIGHUP takes the fixed file), a stopped
gateway is an io_error with nothing published, kill -9 during 200 requests leaves no torn
object and no incomplete upload after the restart, and two daemons on one bucket never
replace each other's objects without overwrite, and a second daemon on one's prefix is refused
at start."""
import io
import os
import random
import signal
import sys
import threading
import time

import numpy as np

import kxtest as kt

sys.path.insert(0, os.path.join(kt.SOURCE, "tests", "s3"))
import s3client  # noqa: E402

R = kt.Runner("test_s3")
FORMATS = {"somaskel30": ["npz", "bvh"], "somaskel77": ["npz", "bvh"], "g1skel34": ["npz", "csv"],
           "smplx22": ["npz", "amass"]}


class S3Daemon(kt.Daemon):
    """kimodo-exportd writing to s3://BUCKET/PREFIX on the test gateway."""

    def __init__(self, gw, prefix, secret=None, args=()):
        super().__init__(args=args)
        self.gw, self.prefix = gw, prefix
        self.cred = gw.credentials_file(os.path.join(self.tmp, "credentials"), secret)

    def argv(self):
        a = super().argv()
        a[a.index("--root") + 1] = "s3://%s/%s" % (self.gw.bucket, self.prefix)
        return a + ["--s3-endpoint", self.gw.endpoint, "--s3-region", self.gw.env["S3_REGION"],
                    "--s3-credentials-file", self.cred]

    def uri(self, rel):
        return "s3://%s/%s%s" % (self.gw.bucket, self.prefix, rel)

    def keys(self):
        return sorted(self.gw.client.list_keys(self.gw.bucket, self.prefix))

    def get(self, uri):
        head = "s3://%s/" % self.gw.bucket
        kt.check(uri.startswith(head), "%s is not under %s", uri, head)
        return self.gw.client.get(self.gw.bucket, uri[len(head):])


def setup():
    env = {k: v for k, v in os.environ.items() if not k.startswith("AWS_")}
    os.environ.clear()
    os.environ.update(env)  # the daemons read the credentials file, nothing else
    return s3client.Gateway()


def request(name, output, **fields):
    arrays = kt.load_example(name)
    skel = kt.skeleton_of(name)
    return dict(arrays=arrays, skeleton=skel, output=output, formats=FORMATS[skel], **fields)


def export(d, req):
    with d.connect() as c:
        return c.export(req["arrays"], **{k: v for k, v in req.items() if k != "arrays"})


@R.test
def test_objects_equal_local_files(gw):
    """every example in every format: the objects' bytes equal the local store's files"""
    local = kt.Daemon().start()
    d = S3Daemon(gw, "equal/").start()
    uris, n = [], 0
    try:
        for name in kt.examples():
            req = request(name, "ex/" + name)
            rl, rs = export(local, req), export(d, req)
            kt.check(rl.get("ok") and rs.get("ok"), "%s: local %r, s3 %r", name, rl, rs)
            kt.check_equal(rs["paths"], [d.uri(p) for p in rl["paths"]], name + " paths")
            for rel, uri in zip(rl["paths"], rs["paths"]):
                with open(local.path(rel), "rb") as f:
                    want = f.read()
                got = d.get(uri)
                kt.check(got == want, "%s: %d bytes, the local file has %d", uri,
                         -1 if got is None else len(got), len(want))
                n += 1
            uris += rs["paths"]
        kt.check_equal(d.keys(), sorted(u[len("s3://%s/" % gw.bucket):] for u in uris),
                       "the keys under the prefix")
        kt.check_equal(gw.client.list_uploads(gw.bucket, d.prefix), [], "incomplete uploads")
        kt.log("%d objects equal their local files byte for byte" % n)
        r = export(d, request(kt.examples()[0], "ex/" + kt.examples()[0]))
        kt.check_equal(kt.reply_error(r)[0], "exists", "the same request again")
    finally:
        local.stop()
        d.stop()


@R.test
def test_wrong_secret_then_sighup(gw):
    """a wrong secret: unauthorized naming S3, nothing published; SIGHUP re-reads the file"""
    d = S3Daemon(gw, "secret/", secret="not-the-secret").start()
    try:
        name = kt.examples()[0]
        r = export(d, request(name, "a"))
        code, msg = kt.reply_error(r)
        kt.check_equal(code, "unauthorized", "the error code")
        kt.check("S3" in msg, "the message %r does not name S3", msg)
        kt.check_equal(d.keys(), [], "keys under the prefix")
        gw.credentials_file(d.cred)
        d.proc.send_signal(signal.SIGHUP)
        kt.wait_for(lambda: "S3 credentials read again" in d.log(), "the reload")
        r = export(d, request(name, "a"))
        kt.check(r.get("ok"), "after SIGHUP: %r", r)
        kt.check_equal(len(d.keys()), len(r["paths"]), "objects after the reload")
    finally:
        d.stop()


@R.test
def test_gateway_stopped(gw):
    """the gateway stopped: io_error, nothing published; the next request succeeds once back"""
    d = S3Daemon(gw, "outage/").start()
    try:
        name = kt.examples()[0]
        gw.stop_rgw()
        try:
            r = export(d, request(name, "a"))
        finally:
            gw.start_rgw()
        code, msg = kt.reply_error(r)
        kt.check_equal(code, "io_error", "the error code (%s)" % msg)
        kt.check("S3" in msg, "the message %r does not name S3", msg)
        kt.check_equal(d.keys(), [], "keys under the prefix")
        r = export(d, request(name, "a"))
        kt.check(r.get("ok"), "once the gateway is back: %r", r)
        kt.check_equal(d.keys(), sorted(u.split("/", 3)[3] for u in r["paths"]), "the keys")
    finally:
        d.stop()


@R.test
def test_convert_to_s3(gw):
    """kimodo-export convert -o s3://BUCKET/PREFIX (no daemon): the objects are the bytes a
    convert into a folder writes, under the prefix with the folder's layout; again without
    --overwrite the file is refused as existing and nothing changes"""
    tmp = kt.tempfile.mkdtemp(prefix="kx-s3c-")
    try:
        cred = gw.credentials_file(os.path.join(tmp, "credentials"))
        src = os.path.join(kt.DATA, "examples")
        s3 = ["--s3-endpoint", gw.endpoint, "--s3-region", gw.env["S3_REGION"],
              "--s3-credentials-file", cred]
        local = os.path.join(tmp, "out")
        r = kt.run_cli(["convert", "-o", local, "--to", "npz,glb", "--jobs", "2", src])
        kt.check_equal(r.rc, 0, "convert to a folder: %s" % r.err)
        uri = "s3://%s/convert/" % gw.bucket
        r = kt.run_cli(["convert", "-o", uri, "--to", "npz,glb", "--jobs", "2"] + s3 + [src])
        kt.check_equal(r.rc, 0, "convert to s3: %s" % r.err)
        want = {}
        for base, _, files in os.walk(local):
            for f in files:
                want["convert/" + os.path.relpath(os.path.join(base, f), local)] = \
                    os.path.join(base, f)
        kt.check_equal(sorted(gw.client.list_keys(gw.bucket, "convert/")), sorted(want),
                       "the keys under the prefix")
        for key, path in want.items():
            with open(path, "rb") as f:
                kt.check(gw.client.get(gw.bucket, key) == f.read(), "%s differs" % key)
        r = kt.run_cli(["convert", "-o", uri, "--to", "npz,glb", "--keep-going"] + s3 + [src])
        kt.check(r.rc != 0 and "already exist" in (r.out + r.err),
                 "the same files again without --overwrite: %r" % (r.out + r.err))
        kt.check_equal(sorted(gw.client.list_keys(gw.bucket, "convert/")), sorted(want),
                       "the keys after the refused convert")
        kt.check_equal(gw.client.list_uploads(gw.bucket, "convert/"), [], "incomplete uploads")
        kt.log("%d objects equal the folder convert's files" % len(want))
    finally:
        kt.shutil.rmtree(tmp, ignore_errors=True)


def check_object(key, data):
    """A problem with one stored object, or None: it must open whole in its format."""
    try:
        if key.endswith(".npz"):
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                for k in z.files:
                    z[k]
        elif key.endswith(".bvh"):
            text = data.decode()
            frames = int(text.split("Frames:")[1].split()[0])
            lines = text.split("Frame Time:")[1].strip().splitlines()[1:]
            if len(lines) != frames:
                return "%s: %d motion lines for Frames: %d" % (key, len(lines), frames)
        elif key.endswith(".csv"):
            rows = [r.split(",") for r in data.decode().strip().splitlines()]
            np.array(rows[1:] if not rows[0][0].lstrip("-").replace(".", "").isdigit() else rows,
                     dtype=float)
            if len({len(r) for r in rows}) != 1:
                return "%s: rows of different lengths" % key
        else:
            return "%s: an unexpected key" % key
    except Exception as e:  # any parse failure is a torn or invalid file
        return "%s: %s" % (key, e)
    return None


@R.test
def test_kill_during_requests(gw):
    """kill -9 at random moments during 200 requests: no torn object, no upload left"""
    rng = random.Random(18)
    d = S3Daemon(gw, "crash/").start()
    names = kt.examples()
    reqs = {n: request(n, "x") for n in names}
    acked, cut, kills = [], 0, 0
    for i in range(200):
        req = dict(reqs[names[i % len(names)]], output="r%03d/%s" % (i, names[i % len(names)]))
        timer = None
        if rng.random() < 0.15:
            timer = threading.Timer(rng.uniform(0.0, 0.04), d.kill)
            timer.start()
        try:
            r = export(d, req)
            kt.check(r.get("ok"), "request %d: %r", i, r)
            acked.append(r["paths"])
        except (OSError, kt.Closed):
            cut += 1
        if timer is not None:
            timer.join()
            kills += 1
            d.kill()
            d.start()
    d.kill()
    d.start()  # the restart sweeps what the last kill left
    try:
        kt.check_equal(gw.client.list_uploads(gw.bucket, d.prefix), [], "incomplete uploads")
        keys = d.keys()
        problems = [p for p in (check_object(k, gw.client.get(gw.bucket, k)) for k in keys) if p]
        missing = [u for paths in acked for u in paths if u.split("/", 3)[3] not in keys]
        kt.log("%d requests, %d kills, %d cut by a kill, %d acknowledged, %d objects checked"
               % (200, kills, cut, len(acked), len(keys)))
        kt.check(not problems, "torn or invalid objects: %s", problems[:10])
        kt.check(not missing, "acknowledged but missing: %s", missing[:10])
        kt.check(kills >= 10, "only %d kills", kills)
    finally:
        d.stop()


@R.test
def test_two_daemons_one_bucket(gw):
    """two daemons on one bucket: neither replaces the other's objects without overwrite; a
    second daemon on A's prefix is refused at start (one daemon per prefix)"""
    a, b = S3Daemon(gw, "two/hostA/").start(), S3Daemon(gw, "two/hostB/").start()
    shared = S3Daemon(gw, "two/hostA/")  # a second host on A's prefix
    names = kt.examples()
    try:
        res = {}

        def push(d, tag, names_):
            res[tag] = [export(d, request(n, "c/" + n)) for n in names_]
        ts = [threading.Thread(target=push, args=(a, "a", names)),
              threading.Thread(target=push, args=(b, "b", names[::-1]))]
        for t in ts:
            t.start()
        for t in ts:
            t.join()
        for tag in "ab":
            kt.check(all(r.get("ok") for r in res[tag]), "%s: %r", tag,
                     [r for r in res[tag] if not r.get("ok")][:2])
        before = {u: a.get(u) for r in res["a"] for u in r["paths"]}
        try:
            shared.start()
            kt.check(False, "a second daemon on A's prefix started")
        except RuntimeError as e:
            kt.check("already using output root 's3://%s/two/hostA/'" % gw.bucket in str(e),
                     "the refusal names the root: %s", e)
        for n in names:  # A's names again, overwrite off
            r = export(a, request(n, "c/" + n))
            kt.check_equal(kt.reply_error(r)[0], "exists", "again " + n)
        for u, data in before.items():
            kt.check(a.get(u) == data, "%s changed", u)
        for r in res["b"]:
            for u in r["paths"]:
                kt.check(u.startswith(b.uri("")), "%s outside B's prefix", u)
        kt.check_equal(len(a.keys()), len(before), "objects under A's prefix")
    finally:
        for d in (a, b):
            d.stop()


if __name__ == "__main__":
    sys.exit(R.run(setup=setup, teardown=lambda gw: gw.stop()))
