"""Client: one connection to kimodo-exportd, reused for every call and opened again on
the next call after it failed or the daemon closed it (a failed request is never resent).
Not thread-safe: one Client per thread."""
import difflib

from .errors import (ConnectionClosedError, ExportError, InvalidRequestError,
                     KimodoExportError, TransportError)
from .request import OPTIONS, build_export, op_request, Request
from .transport import Connection, parse_address, tls_context

DEFAULT_TIMEOUT = 60.0


def check_reply(reply):
    """reply when ok, else its ExportError raised."""
    if reply.get("ok") is True:
        return reply
    err = reply.get("error")
    err = err if isinstance(err, dict) else {}
    code = err.get("code")
    message = err.get("message")
    raise ExportError(code if isinstance(code, str) else "internal",
                      message if isinstance(message, str) else "(no message in the reply)",
                      id=reply.get("id"), reply=reply)


def reply_paths(reply):
    paths = check_reply(reply).get("paths")
    return list(paths) if isinstance(paths, list) else []


def read_token_file(path):
    """The token on the file's first line (trailing blanks removed), read as the daemon
    reads its --token-file (proto/token.c)."""
    try:
        with open(path, "rb") as f:
            line = f.readline()
    except OSError as e:
        raise TransportError("token file %s: %s" % (path, e.strerror or e)) from None
    line = line.split(b"\n", 1)[0].rstrip(b" \t\r")
    if b"\0" in line:
        raise InvalidRequestError("bad_request", "token file %s: the token holds a NUL byte"
                                  % path)
    if not line:
        raise InvalidRequestError("bad_request", "token file %s: the first line holds no "
                                  "token" % path)
    if len(line) > 511:
        raise InvalidRequestError("bad_request", "token file %s: token longer than 511 bytes"
                                  % path)
    try:
        return line.decode("utf-8")
    except UnicodeDecodeError:
        raise InvalidRequestError("bad_request", "token file %s: the token is not UTF-8"
                                  % path) from None


class Client:
    """Client("unix:/run/kimodo-exportd/sock" | "tcp:host:port" | "tls:host:port",
    token=None, timeout=60, tls=None).

    timeout (seconds; None waits forever) bounds the connect and every wait for the daemon
    to make progress, not a whole transfer. The connection opens on first use (or on
    `with`), stays open between calls, and closes with close() or at the end of `with`.
    tls: True (the system's CAs; the default for "tls:" addresses) or an ssl.SSLContext
    (your CA with load_verify_locations, a client certificate with load_cert_chain for a
    daemon with --tls-client-ca); given with a "tcp:" address it makes that TLS too."""

    def __init__(self, address, token=None, timeout=DEFAULT_TIMEOUT, tls=None):
        parse_address(address)  # a malformed address is an error now, not at first use
        tls_context(tls)
        if timeout is not None and not timeout > 0:
            raise ValueError("timeout: seconds > 0, or None to wait forever")
        self.address = address
        self.token = token
        self.timeout = timeout
        self.tls = tls
        self.last_reply = None  # the last reply read, ok or not (samples, frames, elapsed_ms)
        self._conn = None
        self._outstanding = 0  # requests sent whose replies are not read yet

    # ---- connection -------------------------------------------------------------

    def connect(self):
        """Opens the connection if there is none. Raises ConnectFailedError."""
        if self._conn is not None and self._outstanding == 0 and \
                not self._conn.has_reply() and self._conn.idle_closed():
            self._conn.close()  # finished, or closed by the daemon while idle: a new one
            self._conn = None
        if self._conn is None:
            self._outstanding = 0
            self._conn = Connection(self.address, self.timeout, self.tls)
        return self

    @property
    def connected(self):
        return self._conn is not None and not self._conn.closed

    def close(self):
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        self._outstanding = 0

    def __enter__(self):
        return self.connect()

    def __exit__(self, *exc):
        self.close()
        return False

    # ---- low level: pipelining ------------------------------------------------------

    def send_request(self, request):
        """Writes one Request (see build_export), or a header dict (the client's token is
        added to it when it has none) or raw header bytes (sent as they are). Its reply
        comes from recv_reply, in order. A connection the daemon closed is not replaced
        while replies are still owed on it: ConnectionClosedError."""
        if not isinstance(request, Request):
            if isinstance(request, dict) and self.token is not None and "token" not in request:
                request = dict(request, token=self.token)
            request = Request(request)
        self.connect()
        self._conn.send(request.buffers())
        self._outstanding += 1

    def recv_reply(self):
        """The next reply as a dict (ok or not; see check_reply)."""
        if self._conn is None:
            raise ConnectionClosedError("recv: no request was sent on this connection")
        try:
            self.last_reply = self._conn.recv_reply()
        except TransportError:
            self._outstanding = 0  # the connection is closed: those replies never come
            raise
        self._outstanding = max(0, self._outstanding - 1)
        return self.last_reply

    def _idle(self, what):
        if self._outstanding:
            raise KimodoExportError("%s: %d replies of send_request are still to be read "
                                    "(recv_reply)" % (what, self._outstanding))

    def build_export(self, output, arrays=None, *, skeleton=None, model=None, formats=None,
                     fps=30, overwrite=False, compress=False, id=None, token=None,
                     extra=None, **options):
        """The Request export() would send, built without sending (InvalidRequestError or
        TypeError for what cannot be sent)."""
        for key in options:
            if key not in OPTIONS:
                near = difflib.get_close_matches(key, OPTIONS, n=1)
                raise TypeError("export: unknown option %r%s (options: %s; other protocol keys "
                                "go in extra=)" % (key, "; did you mean %r?" % near[0] if near
                                                   else "", ", ".join(OPTIONS)))
        return build_export(output, arrays, skeleton=skeleton, model=model, fps=fps,
                            formats=formats, overwrite=overwrite, compress=compress,
                            token=token if token is not None else self.token, id=id,
                            extra=extra, options=options)

    # ---- calls ------------------------------------------------------------------------

    def export(self, output, arrays=None, *, skeleton=None, model=None, formats=None, fps=30,
               overwrite=False, compress=False, **kw):
        """Exports arrays (dict name -> numpy array or torch tensor; [B,T,...] for a batch,
        [T,...] for one sample) to the stem `output`. Returns the paths the daemon wrote,
        relative to its output root. Options: csv_header, csv_quat, csv_layout, g1_projection,
        amass_z_up, betas, bvh_rest, bvh_euler, glb_mesh, fbx_mesh, tracker_fps; complete (derive
        the fields the arrays lack) and
        resample_fps (the rate to write; fps is the arrays' rate);
        also id, token, extra (a dict of further header keys). Raises ExportError."""
        req = self.build_export(output, arrays=arrays, skeleton=skeleton, model=model,
                                formats=formats, fps=fps, overwrite=overwrite,
                                compress=compress, **kw)
        self._idle("export")
        self.send_request(req)
        return reply_paths(self.recv_reply())

    def export_many(self, requests, return_exceptions=False):
        """Pipelines exports on the one connection: every request is written (replies read
        meanwhile), then the replies are matched to the requests in order. Each request is
        a dict of export() arguments ({"output": ..., "arrays": ..., ...}) or a tuple
        (output, arrays) or (output, arrays, dict of other arguments).

        Returns one list of paths per request, in order. A failed request gives its
        exception in its place when return_exceptions is true; otherwise, once every reply
        is read, the first failure is raised, with .index (its position) and .results (the
        whole list) set on it. Requests that cannot be built raise before anything is
        sent."""
        built = [self.build_export(**_request_kwargs(r)) for r in requests]
        self._idle("export_many")
        broken = None  # the transport error that ended the connection
        for req in built:
            try:
                self.send_request(req)
            except TransportError as e:
                broken = e
                break
        results = []
        for _ in built:
            if broken is not None and not (self._conn is not None and self._conn.has_reply()):
                results.append(broken)  # its reply can never come
                continue
            try:
                results.append(reply_paths(self.recv_reply()))
            except ExportError as e:
                results.append(e)
            except TransportError as e:
                broken = broken or e
                results.append(broken)
        if not return_exceptions:
            for i, r in enumerate(results):
                if isinstance(r, KimodoExportError):
                    r.index = i
                    r.results = results
                    raise r
        return results

    def ping(self):
        """The daemon's version string. Raises ExportError when it answers ok=false."""
        self._idle("ping")
        self.send_request(op_request("ping", token=self.token))
        v = check_reply(self.recv_reply()).get("version")
        return v if isinstance(v, str) else ""

    def describe(self):
        """What the daemon can do, from its ping reply: {"version", "formats" (name,
        skeletons, default_for, options), "options" (the format options: name, type,
        choices, default, help), "request_options" (name, type, default, min, max, help)}."""
        self._idle("describe")
        req = op_request("ping", token=self.token)
        self.send_request(Request(dict(req.header, describe=True)))
        r = dict(check_reply(self.recv_reply()))
        return {k: r.get(k, [] if k != "version" else "") for k in
                ("version", "formats", "options", "request_options")}

    def stats(self, prometheus=False):
        """The daemon's counters (the whole reply object: ok, requests, errors, bytes_in,
        bytes_out, files_written, queue_depth, workers_busy, connections, uptime_s); with
        prometheus=True also "prometheus", the metrics in the Prometheus text format."""
        self._idle("stats")
        req = op_request("stats", token=self.token)
        if prometheus:
            req = Request(dict(req.header, prometheus=True))
        self.send_request(req)
        return dict(check_reply(self.recv_reply()))

    def __repr__(self):
        return "Client(%r, timeout=%r%s)" % (self.address, self.timeout,
                                              ", connected" if self.connected else "")


def _request_kwargs(r):
    if isinstance(r, dict):
        kw = dict(r)
        if "output" not in kw:
            raise TypeError("export_many: a request dict needs \"output\"")
        return kw
    if isinstance(r, (tuple, list)) and len(r) in (2, 3):
        kw = dict(r[2]) if len(r) == 3 else {}
        kw["output"], kw["arrays"] = r[0], r[1]
        return kw
    raise TypeError("export_many: each request is a dict or (output, arrays[, kwargs])")
