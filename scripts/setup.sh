#!/usr/bin/env bash
# Installs every Debian package avmbench needs (when missing) and builds into build/.
#   scripts/setup.sh [--sanitize]   extra arguments go to cmake
set -euo pipefail
cd "$(dirname "$0")/.."

PACKAGES=(
  build-essential cmake ninja-build pkg-config
  libosmesa6-dev libglm-dev libtinygltf-dev libstb-dev nlohmann-json3-dev libcli11-dev
  libopencv-dev libopencv-contrib-dev libeigen3-dev
  googletest libgtest-dev libgmock-dev libbenchmark-dev
  ffmpeg gnuplot-nox python3
)
missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "setup: installing ${missing[*]}" >&2
  SUDO=""
  [[ $(id -u) -ne 0 ]] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

BUILD_DIR=${AVM_BUILD_DIR:-build}
EXTRA=()
for arg in "$@"; do
  case "$arg" in
    --sanitize) BUILD_DIR=build-sanitize; EXTRA+=(-DAVM_SANITIZE=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo) ;;
    *) EXTRA+=("$arg") ;;
  esac
done
cmake -S . -B "$BUILD_DIR" -G Ninja "${EXTRA[@]}" >/dev/null
cmake --build "$BUILD_DIR"
echo "$BUILD_DIR" > .last_build_dir
