"""FBX files written by a live daemon (and by `convert`) for every example (SOMA 30-joint,
G1), a synthetic SMPL-X clip and a 2-sample batch of each of the four skeletons, read back
by the real tools:
- Blender's own FBX importer (`blender -b`, bpy.ops.import_scene.fbx, through
  tests/interop/fbx_blender.py, one Blender run for many files): one armature holding every
  joint as a bone, one action, the file's frame rate, and every bone head within 1 mm of the
  motion's posed_joints on 10 frames spread from the first to the last, the middle one and
  5 random ones;
- `assimp info` (assimp-utils): 1 animation, a node per joint (plus Assimp's root and, with
  the mesh, `body`) and an animation channel per joint;
- tests/interop/fbx_assimp (libassimp): Assimp's node tree and keys sampled against
  posed_joints within 1 mm, key times t / fps;
- the record tree read here (tests/tools/fbx_binary.py) for what no tool checks: unique
  object ids, Definitions counts matching the objects, connections naming objects that exist.
Mutated copies (a rotation curve's sign flipped, KeyTime scaled by 2, a curve node's
connection removed) must fail both Blender's and Assimp's checks.

blender, assimp-utils and libassimp-dev are required (scripts/setup.sh); without them the
tests fail rather than skip."""
import json
import os
import shutil
import subprocess
import tempfile

import numpy as np

import kxtest
from kxtest import check, check_equal, log

import fbx_binary as fb  # tests/tools, on the path through kxtest
import kimodo_amass_ref as aref
import kimodo_ref

R = kxtest.Runner("test_fbx")

INTEROP = os.path.join(kxtest.SOURCE, "tests", "interop")
BLENDER_SCRIPT = os.path.join(INTEROP, "fbx_blender.py")
FBX_ASSIMP = os.path.join(kxtest.BIN, "fbx_assimp")
INSTALL_HINT = "install blender, assimp-utils and libassimp-dev (scripts/setup.sh)"
POS_TOL_MM = 1.0
SPREAD_FRAMES = 10  # evenly spaced from the first frame to the last
RANDOM_FRAMES = 5
EXPORT_SKELETON = {"somaskel30": "somaskel77", "somaskel77": "somaskel77",
                   "g1skel34": "g1skel34", "smplx22": "smplx22"}
TMP = tempfile.mkdtemp(prefix="kx-fbx-")


class Case:
    """One FBX file and what it must show."""

    def __init__(self, path, skeleton, posed, fps, mesh=True, blender=True):
        self.path, self.skeleton, self.posed, self.fps = path, skeleton, posed, fps
        self.mesh, self.blender = mesh, blender
        self.names = list(kimodo_ref.load_skeleton(skeleton)["joint_names"])
        T = posed.shape[0]
        rng = np.random.default_rng(T)
        spread = np.linspace(0, T - 1, SPREAD_FRAMES).round().astype(int)
        self.frames = sorted({T // 2} | set(int(f) for f in spread)
                             | set(int(f) for f in rng.integers(0, T, RANDOM_FRAMES)))
        check(len(self.frames) >= SPREAD_FRAMES, "%s: %d frames to sample", path,
              len(self.frames))


# ---- the tools --------------------------------------------------------------------------

def run(argv, timeout=600):
    try:
        return subprocess.run(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              timeout=timeout)
    except FileNotFoundError:
        check(False, "%s is not installed (%s)", argv[0], INSTALL_HINT)


def blender_reports(cases):
    """Blender's report of each case's file, in one Blender run."""
    jobs = os.path.join(TMP, "blender_jobs.json")
    out = os.path.join(TMP, "blender_out.json")
    with open(jobs, "w") as f:
        json.dump([{"file": c.path, "frames": c.frames} for c in cases], f)
    p = run(["blender", "-b", "--factory-startup", "--python", BLENDER_SCRIPT, "--", jobs, out])
    check(p.returncode == 0 and os.path.isfile(out), "blender exited %d: %s", p.returncode,
          p.stderr.decode(errors="replace")[-800:])
    with open(out) as f:
        return json.load(f)


def blender_problems(c, rep):
    """What is wrong with Blender's reading of case c ([] when all is right)."""
    if "error" in rep:
        return ["import failed: " + rep["error"]]
    bad = []
    if rep["armatures"] != 1:
        return ["%d armatures" % rep["armatures"]]
    if rep["actions"] != 1:
        bad.append("%d actions" % rep["actions"])
    if sorted(rep["bones"]) != sorted(c.names):
        bad.append("bones %s are not the joints" % sorted(set(rep["bones"]) ^ set(c.names)))
        return bad
    if abs(rep["fps"] - c.fps) > 1e-6:
        bad.append("scene at %g fps" % rep["fps"])
    idx = [rep["bones"].index(n) for n in c.names]
    heads = np.asarray(rep["heads"], dtype=np.float64)[:, idx]
    err = np.abs(heads - c.posed[c.frames]).max(axis=-1) * 1000.0
    f, j = np.unravel_index(np.argmax(err), err.shape)
    if err.max() > POS_TOL_MM:
        bad.append("frame %d bone %s is %.3f mm off" % (c.frames[f], c.names[j], err.max()))
    c.blender_mm = err.max()
    return bad


def check_blender(cases):
    reps = blender_reports([c for c in cases if c.blender])
    for c, rep in zip([c for c in cases if c.blender], reps):
        bad = blender_problems(c, rep)
        check(not bad, "%s: Blender: %s", c.path, "; ".join(bad))
        check_equal(rep["meshes"], 1 if c.mesh else 0, c.path + ": Blender meshes")
    worst = max(c.blender_mm for c in cases if c.blender)
    log("Blender: %d files, one armature and one action each, bone heads within %.5f mm on "
        "%d+ frames" % (len(reps), worst, min(len(c.frames) for c in cases)))


def assimp_info(path):
    p = run(["assimp", "info", path], timeout=120)
    text = p.stdout.decode(errors="replace")
    got, nodes, in_tree = {}, [], False
    for line in text.splitlines():
        k, _, v = line.partition(":")
        k = k.strip()
        if k in ("Nodes", "Animations", "Animation Channels", "Meshes") and k not in got:
            got[k] = int(v.split()[0])
        if in_tree and line.strip():
            name = line.lstrip("\u2502\u251c\u2514\u2574 ").strip()
            nodes.append(name.split(" (mesh ")[0])
        in_tree = in_tree or line.startswith("Node hierarchy:")
    return p.returncode, got, nodes, text


def check_assimp_info(c):
    rc, got, nodes, text = assimp_info(c.path)
    check(rc == 0, "%s: assimp info exited %d: %s", c.path, rc, text[-400:])
    J = len(c.names)
    extra = ["RootNode"] + (["body"] if c.mesh else [])
    want = {"Animations": 1, "Animation Channels": J, "Nodes": J + len(extra),
            "Meshes": 1 if c.mesh else 0}
    check_equal(got, want, c.path + ": assimp info")
    check_equal(sorted(nodes), sorted(c.names + extra), c.path + ": assimp info's node tree")


def posed_npz(c):
    p = os.path.join(TMP, "posed_%d.npz" % abs(hash(c.path)))
    np.savez(p, posed_joints=c.posed.astype(np.float32))
    return p


def fbx_assimp(c, path=None):
    """(exit status, output) of tests/interop/fbx_assimp on the case's file (or `path`)."""
    check(os.access(FBX_ASSIMP, os.X_OK), "%s is not built (%s)", FBX_ASSIMP, INSTALL_HINT)
    p = run([FBX_ASSIMP, "--fbx", path or c.path, "--posed", posed_npz(c), "--skeleton",
             c.skeleton, "--fps", repr(c.fps)], timeout=300)
    return p.returncode, (p.stdout + p.stderr).decode(errors="replace").strip()


def check_continuous(what, xyz):
    """xyz [T,3] Euler X-Y-Z degrees: each frame's triple is, of the triples of the same
    rotation ((x, y, z) and (x+180, 180-y, z+180), each angle shifted by whole turns), the
    one nearest the frame before, so no curve jumps by 360 or flips by 180. Returns the
    largest step."""
    if len(xyz) < 2:
        return 0.0
    prev, cur = xyz[:-1], xyz[1:]
    alt = cur + np.array([180.0, 0.0, 180.0])
    alt[:, 1] = 180.0 - cur[:, 1]
    best = np.full(len(cur), np.inf)
    for cand in (cur, alt):
        near = cand + 360.0 * np.round((prev - cand) / 360.0)
        best = np.minimum(best, np.linalg.norm(near - prev, axis=1))
    step = np.linalg.norm(cur - prev, axis=1)
    t = int(np.argmax(step - best))
    check(step[t] <= best[t] + 1e-3, "%s: frame %d's Euler triple %s is %.3f degrees from the "
          "frame before where an equivalent one is %.3f", what, t + 1, cur[t], step[t], best[t])
    return float(step.max())


def check_tree(c):
    """Ids unique, Definitions counts = objects, connections between existing objects."""
    with open(c.path, "rb") as f:
        version, nodes, _ = fb.parse(f.read())
    check_equal(version, 7400, c.path + ": version")
    check_equal([n.name for n in nodes],
                ["FBXHeaderExtension", "FileId", "CreationTime", "Creator", "GlobalSettings",
                 "Documents", "References", "Definitions", "Objects", "Connections", "Takes"],
                c.path + ": top-level records")
    objs = next(n for n in nodes if n.name == "Objects").children
    ids = [o.props[0][1] for o in objs]
    check(len(ids) == len(set(ids)) and 0 not in ids, "%s: object ids not unique", c.path)
    kinds = {}
    for o in objs:
        kinds[o.name] = kinds.get(o.name, 0) + 1
    defs = next(n for n in nodes if n.name == "Definitions")
    counted = {t.props[0][1].decode(): t.first("Count").props[0][1] for t in defs.find("ObjectType")}
    counted.pop("GlobalSettings", None)
    check_equal(counted, kinds, c.path + ": Definitions counts")
    check_equal(defs.first("Count").props[0][1], sum(kinds.values()) + 1,
                c.path + ": Definitions total")
    J = len(c.names)
    models = [o for o in objs if o.name == "Model" and o.props[2][1] == b"LimbNode"]
    check_equal([fb.name_of(m) for m in models], c.names, c.path + ": LimbNode models")
    known = set(ids) | {0}
    conns = next(n for n in nodes if n.name == "Connections").children
    for cn in conns:
        check(cn.props[1][1] in known and cn.props[2][1] in known, "%s: connection %s to an "
              "unknown object", c.path, [p[1] for p in cn.props])
    check_equal(sum(1 for cn in conns if cn.props[0][1] == b"OP"), 4 * J + 4,
                c.path + ": OP connections")
    # every curve: a key per frame at t * 46186158000 / fps ticks, linear
    T = c.posed.shape[0]
    want_t = [round(t * 46186158000 / c.fps) for t in range(T)]
    by_id = {o.props[0][1]: o for o in objs}
    rot = {}
    for cn in conns:
        if cn.props[0][1] != b"OP" or not cn.props[3][1].startswith(b"d|"):
            continue
        curve = by_id[cn.props[1][1]]
        check_equal(curve.first("KeyTime").props[0][1], want_t, c.path + ": KeyTime")
        check_equal(curve.first("KeyAttrFlags").props[0][1], [4], c.path + ": linear keys")
        if fb.name_of(by_id[cn.props[2][1]]) == "R":
            axis = "XYZ".index(cn.props[3][1].decode()[-1])
            rot.setdefault(cn.props[2][1], [None] * 3)[axis] = \
                curve.first("KeyValueFloat").props[0][1]
    check_equal(len(rot), J, c.path + ": rotation curve nodes")
    c.max_step = max(check_continuous(c.path, np.asarray(v, dtype=np.float64).T)
                     for v in rot.values())
    gs = {p.props[0][1]: p.props[4][1] for p in
          next(n for n in nodes if n.name == "GlobalSettings").first("Properties70").children}
    check_equal([gs[k] for k in (b"UpAxis", b"UpAxisSign", b"FrontAxis", b"FrontAxisSign",
                                 b"CoordAxis", b"CoordAxisSign", b"UnitScaleFactor")],
                [1, 1, 2, 1, 0, 1, 1.0], c.path + ": axes and unit")
    check_equal(gs[b"CustomFrameRate"], c.fps, c.path + ": CustomFrameRate")
    check_equal(gs[b"TimeSpanStop"], round((c.posed.shape[0] - 1) * 46186158000 / c.fps),
                c.path + ": TimeSpanStop")


def check_all(cases):
    for c in cases:
        check_tree(c)
        check_assimp_info(c)
        rc, out = fbx_assimp(c)
        check(rc == 0, "%s: fbx_assimp: %s", c.path, out[-600:])
    log("records: ids unique, Definitions = objects, KeyTime t*46186158000/fps, Euler "
        "triples the nearest equivalent ones (largest step %.2f deg, through gimbal lock)"
        % max(c.max_step for c in cases))
    log("assimp info + fbx_assimp: %d files, 1 animation, a node and a channel per joint, "
        "joints within %g mm" % (len(cases), POS_TOL_MM))
    check_blender(cases)


# ---- the daemon ---------------------------------------------------------------------------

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


def posed_of(inputs, skeleton):
    return kimodo_ref.kimodo_npz_arrays(inputs, skeleton)["posed_joints"].astype(np.float64)


def as_77(inputs30):
    k = kimodo_ref.kimodo_npz_arrays(inputs30, "somaskel30")
    return {"local_rot_mats": k["local_rot_mats"], "root_positions": k["root_positions"]}


def single_cases(d, prefix="single/"):
    cases = [(n, kxtest.skeleton_of(n), example_inputs(n)) for n in kxtest.examples()]
    cases.append(("smplx_synth", "smplx22", smplx_inputs(7)))
    out = []
    for name, skel, inputs in cases:
        stem = prefix + name
        r = export(d, inputs, skeleton=skel, output=stem, formats=["fbx"])
        check_equal(r["paths"], [stem + ".fbx"], name + " paths")
        out.append(Case(d.path(stem + ".fbx"), EXPORT_SKELETON[skel], posed_of(inputs, skel),
                        30.0))
    return out


# ---- tests --------------------------------------------------------------------------------

@R.test
def test_tools_installed(d):
    """blender, assimp and tests/interop/fbx_assimp are there"""
    for tool in ("blender", "assimp"):
        check(shutil.which(tool) is not None, "%s is not installed (%s)", tool, INSTALL_HINT)
    check(os.access(FBX_ASSIMP, os.X_OK), "%s is not built (%s)", FBX_ASSIMP, INSTALL_HINT)
    p = run(["blender", "--version"], timeout=120)
    log(p.stdout.decode(errors="replace").splitlines()[0])


@R.test
def test_examples_and_batches(d):
    """every example, the SMPL-X clip and a 2-sample batch per skeleton (24 fps), read by
    Blender and Assimp"""
    cases = single_cases(d)
    soma = [n for n in kxtest.examples() if kxtest.skeleton_of(n) == "somaskel30"][:2]
    g1 = [n for n in kxtest.examples() if kxtest.skeleton_of(n) == "g1skel34"][:2]

    def pair(names):
        T = min(kxtest.load_example(n)["global_rot_mats"].shape[0] for n in names)
        return [example_inputs(n, T) for n in names]

    soma30 = pair(soma)
    batches = {"somaskel30": soma30, "somaskel77": [as_77(s) for s in soma30],
               "g1skel34": pair(g1), "smplx22": [smplx_inputs(7), smplx_inputs(11)]}
    for skel, per in batches.items():
        batch = {k: np.stack([p[k] for p in per]) for k in per[0]}
        stem = "batch/" + skel
        r = export(d, batch, skeleton=skel, output=stem, formats=["fbx"], fps=24)
        want = ["%s/%s_%02d.fbx" % (stem, skel, b) for b in range(2)]
        check_equal(r["paths"], want, skel + " batch paths")
        check(not os.path.exists(d.path(stem + ".fbx")), "a batch also wrote %s.fbx", stem)
        for rel, inputs in zip(want, per):
            cases.append(Case(d.path(rel), EXPORT_SKELETON[skel], posed_of(inputs, skel), 24.0))
    # a rate with no FBX time mode (CustomFrameRate): Assimp only, as Blender rounds the
    # scene rate to an integer
    inputs = example_inputs(kxtest.examples()[0], 60)
    export(d, inputs, skeleton="g1skel34", output="custom/g1", formats=["fbx"], fps=12.5)
    cases.append(Case(d.path("custom/g1.fbx"), "g1skel34", posed_of(inputs, "g1skel34"), 12.5,
                      blender=False))
    check_all(cases)


@R.test
def test_convert_and_no_mesh(d):
    """convert --to npz,fbx and --no-fbx-mesh: the same files, the skeleton alone smaller"""
    name = [n for n in kxtest.examples() if kxtest.skeleton_of(n) == "somaskel30"][0]
    cases = []
    sizes = {}
    for label, flags in (("mesh", []), ("nomesh", ["--no-fbx-mesh"])):
        out = os.path.join(TMP, "convert_" + label)
        r = kxtest.run_cli(["convert", "-o", out, "--to", "npz,fbx"] + flags
                           + [kxtest.example_path(name)])
        check(r.rc == 0, "convert failed (%d): %s", r.rc, r.err)
        check_equal(sorted(os.listdir(out)), ["motion.fbx", "motion.npz"], "convert outputs")
        with np.load(os.path.join(out, "motion.npz")) as z:
            posed = z["posed_joints"].astype(np.float64)
        path = os.path.join(out, "motion.fbx")
        sizes[label] = os.path.getsize(path)
        cases.append(Case(path, "somaskel77", posed, 30.0, mesh=(label == "mesh")))
    check(sizes["nomesh"] < sizes["mesh"], "no smaller without the mesh: %s", sizes)
    log("convert: %d bytes with the mesh, %d without" % (sizes["mesh"], sizes["nomesh"]))
    # the daemon writes the same bytes as convert
    r = export(d, example_inputs(name), skeleton="somaskel30", output="same/" + name,
               formats=["fbx"])
    with open(d.path(r["paths"][0]), "rb") as a, open(cases[0].path, "rb") as b:
        check(a.read() == b.read(), "the daemon's FBX differs from convert's")
    check_all(cases)


# ---- mutations ----------------------------------------------------------------------------

def mutate(src, dst, how):
    """Writes a corrupted copy of src: "sign" negates the rotation curve (d|X, d|Y or d|Z of
    an R node) that moves most, "keytime" doubles every KeyTime, "connection" drops the OP
    link of that curve's node to its joint's Lcl Rotation. Returns what was changed."""
    with open(src, "rb") as f:
        version, nodes, footer = fb.parse(f.read())
    by_id = fb.objects_by_id(nodes)
    conns = next(n for n in nodes if n.name == "Connections")
    curves = [o for o in by_id.values() if o.name == "AnimationCurve"]
    parent = {cn.props[1][1]: cn.props[2][1] for cn in conns.children
              if cn.props[0][1] == b"OP" and cn.props[3][1].startswith(b"d|")}

    def values(o):
        return o.first("KeyValueFloat").props[0][1]

    rot = [o for o in curves if fb.name_of(by_id[parent[o.props[0][1]]]) == "R"]
    target = max(rot, key=lambda o: max(values(o)) - min(values(o)))
    cid = target.props[0][1]
    node_id = parent[cid]
    if how == "sign":
        kv = target.first("KeyValueFloat")
        kv.props[0] = (b"f", [-v for v in values(target)])
        what = "rotation curve %d negated (range %.1f deg)" % (cid, max(values(target))
                                                               - min(values(target)))
    elif how == "keytime":
        for o in curves:
            kt = o.first("KeyTime")
            kt.props[0] = (b"l", [2 * t for t in kt.props[0][1]])
        what = "KeyTime x 2"
    elif how == "connection":
        conns.children = [cn for cn in conns.children
                          if not (cn.props[0][1] == b"OP" and cn.props[1][1] == node_id)]
        what = "curve node %d's OP connection removed" % node_id
    with open(dst, "wb") as f:
        f.write(fb.write(version, nodes, footer))
    return what


@R.test
def test_mutations(d):
    """a sign flip in one curve, KeyTime scaled by 2, a missing connection: Blender's and
    Assimp's checks both fail on each"""
    base = single_cases(d, "mutations/")
    base = [next(c for c in base if c.skeleton == s) for s in ("somaskel77", "g1skel34")]
    mutants = []
    for c in base:
        for how in ("sign", "keytime", "connection"):
            dst = os.path.join(TMP, "mut_%s_%s.fbx" % (c.skeleton, how))
            what = mutate(c.path, dst, how)
            m = Case(dst, c.skeleton, c.posed, c.fps)
            m.how, m.what = how, what
            mutants.append(m)
    # the untouched files pass the same checks (so the failures below are the mutations')
    reps = blender_reports(base + mutants)
    for c, rep in zip(base, reps):
        check(not blender_problems(c, rep), "%s: Blender: %s", c.path, blender_problems(c, rep))
        rc, out = fbx_assimp(c)
        check(rc == 0, "%s: fbx_assimp: %s", c.path, out[-300:])
    for m, rep in zip(mutants, reps[len(base):]):
        bad = blender_problems(m, rep)
        check(bad, "%s (%s): Blender's check passed", m.path, m.what)
        rc, out = fbx_assimp(m)
        check(rc != 0, "%s (%s): fbx_assimp passed: %s", m.path, m.what, out)
        log("%s %s: %s -> Blender: %s; Assimp: %s" % (m.skeleton, m.how, m.what, bad[0],
                                                      out.splitlines()[-1][:120]))


@R.test
def test_bad_option(d):
    """fbx_mesh that is not a bool is bad_request naming fbx_mesh, and nothing is written"""
    inputs = example_inputs(kxtest.examples()[0], 10)
    before = kxtest.snapshot(d.root)
    with d.connect(timeout=60) as c:
        r = c.export(inputs, skeleton="g1skel34", output="bad/g1", formats=["fbx"],
                     fbx_mesh="no")
    code, msg = kxtest.reply_error(r)
    check_equal(code, "bad_request", "error code")
    check("fbx_mesh" in msg, "message %r does not name fbx_mesh", msg)
    check(not kxtest.tree_diff(before, kxtest.snapshot(d.root)), "the output root changed")


if __name__ == "__main__":
    try:
        raise SystemExit(R.run_with_daemon())
    finally:
        shutil.rmtree(TMP, ignore_errors=True)
