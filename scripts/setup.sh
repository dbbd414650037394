#!/usr/bin/env bash
# Installs missing Debian packages (when root; otherwise prints the apt command), then configures
# and builds d3vo incrementally in ./build (ccache when present). Safe to run again and again.
#
#   scripts/setup.sh            # Release build
#   BUILD_TYPE=Debug scripts/setup.sh
#   TARGETS="d3vo d3vo-torch" scripts/setup.sh   # only the binary
set -euo pipefail
cd "$(dirname "$0")/.."

packages=(cmake g++ make pkg-config ccache libtorch-dev libeigen3-dev libceres-dev libopencv-dev
          nlohmann-json3-dev libyaml-cpp-dev libcli11-dev libgtest-dev libbenchmark-dev
          libopenblas0-pthread libdnnl-dev libdeflate-dev libgloo-dev)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" -eq 0 ]; then
    echo "setup: installing ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq "${missing[@]}" >/dev/null
  else
    echo "setup: missing Debian packages. Install them with:" >&2
    echo "  sudo apt-get update && sudo apt-get install -y ${missing[*]}" >&2
    exit 1
  fi
fi

build_type="${BUILD_TYPE:-Release}"
jobs="${JOBS:-$(nproc)}"
if [ ! -f build/CMakeCache.txt ]; then
  cmake -S . -B build -DCMAKE_BUILD_TYPE="$build_type" >/dev/null
fi
# TARGETS="d3vo d3vo-torch" builds only those (the demo needs no tests or benchmarks).
cmake --build build -j "$jobs" ${TARGETS:+--target $TARGETS}
