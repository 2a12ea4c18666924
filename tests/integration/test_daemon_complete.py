"""The request options complete and resample_fps through a live daemon: a request holding
only local rotations and roots gets the derived fields of the numpy/scipy reference
(tests/tools/kimodo_derive_ref.py), given fields are kept, resample_fps gives Kimodo's frame
counts (15 Hz: every other source frame exactly), and bad values are refused naming the key."""
import sys

import numpy as np

import kxtest
from kxtest import check, check_equal, log

import kimodo_derive_ref as dref
import kimodo_ref

R = kxtest.Runner("test_daemon_complete")


def bare(name):
    """The example as local_rot_mats + root_positions on its export skeleton."""
    want = kxtest.expected_npz(kxtest.load_example(name), kxtest.skeleton_of(name))
    skel = "somaskel77" if name.startswith("soma") else kxtest.skeleton_of(name)
    return {"local_rot_mats": want["local_rot_mats"],
            "root_positions": want["root_positions"]}, skel, want


def load(d, rel):
    with np.load(d.path(rel)) as z:
        return {k: z[k] for k in z.files}


@R.test
def test_complete(d):
    """complete: true derives foot_contacts, global_root_heading, smooth_root_pos as Kimodo"""
    for name in kxtest.examples():
        arrays, skel, want = bare(name)
        with d.connect() as c:
            r = c.export(arrays, skeleton=skel, output="complete/" + name, formats=["npz"],
                         complete=True)
            check(r.get("ok") is True, "%s: %s", name, r)
            r0 = c.export(arrays, skeleton=skel, output="plain/" + name, formats=["npz"])
            check(r0.get("ok") is True, "%s: %s", name, r0)
        got = load(d, "complete/%s.npz" % name)
        plain = load(d, "plain/%s.npz" % name)
        check("foot_contacts" not in plain and "smooth_root_pos" not in plain,
              "%s: without complete the fields are left out: %s", name, list(plain))
        sk = kimodo_ref.load_skeleton(skel)
        fc = dref.foot_contacts(got["posed_joints"], sk, 30.0)
        hd = np.abs(dref.heading(got["posed_joints"], sk) - got["global_root_heading"]).max()
        sr = np.abs(dref.smooth_root(got["root_positions"]) - got["smooth_root_pos"]).max()
        log("%s: heading %.1e, smooth_root_pos %.1e m, contacts %s" %
            (name, hd, sr, "identical" if (fc == got["foot_contacts"]).all() else "DIFFER"))
        check((fc == got["foot_contacts"]).all(), "%s: contacts differ", name)
        check(hd <= 1e-6 and sr <= 1e-5, "%s: heading %.3g, smooth_root %.3g", name, hd, sr)
        check(np.abs(got["posed_joints"] - want["posed_joints"]).max() <= 1e-4, "%s: posed", name)


@R.test
def test_complete_keeps_given(d):
    """complete keeps the fields a request gives (foot_contacts all true stays all true)"""
    name = kxtest.examples()[0]
    arrays, skel, _ = bare(name)
    T = len(arrays["root_positions"])
    arrays["foot_contacts"] = np.ones((T, 4), dtype=bool)
    with d.connect() as c:
        r = c.export(arrays, skeleton=skel, output="keep/a", formats=["npz"], complete=True)
    check(r.get("ok") is True, "%s", r)
    got = load(d, "keep/a.npz")
    check(got["foot_contacts"].all(), "given foot_contacts replaced")
    check("smooth_root_pos" in got and "global_root_heading" in got, "keys %s", list(got))


@R.test
def test_resample(d):
    """resample_fps 15 (stride), 24 and 60 (slerp): Kimodo's frame counts, no NaN"""
    for name in kxtest.examples():
        arrays, skel, want = bare(name)
        T = len(arrays["root_positions"])
        counts = []
        for fps in (15, 24, 60):
            with d.connect() as c:
                r = c.export(arrays, skeleton=skel, output="rs/%s_%d" % (name, fps),
                             formats=["npz"], resample_fps=fps)
            check(r.get("ok") is True, "%s %d: %s", name, fps, r)
            n = dref.resample_frames(T, 30.0, fps)
            check_equal(r.get("frames"), n, "%s %d Hz: frames in the reply" % (name, fps))
            got = load(d, "rs/%s_%d.npz" % (name, fps))
            check_equal(len(got["posed_joints"]), n, "%s %d Hz: frames" % (name, fps))
            for k, v in got.items():
                check(v.dtype.kind != "f" or np.isfinite(v).all(), "%s %d: NaN in %s", name, fps, k)
            check("smooth_root_pos" in got and "foot_contacts" in got, "%s: derived", name)
            if fps == 15:
                dp = np.abs(got["posed_joints"] - want["posed_joints"][::2]).max()
                check(dp <= 1e-5, "%s: stride positions differ by %g", name, dp)
            counts.append(n)
        log("%s: %d frames at 30 Hz -> 15/24/60 Hz: %s" % (name, T, counts))


@R.test
def test_resample_source_rate(d):
    """fps is the arrays' rate: 60 Hz arrays with resample_fps 30 take every other frame"""
    name = kxtest.examples()[0]
    arrays, skel, want = bare(name)
    T = len(arrays["root_positions"])
    with d.connect() as c:
        r = c.export(arrays, skeleton=skel, output="rate/a", formats=["npz"], fps=60,
                     resample_fps=30)
    check(r.get("ok") is True, "%s", r)
    check_equal(r.get("frames"), (T + 1) // 2, "frames")


@R.test
def test_refusals(d):
    """bad complete / resample_fps values: bad_request naming the key, nothing written"""
    arrays, skel, _ = bare(kxtest.examples()[0])
    cases = [({"complete": "yes"}, "complete: must be true or false"),
             ({"resample_fps": "24"}, "resample_fps: must be a number"),
             ({"resample_fps": 0}, "resample_fps: must be >= 0.001"),
             ({"resample_fps": 300}, "resample_fps: 300 is more than 8 times fps (30)")]
    for i, (extra, needle) in enumerate(cases):
        with d.connect() as c:
            r = c.export(arrays, skeleton=skel, output="bad/%d" % i, formats=["npz"], **extra)
        code, msg = kxtest.reply_error(r)
        check(code == "bad_request" and needle in (msg or ""), "%s: %s", extra, r)
    import os
    check(not os.path.exists(d.path("bad")), "something written under bad/")


if __name__ == "__main__":
    sys.exit(R.run_with_daemon())
