#!/usr/bin/env bash
# The scenario suite at full size (all frames, full resolution), one table at the end.
#   scripts/run_suite.sh [OUT] [extra avmbench run arguments, e.g. --shard 1/2]
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh >/dev/null
OUT=${1:-out/suite}
shift || true
build/bin/avmbench run scenes/suite/*.json --out "$OUT" "$@"
