#!/usr/bin/python3
"""Reference BVH writer for SOMA motions: an independent numpy implementation of the rules in
the Kimodo README (shared/kimodo/README.md, "BVH (SOMA)"), laid out as Kimodo's own exporter
writes the text (kimodo/exports/bvh.py): Python ``f"{v:.6f}"`` numbers, ``Frame Time`` as
``repr(1.0 / fps)``, Euler channels unwrapped over time like ``numpy.unwrap``.

The C exporter's tests compare against files this script writes; it needs only numpy and the
skeleton tables in tests/data/skeletons.

Usage:
  kimodo_bvh_ref.py INPUT.npz OUTPUT.bvh [--fps 30] [--stride K]
      INPUT holds a SOMA motion, 30 or 77 joints: global_rot_mats or local_rot_mats
      [T,J,3,3], optional root_positions [T,3] (else posed_joints[:, 0]).
  kimodo_bvh_ref.py --regen [--out-dir DIR]
      rewrites tests/data/reference/bvh/<example>.bvh (every 10th frame of each SOMA example)

Skeletons, local <-> global and the 30 -> 77 conversion come from kimodo_ref.py.
"""
import argparse
import json
import os
import sys

import numpy as np

import kimodo_ref  # skeletons, local <-> global, 30 -> 77: one implementation of those rules

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.environ.get("KX_TEST_DATA") or os.path.normpath(os.path.join(HERE, "..", "data"))
REGEN_STRIDE = 10

SIX = "Xposition Yposition Zposition Zrotation Yrotation Xrotation"
THREE = "Zrotation Yrotation Xrotation"


def soma77_global(motion):
    """Global rotations on somaskel77 [T,77,3,3] (float64) from a 30- or 77-joint motion,
    by kimodo_ref's rules (30 -> 77 through soma30_to_77, rounded to float32 as the daemon
    stores them)."""
    s77 = kimodo_ref.load_skeleton("somaskel77")
    if "global_rot_mats" in motion:
        rot = np.asarray(motion["global_rot_mats"], dtype=np.float64)
        is_global = True
    else:
        rot = np.asarray(motion["local_rot_mats"], dtype=np.float64)
        is_global = False
    J = rot.shape[1]
    if J == 77:
        return rot if is_global else kimodo_ref.global_from_local(rot, s77["parents"])
    if J != 30:
        raise ValueError("expected 30 or 77 joints, got %d" % J)
    s30 = kimodo_ref.load_skeleton("somaskel30")
    loc30 = kimodo_ref.local_from_global(rot, s30["parents"]) if is_global else rot
    _, glob77, _ = kimodo_ref.soma30_to_77(loc30, motion.get("root_positions"))
    return glob77


def euler_zyx_deg(r):
    """Intrinsic Z-Y-X angles (R = Rz Ry Rx) of [...,3,3], degrees, [..., (z, y, x)].
    y and z come from the first column; x from what remains, (Rz Ry)^T R, so the three angles
    rebuild R even at the gimbal lock, where z alone is arbitrary (0 is taken)."""
    cy = np.hypot(r[..., 0, 0], r[..., 1, 0])
    y = np.arctan2(-r[..., 2, 0], cy)
    z = np.where(cy > 1e-9, np.arctan2(r[..., 1, 0], r[..., 0, 0]), 0.0)
    cz, sz, cyy, sy = np.cos(z), np.sin(z), np.cos(y), np.sin(y)
    # rows 1 and 2 of (Rz Ry)^T applied to columns 1, 2 of R
    #   (Rz Ry)^T = [[cz cy, sz cy, -sy], [-sz, cz, 0], [cz sy, sz sy, cy]]
    m11 = -sz * r[..., 0, 1] + cz * r[..., 1, 1]
    m21 = cz * sy * r[..., 0, 1] + sz * sy * r[..., 1, 1] + cyy * r[..., 2, 1]
    x = np.arctan2(m21, m11)
    return np.degrees(np.stack([z, y, x], axis=-1))


def euler_zyx_deg_to_mat(a):
    z, y, x = np.radians(a[..., 0]), np.radians(a[..., 1]), np.radians(a[..., 2])

    def rot(axis, ang):
        c, s = np.cos(ang), np.sin(ang)
        m = np.zeros(ang.shape + (3, 3))
        i, j = [(1, 2), (2, 0), (0, 1)][axis]
        k = 3 - i - j
        m[..., k, k] = 1
        m[..., i, i] = c
        m[..., j, j] = c
        m[..., i, j] = -s
        m[..., j, i] = s
        return m

    return rot(2, z) @ rot(1, y) @ rot(0, x)


def dfs_order(parents):
    order = []

    def visit(j):
        order.append(j)
        for c in range(len(parents)):
            if parents[c] == j:
                visit(c)

    visit(parents.index(-1))
    return order


def bvh_text(g77, root_positions, fps):
    """The BVH text for global rotations [T,77,3,3] and root positions [T,3] (metres)."""
    s = kimodo_ref.load_skeleton("somaskel77")
    parents, names = [int(p) for p in s["parents"]], s["joint_names"]
    b = s["bvh_neutral_joints"]
    S = s["t_pose_global_offsets"].astype(np.float64)  # float32 values, exactly
    T = g77.shape[0]

    gp = np.einsum("tjab,jbc->tjac", g77, S)  # G' = G S
    lp = gp.copy()
    for j, p in enumerate(parents):
        if p >= 0:
            lp[:, j] = np.swapaxes(gp[:, p], -1, -2) @ gp[:, j]
    eul = np.degrees(np.unwrap(np.radians(euler_zyx_deg(lp)), axis=0))
    root_cm = np.asarray(root_positions, dtype=np.float64) * 100.0

    order = dfs_order(parents)
    depth = {}
    lines = ["HIERARCHY", "ROOT Root", "{", "  OFFSET 0 0 0", "  CHANNELS 6 " + SIX]
    stack = []  # open joints
    for j in order:
        p = parents[j]
        while stack and stack[-1] != p:
            lines.append("  " * depth[stack.pop()] + "}")
        depth[j] = 1 if p < 0 else depth[p] + 1
        ind = "  " * depth[j]
        off = np.array([0.0, 100.0, 0.0]) if p < 0 else (b[j] - b[p]) * 100.0
        lines.append(ind + "JOINT " + names[j])
        lines.append(ind + "{")
        lines.append(ind + "  OFFSET " + " ".join(f"{float(v):.6f}" for v in off))
        lines.append(ind + "  CHANNELS " + ("6 " + SIX if p < 0 else "3 " + THREE))
        stack.append(j)
    while stack:
        lines.append("  " * depth[stack.pop()] + "}")
    lines.append("}")
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {1.0 / float(fps)}"]
    for t in range(T):
        vals = [0.0] * 6
        for j in order:
            if parents[j] < 0:
                vals += root_cm[t].tolist()
            vals += eul[t, j].tolist()
        lines.append(" ".join(f"{float(v):.6f}" for v in vals))
    return "\n".join(lines) + "\n"


def motion_from_npz(path, stride=1):
    z = np.load(path)
    m = {k: z[k][::stride] for k in z.files}
    if "root_positions" not in m:
        m["root_positions"] = m["posed_joints"][:, 0]
    return m


def write_reference(npz_path, out_path, fps=30.0, stride=1):
    m = motion_from_npz(npz_path, stride)
    text = bvh_text(soma77_global(m), m["root_positions"], fps)
    with open(out_path, "w", encoding="utf-8") as f:
        f.write(text)


def regen(out_dir=None):
    out_dir = out_dir or os.path.join(DATA, "reference", "bvh")
    os.makedirs(out_dir, exist_ok=True)
    ex_dir = os.path.join(DATA, "examples")
    for name in sorted(os.listdir(ex_dir)):
        if name.startswith("soma"):
            out = os.path.join(out_dir, name + ".bvh")
            write_reference(os.path.join(ex_dir, name, "motion.npz"), out, 30.0, REGEN_STRIDE)
            print(out)


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("input", nargs="?")
    ap.add_argument("output", nargs="?")
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--stride", type=int, default=1)
    ap.add_argument("--regen", action="store_true")
    ap.add_argument("--out-dir", help="with --regen: write there instead of tests/data/reference/bvh")
    a = ap.parse_args(argv)
    if a.regen:
        regen(a.out_dir)
        return 0
    if not a.input or not a.output:
        ap.error("INPUT and OUTPUT are required (or --regen)")
    write_reference(a.input, a.output, a.fps, a.stride)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
