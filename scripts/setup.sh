#!/usr/bin/env bash
# Installs what is missing (Debian 12, as root), then configures and builds into build/.
# Usage: scripts/setup.sh [BUILD_DIR [extra cmake args...]]
set -euo pipefail
cd "$(dirname "$0")/.."

build_dir=${1:-build}
shift || true

packages=(build-essential cmake pkg-config clang clang-format-14 libclang-rt-14-dev
  libuv1-dev zlib1g-dev libcjson-dev libcmocka-dev libsystemd-dev libmicrohttpd-dev
  python3 python3-numpy python3-pytest python3-venv python3-pip python3-wheel
  python3-prometheus-client libmujoco-dev blender assimp-utils libassimp-dev
  systemd dpkg-dev strace groff-base time liblapacke-dev liblapack-dev python3-scipy libdeflate-dev libsleef-dev
  libisal-dev
  libcurl4-openssl-dev libssl-dev openssl libxml2-dev curl
  radosgw ceph-mon ceph-osd ceph-base ceph-common)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
done
# Node.js runs the three.js BVH importer test; the image may bring its own node + npm.
if ! command -v node >/dev/null 2>&1 || ! command -v npm >/dev/null 2>&1; then
  missing+=(nodejs npm)
fi
# Another apt (unattended-upgrades on a fresh machine) may hold the dpkg lock: wait for it
# (up to 10 minutes, saying so) rather than fail.
wait_for_dpkg() {
  command -v fuser >/dev/null 2>&1 || return 0
  local waited=0
  while fuser /var/lib/dpkg/lock-frontend /var/lib/dpkg/lock /var/lib/apt/lists/lock \
    >/dev/null 2>&1; do
    [ $waited -eq 0 ] && echo "setup: another package manager holds the dpkg lock; waiting"
    if [ $waited -ge 600 ]; then
      echo "setup: the dpkg lock is still held after 10 minutes" >&2
      return 1
    fi
    sleep 5
    waited=$((waited + 5))
  done
}
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  wait_for_dpkg
  # apt's own wait covers a lock taken between the check and the install
  apt-get -o DPkg::Lock::Timeout=600 update -qq
  apt-get -o DPkg::Lock::Timeout=600 install -y -qq --no-install-recommends "${missing[@]}"
fi

# npm packages for the interop tests (three.js loaders, gltf-validator), pinned by
# package-lock.json; installed again when one of package.json's is missing.
if [ -f tests/interop/package.json ] &&
   ! node -e 'const fs = require("fs"), d = "tests/interop/";
     const deps = Object.keys(require("./" + d + "package.json").dependencies || {});
     process.exit(deps.every((n) => fs.existsSync(d + "node_modules/" + n + "/package.json")) ? 0 : 1)'; then
  npm ci --prefix tests/interop --no-audit --no-fund --loglevel=error
fi

# The Python client, as the README installs it: a venv that sees Debian's numpy (Debian's pip
# refuses system-wide installs, PEP 668), offline. .venv and the build output are git-ignored.
[ -x .venv/bin/python3 ] || /usr/bin/python3 -m venv --system-site-packages .venv
PIP_CONFIG_FILE=/dev/null .venv/bin/pip install -q --no-build-isolation --no-index \
  --disable-pip-version-check client/python

cmake -S . -B "$build_dir" "$@" >/dev/null
cmake --build "$build_dir" -j"$(nproc)"
