#!/usr/bin/env bash
# Builds d3vo if needed and runs the demo: `scripts/demo.sh [extra d3vo demo flags]`.
# Without --out it writes to runs/demo; run again, it continues where an interrupted demo stopped
# (a finished one prints its summary again); --force starts over.
set -euo pipefail
cd "$(dirname "$0")/.."
# Only the binaries (not the tests and benchmarks): on a fresh 2-core machine 10-15 minutes,
# then a second or two when nothing changed. The build's progress lines are shown.
echo "demo: building d3vo (the first time: 10-15 minutes on 2 cores)"
TARGETS="d3vo d3vo-torch" scripts/setup.sh | { grep --line-buffered -E '^\[ *[0-9]+%\] (Building|Linking)' || true; }
exec build/tools/d3vo demo "$@"
