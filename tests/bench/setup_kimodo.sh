#!/bin/bash
# Makes a folder of checkouts ready for the benchmark's anchor, Kimodo's own export code
# (tests/bench/kimodo_anchor.py, run.py part 8):
#
#     bash tests/bench/setup_kimodo.sh DIR      (or KX_KIMODO_DEPS=DIR)
#     /usr/bin/python3 tests/bench/run.py --kimodo DIR ...
#
# DIR holds one checkout per package, by these names (git clone of each; none of their code
# is part of this project, and this script downloads nothing but Debian packages):
#   kimodo/             Kimodo's newer release (RydlrCS/kimodo; its kimodo/ package)
#   bvhio/              Wasserwecken/bvhio
#   spatial-transform/  Wasserwecken/spatial-transform (SpatialTransform)
#   einops/             arogozhnikov/einops (not packaged by Debian 12)
#   PyGLM/              Zuzu-Typ/PyGLM with its glm submodule (PyGLM_lib/glm); its C++
#                       extension is built here, in place
# It installs what Debian has: python3-torch (~62 MB of packages with what it pulls in; for
# the benchmark only, not in scripts/setup.sh), python3-scipy, and python3-dev and g++ for
# PyGLM. Building PyGLM takes several minutes.
set -euo pipefail
DIR=${1:-${KX_KIMODO_DEPS:-}}
if [ -z "$DIR" ] || [ ! -d "$DIR" ]; then
  echo "usage: $0 DIR (a folder of checkouts: kimodo bvhio spatial-transform einops PyGLM)" >&2
  exit 1
fi
DIR=$(cd "$DIR" && pwd)
missing=0
for sub in kimodo bvhio spatial-transform einops PyGLM; do
  if [ ! -d "$DIR/$sub" ]; then
    echo "$DIR/$sub: missing (git clone it there)" >&2
    missing=1
  fi
done
if [ ! -f "$DIR/PyGLM/PyGLM_lib/glm/glm/glm.hpp" ]; then
  echo "$DIR/PyGLM/PyGLM_lib/glm: empty (git submodule update --init in PyGLM)" >&2
  missing=1
fi
[ "$missing" = 0 ] || exit 1

need=()
for p in python3-torch python3-scipy python3-dev g++; do
  dpkg -s "$p" >/dev/null 2>&1 || need+=("$p")
done
if [ ${#need[@]} -gt 0 ]; then
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}"
fi

if ! ls "$DIR"/PyGLM/pyglm/glm*.so >/dev/null 2>&1; then
  (cd "$DIR/PyGLM" && /usr/bin/python3 setup.py build_ext --inplace >build.log 2>&1) || {
    echo "PyGLM did not build: $DIR/PyGLM/build.log" >&2
    exit 1
  }
fi

PYTHONPATH="$DIR/kimodo:$DIR/bvhio:$DIR/spatial-transform:$DIR/einops:$DIR/PyGLM" \
  /usr/bin/python3 -c "import torch, einops, glm, bvhio, SpatialTransform; print('ready: torch', torch.__version__, 'PyGLM', glm.version if hasattr(glm, 'version') else '?')"
echo "run: /usr/bin/python3 tests/bench/kimodo_anchor.py --kimodo $DIR  (or run.py --kimodo $DIR)"
