#!/usr/bin/env python3
"""Exported bytes stay the same: every example (and the SMPL-X synthetic clip) exported
through the daemon and through `convert`, in every format its skeleton has and with each
option's non-default choice, hashed and compared with tests/data/export_digests.json.

That file was written from the commit before the engine moved to daemon/engine (0b4c15e);
a change that alters exported bytes on purpose rewrites it (`--write`) and says why in its
commit. Hashes only: a mismatch names the file, the case and both digests.
"""
import hashlib
import json
import os
import shutil
import sys
import tempfile

import kxtest
from kxtest import check, log

DIGESTS = os.path.join(kxtest.DATA, "export_digests.json")
AMASS = os.path.join(kxtest.DATA, "amass", "smplx_synth_amass.npz")

FORMATS = {"soma": ["npz", "bvh", "glb"], "g1": ["npz", "csv", "glb", "tracker"],
           "smplx": ["npz", "amass", "glb"]}
# one non-default choice of each option, exported on its own (flag, formats it applies to)
VARIANTS = {
    "soma": [(["--compress"], "npz"), (["--bvh-rest", "standard_tpose"], "bvh"),
             (["--bvh-euler", "continuous"], "bvh"), (["--bvh-euler", "unwrapped"], "bvh"),
             (["--no-glb-mesh"], "glb")],
    "g1": [(["--csv-header"], "csv"), (["--g1-projection", "exact"], "csv"),
           (["--csv-quat", "xyzw"], "csv"), (["--csv-layout", "bones_seed"], "csv"),
           (["--tracker-fps", "30"], "tracker")],
    "smplx": [(["--no-amass-z-up"], "amass"), (["--betas", "0.5,-0.25"], "amass")],
}
MODEL = {"soma": "somaskel30", "g1": "g1skel34"}


def family(name):
    return name.split("-")[0]


def digest_tree(root):
    out = {}
    for dirpath, _, files in os.walk(root):
        for f in files:
            p = os.path.join(dirpath, f)
            with open(p, "rb") as fh:
                out[os.path.relpath(p, root)] = hashlib.sha256(fh.read()).hexdigest()
    return out


def convert_cases(tmp):
    """(case, {file: digest}) for every convert export."""
    inputs = [(n, kxtest.example_path(n), family(n)) for n in kxtest.examples()]
    inputs.append(("smplx_synth", AMASS, "smplx"))
    for name, path, fam in inputs:
        cases = [("default", [], ",".join(FORMATS[fam]))]
        cases += [(" ".join(flags), flags, fmt) for flags, fmt in VARIANTS[fam]]
        for label, flags, fmts in cases:
            out = os.path.join(tmp, "convert", name, label.replace(" ", "_").replace(",", "_"))
            r = kxtest.run_cli(["convert", "-o", out, "--to", fmts]
                               + flags + [path], quiet=True)
            check(r.rc == 0, "convert %s %s failed (%d): %s", name, label, r.rc, r.err)
            yield "convert %s %s" % (name, label), digest_tree(out)


def daemon_cases(d):
    for name in kxtest.examples():
        fam = family(name)
        stem = "daemon/%s" % name
        r = kxtest.run_cli(["push", "--socket", d.sock_path, "--skeleton", MODEL[fam],
                            "--output", stem, "--formats", ",".join(FORMATS[fam]),
                            kxtest.example_path(name)], quiet=True)
        check(r.rc == 0, "push %s failed (%d): %s", name, r.rc, r.err)
        got = {}
        for rel in r.lines():
            with open(d.path(rel), "rb") as fh:
                got[os.path.relpath(rel, "daemon")] = hashlib.sha256(fh.read()).hexdigest()
        yield "push %s" % name, got
        if fam != "soma":
            continue
        # the BVH before Kimodo's text became the default: bvh_euler "unwrapped"
        r = kxtest.run_cli(["push", "--socket", d.sock_path, "--skeleton", MODEL[fam],
                            "--output", stem + "_unwrapped", "--formats", "bvh",
                            "--bvh-euler", "unwrapped", kxtest.example_path(name)], quiet=True)
        check(r.rc == 0, "push %s --bvh-euler unwrapped failed (%d): %s", name, r.rc, r.err)
        got = {}
        for rel in r.lines():
            with open(d.path(rel), "rb") as fh:
                got[os.path.relpath(rel, "daemon")] = hashlib.sha256(fh.read()).hexdigest()
        yield "push %s --bvh-euler unwrapped" % name, got


def collect():
    tmp = tempfile.mkdtemp(prefix="kx-digests-")
    try:
        cases = dict(convert_cases(tmp))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    with kxtest.Daemon() as d:
        cases.update(daemon_cases(d))
    return cases


def main():
    if "--write" in sys.argv:
        cases = collect()
        with open(DIGESTS, "w") as f:
            json.dump(cases, f, indent=1, sort_keys=True)
            f.write("\n")
        print("wrote %d cases to %s" % (len(cases), DIGESTS))
        return 0
    t = kxtest.Runner("test_export_digests")

    @t.test
    def same_bytes():
        """every exported file has the digest recorded in tests/data/export_digests.json"""
        with open(DIGESTS) as f:
            want = json.load(f)
        got = collect()
        check(sorted(got) == sorted(want), "cases differ: got %s, recorded %s",
              sorted(set(got) - set(want)), sorted(set(want) - set(got)))
        bad = []
        files = 0
        for case, files_want in sorted(want.items()):
            for f, h in sorted(files_want.items()):
                files += 1
                g = got[case].get(f)
                if g != h:
                    bad.append("%s: %s: %s, recorded %s" % (case, f, g, h))
            for f in sorted(set(got[case]) - set(files_want)):
                bad.append("%s: %s written, not recorded" % (case, f))
        log("%d cases, %d files compared" % (len(want), files))
        check(not bad, "%d files differ:\n  %s", len(bad), "\n  ".join(bad[:40]))

    return t.run()


if __name__ == "__main__":
    sys.exit(main())
