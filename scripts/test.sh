#!/usr/bin/env bash
# Set-up, then the whole suite twice: a normal build (build/) and an ASan+UBSan build
# with clang (build-asan/); then each libFuzzer target for KX_FUZZ_SECONDS (default 60)
# in build-fuzz/ (scripts/fuzz.sh).
set -euo pipefail
cd "$(dirname "$0")/.."

# ctest shows a skipped test as "Skipped" only: list every skip with its reason from its log
run_ctest() {
  local rc=0
  ctest --test-dir "$1" --output-on-failure -j2 || rc=$?
  echo "skips in $1 (with their reasons):"
  grep -h -E 'SKIPPED' "$1/Testing/Temporary/LastTest.log" | sort -u | sed 's/^/  /' || echo "  none"
  return $rc
}

# warnings are errors in both builds (a user's plain build has no -Werror)
scripts/setup.sh build -DKX_WERROR=ON
# the generated skeleton tables must match tests/data/skeletons/*.json
python3 scripts/gen_skeletons.py --check
run_ctest build

CC=clang scripts/setup.sh build-asan -DKX_SANITIZE=ON -DCMAKE_C_COMPILER=clang -DKX_WERROR=ON
run_ctest build-asan

scripts/fuzz.sh "${KX_FUZZ_SECONDS:-60}"
