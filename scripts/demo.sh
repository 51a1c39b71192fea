#!/usr/bin/env bash
# Installs, builds and runs the main job: renders the default scenario.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
OUT=${1:-out/demo}
build/bin/avmbench render scenes/default.json --out "$OUT" --topview
echo "frames:    $OUT/frames/<frame>/{front,rear,left,right}.png"
echo "truth:     $OUT/truth.jsonl, $OUT/trajectory_truth.tum, $OUT/rig.yaml"
