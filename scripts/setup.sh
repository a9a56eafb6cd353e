#!/usr/bin/env bash
# Installs mapglue's Debian dependencies (only what is missing) and builds it in ./build.
# Idempotent: running it again only rebuilds what changed.
#   MAPGLUE_BUILD_DIR   build folder (default: build)
#   MAPGLUE_BUILD_TYPE  CMake build type (default: Release)
#   MAPGLUE_BUILD_TARGET  build only this target, e.g. mapglue_cli (the program) to start the
#                       training campaign before the tests are built (default: everything)
#   MAPGLUE_WERROR      ON: warnings are errors (.ci/run sets it), OFF: they are not; unset: the
#                       build folder keeps its setting (a new one: OFF)
set -euo pipefail
cd "$(dirname "$0")/.."

packages=(
  build-essential cmake ccache pkg-config
  libtorch-dev libopenblas0-openmp
  libopencv-dev libgdal-dev
  libcli11-dev nlohmann-json3-dev libspdlog-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  python3-dev pybind11-dev python3-numpy python3-distributed python3-pandas
)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "setup: installing ${missing[*]}"
  sudo_cmd=()
  [ "$(id -u)" -eq 0 ] || sudo_cmd=(sudo)
  export DEBIAN_FRONTEND=noninteractive
  "${sudo_cmd[@]}" apt-get update -qq
  "${sudo_cmd[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

build_dir=${MAPGLUE_BUILD_DIR:-build}
cmake -S . -B "$build_dir" -DCMAKE_BUILD_TYPE="${MAPGLUE_BUILD_TYPE:-Release}" \
  ${MAPGLUE_WERROR:+-DMAPGLUE_WERROR="$MAPGLUE_WERROR"} >/dev/null
cmake --build "$build_dir" -j"$(nproc)" ${MAPGLUE_BUILD_TARGET:+--target "$MAPGLUE_BUILD_TARGET"}
echo "setup: built ${MAPGLUE_BUILD_TARGET:-everything} in $build_dir"
