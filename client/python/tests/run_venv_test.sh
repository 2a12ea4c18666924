#!/usr/bin/env bash
# Installs kimodo_export with pip into a fresh venv, offline, and runs the pytest suite
# against the installed copy (not the source tree).
#
#   run_venv_test.sh [PYTHON]     PYTHON: Debian's /usr/bin/python3 (numpy, pytest, venv)
#
# The venv sees the system's site-packages (Debian's numpy and pytest: there is no package
# index to fetch them from); pip builds the package with --no-build-isolation using the
# venv's own setuptools (from python3-venv's bundled wheels), which must therefore be
# checked to be the venv's. setuptools before 70.1 builds wheels through the `wheel`
# package: it comes from the system (Debian's python3-wheel) or, failing that, from
# python3-wheel-whl's wheel, installed offline into the venv.
# Env: KX_SOURCE (the repository), KX_BIN / KX_TEST_DATA (for the suite's daemons).
set -euo pipefail

PY=${1:-/usr/bin/python3}
HERE=$(cd "$(dirname "$0")" && pwd)
SOURCE=${KX_SOURCE:-$(cd "$HERE/../../.." && pwd)}
PKG=$SOURCE/client/python

say() { printf 'venv-test: %s\n' "$*"; }

WORK=$(mktemp -d "${TMPDIR:-/tmp}/kx-venv.XXXXXX")
trap 'rm -rf "$WORK"' EXIT

# pip must not look anywhere but where we say: no index, no configured find-links
export PIP_CONFIG_FILE=/dev/null PIP_NO_INPUT=1 PIP_DISABLE_PIP_VERSION_CHECK=1
unset PIP_FIND_LINKS PIP_INDEX_URL PIP_EXTRA_INDEX_URL PYTHONPATH || true
export PYTHONDONTWRITEBYTECODE=1

say "python: $PY ($("$PY" -c 'import sys; print(sys.version.split()[0])'))"
"$PY" -m venv --system-site-packages "$WORK/venv"
V=$WORK/venv/bin/python

# The venv's own setuptools, not the system's: its site-packages come first.
SETUPTOOLS=$("$V" -c 'import setuptools; print(setuptools.__version__, setuptools.__file__)')
say "setuptools: $SETUPTOOLS"
case "$SETUPTOOLS" in
  *" $WORK/venv/"*) ;;
  *) say "FAIL: the venv has no setuptools of its own (python3-venv's bundled wheel)"; exit 1 ;;
esac
say "pip: $("$V" -m pip --version)"

if ! "$V" -c 'import wheel' 2>/dev/null; then
  WHL=$(ls /usr/share/python-wheels/wheel-*.whl 2>/dev/null | head -n 1 || true)
  if [ -z "$WHL" ]; then
    say "FAIL: setuptools needs the 'wheel' package to build and there is none offline:"
    say "      install Debian's python3-wheel (or python3-wheel-whl)"
    exit 1
  fi
  say "wheel: not in the venv; installing $WHL offline"
  "$V" -m pip install --no-index --quiet "$WHL"
fi
say "wheel: $("$V" -c 'import wheel; print(wheel.__version__, wheel.__file__)')"

# Build from a copy: pip builds in the tree (build/, *.egg-info), which must stay clean.
cp -r "$PKG" "$WORK/src"
rm -rf "$WORK/src/build" "$WORK/src/src/"*.egg-info
"$V" -m pip install --no-build-isolation --no-index "$WORK/src"
"$V" -m pip show kimodo-export | sed 's/^/venv-test:   /'

# Outside the source tree, so nothing but the venv can provide the package.
cd "$WORK"
FILE=$("$V" -c 'import kimodo_export; print(kimodo_export.__file__)')
say "kimodo_export imported from $FILE"
case "$FILE" in
  "$WORK/venv/lib/"*/site-packages/kimodo_export/__init__.py) ;;
  *) say "FAIL: not the venv's installed copy"; exit 1 ;;
esac
"$V" -m kimodo_export --version

KX_PY_INSTALLED=1 "$V" -m pytest -q -rs -p no:cacheprovider "$PKG/tests"
say "passed"
