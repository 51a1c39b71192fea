#!/usr/bin/env bash
# Regenerates scenes/assets/*.gltf (the project's own glTF models) and the
# calibration scenario from the code that defines them.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh >/dev/null
build/bin/avmbench make-assets --out scenes/assets
build/bin/avmbench make-calibration --out scenes/calibration_checkerboard.json
