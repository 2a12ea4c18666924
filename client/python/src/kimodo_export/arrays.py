"""From a dict of arrays (numpy, torch, anything with __array__) to what goes on the wire:
dtype string, shape and a flat byte view (PROTOCOL.md section 4.3: C order, little-endian,
one of <f4 <f8 |b1 |u1).

An array that already is C-contiguous little-endian float32/float64/bool/uint8 is sent
from its own memory (a memoryview, no copy). Others are converted once: non-contiguous
ones made contiguous, big-endian ones byte-swapped, float16/bfloat16 widened to float32
(the daemon stores float32 anyway). Values the protocol cannot carry (integers, strings,
complex numbers, non-arrays such as Kimodo's prompt text) are skipped with a warning, as
the C CLI skips them; None is skipped silently.

torch is never imported here: a tensor is recognised by its type's module, and torch is
then already loaded."""
import warnings

import numpy as np

from .errors import InvalidRequestError

WIRE_DTYPES = ("<f4", "<f8", "|b1", "|u1")
MAX_DIMS = 8
JSON_INT_MAX = 1 << 53  # shapes travel as JSON numbers: exact up to 2^53


class SkippedArrayWarning(UserWarning):
    """An entry of the arrays dict was not sent (its dtype or type has no protocol form)."""


class WireArray:
    """One array as sent: name, dtype string, shape, flat bytes (memoryview), and whether
    the bytes had to be copied from the caller's array."""
    __slots__ = ("name", "dtype", "shape", "data", "copied", "source")

    def __init__(self, name, dtype, shape, data, copied, source):
        self.name = name
        self.dtype = dtype
        self.shape = shape
        self.data = data
        self.copied = copied
        self.source = source  # the numpy array whose memory `data` views

    @property
    def nbytes(self):
        return self.data.nbytes

    def descriptor(self, offset):
        return {"dtype": self.dtype, "shape": list(self.shape), "offset": offset}


def _is_torch_tensor(value):
    mod = type(value).__module__ or ""
    return (mod == "torch" or mod.startswith("torch.")) and hasattr(value, "detach")


def _torch_to_numpy(value):
    import sys
    torch = sys.modules["torch"]  # loaded, since a tensor exists
    t = value.detach()
    if t.dtype in (torch.float16, torch.bfloat16):
        t = t.float()  # numpy has no bfloat16; the daemon stores float32 anyway
    t = t.cpu()
    if hasattr(t, "resolve_conj"):
        t = t.resolve_conj().resolve_neg()
    return t.numpy()


def to_numpy(value):
    """value as a numpy array, or None when it is not array-like."""
    if isinstance(value, np.ndarray):
        return value
    if _is_torch_tensor(value):
        return _torch_to_numpy(value)
    if isinstance(value, np.generic):
        return np.asarray(value)
    if hasattr(value, "__array__") and not isinstance(value, (str, bytes)):
        return np.asarray(value)
    return None


def wire_dtype(dt):
    """The protocol dtype for a numpy dtype kind/size, or None when there is none."""
    if dt.kind == "f" and dt.itemsize in (4, 8):
        return "<f%d" % dt.itemsize
    if dt.kind == "b":
        return "|b1"
    if dt.kind == "u" and dt.itemsize == 1:
        return "|u1"
    return None


def _skip(name, why):
    warnings.warn("%s: not sent (%s; the daemon takes float32, float64, bool, uint8)"
                  % (name, why), SkippedArrayWarning, stacklevel=4)


def prepare(name, value):
    """One dict entry as a WireArray, or None when it is skipped."""
    if value is None:
        return None
    arr = to_numpy(value)
    if arr is None:
        _skip(name, "a %s, not an array" % type(value).__name__)
        return None
    if not isinstance(name, str):
        raise InvalidRequestError("bad_request", "arrays: name %r is not a string" % (name,))
    copied = False
    dt = arr.dtype
    if dt.kind == "f" and dt.itemsize == 2:
        arr = arr.astype("<f4")
        copied = True
        dt = arr.dtype
    code = wire_dtype(dt)
    if code is None:
        _skip(name, "dtype %s" % dt.str)
        return None
    if arr.ndim < 1 or arr.ndim > MAX_DIMS:
        raise InvalidRequestError("bad_shape", "%s: %d dimensions, the protocol takes 1 to %d"
                                  % (name, arr.ndim, MAX_DIMS))
    if any(d > JSON_INT_MAX for d in arr.shape):
        raise InvalidRequestError("bad_shape", "%s: a dimension above 2^53" % name)
    if dt.itemsize > 1 and not (dt.byteorder == "<" or
                                (dt.byteorder == "=" and np.little_endian)):
        arr = arr.astype(dt.newbyteorder("<"))
        copied = True
    if dt.kind == "b" and dt.itemsize != 1:  # not a numpy dtype today; be safe
        arr = arr.astype(np.bool_)
        copied = True
    if not arr.flags.c_contiguous:
        arr = np.ascontiguousarray(arr)
        copied = True
    # a flat byte view of the same memory: reshape(-1) of a C-contiguous array is a view
    data = memoryview(arr.reshape(-1).view(np.uint8))
    return WireArray(name, code, tuple(int(d) for d in arr.shape), data, copied, arr)


def prepare_all(arrays):
    """The dict's entries in order, skipped ones left out."""
    if not hasattr(arrays, "items"):
        raise InvalidRequestError("bad_request", "arrays: expected a dict of name -> array, "
                                  "got %s" % type(arrays).__name__)
    out = []
    for name, value in arrays.items():
        wa = prepare(name, value)
        if wa is not None:
            out.append(wa)
    return out
