#!/usr/bin/env python3
"""The BVH number text (numfmt's kx_fmt_round6) is Python's repr(round(v, 6)) of the float32
value, as Kimodo's writer prints it: about 1.6 million float32 values, through the unit
test's filter (`test_numfmt_round6 --round6`, hex bit patterns in, text out), compared with
Python's own text. The values: random bit patterns of every finite float32, random values
of the ranges a BVH holds (angles, centimetres), and the places the rounding turns: float32
values beside each k·1e-6 + 5e-7 (ties and their neighbours), beside 1e-4 and 1e-5 (where
repr changes notation), exact binary ties (k/128, k/2^20), and the integers."""
import os
import subprocess

import numpy as np

import kxtest
from kxtest import check, log

R = kxtest.Runner("test_numfmt")
FILTER = os.path.join(kxtest.BIN, "test_numfmt_round6")


def values():
    rng = np.random.default_rng(20261223)
    parts = [
        rng.integers(0, 2**32, 400000, dtype=np.uint64).astype(np.uint32).view(np.float32),
        rng.uniform(-180, 180, 300000).astype(np.float32),
        rng.uniform(-300, 300, 200000).astype(np.float32),
        (rng.uniform(-1, 1, 100000) * 10.0 ** rng.uniform(-8, 9, 100000)).astype(np.float32),
    ]
    k = rng.integers(-200_000_000, 200_000_000, 150000)
    ties = ((k + 0.5) * 1e-6).astype(np.float32)
    near = [np.nextafter(ties, np.float32(np.inf)), np.nextafter(ties, np.float32(-np.inf))]
    small = (rng.integers(-2000, 2000, 50000) * 1e-7 + 0.5e-7).astype(np.float32)
    edges = np.array([1e-4, 1e-5, 1e-6, 5e-7, 9.95e-5, 9.5e-6, 0.0, -0.0, 1e9, -1e9, 1e16,
                      3.4028235e38, 1e-45], np.float32)
    steps = (edges[:6, None].astype(np.float64)
             * (1.0 + np.linspace(-1e-3, 1e-3, 2001))[None, :]).ravel().astype(np.float32)
    binary = np.concatenate([np.arange(-40000, 40000) / 128.0,
                             rng.integers(-2**27, 2**27, 50000) / 2.0**20]).astype(np.float32)
    ints = np.arange(-2000, 2000, dtype=np.float32)
    v = np.concatenate(parts + [ties] + near + [small, edges, -edges, steps, binary, ints])
    return v[np.isfinite(v)]


@R.test
def matches_python():
    """every value's text is repr(round(float(v), 6))"""
    v = values()
    bits = v.view(np.uint32)
    data = "".join("%08x\n" % b for b in bits.tolist()).encode()
    p = subprocess.run([FILTER, "--round6"], input=data, stdout=subprocess.PIPE, check=True)
    got = p.stdout.decode().split("\n")[:-1]
    check(len(got) == len(v), "%d lines for %d values", len(got), len(v))
    bad = []
    for x, g in zip(v.tolist(), got):
        want = repr(round(x, 6))
        if g != want:
            bad.append("%r: %s, Python %s" % (x, g, want))
    log("%d float32 values compared, %d differ" % (len(v), len(bad)))
    check(not bad, "%d differ: %s", len(bad), "; ".join(bad[:10]))


if __name__ == "__main__":
    raise SystemExit(R.run())
