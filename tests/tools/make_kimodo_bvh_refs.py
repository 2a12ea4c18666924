#!/usr/bin/env python3
"""Writes tests/data/kimodo_bvh/<clip>/ from ../shared/kimodo/kimodo-real (Kimodo's own files)
for a clean clone: every STEP-th frame of each SOMA clip's model output (model.npz: the
rotation and root arrays only) and the same frames of Kimodo's BVH files (kimodo.bvh:
generate.py's, which ../shared/kimodo/golden/*/motion.bvh equals byte for byte; conv.bvh:
kimodo_convert's), Frames set to the lines kept. Each motion line depends on its own frame
only, so the kept lines are what Kimodo writes for the kept frames.

    /usr/bin/python3 tests/tools/make_kimodo_bvh_refs.py [--shared ../shared/kimodo]
"""
import argparse
import os

import numpy as np

STEP = 15
KEYS = ("local_rot_mats", "global_rot_mats", "root_positions")


def thin_bvh(src, dst):
    lines = open(src, encoding="utf-8").read().split("\n")
    i = lines.index("MOTION")
    rows = [r for r in lines[i + 3:] if r][::STEP]
    head = lines[:i + 1] + ["Frames: %d" % len(rows), lines[i + 2]]
    with open(dst, "w", encoding="utf-8", newline="\n") as f:
        f.write("\n".join(head + rows) + "\n")


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser()
    ap.add_argument("--shared", default=os.path.join(here, "..", "..", "..", "shared", "kimodo"))
    a = ap.parse_args()
    real = os.path.join(a.shared, "kimodo-real")
    out = os.path.join(here, "..", "data", "kimodo_bvh")
    for clip in sorted(c for c in os.listdir(real) if c.startswith("soma-")):
        d = os.path.join(out, clip)
        os.makedirs(d, exist_ok=True)
        with np.load(os.path.join(real, clip, "model.npz")) as z:
            np.savez(os.path.join(d, "model.npz"),
                     **{k: np.ascontiguousarray(z[k][::STEP]) for k in KEYS})
        for name in ("kimodo.bvh", "conv.bvh"):
            thin_bvh(os.path.join(real, clip, name), os.path.join(d, name))
        print("wrote", d)


if __name__ == "__main__":
    main()
