#!/usr/bin/env bash
# Set-up, then the whole suite twice: a normal build (build/) and an ASan+UBSan build
# with clang (build-asan/); then each libFuzzer target for KX_FUZZ_SECONDS (default 60)
# in build-fuzz/ (scripts/fuzz.sh).
set -euo pipefail
cd "$(dirname "$0")/.."

scripts/setup.sh build
# the generated skeleton tables must match tests/data/skeletons/*.json
python3 scripts/gen_skeletons.py --check
ctest --test-dir build --output-on-failure -j2

CC=clang scripts/setup.sh build-asan -DKX_SANITIZE=ON -DCMAKE_C_COMPILER=clang
ctest --test-dir build-asan --output-on-failure -j2

scripts/fuzz.sh "${KX_FUZZ_SECONDS:-60}"
