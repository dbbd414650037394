#!/usr/bin/env bash
# Builds d3vo if needed and runs the demo: `scripts/demo.sh [extra d3vo demo flags]`.
# Without --out it writes to runs/demo; run again, it continues where an interrupted demo stopped
# (a finished one prints its summary again); --force starts over.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh >/dev/null
exec build/tools/d3vo demo "$@"
