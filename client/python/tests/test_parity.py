"""The Python client against the C CLI: every real Kimodo motion of tests/data/examples, one
by one and as batches, gives the same paths and byte-identical files. The client talks to
`daemon`, the C CLI to `cli_daemon` (another root), with the same stems."""
import os
import warnings

import numpy as np
import pytest

import kxtest
from conftest import run_c_cli, run_py_cli, stem, unix, tcp

import kimodo_export
from kimodo_export import Client

EXAMPLES = kxtest.examples()
FAMILY_FORMATS = {"somaskel30": ["npz", "bvh"], "somaskel77": ["npz", "bvh"],
                  "g1skel34": ["npz", "csv"], "smplx22": ["npz", "amass"]}
FAMILY_MODEL = {"somaskel30": "Kimodo-SOMA-RP-v1", "somaskel77": "Kimodo-SOMA-RP-v1.1",
                "g1skel34": "Kimodo-G1-SEED-v1", "smplx22": "Kimodo-SMPLX-RP-v1"}


def read(d, rel):
    with open(d.path(rel), "rb") as f:
        return f.read()


def same_files(py_d, py_paths, c_d, c_paths):
    assert py_paths == c_paths, "paths differ: python %s, C CLI %s" % (py_paths, c_paths)
    assert py_paths, "no file written"
    for p in py_paths:
        a, b = read(py_d, p), read(c_d, p)
        assert a == b, "%s: %d bytes from the Python client, %d from the C CLI, contents " \
                       "differ" % (p, len(a), len(b))
    kxtest.log("same %d files: %s" % (len(py_paths), py_paths))


def c_push(c_d, args, files):
    r = run_c_cli(["push", "--socket", c_d.sock_path] + args + list(files))
    assert r.rc == 0, "C CLI failed: %s" % r.err
    return r.lines()


def c_args(st, skeleton=None, model=None, formats=None, compress=False):
    a = ["--skeleton", skeleton] if skeleton else ["--model", model]
    a += ["-o", st]
    if formats is not None:
        a += ["--formats", ",".join(formats)]
    if compress:
        a.append("--compress")
    return a


@pytest.mark.parametrize("name", EXAMPLES)
def test_single_example(daemon, cli_daemon, name):
    """one sample per request, explicit skeleton and formats (npz + the family's other)"""
    arrays = kxtest.load_example(name)
    sk = kxtest.skeleton_of(name)
    st = stem("single/" + name)
    with Client(unix(daemon)) as c:
        paths = c.export(st, skeleton=sk, arrays=arrays, formats=FAMILY_FORMATS[sk])
    ext = FAMILY_FORMATS[sk][1]
    assert paths == [st + ".npz", st + "." + ext]
    same_files(daemon, paths, cli_daemon,
               c_push(cli_daemon, c_args(st, skeleton=sk, formats=FAMILY_FORMATS[sk]),
                      [kxtest.example_path(name)]))


@pytest.mark.parametrize("name", EXAMPLES)
def test_single_example_model_tcp_compressed(daemon, cli_daemon, name):
    """by model name, over TCP, default formats, deflated NPZ"""
    arrays = kxtest.load_example(name)
    sk = kxtest.skeleton_of(name)
    st = stem("model/" + name)
    with Client(tcp(daemon)) as c:
        paths = c.export(st, model=FAMILY_MODEL[sk], arrays=arrays, compress=True)
    want = [st + ".npz"] + ([st + ".csv"] if sk == "g1skel34" else [])
    assert paths == want
    same_files(daemon, paths, cli_daemon,
               c_push(cli_daemon, c_args(st, model=FAMILY_MODEL[sk], compress=True),
                      [kxtest.example_path(name)]))


def batches():
    """Groups of examples of one family with the same frame count (a batch needs one T)."""
    groups = {}
    for name in EXAMPLES:
        a = kxtest.load_example(name)
        key = (kxtest.skeleton_of(name), a["posed_joints"].shape[0])
        groups.setdefault(key, []).append(name)
    return [names for names in groups.values() if len(names) > 1]


BATCHES = batches()


def test_there_are_batches():
    assert len(BATCHES) >= 2, "expected SOMA and G1 examples of equal length: %s" % BATCHES


@pytest.mark.parametrize("names", BATCHES, ids=lambda n: "+".join(n))
def test_batch(daemon, cli_daemon, names):
    """a batch [B,T,...] (Kimodo's output dict, leading batch dimension) gives the folder
    of _00, _01 files the C CLI gives for the same files stacked"""
    per = [kxtest.load_example(n) for n in names]
    output = {k: np.stack([p[k] for p in per]) for k in per[0]}  # as Kimodo returns it
    sk = kxtest.skeleton_of(names[0])
    st = stem("batch/" + sk)
    with Client(unix(daemon)) as c:
        paths = c.export(st, skeleton=sk, arrays=output, formats=FAMILY_FORMATS[sk])
        reply = c.last_reply
    base = os.path.basename(st)
    ext = FAMILY_FORMATS[sk][1]
    want = [p for i in range(len(names))
            for p in ("%s/%s_%02d.npz" % (st, base, i), "%s/%s_%02d.%s" % (st, base, i, ext))]
    assert sorted(paths) == sorted(want)
    assert reply["samples"] == len(names) and reply["frames"] == output["posed_joints"].shape[1]
    same_files(daemon, paths, cli_daemon,
               c_push(cli_daemon, c_args(st, skeleton=sk, formats=FAMILY_FORMATS[sk]),
                      [kxtest.example_path(n) for n in names]))


def test_all_examples_one_pipelined_connection(daemon, cli_daemon):
    """every example in one export_many on one connection: the same files as the C CLI
    pushing them one by one"""
    reqs, stems = [], []
    for name in EXAMPLES:
        sk = kxtest.skeleton_of(name)
        st = stem("many/" + name)
        stems.append((st, sk, name))
        reqs.append({"output": st, "skeleton": sk, "arrays": kxtest.load_example(name),
                     "formats": FAMILY_FORMATS[sk]})
    with Client(unix(daemon)) as c:
        results = c.export_many(reqs)
    assert len(results) == len(EXAMPLES)
    for paths, (st, sk, name) in zip(results, stems):
        assert paths == [st + ".npz", st + "." + FAMILY_FORMATS[sk][1]]
        same_files(daemon, paths, cli_daemon,
                   c_push(cli_daemon, c_args(st, skeleton=sk, formats=FAMILY_FORMATS[sk]),
                          [kxtest.example_path(name)]))


def test_converted_inputs_same_files(daemon, cli_daemon):
    """the same motion as float64, Fortran-order, big-endian and with non-array entries
    (prompt text, None) next to the arrays gives byte-identical files: conversions keep the
    values, and what cannot be sent is left out (with a warning)"""
    name = "soma-01_single_text_prompt"
    arrays = kxtest.load_example(name)
    st_c = stem("conv/c")
    c_paths = c_push(cli_daemon, c_args(st_c, skeleton="somaskel30", formats=["npz", "bvh"]),
                     [kxtest.example_path(name)])
    variants = {
        "float64": {k: (v.astype(np.float64) if v.dtype.kind == "f" else v)
                    for k, v in arrays.items()},
        "fortran": {k: np.asfortranarray(v) for k, v in arrays.items()},
        "big-endian": {k: v.astype(v.dtype.newbyteorder(">")) for k, v in arrays.items()},
        "with-extras": dict(arrays, text="A person walks", lengths=None),
    }
    with Client(unix(daemon)) as c:
        for tag, arr in variants.items():
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                paths = c.export(st_c, skeleton="somaskel30", arrays=arr,
                                 formats=["npz", "bvh"], overwrite=True)
            skipped = [str(w.message) for w in caught
                       if issubclass(w.category, kimodo_export.SkippedArrayWarning)]
            kxtest.log("variant %s: warnings %s" % (tag, skipped))
            if tag == "with-extras":
                assert len(skipped) == 1 and skipped[0].startswith("text: not sent"), skipped
            else:
                assert not skipped
            same_files(daemon, paths, cli_daemon, c_paths)


# ---- python3 -m kimodo_export against the C CLI ----------------------------------------

@pytest.mark.parametrize("names", [["soma-07_mixed_constraints"], ["g1-05_root_path"],
                                   BATCHES[0]], ids=["soma", "g1", "batch"])
def test_module_cli_push(daemon, cli_daemon, names):
    """push prints the same lines, exits 0 and writes the same files as the C CLI"""
    files = [kxtest.example_path(n) for n in names]
    sk = kxtest.skeleton_of(names[0])
    st = stem("pycli/" + sk)
    args = c_args(st, skeleton=sk, formats=FAMILY_FORMATS[sk]) + ["--fps", "25", "--id", "x1"]
    py = run_py_cli(["push", "--socket", daemon.sock_path] + args + files)
    c = run_c_cli(["push", "--socket", cli_daemon.sock_path] + args + files)
    assert (py.rc, py.out) == (c.rc, c.out) == (0, py.out)
    assert py.out, "no paths printed"
    same_files(daemon, py.lines(), cli_daemon, c.lines())
    # the same push again: the daemon's exists error, exit 2, the same message
    py = run_py_cli(["push", "--socket", daemon.sock_path] + args + files)
    c = run_c_cli(["push", "--socket", cli_daemon.sock_path] + args + files)
    assert py.rc == c.rc == 2
    assert py.err.replace("python3 -m kimodo_export", "kimodo-export") == c.err, (py.err, c.err)
    assert py.err.startswith("error: exists: ") and "--overwrite" in py.err, py.err
    assert py.out == c.out == ""


def test_module_cli_exit_status(daemon, tmp_path):
    """usage and local errors exit 1 like the C CLI's; help exits 0"""
    f = kxtest.example_path("soma-01_single_text_prompt")
    bad_npz = tmp_path / "bad.npz"
    bad_npz.write_bytes(b"not a zip")
    cases = [
        [],
        ["frobnicate"],
        ["push", "--socket", daemon.sock_path, "-o", "x", f],               # no skeleton
        ["push", "--socket", daemon.sock_path, "--skeleton", "somaskel30", f],  # no output
        ["push", "--socket", daemon.sock_path, "--skeleton", "somaskel30", "-o", "x"],
        ["push", "--skeleton", "somaskel30", "-o", "x", f],                 # no connection
        ["ping", "--socket", daemon.sock_path, "--fps", "30"],              # push-only flag
        ["ping", "--socket"],
        ["ping", "--socket", daemon.sock_path, "--bogus"],
        ["ping", "--socket", daemon.sock_path, "--timeout", "-1"],
        ["push", "--socket", daemon.sock_path, "--skeleton", "somaskel30", "-o", "x",
         "--fps", "0", f],
        ["push", "--socket", daemon.sock_path, "--skeleton", "somaskel30", "-o", "x",
         "--formats", "npz,,bvh", f],
        ["push", "--socket", daemon.sock_path, "--skeleton", "somaskel30", "-o", "x",
         str(tmp_path / "missing.npz")],
        ["push", "--socket", daemon.sock_path, "--skeleton", "somaskel30", "-o", "x",
         str(bad_npz)],
        ["push", "--socket", daemon.sock_path, "--skeleton", "somaskel30", "-o", "x",
         "--token-file", str(tmp_path / "no-token"), f],
        ["ping", "--socket", str(tmp_path / "no.sock")],
        ["stats", "--tcp", "127.0.0.1:1"],
        ["ping", "--tcp", "no-port"],
    ]
    for args in cases:
        py = run_py_cli(args)
        c = run_c_cli(args)
        assert py.rc == c.rc == 1, "%s: python exit %d, C exit %d" % (args, py.rc, c.rc)
        assert py.out == "" and py.err, args
        assert not c.err.startswith("error: ") and not py.err.startswith("error: "), \
            "a local failure printed like a daemon error: %r / %r" % (c.err, py.err)
        same = py.err.replace("python3 -m kimodo_export", "kimodo-export")
        # the commands both have: the C CLI lists more (convert is its alone)
        shared = "".join(l for l in c.err.splitlines(True)
                         if l.split()[:1] != ["convert"] or not l.startswith("  "))
        if "cannot connect" in c.err or "Try `" in c.err:
            # usage and connect failures: the C CLI's text, under this program's name
            assert same == shared, (args, py.err, c.err)
        else:  # a file the readers word differently: the same kind of message
            assert same.split(":")[:2] == c.err.split(":")[:2], (args, py.err, c.err)
    for args in (["--help"], ["help", "push"], ["push", "--help"], ["ping", "-h"],
                 ["stats", "--help"]):
        py = run_py_cli(args)
        assert py.rc == 0 and "usage:" in py.out, args


def test_module_cli_ping_stats(daemon):
    """ping prints "ok VERSION" (the C CLI's line); stats prints the counters as JSON"""
    py = run_py_cli(["ping", "--socket", daemon.sock_path])
    c = run_c_cli(["ping", "--socket", daemon.sock_path])
    assert py.rc == c.rc == 0 and py.out == c.out and py.out.startswith("ok ")
    py = run_py_cli(["stats", "--tcp", "%s:%d" % daemon.tcp])
    assert py.rc == 0
    import json
    st = json.loads(py.out)
    for key in ("requests", "errors", "bytes_in", "bytes_out", "files_written",
                "queue_depth", "workers_busy", "connections", "uptime_s"):
        assert isinstance(st[key], (int, float)), key


def test_module_cli_output_matches_c_byte_for_byte(fake_server):
    """against a fake daemon with fixed replies, ping and stats print exactly what the C
    CLI prints (stats: cJSON_Print's layout and number forms), and an ok=false reply is
    exit 2 with the same line for both"""
    from conftest import read_frame, reply_frame
    stats = (b'{"ok":true,"requests":12,"errors":0,"bytes_in":5000000000,"bytes_out":-3,'
             b'"files_written":2147483647,"queue_depth":2147483648,"workers_busy":0.1,'
             b'"connections":1e20,"uptime_s":12.000000001,"tiny":1e-7,"third":0.3333333333333333,'
             b'"neg":-1.5e-300,"s":"a\\"b\\\\c\\n\\t\\u0001\\u00e9/","n":null,"f":false,'
             b'"list":[1,2.5,"x",[],{}],"obj":{"a":{"b":[true]}},"empty":{}}')
    replies = {"ping": reply_frame({"ok": True, "version": "1.2.3-fake"}),
               "stats": reply_frame(stats)}
    failing = {"v": False}

    def handler(s):
        req = read_frame(s)
        if failing["v"]:
            s.sendall(reply_frame({"ok": False, "error": {"code": "busy", "message": "full"}}))
        else:
            s.sendall(replies[req[0]["op"]])
    srv = fake_server(handler)
    for cmd in ("ping", "stats"):
        py = run_py_cli([cmd, "--socket", srv.path])
        c = run_c_cli([cmd, "--socket", srv.path])
        assert py.rc == c.rc == 0, (py.err, c.err)
        assert py.out == c.out, "%s output differs:\n%s\n---\n%s" % (cmd, py.out, c.out)
    failing["v"] = True
    for cmd in ("ping", "stats"):
        py = run_py_cli([cmd, "--socket", srv.path])
        c = run_c_cli([cmd, "--socket", srv.path])
        assert py.rc == c.rc == 2 and py.err == c.err == "error: busy: full\n", (py.err, c.err)
