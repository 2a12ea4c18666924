#!/usr/bin/env python3
"""convert and push --each as a newcomer uses them: several folders keep their own names
under OUTDIR, inputs that map to one output stem are refused together (never one replacing
another, with or without --overwrite), --to takes the formats each file's skeleton has and
says what it left out, an absolute --output is a local path."""
import os
import shutil
import sys
import tempfile

import numpy as np

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_convert_inputs")


def convert(*args, cwd=None):
    return kxtest.run_cli(["convert"] + list(args))


def tree(root):
    out = {}
    for dp, _, fs in os.walk(root):
        for f in fs:
            p = os.path.join(dp, f)
            with open(p, "rb") as fh:
                out[os.path.relpath(p, root)] = fh.read()
    return out


def soma_bvh(tmp, name, frames):
    """A BVH of the first SOMA example cut to `frames` frames (a distinct clip per length)."""
    a = kxtest.load_example([e for e in kxtest.examples() if e.startswith("soma")][0])
    src = os.path.join(tmp, "src_%d.npz" % frames)
    np.savez(src, **{k: v[:frames] for k, v in a.items()})
    out = os.path.join(tmp, "bvh_%d" % frames)
    r = convert("-o", out, "--to", "bvh", src)
    check(r.rc == 0, "making a BVH: %s", r.err)
    return os.path.join(out, "src_%d.bvh" % frames)


def collision_folder(tmp):
    """Four example folders (each motion.npz) and a folder with walk.bvh + walk.npz and
    run.bvh + run.bvh.bvh."""
    names = [e for e in kxtest.examples() if e.startswith("soma")]
    args = [os.path.join(kxtest.EXAMPLES_DIR, n) for n in names]
    clips = os.path.join(tmp, "clips")
    os.mkdir(clips)
    shutil.copy(soma_bvh(tmp, "walk", 40), os.path.join(clips, "walk.bvh"))
    a = kxtest.load_example(names[1])
    np.savez(os.path.join(clips, "walk.npz"), **{k: v[:50] for k, v in a.items()})
    shutil.copy(soma_bvh(tmp, "run", 60), os.path.join(clips, "run.bvh"))
    shutil.copy(soma_bvh(tmp, "run2", 70), os.path.join(clips, "run.bvh.bvh"))
    shutil.copy(soma_bvh(tmp, "jump", 80), os.path.join(clips, "jump.bvh"))
    return names, args + [clips]


@R.test
def test_folders_and_collisions():
    """four example folders and a folder of colliding clips: every distinct clip written
    once under its folder's name, each collision refused naming both inputs, nothing of
    one input replaced by another's, exit 2; again with --overwrite"""
    tmp = tempfile.mkdtemp()
    try:
        names, args = collision_folder(tmp)
        out = os.path.join(tmp, "out")
        for round_ in ("first", "--overwrite"):
            extra = ["--overwrite"] if round_ == "--overwrite" else []
            r = convert("-o", out, "--to", "npz", *extra, *args)
            check_equal(r.rc, 2, "%s: exit status with collisions" % round_)
            got = tree(out)
            log("%s: %s" % (round_, sorted(got)))
            want = sorted(["%s/motion.npz" % n for n in names] + ["clips/jump.npz"])
            check_equal(sorted(got), want, "%s: files written" % round_)
            for stem, a, b in (("walk", "walk.bvh", "walk.npz"), ("run", "run.bvh", "run.bvh.bvh")):
                line = [l for l in r.err.splitlines() if l.startswith("failed: ") and
                        l.split(": ")[1].endswith("clips/" + a)]
                check(line and "'clips/%s'" % stem in line[0] and line[0].endswith(
                    "(rename one, or write them apart)") and ("clips/" + b) in line[0],
                      "%s: no collision line for %s naming %s: %s", round_, a, b, r.err)
            check("failed 4" in r.err, "%s: summary: %s", round_, r.err)
            # the example clips kept their own frames: nothing replaced one with another
            for n in names:
                with np.load(os.path.join(out, n, "motion.npz")) as z:
                    check_equal(len(z["posed_joints"]),
                                len(kxtest.load_example(n)["posed_joints"]), n + " frames")
    finally:
        shutil.rmtree(tmp)


@R.test
def test_push_each_collisions():
    """push --each refuses colliding inputs the same way and pushes the others"""
    tmp = tempfile.mkdtemp()
    d = kxtest.Daemon().start()
    try:
        names, args = collision_folder(tmp)
        r = kxtest.run_cli(["push", "--socket", d.sock_path, "--each", "-o", "each",
                            "--formats", "npz", *args])
        check_equal(r.rc, 2, "exit status with collisions")
        want = sorted(["each/%s/motion.npz" % n for n in names] + ["each/clips/jump.npz"])
        check_equal(sorted(r.lines()), want, "paths pushed")
        check(r.err.count("neither is written") == 4, "collision lines: %s", r.err)
        d.stop()
    finally:
        d.kill()
        shutil.rmtree(tmp)


@R.test
def test_to_where_it_applies():
    """--to bvh,csv,npz,glb of the examples folder: each file in what its skeleton has,
    exit 0, the left-out formats listed; --to all; a --to format no input has is an error"""
    tmp = tempfile.mkdtemp()
    try:
        out = os.path.join(tmp, "out")
        r = convert("-o", out, "--to", "bvh,csv,npz,glb", kxtest.EXAMPLES_DIR)
        check_equal(r.rc, 0, "exit status: %s" % r.err)
        got = sorted(tree(out))
        for n in kxtest.examples():
            fmts = ("bvh", "npz", "glb") if n.startswith("soma") else ("csv", "npz", "glb")
            for f in fmts:
                check("%s/motion.%s" % (n, f) in got, "%s/motion.%s missing", n, f)
        check_equal(len(got), 3 * len(kxtest.examples()), "files")
        check("left out: bvh for 4 g1skel34 files (g1skel34 has no bvh)" in r.err,
              "summary lacks the BVH left out: %s", r.err)
        check("left out: csv for 4 somaskel30 files (somaskel30 has no csv)" in r.err,
              "summary lacks the CSV left out: %s", r.err)
        out2 = os.path.join(tmp, "all")
        r = convert("-o", out2, "--to", "all", kxtest.EXAMPLES_DIR)
        check_equal(r.rc, 0, "--to all: %s" % r.err)
        every = sorted("%s/motion%s" % (n, f) for n in kxtest.examples() for f in
                       ((".bvh", ".npz", ".glb", ".fbx") if n.startswith("soma")
                        else (".csv", ".npz", ".glb", ".fbx", "_tracker.npz")))
        check_equal(sorted(tree(out2)), every, "--to all writes what every skeleton has")
        g1 = [os.path.join(kxtest.EXAMPLES_DIR, n) for n in kxtest.examples() if n.startswith("g1")]
        r = convert("-o", os.path.join(tmp, "none"), "--to", "bvh", *g1)
        check(r.rc != 0 and "--to bvh: no input's skeleton has it" in r.err,
              "--to bvh of G1 files only: %d %s", r.rc, r.err)
        r = convert("-o", os.path.join(tmp, "none"), "--to", "gltf", *g1)
        check(r.rc == 1 and "'gltf' is not a format" in r.err, "--to gltf: %d %s", r.rc, r.err)
    finally:
        shutil.rmtree(tmp)


@R.test
def test_absolute_output():
    """convert --output "$PWD/abs/walk" motion.npz writes abs/walk.npz"""
    tmp = tempfile.mkdtemp()
    try:
        stem = os.path.join(tmp, "abs", "walk")
        r = convert("--output", stem, "--to", "npz",
                    kxtest.example_path(kxtest.examples()[0]))
        check_equal(r.rc, 0, "exit status: %s" % r.err)
        check_equal(sorted(tree(tmp)), ["abs/walk.npz"], "files")
    finally:
        shutil.rmtree(tmp)


if __name__ == "__main__":
    sys.exit(R.run())
