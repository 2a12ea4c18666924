#!/usr/bin/env bash
# Builds the production targets (the daemon, the CLI, the libraries; no tests) the way a
# user or a packager would, into temporary folders, and fails on any warning:
#   gcc and clang x Debug, Release, RelWithDebInfo, MinSizeRel, without KX_WERROR: the
#     output must hold no warning (compiler, linker or CMake);
#   gcc and clang x Release, MinSizeRel with -DKX_WERROR=ON: the build must succeed.
# Usage: scripts/check_builds.sh [SOURCE_DIR]   (KX_CHECK_CCS="gcc clang", KX_CHECK_JOBS=2)
set -uo pipefail
src=$(cd "${1:-$(dirname "$0")/..}" && pwd)
ccs=${KX_CHECK_CCS:-gcc clang}
jobs=${KX_CHECK_JOBS:-2}
tmp=$(mktemp -d "${TMPDIR:-/tmp}/kx-builds-XXXXXX")
trap 'rm -rf "$tmp"' EXIT

failed=()
# build CC TYPE WERROR: configure + build into a fresh folder; 0 when clean
build() {
  local cc=$1 type=$2 werror=$3 dir="$tmp/$1-$2-$3" log="$tmp/$1-$2-$3.log" start=$SECONDS
  if ! command -v "$cc" >/dev/null; then
    echo "FAIL $cc $type KX_WERROR=$werror: no $cc on PATH"
    return 1
  fi
  local rc=0
  { cmake -S "$src" -B "$dir" -DCMAKE_C_COMPILER="$cc" -DCMAKE_BUILD_TYPE="$type" \
      -DKX_WERROR="$werror" -DKX_BUILD_TESTS=OFF &&
    cmake --build "$dir" -j"$jobs"; } >"$log" 2>&1 || rc=$?
  local warnings
  warnings=$(grep -ciE '\bwarning\b' "$log")
  local verdict=ok
  [ $rc = 0 ] && [ "$warnings" = 0 ] || verdict=FAIL
  printf '%-4s %-6s %-15s KX_WERROR=%-3s %3ds, %s warning lines\n' "$verdict" "$cc" "$type" \
    "$werror" $((SECONDS - start)) "$warnings"
  if [ $verdict = FAIL ]; then
    grep -iE -A4 '\bwarning\b|error:' "$log" | head -60 | sed 's/^/    /'
    [ $rc != 0 ] && tail -5 "$log" | sed 's/^/    /'
    return 1
  fi
  rm -rf "$dir"
}

for cc in $ccs; do
  for type in Debug Release RelWithDebInfo MinSizeRel; do
    build "$cc" "$type" OFF || failed+=("$cc/$type")
  done
  for type in Release MinSizeRel; do
    build "$cc" "$type" ON || failed+=("$cc/$type/KX_WERROR")
  done
done
if [ ${#failed[@]} -gt 0 ]; then
  echo "check_builds: failed: ${failed[*]}"
  exit 1
fi
echo "check_builds: all builds clean (${SECONDS}s)"
