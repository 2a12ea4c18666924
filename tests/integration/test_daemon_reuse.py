"""--reuse-replaced: overwrites that write later files over the versions they replaced give
the same bytes as a daemon without it (clips of different lengths, so kept versions are cut
to the new size; a batch's folder; new stems written over kept versions), a reader that
holds an old version keeps its bytes, at most 16 replaced versions stay (hidden
temporaries) while the daemon runs, none a few seconds after the last request, none after it
stops."""
import hashlib
import sys
import time

import numpy as np

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_daemon_reuse")

CLIPS = ("soma-01_single_text_prompt", "soma-03_full_body_keyframes")


def digest(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def batch(frames):
    """Both clips as one 2-sample batch of `frames` frames (files in a folder of the stem)."""
    a, b = (kxtest.clip(kxtest.load_example(c), frames) for c in CLIPS)
    return {k: np.stack([a[k], b[k]]) for k in a}


def requests():
    """(stem, arrays, overwrite) of a sequence overwriting a ring of two stems, the clips'
    lengths changing from one request to the next, a 2-sample batch overwritten in its
    folder, and new stems (no overwrite) in folders that hold kept versions."""
    out = []
    for i in range(8):
        arrays = kxtest.load_example(CLIPS[i % 2])
        frames = (150, 90, 120, 60)[i % 4]
        out.append(("ring/s%d" % (i % 2), kxtest.clip(arrays, frames), True))
        if i in (2, 5):
            out.append(("ring/new%d" % i, kxtest.clip(arrays, 75), False))
        if i % 3 == 0:
            out.append(("runs/pair", batch((120, 60, 90)[i // 3]), True))
    return out


def export(conn, stem, arrays, overwrite):
    r = conn.export(arrays, skeleton="somaskel30", output=stem, formats=["npz", "bvh"],
                    overwrite=overwrite)
    check(r.get("ok") is True, "%s: %s", stem, r)
    return r["paths"]


@R.test
def test_same_bytes_reader_kept_none_left():
    """the same files as without the option; an open old version keeps its bytes; at most 16
    kept, none after stop"""
    plain = kxtest.Daemon().start()
    reuse = kxtest.Daemon(args=["--reuse-replaced"]).start()
    try:
        cp, cr = plain.connect(), reuse.connect()
        held = None
        for n, (stem, arrays, overwrite) in enumerate(requests()):
            if n == 4:  # a reader opens the version the next request to s0 replaces
                held = open(reuse.path("ring/s0.npz"), "rb")
                held_digest = hashlib.sha256(held.read()).hexdigest()
            paths = export(cp, stem, arrays, overwrite)
            check_equal(export(cr, stem, arrays, overwrite), paths, stem + ": paths")
            for p in paths:
                check_equal(digest(reuse.path(p)), digest(plain.path(p)), p + ": bytes")
            kept = kxtest.temporaries(reuse.root)
            check(len(kept) <= 16, "%d kept versions: %s", len(kept), kept)
            check_equal(kxtest.temporaries(plain.root), [], "plain daemon's temporaries")
        log("%d requests, the same bytes; kept now: %s" % (len(requests()),
                                                          kxtest.temporaries(reuse.root)))
        check(kxtest.temporaries(reuse.root), "no replaced version was kept")
        held.seek(0)
        check_equal(hashlib.sha256(held.read()).hexdigest(), held_digest,
                    "the held old version's bytes")
        held.close()
        # with no request coming, the daemon's check every second removes what is a second old
        deadline = time.monotonic() + 10.0
        while kxtest.temporaries(reuse.root) and time.monotonic() < deadline:
            time.sleep(0.2)
        check_equal(kxtest.temporaries(reuse.root), [], "kept versions of an idle daemon")
        cp.close()
        cr.close()
        plain.stop()
        reuse.terminate()
        check_equal(reuse.wait(60.0), 0, "exit status")
        left = kxtest.temporaries(reuse.root)
        check_equal(left, [], "temporaries after stop")
        reuse.cleanup()
    finally:
        plain.kill()
        reuse.kill()


if __name__ == "__main__":
    sys.exit(R.run())
