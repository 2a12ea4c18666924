"""Independent numpy reference of Kimodo's motion rules (what daemon/engine/motion/motion.c does).

Run with Debian's /usr/bin/python3 (numpy). Other tests import this module; keep these
names and signatures stable:

    SKELETON_NAMES                      ("somaskel30", "somaskel77", "g1skel34", "smplx22")
    NPZ_KEY_ORDER                       Kimodo NPZ key order of the known arrays
    KNOWN_ARRAYS                        the 7 array names the protocol knows
    skeleton_dir() -> str               tests/data/skeletons (or $KX_TEST_DATA/skeletons)
    load_skeleton(name) -> dict         JSON fields as numpy arrays (see below)
    global_from_local(local, parents)   [T,J,3,3] -> [T,J,3,3]   G[j] = G[parent] L[j]
    local_from_global(glob, parents)    [T,J,3,3] -> [T,J,3,3]   L[j] = G[parent]^T G[j]
    fk(glob, parents, neutral, root=None) -> [T,J,3]
                                        p[j] = p[parent] + G[parent] (n[j] - n[parent]),
                                        root at root[t] (n[0] when None)
    soma30_to_77(local30, root) -> (local77, global77, posed77)
    kimodo_npz_arrays(inputs, skeleton_name) -> dict
                                        the arrays of the Kimodo NPZ for ONE sample, in NPZ
                                        key order: local_rot_mats, global_rot_mats,
                                        posed_joints, root_positions, then smooth_root_pos,
                                        foot_contacts, global_root_heading when given, then
                                        every other input array (passed through, float64 ->
                                        float32). Float arrays float32, foot_contacts bool.
    rotation_error(m) -> (ortho, det)   max |R^T R - I| and |det R - 1| per matrix

load_skeleton(name) returns a dict with "name", "joint_names" (list), "parents" (int array),
"neutral_joints" (float64 [J,3]) and, where the JSON has them, "bvh_neutral_joints",
"t_pose_global_offsets" (float32 [J,3,3]), "relaxed_hands_local" (float32 [J,3,3]),
"index_in_somaskel77" (int array), "rest_pose_local_rots", "mujoco_hinges" (list of dicts),
"kimodo_to_mujoco" (float64 [3,3]), "betas_16" (float32), "mean_hands_axis_angle_90"
(float64), plus "json" (the raw dict).

Numerics mirror the C side: inputs are cast to float32 first (as the daemon stores them),
everything is computed in float64 and results are rounded to float32.
"""
import json
import os

import numpy as np

SKELETON_NAMES = ("somaskel30", "somaskel77", "g1skel34", "smplx22")
KNOWN_ARRAYS = ("posed_joints", "global_rot_mats", "local_rot_mats", "foot_contacts",
                "smooth_root_pos", "root_positions", "global_root_heading")
NPZ_KEY_ORDER = ("local_rot_mats", "global_rot_mats", "posed_joints", "root_positions",
                 "smooth_root_pos", "foot_contacts", "global_root_heading")

_cache = {}


def skeleton_dir():
    data = os.environ.get("KX_TEST_DATA")
    if not data:
        data = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "data")
    return os.path.join(data, "skeletons")


def load_skeleton(name):
    if name in _cache:
        return _cache[name]
    if name not in SKELETON_NAMES:
        raise ValueError("unknown skeleton %r" % name)
    with open(os.path.join(skeleton_dir(), name + ".json"), encoding="utf-8") as f:
        d = json.load(f)
    s = {
        "name": name,
        "json": d,
        "joint_names": list(d["joint_names"]),
        "parents": np.asarray(d["parents"], dtype=np.int64),
        "neutral_joints": np.asarray(d["neutral_joints_m"], dtype=np.float64),
    }
    table = {
        "bvh_neutral_joints_m": ("bvh_neutral_joints", np.float64),
        "standard_t_pose_global_offsets_rots": ("t_pose_global_offsets", np.float32),
        "relaxed_hands_rest_pose_local_rots": ("relaxed_hands_local", np.float32),
        "index_in_somaskel77": ("index_in_somaskel77", np.int64),
        "rest_pose_local_rots": ("rest_pose_local_rots", np.float32),
        "kimodo_to_mujoco_matrix": ("kimodo_to_mujoco", np.float64),
        "betas_16": ("betas_16", np.float32),
        "mean_hands_axis_angle_90": ("mean_hands_axis_angle_90", np.float64),
    }
    for key, (field, dt) in table.items():
        if key in d:
            s[field] = np.asarray(d[key], dtype=dt)
    if "mujoco_hinges" in d:
        s["mujoco_hinges"] = d["mujoco_hinges"]
    _cache[name] = s
    return s


def global_from_local(local, parents):
    local = np.asarray(local, dtype=np.float64)
    out = np.empty_like(local)
    for j, p in enumerate(parents):
        if p < 0:
            out[:, j] = local[:, j]
        else:
            out[:, j] = np.einsum("tab,tbc->tac", out[:, p], local[:, j])
    return out


def local_from_global(glob, parents):
    glob = np.asarray(glob, dtype=np.float64)
    out = np.empty_like(glob)
    for j, p in enumerate(parents):
        if p < 0:
            out[:, j] = glob[:, j]
        else:
            out[:, j] = np.einsum("tba,tbc->tac", glob[:, p], glob[:, j])
    return out


def fk(glob, parents, neutral, root=None):
    glob = np.asarray(glob, dtype=np.float64)
    neutral = np.asarray(neutral, dtype=np.float64)
    T, J = glob.shape[:2]
    out = np.empty((T, J, 3), dtype=np.float64)
    for j, p in enumerate(parents):
        if p < 0:
            out[:, j] = neutral[j] if root is None else np.asarray(root, dtype=np.float64)
        else:
            out[:, j] = out[:, p] + np.einsum("tab,b->ta", glob[:, p], neutral[j] - neutral[p])
    return out


def soma30_to_77(local30, root):
    """30-joint local rotations [T,30,3,3] and root [T,3] -> float64 (local, global, posed) on 77."""
    s30, s77 = load_skeleton("somaskel30"), load_skeleton("somaskel77")
    local30 = np.asarray(local30, dtype=np.float64)
    T = local30.shape[0]
    local77 = np.broadcast_to(s77["relaxed_hands_local"].astype(np.float64),
                              (T, 77, 3, 3)).copy()
    local77[:, s30["index_in_somaskel77"]] = local30
    # stored as float32 before deriving (the C side keeps local_rot_mats in float32)
    local77 = local77.astype(np.float32).astype(np.float64)
    glob77 = global_from_local(local77, s77["parents"]).astype(np.float32)
    posed77 = fk(glob77, s77["parents"], s77["neutral_joints"], root)
    return local77, glob77.astype(np.float64), posed77


def rotation_error(m):
    m = np.asarray(m, dtype=np.float64)
    mtm = np.einsum("...ba,...bc->...ac", m, m)
    ortho = np.abs(mtm - np.eye(3)).max(axis=(-2, -1))
    det = np.abs(np.linalg.det(m) - 1.0)
    return ortho, det


def _f32(a):
    return np.asarray(a).astype(np.float32)


def kimodo_npz_arrays(inputs, skeleton_name):
    """inputs: one sample's arrays by protocol name ([T,...], any float dtype / bool)."""
    skel = load_skeleton(skeleton_name)
    parents = skel["parents"]
    loc = inputs.get("local_rot_mats")
    glo = inputs.get("global_rot_mats")
    if loc is None and glo is None:
        raise ValueError("local_rot_mats or global_rot_mats is required")
    loc = None if loc is None else _f32(loc)
    glo = None if glo is None else _f32(glo)
    if loc is None:
        loc = _f32(local_from_global(glo, parents))
    if glo is None:
        glo = _f32(global_from_local(loc, parents))
    T = loc.shape[0]

    if "root_positions" in inputs:
        root = _f32(inputs["root_positions"])
    elif "posed_joints" in inputs:
        root = _f32(inputs["posed_joints"])[:, 0]
    else:
        root = np.broadcast_to(_f32(skel["neutral_joints"][0]), (T, 3)).copy()

    if skeleton_name == "somaskel30":
        l77, g77, p77 = soma30_to_77(loc, root)
        loc, glo, posed = _f32(l77), _f32(g77), _f32(p77)
    elif "posed_joints" in inputs:
        posed = _f32(inputs["posed_joints"])
    else:
        posed = _f32(fk(glo, parents, skel["neutral_joints"], root))

    out = {"local_rot_mats": loc, "global_rot_mats": glo, "posed_joints": posed,
           "root_positions": root}
    for k in ("smooth_root_pos", "foot_contacts", "global_root_heading"):
        if k in inputs:
            out[k] = np.asarray(inputs[k]).astype(bool) if k == "foot_contacts" else _f32(inputs[k])
    for k, v in inputs.items():
        if k in KNOWN_ARRAYS:
            continue
        v = np.asarray(v)
        out[k] = v.astype(np.float32) if v.dtype.kind == "f" else v
    return out
