"""Transport failures against fake servers: each gives its own exception, promptly, never a
hang. Every call runs under a watchdog (a thread joined with a limit well above the
client's timeout); the lower bound on the elapsed time checks the timeout was waited."""
import socket
import time

import numpy as np
import pytest

import kxtest
from conftest import read_frame, reply_frame, watchdog

from kimodo_export import (Client, ConnectFailedError, ConnectionClosedError,
                           DaemonTimeoutError, ExportError, KimodoExportError, ProtocolError)

SOMA = kxtest.clip(kxtest.load_example("soma-01_single_text_prompt"), 10)
LIMIT = 30.0  # the watchdog: far above every timeout used here


def big_arrays(mb):
    n = (mb << 20) // (30 * 9 * 4)
    return {"global_rot_mats": np.zeros((n, 30, 3, 3), np.float32)}


def drain_forever(s):
    while s.recv(1 << 20):
        pass


def expect_raises(kind, fn, min_elapsed=0.0):
    result, elapsed = watchdog(fn, LIMIT)
    kxtest.log("%s after %.2fs: %r" % (type(result).__name__, elapsed, result))
    assert isinstance(result, kind), "expected %s, got %r" % (kind.__name__, result)
    assert isinstance(result, KimodoExportError)
    assert elapsed >= min_elapsed, "returned after %.2fs, before the timeout" % elapsed
    return result


def test_timeout_no_reply(fake_server):
    """a server that reads requests and never answers: DaemonTimeoutError (a
    TimeoutError) after the client's timeout, and the connection is dropped"""
    srv = fake_server(drain_forever)
    c = Client(srv.address, timeout=1.0)
    e = expect_raises(DaemonTimeoutError, c.ping, min_elapsed=0.9)
    assert isinstance(e, TimeoutError) and "timed out" in str(e)
    assert not c.connected
    expect_raises(DaemonTimeoutError, lambda: c.export("x", skeleton="somaskel30",
                                                       arrays=SOMA), min_elapsed=0.9)
    e = expect_raises(DaemonTimeoutError, lambda: c.export_many(
        [("a", SOMA, {"skeleton": "somaskel30"}), ("b", SOMA, {"skeleton": "somaskel30"})]),
        min_elapsed=0.9)
    assert e.index == 0 and all(isinstance(r, DaemonTimeoutError) for r in e.results)
    c.close()


def test_timeout_not_reading(fake_server):
    """a server that accepts and never reads: the write of a 64 MB export stalls, and
    DaemonTimeoutError comes after the timeout, not a hang"""
    srv = fake_server(lambda s: time.sleep(LIMIT * 2))
    c = Client(srv.address, timeout=1.0)
    e = expect_raises(DaemonTimeoutError, lambda: c.export("x", skeleton="somaskel30",
                                                           arrays=big_arrays(64)),
                      min_elapsed=0.9)
    assert "not reading" in str(e)
    c.close()


def test_closed_after_request(fake_server):
    """a server that reads the request and closes: ConnectionClosedError (a
    ConnectionError)"""
    srv = fake_server(lambda s: (read_frame(s), s.close()))
    c = Client(srv.address, timeout=20)
    e = expect_raises(ConnectionClosedError, c.ping)
    assert isinstance(e, ConnectionError) and "closed" in str(e)
    expect_raises(ConnectionClosedError, lambda: c.export("x", skeleton="somaskel30",
                                                          arrays=SOMA))
    c.close()


def test_closed_mid_reply(fake_server):
    """half a reply, then the server closes: ConnectionClosedError saying so"""
    half = reply_frame({"ok": True, "version": "9"})[:20]
    srv = fake_server(lambda s: (read_frame(s), s.sendall(half), s.close()))
    c = Client(srv.address, timeout=20)
    e = expect_raises(ConnectionClosedError, c.ping)
    assert "into a reply" in str(e)


def test_closed_while_writing(fake_server):
    """a server that closes at once, while a 64 MB export is being written: a broken pipe
    with no reply behind it is ConnectionClosedError"""
    srv = fake_server(lambda s: s.close())
    c = Client(srv.address, timeout=20)
    expect_raises(ConnectionClosedError, lambda: c.export("x", skeleton="somaskel30",
                                                          arrays=big_arrays(64)))


def test_export_many_server_closes_midway(fake_server):
    """a server that answers two requests and closes: the first two results are paths,
    the rest ConnectionClosedError; no hang"""
    def handler(s):
        for i in range(2):
            hdr, _ = read_frame(s)
            s.sendall(reply_frame({"ok": True, "paths": [hdr["output"] + ".npz"]}))
        s.close()
    srv = fake_server(handler)
    c = Client(srv.address, timeout=20)
    reqs = [("s%d" % i, SOMA, {"skeleton": "somaskel30"}) for i in range(5)]
    res, _ = watchdog(lambda: c.export_many(reqs, return_exceptions=True), LIMIT)
    kxtest.log("results: %r" % res)
    assert res[:2] == [["s0.npz"], ["s1.npz"]]
    assert all(isinstance(r, ConnectionClosedError) for r in res[2:]), res


def test_not_kxp1(fake_server):
    """a server that answers something else (HTTP): ProtocolError"""
    srv = fake_server(lambda s: (s.recv(100), s.sendall(b"HTTP/1.1 400 Bad Request\r\n\r\n")))
    c = Client(srv.address, timeout=20)
    e = expect_raises(ProtocolError, c.ping)
    assert "magic" in str(e)


def test_unknown_code_and_keys(fake_server):
    """a code from a newer daemon is still an ExportError with that code; unknown reply
    keys are ignored"""
    replies = iter([
        {"ok": False, "id": "n", "error": {"code": "from_a_newer_daemon", "message": "m"}},
        {"ok": True, "paths": ["a.npz"], "samples": 1, "frames": 10, "elapsed_ms": 1.0,
         "new_key": {"x": [1, 2]}},
    ])

    def handler(s):
        while read_frame(s) is not None:
            s.sendall(reply_frame(next(replies)))
    srv = fake_server(handler)
    with Client(srv.address, timeout=20) as c:
        with pytest.raises(ExportError) as ei:
            c.export("a", skeleton="somaskel30", arrays=SOMA, id="n")
        assert ei.value.code == "from_a_newer_daemon" and ei.value.id == "n"
        assert c.export("a", skeleton="somaskel30", arrays=SOMA) == ["a.npz"]
        assert c.last_reply["frames"] == 10


def test_closed_idle_connection_is_replaced(fake_server):
    """a server that answers one ping per connection and closes it (as the daemon does
    with an idle connection): the next call opens a new connection instead of failing"""
    def handler(s):
        read_frame(s)
        s.sendall(reply_frame({"ok": True, "version": "fake"}))
        s.close()
    srv = fake_server(handler)
    with Client(srv.address, timeout=20) as c:
        assert c.ping() == "fake"
        for _ in range(3):
            time.sleep(0.05)  # let the close arrive (not needed for correctness)
            r, _ = watchdog(c.ping, LIMIT)
            assert r == "fake", r
    assert len(srv.conns) == 4


def test_connect_failures(tmp_path):
    """no socket file, a refused TCP port, an unresolvable host: ConnectFailedError at
    once; a malformed address: InvalidRequestError when the Client is made"""
    from kimodo_export import InvalidRequestError
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nobody listens there now
    for addr in ("unix:" + str(tmp_path / "none.sock"), "tcp:127.0.0.1:%d" % port,
                 "tcp:no-such-host.invalid:1"):
        e = expect_raises(ConnectFailedError, lambda: Client(addr, timeout=10).ping())
        assert isinstance(e, ConnectionError) and "connect" in str(e)
    for addr in ("", "http://x", "tcp:host", "unix:", "tcp:[::1]x"):
        with pytest.raises(InvalidRequestError):
            Client(addr)
    with pytest.raises(ValueError):
        Client("unix:/x", timeout=0)


def test_tls_arguments(tmp_path, fake_server):
    """tls: "tls:HOST:PORT" parses (and is refused without a port), tls= takes True or an
    SSLContext and nothing else, a Unix socket takes no TLS, and a plaintext server on the
    other end fails the handshake as ConnectFailedError, promptly"""
    import ssl
    from kimodo_export import InvalidRequestError
    from kimodo_export.transport import parse_address
    assert parse_address("tls:localhost:7341") == ("tls", "localhost", "7341")
    assert parse_address("tls:[::1]:7341") == ("tls", "::1", "7341")
    for addr in ("tls:host", "tls:"):
        with pytest.raises(InvalidRequestError):
            Client(addr)
    for bad in ("yes", 1, object()):
        with pytest.raises(InvalidRequestError):
            Client("tcp:127.0.0.1:1", tls=bad)
    Client("tcp:127.0.0.1:1", tls=ssl.create_default_context())  # accepted, not connected
    srv = fake_server(lambda s: s.sendall(b"KXP1" + b"\0" * 12))
    with pytest.raises(InvalidRequestError):
        Client("unix:" + srv.path, tls=True).ping()
    lst = socket.socket()
    lst.bind(("127.0.0.1", 0))
    lst.listen(1)

    def plain():
        c, _ = lst.accept()
        c.recv(4096)
        c.sendall(b"KXP1" + b"\0" * 12)  # not a TLS record
        c.close()
    import threading
    t = threading.Thread(target=plain)
    t.start()
    e = expect_raises(ConnectFailedError,
                      lambda: Client("tls:127.0.0.1:%d" % lst.getsockname()[1], timeout=10).ping())
    assert "tls" in str(e) and "handshake" in str(e), e
    t.join(LIMIT)
    lst.close()
