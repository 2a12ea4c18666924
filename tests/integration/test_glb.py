"""GLB (glTF 2.0 binary) files written by a live daemon for every example (SOMA 30-joint, G1),
a synthetic SMPL-X clip and a 2-sample batch of each of the four skeletons: the Khronos glTF
Validator (npm gltf-validator, tests/interop/gltf_validate.mjs) must report no error and no
warning; three.js's GLTFLoader + AnimationMixer (tests/interop/glb_threejs.mjs) must put every
joint within 0.5 mm of the motion's posed_joints on the first, middle and last frame and 20
random ones; the file's layout (chunks, nodes, skin, animation, extras) is read back here
with the standard library alone.

node and the npm packages `three` and `gltf-validator` are required (npm ci --prefix
tests/interop); without them the tests fail rather than skip."""
import json
import os
import struct
import subprocess

import numpy as np

import kxtest
from kxtest import check, check_equal, log

import kimodo_amass_ref as aref  # tests/tools, on the path through kxtest
import kimodo_ref

R = kxtest.Runner("test_glb")

INTEROP = os.path.join(kxtest.SOURCE, "tests", "interop")
VALIDATE = os.path.join(INTEROP, "gltf_validate.mjs")
THREEJS = os.path.join(INTEROP, "glb_threejs.mjs")
INSTALL_HINT = "install the npm deps with: npm ci --prefix tests/interop"
POS_TOL_MM = 0.5
RANDOM_FRAMES = 20
EXPORT_SKELETON = {"somaskel30": "somaskel77", "somaskel77": "somaskel77",
                   "g1skel34": "g1skel34", "smplx22": "smplx22"}


def node(script, *args):
    p = subprocess.run(["node", script, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                       timeout=600)
    check(p.returncode == 0, "node %s exited %d: %s (%s)", os.path.basename(script),
          p.returncode, p.stderr.decode(errors="replace").strip()[-800:], INSTALL_HINT)
    return p.stdout.decode()


def validate(paths, mesh=True):
    """Every file: 0 errors, 0 warnings from the Khronos validator."""
    for line in node(VALIDATE, *paths).splitlines():
        rep = json.loads(line)
        bad = [m for m in rep["messages"] if m["severity"] <= 1]
        check(rep["errors"] == 0 and rep["warnings"] == 0,
              "%s: validator %s: %d errors, %d warnings: %s", rep["file"], rep["validator"],
              rep["errors"], rep["warnings"], bad[:5])
        # without the mesh the skin is unused, which the validator reports as information
        allowed = set() if mesh else {"UNUSED_OBJECT"}
        other = [m["code"] for m in rep["messages"] if m["code"] not in allowed]
        check(not other, "%s: validator reports %s", rep["file"], other)
    log("glTF Validator: %d file(s), 0 errors, 0 warnings" % len(paths))


def frames_to_check(T, seed):
    rng = np.random.default_rng(seed)
    picked = {0, T // 2, T - 1} | set(int(f) for f in rng.integers(0, T, RANDOM_FRAMES))
    return sorted(picked)


def check_threejs(path, skeleton, posed, fps, what, mesh=True):
    """three.js world positions against posed [T,J,3] (metres)."""
    T = posed.shape[0]
    frames = frames_to_check(T, T)
    out = json.loads(node(THREEJS, path, ",".join(map(str, frames))))
    names = kimodo_ref.load_skeleton(skeleton)["joint_names"]
    check_equal(sorted(out["names"]), sorted(names), what + ": bones three.js read")
    check_equal(out["keys"], T, what + ": animation keys")
    want_t = np.array(frames, dtype=np.float32) / np.float32(fps)
    check(np.abs(np.array(out["times"]) - want_t).max() <= 1e-6, "%s: key times %s", what,
          out["times"][:4])
    check_equal(out["extras"], {"skeleton": skeleton, "fps": fps}, what + ": asset extras")
    check(out["generator"].startswith("kimodo-exportd "), "%s: generator %r", what,
          out["generator"])
    if mesh:
        check_equal(out["skinned_meshes"], 1, what + ": skinned meshes")
        check(100 <= out["vertices"] <= 1000, "%s: %d mesh vertices", what, out["vertices"])
    else:
        check_equal(out["skinned_meshes"], 0, what + ": skinned meshes (glb_mesh false)")
    idx = [out["names"].index(n) for n in names]
    got = np.asarray(out["positions"], dtype=np.float64)[:, idx]
    err = np.abs(got - posed[frames]) * 1000.0
    f, j, _ = np.unravel_index(np.argmax(err), err.shape)
    check(err.max() <= POS_TOL_MM, "%s: frame %d joint %s is %.4f mm off (three.js)", what,
          frames[f], names[j], err.max())
    log("%s: three.js joints within %.5f mm on %d frames of %d" % (what, err.max(), len(frames),
                                                                   T))


# ---- reading GLB ----------------------------------------------------------------------

def read_glb(path):
    """(document, bin bytes), the container checked: header, two chunks, 4-byte padding."""
    with open(path, "rb") as f:
        data = f.read()
    magic, version, length = struct.unpack_from("<III", data, 0)
    check_equal((magic, version, length), (0x46546C67, 2, len(data)), path + " header")
    jlen, jtype = struct.unpack_from("<II", data, 12)
    check(jtype == 0x4E4F534A and jlen % 4 == 0, "%s: JSON chunk %x of %d bytes", path, jtype,
          jlen)
    doc = json.loads(data[20:20 + jlen].decode("utf-8"))
    blen, btype = struct.unpack_from("<II", data, 20 + jlen)
    check(btype == 0x004E4942 and blen % 4 == 0, "%s: BIN chunk %x of %d bytes", path, btype,
          blen)
    check_equal(28 + jlen + blen, len(data), path + ": chunk lengths")
    return doc, data[28 + jlen:]


def accessor_array(doc, binary, i):
    a = doc["accessors"][i]
    v = doc["bufferViews"][a["bufferView"]]
    comps = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[a["type"]]
    dt = {5126: "<f4", 5121: "u1", 5123: "<u2"}[a["componentType"]]
    start = v.get("byteOffset", 0) + a.get("byteOffset", 0)
    check(start % 4 == 0, "accessor %d starts at byte %d", i, start)
    n = a["count"] * comps
    return np.frombuffer(binary, dtype=dt, count=n, offset=start).reshape(a["count"], comps)


def quat_xyzw_to_mat(q):
    x, y, z, w = (q[..., i] for i in range(4))
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def check_layout(path, skeleton, local, root, fps, mesh=True):
    """Nodes, skin and animation read back against the skeleton and the motion."""
    doc, binary = read_glb(path)
    sk = kimodo_ref.load_skeleton(skeleton)
    names, parents, neutral = sk["joint_names"], sk["parents"], sk["neutral_joints"]
    J, T = len(names), local.shape[0]
    nodes = doc["nodes"]
    check_equal([n["name"] for n in nodes[:J]], list(names), path + ": joint node names")
    for j in range(J):
        kids = [c for c in range(J) if parents[c] == j]
        check_equal(nodes[j].get("children", []), kids, "%s: children of %s" % (path, names[j]))
        off = neutral[j] - (neutral[parents[j]] if parents[j] >= 0 else 0.0)
        check(np.abs(np.array(nodes[j]["translation"]) - off).max() < 1e-6,
              "%s: %s rest translation", path, names[j])
        check("rotation" not in nodes[j], "%s: %s has a rest rotation", path, names[j])
    skin = doc["skins"][0]
    check_equal(skin["joints"], list(range(J)), path + ": skin joints")
    ibm = accessor_array(doc, binary, skin["inverseBindMatrices"]).reshape(J, 4, 4)
    check(np.abs(ibm[:, 3, :3] + neutral).max() < 1e-6, "%s: inverse bind matrices", path)
    check_equal(len(nodes), J + (1 if mesh else 0), path + ": node count")
    check_equal("meshes" in doc, mesh, path + ": a mesh")
    anim = doc["animations"][0]
    check_equal(len(anim["channels"]), J + 1, path + ": channels")
    check(all(s["interpolation"] == "LINEAR" for s in anim["samplers"]), "%s: interpolation",
          path)
    for c in anim["channels"]:
        s = anim["samplers"][c["sampler"]]
        out = accessor_array(doc, binary, s["output"]).astype(np.float64)
        j, what = c["target"]["node"], c["target"]["path"]
        if what == "translation":
            check_equal(j, 0, path + ": translation channel node")
            check(np.abs(out - root).max() < 1e-6, "%s: root translation keys", path)
            continue
        check(np.abs(np.linalg.norm(out, axis=-1) - 1).max() < 1e-6, "%s: %s keys not unit",
              path, names[j])
        dev = np.abs(quat_xyzw_to_mat(out) - local[:, j]).max()
        check(dev < 1e-5, "%s: %s rotation keys are %.2g off the motion", path, names[j], dev)
        check(np.all(np.sum(out[1:] * out[:-1], axis=-1) >= 0), "%s: %s keys flip sign", path,
              names[j])
    t = accessor_array(doc, binary, anim["samplers"][0]["input"])[:, 0]
    check(np.all(t == np.arange(T, dtype=np.float32) / np.float32(fps)), "%s: key times", path)


# ---- the daemon -----------------------------------------------------------------------

def export(d, arrays, **fields):
    with d.connect(timeout=300) as c:
        r = c.export(arrays, **fields)
    code, msg = kxtest.reply_error(r)
    check(code is None, "%s: error %s: %s", fields.get("output"), code, msg)
    return r


def example_inputs(name, frames=None):
    a = kxtest.load_example(name)
    if frames is not None:
        a = kxtest.clip(a, frames)
    return {k: a[k] for k in ("posed_joints", "global_rot_mats", "foot_contacts")}


def smplx_inputs(seed):
    local, root = aref.synth_smplx(90, seed)
    return {"local_rot_mats": local, "root_positions": root}


def expected(inputs, skeleton):
    """(local [T,J,3,3], root [T,3], posed [T,J,3]) on the export skeleton."""
    k = kimodo_ref.kimodo_npz_arrays(inputs, skeleton)
    return (k["local_rot_mats"].astype(np.float64), k["root_positions"].astype(np.float64),
            k["posed_joints"].astype(np.float64))


def as_77(inputs30):
    """The same motion as a somaskel77 input: the 77-joint locals and the root."""
    local, root, _ = expected(inputs30, "somaskel30")
    return {"local_rot_mats": local.astype(np.float32), "root_positions": root.astype(np.float32)}


def check_file(d, rel, inputs, skeleton, fps, mesh=True):
    sk = EXPORT_SKELETON[skeleton]
    local, root, posed = expected(inputs, skeleton)
    check_layout(d.path(rel), sk, local, root, fps, mesh)
    check_threejs(d.path(rel), sk, posed, fps, rel, mesh)


# ---- tests ------------------------------------------------------------------------------

@R.test
def test_tools_installed(d):
    """node, three and gltf-validator at the versions tests/interop/package.json pins"""
    with open(os.path.join(INTEROP, "package.json")) as f:
        pinned = json.load(f)["dependencies"]
    for pkg in ("three", "gltf-validator"):
        meta = os.path.join(INTEROP, "node_modules", pkg, "package.json")
        check(os.path.isfile(meta), "%s is not installed (%s)", pkg, INSTALL_HINT)
        with open(meta) as f:
            check_equal(json.load(f)["version"], pinned[pkg], pkg + " version")
    log("three %s, gltf-validator %s" % (pinned["three"], pinned["gltf-validator"]))


@R.test
def test_every_example(d):
    """every example (SOMA 30-joint, G1) and a synthetic SMPL-X clip as one-sample GLBs"""
    cases = [(n, kxtest.skeleton_of(n), example_inputs(n)) for n in kxtest.examples()]
    cases.append(("smplx_synth", "smplx22", smplx_inputs(7)))
    paths = []
    for name, skel, inputs in cases:
        stem = "single/" + name
        r = export(d, inputs, skeleton=skel, output=stem, formats=["glb"])
        check_equal(r["paths"], [stem + ".glb"], name + " paths")
        check_file(d, stem + ".glb", inputs, skel, 30.0)
        paths.append(d.path(stem + ".glb"))
    validate(paths)
    check_equal(sorted(set(kxtest.skeleton_of(n) for n in kxtest.examples())),
                ["g1skel34", "somaskel30"], "skeletons of the examples")


@R.test
def test_batches(d):
    """a 2-sample batch of each skeleton writes S/b_00.glb and S/b_01.glb, at 24 fps"""
    soma = [n for n in kxtest.examples() if kxtest.skeleton_of(n) == "somaskel30"][:2]
    g1 = [n for n in kxtest.examples() if kxtest.skeleton_of(n) == "g1skel34"][:2]

    def pair(names):
        T = min(kxtest.load_example(n)["global_rot_mats"].shape[0] for n in names)
        return [example_inputs(n, T) for n in names]

    soma30 = pair(soma)
    batches = {"somaskel30": soma30, "somaskel77": [as_77(s) for s in soma30],
               "g1skel34": pair(g1), "smplx22": [smplx_inputs(7), smplx_inputs(11)]}
    paths = []
    for skel, per in batches.items():
        batch = {k: np.stack([p[k] for p in per]) for k in per[0]}
        stem = "batch/" + skel
        r = export(d, batch, skeleton=skel, output=stem, formats=["glb"], fps=24)
        want = ["%s/%s_%02d.glb" % (stem, skel, b) for b in range(2)]
        check_equal(r["paths"], want, skel + " batch paths")
        check(not os.path.exists(d.path(stem + ".glb")), "a batch also wrote %s.glb", stem)
        for rel, inputs in zip(want, per):
            check_file(d, rel, inputs, skel, 24.0)
            paths.append(d.path(rel))
    validate(paths)


@R.test
def test_no_mesh(d):
    """glb_mesh false: the skeleton alone (no mesh, no body node), still valid and animated"""
    cases = [("soma", "somaskel30", example_inputs(kxtest.examples()[-1])),
             ("g1", "g1skel34", example_inputs(kxtest.examples()[0])),
             ("smplx", "smplx22", smplx_inputs(11))]
    paths = []
    for name, skel, inputs in cases:
        stem = "nomesh/" + name
        with_mesh = export(d, inputs, skeleton=skel, output=stem + "_mesh", formats=["glb"])
        export(d, inputs, skeleton=skel, output=stem, formats=["glb"], glb_mesh=False)
        check_file(d, stem + ".glb", inputs, skel, 30.0, mesh=False)
        a = os.path.getsize(d.path(stem + ".glb"))
        b = os.path.getsize(d.path(with_mesh["paths"][0]))
        log("%s: %d bytes without the mesh, %d with it" % (name, a, b))
        check(a < b, "%s: the file without the mesh is not smaller", name)
        paths.append(d.path(stem + ".glb"))
    validate(paths, mesh=False)


@R.test
def test_bad_option(d):
    """glb_mesh that is not a bool is bad_request naming glb_mesh, and nothing is written"""
    inputs = example_inputs(kxtest.examples()[0], 10)
    before = kxtest.snapshot(d.root)
    with d.connect(timeout=60) as c:
        r = c.export(inputs, skeleton="g1skel34", output="bad/g1", formats=["glb"],
                     glb_mesh="no")
    code, msg = kxtest.reply_error(r)
    check_equal(code, "bad_request", "error code")
    check("glb_mesh" in msg, "message %r does not name glb_mesh", msg)
    check(not kxtest.tree_diff(before, kxtest.snapshot(d.root)), "the output root changed")


if __name__ == "__main__":
    raise SystemExit(R.run_with_daemon())
