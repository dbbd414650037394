#!/usr/bin/env bash
# Builds d3vo if needed and runs the whole test suite: `scripts/test.sh [extra ctest flags]`.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
exec ctest --test-dir build --output-on-failure "$@"
