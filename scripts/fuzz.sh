#!/usr/bin/env bash
# Builds the libFuzzer targets (clang, -DKX_FUZZ=ON: ASan+UBSan, coverage) into build-fuzz/
# and runs each for SECONDS (default 60) on a scratch copy of its seed corpus, after
# replaying every committed regression input once. Exits 1 when any target finds anything
# (crash, sanitizer report, failed check, leak, timeout over 10 s, RSS over 2 GiB); the
# inputs that did it are kept under build-fuzz/findings/<target>/.
# Usage: scripts/fuzz.sh [SECONDS]   (environment: KX_FUZZ_BUILD=dir, KX_FUZZ_TARGETS="a b")
set -euo pipefail
cd "$(dirname "$0")/.."

secs=${1:-60}
case $secs in '' | *[!0-9]*) echo "fuzz: SECONDS must be a whole number, got '$secs'" >&2; exit 2 ;; esac
build=${KX_FUZZ_BUILD:-build-fuzz}
targets=${KX_FUZZ_TARGETS:-fuzz_frame fuzz_motion fuzz_npz_read}
src=tests/fuzz

command -v clang >/dev/null || { echo "fuzz: clang not found (scripts/setup.sh installs it)" >&2; exit 2; }
CC=clang cmake -S . -B "$build" -DKX_FUZZ=ON -DCMAKE_C_COMPILER=clang >/dev/null
# shellcheck disable=SC2086
cmake --build "$build" --target $targets -j"$(nproc)" >/dev/null

# UBSan must stop the run (the build does not make it fatal), or libFuzzer would not see it.
export UBSAN_OPTIONS=halt_on_error=1:abort_on_error=1:print_stacktrace=1
export ASAN_OPTIONS=abort_on_error=1:detect_leaks=1

scratch=$(mktemp -d /tmp/kx-fuzz.XXXXXX)
trap 'rm -rf "$scratch"' EXIT
failed=0
summary=()
for t in $targets; do
  bin=$build/bin/$t
  work=$scratch/$t
  mkdir -p "$work/corpus" "$work/artifacts"
  cp "$src/corpus/$t/"* "$work/corpus/"
  seeds=$(find "$work/corpus" -type f | wc -l)
  dict=()
  case $t in
    fuzz_frame | fuzz_motion) dict=(-dict="$src/kxp.dict") ;;
    fuzz_npz_read) dict=(-dict="$src/npz.dict") ;;
  esac

  # 1. every regression input once (files given one by one: libFuzzer runs them, no fuzzing)
  mapfile -t regs < <(find "$src/regressions/$t" -type f ! -name '.*' | sort)
  if [ ${#regs[@]} -gt 0 ]; then
    if ! "$bin" -timeout=10 -rss_limit_mb=2048 "${regs[@]}" >"$work/regressions.log" 2>&1; then
      echo "fuzz: $t: a regression input fails again:" >&2
      tail -n 30 "$work/regressions.log" >&2
      failed=1
      summary+=("$t: REGRESSION FAILED (${#regs[@]} regression inputs)")
      continue
    fi
  fi

  # 2. fuzz for the time given
  echo "fuzz: $t: ${#regs[@]} regression inputs passed; fuzzing ${secs}s from $seeds seeds"
  rc=0
  "$bin" -max_total_time="$secs" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
    "${dict[@]}" -artifact_prefix="$work/artifacts/" "$work/corpus" >"$work/fuzz.log" 2>&1 || rc=$?
  # (a crash among the seeds leaves no stats lines: nothing here may stop the script)
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$work/fuzz.log" | tail -n 1 || true)
  last=$(grep -E '^#[0-9]+' "$work/fuzz.log" | grep -o 'cov: [0-9]* ft: [0-9]* corp: [0-9]*' |
    tail -n 1 || true)
  corpus=$(find "$work/corpus" -type f | wc -l)
  if [ "$rc" -ne 0 ] || [ -n "$(ls -A "$work/artifacts")" ]; then
    failed=1
    keep=$build/findings/$t
    mkdir -p "$keep"
    cp "$work/artifacts/"* "$keep/" 2>/dev/null || true
    echo "fuzz: $t: FINDING (libFuzzer exit $rc); inputs kept in $keep:" >&2
    ls -l "$keep" >&2 || true
    grep -E 'ERROR|SUMMARY|runtime error|fuzz check failed' "$work/fuzz.log" | head -n 20 >&2 || true
    tail -n 40 "$work/fuzz.log" >&2
    summary+=("$t: FINDING after ${execs:-?} execs (${last:-no stats})")
  else
    summary+=("$t: ${execs:-?} execs in ${secs}s, ${last:-no stats} ($seeds seeds, $corpus files after), ${#regs[@]} regression inputs, no finding")
  fi
done

echo "fuzz summary:"
for s in "${summary[@]}"; do echo "  $s"; done
exit $failed
