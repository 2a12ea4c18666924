#!/usr/bin/env bash
# Fails when a hand-written C file under daemon/ proto/ client/ tests/ is not formatted as
# .clang-format says (clang-format-14 --dry-run --Werror); the generated skeleton tables are
# left out. Usage: scripts/check_format.sh [--fix] [SOURCE_DIR]
set -euo pipefail
fix=0
if [ "${1:-}" = --fix ]; then
  fix=1
  shift
fi
cd "${1:-$(dirname "$0")/..}"
command -v clang-format-14 >/dev/null || {
  echo "check_format: clang-format-14 not found (scripts/setup.sh installs it)" >&2
  exit 1
}
mapfile -t files < <(find daemon proto client tests -name '*.[ch]' -not -path '*/node_modules/*' \
  -not -name skeleton_tables.c | sort)
if [ "$fix" = 1 ]; then
  clang-format-14 -i "${files[@]}"
  exit 0
fi
clang-format-14 --dry-run --Werror "${files[@]}"
echo "check_format: ${#files[@]} files follow .clang-format"
