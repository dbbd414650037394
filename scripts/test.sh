#!/usr/bin/env bash
# Builds d3vo if needed and runs the whole test suite: `scripts/test.sh [extra ctest flags]`.
# The tests also use Debian's python3-torchvision (a cross-check of the ResNet-18 import against
# torchvision itself) and chromium (it draws the HTML report in its test); neither is needed at run
# time: installed here when missing and root.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
if ! /usr/bin/python3 -c 'import torchvision' >/dev/null 2>&1; then
  if [ "$(id -u)" -eq 0 ]; then
    echo "test: installing python3-torchvision (for the torchvision cross-check)"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq python3-torch python3-torchvision >/dev/null
  else
    echo "test: python3-torchvision is missing (sudo apt-get install python3-torchvision); its test will skip" >&2
  fi
fi
# Headless Chromium draws the HTML report in its test (tests/tools/report_test.cc).
if ! command -v chromium >/dev/null 2>&1; then
  if [ "$(id -u)" -eq 0 ]; then
    echo "test: installing chromium (the report's screenshot test)"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq chromium >/dev/null
  else
    echo "test: chromium is missing (sudo apt-get install chromium); the report's screenshot test will skip" >&2
  fi
fi
exec ctest --test-dir build --output-on-failure "$@"
