"""Request headers (PROTOCOL.md section 4): every export field and option the protocol
defines, mapped from Python values; arrays laid out back to back from offset 0 (offsets
need no alignment, so there is no padding), in the order of the dict."""
import math
import numbers
import os

import numpy as np

from . import arrays as arrays_mod
from .errors import InvalidRequestError
from .wire import encode_header, frame

# The options export() takes as keywords besides its named ones, by type: the format
# options (section 5) and the request options complete and resample_fps (section 4.2:
# derive missing fields; the rate to resample to, fps staying the arrays' rate). fps,
# overwrite and compress are named arguments of export(). The daemon's two tables are the
# source: tests/integration/test_option_tables.py holds this list to
# `kimodo-export --list-options`.
OPTION_TYPES = {
    "csv_header": "bool", "amass_z_up": "bool", "glb_mesh": "bool", "fbx_mesh": "bool",
    "g1_projection": "choice", "csv_quat": "choice", "csv_layout": "choice",
    "bvh_rest": "choice", "bvh_euler": "choice",
    "betas": "numbers", "tracker_fps": "number",
    "complete": "bool", "resample_fps": "number",
}
OPTIONS = tuple(OPTION_TYPES)
# The range of each rate (fps, the arrays' rate, is a named argument of export()).
RATE_RANGES = {"fps": (0.001, 1000.0), "resample_fps": (0.001, 1000.0),
               "tracker_fps": (0.001, 1000.0)}


def rate_error(key, text):
    """The daemon's and the C CLI's words for a rate outside its range, None when it is in."""
    lo, hi = RATE_RANGES[key]
    try:
        v = float(text)
    except ValueError:
        return '%s: must be a number, got "%s"' % (key, text)
    if not (lo <= v <= hi):
        return "%s: must be >= %g and <= %g, got %g" % (key, lo, hi, v)
    return None
# Keys the client builds itself; `extra` may not replace these.
RESERVED = ("op", "arrays")


def _bad(code, msg):
    raise InvalidRequestError(code, msg)


def _str_field(name, value):
    if isinstance(value, os.PathLike):
        value = os.fspath(value)
    if not isinstance(value, str):
        _bad("bad_request", "%s: must be a string, got %s" % (name, type(value).__name__))
    return value


def _number(name, value):
    if isinstance(value, (bool, np.bool_)):
        _bad("bad_request", "%s: must be a number, got a bool" % name)
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        v = float(value)
        if not math.isfinite(v):
            _bad("bad_request", "%s: must be finite, got %r" % (name, v))
        return v
    _bad("bad_request", "%s: must be a number, got %s" % (name, type(value).__name__))


def _formats(value):
    if isinstance(value, str):
        value = value.split(",") if value else []
    try:
        out = list(value)
    except TypeError:
        _bad("bad_request", "formats: must be a list of strings")
    for i, f in enumerate(out):
        if not isinstance(f, str):
            _bad("bad_request", "formats[%d]: must be a string" % i)
    return out


def _betas(value):
    v = arrays_mod.to_numpy(value)
    if v is None:
        v = np.asarray(value)
    if v.dtype.kind not in "fiu":
        _bad("bad_request", "betas: must be numbers")
    flat = v.astype(np.float64).reshape(-1)
    if not np.all(np.isfinite(flat)):
        _bad("bad_values", "betas: must be finite")
    return [float(x) for x in flat]


def option_value(key, value):
    kind = OPTION_TYPES.get(key)
    if kind == "bool":
        return bool(value)
    if kind == "number":
        return _number(key, value)
    if kind == "choice":
        return _str_field(key, value)
    if kind == "numbers" and key == "betas":
        return _betas(value)
    raise TypeError("unknown export option %r (known: %s; pass new protocol keys in extra=)"
                    % (key, ", ".join(OPTIONS)))


def export_header(output, *, skeleton=None, model=None, fps=30, formats=None,
                  overwrite=False, compress=False, token=None, id=None, extra=None,
                  options=None):
    """The export header without `arrays`."""
    h = {"op": "export"}
    if id is not None:
        h["id"] = _str_field("id", id)
    if token is not None:
        h["token"] = _str_field("token", token)
    if skeleton is not None:
        h["skeleton"] = _str_field("skeleton", skeleton)
    if model is not None:
        h["model"] = _str_field("model", model)
    if fps is not None:
        h["fps"] = _number("fps", fps)
    h["output"] = _str_field("output", output)
    if formats is not None:
        h["formats"] = _formats(formats)
    h["overwrite"] = bool(overwrite)
    h["compress"] = bool(compress)
    for key, value in (options or {}).items():
        if value is not None:
            h[key] = option_value(key, value)
    for key, value in (extra or {}).items():
        if key in RESERVED:
            raise TypeError("extra: %r is built by the client" % key)
        h[key] = value
    return h


class Request:
    """A request ready to send: the prefix+header bytes and the payload pieces."""
    __slots__ = ("header", "head", "pieces", "payload_len", "wire_arrays")

    def __init__(self, header, pieces=(), wire_arrays=()):
        self.header = header
        self.pieces = list(pieces)
        self.payload_len = sum(p.nbytes for p in self.pieces)
        self.wire_arrays = list(wire_arrays)
        self.head = frame(encode_header(header) if isinstance(header, dict) else bytes(header),
                          self.payload_len)

    def buffers(self):
        return [self.head] + self.pieces


def build_export(output, arrays, **kw):
    """Request for an export of `arrays` (dict name -> array) with header fields kw (see
    export_header)."""
    if arrays is None:
        raise TypeError("export: arrays= is required (a dict of name -> array)")
    wire = arrays_mod.prepare_all(arrays)
    header = export_header(output, **kw)
    descs, off = {}, 0
    for wa in wire:
        if wa.name in descs:  # a dict cannot hold it twice, but a custom mapping could
            _bad("bad_request", "arrays: %s given more than once" % wa.name)
        descs[wa.name] = wa.descriptor(off)
        off += wa.nbytes
    header["arrays"] = descs
    return Request(header, [wa.data for wa in wire if wa.nbytes], wire)


def op_request(op, id=None, token=None):
    h = {"op": op}
    if id is not None:
        h["id"] = _str_field("id", id)
    if token is not None:
        h["token"] = _str_field("token", token)
    return Request(h)
