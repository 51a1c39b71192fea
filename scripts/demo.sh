#!/usr/bin/env bash
# Installs, builds and runs the main job: the closed loop on scenes/default.json.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
OUT=${1:-out/demo}
status=0
build/bin/avmbench run scenes/default.json --out "$OUT" || status=$?
echo "report:    $OUT/default/report.html   (screenshot: scripts/screenshot_report.sh $OUT/default/report.html)"
echo "outputs:   $OUT/default/{results.jsonl,metrics.json,truth.jsonl,trajectory_truth.tum,rig.yaml,bev.mp4}"
exit $status
