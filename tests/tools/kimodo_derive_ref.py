"""Independent numpy/scipy reference of Kimodo's complete_motion_dict derived fields and of
its resampling rule (kimodo/exports/motion_io.py, kimodo/motion_rep/{feet,smooth_root,
feature_utils}.py), to check daemon/engine/motion/{derive,smooth_root,resample}.c.

    foot_contacts(posed, skeleton, fps) -> bool [T,4]
    heading(posed, skeleton) -> float32 [T,2]
    smooth_root(root) -> float32 [T,3]       scipy splu of the sparse system, as Kimodo
    resample_frames(T, source_fps, target_fps) -> int

Numerics: float32 inputs, float64 computation (the C side does the same), results float32.
"""
import math

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import splu

FEET = {
    "somaskel77": ("LeftFoot", "LeftToeBase", "RightFoot", "RightToeBase"),
    "somaskel30": ("LeftFoot", "LeftToeBase", "RightFoot", "RightToeBase"),
    "g1skel34": ("left_ankle_roll_skel", "left_toe_base", "right_ankle_roll_skel", "right_toe_base"),
    "smplx22": ("left_ankle", "left_foot", "right_ankle", "right_foot"),
}


def _idx(skel, names):
    return [list(skel["joint_names"]).index(n) for n in names]


def foot_contacts(posed, skel, fps):
    """|v| < 0.15 m/s and y < 0.10 m for the first two left then right foot joints."""
    js = json_groups(skel)["feet"]
    p = posed.astype(np.float64)[:, js]
    v = np.zeros_like(p)
    if len(p) > 1:
        v[:-1] = fps * (p[1:] - p[:-1])
        v[-1] = v[-2]
    return (np.linalg.norm(v, axis=-1) < 0.15) & (p[..., 1] < 0.10)


def json_groups(skel):
    j = skel["json"]
    feet = j["left_foot_joints"][:2] + j["right_foot_joints"][:2]
    return {"feet": _idx(skel, feet), "hips": _idx(skel, j["hip_joints_right_left"])}


def heading(posed, skel):
    r, l = json_groups(skel)["hips"]
    d = posed[:, r].astype(np.float64) - posed[:, l].astype(np.float64)
    a = np.arctan2(d[:, 2], -d[:, 0])
    return np.stack([np.cos(a), np.sin(a)], -1).astype(np.float32)


def _admm(targets, x0, margins, iters=500, alpha=1.8):
    n = len(margins)
    rows, cols, data = [], [], []
    for i in range(1, n - 1):
        rows += [i, i, i]
        cols += [i - 1, i, i + 1]
        data += [-1.0, 2.0, -1.0]
    A = sparse.csr_matrix((data, (rows, cols)), shape=(n, n))
    M = A.T @ A
    rho = 0.25 * np.sqrt(max(abs(M.diagonal())))
    lu = splu((M + rho * sparse.eye(n)).tocsc())
    x, z, u = x0.copy(), np.zeros_like(x0), np.zeros_like(x0)
    for _ in range(iters):
        z[:] = x + u - targets
        nrm = np.linalg.norm(z, axis=1)
        m = nrm > margins
        z[m] *= (margins[m] / nrm[m])[:, None]
        z += targets
        u += alpha * (x - z)
        x[:] = lu.solve(rho * (z - u))
    return x


def smooth_root(root):
    """Kimodo's smooth_signal on the (x, z) path with 0.06 m margins; y unchanged."""
    root = np.asarray(root, np.float32)
    T = len(root)
    if T < 5:  # too short for the smoother (its coarsest level needs 3 points): unchanged
        return root.copy()
    x = root[:, [0, 2]].astype(np.float64)
    margins = np.full(T, 0.06)
    s = np.empty_like(x)
    s[:] = x.mean(axis=0, keepdims=True)
    levels = max(int(math.floor(math.log2(T))) - 4, 1)
    step = 2 ** levels
    while True:
        s[::step] = _admm(x[::step], s[::step], margins[::step])
        nxt = step // 2
        n_steps = len(s[::step])
        n_int = len(s[nxt::step])
        if n_int == n_steps:
            s[nxt::step][-1] = s[::step][-1] + (s[::step][-1] - s[::step][-2]) / 2
            n_int -= 1
        s[nxt::step][:n_int] = (s[::step][:-1] + s[::step][1:]) / 2
        if step == 1:
            break
        step //= 2
    out = root.copy()
    out[:, 0] = s[:, 0]
    out[:, 2] = s[:, 1]
    return out


def resample_frames(T, source_fps, target_fps):
    ratio = source_fps / target_fps
    step = round(ratio)
    if step >= 2 and abs(ratio - step) < 0.05:
        return len(range(0, T, step))
    return max(1, int(round(T * target_fps / source_fps)))
