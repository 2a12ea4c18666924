"""kimodo-export convert with s3://BUCKET/PREFIX inputs on a real Ceph RADOS Gateway
(tests/s3/rgw_server.sh; skipped when radosgw is not installed), read back with the
stdlib client (tests/s3/s3client.py), and --shard K/N:
- a prefix converted into another prefix: the keys are the files a convert of the same
  tree as a local folder writes, under the output prefix, byte for byte;
- a bad object fails naming its key, stops the run (or not, with --keep-going), and one
  over --max-input is refused naming it;
- --shard 1/3, 2/3, 3/3 over 500 local files and 30 objects: every file is converted once
  across the shards, each by the shard zlib.crc32 of its path under the input gives (here
  computed by Python), each of the 500-file shards within 10 % of a third;
- bad --shard values are refused naming the flag, with nothing written."""
import os
import re
import shutil
import sys
import zlib

import kxtest as kt

sys.path.insert(0, os.path.join(kt.SOURCE, "tests", "s3"))
import s3client  # noqa: E402

R = kt.Runner("test_convert_s3")


def setup():
    env = {k: v for k, v in os.environ.items() if not k.startswith("AWS_")}
    os.environ.clear()
    os.environ.update(env)  # the CLI reads the credentials file, nothing else
    if shutil.which("radosgw") is None:
        return None  # the S3 tests skip; the local shard tests run
    return s3client.Gateway()


def teardown(gw):
    if gw is not None:
        gw.stop()


def need(gw):
    if gw is None:
        kt.skip("radosgw is not installed (scripts/setup.sh installs it)")


class Tmp:
    def __enter__(self):
        self.dir = kt.tempfile.mkdtemp(prefix="kx-cs3-")
        return self.dir

    def __exit__(self, *exc):
        shutil.rmtree(self.dir, ignore_errors=True)


def s3_flags(gw, tmp):
    cred = gw.credentials_file(os.path.join(tmp, "credentials"))
    return ["--s3-endpoint", gw.endpoint, "--s3-region", gw.env["S3_REGION"],
            "--s3-credentials-file", cred]


def convert(args, ok=True):
    r = kt.run_cli(["convert"] + args)
    if ok:
        kt.check_equal(r.rc, 0, "convert %s: %s" % (" ".join(args[-2:]), r.err))
    return r


def put(gw, key, data):
    st, body = gw.client.request("PUT", "/%s/%s" % (gw.bucket, key), body=data)
    kt.check_equal(st, 200, "PUT %s (%r)" % (key, body[:200]))


def upload_tree(gw, root, prefix):
    for rel in tree(root):
        with open(os.path.join(root, rel), "rb") as f:
            put(gw, prefix + rel, f.read())


def tree(root):
    """Every file under root, by its path relative to it."""
    out = []
    for base, _, files in os.walk(root):
        out += [os.path.relpath(os.path.join(base, f), root) for f in files]
    return sorted(out)


def source_tree(tmp):
    """Kimodo NPZ of every example, a G1 CSV and a SOMA BVH of them, in folders."""
    src = os.path.join(tmp, "src")
    for name in kt.examples():
        d = os.path.join(src, name.split("-")[0])
        os.makedirs(d, exist_ok=True)
        shutil.copy(kt.example_path(name), os.path.join(d, name + ".npz"))
    g1 = [n for n in kt.examples() if n.startswith("g1")][0]
    soma = [n for n in kt.examples() if n.startswith("soma")][0]
    convert(["-o", os.path.join(src, "g1", "csv"), "--to", "csv", "--output", "walk",
             kt.example_path(g1)])
    convert(["-o", os.path.join(src, "soma", "bvh"), "--to", "bvh", "--output", "walk",
             kt.example_path(soma)])
    return src


def tiny_csv(tmp):
    """A G1 CSV of 3 frames: the smallest input worth converting."""
    g1 = [n for n in kt.examples() if n.startswith("g1")][0]
    convert(["-o", tmp, "--to", "csv", "--output", "tiny_full", kt.example_path(g1)])
    with open(os.path.join(tmp, "tiny_full.csv"), "rb") as f:
        return b"".join(f.readlines()[:3])


@R.test
def test_prefix_to_prefix(gw):
    """a prefix into another prefix: the objects are the files a folder convert writes"""
    need(gw)
    with Tmp() as tmp:
        s3 = s3_flags(gw, tmp)
        src = source_tree(tmp)
        upload_tree(gw, src, "ds/")
        put(gw, "ds/notes.txt", b"not a motion")  # other names are not inputs, as in a folder
        put(gw, "ds/.cache/x.npz", b"hidden")
        put(gw, "ds-other/y.npz", b"beside the prefix")
        to = ["--to", "npz,bvh,csv", "--jobs", "2"]
        local = os.path.join(tmp, "out")
        convert(["-o", local] + to + [src])
        want = tree(local)
        kt.check(len(want) >= len(kt.examples()) + 2, "the folder convert wrote %d files" % len(want))
        convert(["-o", "s3://%s/conv" % gw.bucket] + to + s3 + ["s3://%s/ds" % gw.bucket])
        keys = sorted(gw.client.list_keys(gw.bucket, "conv/"))
        kt.check_equal(keys, ["conv/" + w for w in want], "the keys under conv/")
        for rel in want:
            with open(os.path.join(local, rel), "rb") as f:
                kt.check(gw.client.get(gw.bucket, "conv/" + rel) == f.read(), "conv/%s differs" % rel)
        kt.check_equal(gw.client.list_uploads(gw.bucket, "conv/"), [], "incomplete uploads")
        # one object named alone: that object, under its name
        one = os.path.join(tmp, "one")
        convert(["-o", one, "--to", "npz"] + s3 + ["s3://%s/ds/g1/csv/walk.csv" % gw.bucket])
        kt.check_equal(tree(one), ["walk.npz"], "one object's outputs")
        kt.log("%d objects from s3://%s/ds equal the folder convert's files" % (len(want), gw.bucket))


@R.test
def test_errors_name_the_key(gw):
    """a broken object fails naming its key and stops the run; --keep-going goes on; an
    object over --max-input is refused naming it; a prefix with nothing is refused"""
    need(gw)
    with Tmp() as tmp:
        s3 = s3_flags(gw, tmp)
        with open(kt.example_path(kt.examples()[0]), "rb") as f:
            good = f.read()
        put(gw, "bad/a_broken.npz", b"PK\x03\x04 not a zip at all")
        put(gw, "bad/b_ok.npz", good)
        put(gw, "bad/c_ok.npz", good)
        key = "s3://%s/bad/a_broken.npz" % gw.bucket
        out = os.path.join(tmp, "stop")
        r = convert(["-o", out, "--to", "npz", "--jobs", "1"] + s3 + ["s3://%s/bad/" % gw.bucket],
                    ok=False)
        kt.check_equal(r.rc, 2, "a failed object's exit status")
        kt.check(key in r.err, "the error %r does not name %s" % (r.err, key))
        kt.check_equal(tree(out) if os.path.isdir(out) else [], [], "files after the first failure")
        out = os.path.join(tmp, "going")
        r = convert(["-o", out, "--to", "npz", "--keep-going"] + s3 + ["s3://%s/bad/" % gw.bucket],
                    ok=False)
        kt.check_equal(r.rc, 2, "--keep-going's exit status")
        kt.check(key in r.err, "the error %r does not name %s" % (r.err, key))
        kt.check_equal(tree(out), ["b_ok.npz", "c_ok.npz"], "the others, with --keep-going")
        out = os.path.join(tmp, "cap")
        r = convert(["-o", out, "--to", "npz", "--max-input", "%d" % (len(good) // 2)] + s3 +
                    ["s3://%s/bad/b_ok.npz" % gw.bucket], ok=False)
        kt.check_equal(r.rc, 2, "an object over --max-input")
        kt.check("s3://%s/bad/b_ok.npz" % gw.bucket in r.err and "input limit" in r.err,
                 "the refusal %r" % r.err)
        kt.check_equal(tree(out) if os.path.isdir(out) else [], [], "files after the refusal")
        r = convert(["-o", out, "--to", "npz"] + s3 + ["s3://%s/no/such/prefix" % gw.bucket], ok=False)
        kt.check_equal(r.rc, 1, "nothing under the prefix")
        kt.check("s3://%s/no/such/prefix" % gw.bucket in r.err, "the refusal %r" % r.err)


def shard_of(rel, n):
    return zlib.crc32(rel.encode()) % n + 1


def shard_runs(inputs, outdir, extra, n=3):
    """convert --shard K/N for K = 1..n into outdir/K; the stems each wrote, by K."""
    got = {}
    for k in range(1, n + 1):
        out = outdir(k)
        r = convert(["--shard", "%d/%d" % (k, n), "--to", "npz", "--jobs", "2"] + extra(out) + inputs)
        m = re.search(r"shard %d/%d: (\d+) of (\d+) inputs" % (k, n), r.err)
        kt.check(m is not None, "no shard line in %r" % r.err)
        got[k] = int(m.group(1))
    return got


def check_shards(stems, by_shard, total, n=3):
    """Every stem in exactly one shard, the one crc32 gives; returns the counts."""
    seen = {}
    for k, files in by_shard.items():
        for f in files:
            kt.check(f not in seen, "%s converted by shards %d and %d" % (f, seen.get(f, 0), k))
            seen[f] = k
    kt.check_equal(sorted(seen), sorted(stems), "the union of the shards")
    for f, k in seen.items():
        kt.check_equal(k, shard_of(stems[f], n), "the shard of " + stems[f])
    return {k: len(v) for k, v in by_shard.items()}


@R.test
def test_shard_500_local(gw):
    """--shard 1/3, 2/3, 3/3 over 500 files: each once, each shard within 10 % of a third"""
    with Tmp() as tmp:
        data = tiny_csv(tmp)
        src = os.path.join(tmp, "in")
        stems = {}
        for i in range(500):
            rel = "set%d/clip_%03d.csv" % (i % 4, i)
            os.makedirs(os.path.dirname(os.path.join(src, rel)), exist_ok=True)
            with open(os.path.join(src, rel), "wb") as f:
                f.write(data)
            stems[rel[:-4] + ".npz"] = rel
        said = shard_runs([src], lambda k: os.path.join(tmp, "out%d" % k),
                          lambda out: ["-o", out])
        by = {k: tree(os.path.join(tmp, "out%d" % k)) for k in (1, 2, 3)}
        counts = check_shards(stems, by, 500)
        kt.check_equal(said, counts, "the counts each run printed")
        for k, c in counts.items():
            kt.check(abs(c - 500 / 3) <= 0.1 * 500 / 3, "shard %d/3 has %d of 500 files" % (k, c))
        kt.log("500 files in shards of %s" % [counts[k] for k in (1, 2, 3)])


@R.test
def test_shard_s3(gw):
    """--shard over 30 objects into one output prefix: each object converted once"""
    need(gw)
    with Tmp() as tmp:
        s3 = s3_flags(gw, tmp)
        data = tiny_csv(tmp)
        stems = {}
        for i in range(30):
            rel = "set%d/clip_%02d.csv" % (i % 3, i)
            put(gw, "sh/" + rel, data)
            stems[rel[:-4] + ".npz"] = rel
        said = shard_runs(["s3://%s/sh/" % gw.bucket],
                          lambda k: "s3://%s/shout%d/" % (gw.bucket, k), lambda out: ["-o", out] + s3)
        by = {k: [key[len("shout%d/" % k):] for key in gw.client.list_keys(gw.bucket, "shout%d/" % k)]
              for k in (1, 2, 3)}
        counts = check_shards(stems, by, 30)
        kt.check_equal(said, counts, "the counts each run printed")
        # the runs of a real job share one output prefix: together they write every file once
        shard_runs(["s3://%s/sh/" % gw.bucket], lambda k: "s3://%s/shared/" % gw.bucket,
                   lambda out: ["-o", out] + s3)
        kt.check_equal(sorted(gw.client.list_keys(gw.bucket, "shared/")),
                       sorted("shared/" + s for s in stems), "the keys of the three runs")
        kt.log("30 objects in shards of %s" % [counts[k] for k in (1, 2, 3)])


@R.test
def test_bad_shard_refused(gw):
    """bad --shard values: usage errors naming --shard, nothing written"""
    with Tmp() as tmp:
        src = kt.example_path(kt.examples()[0])
        out = os.path.join(tmp, "out")
        for v in ["0/3", "4/3", "3", "1/0", "0/0", "-1/3", "1/-3", "01/3", "1/3/", "1/3x", "a/b",
                  " 1/3", "1/3 ", "1.5/3", "", "2/1000001"]:
            r = kt.run_cli(["convert", "-o", out, "--shard", v, src])
            kt.check_equal(r.rc, 1, "--shard %r" % v)
            kt.check("--shard" in r.err, "--shard %r: the refusal %r does not name the flag" % (v, r.err))
            kt.check(not os.path.exists(out) or tree(out) == [], "--shard %r wrote files" % v)
        r = kt.run_cli(["convert", "-o", out, "--shard", "1/1", src])
        kt.check_equal(r.rc, 0, "--shard 1/1: %s" % r.err)
        whole = os.path.join(tmp, "whole")
        convert(["-o", whole, src])
        kt.check_equal(tree(out), tree(whole), "--shard 1/1's files (all of them)")


if __name__ == "__main__":
    sys.exit(R.run(setup=setup, teardown=teardown))
