#!/usr/bin/env bash
# Builds d3vo if needed and runs the demo: `scripts/demo.sh [extra d3vo demo flags]`.
# Without --out it writes to runs/demo, replacing what an earlier run of this script left there;
# with --out the usual rule holds (a non-empty folder needs --force).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh >/dev/null
for arg in "$@"; do
  case "$arg" in --out|--out=*) exec build/tools/d3vo demo "$@" ;; esac
done
exec build/tools/d3vo demo --out runs/demo --force "$@"
