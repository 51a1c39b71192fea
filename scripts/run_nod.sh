#!/usr/bin/env bash
# The near-obstacle scenarios (issue 8) at full size, one table at the end and
# the accuracy and false-positive rate pooled over all their corner-frames.
#   scripts/run_nod.sh [OUT] [extra avmbench run arguments, e.g. --resolution-scale 0.5]
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh >/dev/null
OUT=${1:-out/nod}
shift || true
build/bin/avmbench run scenes/nod/*.json --out "$OUT" "$@"
