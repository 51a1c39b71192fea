#!/usr/bin/env bash
# Regenerates the README's pictures (small JPEGs under docs/) from the build.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
build/bin/avmbench process --stitch-only --rig ../shared/real/surround-view-sample --frames ../shared/real/surround-view-sample --out "$OUT/real"
ffmpeg -loglevel error -y -i "$OUT/real/bev/000000.png" -vf scale=480:-1 -q:v 4 docs/real_bev.jpg
build/bin/avmbench process --overlay --rig ../shared/real/surround-view-sample --frames ../shared/real/surround-view-sample --out "$OUT/real_all" >/dev/null
ffmpeg -loglevel error -y -i "$OUT/real_all/overlay/000000.png" -vf scale=480:-1 -q:v 4 docs/real_overlay.jpg
build/bin/avmbench render scenes/default.json --out "$OUT/sim" --frames 41 --topview --contact-sheet >/dev/null
build/bin/avmbench process --stitch-only --rig "$OUT/sim/rig.yaml" --frames "$OUT/sim/frames" --out "$OUT/simbev" >/dev/null
F="$OUT/sim/frames/000040"
ffmpeg -loglevel error -y -i "$F/front.png" -i "$F/rear.png" -i "$F/left.png" -i "$F/right.png" \
  -filter_complex "[0][1][2][3]xstack=inputs=4:layout=0_0|w0_0|0_h0|w0_h0,scale=960:-1" -q:v 4 docs/default_cameras.jpg
ffmpeg -loglevel error -y -i "$OUT/simbev/bev/000040.png" -i "$F/topview_objects.png" \
  -filter_complex "[0][1]hstack,scale=960:-1" -q:v 4 docs/default_bev_vs_truth.jpg
ffmpeg -loglevel error -y -i "$F/contact_sheet.png" -vf scale=1040:-1 -q:v 4 docs/default_contact_sheet.jpg
ls -la docs
