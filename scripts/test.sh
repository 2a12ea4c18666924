#!/usr/bin/env bash
# Set-up, then the whole suite twice: a normal build (build/) and an ASan+UBSan build
# with clang (build-asan/); then each libFuzzer target for KX_FUZZ_SECONDS (default 60)
# in build-fuzz/ (scripts/fuzz.sh). Every stage runs even when one before it failed; the
# last line counts them all: "N passed, N failed, N skipped" (ctest's tests, the skeleton
# table check and each fuzz target), and the exit status is 1 when anything failed.
set -uo pipefail
cd "$(dirname "$0")/.."

passed=0 failed=0 skipped=0
stages=()
count() { # NAME PASSED FAILED SKIPPED
  passed=$((passed + $2)) failed=$((failed + $3)) skipped=$((skipped + $4))
  stages+=("$1: $2 passed, $3 failed, $4 skipped")
}

# ctest shows a skipped test as "Skipped" only: list every skip with its reason from its log
run_ctest() {
  local rc=0 log="$1/Testing/Temporary/LastTest.log" out
  out=$(mktemp)
  ctest --test-dir "$1" --output-on-failure -j2 2>&1 | tee "$out" || rc=$?
  echo "skips in $1 (with their reasons):"
  grep -h -E 'SKIPPED' "$log" 2>/dev/null | sort -u | sed 's/^/  /' || echo "  none"
  local total n_failed n_skipped
  total=$(sed -n 's/.*tests failed out of \([0-9]*\).*/\1/p' "$out" | tail -n 1)
  n_failed=$(sed -n 's/.*, \([0-9]*\) tests failed out of.*/\1/p' "$out" | tail -n 1)
  n_skipped=$(grep -c -E '^\s+[0-9]+ - .* \(Skipped\)$' "$out" || true) # "did not run" list
  if [ -z "$total" ]; then # ctest did not get to run: count the stage as one failure
    count "ctest $1" 0 1 0
  else
    count "ctest $1" $((total - n_failed - n_skipped)) "$n_failed" "$n_skipped"
  fi
  rm -f "$out"
  return $rc
}

stage() { # NAME COMMAND...: a step that is one test of its own
  local name=$1
  shift
  if "$@"; then count "$name" 1 0 0; else count "$name" 0 1 0; return 1; fi
}

# warnings are errors in both builds (a user's plain build has no -Werror)
if stage "setup build" scripts/setup.sh build -DKX_WERROR=ON; then
  # the generated skeleton tables must match tests/data/skeletons/*.json
  stage "skeleton tables" python3 scripts/gen_skeletons.py --check
  run_ctest build
fi

if stage "setup build-asan" env CC=clang scripts/setup.sh build-asan -DKX_SANITIZE=ON \
  -DCMAKE_C_COMPILER=clang -DKX_WERROR=ON; then
  run_ctest build-asan
fi

fuzz_log=$(mktemp)
scripts/fuzz.sh "${KX_FUZZ_SECONDS:-60}" 2>&1 | tee "$fuzz_log"
# the summary's lines, one per target ("  fuzz_x: ... no finding" or "  fuzz_x: FINDING ...")
fuzz_ok=$(grep -c -E '^  fuzz_[a-z_]+: .*, no finding$' "$fuzz_log" || true)
fuzz_bad=$(grep -c -E '^  fuzz_[a-z_]+: (FINDING|REGRESSION FAILED)' "$fuzz_log" || true)
if [ "$fuzz_ok" -eq 0 ] && [ "$fuzz_bad" -eq 0 ]; then fuzz_bad=1; fi # fuzz.sh did not get to run
count "fuzz" "$fuzz_ok" "$fuzz_bad" 0
rm -f "$fuzz_log"

echo "test.sh stages:"
for s in "${stages[@]}"; do echo "  $s"; done
echo "$passed passed, $failed failed, $skipped skipped"
[ "$failed" -eq 0 ]
