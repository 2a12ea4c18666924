#!/usr/bin/python3
"""Independent numpy reference of Kimodo's G1 MuJoCo qpos CSV rule (and of our "exact" rule).

Kimodo's golden CSVs are not available, so this script is the oracle for the C exporter
(daemon/engine/export/qpos_csv.c). It reads only the skeleton JSON and the MJCF (hinge axes and body
quaternions are parsed from the XML, as Kimodo's MujocoQposConverter does, and checked against
the JSON's mujoco_hinges), never the C tables.

Rule (kimodo/exports/mujoco.py, see /work/shared/kimodo/README.md):
  K = kimodo_to_mujoco_matrix; L = local rotations (G[j] = G[parent] L[j]).
  root: K p_root, quaternion w x y z of K G_pelvis K^T (Kimodo's matrix_to_quaternion:
        the candidate of the largest |component| is positive; we normalise it).
  hinge i (kimodo joint j, body quaternion Q, MuJoCo axis u):
        F = (K^T Q K)^T, L' = F L[j], a_k = K^T u, a = F a_k / |F a_k|;
        kimodo: (atan2(L'21, L'22), atan2(L'02, L'00), atan2(L'10, L'11)) . a
        exact:  2 atan2(q_xyz . a_k, q_w), q = quaternion of L' with q_w >= 0
                (the twist of L' about the hinge's own axis: the hinge angle whose rotation
                is closest to L'; MuJoCo's body frame is Q R(angle, u), and L' = Q_k^T L).

Usage:
  kimodo_g1_ref.py csv MOTION.npz OUT.csv [--exact] [--header]   full CSV of one clip
  kimodo_g1_ref.py regen                                          rewrite tests/data/reference/csv
"""
import glob
import json
import os
import sys
import xml.etree.ElementTree as ET

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.environ.get("KX_TEST_DATA") or os.path.normpath(os.path.join(HERE, "..", "data"))
REF_DIR = os.path.join(DATA, "reference", "csv")
ROOT_COLUMNS = ["root_x", "root_y", "root_z", "root_qw", "root_qx", "root_qy", "root_qz"]


def quat_to_mat(q):
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def mat_to_quat_kimodo(m):
    """[..., 3, 3] -> [..., 4] w x y z: Kimodo's (pytorch3d-style) candidate selection, so the
    largest-magnitude component is positive; normalised."""
    m = np.asarray(m, dtype=np.float64)
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    q_abs = np.sqrt(np.maximum(0.0, np.stack([
        1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22],
        axis=-1)))
    cand = np.stack([
        np.stack([q_abs[..., 0] ** 2, m21 - m12, m02 - m20, m10 - m01], axis=-1),
        np.stack([m21 - m12, q_abs[..., 1] ** 2, m10 + m01, m02 + m20], axis=-1),
        np.stack([m02 - m20, m10 + m01, q_abs[..., 2] ** 2, m12 + m21], axis=-1),
        np.stack([m10 - m01, m20 + m02, m21 + m12, q_abs[..., 3] ** 2], axis=-1),
    ], axis=-2)
    idx = np.argmax(q_abs, axis=-1)
    q = np.take_along_axis(cand, idx[..., None, None], axis=-2)[..., 0, :]
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def mat_to_quat_wpos(m):
    q = mat_to_quat_kimodo(m)
    return np.where(q[..., :1] < 0, -q, q)


class G1Model:
    def __init__(self, skel_json=None, mjcf=None):
        skel_json = skel_json or os.path.join(DATA, "skeletons", "g1skel34.json")
        mjcf = mjcf or os.path.join(DATA, "g1", "g1_mujoco22.xml")
        d = json.load(open(skel_json))
        self.names = d["joint_names"]
        self.parents = d["parents"]
        self.K = np.array(d["kimodo_to_mujoco_matrix"], dtype=np.float64)
        self.hinges = self._parse_mjcf(mjcf)
        table = d["mujoco_hinges"]
        assert len(table) == len(self.hinges) == 29
        for h, row in zip(self.hinges, table):  # the JSON table must say what the XML says
            assert h["joint"] == row["mujoco_joint"] and h["kimodo_index"] == row["kimodo_index"]
            assert np.allclose(h["axis"], row["axis_mujoco"], atol=0)
            assert np.allclose(h["quat"], row["body_quat_wxyz"], atol=0)
        Kt = self.K.T
        for h in self.hinges:
            F = (Kt @ quat_to_mat(h["quat"]) @ self.K).T
            ak = Kt @ np.asarray(h["axis"], dtype=np.float64)
            ak /= np.linalg.norm(ak)
            af = F @ ak
            h["F"], h["ak"], h["af"] = F, ak, af / np.linalg.norm(af)

    def _parse_mjcf(self, path):
        root = ET.parse(path).getroot()
        class_axis = {}
        for dc in root.iter("default"):
            j = dc.find("joint")
            if dc.get("class") and j is not None and j.get("axis"):
                class_axis[dc.get("class")] = [float(v) for v in j.get("axis").split()]
        parent_of = {c: p for p in root.iter() for c in p}
        hinges = []
        for j in root.find("worldbody").iter("joint"):  # document order = qpos order
            body = parent_of[j]
            axis = j.get("axis")
            axis = [float(v) for v in axis.split()] if axis else class_axis[j.get("class")]
            quat = [float(v) for v in body.get("quat", "1 0 0 0").split()]
            kname = j.get("name").replace("_joint", "_skel")
            hinges.append({"joint": j.get("name"), "body": body.get("name"), "axis": axis,
                           "quat": quat, "kimodo_index": self.names.index(kname)})
        return hinges

    def local_from_global(self, G):
        G = np.asarray(G, dtype=np.float64)
        L = np.empty_like(G)
        for j, p in enumerate(self.parents):
            L[:, j] = G[:, j] if p < 0 else np.einsum("tji,tjk->tik", G[:, p], G[:, j])
        return L

    def qpos(self, global_rot_mats, root_positions, exact=False):
        """float32 [T, 36] from global rotations [T, 34, 3, 3] and root positions [T, 3]."""
        G = np.asarray(global_rot_mats, dtype=np.float64)
        L = self.local_from_global(G)
        T = G.shape[0]
        K = self.K
        out = np.zeros((T, 36), dtype=np.float64)
        out[:, :3] = np.asarray(root_positions, dtype=np.float64) @ K.T
        out[:, 3:7] = mat_to_quat_kimodo(K[None] @ G[:, 0] @ K.T[None])
        for i, h in enumerate(self.hinges):
            Lp = h["F"][None] @ L[:, h["kimodo_index"]]
            if exact:
                q = mat_to_quat_wpos(Lp)
                out[:, 7 + i] = 2.0 * np.arctan2(q[:, 1:] @ h["ak"], q[:, 0])
            else:
                e = np.stack([np.arctan2(Lp[:, 2, 1], Lp[:, 2, 2]),
                              np.arctan2(Lp[:, 0, 2], Lp[:, 0, 0]),
                              np.arctan2(Lp[:, 1, 0], Lp[:, 1, 1])], axis=-1)
                out[:, 7 + i] = e @ h["af"]
        return out.astype(np.float32)

    def header(self):
        return ROOT_COLUMNS + [h["joint"] for h in self.hinges]


def load_example(npz_path):
    z = np.load(npz_path)
    G = z["global_rot_mats"]
    root = z["root_positions"] if "root_positions" in z else z["posed_joints"][:, 0]
    return G, root, z["posed_joints"]


def fmt(v):
    return "%.9g" % float(v)


def write_csv(path, rows, header=None):
    with open(path, "w") as f:
        if header:
            f.write(",".join(header) + "\n")
        for r in rows:
            f.write(",".join(fmt(v) for v in r) + "\n")


def reference_frames(T):
    frames = list(range(0, T, 10))
    if frames[-1] != T - 1:
        frames.append(T - 1)
    return frames


def regen():
    os.makedirs(REF_DIR, exist_ok=True)
    model = G1Model()
    for npz in sorted(glob.glob(os.path.join(DATA, "examples", "g1-*", "motion.npz"))):
        clip = os.path.basename(os.path.dirname(npz))
        G, root, _ = load_example(npz)
        for rule in ("kimodo", "exact"):
            q = model.qpos(G, root, exact=(rule == "exact"))
            path = os.path.join(REF_DIR, "%s.%s.csv" % (clip, rule))
            with open(path, "w") as f:
                f.write("# tests/tools/kimodo_g1_ref.py regen: frame index, then the 36 qpos "
                        "values (%s rule) of %s, T=%d\n" % (rule, clip, q.shape[0]))
                for t in reference_frames(q.shape[0]):
                    f.write("%d," % t + ",".join(fmt(v) for v in q[t]) + "\n")
            print(path)


def main(argv):
    if len(argv) >= 2 and argv[1] == "regen":
        regen()
        return 0
    if len(argv) >= 4 and argv[1] == "csv":
        model = G1Model()
        G, root, _ = load_example(argv[2])
        q = model.qpos(G, root, exact="--exact" in argv)
        write_csv(argv[3], q, model.header() if "--header" in argv else None)
        return 0
    sys.stderr.write(__doc__)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv))
