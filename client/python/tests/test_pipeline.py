"""export_many (pipelining on one connection) and connection reuse."""
import numpy as np
import pytest

import kxtest
from conftest import stem, unix

from kimodo_export import Client, ExportError

SOMA = kxtest.load_example("soma-03_full_body_keyframes")
G1 = kxtest.load_example("g1-03_full_body_keyframes")


def frames_of(d, rel):
    with np.load(d.path(rel)) as z:
        return z["posed_joints"].shape[0]


def test_export_many_100_in_order(daemon):
    """100 pipelined requests of different lengths (5 to 40 frames), SOMA and G1, as dicts
    and as tuples: 100 results in request order; each file holds its request's frame count,
    so a reply matched to the wrong request would show"""
    reqs, want = [], []
    for i in range(100):
        t = 5 + (i * 7) % 36
        st = stem("many100/%02d" % i)
        if i % 3 == 0:
            reqs.append((st, kxtest.clip(G1, t), {"skeleton": "g1skel34", "formats": ["npz"]}))
        elif i % 3 == 1:
            reqs.append({"output": st, "arrays": kxtest.clip(SOMA, t), "skeleton": "somaskel30",
                         "id": "r%d" % i})
        else:
            reqs.append((st, kxtest.clip(SOMA, t), {"model": "Kimodo-SOMA-RP-v1"}))
        want.append((st, t))
    with Client(unix(daemon)) as c:
        conn = c._conn
        results = c.export_many(reqs)
        assert c._conn is conn
    assert len(results) == 100
    for i, (paths, (st, t)) in enumerate(zip(results, want)):
        assert paths == [st + ".npz"], "request %d: %s" % (i, paths)
        assert frames_of(daemon, paths[0]) == t, "request %d: wrong file" % i
    kxtest.log("100 results in order, first %s, last %s" % (results[0], results[-1]))


def test_export_many_backpressure(daemon):
    """40 requests of 1.3 MB (52 MB in all, more than the socket buffers and the daemon's
    16 requests in flight): the client reads replies while it writes, so it cannot
    deadlock"""
    big = kxtest.load_example("soma-05_root_path")
    reqs = [(stem("bp/%02d" % i), big, {"skeleton": "somaskel30", "formats": ["npz"]})
            for i in range(40)]
    with Client(unix(daemon), timeout=120) as c:
        results = c.export_many(reqs)
    assert [r[0] for r in results] == [s + ".npz" for s, _, _ in reqs]


def test_export_many_with_failures(daemon):
    """failing requests in the middle: with return_exceptions their ExportError is in
    their place and the others are exported; without it the first failure is raised after
    every reply was read, with .index and .results"""
    st = [stem("mixed/%d" % i) for i in range(6)]
    with Client(unix(daemon)) as c:  # exports of one pipeline may run in any order
        c.export(st[4], skeleton="somaskel30", arrays=SOMA)
    bad = dict(SOMA)
    bad.pop("global_rot_mats")  # no rotations: bad_request
    reqs = [(st[0], SOMA, {"skeleton": "somaskel30"}),
            (st[1], bad, {"skeleton": "somaskel30"}),
            (st[2], SOMA, {"skeleton": "somaskel30"}),
            (st[3], SOMA, {"skeleton": "nope"}),
            (st[4], SOMA, {"skeleton": "somaskel30"}),  # exists
            (st[5], SOMA, {"skeleton": "somaskel30"})]
    with Client(unix(daemon)) as c:
        res = c.export_many(reqs, return_exceptions=True)
        codes = [r.code if isinstance(r, ExportError) else r for r in res]
        kxtest.log("results: %s" % codes)
        assert codes == [[st[0] + ".npz"], "bad_request", [st[2] + ".npz"], "unknown_skeleton",
                         "exists", [st[5] + ".npz"]]
        with pytest.raises(ExportError) as ei:
            c.export_many([(stem("m2"), SOMA, {"skeleton": "somaskel30"}),
                           (stem("m2"), SOMA, {"skeleton": "nope"}),
                           (stem("m2"), bad, {"skeleton": "somaskel30"})])
        e = ei.value
        assert e.code == "unknown_skeleton" and e.index == 1 and len(e.results) == 3
        assert isinstance(e.results[0], list) and e.results[2].code == "bad_request"
        assert c.ping()  # the connection is in step: the next reply is the ping's


def test_connection_reuse(daemon):
    """one client, many calls: one connection (the daemon's connection count does not grow,
    the client's socket stays the same)"""
    with Client(unix(daemon)) as c:
        conn = c._conn
        fd = conn.sock.fileno()
        n0 = c.stats()["connections"]
        for i in range(10):
            st = stem("reuse")
            assert c.export(st, kxtest.clip(SOMA, 5), skeleton="somaskel30") == \
                [st + ".npz"]
            assert c.ping()
        n1 = c.stats()["connections"]
        assert c._conn is conn and conn.sock.fileno() == fd
    assert n1 == n0, "connections %d -> %d" % (n0, n1)


def test_send_recv_low_level(daemon):
    """send_request/recv_reply pipeline by hand; export() refuses while replies are owed"""
    from kimodo_export import KimodoExportError
    with Client(unix(daemon)) as c:
        c.send_request({"op": "ping", "id": "a"})
        c.send_request(c.build_export(stem("ll"), skeleton="somaskel30",
                                      arrays=kxtest.clip(SOMA, 5), id="b"))
        c.send_request({"op": "stats", "id": "c"})
        with pytest.raises(KimodoExportError):
            c.ping()
        ids = [c.recv_reply().get("id") for _ in range(3)]
        assert ids == ["a", "b", "c"]
        assert c.ping()


def test_describe_and_unknown_options(daemon):
    """describe() lists the daemon's formats and options from its ping; an option the
    client does not know is refused before anything is sent, the nearest one suggested"""
    with Client(unix(daemon)) as c:
        d = c.describe()
        assert d["version"]
        names = [f["name"] for f in d["formats"]]
        assert names[:2] == ["npz", "bvh"] and "glb" in names
        bvh = [o for o in d["options"] if o["name"] == "bvh_euler"][0]
        assert bvh["type"] == "choice" and bvh["default"] == bvh["choices"][0]
        assert {o["name"] for o in d["request_options"]} >= {"fps", "complete", "overwrite"}
        n0 = c.stats()["requests"]
        with pytest.raises(TypeError, match="did you mean 'bvh_euler'"):
            c.export(stem("typo"), kxtest.clip(SOMA, 5), skeleton="somaskel30",
                     bvh_eular="continuous")
        assert c.stats()["requests"] == n0 + 1  # only the stats call itself reached it
        # the daemon refuses an unknown key too (sent through extra=)
        with pytest.raises(ExportError) as e:
            c.export(stem("typo"), kxtest.clip(SOMA, 5), skeleton="somaskel30",
                     extra={"bvh_eular": "continuous"})
        assert e.value.code == "bad_request" and "did you mean bvh_euler?" in str(e.value)
