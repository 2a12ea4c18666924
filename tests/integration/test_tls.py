"""TLS on the daemon's TCP listeners (--tls-cert, --tls-key, --tls-client-ca) against real
clients: kimodo-export (push, push --each, ping, stats), the Python client, `openssl
s_client`, Python's ssl module. Certificates are made here with `openssl req` and `openssl
x509`: a CA, a server certificate for localhost, a second one for the reload, a client
certificate, an expired one, and a CA and client certificate nobody trusts.

Over TLS the files are the bytes a Unix socket gives; a plaintext client on the TLS port
gets no reply; a client trusting another CA refuses the daemon; with --tls-client-ca a
client without a certificate, with an expired one or one of another CA is refused at the
handshake and nothing is written; SIGHUP swaps the certificate for new connections while
open ones go on; non-loopback TCP without TLS is refused (exit 2) unless --insecure-tcp;
hundreds of handshakes and half-open ones held for --frame-timeout leave the daemon serving
(run it under the ASan build for the leak check at exit)."""
import os
import shutil
import signal
import socket
import ssl
import subprocess
import sys
import tempfile
import threading
import time

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_tls")
sys.path.insert(0, os.path.join(kxtest.SOURCE, "client", "python", "src"))
from kimodo_export import Client, ConnectFailedError, KimodoExportError  # noqa: E402

OPENSSL = shutil.which("openssl")
SOMA = "soma-01_single_text_prompt"


# ---- certificates ------------------------------------------------------------------------

class Certs:
    """Every certificate the tests use, in one temporary folder (EC P-256 keys: quick)."""

    def __init__(self):
        self.dir = tempfile.mkdtemp(prefix="kx-tls-")
        self.ca = self.make_ca("ca", "/CN=kx test CA")
        self.other_ca = self.make_ca("other-ca", "/CN=kx other CA")
        self.server = self.issue("server", "/CN=localhost/O=first", self.ca, server=True)
        self.server2 = self.issue("server2", "/CN=localhost/O=second", self.ca, server=True)
        self.client = self.issue("client", "/CN=gen1/O=studio", self.ca)
        self.expired = self.issue("expired", "/CN=gen-old/O=studio", self.ca, days=-1)
        self.stranger = self.issue("stranger", "/CN=gen-x/O=elsewhere", self.other_ca)

    def path(self, name):
        return os.path.join(self.dir, name)

    def run(self, args):
        p = subprocess.run([OPENSSL] + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           cwd=self.dir)
        if p.returncode != 0:
            raise kxtest.Failure("openssl %s: %s" % (" ".join(args), p.stderr.decode()))

    def make_ca(self, name, subject):
        self.run(["req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
                  "-nodes", "-keyout", name + ".key", "-out", name + ".pem", "-days", "2",
                  "-subj", subject])
        return name

    def issue(self, name, subject, ca, server=False, days=2):
        """(cert, key) signed by ca; days -1 gives a certificate already expired."""
        self.run(["req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
                  "-keyout", name + ".key", "-out", name + ".csr", "-subj", subject])
        ext = self.path(name + ".ext")
        with open(ext, "w") as f:
            f.write("subjectAltName=DNS:localhost,IP:127.0.0.1\n" if server else
                    "extendedKeyUsage=clientAuth\n")
        self.run(["x509", "-req", "-in", name + ".csr", "-CA", ca + ".pem", "-CAkey",
                  ca + ".key", "-CAcreateserial", "-out", name + ".pem", "-days", str(days),
                  "-extfile", ext])
        os.chmod(self.path(name + ".key"), 0o600)
        return self.path(name + ".pem"), self.path(name + ".key")

    def context(self, ca="ca", cert=None):
        """A client SSLContext trusting ca, showing cert (a (cert, key) pair) if given."""
        ctx = ssl.create_default_context(cafile=self.path(ca + ".pem"))
        if cert is not None:
            ctx.load_cert_chain(*cert)
        return ctx


CERTS = None


def certs():
    global CERTS
    if OPENSSL is None:
        kxtest.skip("no openssl command")
    if CERTS is None:
        CERTS = Certs()
    return CERTS


def tls_daemon(c, extra=(), cert=None, **kw):
    """A daemon with TCP on 127.0.0.1 over TLS; cert: (cert, key) files (c.server's)."""
    crt, key = cert or c.server
    port = kxtest.free_tcp_port()
    d = kxtest.Daemon(args=["--tcp", "127.0.0.1:%d" % port, "--tls-cert", crt, "--tls-key", key]
                      + list(extra), **kw)
    d.tls_port = port
    d.addr = "127.0.0.1:%d" % port
    return d


class TlsConn(kxtest.Conn):
    """kxtest's raw KXP1 connection over Python's ssl (server name localhost)."""

    def __init__(self, port, ctx, timeout=30.0):
        raw = socket.create_connection(("127.0.0.1", port), timeout=timeout)
        self.sock = ctx.wrap_socket(raw, server_hostname="localhost")
        self.peer = "tls:127.0.0.1:%d" % port
        self.buf = b""

    def subject(self):
        return dict(x[0] for x in self.sock.getpeercert()["subject"])


def cli_tls(d, c, *args, ca="ca"):
    return kxtest.run_cli(list(args[:1]) + ["--tcp", "tls:" + d.addr, "--tls-ca",
                                            c.path(ca + ".pem")] + list(args[1:]))


def same_bytes(d, a, b):
    with open(d.path(a), "rb") as f, open(d.path(b), "rb") as g:
        x, y = f.read(), g.read()
    check(x == y and len(x) > 0, "%s (%d bytes) and %s (%d bytes) differ", a, len(x), b, len(y))


def written(d):
    return kxtest.output_files(d.root) if os.path.isdir(d.root) else []


# ---- the same files ----------------------------------------------------------------------

@R.test
def test_same_files_as_unix():
    """push, push --each, ping, stats and the Python client over TLS: the same files as over
    the Unix socket, and ping/stats answer"""
    c = certs()
    f = kxtest.example_path(SOMA)
    with tls_daemon(c) as d:
        args = ["--skeleton", "somaskel30", "--formats", "npz,bvh", f]
        u = kxtest.run_cli(["push", "--socket", d.sock_path, "-o", "unix/one"] + args)
        t = cli_tls(d, c, "push", "-o", "tls/one", *args)
        check(u.rc == 0 and t.rc == 0, "push: unix %d (%s), tls %d (%s)", u.rc, u.err, t.rc, t.err)
        check_equal(t.lines(), ["tls/one.npz", "tls/one.bvh"], "paths over TLS")
        for ext in ("npz", "bvh"):
            same_bytes(d, "unix/one." + ext, "tls/one." + ext)
        tmp = tempfile.mkdtemp()
        names = [n for n in kxtest.examples() if n.startswith(("soma-0", "g1-0"))][:4]
        for n in names:
            shutil.copy(kxtest.example_path(n), os.path.join(tmp, n + ".npz"))
        u = kxtest.run_cli(["push", "--socket", d.sock_path, "--each", "-o", "unix/each", tmp])
        t = cli_tls(d, c, "push", "--each", "-o", "tls/each", tmp)
        check(u.rc == 0 and t.rc == 0, "push --each: unix %d, tls %d: %s", u.rc, t.rc, t.err)
        tl = sorted(t.lines())
        check_equal(tl, sorted(p.replace("unix/", "tls/") for p in u.lines()), "--each paths")
        check(len(tl) >= len(names), "push --each wrote %s", tl)
        for p in tl:
            same_bytes(d, p.replace("tls/", "unix/"), p)
        shutil.rmtree(tmp)
        p = cli_tls(d, c, "ping")
        check(p.rc == 0 and p.out.startswith("ok "), "ping over TLS: %d %r", p.rc, p.out)
        s = cli_tls(d, c, "stats")
        check(s.rc == 0 and '"requests"' in s.out, "stats over TLS: %d %r", s.rc, s.out)
        env = dict(os.environ, KIMODO_EXPORTD_SOCKET="tls:" + d.addr)
        r = subprocess.run([kxtest.CLI, "ping", "--tls-ca", c.path("ca.pem")], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        check(r.returncode == 0, "ping with $KIMODO_EXPORTD_SOCKET=tls:...: %s", r.stderr)
        arrays = kxtest.load_example(SOMA)
        with Client("unix:" + d.sock_path) as cl:
            pu = cl.export("py/unix", skeleton="somaskel30", arrays=arrays, formats=["npz", "bvh"])
        with Client("tls:" + d.addr.replace("127.0.0.1", "localhost"), tls=c.context()) as cl:
            check(cl.ping(), "Python ping over TLS")
            pt = cl.export("py/tls", skeleton="somaskel30", arrays=arrays, formats=["npz", "bvh"])
            check("requests" in cl.stats(), "Python stats over TLS")
        check_equal(len(pt), 2, "Python paths over TLS")
        for a, b in zip(pu, pt):
            same_bytes(d, a, b)
        for a in pt:
            same_bytes(d, a, a.replace("py/tls", "tls/one"))
        log("over TLS: push, push --each (%d files), ping, stats, Python: same bytes" % len(tl))


@R.test
def test_openssl_s_client_ping():
    """`openssl s_client` completes a handshake (verifying the daemon's certificate for
    localhost) and gets a KXP1 reply to a ping frame"""
    c = certs()
    with tls_daemon(c) as d:
        p = subprocess.Popen([OPENSSL, "s_client", "-connect", d.addr, "-servername", "localhost",
                              "-verify_hostname", "localhost", "-CAfile", c.path("ca.pem"),
                              "-verify_return_error", "-quiet"],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            p.stdin.write(kxtest.pack_frame({"op": "ping", "id": "s_client"}))
            p.stdin.flush()
            timer = threading.Timer(30, p.kill)
            timer.start()
            prefix = p.stdout.read(16)
            check(prefix[:4] == kxtest.MAGIC, "s_client got %r, not a KXP1 reply", prefix)
            hlen = int.from_bytes(prefix[4:8], "little")
            import json
            reply = json.loads(p.stdout.read(hlen))
            timer.cancel()
        finally:
            p.kill()
            err = p.communicate()[1].decode("utf-8", "replace")
        log("s_client: %s" % reply)
        check(reply.get("ok") is True and reply.get("id") == "s_client", "reply %s", reply)
        check("verify return:1" in err and "verify error" not in err, "s_client: %s", err)


@R.test
def test_pipelined_backpressure_errors_shutdown():
    """over TLS with --max-outstanding 1: 12 pipelined exports of a 4x-tiled clip (reading
    pauses and resumes with bytes waiting in the TLS layer) write what the Unix socket
    writes; a header over --max-header is answered too_large before the close (the lingering
    close over TLS); an idle TLS connection does not hold up SIGTERM (no grace-period close)"""
    c = certs()
    base = kxtest.load_example(SOMA)
    import numpy as np
    arrays = {k: np.ascontiguousarray(np.concatenate([v] * 4)) for k, v in base.items()}
    reqs = [("pipe/%02d" % i, arrays, {"skeleton": "somaskel30", "formats": ["npz", "bvh"]})
            for i in range(12)]
    d = tls_daemon(c, ["--max-outstanding", "1", "--max-header", "4096"]).start()
    try:
        with Client("tls:localhost:%d" % d.tls_port, tls=c.context()) as cl:
            pt = cl.export_many(reqs)
        with Client("unix:" + d.sock_path) as cl:
            pu = cl.export_many([("u" + o, a, k) for o, a, k in reqs])
        check_equal(len(pt), 12, "replies over TLS")
        for a, b in zip(pt, pu):
            check_equal(len(a), 2, "paths of one request")
            for x, y in zip(a, b):
                same_bytes(d, x, y)
        with TlsConn(d.tls_port, c.context()) as t:
            r = t.request({"op": "ping", "pad": "x" * 8000})
            code, msg = kxtest.reply_error(r)
            log("a 8 KB header over TLS: %s %s" % (code, msg))
            check_equal(code, "too_large", "code for a header over --max-header")
            check(t.is_closed(), "the connection stayed open after the frame error")
        idle = TlsConn(d.tls_port, c.context())
        check_equal(idle.request({"op": "ping"}).get("ok"), True, "ping on the idle connection")
        d.terminate()
        check_equal(d.wait(), 0, "exit status after SIGTERM")
        idle.close()
        text = d.log()
        check("stopped" in text, "no 'stopped' line: %s", text[-500:])
        check("grace period over" not in text, "SIGTERM waited for the idle TLS connection")
        d.cleanup()
        log("12 pipelined 600-frame exports over TLS: same bytes; too_large delivered; "
            "idle connection closed at SIGTERM")
    finally:
        d.kill()


# ---- refusals ------------------------------------------------------------------------------

@R.test
def test_plaintext_client_gets_no_reply():
    """a plaintext KXP1 ping on the TLS port gets no KXP1 reply (the connection ends); the
    daemon logs the failed handshake and goes on serving"""
    c = certs()
    with tls_daemon(c) as d:
        s = socket.create_connection(("127.0.0.1", d.tls_port), timeout=30)
        s.sendall(kxtest.pack_frame({"op": "ping"}))
        got = b""
        try:
            while True:
                chunk = s.recv(4096)
                if not chunk:
                    break
                got += chunk
        except ConnectionResetError:
            pass
        s.close()
        log("plaintext client got %d bytes: %r" % (len(got), got[:16]))
        check(kxtest.MAGIC not in got, "a plaintext client got a KXP1 reply: %r", got)
        check("TLS handshake failed" in d.log(), "no log line for the failed handshake")
        check_equal(d.ping().get("ok"), True, "Unix ping after the plaintext client")
        with TlsConn(d.tls_port, c.context()) as t:
            check_equal(t.request({"op": "ping"}).get("ok"), True, "TLS ping after it")


@R.test
def test_client_trusting_another_ca_refuses():
    """kimodo-export and the Python client trusting another CA refuse the daemon's
    certificate (exit 1, naming the certificate); the system store does not know our CA"""
    c = certs()
    with tls_daemon(c) as d:
        r = cli_tls(d, c, "ping", ca="other-ca")
        check(r.rc == 1 and "certificate" in r.err, "other CA: exit %d %r", r.rc, r.err)
        r = kxtest.run_cli(["ping", "--tcp", d.addr, "--tls"])
        check(r.rc == 1 and "certificate" in r.err, "system store: exit %d %r", r.rc, r.err)
        try:
            Client("tls:" + d.addr, tls=c.context(ca="other-ca")).ping()
            raise kxtest.Failure("the Python client accepted the daemon with another CA")
        except ConnectFailedError as e:
            log("Python: %s" % e)
            check("certificate" in str(e), "message: %s", e)
        r = kxtest.run_cli(["ping", "--socket", d.sock_path, "--tls"])
        check(r.rc == 1 and "Unix socket" in r.err, "--tls with --socket: %d %r", r.rc, r.err)


@R.test
def test_client_certificates():
    """with --tls-client-ca: the CA's client certificate writes files and its subject is on
    the request line; no certificate, an expired one or one of another CA are refused at the
    handshake (logged) and nothing is written"""
    c = certs()
    f = kxtest.example_path(SOMA)
    with tls_daemon(c, ["--tls-client-ca", c.path("ca.pem")]) as d:
        push = ["push", "--skeleton", "somaskel30", "--formats", "npz", f]
        r = cli_tls(d, c, *push, "-o", "mtls/ok", "--tls-cert", c.client[0], "--tls-key",
                    c.client[1])
        check(r.rc == 0 and r.lines() == ["mtls/ok.npz"], "with the client certificate: %s", r.err)
        line = [l for l in d.log().splitlines() if "op=export" in l]
        check(line and "client_cert=" in line[-1] and "CN=gen1" in line[-1], "request line: %s",
              line)
        before = written(d)
        refused = 0
        for what, cert in (("no certificate", None), ("an expired certificate", c.expired),
                           ("another CA's certificate", c.stranger)):
            extra = [] if cert is None else ["--tls-cert", cert[0], "--tls-key", cert[1]]
            r = cli_tls(d, c, *push, "-o", "mtls/refused", *extra)
            check(r.rc == 1, "%s: exit %d, %s", what, r.rc, r.err)
            try:
                with Client("tls:localhost:%d" % d.tls_port,
                            tls=c.context(cert=cert)) as cl:
                    cl.export("mtls/refused-py", skeleton="somaskel30",
                              arrays=kxtest.load_example(SOMA), formats=["npz"])
                raise kxtest.Failure("%s: the Python client's export went through" % what)
            except KimodoExportError as e:
                log("%s: C CLI %r; Python %s" % (what, r.err.strip(), e))
            refused += 2
        check_equal(written(d), before, "files after the refused clients")
        n = d.log().count("TLS handshake failed")
        check(n >= refused, "%d failed handshakes logged, expected %d:\n%s", n, refused, d.log())
        st = d.stats()
        check(st.get("tls_handshake_failures", 0) >= refused, "stats: %s", st)
        with d.connect() as cx:
            text = cx.request({"op": "stats", "prometheus": True}).get("prometheus", "")
        check("kimodo_exportd_tls_handshake_failures_total" in text, "no TLS counter: %s", text)
        with TlsConn(d.tls_port, c.context(cert=c.client)) as t:
            check_equal(t.request({"op": "ping"}).get("ok"), True, "ping after the refusals")


# ---- reload --------------------------------------------------------------------------------

@R.test
def test_sighup_new_certificate():
    """SIGHUP with a new certificate and key in the same files: new connections see it, a
    connection opened before goes on with the old; a bad file then keeps the running pair
    (logged)"""
    c = certs()
    crt, key = c.path("live.pem"), c.path("live.key")
    shutil.copy(c.server[0], crt)
    shutil.copy(c.server[1], key)
    with tls_daemon(c, cert=(crt, key)) as d:
        old = TlsConn(d.tls_port, c.context())
        check_equal(old.request({"op": "ping"}).get("ok"), True, "ping before the reload")
        check_equal(old.subject().get("organizationName"), "first", "certificate before")
        shutil.copy(c.server2[0], crt)
        shutil.copy(c.server2[1], key)
        d.proc.send_signal(signal.SIGHUP)
        kxtest.wait_for(lambda: "reload: TLS certificate read" in d.log(), "the reload", 30)
        with TlsConn(d.tls_port, c.context()) as t:
            check_equal(t.subject().get("organizationName"), "second", "a new connection's")
            check_equal(t.request({"op": "ping"}).get("ok"), True, "ping on the new one")
        check_equal(old.request({"op": "ping"}).get("ok"), True, "the old connection after it")
        check_equal(old.subject().get("organizationName"), "first", "the old one's certificate")
        old.close()
        with open(crt, "w") as f:
            f.write("not a certificate\n")
        d.proc.send_signal(signal.SIGHUP)
        kxtest.wait_for(lambda: "the running certificate and key are kept" in d.log(),
                        "the refused reload", 30)
        with TlsConn(d.tls_port, c.context()) as t:
            check_equal(t.subject().get("organizationName"), "second", "after a bad file")
            check_equal(t.request({"op": "ping"}).get("ok"), True, "ping after a bad file")
        log("reload: new connections got O=second, the open one kept O=first; bad file kept")


# ---- policy --------------------------------------------------------------------------------

def refused_start(args, *parts):
    """The daemon exits 2 with args, naming parts, creating neither root nor socket."""
    d = kxtest.Daemon()
    argv = [kxtest.DAEMON, "--root", d.root, "--unix", d.sock_path] + args
    p = subprocess.run(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, timeout=60)
    err = p.stderr.decode("utf-8", "replace")
    log("%s -> exit %d: %s" % (" ".join(args), p.returncode, err.strip()[-300:]))
    check_equal(p.returncode, 2, "exit status for %s" % args)
    for part in parts:
        check(part in err, "the refusal does not say %r: %r", part, err)
    check(not os.path.exists(d.root) and not os.path.exists(d.sock_path),
          "the refused start created its root or socket")
    d.cleanup()


@R.test
def test_policy():
    """non-loopback TCP without TLS and without --insecure-tcp refuses to start (exit 2,
    nothing created), also with a token; with TLS it needs a token or --tls-client-ca; half
    a pair and a bad certificate are refused; a world-readable key is warned about; TLS with
    a token on 0.0.0.0 serves"""
    c = certs()
    tok = os.path.join(c.dir, "token")
    with open(tok, "w") as f:
        f.write("t0ken\n")
    tls = ["--tls-cert", c.server[0], "--tls-key", c.server[1]]
    port = kxtest.free_tcp_port()
    any_ = ["--tcp", "0.0.0.0:%d" % port]
    refused_start(any_, "--tls-cert", "--insecure-tcp", "plaintext")
    refused_start(any_ + ["--token-file", tok], "--tls-cert", "--insecure-tcp")
    refused_start(any_ + tls, "--token-file", "--tls-client-ca")
    refused_start(["--tcp", "127.0.0.1:0", "--tls-cert", c.server[0]], "--tls-key")
    refused_start(["--tcp", "127.0.0.1:0", "--tls-cert", c.path("ca.key"), "--tls-key",
                   c.server[1]], "--tls-cert")
    refused_start(["--tcp", "127.0.0.1:0", "--tls-cert", c.server[0], "--tls-key",
                   c.client[1]], "--tls-key", "does not match")
    for extra in (["--token-file", tok], ["--tls-client-ca", c.path("ca.pem")]):
        d = kxtest.Daemon()
        p = subprocess.run([kxtest.DAEMON, "--check-config", "--root", d.root, "--unix", ""] + any_
                           + tls + extra, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        check_equal(p.returncode, 0, "--check-config with TLS and %s: %s" % (extra, p.stderr))
        d.cleanup()
    loose = os.path.join(c.dir, "loose.key")
    shutil.copy(c.server[1], loose)
    os.chmod(loose, 0o644)
    p = subprocess.run([kxtest.DAEMON, "--check-config", "--root", os.path.join(c.dir, "r"),
                        "--unix", "", "--tcp", "127.0.0.1:0", "--tls-cert", c.server[0],
                        "--tls-key", loose], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    err = p.stderr.decode()
    check(p.returncode == 0 and "readable by every user" in err, "a 0644 key: %d %r",
          p.returncode, err)
    with kxtest.Daemon(token="t0ken", args=any_ + tls) as d:
        with TlsConn(port, c.context()) as t:
            r = t.export(kxtest.clip(kxtest.load_example(SOMA), 5), skeleton="somaskel30",
                         output="x", formats=["npz"])
            check_equal(kxtest.reply_error(r)[0], "unauthorized", "export without the token")
            check_equal(t.request({"op": "ping"}).get("ok"), True, "ping over TLS on 0.0.0.0")
        log("0.0.0.0 with TLS and a token: serves, the token still checked")


@R.test
def test_socket_activation():
    """a TCP socket passed by systemd (systemd-socket-activate) on 0.0.0.0 speaks TLS with
    --tls-cert and a token; with a token but no TLS it is refused like --tcp (exit 2, no root)"""
    c = certs()
    if shutil.which("systemd-socket-activate") is None:
        kxtest.skip("no systemd-socket-activate")
    tmp = tempfile.mkdtemp(prefix="kx-tls-act-")
    tok = os.path.join(tmp, "token")
    with open(tok, "w") as f:
        f.write("t0ken\n")
    root = os.path.join(tmp, "root")
    for tls, want in ((False, 2), (True, 0)):
        port = kxtest.free_tcp_port()
        args = [kxtest.DAEMON, "--root", root, "--token-file", tok]
        if tls:
            args += ["--tls-cert", c.server[0], "--tls-key", c.server[1]]
        argv = ["systemd-socket-activate", "-l", "0.0.0.0:%d" % port]
        for v in ("ASAN_OPTIONS", "UBSAN_OPTIONS", "LSAN_OPTIONS"):
            if v in os.environ:
                argv += ["-E", v]
        logpath = os.path.join(tmp, "act%d.log" % tls)
        with open(logpath, "wb") as logf:
            proc = subprocess.Popen(argv + args, stdout=logf, stderr=subprocess.STDOUT)
        try:
            def up():
                try:
                    return socket.create_connection(("127.0.0.1", port), timeout=30)
                except OSError:
                    return None
            s = kxtest.wait_for(up, "systemd-socket-activate on port %d" % port, 30)
            if not tls:
                s.close()
                rc = proc.wait(60)
                text = open(logpath, encoding="utf-8", errors="replace").read()
                log("passed socket, token, no TLS -> exit %d: %s" % (rc, text.strip()[-200:]))
                check_equal(rc, want, "exit status")
                check("--tls-cert" in text and "descriptor 3" in text, "message: %s", text)
                check(not os.path.exists(root), "the refused start created its root")
                continue
            t = c.context().wrap_socket(s, server_hostname="localhost")
            conn = TlsConn.__new__(TlsConn)
            conn.sock, conn.peer, conn.buf = t, "activated", b""
            check_equal(conn.request({"op": "ping"}).get("ok"), True, "ping over the passed socket")
            conn.close()
            proc.send_signal(signal.SIGTERM)
            check_equal(proc.wait(60), want, "exit status after SIGTERM")
            text = open(logpath, encoding="utf-8", errors="replace").read()
            check("TLS on every TCP listener" in text, "log: %s", text)
            log("passed socket on 0.0.0.0 with TLS and a token: ping over TLS, exit 0")
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    shutil.rmtree(tmp, ignore_errors=True)


# ---- load ----------------------------------------------------------------------------------

@R.test
def test_handshakes_and_half_open():
    """200 handshakes (a ping each) from 16 clients while 64 half-open handshakes (a TCP
    connection and half a ClientHello) are held: every ping is answered, the half-open ones
    are closed by --frame-timeout, the daemon serves after; past --max-connections a TLS
    client is closed without a handshake"""
    c = certs()
    with tls_daemon(c, ["--frame-timeout", "3", "--max-connections", "100",
                        "--log-level", "debug"]) as d:
        half = []
        for _ in range(64):
            s = socket.create_connection(("127.0.0.1", d.tls_port), timeout=30)
            s.sendall(b"\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03")  # a ClientHello's start
            half.append(s)
        t0 = time.monotonic()
        ok, errors = [0], []
        lock = threading.Lock()

        def client(n):
            ctx = c.context()
            for _ in range(n):
                try:
                    with TlsConn(d.tls_port, ctx) as t:
                        r = t.request({"op": "ping"})
                    with lock:
                        ok[0] += r.get("ok") is True
                except Exception as e:  # counted, reported below
                    with lock:
                        errors.append(repr(e))
        threads = [threading.Thread(target=client, args=(13 if i < 8 else 12,))
                   for i in range(16)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        log("200 handshakes: %d pings answered, %d errors in %.1f s, 64 half-open held"
            % (ok[0], len(errors), time.monotonic() - t0))
        check(not errors, "errors: %s", errors[:3])
        check_equal(ok[0], 200, "pings answered")
        closed = 0
        for s in half:
            s.settimeout(30)
            try:
                closed += s.recv(1) == b""
            except (ConnectionResetError, socket.timeout):
                closed += 1
            s.close()
        check_equal(closed, 64, "half-open handshakes closed by the daemon")
        check("TLS handshake not complete within 3 s" in d.log(), "no --frame-timeout line")
        st = d.stats()
        check(st.get("frame_timeouts", 0) >= 64, "frame_timeouts %s", st.get("frame_timeouts"))
        # the cap: 100 connections (99 held and the stats one counting itself), then one more
        # held, accepted before the next (one listener's queue is in order): that one is
        # closed before any handshake
        held = [socket.create_connection(("127.0.0.1", d.tls_port), timeout=30)
                for _ in range(99)]
        kxtest.wait_for(lambda: d.stats().get("connections") == 100, "100 connections", 30)
        held.append(socket.create_connection(("127.0.0.1", d.tls_port), timeout=30))
        try:
            TlsConn(d.tls_port, c.context(), timeout=10).close()
            raise kxtest.Failure("a handshake past --max-connections succeeded")
        except (ssl.SSLError, OSError) as e:
            log("past the cap: %r" % e)
        for s in held:
            s.close()
        kxtest.wait_for(lambda: d.stats().get("connections") == 1, "the held ones closed", 30)
        with TlsConn(d.tls_port, c.context()) as t:
            check_equal(t.request({"op": "ping"}).get("ok"), True, "ping after the flood")


if __name__ == "__main__":
    rc = R.run()
    if CERTS is not None:
        shutil.rmtree(CERTS.dir, ignore_errors=True)
    sys.exit(rc)
