"""The skeleton tables anchored outside themselves: forward kinematics of each skeleton's rest
joints (tests/data/skeletons/<skel>.json, from which gen_skeletons.py writes the C tables and
`--check`s them) with an example's own rotations reproduces that example's posed_joints,
which Kimodo's model wrote (tests/data/examples/*/motion.npz). Written from the convention in
Kimodo's README (p[j] = p[parent] + G[parent]·(n[j] − n[parent]), locals G[parent]ᵀ·G[j]),
numpy only: no project code is involved.

Measured (float32 data): G1 34 reproduces to at most 0.00025 mm, SOMA 30 to 0.0011 mm (finger
ends); the limit is 0.01 mm. tests/unit/engine/motion/test_skeleton.c checks the C tables the same way. The 77-joint SOMA table has no Kimodo example of its own: its 30 shared joints must
equal the 30-joint table's exactly (the daemon's 30 -> 77 rule relies on it)."""
import json
import os
import sys

import numpy as np

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_skeleton_fk")
TOL_MM = 0.01


def skeleton(name):
    with open(os.path.join(kxtest.DATA, "skeletons", name + ".json")) as f:
        return json.load(f)


def fk(parents, neutral, local, root):
    """Positions [T,J,3] from locals [T,J,3,3], the rest joints [J,3] and the root [T,3]."""
    T, J = local.shape[:2]
    G = np.empty_like(local)
    p = np.empty((T, J, 3))
    for j in range(J):
        k = parents[j]
        if k < 0:
            G[:, j] = local[:, j]
            p[:, j] = root
        else:
            check(k < j, "joint %d comes before its parent %d", j, k)
            G[:, j] = G[:, k] @ local[:, j]
            p[:, j] = p[:, k] + G[:, k] @ (neutral[j] - neutral[k])
    return p, G


@R.test
def test_fk_reproduces_kimodo_positions():
    """FK of every example's rest joints with its own rotations gives its posed_joints"""
    seen = set()
    for name in kxtest.examples():
        a = kxtest.load_example(name)
        skel = kxtest.skeleton_of(name)
        s = skeleton(skel)
        parents = s["parents"]
        neutral = np.asarray(s["neutral_joints_m"], dtype=np.float64)
        glob = a["global_rot_mats"].astype(np.float64)
        posed = a["posed_joints"].astype(np.float64)
        T, J = glob.shape[:2]
        check_equal(len(parents), J, "%s: joints in %s.json" % (name, skel))
        check_equal(neutral.shape, (J, 3), "%s: neutral_joints_m" % name)
        # the example's local rotations (it stores only globals): L = G[parent]ᵀ·G
        local = glob.copy()
        for j in range(J):
            if parents[j] >= 0:
                local[:, j] = np.swapaxes(glob[:, parents[j]], -1, -2) @ glob[:, j]
        p, G = fk(parents, neutral, local, posed[:, 0])
        err = 1000.0 * np.linalg.norm(p - posed, axis=-1)
        rot = np.abs(G - glob).max()
        worst = np.unravel_index(np.argmax(err), err.shape)
        log("%s (%s, %d frames): max %.5f mm, mean %.6f mm (worst %s, frame %d); "
            "globals rebuilt to %.1e" % (name, skel, T, err.max(), err.mean(),
                                         s["joint_names"][worst[1]], worst[0], rot))
        check(err.max() <= TOL_MM, "%s: FK is %.5f mm off posed_joints (<= %g) at %s",
              name, err.max(), TOL_MM, s["joint_names"][worst[1]])
        # the anchor must be able to fail: another skeleton's rest joints, or a bone longer
        # by 1 mm, are far off
        bad = neutral.copy()
        bad[J - 1] += np.array([0.001, 0.0, 0.0])
        pb, _ = fk(parents, bad, local, posed[:, 0])
        off = 1000.0 * np.linalg.norm(pb - posed, axis=-1).max()
        check(off > 0.5, "%s: a 1 mm longer last bone moves FK only %.4f mm", name, off)
        seen.add(skel)
    check_equal(sorted(seen), ["g1skel34", "somaskel30"], "skeletons covered by the examples")


@R.test
def test_somaskel77_shares_the_30_joints():
    """somaskel77's rest joints at index_in_somaskel77 are somaskel30's, names and values"""
    s30, s77 = skeleton("somaskel30"), skeleton("somaskel77")
    idx = s30["index_in_somaskel77"]
    n30 = np.asarray(s30["neutral_joints_m"], dtype=np.float64)
    n77 = np.asarray(s77["neutral_joints_m"], dtype=np.float64)
    names = [s77["joint_names"][i] for i in idx]
    check_equal(names, s30["joint_names"], "names at index_in_somaskel77")
    d = np.abs(n30 - n77[idx]).max()
    log("30 shared joints: largest difference %.3g m" % d)
    check(d == 0.0, "somaskel77's rest joints differ from somaskel30's by %g m", d)
    # parents map the same way: a 30-joint parent is the nearest 30-joint ancestor in 77
    in30 = {j77: j30 for j30, j77 in enumerate(idx)}
    for j30, j77 in enumerate(idx):
        k = s77["parents"][j77]
        while k >= 0 and k not in in30:
            k = s77["parents"][k]
        want = s30["parents"][j30]
        check_equal(in30.get(k, -1), want, "parent of %s" % s30["joint_names"][j30])


if __name__ == "__main__":
    sys.exit(R.run())
