#!/usr/bin/env bash
# The downward-view paper's design experiments (Table I, Fig. 10, Fig. 11) at
# full size on the suite's asphalt, brick and parking-lot clips (the paper's
# datasets A, B, C) and the obstacle clip. Tables on stdout, JSON in OUT.
# Usage: scripts/run_experiments.sh [OUT] [FRAMES]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/experiments}
frames=${2:--1}
mkdir -p "$out"
args=()
if [ "$frames" -ge 0 ]; then args+=(--frames "$frames"); fi
build/bin/avmbench experiment all scenes/suite/straight_asphalt.json scenes/suite/straight_brick.json \
  scenes/suite/parking_lot.json scenes/suite/obstacles_one_side.json "${args[@]}" --out "$out/experiments.json" \
  | tee "$out/experiments.txt"
