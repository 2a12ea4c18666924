"""One KXP1 connection (Unix, TCP or TLS over TCP), blocking for the caller, non-blocking
underneath.

Every wait goes through a selector with the client's timeout, which bounds each wait for
progress rather than a whole transfer: a big payload or a slow export is fine as long as
bytes keep moving. While a request is being written, replies that arrive are read and
queued, so a pipelining caller cannot deadlock against the daemon's backpressure
(PROTOCOL.md section 2).

When the daemon closes while a request is still being written (after too_large, busy or
shutting_down, having sent that error first), the write stops quietly as long as the
daemon's bytes have arrived (waiting at most min(timeout, 2 s)): the next recv_reply
returns them, ending with its error; the connection is then finished."""
import errno
import os
import selectors
import socket
import ssl
import time

from .errors import (ConnectFailedError, ConnectionClosedError, DaemonTimeoutError,
                     InvalidRequestError, KimodoExportError, ProtocolError, TransportError)
from .wire import ReplyReader



def _iov_max():
    try:
        n = os.sysconf("SC_IOV_MAX")
    except (AttributeError, ValueError, OSError):
        n = -1
    return n if n > 0 else 1024


IOV_MAX = _iov_max()
READ_CHUNK = 1 << 16
TLS_CHUNK = 1 << 20  # plaintext per SSL send
MSG_NOSIGNAL = getattr(socket, "MSG_NOSIGNAL", 0)
CLOSED_WAIT_MAX = 2.0  # after EPIPE: how long the daemon's last reply may take to show up
# After an error reply with one of these codes the daemon closes the connection
# (PROTOCOL.md sections 1 and 2): nothing more comes on it.
CLOSING_CODES = frozenset(("bad_frame", "too_large", "busy", "shutting_down"))


def parse_address(address):
    """"unix:/path" (or a plain "/path", "./path") -> ("unix", path);
    "tcp:host:port" / "tcp:[v6addr]:port" -> ("tcp", host, port); "tls:host:port" ->
    ("tls", host, port)."""
    if not isinstance(address, str) or not address:
        raise InvalidRequestError("bad_request", "address: expected \"unix:PATH\", "
                                  "\"tcp:HOST:PORT\" or \"tls:HOST:PORT\", got %r"
                                  % (address,))
    if address.startswith("unix:"):
        path = address[5:]
        if not path:
            raise InvalidRequestError("bad_request", "socket: the Unix socket path is empty")
        if len(os.fsencode(path)) >= 108:
            raise InvalidRequestError("bad_request", "socket: path is %d bytes, the limit is "
                                      "107: %s" % (len(os.fsencode(path)), path))
        return ("unix", path)
    if address.startswith(("tcp:", "tls:")):
        return (address[:3],) + split_hostport(address[4:])
    if address.startswith(("/", "./", "../")):  # a plain socket path
        return parse_address("unix:" + address)
    raise InvalidRequestError("bad_request", "address: expected \"unix:PATH\", "
                              "\"tcp:HOST:PORT\" or \"tls:HOST:PORT\", got %r" % address)


def tls_context(tls):
    """An ssl.SSLContext from Client's tls argument: True (the system's CAs, the host's
    name checked), or a context as it is. None or False: no TLS."""
    if isinstance(tls, ssl.SSLContext):
        return tls
    if tls is True:
        ctx = ssl.create_default_context()
        ctx.minimum_version = ssl.TLSVersion.TLSv1_2
        return ctx
    if tls is None or tls is False:
        return None
    raise InvalidRequestError("bad_request", "tls: expected True or an ssl.SSLContext, got %r"
                              % (tls,))


def split_hostport(hp):
    """"HOST:PORT" or "[V6ADDR]:PORT", as the C client reads --tcp."""
    if hp.startswith("["):
        close = hp.find("]")
        if close < 0 or hp[close + 1:close + 2] != ":":
            raise InvalidRequestError("bad_request", "tcp: expected [ADDR]:PORT, got %r" % hp)
        host, port = hp[1:close], hp[close + 2:]
    else:
        host, sep, port = hp.rpartition(":")
        if not sep or ":" in host:
            raise InvalidRequestError("bad_request", "tcp: expected HOST:PORT, got %r" % hp)
    if not host or not port:
        raise InvalidRequestError("bad_request", "tcp: expected HOST:PORT, got %r" % hp)
    return host, port


def _closing(reply):
    err = reply.get("error") if reply.get("ok") is False else None
    return isinstance(err, dict) and err.get("code") in CLOSING_CODES


def _connect_hint(e):
    return {errno.ECONNREFUSED: " (is kimodo-exportd running and listening there?)",
            errno.ENOENT: " (no socket at that path; is kimodo-exportd running?)",
            errno.EACCES: " (check the socket's permissions)"}.get(e, "")


def _ms(timeout):
    return "%d ms" % round(timeout * 1000)


class Connection:
    def __init__(self, address, timeout=None, tls=None):
        self.address = address
        self.timeout = timeout
        kind = parse_address(address)
        ctx = tls_context(tls)
        if ctx is None and kind[0] == "tls":  # a "tls:" address is TLS whatever tls says
            ctx = tls_context(True)
        self.peer = "unix:%s" % kind[1] if kind[0] == "unix" else "%s:%s" % kind[1:]
        if ctx is not None and kind[0] == "unix":
            raise InvalidRequestError("bad_request", "tls: for tcp: and tls: addresses; a "
                                      "Unix socket takes none")
        self.sock = self._connect_unix(kind[1]) if kind[0] == "unix" else \
            self._connect_tcp(kind[1], kind[2])
        self.tls = ctx is not None
        if self.tls:
            self.sock = self._handshake(ctx, kind[1])
        self.sock.setblocking(False)
        self.sel = selectors.DefaultSelector()
        self.sel.register(self.sock, selectors.EVENT_READ)
        self.reader = ReplyReader()
        self.eof = False          # the daemon will send nothing more
        self.write_closed = False  # writing failed: the daemon closed its end
        self.rbuf = bytearray(READ_CHUNK)

    # ---- connecting -------------------------------------------------------------

    def _connect_unix(self, path):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        deadline = None if self.timeout is None else time.monotonic() + self.timeout
        try:
            s.settimeout(self.timeout)
            while True:
                try:
                    s.connect(path)
                    return s
                except BlockingIOError:
                    # a full backlog answers EAGAIN: retry until the deadline, as the C
                    # client does, rather than failing a client that arrived in a burst
                    if deadline is not None and time.monotonic() >= deadline:
                        raise socket.timeout()
                    time.sleep(0.01)
        except socket.timeout:
            s.close()
            raise ConnectFailedError("connect %s: timed out after %s"
                                     % (self.peer, _ms(self.timeout))) from None
        except OSError as e:
            s.close()
            raise ConnectFailedError("connect %s: %s%s" % (self.peer, e.strerror or e,
                                                           _connect_hint(e.errno))) from None

    def _connect_tcp(self, host, port):
        try:
            infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
        except socket.gaierror as e:
            raise ConnectFailedError("connect %s: %s" % (self.peer, e.strerror)) from None
        last = None
        for family, stype, proto, _, addr in infos:  # every address in turn
            s = socket.socket(family, stype, proto)
            try:
                s.settimeout(self.timeout)
                s.connect(addr)
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                return s
            except socket.timeout:
                last = "timed out after %s" % _ms(self.timeout)
            except OSError as e:
                last = "%s%s" % (e.strerror or e, _connect_hint(e.errno))
            s.close()
        raise ConnectFailedError("connect %s: %s" % (self.peer, last or "no address"))

    def _handshake(self, ctx, host):
        """The TLS handshake, blocking with the timeout; the daemon's certificate must name
        host (ctx.check_hostname) and chain to ctx's CAs."""
        try:
            return ctx.wrap_socket(self.sock, server_hostname=host)
        except ssl.SSLCertVerificationError as e:
            self.sock.close()
            raise ConnectFailedError("tls %s: the daemon's certificate was refused: %s (check "
                                     "the CA and the name connected to)"
                                     % (self.peer, e.verify_message or e)) from None
        except socket.timeout:
            self.sock.close()
            raise ConnectFailedError("tls %s: handshake timed out after %s"
                                     % (self.peer, _ms(self.timeout))) from None
        except (ssl.SSLError, OSError) as e:
            self.sock.close()
            raise ConnectFailedError("tls %s: handshake failed: %s" % (self.peer, e)) from None

    # ---- state --------------------------------------------------------------------

    @property
    def closed(self):
        return self.sock is None

    def close(self):
        if self.sock is not None:
            try:
                self.sel.close()
            finally:
                self.sock.close()
                self.sock = None

    def _closed_error(self, what):
        partial = self.reader.pending()
        tail = " (%d bytes into a reply)" % partial if partial else ""
        return ConnectionClosedError("%s %s: connection closed by the daemon%s"
                                     % (what, self.peer, tail))

    def _timeout_error(self, what):
        return DaemonTimeoutError("%s %s: timed out after %s%s"
                                  % (what, self.peer, _ms(self.timeout),
                                     " (the daemon is not reading)" if what == "send" else ""))

    def _fail(self, exc):
        """Closes (the stream is out of step after any failure) and returns exc."""
        self.close()
        return exc

    # ---- reading --------------------------------------------------------------------

    def _read_some(self):
        """One recv; queues complete replies. False when nothing could be read now."""
        try:
            n = self.sock.recv_into(self.rbuf)
        except (BlockingIOError, InterruptedError, ssl.SSLWantReadError, ssl.SSLWantWriteError):
            return False
        except (ConnectionResetError, ConnectionAbortedError, ssl.SSLEOFError):
            n = 0
        except ssl.SSLError as e:  # e.g. the daemon refused this client's certificate
            raise self._fail(TransportError("recv %s: TLS: %s" % (self.peer, e))) from None
        except OSError as e:
            raise self._fail(TransportError("recv %s: %s" % (self.peer, e.strerror or e)))
        if n == 0:
            self.eof = True
            return True
        try:
            self.reader.feed(memoryview(self.rbuf)[:n])
        except ProtocolError as e:
            raise self._fail(ProtocolError("%s: %s" % (self.peer, e)))
        return True

    def _wait(self, events, timeout):
        if self.tls and events & selectors.EVENT_READ and self.sock.pending():
            return [selectors.EVENT_READ]  # decrypted bytes wait in the SSL object
        self.sel.modify(self.sock, events)
        return [ev for _key, ev in self.sel.select(timeout)]

    def has_reply(self):
        return bool(self.reader.replies)

    def recv_reply(self):
        """The next reply (a dict). Raises ConnectionClosedError, DaemonTimeoutError,
        ProtocolError; after any of them the connection is closed."""
        if self.sock is None and not self.reader.replies:
            raise ConnectionClosedError("recv %s: the connection is closed" % self.peer)
        while not self.reader.replies:
            if self.eof:
                raise self._fail(self._closed_error("recv"))
            ready = self._wait(selectors.EVENT_READ, self.timeout)
            if not ready:
                raise self._fail(self._timeout_error("recv"))
            self._read_some()
        reply = self.reader.replies.popleft()
        if (self.eof or self.write_closed or _closing(reply)) and self.sock is not None:
            self.close()  # nothing more can come; replies already read stay readable
        return reply

    def idle_closed(self):
        """True when the daemon has closed this connection (idle timeout, restart) and
        sent nothing to read: checked before reusing it, without waiting."""
        if self.sock is None or self.eof:
            return True
        if self.reader.replies or self.reader.pending():
            return False
        if not self._wait(selectors.EVENT_READ, 0):
            return False
        if self.tls:  # no MSG_PEEK through TLS: read what came, keeping any reply
            try:
                self._read_some()
            except KimodoExportError:  # a TLS error: the connection is finished
                return True
            return self.sock is None or (self.eof and not self.reader.replies
                                         and not self.reader.pending())
        try:
            return self.sock.recv(1, socket.MSG_PEEK) == b""
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:
            return True

    def _reply_waiting(self):
        """After the daemon closed mid-write: True when its bytes are here to be read."""
        if self.reader.replies or self.reader.pending():
            return True
        cap = CLOSED_WAIT_MAX if self.timeout is None else min(self.timeout, CLOSED_WAIT_MAX)
        deadline = time.monotonic() + cap
        while not self.eof:
            left = deadline - time.monotonic()
            if left <= 0 or not self._wait(selectors.EVENT_READ, left):
                break
            self._read_some()
            if self.reader.replies or self.reader.pending():
                return True
        return bool(self.reader.replies or self.reader.pending())

    # ---- writing --------------------------------------------------------------------

    def send(self, buffers):
        """Writes every buffer (bytes-like objects, sent as they are, no copy), reading and
        queueing replies while the socket is not writable."""
        if self.sock is None:
            raise ConnectionClosedError("send %s: the connection is closed" % self.peer)
        if self.write_closed:
            raise self._fail(self._closed_error("send"))
        views = []
        for b in buffers:
            v = memoryview(b)
            if v.format != "B" or v.ndim != 1:
                v = v.cast("B")
            if v.nbytes:
                views.append(v)
        i = 0
        while i < len(views):
            try:
                if self.tls:  # an SSL socket has no sendmsg: one buffer at a time
                    n = self.sock.send(views[i][:TLS_CHUNK])
                else:
                    n = self.sock.sendmsg(views[i:i + IOV_MAX], [], MSG_NOSIGNAL)
            except (BlockingIOError, InterruptedError, ssl.SSLWantReadError,
                    ssl.SSLWantWriteError):
                n = 0
            except (BrokenPipeError, ConnectionResetError, ConnectionAbortedError,
                    ssl.SSLEOFError, ssl.SSLZeroReturnError):
                self.write_closed = True
                if self._reply_waiting():
                    return
                raise self._fail(self._closed_error("send"))
            except OSError as e:
                raise self._fail(TransportError("send %s: %s" % (self.peer, e.strerror or e)))
            if n:
                while n and i < len(views):
                    if n >= views[i].nbytes:
                        n -= views[i].nbytes
                        i += 1
                    else:
                        views[i] = views[i][n:]
                        n = 0
                continue
            # not writable now: wait for room, and read what the daemon sends meanwhile
            ev = selectors.EVENT_WRITE | (0 if self.eof else selectors.EVENT_READ)
            ready = self._wait(ev, self.timeout)
            if not ready:
                raise self._fail(self._timeout_error("send"))
            if any(e & selectors.EVENT_READ for e in ready):
                self._read_some()
