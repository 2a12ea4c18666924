"""python3 -m kimodo_export push|ping|stats: the C CLI (kimodo-export) in Python, with its
flags, output and exit status: 0 success, 1 usage or local error (bad arguments,
unreadable file, cannot connect, timeout; printed as `python3 -m kimodo_export: MESSAGE`),
2 the daemon answered with an error (printed as `error: CODE: MESSAGE`)."""
import errno
import getopt
import math
import os
import stat
import re
import sys
import warnings

import numpy as np

from . import __version__
from .client import Client, read_token_file
from .request import rate_error
from .errors import (ConnectFailedError, ExportError, InvalidRequestError, KimodoExportError,
                     TransportError)
from .transport import split_hostport

EXIT_LOCAL = 1
EXIT_DAEMON = 2
PROG = "python3 -m kimodo_export"
PUSHABLE = ("<f4", "<f8", "|b1", "|u1")  # exactly, as in the file: others are skipped
MAX_ARRAYS = 32
MAX_DIMS = 8
MAX_FORMATS = 16  # entries of --formats sent (the daemon takes 8 distinct)

USAGE_MAIN = """usage: %(p)s COMMAND [OPTIONS]

Talks to kimodo-exportd over its KXP1 socket.

commands:
  push    send Kimodo NPZ files and have the daemon export them
  ping    check that the daemon answers; prints "ok VERSION"
  stats   print the daemon's counters as JSON
  help    show this text, or `%(p)s help COMMAND`

Run `%(p)s COMMAND --help` for a command's options.
Exit status: 0 ok, 1 usage or local error (including cannot connect or timeout,
printed as `%(p)s: MESSAGE`), 2 the daemon answered with an error (printed
as `error: CODE: MESSAGE`).
""" % {"p": PROG}

USAGE_CONN = """connection (at most one; without either: $KIMODO_EXPORTD_SOCKET (a path, unix:PATH,
tcp:HOST:PORT or tls:HOST:PORT), else
./kimodo-exportd.sock when it exists, else /run/kimodo-exportd/kimodo-exportd.sock):
  --socket PATH        the daemon's Unix socket
  --tcp HOST:PORT      the daemon's TCP listener ([ADDR]:PORT for IPv6);
                       tls:HOST:PORT is --tcp HOST:PORT --tls
  --tls                TLS over --tcp, the daemon's certificate checked against the
                       system's CAs and for HOST
  --tls-ca FILE        trust the CAs of this PEM file instead (implies --tls)
  --tls-cert FILE      client certificate, PEM, for a daemon with --tls-client-ca
  --tls-key FILE       its private key (default: in --tls-cert's file)
  --token-file FILE    send the token on FILE's first line (trailing blanks removed),
                       read as the daemon reads its --token-file
  --timeout SECONDS    give up when the daemon makes no progress for this long
                       (default 60; 0 waits forever)
  -h, --help           show this text
"""

USAGE_PUSH = """usage: %(p)s push [--socket PATH | --tcp HOST:PORT]
                          (--skeleton S | --model M) [--fps F] --output STEM
                          [--formats npz,bvh,csv,amass] [--overwrite] [--compress]
                          [--token-file FILE] [--id ID] FILE.npz...

Reads each FILE.npz (stored or deflated) and sends all of its arrays in one export
request. One file is sent as one sample (shapes [T,...]); several files are stacked
into one batch [B,T,...] in the order given, so they must hold the same arrays with
the same dtypes and shapes. Arrays whose dtype is not one of <f4 <f8 |b1 |u1 (the
protocol's dtypes) are skipped with a warning on stderr; a file left with no array
is an error.

Prints the paths the daemon wrote, relative to its output root, one per line.

export options:
  --skeleton S         somaskel30 | somaskel77 | g1skel34 | smplx22
  --model M            a Kimodo model name (e.g. Kimodo-SOMA-RP-v1), instead of --skeleton
  --fps F              frame rate (default: the daemon's, 30)
  -o, --output STEM    output stem, relative to the daemon's output root
  --formats LIST       comma-separated formats (default: the daemon's, as Kimodo's CLI)
  --overwrite          replace existing files
  --compress           deflate the NPZ members
  --id ID              request id (echoed by the daemon)

""" % {"p": PROG}

USAGE_PING = """usage: %(p)s ping [--socket PATH | --tcp HOST:PORT] [--token-file FILE]

Sends a ping and prints "ok VERSION".

""" % {"p": PROG}

USAGE_STATS = """usage: %(p)s stats [--socket PATH | --tcp HOST:PORT] [--token-file FILE]

Prints the daemon's counters (requests, errors, bytes, files, queue, workers, uptime)
as JSON.

  --prometheus         print the daemon's metrics in the Prometheus text format
                       instead (as GET /metrics serves them; for the node
                       exporter's textfile collector)

""" % {"p": PROG}

LONGOPTS = ["socket=", "tcp=", "token-file=", "timeout=", "tls", "tls-ca=", "tls-cert=",
            "tls-key=", "skeleton=", "model=", "fps=",
            "output=", "formats=", "overwrite", "compress", "id=", "prometheus", "help"]
PUSH_ONLY = ("--skeleton", "--model", "--fps", "--output", "-o", "--formats", "--overwrite",
             "--compress", "--id")

# strtod's decimal numbers (no blanks, no underscores, which float() would also take)
_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?\Z")


class UsageError(Exception):
    pass


def _err(*parts):
    sys.stderr.write("".join(parts))
    sys.stderr.flush()


ENV_SOCKET = "KIMODO_EXPORTD_SOCKET"
LOCAL_SOCKET = "./kimodo-exportd.sock"
UNIT_SOCKET = "/run/kimodo-exportd/kimodo-exportd.sock"


def print_error(code, message):
    """The daemon's answer; for `exists`, the flag that replaces."""
    _err("error: %s: %s\n" % (code, message))
    if code == "exists":
        _err("%s: add --overwrite to replace the existing files\n" % PROG)


def local_error(message):
    """A failure here (a file, the token, the transport): no protocol code."""
    _err("%s: %s\n" % (PROG, message))


def default_socket():
    """$KIMODO_EXPORTD_SOCKET, else ./kimodo-exportd.sock when it exists, else the unit's."""
    env = os.environ.get(ENV_SOCKET)
    if env:
        return env
    return LOCAL_SOCKET if os.path.exists(LOCAL_SOCKET) else UNIT_SOCKET


def _usage_error(cmd, msg):
    _err("%s %s: %s\nTry `%s %s --help`.\n" % (PROG, cmd, msg, PROG, cmd))
    return EXIT_LOCAL


def _print_usage(cmd):
    sys.stdout.write({"push": USAGE_PUSH, "ping": USAGE_PING}.get(cmd, USAGE_STATS))
    sys.stdout.write(USAGE_CONN)


def _positive(s, allow_zero):
    if not _NUMBER.match(s):
        return None
    v = float(s)
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        return None
    return v


class Opts:
    def __init__(self):
        self.socket = self.tcp = self.token_file = None
        self.tls = False
        self.tls_ca = self.tls_cert = self.tls_key = None
        self.timeout = 60.0
        self.skeleton = self.model = self.output = self.formats = self.id = None
        self.fps = None
        self.overwrite = self.compress = self.prometheus = False
        self.files = []
        self.help = False


def parse_args(cmd, args):
    """Opts, or raises UsageError (the message); --help sets opts.help."""
    try:
        pairs, rest = getopt.gnu_getopt(args, "ho:", LONGOPTS)
    except getopt.GetoptError as e:
        name = ("--" if len(e.opt) > 1 else "-") + e.opt
        if "requires argument" in e.msg:
            raise UsageError("option '%s' needs a value" % name)
        raise UsageError("unknown option '%s'" % name)
    o = Opts()
    push = cmd == "push"
    for flag, val in pairs:
        if not push and flag in PUSH_ONLY:
            raise UsageError("option '%s' is only for push" % flag)
        if flag == "--prometheus" and cmd != "stats":
            raise UsageError("option '--prometheus' is only for stats")
        if flag in ("-h", "--help"):
            o.help = True
            return o
        if flag == "--socket":
            o.socket = val
        elif flag == "--tcp":
            o.tcp = val
        elif flag == "--token-file":
            o.token_file = val
        elif flag == "--tls":
            o.tls = True
        elif flag in ("--tls-ca", "--tls-cert", "--tls-key"):
            setattr(o, flag[2:].replace("-", "_"), val)
            o.tls = True
        elif flag == "--timeout":
            v = _positive(val, True)
            if v is None or v > 86400:
                raise UsageError("--timeout: expected seconds between 0 and 86400")
            o.timeout = v
        elif flag == "--skeleton":
            o.skeleton = val
        elif flag == "--model":
            o.model = val
        elif flag == "--fps":
            why = rate_error("fps", val)  # the request-option table's range, as the C CLI
            if why is not None:
                raise UsageError("--fps: " + why)
            o.fps = float(val)
        elif flag in ("-o", "--output"):
            o.output = val
        elif flag == "--formats":
            o.formats = val
        elif flag == "--overwrite":
            o.overwrite = True
        elif flag == "--compress":
            o.compress = True
        elif flag == "--id":
            o.id = val
        elif flag == "--prometheus":
            o.prometheus = True
    o.files = rest
    if o.socket is not None and o.tcp is not None:
        raise UsageError("give only one of --socket PATH or --tcp HOST:PORT")
    if o.socket is None and o.tcp is None:
        take_address(o, default_socket())
    elif o.tcp is not None and o.tcp.startswith(("tls:", "tcp:")):
        take_address(o, o.tcp)
    if o.tls and o.socket is not None:
        raise UsageError("TLS (--tls, --tls-ca, --tls-cert, --tls-key) is for --tcp "
                         "HOST:PORT; a Unix socket takes none")
    if o.tls_key is not None and o.tls_cert is None:
        raise UsageError("--tls-key needs --tls-cert")
    if o.tcp is not None:
        try:
            split_hostport(o.tcp)
        except (KimodoExportError, ValueError):
            raise UsageError("--tcp: expected HOST:PORT ([ADDRESS]:PORT for IPv6), got '%s'"
                             % o.tcp) from None
    if push:
        if o.skeleton is None and o.model is None:
            raise UsageError("give --skeleton S or --model M")
        if o.output is None:
            raise UsageError("--output STEM is required")
        if not rest:
            raise UsageError("no FILE.npz given")
    elif rest:
        raise UsageError("unexpected argument '%s'" % rest[0])
    return o


def take_address(o, address):
    """$KIMODO_EXPORTD_SOCKET's forms, as the C CLI's kx_cli_take_address."""
    o.socket = o.tcp = None
    if address.startswith(("tls:", "tcp:")):
        o.tcp = address[4:]
        o.tls = o.tls or address.startswith("tls:")
    elif address.startswith("unix:"):
        o.socket = address[5:]
    else:
        o.socket = address


def tls_context_of(o):
    """The SSLContext of --tls-ca, --tls-cert and --tls-key."""
    import ssl
    try:
        ctx = ssl.create_default_context(cafile=o.tls_ca)
    except (OSError, ssl.SSLError) as e:
        raise TransportError("tls-ca %s: %s" % (o.tls_ca, getattr(e, "strerror", None) or e))
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    if o.tls_cert is not None:
        try:
            ctx.load_cert_chain(o.tls_cert, o.tls_key)
        except (OSError, ssl.SSLError) as e:
            raise TransportError("tls-cert %s: %s" % (o.tls_cert,
                                                      getattr(e, "strerror", None) or e))
    return ctx


class CannotConnect(Exception):
    pass


def _connect_failed(where, reason, what="is kimodo-exportd running?"):
    """As the C CLI: "cannot connect to WHERE: REASON — WHAT"."""
    return CannotConnect("cannot connect to %s: %s \u2014 %s" % (where, reason, what))


def _reason_of(message):
    """The reason in "connect PEER: Reason (hint)", as "reason"."""
    r = message.split(": ", 1)[1] if ": " in message else message
    r = r.split(" (", 1)[0]
    if r and not (len(r) > 1 and r[1].isupper()):
        r = r[0].lower() + r[1:]
    return r


def connect(o):
    """A connected Client; the token is read first (a bad token file needs no daemon)."""
    token = read_token_file(o.token_file) if o.token_file is not None else None
    if o.socket is not None:
        address = "unix:" + o.socket
        where = o.socket
        try:
            st = os.stat(o.socket)
            if not stat.S_ISSOCK(st.st_mode):
                raise _connect_failed(where, "not a socket", "is that the daemon's --unix path?")
        except FileNotFoundError:
            raise _connect_failed(where, "no such file") from None
        except OSError:
            pass  # the connect says why
    else:
        split_hostport(o.tcp)
        address = "tcp:" + o.tcp
        where = o.tcp
    tls = tls_context_of(o) if o.tls else None
    c = Client(address, token=token, timeout=o.timeout if o.timeout > 0 else None, tls=tls)
    try:
        return c.connect()
    except ConnectFailedError as e:
        msg = e.message
        what = "is kimodo-exportd running?"
        if os.strerror(errno.EACCES) in msg:
            what = "check the socket's permissions (its group, --unix-mode)"
        elif "timed out" in msg:
            what = "is the daemon reachable and not stopped?"
        elif msg.startswith("tls ") and "certificate" in msg:
            what = "check --tls-ca (the CA that signed the daemon's certificate) and the host name"
        elif msg.startswith("tls "):
            what = "is the daemon listening with TLS (--tls-cert) there?"
        raise _connect_failed(where, _reason_of(msg), what) from None


# ---- push -------------------------------------------------------------------------

def split_formats(s):
    if s == "":
        return []  # sent as an empty list; the daemon says what it thinks of that
    out = s.split(",")
    if any(f == "" for f in out):
        raise InvalidRequestError("bad_request", "--formats: empty entry in the list")
    if len(out) > MAX_FORMATS:
        raise InvalidRequestError("bad_request", "--formats: more than %d entries" % MAX_FORMATS)
    return out


def read_npz(path):
    """The file's members in file order: name -> array, or name -> (None, descr) for one
    that cannot be loaded without pickle."""
    out = {}
    try:
        with np.load(path, allow_pickle=False) as z:
            if not hasattr(z, "files"):
                raise InvalidRequestError("bad_request", "%s: not an NPZ file" % path)
            for name in z.files:
                try:
                    out[name] = z[name]
                except ValueError:  # object arrays need pickle: never pushable
                    out[name] = (None, "|O")
    except OSError as e:
        raise InvalidRequestError("io_error", "%s: %s" % (path, e.strerror or e)) from None
    except (ValueError, EOFError) as e:
        raise InvalidRequestError("bad_request", "%s: not a readable NPZ file: %s"
                                  % (path, e)) from None
    return out


def _descr(a):
    return a[1] if isinstance(a, tuple) else a.dtype.str


def _pushable(a):
    return _descr(a) in PUSHABLE


def _shape(a):
    return "[%s]" % ",".join(str(d) for d in a.shape)


def check_same(z0, path0, zf, pathf):
    for name, a in z0.items():
        if not _pushable(a):
            continue
        b = zf.get(name)
        if b is None or not _pushable(b):
            raise InvalidRequestError("bad_request", "%s: no array %s, which %s has; files of "
                                      "a batch must hold the same arrays" % (pathf, name, path0))
        if a.dtype.str != b.dtype.str or a.shape != b.shape:
            raise InvalidRequestError("bad_shape", "%s: %s is %s %s but %s %s in %s; files of "
                                      "a batch must match" % (pathf, name, b.dtype.str,
                                                              _shape(b), a.dtype.str,
                                                              _shape(a), path0))
    n0 = sum(_pushable(a) for a in z0.values())
    nf = sum(_pushable(a) for a in zf.values())
    if nf != n0:
        raise InvalidRequestError("bad_request", "%s: holds %d arrays to push, %s holds %d; "
                                  "files of a batch must hold the same arrays"
                                  % (pathf, nf, path0, n0))


def push_arrays(files, paths):
    """The arrays to send: the file's own for one file, stacked copies for several."""
    out = {}
    for name, a in files[0].items():
        if not _pushable(a):
            _err("warning: %s: skipping %s (dtype %s; the daemon takes <f4 <f8 |b1 |u1)\n"
                 % (paths[0], name, _descr(a)))
            continue
        if len(out) == MAX_ARRAYS:
            raise InvalidRequestError("bad_request", "%s: more than %d arrays"
                                      % (paths[0], MAX_ARRAYS))
        if len(files) > 1 and a.ndim + 1 > MAX_DIMS:
            raise InvalidRequestError("bad_shape", "%s: %s has %d dimensions, too many to "
                                      "batch" % (paths[0], name, a.ndim))
        out[name] = a if len(files) == 1 else np.stack([f[name] for f in files])
    if not out:
        raise InvalidRequestError("bad_request", "%s: no array with a dtype the daemon takes"
                                  % paths[0])
    return out


def cmd_push(args):
    o = parse_args("push", args)
    if o.help:
        _print_usage("push")
        return 0
    formats = split_formats(o.formats) if o.formats is not None else None
    files = []
    for i, path in enumerate(o.files):
        files.append(read_npz(path))
        if i > 0:
            check_same(files[0], o.files[0], files[i], path)
    arrays = push_arrays(files, o.files)
    with connect(o) as c:
        try:
            paths = c.export(o.output, arrays=arrays, skeleton=o.skeleton, model=o.model,
                             fps=o.fps, formats=formats, overwrite=o.overwrite,
                             compress=o.compress, id=o.id)
        except ExportError as e:
            print_error(e.code, e.message)
            return EXIT_DAEMON
    sys.stdout.write("".join(p + "\n" for p in paths))
    return 0


# ---- ping and stats -----------------------------------------------------------------

def _op(cmd, args, fn):
    o = parse_args(cmd, args)
    if o.help:
        _print_usage(cmd)
        return 0
    with connect(o) as c:
        try:
            text = fn(c, o)
        except ExportError as e:  # ok=false, whatever the code: the daemon's error
            print_error(e.code, e.message)
            return EXIT_DAEMON
    sys.stdout.write(text + "\n")
    return 0


def cmd_ping(args):
    return _op("ping", args, lambda c, o: "ok " + c.ping())


def _prometheus(c):
    text = c.stats(prometheus=True).get("prometheus")
    if not isinstance(text, str):
        raise CannotConnect("the daemon sent no metrics text (older than this client?)")
    return text[:-1] if text.endswith("\n") else text


def cmd_stats(args):
    # the parsed flag: getopt takes --prom for --prometheus, as the C CLI's getopt_long does
    return _op("stats", args, lambda c, o: _prometheus(c) if o.prometheus else cjson_print(c.stats()))


# ---- cJSON_Print, so that `stats` prints what the C CLI prints ----------------------

INT_MAX = 2 ** 31 - 1
INT_MIN = -2 ** 31


def _cjson_number(v):
    d = float(v)
    if math.isnan(d) or math.isinf(d):
        return "null"
    vi = INT_MAX if d >= INT_MAX else INT_MIN if d <= INT_MIN else int(d)
    if d == float(vi):
        return "%d" % vi
    s = "%1.15g" % d
    if abs(float(s) - d) > max(abs(float(s)), abs(d)) * sys.float_info.epsilon:
        s = "%1.17g" % d
    return s


def _cjson_string(s):
    out = ['"']
    for ch in s:
        o = ord(ch)
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif o < 32:
            out.append({8: "\\b", 12: "\\f", 10: "\\n", 13: "\\r", 9: "\\t"}.get(o)
                       or "\\u%04x" % o)
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def cjson_print(v, depth=0):
    """cJSON_Print (formatted) of a parsed JSON value: tabs, "key":\\tvalue, %d for
    integral numbers within int, %1.15g (or %1.17g when that does not read back)."""
    if v is None:
        return "null"
    if v is True:
        return "true"
    if v is False:
        return "false"
    if isinstance(v, (int, float)):
        return _cjson_number(v)
    if isinstance(v, str):
        return _cjson_string(v)
    if isinstance(v, list):
        # cJSON counts an array as a level too (it shows in the objects inside it)
        return "[" + ", ".join(cjson_print(x, depth + 1) for x in v) + "]"
    items = ["\t" * (depth + 1) + _cjson_string(k) + ":\t" + cjson_print(x, depth + 1)
             for k, x in v.items()]
    return "{\n" + "".join(s + (",\n" if i + 1 < len(items) else "\n")
                           for i, s in enumerate(items)) + "\t" * depth + "}"


# ---- main ---------------------------------------------------------------------------

COMMANDS = {"push": cmd_push, "ping": cmd_ping, "stats": cmd_stats}


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv:
        _err(USAGE_MAIN)
        return EXIT_LOCAL
    cmd = argv[0]
    if cmd in ("-h", "--help"):
        sys.stdout.write(USAGE_MAIN)
        return 0
    if cmd == "--version":
        sys.stdout.write("kimodo_export %s\n" % __version__)
        return 0
    if cmd == "help":
        if len(argv) > 1 and argv[1] in COMMANDS:
            _print_usage(argv[1])
        else:
            sys.stdout.write(USAGE_MAIN)
        return 0
    if cmd not in COMMANDS:
        _err("%s: unknown command '%s'\n\n%s" % (PROG, cmd, USAGE_MAIN))
        return EXIT_LOCAL
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the CLI prints its own skip warnings
            rc = COMMANDS[cmd](argv[1:])
        sys.stdout.flush()
        return rc
    except UsageError as e:
        return _usage_error(cmd, str(e))
    except CannotConnect as e:
        local_error(str(e))
        return EXIT_LOCAL
    except KimodoExportError as e:  # no reply: a local or transport failure
        local_error(getattr(e, "message", str(e)))
        return EXIT_LOCAL
    except OSError as e:  # stdout closed, ...
        local_error(str(e))
        return EXIT_LOCAL
