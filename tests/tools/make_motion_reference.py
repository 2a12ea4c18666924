#!/usr/bin/python3
"""Writes tests/data/reference/: the first frames of Kimodo examples as raw inputs and the
arrays kimodo_ref.kimodo_npz_arrays expects for them, for the C unit tests (which cannot
import numpy and should not depend on the NPZ reader).

    /usr/bin/python3 tests/tools/make_motion_reference.py

Files: <example>.<role>.<array>.<ext>, raw little-endian C-order, ext f32 (float32) or u8
(bool); role is "input" or "expected". motion_reference.json lists, per example, the input
skeleton, the frame count and every file with its shape.
"""
import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import kimodo_ref  # noqa: E402

DATA = os.path.join(HERE, "..", "data")
OUT = os.path.join(DATA, "reference")
FRAMES = 8
EXAMPLES = [("soma-01_single_text_prompt", "somaskel30"), ("g1-01_single_text_prompt", "g1skel34")]


def write(name, role, key, arr, index):
    if arr.dtype == np.bool_:
        ext, raw = "u8", arr.astype(np.uint8)
    else:
        ext, raw = "f32", arr.astype("<f4")
    fname = "%s.%s.%s.%s" % (name, role, key, ext)
    with open(os.path.join(OUT, fname), "wb") as f:
        f.write(np.ascontiguousarray(raw).tobytes())
    index[role][key] = {"file": fname, "dtype": "|u1" if ext == "u8" else "<f4",
                        "shape": list(arr.shape)}


def main():
    os.makedirs(OUT, exist_ok=True)
    meta = {"_about": "made by tests/tools/make_motion_reference.py from tests/data/examples "
                      "with tests/tools/kimodo_ref.py", "frames": FRAMES, "examples": {}}
    for name, skel in EXAMPLES:
        z = np.load(os.path.join(DATA, "examples", name, "motion.npz"))
        inputs = {k: z[k][:FRAMES] for k in z.files}
        expected = kimodo_ref.kimodo_npz_arrays(inputs, skel)
        index = {"skeleton": skel, "input": {}, "expected": {}}
        for k, v in inputs.items():
            write(name, "input", k, v, index)
        for k, v in expected.items():
            write(name, "expected", k, v, index)
        meta["examples"][name] = index
    with open(os.path.join(OUT, "motion_reference.json"), "w", encoding="utf-8") as f:
        json.dump(meta, f, indent=1, sort_keys=True)
        f.write("\n")


if __name__ == "__main__":
    main()
