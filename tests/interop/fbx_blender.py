"""Reads FBX files with Blender's own importer (bpy.ops.import_scene.fbx) and reports, per
file, what it built: armatures, their bones, actions, the scene's frame rate and the bones'
world head positions at the frames asked, turned back into Kimodo's axes (Blender is Z up,
the file Y up, so Kimodo (x, y, z) = Blender (X, Z, -Y)) in metres.

    blender -b --factory-startup --python fbx_blender.py -- JOBS.json OUT.json

JOBS.json: [{"file": PATH, "frames": [t, ...]}, ...], frames counted from 0 (Blender's
importer puts frame t at scene frame 1 + t). One Blender run for many files: its start-up
is slow. OUT.json: a list of reports in the same order; a file the importer refuses gets
{"error": message}."""
import json
import sys

import numpy as np

# Debian 12's Blender 3.4 add-ons predate numpy 1.24, which removed np.bool.
if not hasattr(np, "bool"):
    np.bool = bool

import bpy  # noqa: E402


def empty_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)


def report(path, frames):
    empty_scene()
    try:
        res = bpy.ops.import_scene.fbx(filepath=path)
    except Exception as e:  # the importer raises on files it cannot read
        return {"error": "%s: %s" % (type(e).__name__, e)}
    if "FINISHED" not in res:
        return {"error": "import returned %s" % sorted(res)}
    scene = bpy.context.scene
    arms = [o for o in scene.objects if o.type == "ARMATURE"]
    out = {
        "armatures": len(arms),
        "actions": len(bpy.data.actions),
        "meshes": len([o for o in scene.objects if o.type == "MESH"]),
        "fps": scene.render.fps / scene.render.fps_base,
        "frame_range": list(bpy.data.actions[0].frame_range) if bpy.data.actions else None,
    }
    if len(arms) != 1:
        return out
    arm = arms[0]
    out["bones"] = [b.name for b in arm.data.bones]
    heads = []
    for t in frames:
        scene.frame_set(1 + t)
        mw = arm.matrix_world
        row = []
        for pb in arm.pose.bones:
            h = mw @ pb.head
            row.append([h.x, h.z, -h.y])
        heads.append(row)
    out["heads"] = heads
    return out


def main():
    argv = sys.argv[sys.argv.index("--") + 1:]
    with open(argv[0]) as f:
        jobs = json.load(f)
    reports = [dict(report(j["file"], j["frames"]), file=j["file"]) for j in jobs]
    with open(argv[1], "w") as f:
        json.dump(reports, f)


main()
