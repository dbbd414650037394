#!/usr/bin/env bash
# Builds d3vo if needed and runs the demo: `scripts/demo.sh [extra d3vo demo flags]`.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh >/dev/null
exec build/tools/d3vo demo "$@"
