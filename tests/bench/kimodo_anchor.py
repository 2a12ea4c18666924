#!/usr/bin/python3
"""The anchor of the benchmark (run.py part 8): Kimodo's own export code, as its generate.py
runs it after the model (save_kimodo_npz, then global_rots_to_local_rots + save_motion_bvh
through bvhio), timed clip by clip on the SOMA examples, beside the numpy stand-ins of
tests/tools (kimodo_ref + kimodo_bvh_ref: 30 -> 77, np.savez, the BVH text written) and our
daemon's elapsed_ms for the same clip as npz+bvh, one request in flight.

Kimodo's code is loaded from a folder of checkouts (--kimodo DIR or $KX_KIMODO_DEPS) made
ready by tests/bench/setup_kimodo.sh; nothing of it is in this project. When it cannot be
loaded the row says why and the other figures are still printed:

    /usr/bin/python3 tests/bench/kimodo_anchor.py --build build --kimodo DIR
"""
import argparse
import os
import statistics
import sys
import tempfile
import time
import types

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
SOURCE = os.path.normpath(os.path.join(HERE, "..", ".."))
DATA = os.environ.get("KX_TEST_DATA") or os.path.join(SOURCE, "tests", "data")
# Kimodo's own model outputs of the examples (../shared, when the project sits beside it)
KIMODO_REAL = os.path.join(SOURCE, "..", "shared", "kimodo", "kimodo-real")
# the checkouts setup_kimodo.sh expects, and what each brings
CHECKOUTS = (("kimodo", "kimodo"), ("bvhio", "bvhio"), ("spatial-transform", "SpatialTransform"),
             ("einops", "einops"), ("PyGLM", "glm"))


def load_kimodo(deps):
    """(functions, None) or (None, why not)."""
    if not deps:
        return None, "no --kimodo DIR (or KX_KIMODO_DEPS): see tests/bench/setup_kimodo.sh"
    for sub, _ in CHECKOUTS:
        if not os.path.isdir(os.path.join(deps, sub)):
            return None, "%s has no %s/ checkout (setup_kimodo.sh)" % (deps, sub)
    for sub, _ in CHECKOUTS:
        p = os.path.join(deps, sub)
        if p not in sys.path:
            sys.path.insert(0, p)
    try:
        import torch
    except ImportError as e:
        return None, "torch: %s (Debian's python3-torch: setup_kimodo.sh)" % e
    torch.set_num_threads(1)  # as the figure: one thread
    # kimodo/__init__.py and kimodo/exports/__init__.py import the model and every exporter
    # (transformers, mujoco, ...): the two packages are made empty and their modules loaded
    for name, sub in (("kimodo", "kimodo"), ("kimodo.exports", os.path.join("kimodo", "exports"))):
        if name not in sys.modules:
            m = types.ModuleType(name)
            m.__path__ = [os.path.join(deps, "kimodo", sub)]
            sys.modules[name] = m
    try:
        import glm  # noqa: F401  (PyGLM, built in place by setup_kimodo.sh)
        import bvhio  # noqa: F401
        from kimodo.exports.bvh import save_motion_bvh
        from kimodo.exports.motion_io import save_kimodo_npz
        from kimodo.skeleton import global_rots_to_local_rots
        from kimodo.skeleton.registry import build_skeleton
    except Exception as e:  # any import failure is a reason to print
        return None, "Kimodo's export code did not load: %s: %s" % (type(e).__name__, e)
    return {"torch": torch, "npz": save_kimodo_npz, "bvh": save_motion_bvh,
            "g2l": global_rots_to_local_rots, "sk77": build_skeleton(77)}, None


def model_output(clip, build, scratch):
    """The model's output dict for a clip, as generate.py gets it (somaskel77): Kimodo's own
    model.npz when ../shared is there, else our Kimodo NPZ of the example (the same arrays)."""
    p = os.path.join(KIMODO_REAL, clip, "model.npz")
    if not os.path.isfile(p):
        import subprocess
        p = os.path.join(scratch, clip + ".npz")
        subprocess.run([os.path.join(build, "bin", "kimodo-export"), "convert", "--to", "npz",
                        "--overwrite", "--output", p[:-4],
                        os.path.join(DATA, "examples", clip, "motion.npz")],
                       check=True, stderr=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
    with np.load(p) as z:
        return {k: z[k] for k in z.files}


def time_kimodo(k, output, out_dir, reps):
    """(npz ms, bvh ms), minima over reps: generate.py's steps for one sample."""
    torch = k["torch"]
    sk = k["sk77"]
    t_npz, t_bvh = [], []
    for r in range(reps + 1):
        t0 = time.perf_counter()
        k["npz"](os.path.join(out_dir, "kimodo.npz"), output)
        t1 = time.perf_counter()
        joints_pos = torch.from_numpy(output["posed_joints"])
        joints_rot = torch.from_numpy(output["global_rot_mats"])
        local = k["g2l"](joints_rot, sk)
        root = joints_pos[:, sk.root_idx, :]
        k["bvh"](os.path.join(out_dir, "kimodo.bvh"), local, root, skeleton=sk, fps=30.0)
        t2 = time.perf_counter()
        if r:  # the first is a warm-up
            t_npz.append((t1 - t0) * 1e3)
            t_bvh.append((t2 - t1) * 1e3)
    return min(t_npz), min(t_bvh)


def time_numpy(clip, out_dir, reps):
    """The numpy stand-ins of tests/tools on the example (30 -> 77, np.savez, BVH text)."""
    sys.path.insert(0, os.path.join(SOURCE, "tests", "tools"))
    import kimodo_bvh_ref
    import kimodo_ref
    with np.load(os.path.join(DATA, "examples", clip, "motion.npz")) as z:
        inputs = {k: z[k] for k in z.files}
    ts = []
    for r in range(reps + 1):
        t0 = time.perf_counter()
        out = kimodo_ref.kimodo_npz_arrays(inputs, "somaskel30")
        np.savez(os.path.join(out_dir, "ref.npz"), **out)
        text = kimodo_bvh_ref.bvh_text(out["global_rot_mats"].astype(np.float64),
                                       out["root_positions"], 30.0)
        with open(os.path.join(out_dir, "ref.bvh"), "w", encoding="utf-8") as f:
            f.write(text)
        if r:
            ts.append((time.perf_counter() - t0) * 1e3)
    return min(ts)


def time_ours(clips, build, requests, args=()):
    """{clip: daemon elapsed_ms median} for npz+bvh of each example, one request in flight;
    args: the daemon's extra flags."""
    os.environ.setdefault("KX_BIN", os.path.join(build, "bin"))
    sys.path.insert(0, os.path.join(SOURCE, "tests", "integration"))
    import kxtest
    out = {}
    with kxtest.Daemon(args=list(args)) as d:
        with kxtest.Conn(unix=d.sock_path) as c:
            for clip in clips:
                arrays = kxtest.load_example(clip)
                ms = []
                for i in range(requests + 5):
                    r = c.export(arrays, skeleton="somaskel30", formats=["npz", "bvh"],
                                 output="anchor/%s_%d" % (clip, i % 4), overwrite=True)
                    if not r.get("ok"):
                        raise RuntimeError("daemon: %s" % r)
                    if i >= 5:
                        ms.append(r["elapsed_ms"])
                out[clip] = statistics.median(ms)
    return out


def anchor_rows(build, deps, reps=5, requests=200):
    """(rows, absent reason or None); a row: clip, frames, kimodo npz/bvh ms (None when
    absent), numpy ms, ours ms, ours ms with --reuse-replaced."""
    clips = sorted(c for c in os.listdir(os.path.join(DATA, "examples")) if c.startswith("soma"))
    k, why = load_kimodo(deps)
    rows = []
    with tempfile.TemporaryDirectory(prefix="kx-anchor-") as scratch:
        ours = time_ours(clips, build, requests)
        reuse = time_ours(clips, build, requests, ["--reuse-replaced"])
        for clip in clips:
            output = model_output(clip, build, scratch)
            kn = kb = None
            if k:
                kn, kb = time_kimodo(k, output, scratch, reps)
            rows.append((clip, output["posed_joints"].shape[0], kn, kb,
                         time_numpy(clip, scratch, reps), ours[clip], reuse[clip]))
    return rows, why


def anchor_lines(rows, why):
    out = []
    if why:
        out.append("| 8 | Kimodo's own exporter | | absent | | %s |" % why)
    for clip, T, kn, kb, npy, ours, reuse in rows:
        if kn is not None:
            out.append("| 8 | %s (%d frames), Kimodo's own save_kimodo_npz + BVH (bvhio, torch 1 "
                       "thread) | | %.2f ms (npz %.2f, bvh %.2f) | | ours %.3f ms: %.0f× faster "
                       "(with --reuse-replaced %.3f ms: %.0f×); the numpy stand-ins %.2f ms, "
                       "%.1f× faster than Kimodo's own (ours %.0f× them) |" % (
                           clip, T, kn + kb, kn, kb, ours, (kn + kb) / ours, reuse,
                           (kn + kb) / reuse, npy, (kn + kb) / npy, npy / ours))
        else:
            out.append("| 8 | %s (%d frames), numpy stand-ins (tests/tools) | | %.2f ms | | ours "
                       "%.3f ms: %.0f× faster (with --reuse-replaced %.3f ms) |" % (
                           clip, T, npy, ours, npy / ours, reuse))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", default=os.path.join(SOURCE, "build"))
    ap.add_argument("--kimodo", default=os.environ.get("KX_KIMODO_DEPS"),
                    help="folder of the checkouts setup_kimodo.sh made ready")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--requests", type=int, default=200)
    a = ap.parse_args()
    rows, why = anchor_rows(os.path.abspath(a.build), a.kimodo, a.reps, a.requests)
    print("load average (1 min) %.2f; ours: the daemon's elapsed_ms (median of %d), one "
          "request in flight, npz+bvh from the 30-joint example" % (os.getloadavg()[0],
                                                                    a.requests))
    print("| part | case | size | time | throughput | compared with |")
    print("| --- | --- | --- | --- | --- | --- |")
    print("\n".join(anchor_lines(rows, why)))


if __name__ == "__main__":
    main()
