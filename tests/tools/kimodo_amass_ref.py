"""Independent numpy reference of the AMASS SMPL-X export (daemon/engine/export/amass.c).

    Z_UP                                Kimodo (y-up, +z fwd) -> AMASS (z-up, +y fwd)
    synth_smplx(T, seed) -> (local [T,22,3,3] float32, root [T,3] float32)
                                        smooth random motion, including rotations near and at
                                        180 degrees and exactly 0
    axis_angle(R) -> [...,3]            via the quaternion with w >= 0
    rodrigues(aa) -> [...,3,3]
    amass_arrays(local, root, fps, z_up=True, betas=None) -> dict   expected file contents
    AMASS_KEYS                          key order as written
"""
import numpy as np

from kimodo_ref import load_skeleton

Z_UP = np.array([[-1.0, 0, 0], [0, 0, 1.0], [0, 1.0, 0]])
AMASS_KEYS = ("trans", "root_orient", "pose_body", "gender", "surface_model_type", "betas",
              "num_betas", "mocap_frame_rate", "pose_jaw", "pose_eye", "pose_hand",
              "mocap_time_length")


def rodrigues(aa):
    aa = np.asarray(aa, dtype=np.float64)
    theta = np.linalg.norm(aa, axis=-1, keepdims=True)
    safe = np.where(theta > 1e-12, theta, 1.0)
    k = aa / safe
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    zero = np.zeros_like(kx)
    K = np.stack([zero, -kz, ky, kz, zero, -kx, -ky, kx, zero], axis=-1).reshape(aa.shape[:-1] + (3, 3))
    th = theta[..., None]
    eye = np.broadcast_to(np.eye(3), K.shape)
    return eye + np.sin(th) * K + (1 - np.cos(th)) * (K @ K)


def _quat(R):
    """w x y z with w >= 0 (numpy per-matrix, Shepperd-free: eigen method for robustness)."""
    R = np.asarray(R, dtype=np.float64)
    flat = R.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for i, m in enumerate(flat):
        # Bar-Itzhack: the quaternion is the top eigenvector of a symmetric 4x4 matrix.
        K = np.array([
            [m[0, 0] - m[1, 1] - m[2, 2], m[1, 0] + m[0, 1], m[2, 0] + m[0, 2], m[2, 1] - m[1, 2]],
            [m[1, 0] + m[0, 1], m[1, 1] - m[0, 0] - m[2, 2], m[2, 1] + m[1, 2], m[0, 2] - m[2, 0]],
            [m[2, 0] + m[0, 2], m[2, 1] + m[1, 2], m[2, 2] - m[0, 0] - m[1, 1], m[1, 0] - m[0, 1]],
            [m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1], m[0, 0] + m[1, 1] + m[2, 2]],
        ]) / 3.0
        w, v = np.linalg.eigh(K)
        x, y, z, qw = v[:, np.argmax(w)]
        q = np.array([qw, x, y, z])
        if q[0] < 0:
            q = -q
        out[i] = q / np.linalg.norm(q)
    return out.reshape(R.shape[:-2] + (4,))


def axis_angle(R):
    q = _quat(R)
    w = np.clip(q[..., 0], -1.0, 1.0)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s[..., 0], w)[..., None]
    return np.where(s > 1e-12, v / np.where(s > 1e-12, s, 1.0) * angle, 2.0 * v)


def synth_smplx(T=60, seed=7):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, T)[:, None]
    # per joint a smooth axis-angle path; a few joints sweep through 180 degrees
    a0 = rng.normal(size=(22, 3)) * 0.6
    a1 = rng.normal(size=(22, 3)) * 0.6
    aa = a0[None] * (1 - t[..., None]) + a1[None] * t[..., None]
    axis = np.array([0.0, 0.0, 1.0])
    aa[:, 5] = axis * np.linspace(np.pi - 0.3, np.pi, T)[:, None]  # ends exactly at 180
    aa[:, 6] = 0.0  # exactly identity
    local = rodrigues(aa).astype(np.float32)
    root = np.stack([np.sin(3 * t[:, 0]), 0.9 + 0.05 * t[:, 0], 2.0 * t[:, 0]], axis=-1)
    return local, root.astype(np.float32)


def amass_arrays(local, root, fps, z_up=True, betas=None):
    sk = load_skeleton("smplx22")
    local = np.asarray(local, dtype=np.float32).astype(np.float64)
    root = np.asarray(root, dtype=np.float32).astype(np.float64)
    T = local.shape[0]
    A = Z_UP if z_up else np.eye(3)
    pelvis = sk["neutral_joints"][0]
    trans = root @ A.T - pelvis
    root_orient = axis_angle(A @ local[:, 0])
    pose_body = axis_angle(local[:, 1:22]).reshape(T, 63)
    b = np.asarray(sk["betas_16"] if betas is None else betas, dtype=np.float32)
    hands = np.asarray(sk["mean_hands_axis_angle_90"], dtype=np.float64)
    return {
        "trans": trans.astype(np.float32),
        "root_orient": root_orient.astype(np.float32),
        "pose_body": pose_body.astype(np.float32),
        "gender": np.array("neutral", dtype="<U7"),
        "surface_model_type": np.array("smplx", dtype="<U5"),
        "betas": b,
        "num_betas": np.array(len(b), dtype="<i8"),
        "mocap_frame_rate": np.array(float(fps), dtype="<f8"),
        "pose_jaw": np.zeros((T, 3), dtype="<f8"),
        "pose_eye": np.zeros((T, 6), dtype="<f8"),
        "pose_hand": np.tile(hands, (T, 1)),
        "mocap_time_length": np.array(T / float(fps), dtype="<f8"),
    }
