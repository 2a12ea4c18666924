"""Every error code the daemon produces (PROTOCOL.md section 8, proto/kxp.h kx_code)
surfaces as ExportError with that code, through the client's own calls where the client
can build the request at all. Codes that close the connection (bad_frame, too_large,
busy, shutting_down) are followed by a call that must work on a new connection; after the
others the same connection serves the next request.

`internal` (a bug or out of memory in the daemon) cannot be caused from a client; a fake
server sending it shows that the client surfaces it like any other code (test_transport.py
also sends a code from a newer daemon)."""
import os
import resource
import socket
import subprocess

import numpy as np
import pytest

import kxtest
from conftest import reply_frame, stem, unix, tcp

from kimodo_export import (Client, ConnectionClosedError, ExportError, InvalidRequestError,
                           check_reply, read_token_file)

SOMA = kxtest.clip(kxtest.load_example("soma-01_single_text_prompt"), 10)
G1 = kxtest.clip(kxtest.load_example("g1-01_single_text_prompt"), 10)


def soma(**changes):
    a = dict(SOMA)
    for k, v in changes.items():
        if v is None:
            a.pop(k)
        else:
            a[k] = v
    return a


def expect(code, fn, field=None):
    with pytest.raises(ExportError) as ei:
        fn()
    e = ei.value
    kxtest.log("%s -> ExportError(%r, %r)" % (code, e.code, e.message))
    assert e.code == code, "expected %s, got %s: %s" % (code, e.code, e.message)
    assert isinstance(e.message, str) and e.message
    if field is not None:
        assert field in e.message, "message %r does not name %s" % (e.message, field)
    assert e.reply.get("ok") is False
    return e


def still_serves(c, conn_before=None):
    """The client serves a good export next (on the same connection when given)."""
    st = stem("good")
    assert c.export(st, skeleton="somaskel30", arrays=SOMA, formats=["npz"]) == [st + ".npz"]
    if conn_before is not None:
        assert c._conn is conn_before, "the connection was replaced after a request error"


def request_error(daemon, code, field, **kw):
    with Client(unix(daemon)) as c:
        conn = c._conn
        args = dict(skeleton="somaskel30", arrays=SOMA, formats=["npz"])
        args.update(kw)
        output = args.pop("output", stem("bad"))
        before = kxtest.snapshot(daemon.root)
        expect(code, lambda: c.export(output, **args), field)
        assert not kxtest.tree_diff(before, kxtest.snapshot(daemon.root)), \
            "a failed request changed the output root"
        still_serves(c, conn)


# ---- request errors: the connection stays open ------------------------------------------

def test_bad_json(daemon):
    """raw header bytes that are not JSON (send_request with bytes)"""
    with Client(unix(daemon)) as c:
        conn = c._conn
        c.send_request(b'{"op": "ping",')
        expect("bad_json", lambda: check_reply(c.recv_reply()))
        still_serves(c, conn)


def test_bad_request_no_rotations(daemon):
    request_error(daemon, "bad_request", "rot",
                  arrays=soma(global_rot_mats=None))


def test_bad_request_no_skeleton(daemon):
    request_error(daemon, "bad_request", "skeleton", skeleton=None)


def test_bad_request_model_disagrees(daemon):
    request_error(daemon, "bad_request", "model", model="Kimodo-G1-SEED-v1")


def test_bad_request_g1_projection(daemon):
    request_error(daemon, "bad_request", "g1_projection", g1_projection="best")


def test_unknown_op(daemon):
    with Client(unix(daemon)) as c:
        conn = c._conn
        c.send_request({"op": "frobnicate", "id": "u1"})
        e = expect("unknown_op", lambda: check_reply(c.recv_reply()))
        assert e.id == "u1"
        still_serves(c, conn)


def test_unknown_skeleton(daemon):
    request_error(daemon, "unknown_skeleton", "skeleton", skeleton="somaskel99")


def test_unknown_skeleton_model(daemon):
    request_error(daemon, "unknown_skeleton", "model", skeleton=None, model="Kimodo-XYZ-v1")


def test_bad_shape_joints(daemon):
    request_error(daemon, "bad_shape", "posed_joints",
                  arrays=soma(posed_joints=np.zeros((10, 31, 3), np.float32)))


def test_bad_shape_batch_disagrees(daemon):
    request_error(daemon, "bad_shape", "foot_contacts",
                  arrays=soma(foot_contacts=np.zeros((2, 10, 4), bool)))


def test_bad_dtype(daemon):
    request_error(daemon, "bad_dtype", "foot_contacts",
                  arrays=soma(foot_contacts=SOMA["foot_contacts"].astype(np.float32)))


def test_bad_values_nan(daemon):
    p = SOMA["posed_joints"].copy()
    p[3, 2, 1] = np.nan
    request_error(daemon, "bad_values", "posed_joints", arrays=soma(posed_joints=p))


def test_bad_values_not_rotation(daemon):
    g = SOMA["global_rot_mats"].copy()
    g[4, 5] *= 2.0
    request_error(daemon, "bad_values", "global_rot_mats", arrays=soma(global_rot_mats=g))


def test_unsupported_format(daemon):
    request_error(daemon, "unsupported_format", "obj", formats=["npz", "obj"])


def test_unsupported_format_for_skeleton(daemon):
    request_error(daemon, "unsupported_format", "bvh", skeleton="g1skel34", arrays=G1,
                  formats=["bvh"])


def test_bad_path(daemon):
    request_error(daemon, "bad_path", "output", output="../outside")


def test_bad_path_absolute(daemon):
    request_error(daemon, "bad_path", "output", output="/etc/x")


def test_exists(daemon):
    with Client(unix(daemon)) as c:
        conn = c._conn
        st = stem("exists")
        assert c.export(st, skeleton="somaskel30", arrays=SOMA) == [st + ".npz"]
        expect("exists", lambda: c.export(st, skeleton="somaskel30", arrays=SOMA), st)
        assert c.export(st, skeleton="somaskel30", arrays=SOMA, overwrite=True) == [st + ".npz"]
        still_serves(c, conn)


def test_unauthorized(fresh_daemon):
    """a daemon with --token-file: exports without or with a wrong token are unauthorized;
    ping and stats need none; the right token (Client(token=...) or per call) works"""
    d = fresh_daemon(token="s3cret-token", tcp=True)
    with Client(unix(d)) as c:
        expect("unauthorized", lambda: c.export(stem("tok"), skeleton="somaskel30",
                                                arrays=SOMA), "token")
        expect("unauthorized", lambda: c.export(stem("tok"), skeleton="somaskel30",
                                                arrays=SOMA, token="wrong"), "token")
        assert c.ping()
        st = stem("tok")
        assert c.export(st, skeleton="somaskel30", arrays=SOMA, token="s3cret-token") == \
            [st + ".npz"]
    with Client(tcp(d), token="s3cret-token") as c:
        st = stem("tok")
        assert c.export(st, skeleton="somaskel30", arrays=SOMA) == [st + ".npz"]
    assert read_token_file(d.token_file) == "s3cret-token"


def test_io_error(fresh_daemon, monkeypatch):
    """a daemon that cannot write (RLIMIT_FSIZE of 256 KiB: a write past it is EFBIG, the
    daemon ignores SIGXFSZ; a read-only folder would not stop root, which the suite runs
    as): io_error, and nothing is left behind; small files still work"""
    real_popen = subprocess.Popen

    def limited(*a, **kw):
        def lower():
            resource.setrlimit(resource.RLIMIT_FSIZE, (256 << 10, 256 << 10))
        kw["preexec_fn"] = lower
        return real_popen(*a, **kw)

    monkeypatch.setattr(kxtest.subprocess, "Popen", limited)
    d = fresh_daemon()
    monkeypatch.setattr(kxtest.subprocess, "Popen", real_popen)
    big = kxtest.load_example("soma-05_root_path")  # ~1.7 MB as a 77-joint NPZ
    with Client(unix(d)) as c:
        conn = c._conn
        st = stem("io")
        expect("io_error", lambda: c.export(st, skeleton="somaskel30", arrays=big,
                                            formats=["npz"]), os.path.basename(st))
        assert kxtest.snapshot(d.root).keys() <= {"io/"}, kxtest.snapshot(d.root)
        st = stem("io")
        assert c.export(st, skeleton="somaskel30", arrays=SOMA, formats=["npz"]) == \
            [st + ".npz"]
        assert c._conn is conn


# ---- errors that close the connection ----------------------------------------------------

def test_bad_frame(daemon):
    """header_len 0 (raw bytes b"" as the header) is bad_frame and the daemon closes the
    connection; the next call opens a new one. (Bad magic cannot come from this client:
    it always writes "KXP1".)"""
    with Client(unix(daemon)) as c:
        conn = c._conn
        c.send_request(b"")
        expect("bad_frame", lambda: check_reply(c.recv_reply()), "header_len")
        assert c.ping()
        assert c._conn is not conn, "the closed connection was reused"
        still_serves(c)


@pytest.mark.parametrize("transport", ["unix", "tcp"])
def test_too_large(fresh_daemon, transport):
    """a payload over --max-payload: too_large while the client is still writing (the
    daemon closes mid-request); the reply, not a broken pipe, is what the caller gets"""
    d = fresh_daemon(tcp=True, args=["--max-payload", "64K"])
    big = kxtest.load_example("soma-05_root_path")  # 1.3 MB payload
    with Client(unix(d) if transport == "unix" else tcp(d)) as c:
        expect("too_large", lambda: c.export(stem("big"), skeleton="somaskel30", arrays=big),
               "payload_len")
        still_serves(c)  # a new connection
    with Client(unix(d)) as c:  # and in a pipeline: the requests before it are served
        res = c.export_many([(stem("tl"), SOMA, {"skeleton": "somaskel30"}),
                             (stem("tl"), big, {"skeleton": "somaskel30"}),
                             (stem("tl"), SOMA, {"skeleton": "somaskel30"})],
                            return_exceptions=True)
        kxtest.log("pipeline around a too_large: %s" % res)
        assert isinstance(res[0], list) and len(res[0]) == 1
        assert isinstance(res[1], ExportError) and res[1].code == "too_large"
        assert isinstance(res[2], ConnectionClosedError)


def test_busy(fresh_daemon):
    """--max-connections 1: while one client holds the connection, another gets busy (for
    a ping, and for an export whose payload it is still writing when the daemon closes)"""
    d = fresh_daemon(args=["--max-connections", "1"])
    with Client(unix(d)) as holder:
        assert holder.ping()  # accepted and served: it holds the only slot
        other = Client(unix(d), timeout=30)
        expect("busy", other.ping)
        expect("busy", lambda: other.export(stem("busy"), skeleton="somaskel30",
                                            arrays=kxtest.load_example("soma-05_root_path")))
        other.close()
        assert holder.ping()
    with Client(unix(d)) as c:  # the slot is free again
        still_serves(c)


def test_shutting_down(fresh_daemon):
    """after SIGTERM, a connection still owed a reply gets that reply, then shutting_down
    (echoing its id) for the client's export sent after the signal, and is closed. The owed
    request is a ping whose first 10 bytes were sent before the signal; the rest goes in one
    write with the export the client built, so that the export reaches the daemon while the
    connection is still owed a reply (once nothing is owed, the daemon closes it at once).
    Idle connections closing show the daemon has gone through its connections."""
    d = fresh_daemon(args=["--grace", "600"])

    def served_idle():
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.settimeout(60)
        s.connect(d.sock_path)
        s.sendall(reply_frame({"op": "ping"}))  # a ping frame is framed like a reply
        assert s.recv(1 << 16)[:4] == b"KXP1"  # served: a live connection
        return s

    # idle connections opened before and after the client's: once both are closed, the
    # daemon has been through every connection, whichever way round it walks them
    idle = [served_idle()]
    with Client(unix(d)) as c:
        assert c.ping()
        idle.append(served_idle())
        owed = reply_frame({"op": "ping", "id": "owed"})
        c._conn.send([owed[:10]])
        d.terminate()
        for s in idle:
            assert s.recv(1) == b"", "an idle connection was not closed"
            s.close()
        late = c.build_export(stem("late"), skeleton="somaskel30", arrays=SOMA, id="late")
        c._conn.send([owed[10:]] + late.buffers())
        c._outstanding += 2
        r = c.recv_reply()
        assert r.get("ok") is True and r.get("id") == "owed", r
        e = expect("shutting_down", lambda: check_reply(c.recv_reply()))
        assert e.id == "late"
        assert not c.connected, "the connection is not closed after shutting_down"
    assert d.wait(60) == 0
    d.logf.close()
    d.cleanup()


def test_internal_from_fake_server(fake_server):
    """internal cannot be caused from outside (a daemon bug or out of memory): a fake
    server sends it, and the client raises ExportError("internal") with the message"""
    def handler(s):
        s.recv(1 << 16)
        s.sendall(reply_frame({"ok": False, "error": {"code": "internal",
                                                      "message": "out of memory"}}))
    srv = fake_server(handler)
    with Client(srv.address, timeout=10) as c:
        e = expect("internal", lambda: c.export("x", skeleton="somaskel30", arrays=SOMA))
        assert e.message == "out of memory"


# ---- refused before sending ----------------------------------------------------------------

def test_local_errors_send_nothing(daemon):
    """what the protocol cannot carry is InvalidRequestError (a ValueError) with the code
    the daemon would give, raised before anything is sent"""
    with Client(unix(daemon)) as c:
        before = c.stats()["requests"]
    with Client(unix(daemon)) as c:
        cases = [
            ("bad_shape", dict(arrays=soma(extra=np.float32(3.0)))),       # 0-d array
            ("bad_shape", dict(arrays=soma(extra=np.zeros((1,) * 9, np.float32)))),
            ("bad_request", dict(fps=float("nan"))),
            ("bad_request", dict(fps="30")),
            ("bad_request", dict(formats=["npz", 3])),
            ("bad_values", dict(betas=[1.0, float("inf")])),
        ]
        for code, kw in cases:
            args = dict(skeleton="somaskel30", arrays=SOMA)
            args.update(kw)
            with pytest.raises(InvalidRequestError) as ei:
                c.export("local/x", **args)
            kxtest.log("%s -> %s" % (sorted(kw), ei.value))
            assert ei.value.code == code
            assert isinstance(ei.value, ValueError)
        with pytest.raises(TypeError):
            c.export("local/x", skeleton="somaskel30", arrays=SOMA, csv_headers=True)
        assert not c.connected or c._outstanding == 0
        after = c.stats()["requests"]
    assert after == before + 1, "requests reached the daemon: %d -> %d" % (before, after)
